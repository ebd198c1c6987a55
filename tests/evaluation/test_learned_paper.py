"""``nlink-eval paper --learned``: learned.csv, the study rows, the report, resume, refusals."""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import re
import shutil
from pathlib import Path

import pytest

from baselines.evaluation.cli import main
from baselines.evaluation.distribution import read_distribution
from baselines.evaluation.grid import QUICK_GRID, Grid
from baselines.evaluation.learned_paper import (
    LEARNED_COLUMNS,
    LEARNED_NAME,
    OLD_LEARNED_COLUMNS,
    LearnedRow,
    load_suite,
    policy_identity,
    read_learned,
    run_learned,
)
from baselines.evaluation.report import build_report
from baselines.evaluation.report.learned import LearnedReport
from baselines.evaluation.results_csv import read_results
from baselines.evaluation.runner import RESULTS_NAME

torch = pytest.importorskip("torch")

PROVENANCE = {"note": "zero head: CCD's own rule", "seed": 0}


def _policy(folder: Path, gain: float = 0.0, steps: tuple[float, ...] = (10.0,)) -> Path:
    """A policy whose head is zero but for the gain bias: ``a = c (1 + gain)``."""
    from baselines.learned import CyclicActor, LearnedSettings, save_learned

    actor = CyclicActor([16, 16], "tanh", math.radians(10.0))
    with torch.no_grad():
        actor.head.weight.zero_()
        actor.head.bias.zero_()
        actor.head.bias[0] = gain
    settings = LearnedSettings(net_arch=(16, 16), max_step_deg=steps, provenance=PROVENANCE)
    return save_learned(actor, settings, folder)


@pytest.fixture(scope="module")
def zero_policy(tmp_path_factory) -> Path:
    return _policy(tmp_path_factory.mktemp("policy") / "zero")


@pytest.fixture(scope="module")
def learned_run(tmp_path_factory, zero_policy) -> Path:
    """``nlink-eval paper --quick --learned --learned-dir <zero head>`` (copy it to modify)."""
    out = tmp_path_factory.mktemp("paper") / "learned"
    argv = ["paper", "--quick", "--no-progress", "--learned", "--learned-dir", str(zero_policy)]
    assert main([*argv, "--learned-targets", str(LEARNED_K), "--out", str(out)]) == 0
    return out


LEARNED_K = 5
"""The learned study's targets per cell in these tests (the quick grid has 100)."""


def _learned_rows(path: Path) -> list[LearnedRow]:
    rows, dropped = read_learned(path)
    assert dropped == 0
    return rows


def test_learned_csv_has_one_row_per_supported_point_and_path(learned_run, zero_policy):
    path = learned_run / LEARNED_NAME
    with path.open(newline="", encoding="utf-8") as handle:
        assert tuple(next(csv.reader(handle))) == LEARNED_COLUMNS
    rows = _learned_rows(path)
    identity = policy_identity(zero_policy)
    # Only 10° of the quick grid's 1°, 10°, 100° is supported: 2 tasks x 3 x 2 sizes.
    expected = {
        (identity, task, i, 10.0, n)
        for task in ("point", "path")
        for i in QUICK_GRID.indices
        for n in QUICK_GRID.n_values
    }
    assert {r.key for r in rows} == expected and len(rows) == len(expected)
    for row in rows:
        assert (row.method, row.schedule, row.error_limit) == ("learned", "ccd", 0.01)
        assert row.max_cycles == 10000 * row.n_links
        assert row.provenance == PROVENANCE
        assert row.joint_updates == row.cycles and row.time_s > 0.0
        assert row.extra["joint_moves"] <= row.cycles
        assert (row.waypoints > 1) == (row.task == "path")
        assert row.violations() == []


def test_a_zero_head_policy_is_ccd_on_every_point_and_path(learned_run):
    # A zero head acts c (1 + 0): CCD's own rule, through the env's step. Its solves are CCD's
    # cycle for cycle, so the rows check the solver's wiring (task, index, spacing, cap).
    results, _ = read_results(learned_run / RESULTS_NAME)
    ccd = {(r.task, r.index, r.n_links): r for r in results
           if (r.method, r.max_step_deg) == ("ccd", 10.0) and r.task != "shape"}  # fmt: skip
    for row in _learned_rows(learned_run / LEARNED_NAME):
        solved = ccd[(row.task, row.index, row.n_links)]
        assert (row.reached, row.cycles, row.waypoints, row.waypoints_reached) == (
            solved.reached, solved.cycles, solved.waypoints, solved.waypoints_reached,
        ), row.key  # fmt: skip
        assert row.position_updates == solved.position_updates


def _study(out: Path) -> dict:
    rows, dropped = read_distribution(out / "distribution.csv")
    assert dropped == 0
    return {row.key: row for row in rows}


def test_the_study_gains_learned_rows_on_the_first_k_targets_paired_with_ccd(learned_run):
    study = _study(learned_run)
    for n in QUICK_GRID.n_values:
        mine = study[("learned", "targets", 0, 10.0, n)]
        assert mine.samples == LEARNED_K and mine.wins_cycles == 0  # ties with CCD: no wins
        for method in ("ccd", "iccd"):
            paired = study[(f"{method}@learned", "targets", 0, 10.0, n)]
            assert paired.samples == LEARNED_K and paired.wins_cycles is None
        # The zero head is CCD: the same cycles target by target, so the same statistics (the
        # chains' bends to rounding: the env's action is a float32).
        paired = study[("ccd@learned", "targets", 0, 10.0, n)]
        assert mine.bend_median == pytest.approx(paired.bend_median, rel=1e-6)
        untied = {"wins_cycles": None, "wins_updates": None, "bend_median": 0.0}
        same = dataclasses.replace(paired, method="learned", bend_median=0.0)
        assert dataclasses.replace(mine, **untied) == same
        for index in QUICK_GRID.indices:
            point = study[("learned", "sensitivity", index, 10.0, n)]
            ccd = study[("ccd", "sensitivity", index, 10.0, n)]
            assert point.samples == LEARNED_K and point.point_cycles == ccd.point_cycles
    # Only the supported step, and no learned row at the others.
    assert not any(k[0] == "learned" and k[3] != 10.0 for k in study)


def test_the_ccd_and_iccd_study_rows_are_those_of_a_run_without_learned(learned_run, quick_run):
    plain, full = _study(quick_run), _study(learned_run)
    assert {k: r for k, r in full.items() if k[0] in ("ccd", "iccd")} == plain


def test_the_report_has_the_learned_rows_and_where_it_stands(learned_run, zero_policy):
    text = (learned_run / "report.md").read_text(encoding="utf-8")
    identity = policy_identity(zero_policy)
    tables = text.split("## Tables 1-4 (the paper's layout)", 1)[1].split("## Agreement", 1)[0]
    # Tables 1-4 gain the learned rows in their 10° blocks: 3 points or paths each.
    assert tables.count("| learned cycles |") == 4 * len(QUICK_GRID.indices)
    assert tables.count("| learned time [µs] |") == 4 * len(QUICK_GRID.indices)
    assert "## The learned policy on the paper's points and paths" in text
    assert "### The learned policy at 10°, points and paths" in text
    assert "### The learned policy at 1°" not in text
    assert "### The learned policy at 10°: cycles over random targets" in text
    distribution = text.split("## Distribution over random targets", 1)[1].split("\n## ", 1)[0]
    assert f"the first {LEARNED_K} of the 100 random targets" in distribution
    assert identity in text and "zero head" in text
    assert "max step 1°, 100° (the policy supports 10°)" in text
    assert "not comparable" not in text and "lockstep" not in text
    claims = text.split("## The paper's claims against our numbers", 1)[1]
    standing = claims.split("### Where the learned policy stands", 1)[1]
    standing = standing.split("### Where the times come from", 1)[0]
    assert "| 10° | 10 | 0 / 0 / 3 | 3 / 0 / 0 | 0 / 0 / 3 |" in standing
    sentence = re.search(r"- At 10°: on the points .*\.", standing)
    assert sentence is not None, standing
    assert "as many in 6 (median ratio 1.00): **level with CCD**" in sentence.group(0)
    assert "on the paths fewer cycles than CCD in **0** of 6 cells" in sentence.group(0)
    assert "on the random targets against CCD a lower median in **0** of 2 sizes" in standing
    assert "it does not beat CCD at every n: not at n = 10, 20" in standing
    assert "Not evaluated, as the policy does not support them: max step 1°, 100°" in standing
    assert "- learned policy: policy " + identity in text


def test_without_learned_the_report_is_the_same_less_the_learned_lines(learned_run, zero_policy):
    rows, _ = read_results(learned_run / RESULTS_NAME)
    study, _ = read_distribution(learned_run / "distribution.csv")
    suite = load_suite(QUICK_GRID, zero_policy)
    learned = LearnedReport.from_suite(
        suite, _learned_rows(learned_run / LEARNED_NAME), study, LEARNED_K
    )
    grid_study = [r for r in study if r.method in QUICK_GRID.methods]
    plain = build_report(rows, QUICK_GRID, distribution=grid_study)
    full = build_report(rows, QUICK_GRID, distribution=grid_study, learned=learned)
    assert "learned" not in plain.lower()
    # The learned report is the plain one with lines inserted, none changed or dropped.
    remaining = iter(full.splitlines())
    assert all(any(line == other for other in remaining) for line in plain.splitlines())
    assert len(full.splitlines()) > len(plain.splitlines())


def _parse(line: str) -> LearnedRow:
    return LearnedRow.from_csv(dict(zip(LEARNED_COLUMNS, next(csv.reader([line])), strict=True)))


def _line(row: LearnedRow, **changes: str) -> str:
    buffer = io.StringIO()
    csv.DictWriter(buffer, fieldnames=LEARNED_COLUMNS).writerow({**row.to_csv(), **changes})
    return buffer.getvalue()


def test_resume_keeps_finished_rows_and_reruns_missing_and_stale_ones(
    learned_run, zero_policy, tmp_path, capsys, no_report
):
    out = tmp_path / "resumed"
    shutil.copytree(learned_run, out)
    path = out / LEARNED_NAME
    original = {r.key: r for r in _learned_rows(path)}
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    # Line 2 ran under another cap (stale), line 3 has a provenance edited by hand (not the
    # policy's), the last line was cut short by an interruption.
    stale, edited, cut = _parse(lines[1]), _parse(lines[2]), _parse(lines[-1])
    lines[1] = _line(stale, max_cycles=str(stale.max_cycles + 1))
    lines[2] = _line(edited, provenance='{"note": "edited by hand", "seed": 0}')
    lines[-1] = lines[-1][: len(lines[-1]) // 2]
    path.write_text("".join(lines), encoding="utf-8")
    argv = ["paper", "--quick", "--no-progress", "--resume", "--learned-dir", str(zero_policy),
            "--learned-targets", str(LEARNED_K)]  # fmt: skip
    capsys.readouterr()
    assert main([*argv, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "0 solves run" in printed
    assert "learned: 3 solves run, 9 resumed (12 rows" in printed
    assert "dropped 3 line(s) of the old learned.csv" in printed
    assert "line 2: run under other settings (max_cycles" in printed
    assert "line 3: run under other settings (provenance that is not the policy's)" in printed
    rows = _learned_rows(path)
    assert {r.key for r in rows} == set(original) and len(rows) == len(original)
    assert all(row.provenance == PROVENANCE for row in rows)
    for row in rows:
        old = original[row.key]
        if row.key in (stale.key, edited.key, cut.key):  # run again: the same solve
            assert (row.cycles, row.reached, row.final_error) == (
                old.cycles, old.reached, old.final_error,
            )  # fmt: skip
        else:
            assert row == old  # kept as it was, its time included
    # distribution.csv names no policy: its learned rows are run again (the same), the CCD and
    # iCCD units kept.
    assert "a learned row: run again (distribution.csv names no policy)" in printed
    assert "distribution: 0 of 2 sizes run, 2 resumed" in printed
    assert _study(out) == _study(learned_run)


def test_an_older_learned_csv_is_replaced_on_resume(learned_run, zero_policy, tmp_path, capsys,
                                                    no_report):  # fmt: skip
    out = tmp_path / "older"
    shutil.copytree(learned_run, out)
    old_line = ",".join(["learned", "sha256:0", "10", "10", "1", "True", "41", "0.005", "0.1",
                         "41", "ccd", "0.01", "100000", "{}"])  # fmt: skip
    (out / LEARNED_NAME).write_text(",".join(OLD_LEARNED_COLUMNS) + "\n" + old_line + "\n")
    argv = ["paper", "--quick", "--no-progress", "--resume", "--learned-dir", str(zero_policy),
            "--learned-targets", "0", "--out", str(out)]  # fmt: skip
    capsys.readouterr()
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "the format before the paths" in printed
    assert "learned: 12 solves run, 0 resumed (12 rows" in printed
    assert {r.key for r in _learned_rows(out / LEARNED_NAME)} == {
        r.key for r in _learned_rows(learned_run / LEARNED_NAME)
    }
    # --learned-targets 0: no learned study rows (those of the earlier run dropped).
    assert not any("learned" in key[0] for key in _study(out))


@pytest.mark.parametrize(("value", "word"), [("-1", "got '-1'"), ("x", "got 'x'")])
def test_a_bad_learned_targets_exits_2_before_any_work(value, word, tmp_path, capsys):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exit_info:
        main(["paper", "--quick", "--learned", "--learned-targets", value, "--out", str(out)])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "--learned-targets" in err and word in err
    assert not out.exists()


def test_the_paper_help_documents_learned_targets(capsys):
    with pytest.raises(SystemExit):
        main(["paper", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--learned-targets K" in text and "the first K random targets of each" in text
    assert "paths" in text.split("--learned ", 1)[1].split("--learned-dir", 1)[0]


@pytest.mark.parametrize("case", ["missing", "no_weights", "unsupported", "shipped", "foreign"])
def test_a_missing_or_unsupported_policy_exits_2_before_any_work(
    case, tmp_path, capsys, monkeypatch, zero_policy
):
    from baselines import learned
    from baselines.evaluation import runner

    def no_work(*args, **kwargs):
        raise AssertionError("work ran before the policy was checked")

    monkeypatch.setattr(runner, "solve_key", no_work)
    out = tmp_path / "out"
    argv = ["paper", "--quick", "--no-progress", "--out", str(out)]
    if case == "missing":
        argv += ["--learned-dir", str(tmp_path / "nowhere")]
        message = "does not exist"
    elif case == "no_weights":
        folder = tmp_path / "half"
        folder.mkdir()
        shutil.copy(zero_policy / learned.SETTINGS_FILE, folder)
        argv += ["--learned-dir", str(folder)]
        message = "no learned policy file"
    elif case == "unsupported":
        folder = _policy(tmp_path / "five", steps=(5.0,))
        argv += ["--learned-dir", str(folder)]
        message = "supports none of the grid's max steps (1, 10, 100 deg)"
    elif case == "shipped":
        monkeypatch.setattr(learned, "LEARNED_DIR", tmp_path)
        argv += ["--learned"]
        message = "no learned policy file"
    else:
        out.mkdir()
        (out / LEARNED_NAME).write_text("a,b\n1,2\n", encoding="utf-8")
        argv += ["--resume", "--learned-dir", str(zero_policy)]
        message = "is not a learned-policy file written by nlink-eval"
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    if case == "foreign":  # refused while the outputs were prepared, before any solve
        assert read_results(out / RESULTS_NAME) == ([], 0)
    else:  # refused before the output directory was touched
        assert not out.exists()


def test_a_policy_that_never_moves_runs_to_the_cap(tmp_path):
    frozen = _policy(tmp_path / "frozen", gain=-1.0)  # a = c (1 - 1) = 0: no joint moves
    grid = Grid(n_values=(6,), steps=(10.0,), cycles_per_link=40)
    suite = load_suite(grid, frozen)
    rows: list[LearnedRow] = []
    run_learned(suite, grid, suite.keys(), rows.append, threads=2)
    assert sorted(r.key for r in rows) == sorted(suite.keys())
    for row in rows:
        assert (row.reached, row.cycles, row.max_cycles) == (False, 240, 240)
        assert (row.joint_updates, row.extra, row.waypoints_reached) == (240, {"joint_moves": 0}, 0)
        if row.task == "point":
            assert row.final_error == pytest.approx(math.dist((6.0, 0.0), _point(row.index, 6)))
        assert row.violations() == []


def _point(index: int, n: int) -> tuple[float, float]:
    return ({1: n / 2, 2: 0.0, 3: -n / 2}[index], n / 2)


def test_an_impossible_row_is_refused_naming_the_rule():
    row = LearnedRow(
        method="learned", policy="sha256:0", task="point", index=1, max_step_deg=10.0,
        n_links=10, reached=False, cycles=5, final_error=1.0, time_s=0.0, joint_updates=5,
        position_updates=5, waypoints=1, waypoints_reached=0, schedule="ccd", error_limit=0.01,
        max_cycles=100000,
    )  # fmt: skip
    assert row.violations() == ["a row not reached must have run its cap"]
    with pytest.raises(ValueError, match="must have run its cap"):
        LearnedRow.from_csv(row.to_csv())
    path = dataclasses.replace(row, task="path", waypoints=3, cycles=100000, joint_updates=99)
    assert (
        path.violations()
        == [
            "position_updates must lie in [cycles, n_links cycles]",
            "joint_updates must equal cycles",
        ][::-1]
    )


def test_a_learned_directory_in_a_symlink_loop_is_named_as_one(tmp_path: Path) -> None:
    loop_a, loop_b = tmp_path / "loop_a", tmp_path / "loop_b"
    loop_a.symlink_to(loop_b)
    loop_b.symlink_to(loop_a)
    with pytest.raises(ValueError, match=r"learned policy directory '.*loop_a' is a symlink loop"):
        load_suite(QUICK_GRID, loop_a)


def test_rows_of_another_policy_are_kept_apart_on_resume(
    learned_run, zero_policy, tmp_path, capsys, no_report
):
    out = tmp_path / "other"
    shutil.copytree(learned_run, out)
    path = out / LEARNED_NAME
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    foreign = dataclasses.replace(_parse(lines[1]), policy="sha256:0123456789abcdef")
    lines[1] = _line(foreign)
    path.write_text("".join(lines), encoding="utf-8")
    argv = ["paper", "--quick", "--no-progress", "--resume", "--learned-dir", str(zero_policy),
            "--learned-targets", "0", "--out", str(out)]  # fmt: skip
    capsys.readouterr()
    assert main(argv) == 0
    assert "learned: 1 solves run, 11 resumed (12 rows" in capsys.readouterr().out
    rows = _learned_rows(path)
    assert foreign in rows and len(rows) == 13  # kept as it was, beside this policy's 12
