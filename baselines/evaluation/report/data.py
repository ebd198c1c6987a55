"""What the report's sections read: the rows and the paper's cells by key, and costs.

:class:`ReportData` indexes one run's rows (:class:`baselines.evaluation.results_csv.ResultRow`),
the paper's cells (:class:`baselines.evaluation.report.paper_data.PaperTime`) and the distribution
study's rows (:class:`baselines.evaluation.distribution.DistributionRow`) over a
:class:`baselines.evaluation.grid.Grid`; :func:`cost` and :class:`Tally` compare two solves cell by
cell.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from baselines.evaluation.distribution import DistKey, DistributionRow
from baselines.evaluation.grid import Grid
from baselines.evaluation.report.markdown import MISSING
from baselines.evaluation.report.paper_data import PaperTime
from baselines.evaluation.results_csv import Key, ResultRow, make_key
from chain_env.kinematics import forward_kinematics

__all__ = ["ReportData", "Tally", "chain", "cost", "paper_cost"]


class ReportData:
    """Index of the rows, the paper cells and the distribution study's rows by key."""

    def __init__(
        self,
        rows: Iterable[ResultRow],
        paper: Iterable[PaperTime],
        grid: Grid,
        distribution: Iterable[DistributionRow] = (),
    ) -> None:
        self.grid = grid
        self.rows: dict[Key, ResultRow] = {row.key: row for row in rows}
        self.paper: dict[Key, PaperTime] = {cell.key: cell for cell in paper}
        self.distribution: dict[DistKey, DistributionRow] = {}
        for row in distribution:
            self.distribution.setdefault(row.key, row)

    def targets_row(self, method: str, step: float, n: int) -> DistributionRow | None:
        """The distribution study's random-targets row of a cell, if there is one."""
        return self.distribution.get((method, "targets", 0, float(step), int(n)))

    def point_row(self, method: str, index: int, step: float, n: int) -> DistributionRow | None:
        """The distribution study's row of paper point ``index`` (percentile, sensitivity)."""
        return self.distribution.get((method, "sensitivity", int(index), float(step), int(n)))

    def row(self, method: str, task: str, index: int, step: float, n: int) -> ResultRow | None:
        """Our solve of the cell, if there is one."""
        return self.rows.get(make_key(method, task, index, step, n))

    def cell(self, method: str, task: str, index: int, step: float, n: int) -> PaperTime | None:
        """The paper's cell, if it has one."""
        return self.paper.get(make_key(method, task, index, step, n))

    def grid_cells(self, task: str) -> Iterable[tuple[int, float, int]]:
        """``(index, step, n)`` of every cell of the grid's tables."""
        for index in self.grid.indices:
            for step in self.grid.steps:
                for n in self.grid.n_values:
                    yield index, step, n

    def shape_rows(self) -> dict[tuple[str, float], ResultRow]:
        """The shape study's rows by ``(method, step)``."""
        grid = self.grid
        found: dict[tuple[str, float], ResultRow] = {}
        for method in grid.shape_methods:
            for step in grid.shape_steps:
                row = self.row(method, "shape", grid.shape_index, step, grid.shape_n)
                if row is not None:
                    found[(method, float(step))] = row
        return found


def chain(row: ResultRow) -> np.ndarray:
    """The joint positions of a row's final chain, shape ``(n + 1, 2)``.

    Raises:
        ValueError: If the row has no joint angles (only shape rows store ``q``).
    """
    if row.q is None:
        raise ValueError(f"row {row.key} has no joint angles (only shape rows store q)")
    return forward_kinematics(np.asarray(row.q, dtype=np.float64))


def cost(row: ResultRow | None, metric: str) -> float | None:
    """A solve's cost in ``metric``; infinite when not reached, ``None`` when missing."""
    if row is None:
        return None
    return float(getattr(row, metric)) if row.reached else math.inf


def paper_cost(cell: PaperTime | None) -> float | None:
    """The paper's time of a cell; infinite when not reached, ``None`` when missing."""
    if cell is None:
        return None
    return cell.time_s if cell.reached else math.inf


@dataclass
class Tally:
    """Cells won by a first method, by a second, and tied."""

    first: int = 0
    second: int = 0
    tie: int = 0

    @property
    def total(self) -> int:
        """Cells counted."""
        return self.first + self.second + self.tie

    def add(self, a: float | None, b: float | None) -> None:
        """Count one cell of costs ``a`` (first) and ``b`` (second); skip a missing one."""
        if a is None or b is None:
            return
        if a < b:
            self.first += 1
        elif b < a:
            self.second += 1
        else:  # equal costs, or both not reached
            self.tie += 1

    def cell(self) -> str:
        """``"first / second / tie"``, or :data:`MISSING` when nothing was counted."""
        return f"{self.first} / {self.second} / {self.tie}" if self.total else MISSING
