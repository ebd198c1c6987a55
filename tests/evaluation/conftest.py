"""Fixtures shared by the tests of the evaluation: the rows of a tiny grid, a quick run.

The tiny grid's rows are read from ``data/tiny_results.csv``, written once from real solves
(:func:`solve_tiny`); ``test_checked_in_tables.py`` (marked slow) solves them again and compares,
so the report tests, which only format rows, run on the table without a solve.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from baselines.evaluation.grid import Grid
from baselines.evaluation.results_csv import ResultRow, read_results

DATA = Path(__file__).resolve().parent / "data"
TINY_RESULTS = DATA / "tiny_results.csv"
"""Every solve of :data:`TINY` (:func:`solve_tiny`), as ``results.csv`` holds them."""

TINY = Grid(
    n_values=(10, 20),
    steps=(1.0, 100.0),
    indices=(1, 3),
    comparators=("dls",),
    shape_n=12,
    shape_steps=(1.0, 90.0, 180.0),
)


@pytest.fixture(scope="session")
def tiny_grid() -> Grid:
    """Two sizes, two steps, two points, one comparator and a 12-link shape study."""
    return TINY


def solve_tiny() -> list[ResultRow]:
    """Every solve of :data:`TINY`, run for real (what :data:`TINY_RESULTS` holds)."""
    from baselines.evaluation.runner import solve_key

    return [solve_key(key) for key in TINY.keys()]


@pytest.fixture(scope="session")
def tiny_rows() -> list[ResultRow]:
    """Every solve of :data:`TINY`, read from :data:`TINY_RESULTS`."""
    rows, dropped = read_results(TINY_RESULTS)
    assert dropped == 0 and [row.key for row in rows] == list(TINY.keys())
    return rows


@pytest.fixture(scope="session")
def quick_run(tmp_path_factory) -> Path:
    """The output directory of ``nlink-eval paper --quick`` (do not modify it; copy it)."""
    from baselines.evaluation.cli import main

    out = tmp_path_factory.mktemp("paper") / "quick"
    assert main(["paper", "--quick", "--no-progress", "--out", str(out)]) == 0
    return out


@pytest.fixture
def no_report(monkeypatch):
    """``run_paper`` writes no report and draws no figure (tested elsewhere): for the tests of
    rows, resumes and locks, whose runs then take a second instead of several."""
    from baselines.evaluation import runner

    def write_report(
        out_dir, rows, grid, run_info=None, distribution=None, drawn=None, learned=None
    ):
        return Path(out_dir) / "report.md", {}

    monkeypatch.setattr(runner, "write_report", write_report)
    monkeypatch.setattr(runner, "paper_figures", lambda out_dir, rows, grid: {})
