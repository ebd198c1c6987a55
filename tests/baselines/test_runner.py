"""Running the grid: resume, the fresh start of ``results.csv``, the worker pool."""

from __future__ import annotations

import csv
import shutil
from dataclasses import replace

import pytest

from baselines.grid import QUICK_GRID
from baselines.results_csv import CSV_COLUMNS, ResultRow, read_results
from baselines.runner import RESULTS_NAME, prepare_results, run_paper, solve_key
from baselines.solve import solve


def _rows(path) -> list[ResultRow]:
    rows, dropped = read_results(path)
    assert dropped == 0
    return rows


def test_resume_completes_a_truncated_csv_without_duplicates(quick_run, tmp_path):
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


def test_workers_pool_gives_the_same_rows_as_one_process(tmp_path):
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
