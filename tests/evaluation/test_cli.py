"""``nlink-eval``: the paper command end to end (quick grid), bad arguments, entry points."""

from __future__ import annotations

import csv
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from baselines.evaluation.cli import main
from baselines.evaluation.grid import QUICK_GRID, Grid
from baselines.evaluation.results_csv import CSV_COLUMNS, ResultRow, read_results, write_results
from baselines.evaluation.runner import RESULTS_NAME, output_lock
from baselines.solve import solve

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
REPO = Path(__file__).resolve().parents[2]
LABELS = {"ccd": "CCD", "iccd": "iCCD"}


def _rows(path: Path) -> list[ResultRow]:
    rows, dropped = read_results(path)
    assert dropped == 0
    return rows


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
    assert len(figures) == 9  # Fig. 2-8 (7 files), the comparators, the distribution
    for figure in figures:
        data = figure.read_bytes()
        assert data.startswith(PNG_SIGNATURE) and len(data) > 5000
        assert f"(figures/{figure.name})" in report  # linked from the report
    shapes = [r for r in rows if r.task == "shape"]
    assert len(shapes) == 6 and all(r.q is not None and len(r.q) == 20 for r in shapes)


def test_resume_flag_on_a_complete_run_solves_nothing(quick_run, tmp_path, capsys, no_report):
    out = tmp_path / "again"
    shutil.copytree(quick_run, out)
    before = (out / RESULTS_NAME).read_bytes()
    assert main(["paper", "--quick", "--resume", "--no-progress", "--out", str(out)]) == 0
    assert f"0 solves run, {len(QUICK_GRID.keys())} resumed" in capsys.readouterr().out
    assert (out / RESULTS_NAME).read_bytes() == before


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


def _run_module(module: str, *argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", module, *argv],
        capture_output=True, text=True, cwd=REPO, timeout=120, check=False,
    )  # fmt: skip


@pytest.mark.subprocess
def test_module_entry_point_and_help():
    for argv, words in (
        ([], ["paper", "policies"]),
        (["paper"], ["--resume", "REPLACED", "--workers", "results/paper"]),
        (["policies"], ["--ppo", "unpickled", "--action-mode"]),
    ):
        done = _run_module("baselines.evaluation.cli", *argv, "--help")
        assert done.returncode == 0, done.stderr
        for word in words:
            assert word in done.stdout
    bad = _run_module("baselines.evaluation.cli", "paper", "--workers", "0")
    assert bad.returncode == 2 and "--workers" in bad.stderr


# --- hardening: the lock, output paths, --workers, --ppo zips -----------------------------

SMALL = Grid(n_values=(4,), steps=(10.0,), indices=(1,), comparators=(), shape_n=4,
             shape_steps=(90.0,))  # fmt: skip


@pytest.fixture
def small_quick(monkeypatch):
    """``--quick`` runs a 6-solve grid, on one core."""
    from baselines import cores
    from baselines.evaluation import runner

    monkeypatch.setattr(runner, "QUICK_GRID", SMALL)
    monkeypatch.setattr(cores, "available_cores", lambda: 1)
    monkeypatch.setattr(runner, "available_cores", lambda: 1)


def test_a_second_writer_exits_2_naming_the_directory(tmp_path, capsys, small_quick):
    out = tmp_path / "busy"
    out.mkdir()
    with output_lock(out):
        for extra in ([], ["--resume"]):
            assert main(["paper", "--quick", "--no-progress", *extra, "--out", str(out)]) == 2
            err = capsys.readouterr().err
            assert str(out) in err and "in use by another nlink-eval run" in err
    assert not (out / RESULTS_NAME).exists()


@pytest.mark.slow
def test_absurd_workers_are_capped_with_a_warning_not_a_traceback(
    tmp_path, capsys, small_quick, no_report
):
    out = tmp_path / "many"
    argv = ["paper", "--quick", "--no-progress", "--workers", "99999999999999999999"]
    assert main([*argv, "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "warning: workers=99999999999999999999 exceeds the 1 CPU core(s)" in captured.err
    assert "Traceback" not in captured.err
    assert f"{len(SMALL.keys())} solves run" in captured.out


@pytest.mark.slow
def test_rows_lost_to_another_writer_exit_1_and_are_not_reported(
    tmp_path, capsys, small_quick, monkeypatch, no_report
):
    from baselines.evaluation import runner

    real, out = runner.solve_key, tmp_path / "lost"

    def replacing(key, *args):
        if key == SMALL.keys()[0]:
            write_results(out / RESULTS_NAME, [])  # another writer replaces the file
        return real(key, *args)

    monkeypatch.setattr(runner, "solve_key", replacing)
    assert main(["paper", "--quick", "--no-progress", "--out", str(out)]) == 1
    captured = capsys.readouterr()
    assert "0 solves run" in captured.out
    assert f"{len(SMALL.keys())} of the {len(SMALL.keys())} rows this run wrote" in captured.err


@pytest.mark.parametrize("command", ["paper", "policies"])
def test_unwritable_out_paths_exit_2_before_any_work(command, tmp_path, capsys, monkeypatch):
    from baselines.evaluation import policy_eval, runner

    def no_work(*args, **kwargs):
        raise AssertionError("work ran before the output was checked")

    monkeypatch.setattr(runner, "solve_key", no_work)
    monkeypatch.setattr(policy_eval, "run_episodes", no_work)
    a_file = tmp_path / "afile"
    a_file.write_text("x", encoding="utf-8")
    argv = {"paper": ["paper", "--quick", "--no-progress"],
            "policies": ["policies", "--n-links", "3", "--max-step-deg", "10", "--episodes", "1",
                         "--seed", "0"]}[command]  # fmt: skip
    for out in (a_file, a_file / "sub", Path("/proc/nlink-eval-test"), Path("/sys/nlink-eval")):
        with pytest.raises(SystemExit) as exit_info:
            main([*argv, "--out", str(out)])
        assert exit_info.value.code == 2
        err = capsys.readouterr().err
        assert str(out) in err and "Traceback" not in err


def _zip(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return path


def test_a_ppo_file_that_is_not_an_sb3_zip_exits_2_before_the_episodes(tmp_path, capsys,
                                                                        monkeypatch):  # fmt: skip
    from baselines.evaluation import policy_eval

    def no_episodes(*args, **kwargs):
        raise AssertionError("episodes ran before the model was checked")

    monkeypatch.setattr(policy_eval, "run_episodes", no_episodes)
    not_zip = tmp_path / "bytes.zip"
    not_zip.write_bytes(b"not a zip at all")
    cases = {
        _zip(tmp_path / "empty.zip", {"hello.txt": b"hi"}): "no data and no policy.pth",
        _zip(tmp_path / "nopolicy.zip", {"data": b"{}"}): "no policy.pth",
        _zip(tmp_path / "badjson.zip", {"data": b"{", "policy.pth": b""}): "not a JSON object",
        not_zip: "not a stable-baselines3 model zip",
    }
    for model, words in cases.items():
        with pytest.raises(SystemExit) as exit_info:
            main(["policies", "--n-links", "3", "--max-step-deg", "10", "--episodes", "1",
                  "--seed", "0", "--ppo", str(model), "--out", str(tmp_path / "out")])  # fmt: skip
        assert exit_info.value.code == 2
        err = capsys.readouterr().err
        assert str(model) in err and words in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_a_zip_that_sb3_cannot_load_exits_2(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    model = _zip(tmp_path / "broken.zip", {"data": b"{}", "policy.pth": b"not torch"})
    with pytest.raises(SystemExit) as exit_info:
        main(["policies", "--n-links", "3", "--max-step-deg", "10", "--episodes", "1",
              "--seed", "0", "--ppo", str(model), "--out", str(tmp_path / "out")])  # fmt: skip
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "could not be loaded" in err and str(model) in err
