"""``nlink-eval``: the paper command end to end (quick grid), resume, bad arguments, policies."""

from __future__ import annotations

import csv
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from baselines.evaluate import (
    PAPER_GRID,
    QUICK_GRID,
    RESULTS_NAME,
    evaluate_policy,
    main,
    prepare_results,
    run_policies,
)
from baselines.report import CSV_COLUMNS, ResultRow, read_results
from baselines.solve import solve

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
REPO = Path(__file__).resolve().parents[2]
LABELS = {"ccd": "CCD", "iccd": "iCCD"}


def _rows(path: Path) -> list[ResultRow]:
    rows, dropped = read_results(path)
    assert dropped == 0
    return rows


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("paper") / "quick"
    assert main(["paper", "--quick", "--no-progress", "--out", str(out)]) == 0
    return out


def test_paper_grid_is_the_papers_grid_then_the_shape_study():
    keys = PAPER_GRID.keys()
    assert len(keys) == len(set(keys))
    cyclic = [k for k in keys if k[0] in ("ccd", "iccd") and k[1] in ("point", "path")]
    assert len(cyclic) == 2 * 2 * 3 * 3 * 10
    assert {k[4] for k in cyclic} == set(range(10, 101, 10))
    assert {k[3] for k in cyclic} == {1.0, 10.0, 100.0}
    comparators = [k for k in keys if k[0] not in ("ccd", "iccd")]
    assert {k[0] for k in comparators} == {"jt", "dls", "fabrik", "two_joint"}
    assert {k[1] for k in comparators} == {"point"}  # the comparators run on the points only
    assert len(comparators) == 4 * 3 * 3 * 10
    shape = [k for k in keys if k[1] == "shape"]
    assert shape == [(m, "shape", 2, s, 100) for m in ("ccd", "iccd") for s in (1.0, 90.0, 180.0)]
    assert keys[-len(shape) :] == shape  # "then the shape study"
    assert set(QUICK_GRID.keys()) < set(QUICK_GRID.keys()) | set(keys)
    assert {k[4] for k in QUICK_GRID.keys()} == {10, 20}


def test_quick_run_writes_csv_report_and_figures_that_agree(quick_run):
    rows = _rows(quick_run / RESULTS_NAME)
    assert sorted(r.key for r in rows) == sorted(QUICK_GRID.keys())
    with (quick_run / RESULTS_NAME).open(newline="", encoding="utf-8") as handle:
        assert tuple(next(csv.reader(handle))) == CSV_COLUMNS
    # Each row is what the solver gives for its key (the evaluation adds nothing of its own).
    for row in rows[:: max(1, len(rows) // 12)]:
        if row.task != "path":
            again = solve(row.method, row.n_links, row.index, row.max_step_deg)
            assert (again.cycles, again.reached, again.position_updates) == (
                row.cycles, row.reached, row.position_updates,
            )  # fmt: skip
    report = (quick_run / "report.md").read_text(encoding="utf-8")
    table_lines = [line for line in report.splitlines() if line.startswith("| ")]
    for row in rows:
        cell = str(row.cycles) if row.reached else f"not reached ({row.cycles})"
        label = f"{'Path' if row.task == 'path' else 'Point'} {row.index} {row.max_step_deg:g}°"
        if row.task == "shape":
            start = f"| {LABELS[row.method]} | {row.max_step_deg:g}° |"
            assert any(ln.startswith(start) and f"| {cell} |" in ln for ln in table_lines)
            continue
        rows_of_label = [ln for ln in table_lines if ln.startswith(f"| {label} | cycles |")]
        assert any(f"| {cell} |" in ln or f"| {cell} † |" in ln for ln in rows_of_label), row.key
    figures = sorted((quick_run / "figures").glob("*.png"))
    assert len(figures) == 8
    for figure in figures:
        data = figure.read_bytes()
        assert data.startswith(PNG_SIGNATURE) and len(data) > 5000
        assert f"(figures/{figure.name})" in report  # linked from the report
    shapes = [r for r in rows if r.task == "shape"]
    assert len(shapes) == 6 and all(r.q is not None and len(r.q) == 20 for r in shapes)


def test_resume_completes_a_truncated_csv_without_duplicates(quick_run, tmp_path):
    out = tmp_path / "resumed"
    shutil.copytree(quick_run, out)
    results = out / RESULTS_NAME
    original = {r.key: r for r in _rows(results)}
    lines = results.read_text(encoding="utf-8").splitlines(keepends=True)
    kept = 1 + 40
    # An interrupted run: 40 whole rows and one cut in the middle.
    results.write_text("".join(lines[:kept]) + lines[kept][: len(lines[kept]) // 2], "utf-8")
    assert main(["paper", "--quick", "--resume", "--no-progress", "--out", str(out)]) == 0
    rows = _rows(results)
    keys = [r.key for r in rows]
    assert len(keys) == len(set(keys)) == len(QUICK_GRID.keys())
    assert set(keys) == set(QUICK_GRID.keys())
    # The 40 whole rows were kept as they were (times included), the rest recomputed.
    for row in rows[:40]:
        assert row == original[row.key]
    for row in rows[40:]:
        old = original[row.key]
        assert (row.cycles, row.reached, row.final_error) == (
            old.cycles, old.reached, old.final_error,
        )  # fmt: skip
    # A second resume has nothing left to do and changes no row.
    before = results.read_text(encoding="utf-8")
    assert main(["paper", "--quick", "--resume", "--no-progress", "--out", str(out)]) == 0
    assert results.read_text(encoding="utf-8") == before


def test_prepare_results_replaces_without_resume_and_keeps_with_it(tmp_path):
    row = ResultRow.from_result("point", 1, 10.0, solve("ccd", 5, 1, 10.0))
    path = tmp_path / RESULTS_NAME
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        writer.writerow(row.to_csv())
        writer.writerow(row.to_csv())  # a duplicate key
    kept, dropped = prepare_results(path, resume=True)
    assert list(kept) == [row.key] and dropped == 1
    assert _rows(path) == [row]
    kept, dropped = prepare_results(path, resume=False)
    assert kept == {} and dropped == 0
    assert _rows(path) == []
    path.write_text("", encoding="utf-8")  # killed before the header was written
    assert prepare_results(path, resume=True) == ({}, 0)
    path.write_text("x,y\n1,2\n", encoding="utf-8")
    with pytest.raises(ValueError, match="not a results file"):
        prepare_results(path, resume=True)
    with pytest.raises(ValueError, match="directory"):
        prepare_results(tmp_path, resume=False)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["paper", "--workers", "0"], "--workers"),
        (["paper", "--workers", "two"], "--workers"),
        (["paper", "--bogus"], "unrecognized arguments"),
        ([], "COMMAND"),
        (["policies", "--n-links", "5", "--max-step-deg", "10", "--episodes", "0", "--seed", "0"],
         "--episodes"),
        (["policies", "--n-links", "5", "--max-step-deg", "-1", "--episodes", "2", "--seed", "0"],
         "--max-step-deg"),
        (["policies", "--n-links", "5", "--max-step-deg", "10", "--episodes", "2", "--seed", "0",
          "--action-mode", "torque"], "--action-mode"),
    ],
)  # fmt: skip
def test_bad_arguments_exit_non_zero_with_a_message(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_out_paths_that_are_files_are_refused(tmp_path, capsys):
    a_file = tmp_path / "not_a_dir"
    a_file.write_text("x", encoding="utf-8")
    with pytest.raises(SystemExit) as exit_info:
        main(["paper", "--quick", "--out", str(a_file)])
    assert exit_info.value.code == 2
    assert "not a directory" in capsys.readouterr().err
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / RESULTS_NAME).write_text("a,b\n1,2\n", encoding="utf-8")
    with pytest.raises(SystemExit) as exit_info:
        main(["paper", "--quick", "--resume", "--out", str(foreign)])
    assert exit_info.value.code == 2
    assert "not a results file" in capsys.readouterr().err
    missing = tmp_path / "missing.zip"
    with pytest.raises(SystemExit) as exit_info:
        main(["policies", "--n-links", "4", "--max-step-deg", "10", "--episodes", "1",
              "--seed", "0", "--ppo", str(missing), "--out", str(tmp_path / "p")])  # fmt: skip
    assert exit_info.value.code == 2
    assert "--ppo" in capsys.readouterr().err


def test_module_entry_point_and_help():
    for argv, words in (
        ([], ["paper", "policies"]),
        (["paper"], ["--resume", "REPLACED", "--workers", "results/paper"]),
        (["policies"], ["--ppo", "unpickled", "--action-mode"]),
    ):
        done = subprocess.run(
            [sys.executable, "-m", "baselines.evaluate", *argv, "--help"],
            capture_output=True, text=True, cwd=REPO, timeout=120, check=False,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        for word in words:
            assert word in done.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "baselines.evaluate", "paper", "--workers", "0"],
        capture_output=True, text=True, cwd=REPO, timeout=120, check=False,
    )  # fmt: skip
    assert bad.returncode == 2 and "--workers" in bad.stderr


def test_workers_pool_gives_the_same_rows_as_one_process(tmp_path):
    from dataclasses import replace

    from baselines.evaluate import run_paper, solve_key

    grid = replace(
        QUICK_GRID, n_values=(10,), steps=(10.0,), comparators=("two_joint",), shape_n=10
    )
    pooled = run_paper(tmp_path / "two", grid=grid, workers=2, progress=False)
    assert sorted(r.key for r in _rows(pooled.results)) == sorted(grid.keys())
    for row in pooled.rows:
        here = solve_key(row.key)
        assert (here.cycles, here.reached, here.final_error, here.q) == (
            row.cycles, row.reached, row.final_error, row.q,
        )  # fmt: skip


# --- policies --------------------------------------------------------------------------------


@pytest.mark.parametrize("action_mode", ["cyclic", "joints"])
@pytest.mark.parametrize(("policy", "method"), [("CCDPolicy", "ccd"), ("ICCDPolicy", "iccd")])
def test_evaluate_policy_replays_the_solver_on_seeded_episodes(action_mode, policy, method):
    from baselines import policies

    kwargs = {"n_links": 6, "max_step_deg": 30.0, "action_mode": action_mode}
    if action_mode == "cyclic":
        kwargs["schedule"] = method
    rows = evaluate_policy(getattr(policies, policy), kwargs, 4, 11, None)
    assert [r["episode"] for r in rows] == [0, 1, 2, 3]
    assert [r["seed"] for r in rows] == [11, 12, 13, 14]
    assert len({(r["target_x"], r["target_y"]) for r in rows}) == 4  # random targets
    for row in rows:
        assert row["policy"] == policy and row["max_cycles"] == 60_000
        again = solve(method, 6, (row["target_x"], row["target_y"]), 30.0)
        assert (row["success"], row["cycles"]) == (again.reached, again.cycles)
        assert row["success"] == (row["final_error"] < 0.01)
    # The same seeds give the same episodes to every policy.
    other = evaluate_policy(policies.CCDPolicy, dict(kwargs, schedule="ccd")
                            if action_mode == "cyclic" else kwargs, 4, 11, None)  # fmt: skip
    assert [(r["target_x"], r["target_y"]) for r in other] == [
        (r["target_x"], r["target_y"]) for r in rows
    ]


def test_evaluate_policy_stops_at_the_cap_and_validates():
    from baselines.policies import ICCDPolicy

    kwargs = {"n_links": 30, "max_step_deg": 1.0, "action_mode": "cyclic", "schedule": "iccd"}
    rows = evaluate_policy(ICCDPolicy, kwargs, 2, 0, 7)
    assert [(r["success"], r["cycles"], r["max_cycles"]) for r in rows] == [(False, 7, 7)] * 2
    with pytest.raises(ValueError, match="episodes"):
        evaluate_policy(ICCDPolicy, kwargs, 0, 0, 7)
    with pytest.raises(ValueError, match="max_cycles"):
        evaluate_policy(ICCDPolicy, dict(kwargs, max_cycles=5), 1, 0, 7)
    with pytest.raises(ValueError, match="predict"):
        evaluate_policy(42, kwargs, 1, 0, 7)


def test_policies_command_writes_csv_and_markdown(tmp_path, capsys):
    out = tmp_path / "pol"
    argv = ["policies", "--n-links", "5", "--max-step-deg", "20", "--episodes", "3",
            "--seed", "4", "--action-mode", "joints", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    with (out / "policies.csv").open(newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    names = list(dict.fromkeys(r["policy"] for r in rows))
    assert names[:2] == ["CCDPolicy", "ICCDPolicy"] and len(names) >= 3  # + joints comparators
    assert len(rows) == 3 * len(names)
    text = (out / "policies.md").read_text(encoding="utf-8")
    for name in names:
        ok = sum(r["success"] == "True" for r in rows if r["policy"] == name)
        assert f"| {name} | {ok} / 3 (" in text
    assert "over the successful episodes only" in text
    assert str(out / "policies.md") in capsys.readouterr().out


def test_policies_refuses_a_model_trained_with_vecnormalize(tmp_path):
    # The zip alone would be fed unnormalised observations: refuse rather than mis-evaluate.
    model = tmp_path / "model.zip"
    model.write_bytes(b"")
    (tmp_path / "vecnormalize.pkl").write_bytes(b"")
    with pytest.raises(ValueError, match="VecNormalize"):
        run_policies(5, 10.0, 1, 0, ppo=model, out=tmp_path / "out")
    assert not (tmp_path / "out").exists()
