"""Running the grid: resume, the fresh start of ``results.csv``, the worker pool."""

from __future__ import annotations

import csv
import io
import os
import re
import shutil
from dataclasses import replace
from pathlib import Path

import pytest

from baselines.evaluation.grid import QUICK_GRID, Grid
from baselines.evaluation.results_csv import CSV_COLUMNS, ResultRow, read_results, write_results
from baselines.evaluation.runner import (
    RESULTS_NAME,
    OutputBusyError,
    output_lock,
    prepare_output_dir,
    prepare_results,
    run_paper,
    solve_key,
)
from baselines.solve import solve


def _rows(path) -> list[ResultRow]:
    rows, dropped = read_results(path)
    assert dropped == 0
    return rows


def test_resume_completes_a_truncated_csv_without_duplicates(quick_run, tmp_path, no_report):
    out = tmp_path / "resumed"
    shutil.copytree(quick_run, out)
    results = out / RESULTS_NAME
    original = {r.key: r for r in _rows(results)}
    lines = results.read_text(encoding="utf-8").splitlines(keepends=True)
    kept = 1 + 40
    # An interrupted run: 40 whole rows and one cut in the middle.
    results.write_text("".join(lines[:kept]) + lines[kept][: len(lines[kept]) // 2], "utf-8")
    run = run_paper(out, quick=True, resume=True, progress=False)
    assert (run.resumed, run.computed, run.dropped) == (40, len(QUICK_GRID.keys()) - 40, 1)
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
    again = run_paper(out, quick=True, resume=True, progress=False)
    assert (again.computed, again.resumed, again.dropped) == (0, len(QUICK_GRID.keys()), 0)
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


def test_solve_key_runs_the_named_solve_and_refuses_an_unknown_task():
    row = solve_key(("iccd", "shape", 2, 90.0, 6))
    direct = solve("iccd", 6, 2, 90.0)
    assert (row.cycles, row.reached, row.q) == (direct.cycles, direct.reached, tuple(direct.q))
    assert solve_key(("iccd", "point", 2, 90.0, 6)).q is None  # only shape rows keep q
    with pytest.raises(ValueError, match="task"):
        solve_key(("ccd", "circle", 1, 10.0, 5))


def test_run_paper_refuses_bad_workers(tmp_path):
    for workers in (0, 1.5, True):
        with pytest.raises(ValueError, match="workers"):
            run_paper(tmp_path, workers=workers, progress=False)  # type: ignore[arg-type]


@pytest.mark.pool
def test_workers_pool_gives_the_same_rows_as_one_process(tmp_path, no_report):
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


# --- hardening: resume validation, the lock, the output checks, the workers cap -------------

SMALL = Grid(n_values=(4,), steps=(10.0,), indices=(1,), comparators=(), shape_n=4,
             shape_steps=(90.0,))  # fmt: skip


def _no_time(row: ResultRow) -> ResultRow:
    return replace(row, time_s=0.0)


def test_resume_recomputes_impossible_rows_and_keeps_every_good_row(quick_run, tmp_path, no_report):
    out = tmp_path / "resumed"
    shutil.copytree(quick_run, out)
    results = out / RESULTS_NAME
    original = {r.key: r for r in _rows(results)}
    lines = results.read_text(encoding="utf-8").splitlines(keepends=True)

    def edit(number: int, **changes: str) -> str:
        record = next(csv.DictReader([lines[0], lines[number]]))
        buffer = io.StringIO()
        csv.DictWriter(buffer, fieldnames=CSV_COLUMNS).writerow({**record, **changes})
        return buffer.getvalue()

    def key_of(number: int):
        return ResultRow.from_csv(next(csv.DictReader([lines[0], lines[number]]))).key

    broken = {
        5: {"cycles": "-5"},
        10: {"time_s": "nan"},
        15: {"final_error": "inf"},
        20: {"final_error": "0.02"},  # reached, with an error over the limit
        25: {"extra": '{"pad": "' + "x" * 200_000 + '"}', "q": "0 0"},  # over 128 KiB
        30: {"error_limit": "0.05"},
    }  # possible, but not the grid's error limit
    recomputed = {key_of(n) for n in broken}
    for number, changes in broken.items():
        lines[number] = edit(number, **changes)
    lines.insert(40, lines[41])  # a duplicate of a good row
    results.write_text("".join(lines), encoding="utf-8")
    run = run_paper(out, quick=True, resume=True, progress=False)
    total = len(QUICK_GRID.keys())
    assert (run.computed, run.resumed, run.dropped) == (6, total - 6, 7)
    assert len(run.dropped_lines) == 7 and "second row" in run.dropped_lines[-1]
    rows = _rows(results)
    assert sorted(r.key for r in rows) == sorted(QUICK_GRID.keys())
    for row in rows:
        if row.key in recomputed:
            assert _no_time(row) == _no_time(original[row.key])
        else:
            assert row == original[row.key]  # kept as it was, its time included
    # The report was written from the rows read back: all of them possible.
    assert sorted(run.rows, key=lambda r: r.key) == sorted(rows, key=lambda r: r.key)
    assert all(row.violations() == [] for row in run.rows)


@pytest.mark.slow
def test_a_second_writer_is_refused_while_the_lock_is_held(tmp_path, no_report):
    out = tmp_path / "locked"
    out.mkdir()
    with output_lock(out), pytest.raises(OutputBusyError, match=re.escape(str(out))):
        run_paper(out, grid=SMALL, progress=False)
    assert not (out / RESULTS_NAME).exists()  # refused before it touched results.csv
    run = run_paper(out, grid=SMALL, progress=False)  # the lock was released
    assert run.computed == len(SMALL.keys())
    with output_lock(out):  # and the run released it too
        pass


@pytest.mark.slow
def test_rows_lost_to_another_writer_are_not_counted_as_written(tmp_path, monkeypatch, no_report):
    # Another process replaces results.csv during the run: this run's rows go to the old file.
    from baselines.evaluation import runner

    real = runner.solve_key
    out = tmp_path / "lost"

    def replacing(key, *args):
        if key == SMALL.keys()[0]:
            write_results(out / RESULTS_NAME, [])  # a new inode, as another run would write
        return real(key, *args)

    monkeypatch.setattr(runner, "solve_key", replacing)
    run = run_paper(out, grid=SMALL, progress=False)
    assert (run.computed, run.lost, run.rows) == (0, len(SMALL.keys()), ())
    assert _rows(out / RESULTS_NAME) == []


@pytest.mark.slow
def test_workers_are_capped_at_the_available_cores(tmp_path, monkeypatch, no_report):

    from baselines import cores

    count = cores.available_cores()
    assert 1 <= count <= (os.cpu_count() or 1)
    monkeypatch.setattr(cores, "available_cores", lambda: 1)
    for workers in (2, 10**20):
        with pytest.warns(UserWarning, match="exceeds the 1 CPU core"):
            run = run_paper(tmp_path / str(workers), grid=SMALL, workers=workers, progress=False)
        assert run.workers == 1 and run.computed == len(SMALL.keys())


def test_output_paths_are_checked_before_any_solve(tmp_path, monkeypatch):
    from baselines.evaluation import runner

    def no_solve(*args, **kwargs):
        raise AssertionError("a solve ran before the output was checked")

    monkeypatch.setattr(runner, "solve_key", no_solve)
    a_file = tmp_path / "afile"
    a_file.write_text("x", encoding="utf-8")
    report_dir = tmp_path / "report_dir"
    (report_dir / "report.md").mkdir(parents=True)
    figures_file = tmp_path / "figures_file"
    figures_file.mkdir()
    (figures_file / "figures").write_text("x", encoding="utf-8")
    for out, words in (
        (a_file, "not a directory"),
        (a_file / "sub", "cannot create"),
        (Path("/proc/nlink-eval-test/out"), "cannot create"),
        (report_dir, "report.md"),
        (figures_file, "figures"),
    ):
        with pytest.raises(ValueError, match=re.escape(str(out))) as info:
            run_paper(out, grid=SMALL, progress=False)
        assert words in str(info.value)


def test_a_read_only_output_directory_is_refused(tmp_path):
    read_only = tmp_path / "read_only"
    read_only.mkdir()
    read_only.chmod(0o500)
    try:
        if os.access(read_only, os.W_OK):  # root writes anyway: nothing to refuse
            pytest.skip("running as root: a read-only directory is writable")
        with pytest.raises(ValueError, match="cannot write to"):
            prepare_output_dir(read_only)
    finally:
        read_only.chmod(0o700)
