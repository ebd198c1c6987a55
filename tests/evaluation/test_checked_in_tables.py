"""The checked-in table of the report tests is what the solvers give today.

``data/tiny_results.csv`` holds every solve of the tiny grid (``conftest.TINY``); the report
tests read it instead of solving. This test solves the grid again and compares every column
but ``time_s``. After a deliberate change of a solver, rewrite the table with::

    python -c "from tests.evaluation.conftest import TINY_RESULTS, solve_tiny; \\
    from baselines.evaluation.results_csv import write_results; \\
    write_results(TINY_RESULTS, solve_tiny())"
"""

from __future__ import annotations

import dataclasses

import pytest

from baselines.evaluation.results_csv import ResultRow
from tests.evaluation.conftest import solve_tiny


def _untimed(row: ResultRow) -> ResultRow:
    return dataclasses.replace(row, time_s=0.0)


@pytest.mark.slow
def test_the_tiny_table_is_a_fresh_solve_of_the_tiny_grid(tiny_rows: list[ResultRow]) -> None:
    fresh = solve_tiny()
    assert [row.key for row in fresh] == [row.key for row in tiny_rows]
    for now, checked_in in zip(fresh, tiny_rows, strict=True):
        assert _untimed(now) == _untimed(checked_in), now.key
