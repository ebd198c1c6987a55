"""The distribution study of ``nlink-eval paper``: cycles over random targets, and sensitivity.

The paper reports one count per cell (method, max step, n, point), but a cell's count is
chaotic: at n = 100, point 1, 10°, CCD takes 706 to 901 cycles when the target moves by 1e-12.
This study puts each of the paper's cells in a distribution:

* **Random targets.** For each size ``n`` of the grid, ``grid.targets`` targets uniform (in
  area) over the reachable disc (:func:`chain_env.task.sample_targets`), drawn from
  ``numpy.random.default_rng([grid.seed, n])`` (:func:`cell_targets`): every method and every
  max step sees the same targets at a given ``n``, so the methods compare target by target.
  Each is solved from the straight chain under the grid's error limit and cap, through
  :func:`baselines.batch.solve_batch`.
* **Where the paper's point falls.** Each paper point of the grid is solved in the same batch;
  its percentile among the targets' cycles is the mid-rank :func:`percentile_of`.
* **Sensitivity.** Each paper point moved by ``grid.sensitivity_radius`` (link lengths) in
  ``grid.sensitivity_directions`` directions uniform in angle, drawn from
  ``default_rng([grid.seed, n, index])`` (:func:`moved_points`): the spread of its cycles.

Cycles of a sample that is not reached (the cap, normally) enter every statistic as they
are: the statistics describe the censored distribution, and the success rate stands beside
them. Percentiles are numpy's linear interpolation.

One unit of work is one size ``n`` (:meth:`baselines.evaluation.grid.Grid.distribution_cells` gives
them as ``(step, n)`` cells; a unit is every step and method at one ``n``): one batch per method and
step, each of ``K + |indices| (1 + D)`` targets. Its rows (:class:`DistributionRow`: one
``"targets"`` row per method and step, one ``"sensitivity"`` row per paper point besides) are
appended to ``distribution.csv`` and flushed when the unit is done (an interrupted run loses
at most the unit in progress). :func:`prepare_distribution` applies ``results.csv``'s resume
rules; a unit any of whose rows is missing or stale is run again whole. The learned policy's
rows (:mod:`baselines.evaluation.learned_study`) are built by the same :func:`cell_rows`.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import numpy.typing as npt

from baselines.evaluation.csv_fields import (
    NON_NEGATIVE,
    POSITIVE,
    STEP,
    Bounds,
    Choice,
)
from baselines.evaluation.grid import Grid
from baselines.evaluation.table import Resumed, Table
from chain_env.kinematics import forward_kinematics
from chain_env.task import paper_point, sample_targets

__all__ = [
    "DISTRIBUTION",
    "DISTRIBUTION_COLUMNS",
    "DISTRIBUTION_NAME",
    "DISTRIBUTION_RULES",
    "STUDIES",
    "DistKey",
    "DistributionRow",
    "Sample",
    "batch_targets",
    "cell_rows",
    "cell_targets",
    "expected_keys",
    "moved_points",
    "percentile_of",
    "prepare_distribution",
    "read_distribution",
    "run_unit",
    "scan_distribution",
    "stale_reason",
    "units",
    "write_distribution",
]

DISTRIBUTION_NAME = "distribution.csv"
STUDIES: tuple[str, ...] = ("targets", "sensitivity")

DistKey = tuple[str, str, int, float, int]
"""``(method, study, index, max_step_deg, n_links)``: one row of ``distribution.csv``."""


def _key(method: str, study: str, index: int, step: float, n_links: int) -> DistKey:
    return (str(method), str(study), int(index), float(step), int(n_links))


# ---------------------------------------------------------------------------------------------
# The schema
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DistributionRow:
    """One row of ``distribution.csv``: a sample of solves of one cell, summarised.

    A ``"targets"`` row (``index`` 0, ``radius`` 0) summarises the ``samples`` random targets
    of its cell (method, max step, n); a ``"sensitivity"`` row summarises paper point
    ``index`` moved by ``radius`` in ``samples`` directions, and holds the unmoved point's
    cycles and its percentile among the cell's random targets. Every count statistic is over
    all samples, the not reached ones at their cycles (the cap): the censored distribution.

    Attributes:
        method: ``"ccd"`` or ``"iccd"`` (any method of the grid).
        study: ``"targets"`` or ``"sensitivity"``.
        index: 0 on a targets row, the paper point (1-3) on a sensitivity row.
        max_step_deg: The max step [deg].
        n_links: Number of unit links.
        seed: The study's seed (targets from ``default_rng([seed, n])``, directions from
            ``default_rng([seed, n, index])``).
        samples: Random targets (targets row) or directions (sensitivity row).
        radius: 0 on a targets row; how far the point was moved [link lengths] otherwise.
        error_limit: The error limit of every solve.
        max_cycles: The cap of every solve.
        reached: Samples reached.
        success_rate: ``reached / samples``.
        cycles_min: Fewest cycles of a sample.
        cycles_p25: 25th percentile of the cycles (linear interpolation).
        cycles_median: Median of the cycles.
        cycles_p75: 75th percentile of the cycles.
        cycles_p90: 90th percentile of the cycles.
        cycles_max: Most cycles of a sample.
        updates_median: Median of the position updates (the paper's cost model).
        bend_median: Median total bend of the final chains [rad] (``sum |q_i|``, ``i >= 1``).
        shape_shift: Targets rows at a step other than the grid's smallest: the median over the
            targets of the mean distance between corresponding joints of this step's final
            chain and the smallest step's, over ``L``; else empty.
        wins_cycles: Targets rows, with more than one method: targets on which this method
            reached in fewer cycles than every other method of the grid (a target not reached
            costs infinity); else empty.
        wins_updates: The same in position updates.
        point_cycles: Sensitivity rows: cycles of the unmoved paper point; else empty.
        point_reached: Sensitivity rows: the unmoved point was reached; else empty.
        point_percentile: Sensitivity rows: the unmoved point's mid-rank percentile among the
            cell's random targets (:func:`percentile_of`), 0-100; else empty.
        differ: Sensitivity rows: moved samples whose cycles differ from ``point_cycles``.
    """

    method: str
    study: Annotated[str, Choice(STUDIES)]
    index: Annotated[int, Bounds(0, 3)]
    max_step_deg: Annotated[float, STEP, POSITIVE]
    n_links: Annotated[int, Bounds(1)]
    seed: Annotated[int, NON_NEGATIVE]
    samples: Annotated[int, Bounds(1)]
    radius: Annotated[float, NON_NEGATIVE]
    error_limit: Annotated[float, POSITIVE]
    max_cycles: Annotated[int, NON_NEGATIVE]
    reached: Annotated[int, NON_NEGATIVE]
    success_rate: Annotated[float, Bounds(0.0, 1.0)]
    cycles_min: Annotated[int, NON_NEGATIVE]
    cycles_p25: Annotated[float, NON_NEGATIVE]
    cycles_median: Annotated[float, NON_NEGATIVE]
    cycles_p75: Annotated[float, NON_NEGATIVE]
    cycles_p90: Annotated[float, NON_NEGATIVE]
    cycles_max: Annotated[int, NON_NEGATIVE]
    updates_median: Annotated[float, NON_NEGATIVE]
    bend_median: Annotated[float, NON_NEGATIVE]
    shape_shift: Annotated[float | None, NON_NEGATIVE] = None
    wins_cycles: Annotated[int | None, NON_NEGATIVE] = None
    wins_updates: Annotated[int | None, NON_NEGATIVE] = None
    point_cycles: Annotated[int | None, NON_NEGATIVE] = None
    point_reached: bool | None = None
    point_percentile: Annotated[float | None, Bounds(0.0, 100.0)] = None
    differ: Annotated[int | None, NON_NEGATIVE] = None

    @property
    def key(self) -> DistKey:
        """``(method, study, index, max_step_deg, n_links)``."""
        return _key(self.method, self.study, self.index, self.max_step_deg, self.n_links)

    @property
    def cycles_iqr(self) -> float:
        """The interquartile range of the cycles, ``p75 - p25``."""
        return self.cycles_p75 - self.cycles_p25

    def to_csv(self) -> dict[str, str]:
        """The row as CSV strings keyed by :data:`DISTRIBUTION_COLUMNS`."""
        return DISTRIBUTION.to_csv(self)

    def violations(self) -> list[str]:
        """The schema's rules this row breaks (none for a row the study wrote).

        Each field's type rule and :class:`~baselines.evaluation.csv_fields.Bounds` first, then
        every rule of :data:`DISTRIBUTION_RULES` that fails, by its description.
        """
        return DISTRIBUTION.violations(self)

    @classmethod
    def from_csv(
        cls, record: Mapping[str, str | None], *, validate: bool = True
    ) -> DistributionRow:
        """Parse one CSV record (as :class:`csv.DictReader` gives it).

        Raises:
            ValueError: On a missing column or a value that does not parse, naming it, or (with
                ``validate``) a value the schema rules out, naming the rule.
        """
        return DISTRIBUTION.from_csv(record, validate)  # type: ignore[arg-type]


_POINT_FIELDS = ("point_cycles", "point_reached", "point_percentile", "differ")
_TARGET_FIELDS = ("shape_shift", "wins_cycles", "wins_updates")


def _kind_fits(row: DistributionRow) -> bool:
    if row.study == "targets":
        return row.index == 0 and row.radius == 0.0
    return row.index >= 1 and row.radius > 0.0


def _columns_fit(row: DistributionRow) -> bool:
    point = [getattr(row, name) is not None for name in _POINT_FIELDS]
    if row.study == "sensitivity":
        return all(point) and all(getattr(row, name) is None for name in _TARGET_FIELDS)
    return not any(point)


def _ordered(row: DistributionRow) -> bool:
    chain = (
        row.cycles_min, row.cycles_p25, row.cycles_median, row.cycles_p75, row.cycles_p90,
        row.cycles_max, row.max_cycles,
    )  # fmt: skip
    return all(a <= b for a, b in itertools.pairwise(chain))


def _at_most_samples(row: DistributionRow) -> bool:
    counts = (row.reached, row.wins_cycles, row.wins_updates, row.differ)
    return all(count is None or count <= row.samples for count in counts)


DISTRIBUTION_RULES: tuple[tuple[str, Callable[[DistributionRow], bool]], ...] = (
    (
        "a targets row must have index 0 and radius 0, a sensitivity row an index 1-3 and a "
        "radius > 0",
        _kind_fits,
    ),
    (
        "the point columns must be filled on a sensitivity row and empty on a targets row, "
        "shape_shift and the wins empty on a sensitivity row",
        _columns_fit,
    ),
    ("reached, the wins and differ must be <= samples", _at_most_samples),
    ("success_rate must be reached / samples", lambda r: r.success_rate == r.reached / r.samples),
    (
        "cycles_min <= p25 <= median <= p75 <= p90 <= cycles_max <= max_cycles must hold",
        _ordered,
    ),
    (
        "point_cycles must be <= max_cycles",
        lambda r: r.point_cycles is None or r.point_cycles <= r.max_cycles,
    ),
)
"""The rules between fields of :class:`DistributionRow`: ``(description, holds(row))``."""

DISTRIBUTION: Table[DistributionRow] = Table(
    DistributionRow, kind="distribution file", rules=DISTRIBUTION_RULES
)
"""The table of the file (:class:`baselines.evaluation.table.Table`)."""

DISTRIBUTION_COLUMNS: tuple[str, ...] = DISTRIBUTION.columns
"""The columns: the fields of :class:`DistributionRow`, in order."""


# The file's reading and writing are its table's (:class:`~baselines.evaluation.table.Table`).
scan_distribution = DISTRIBUTION.scan
"""Read ``distribution.csv`` line by line: ``(line number, row)`` kept, the lines dropped."""
read_distribution = DISTRIBUTION.read
"""The complete, possible rows of ``distribution.csv`` and the number of lines dropped."""
write_distribution = DISTRIBUTION.write
"""Write ``distribution.csv`` whole (header and rows), atomically."""


# ---------------------------------------------------------------------------------------------
# What a grid's study covers, and its settings
# ---------------------------------------------------------------------------------------------


def units(grid: Grid) -> list[int]:
    """The study's units of work: the sizes ``n`` of the grid (none if ``grid.targets`` is 0)."""
    return sorted({n for _, n in grid.distribution_cells()}, key=list(grid.n_values).index)


def expected_keys(grid: Grid, n_links: int) -> list[DistKey]:
    """The rows one unit (size ``n_links``) writes, in order."""
    return [
        _key(method, study, index, step, n_links)
        for step in grid.steps
        for method in grid.methods
        for study, index in (("targets", 0), *(("sensitivity", i) for i in grid.indices))
    ]


def stale_reason(row: DistributionRow, grid: Grid) -> str | None:
    """Why a row of one of ``grid``'s units was not run under the grid's settings, if it was not."""
    targets = row.study == "targets"
    expected = {
        "seed": grid.seed,
        "samples": grid.targets if targets else grid.sensitivity_directions,
        "radius": 0.0 if targets else grid.sensitivity_radius,
        "error_limit": grid.error_limit,
        "max_cycles": grid.cap(row.n_links),
    }
    for name, value in expected.items():
        if getattr(row, name) != value:
            return f"{name} {getattr(row, name)!r}, the grid's is {value!r}"
    paired = len(grid.methods) > 1
    if targets and (row.wins_cycles is not None) != paired:
        return "its wins were counted against other methods than the grid's"
    return None


def prepare_distribution(
    path: str | Path, resume: bool, grid: Grid, redo: str | None = None
) -> tuple[dict[DistKey, DistributionRow], list[str]]:
    """Start ``distribution.csv``: fresh (replacing any old file) or resumed.

    With ``resume`` the rows of an existing file are kept when they parse and are possible
    (the first of duplicate keys), and a unit (a size ``n`` of the grid's study) is kept only
    when every row it writes is there and ran under the grid's settings (:func:`stale_reason`):
    the rows of any other unit of the grid are dropped, so that it runs again whole. Rows
    outside the grid's study are kept, but those of method ``redo`` or ``"<method>@<redo>"``
    (run again). The file is rewritten with the kept rows.

    Returns:
        The kept rows by key, and one note per line dropped (``"line 7: ..."``).

    Raises:
        ValueError: If ``path`` is a directory, or (with ``resume``) an existing file is not
            one that ``nlink-eval`` wrote.
    """

    def drop_partial_units(resumed: Resumed[DistributionRow]) -> None:
        # A unit is kept whole or run again whole: its rows come from one batch per method.
        kept = resumed.rows
        for n in units(grid):
            keys = expected_keys(grid, n)
            reasons = {
                key: why
                for key in keys
                if key in kept and (why := stale_reason(kept[key], grid)) is not None
            }
            if not reasons and all(key in kept for key in keys):
                continue
            for key in keys:
                if key not in kept:
                    continue
                why = reasons.get(key)
                resumed.drop(
                    key,
                    f"run under other settings ({why})"
                    if why is not None
                    else f"its unit (n = {n}) is run again: a row of it is missing or stale",
                )
        for key in [k for k in kept if redo is not None and k[0].split("@")[-1] == redo]:
            resumed.drop(key, f"a {redo} row: run again (distribution.csv names no policy)")

    resumed = DISTRIBUTION.resume(path, resume, refine=drop_partial_units)
    resumed.sort_notes()
    return resumed.rows, resumed.notes  # type: ignore[return-value]


# ---------------------------------------------------------------------------------------------
# One unit: every step and method at one n
# ---------------------------------------------------------------------------------------------


def cell_targets(grid: Grid, n_links: int) -> npt.NDArray[np.float64]:
    """The random targets of size ``n_links``, shape ``(grid.targets, 2)`` (seeded, reachable).

    >>> from baselines.evaluation.grid import QUICK_GRID
    >>> a, b = cell_targets(QUICK_GRID, 10), cell_targets(QUICK_GRID, 10)
    >>> a.shape, bool((a == b).all()), bool((np.hypot(*a.T) <= 10).all())
    ((100, 2), True, True)
    """
    rng = np.random.default_rng([grid.seed, int(n_links)])
    return sample_targets(rng, np.ones(int(n_links)), grid.targets)


def moved_points(grid: Grid, n_links: int, index: int) -> npt.NDArray[np.float64]:
    """Paper point ``index`` moved by ``grid.sensitivity_radius`` in seeded random directions.

    Returns:
        Shape ``(grid.sensitivity_directions, 2)``.
    """
    rng = np.random.default_rng([grid.seed, int(n_links), int(index)])
    angles = rng.uniform(-np.pi, np.pi, size=grid.sensitivity_directions)
    offsets = grid.sensitivity_radius * np.stack((np.cos(angles), np.sin(angles)), axis=-1)
    return paper_point(index, np.ones(int(n_links)))[None, :] + offsets


def percentile_of(value: float, sample: npt.ArrayLike) -> float:
    """The mid-rank percentile of ``value`` in ``sample``: ``100 (#less + #equal / 2) / K``.

    0 below every sample, 100 above every one, 50 at the median of distinct values; ties
    count half.

    >>> percentile_of(5, [1, 5, 9, 9]), percentile_of(0, [1, 2]), percentile_of(3, [1, 2])
    (37.5, 0.0, 100.0)

    Raises:
        ValueError: On an empty sample.
    """
    values = np.asarray(sample, dtype=np.float64)
    if values.size == 0:
        raise ValueError("the sample of percentile_of must not be empty")
    less = np.count_nonzero(values < value)
    equal = np.count_nonzero(values == value)
    return float(100.0 * (less + 0.5 * equal) / values.size)


def _total_bend(q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    # baselines.result.shape_metrics' total bend, for every row at once: q is wrapped to
    # (-pi, pi] already, so |wrap(-q_i)| = |q_i|.
    return np.abs(q[:, 1:]).sum(axis=1)


@dataclass(frozen=True)
class Sample:
    """The per-sample outcomes of one batch (or a slice of it)."""

    reached: npt.NDArray[np.bool_]
    cycles: npt.NDArray[np.int64]
    updates: npt.NDArray[np.int64]
    q: npt.NDArray[np.float64]

    @classmethod
    def of(cls, batch: Any) -> Sample:
        """The outcomes of a :class:`baselines.batch.BatchResult`."""
        names = ("reached", "cycles", "position_updates", "q")
        return cls(*(np.asarray(getattr(batch, name)) for name in names))

    def take(self, start: int, stop: int) -> Sample:
        """Samples ``start`` to ``stop`` (excluded)."""
        return Sample(
            self.reached[start:stop],
            self.cycles[start:stop],
            self.updates[start:stop],
            self.q[start:stop],
        )


def _summary(sample: Sample) -> dict[str, Any]:
    cycles = sample.cycles.astype(np.float64)
    p25, median, p75, p90 = np.percentile(cycles, [25, 50, 75, 90])
    reached = int(np.count_nonzero(sample.reached))
    size = int(cycles.size)
    return {
        "samples": size,
        "reached": reached,
        "success_rate": reached / size,
        "cycles_min": int(sample.cycles.min()),
        "cycles_p25": float(p25),
        "cycles_median": float(median),
        "cycles_p75": float(p75),
        "cycles_p90": float(p90),
        "cycles_max": int(sample.cycles.max()),
        "updates_median": float(np.median(sample.updates.astype(np.float64))),
        "bend_median": float(np.median(_total_bend(sample.q))),
    }


def _costs(sample: Sample, measure: npt.NDArray[np.int64]) -> npt.NDArray[np.float64]:
    return np.where(sample.reached, measure.astype(np.float64), np.inf)


def _wins(mine: npt.NDArray[np.float64], others: Sequence[npt.NDArray[np.float64]]) -> int:
    if not others:
        return 0
    best_other = np.minimum.reduce(list(others))
    return int(np.count_nonzero(mine < best_other))


def _shape_shift(q: npt.NDArray[np.float64], reference: npt.NDArray[np.float64]) -> float:
    n = q.shape[1]
    distance = np.hypot(*np.moveaxis(forward_kinematics(q) - forward_kinematics(reference), -1, 0))
    return float(np.median(distance.mean(axis=1)) / n)


def run_unit(
    grid: Grid,
    n_links: int,
    workers: int | None = None,
    solver: Callable[..., Any] | None = None,
) -> list[DistributionRow]:
    """Solve one unit of the study (every step and method at ``n_links``) into its rows.

    One :func:`baselines.batch.solve_batch` call per method and step on the unit's
    :func:`batch_targets`, under the grid's error limit and cap.

    Args:
        grid: The grid (its methods, steps, indices and study settings).
        n_links: The size.
        workers: Threads of each batch; ``None`` for every available core.
        solver: Replaces :func:`~baselines.batch.solve_batch` (tests).

    Returns:
        The unit's rows, in :func:`expected_keys` order.
    """
    if solver is None:
        from baselines.batch import solve_batch

        solver = solve_batch
    n = int(n_links)
    k, d = grid.targets, grid.sensitivity_directions
    targets = batch_targets(grid, n, k, d)
    settings = {"error_limit": grid.error_limit, "max_cycles": grid.cap(n)}
    outcomes: dict[tuple[str, float], Sample] = {}
    for step in grid.steps:
        for method in grid.methods:
            batch = solver(method, n, targets, step, workers=workers, **settings)
            outcomes[(method, float(step))] = Sample.of(batch)
    smallest = float(min(grid.steps))
    rows: list[DistributionRow] = []
    for step in map(float, grid.steps):
        for method in grid.methods:
            others = [outcomes[(m, step)].take(0, k) for m in grid.methods if m != method]
            reference = None if step == smallest else outcomes[(method, smallest)].take(0, k)
            whole = outcomes[(method, step)]
            rows += cell_rows(grid, n, method, step, whole, others, reference, k, d)
    order = {key: i for i, key in enumerate(expected_keys(grid, n))}
    return sorted(rows, key=lambda row: order[row.key])


def batch_targets(grid: Grid, n_links: int, k: int, d: int) -> npt.NDArray[np.float64]:
    """A unit's batch: the first ``k`` random targets, then each point and ``d`` moved copies."""
    n = int(n_links)
    blocks = [cell_targets(grid, n)[:k]]
    for index in grid.indices:
        blocks += [paper_point(index, np.ones(n))[None, :], moved_points(grid, n, index)[:d]]
    return np.vstack(blocks)


def cell_rows(
    grid: Grid,
    n_links: int,
    method: str,
    step: float,
    whole: Sample,
    others: Sequence[Sample],
    reference: Sample | None,
    k: int,
    d: int,
) -> list[DistributionRow]:
    """The rows of one cell (method, step, n): its targets row, then a sensitivity row per point.

    Args:
        grid: The grid (its indices and study settings).
        n_links: The size.
        method: The method.
        step: The max step [deg].
        whole: The cell's batch, laid out as :func:`batch_targets` lays it out (``k``
            targets, ``d`` directions); one of the ``k`` targets alone gives the targets row
            alone.
        others: The other methods' outcomes on the same ``k`` targets (for the wins; none
            leaves the wins empty).
        reference: The method's outcomes on the same ``k`` targets at the smallest step it is
            run at (for ``shape_shift``); ``None`` at that step.
        k: The random targets of the batch (the samples of the targets row).
        d: The directions per point (the samples of each sensitivity row).
    """
    n = int(n_links)
    sample = whole.take(0, k)
    extra: dict[str, Any] = {}
    if reference is not None:
        extra["shape_shift"] = _shape_shift(sample.q, reference.q)
    if others:
        for name, measure in (("wins_cycles", "cycles"), ("wins_updates", "updates")):
            mine = _costs(sample, getattr(sample, measure))
            extra[name] = _wins(mine, [_costs(o, getattr(o, measure)) for o in others])
    cell = {
        "method": method, "max_step_deg": float(step), "n_links": n, "seed": grid.seed,
        "error_limit": grid.error_limit, "max_cycles": grid.cap(n),
    }  # fmt: skip
    rows = [
        DistributionRow(study="targets", index=0, radius=0.0, **cell, **_summary(sample), **extra)
    ]
    for j, index in enumerate(grid.indices if len(whole.cycles) > k else ()):
        start = k + j * (1 + d)
        point, moved = whole.take(start, start + 1), whole.take(start + 1, start + 1 + d)
        point_cycles = int(point.cycles[0])
        rows.append(
            DistributionRow(
                study="sensitivity",
                index=index,
                radius=grid.sensitivity_radius,
                **cell,
                **_summary(moved),
                point_cycles=point_cycles,
                point_reached=bool(point.reached[0]),
                point_percentile=percentile_of(point_cycles, sample.cycles),
                differ=int(np.count_nonzero(moved.cycles != point_cycles)),
            )
        )
    return rows
