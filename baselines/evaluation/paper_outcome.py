"""What ``nlink-eval paper`` gives back: :class:`PaperRun`, and its two errors.

:class:`SolveError` (a solve or unit failed; the finished rows are kept) and
:class:`PaperInterrupted` (Ctrl-C, a ``KeyboardInterrupt`` counting the solves written).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from baselines.evaluation.distribution import DISTRIBUTION, DistKey, DistributionRow
from baselines.evaluation.learned_paper import LearnedRow
from baselines.evaluation.progress import Progress
from baselines.evaluation.results_csv import ResultRow

__all__ = ["PaperInterrupted", "PaperRun", "SolveError"]


class SolveError(RuntimeError):
    """A solve of the grid raised; the rows finished before it are in ``results.csv``."""


class PaperInterrupted(KeyboardInterrupt):
    """:func:`run_paper` was interrupted (Ctrl-C); the rows written so far are kept.

    ``nlink-eval policies`` raises it too (``unit="episode"``, its ``policies.csv``).

    Attributes:
        results: Path of ``results.csv``.
        written: Rows this run appended that are in the file (counted there).
        in_file: Rows in the file in all (kept from an earlier run included).
    """

    def __init__(self, results: Path, written: int, in_file: int, unit: str = "solve") -> None:
        super().__init__(
            f"interrupted: {written} {unit}(s) of this run written to {results} "
            f"({in_file} rows in all)"
        )
        self.results = results
        self.written = written
        self.in_file = in_file


@dataclass(frozen=True)
class PaperRun:
    """What :func:`run_paper` produced.

    Attributes:
        results: Path of ``results.csv``.
        report: Path of ``report.md``.
        figures: Figure title -> PNG path.
        rows: Every row of the grid in ``results.csv`` (kept and new), read back from it.
        computed: Solves run by this call and found in ``results.csv`` at the end.
        resumed: Rows taken from an earlier run (``--resume``).
        dropped: Lines of the earlier file dropped (cut short, unparsable, impossible, run
            under other settings, or duplicates).
        wall_s: Wall time of the call [s].
        dropped_lines: Why each was dropped (``"line 7: ..."``).
        lost: Solves run by this call that are not (or not as written) in ``results.csv`` at
            the end: another process changed the file. 0 normally.
        workers: Processes that solved (after the cap of :func:`available_cores`).
        distribution: Path of ``distribution.csv``.
        distribution_rows: Every row of the grid's distribution study in it (kept and new),
            read back from it, in run order.
        units_computed: Units of the study (sizes ``n``) run by this call whose rows are all
            in ``distribution.csv`` as written.
        units_resumed: Units taken whole from an earlier run (``--resume``).
        distribution_dropped_lines: Why each line of the earlier ``distribution.csv`` was
            dropped (``"line 7: ..."``).
        distribution_lost: Rows of the study written by this call that are not (as written)
            in ``distribution.csv`` at the end: another process changed it. 0 normally.
        study_workers: Threads of the study's batches (0 when it had nothing to run).
        learned: Path of ``learned.csv`` (``None`` without ``learned``).
        learned_identity: The learned policy's identity (``None`` without ``learned``).
        learned_rows: Every row of the policy's evaluation in ``learned.csv`` (kept and new),
            read back from it, in evaluation order.
        learned_computed: Episodes run by this call whose rows are in ``learned.csv`` as
            written.
        learned_resumed: Episodes taken from an earlier run (``--resume``).
        learned_dropped_lines: Why each line of the earlier ``learned.csv`` was dropped.
        learned_lost: Rows of the evaluation written by this call that are not (as written)
            in ``learned.csv`` at the end: another process changed it. 0 normally.
        learned_not_evaluated: What of the grid the policy does not support, one phrase each
            (not evaluated).
    """

    results: Path
    report: Path
    figures: Mapping[str, Path]
    rows: tuple[ResultRow, ...]
    computed: int
    resumed: int
    dropped: int
    wall_s: float
    dropped_lines: tuple[str, ...] = ()
    lost: int = 0
    workers: int = 1
    distribution: Path | None = None
    distribution_rows: tuple[DistributionRow, ...] = ()
    units_computed: int = 0
    units_resumed: int = 0
    distribution_dropped_lines: tuple[str, ...] = ()
    distribution_lost: int = 0
    study_workers: int = 0
    learned: Path | None = None
    learned_identity: str | None = None
    learned_rows: tuple[LearnedRow, ...] = ()
    learned_computed: int = 0
    learned_resumed: int = 0
    learned_dropped_lines: tuple[str, ...] = ()
    learned_lost: int = 0
    learned_not_evaluated: tuple[str, ...] = ()


def append_units(
    path: Path,
    sizes: Sequence[int],
    solve_unit: Callable[[int], Sequence[DistributionRow]],
    what: str,
    bar: Progress,
    ours: dict[DistKey, DistributionRow],
) -> None:
    """Solve the study's unit of each size and append its rows to ``distribution.csv``.

    A unit's rows are appended, each flushed, once the whole unit is solved, and recorded in
    ``ours``; ``bar`` counts the units (closed at the end). A unit that raises is reported as
    a :class:`SolveError` naming ``what`` and its size.
    """
    try:
        with DISTRIBUTION.appender(path) as appender:
            for n in sizes:
                try:
                    rows = solve_unit(n)
                except Exception as exc:
                    raise SolveError(f"{what} n = {n} failed: {exc!r}") from exc
                for row in rows:
                    appender.write(row)
                    ours[row.key] = row
                bar.update(1)
    finally:
        bar.close()
