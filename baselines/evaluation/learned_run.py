"""The learned part of ``nlink-eval paper --learned``: its study rows, then its points and paths.

:func:`run_learned_part` runs under the output directory's lock, after the CCD / iCCD study
(:mod:`baselines.evaluation.runner`): first the learned rows of the distribution study, one size
at a time (:func:`baselines.evaluation.learned_study.run_learned_unit`, each size's rows
appended to ``distribution.csv`` and flushed when it is done), then the policy's solves of the
paper's points and paths that ``learned.csv`` does not hold yet
(:func:`baselines.evaluation.learned_paper.run_learned`, each row appended and flushed as its
solve ends), both on ``threads`` threads of the compiled learned kernel. What it reports it has
written is read back from the files.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from baselines.evaluation.distribution import DistKey, DistributionRow
from baselines.evaluation.distribution import read_distribution as _read_distribution
from baselines.evaluation.grid import Grid
from baselines.evaluation.learned_paper import (
    LEARNED,
    LearnedKey,
    LearnedRow,
    LearnedSuite,
    read_learned,
    run_learned,
)
from baselines.evaluation.learned_study import (
    learned_samples,
    learned_study_keys,
    learned_study_sizes,
    run_learned_unit,
)
from baselines.evaluation.paper_outcome import SolveError, append_units
from baselines.evaluation.progress import Progress

__all__ = ["LearnedOutcome", "run_learned_part"]


@dataclass(frozen=True)
class LearnedOutcome:
    """What :func:`run_learned_part` did.

    Attributes:
        rows: The suite's rows of ``learned.csv`` at the end (kept and new), in suite order.
        computed: Solves run by this call whose rows are in ``learned.csv`` as written.
        resumed: Solves taken from an earlier run (``--resume``).
        lost: Rows written by this call not in ``learned.csv`` (as written) at the end.
        study_rows: The learned rows of ``distribution.csv`` at the end, in key order.
        study_lost: Learned study rows written by this call not in ``distribution.csv`` at
            the end.
        text: The run's line about it in ``report.md``.
    """

    rows: tuple[LearnedRow, ...]
    computed: int
    resumed: int
    lost: int
    study_rows: tuple[DistributionRow, ...]
    study_lost: int
    text: str


def _study(
    path: Path,
    grid: Grid,
    suite: LearnedSuite,
    learned_targets: int,
    threads: int,
    progress: bool,
) -> dict[DistKey, DistributionRow]:
    """The learned rows of the study, appended to ``distribution.csv`` one size at a time."""
    sizes = learned_study_sizes(grid, suite, learned_targets)
    ours: dict[DistKey, DistributionRow] = {}
    if not sizes:
        return ours
    bar = Progress("nlink-eval learned study", len(sizes), unit="n", enabled=progress)

    def solve(n: int) -> Sequence[DistributionRow]:
        return run_learned_unit(grid, suite, n, learned_targets, workers=threads)

    append_units(path, sizes, solve, "learned distribution unit", bar, ours)
    return ours


def _solves(
    path: Path,
    grid: Grid,
    suite: LearnedSuite,
    todo: Sequence[LearnedKey],
    threads: int,
    progress: bool,
) -> dict[LearnedKey, LearnedRow]:
    """The suite's solves ``todo``, each row appended to ``learned.csv`` as it ends."""
    ours: dict[LearnedKey, LearnedRow] = {}
    total = len(suite.keys())
    bar = Progress(
        "nlink-eval learned", total, unit="solve", initial=total - len(todo), enabled=progress
    )
    try:
        with LEARNED.appender(path) as appender:

            def sink(row: LearnedRow) -> None:
                appender.write(row)
                ours[row.key] = row
                bar.update(1)

            try:
                run_learned(suite, grid, todo, sink, threads)
            except (KeyboardInterrupt, SolveError):
                raise
            except Exception as exc:
                raise SolveError(f"a learned policy solve failed: {exc!r}") from exc
    finally:
        bar.close()
    return ours


def _in_file(rows: Sequence[object]) -> dict[object, object]:
    found: dict[object, object] = {}
    for row in rows:
        found.setdefault(row.key, row)  # type: ignore[attr-defined]
    return found


def run_learned_part(
    learned_path: Path,
    distribution_path: Path,
    grid: Grid,
    suite: LearnedSuite,
    kept: Mapping[LearnedKey, LearnedRow],
    learned_targets: int,
    threads: int,
    progress: bool,
) -> LearnedOutcome:
    """Run the learned study rows, then the suite's solves not in ``kept``.

    Args:
        learned_path: ``learned.csv`` (started by
            :func:`~baselines.evaluation.learned_paper.prepare_learned`).
        distribution_path: ``distribution.csv`` (started, its learned rows dropped).
        grid: The grid.
        suite: The policy.
        kept: The rows of ``learned.csv`` kept from an earlier run.
        learned_targets: ``K`` of the learned study rows (0 skips them).
        threads: Threads of the compiled learned kernel (>= 1).
        progress: Show progress bars.

    Raises:
        SolveError: If a solve or a unit raised; the finished rows are kept.
    """
    start = time.perf_counter()
    study_ours = _study(distribution_path, grid, suite, learned_targets, threads, progress)
    study_wall = time.perf_counter() - start
    todo = [key for key in suite.keys() if key not in kept]
    start = time.perf_counter()
    ours = _solves(learned_path, grid, suite, todo, threads, progress)
    wall = time.perf_counter() - start
    try:
        in_file = _in_file(read_learned(learned_path)[0])
    except (OSError, ValueError):
        in_file = {}
    rows = tuple(in_file[key] for key in suite.keys() if key in in_file)
    computed = sum(in_file.get(key) == row for key, row in ours.items())
    try:
        study_in_file = _in_file(_read_distribution(distribution_path)[0])
    except (OSError, ValueError):
        study_in_file = {}
    study_keys = [
        key
        for n in learned_study_sizes(grid, suite, learned_targets)
        for key in learned_study_keys(grid, suite, n)
    ]
    study_rows = tuple(study_in_file[key] for key in study_keys if key in study_in_file)
    study_written = sum(study_in_file.get(key) == row for key, row in study_ours.items())
    resumed = sum(key in kept for key in suite.keys())
    reached = sum(row.reached for row in rows)  # type: ignore[attr-defined]
    text = (
        f"policy {suite.identity} from {str(suite.directory)!r}: {computed} of "
        f"{len(suite.keys())} point and path solves computed, {resumed} taken from an earlier "
        f"run (--resume), {reached} of {len(rows)} reached, in {wall:.1f} s of wall time with "
        f"{threads} thread(s) (compiled learned solver)"
    )
    if study_keys:
        k, d = learned_samples(grid, learned_targets)
        text += (
            f"; distribution study: {len(study_rows)} rows on the first {k} random targets "
            f"per cell and {d} directions per point, {study_wall:.1f} s"
        )
    skipped = suite.not_evaluated()
    if skipped:
        text += "; not evaluated: " + "; ".join(skipped)
    return LearnedOutcome(
        rows=rows,  # type: ignore[arg-type]
        computed=computed,
        resumed=resumed,
        lost=len(ours) - computed,
        study_rows=study_rows,  # type: ignore[arg-type]
        study_lost=len(study_ours) - study_written,
        text=text,
    )
