"""The learned policy in the distribution study: the ``"learned"`` rows of ``distribution.csv``.

With ``nlink-eval paper --learned`` every cell ``(step, n)`` of the study that the policy
supports (:class:`~baselines.evaluation.learned_paper.LearnedSuite`) gains the rows CCD and iCCD
have there (:func:`baselines.evaluation.distribution.cell_rows`, the same columns), of method
``"learned"``, from one :func:`baselines.batch.solve_batch` of the policy per cell:

* a ``"targets"`` row over the **first** ``K`` of the cell's random targets
  (:func:`baselines.evaluation.distribution.cell_targets`; ``K`` is ``--learned-targets``,
  :data:`DEFAULT_LEARNED_TARGETS`, at most the grid's targets), so that they are the targets CCD
  and iCCD solve and the rows pair target by target. Its wins are counted against every method of
  the grid on those ``K`` targets (solved again here: compiled, a small share of the time), a
  target not reached costing infinity; its ``shape_shift`` is against the policy's own smallest
  evaluated step (empty there);
* a ``"sensitivity"`` row per paper point over its first ``min(K, D)`` moved copies
  (:func:`baselines.evaluation.distribution.moved_points`), its percentile among the ``K``
  targets;
* per method of the grid, a ``"targets"`` row of that method on the same ``K`` targets, of
  method ``"ccd@learned"`` (:func:`paired_method`; no wins, no ``shape_shift``): the paired
  reference, as the method's own row is over all of the cell's targets.

The learned kernel is far slower per cycle than CCD's, and a target it does not reach runs to
the cap (``10^6`` cycles at ``n = 100``): ``K`` bounds the study's time. ``distribution.csv``
does not name the policy, so a run with ``--learned`` always solves these rows again
(:func:`baselines.evaluation.distribution.prepare_distribution`'s ``redo``); a run without it
keeps them as rows outside the grid's study.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from baselines.evaluation.distribution import (
    DistKey,
    DistributionRow,
    Sample,
    batch_targets,
    cell_rows,
)
from baselines.evaluation.grid import Grid
from baselines.evaluation.learned_paper import LEARNED_METHOD, LearnedSuite

__all__ = [
    "DEFAULT_LEARNED_TARGETS",
    "PAIRED_SUFFIX",
    "learned_samples",
    "learned_study_keys",
    "learned_study_sizes",
    "paired_method",
    "run_learned_unit",
]

DEFAULT_LEARNED_TARGETS = 100
"""Random targets per cell of the learned rows (``nlink-eval paper --learned-targets``)."""
PAIRED_SUFFIX = "@learned"
"""A method's row on the same ``K`` targets as the learned row's: method ``"ccd@learned"``."""


def learned_samples(grid: Grid, learned_targets: int) -> tuple[int, int]:
    """``(K, D)``: the targets and the directions per point of a learned cell.

    >>> from baselines.evaluation.grid import QUICK_GRID
    >>> learned_samples(QUICK_GRID, 30), learned_samples(QUICK_GRID, 500)
    ((30, 30), (100, 100))
    """
    k = min(int(learned_targets), grid.targets)
    return k, min(k, grid.sensitivity_directions)


def learned_study_sizes(grid: Grid, suite: LearnedSuite, learned_targets: int) -> list[int]:
    """The sizes of the learned rows: the study's sizes the policy supports (none for K = 0)."""
    if learned_samples(grid, learned_targets)[0] == 0:
        return []
    cells = grid.distribution_cells()
    return [n for n in suite.n_values if any((s, n) in cells for s in suite.steps)]


def learned_study_keys(grid: Grid, suite: LearnedSuite, n_links: int) -> list[DistKey]:
    """The learned rows of size ``n_links``, in the order :func:`run_learned_unit` gives them."""
    keys: list[DistKey] = []
    for step in suite.steps:
        keys += [
            (LEARNED_METHOD, study, index, float(step), int(n_links))
            for study, index in (("targets", 0), *(("sensitivity", i) for i in grid.indices))
        ]
        keys += [(paired_method(m), "targets", 0, float(step), int(n_links)) for m in grid.methods]
    return keys


def run_learned_unit(
    grid: Grid,
    suite: LearnedSuite,
    n_links: int,
    learned_targets: int,
    workers: int | None = None,
    solver: Callable[..., Any] | None = None,
) -> list[DistributionRow]:
    """The learned rows of size ``n_links``: every step the suite evaluates.

    Args:
        grid: The grid (its methods, indices and study settings).
        suite: The policy (:func:`~baselines.evaluation.learned_paper.load_suite`).
        n_links: The size.
        learned_targets: ``K``, the first of the cell's targets solved (>= 1).
        workers: Threads of each batch; ``None`` for every available core.
        solver: Replaces :func:`~baselines.batch.solve_batch` (tests).

    Returns:
        The rows, in :func:`learned_study_keys` order.
    """
    if solver is None:
        from baselines.batch import solve_batch

        solver = solve_batch
    n = int(n_links)
    k, d = learned_samples(grid, learned_targets)
    if k < 1:
        raise ValueError(f"learned_targets must be >= 1 here, got {learned_targets!r}")
    targets = batch_targets(grid, n, k, d)
    settings = {"error_limit": grid.error_limit, "max_cycles": grid.cap(n), "workers": workers}
    mine: dict[float, Sample] = {}
    for step in suite.steps:
        policy = suite.policies[step]
        mine[step] = Sample.of(solver(LEARNED_METHOD, n, targets, step, policy=policy, **settings))
    smallest = min(suite.steps)
    rows: list[DistributionRow] = []
    for step in suite.steps:
        others = [Sample.of(solver(m, n, targets[:k], step, **settings)) for m in grid.methods]
        reference = None if step == smallest else mine[smallest].take(0, k)
        rows += cell_rows(grid, n, LEARNED_METHOD, step, mine[step], others, reference, k, d)
        for method, sample in zip(grid.methods, others, strict=True):
            rows += cell_rows(grid, n, paired_method(method), step, sample, [], None, k, d)
    return rows


def paired_method(method: str) -> str:
    """The method column of ``method``'s row on the learned rows' ``K`` targets.

    >>> paired_method("ccd")
    'ccd@learned'
    """
    return f"{method}{PAIRED_SUFFIX}"
