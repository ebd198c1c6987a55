"""Running a grid of solves into ``results.csv``, then the report: what ``nlink-eval paper`` does.

:func:`run_paper` checks its output directory first (:func:`prepare_output_dir`: created, and
written to, before any solve), takes the directory's lock (:func:`output_lock`: one writer per
directory; a second run is refused with :class:`OutputBusyError`), then solves every key of a
:class:`baselines.evaluation.grid.Grid` (:func:`solve_key`), in this process or in a pool of
``spawn`` workers (at most one per available core, :func:`available_cores`; each worker compiles or
loads the numba kernels once), appending and flushing each row as it finishes so that an interrupted
run loses nothing. ``resume`` keeps the rows of an earlier run that are possible and were run
under the grid's settings (:func:`prepare_results`) and solves only the missing keys. What the
run reports it has written is counted in ``results.csv`` itself, read back at the end.

Then, under the same lock, the distribution study (:mod:`baselines.evaluation.distribution`) runs in
this process: one unit per size ``n`` of the grid, each of one
:func:`baselines.batch.solve_batch` call per method and step (compiled, over ``study_workers``
threads: by default every available core), its rows appended to ``distribution.csv`` and
flushed when the unit is done. ``resume`` applies to it too
(:func:`baselines.evaluation.distribution.prepare_distribution`: the rows of a unit are kept when
they are all there and ran under the grid's settings; any other unit runs again whole). With
``learned`` (``nlink-eval paper --learned``) the learned policy is loaded before anything else
(:func:`baselines.evaluation.learned_paper.load_suite`: a missing or unsupported policy is refused
before any solve), and, after the study and under the same lock, its part runs
(:func:`baselines.evaluation.learned_run.run_learned_part`): its rows of the distribution study on
the first ``learned_targets`` targets of each cell, then its compiled solves of the paper's points
and paths on the study's threads, each row appended to ``learned.csv`` and flushed as its solve
ends, with ``results.csv``'s resume rules
(:func:`baselines.evaluation.learned_paper.prepare_learned`). Without it ``learned.csv`` is not
touched. Last it writes ``report.md`` and the figures
(:func:`baselines.evaluation.report.write_report`) from the rows of these files.

Ctrl-C (``SIGINT``) raises :class:`PaperInterrupted` (a :class:`KeyboardInterrupt`) carrying
how many solves this run wrote; the workers ignore ``SIGINT`` and are stopped by the runner, so
that nothing else is printed. A worker whose runner died (``SIGKILL``) exits by itself.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import platform
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import (
    ThreadPoolExecutor,
)
from pathlib import Path

import numpy as np

from baselines.cores import available_cores, check_workers
from baselines.evaluation.distribution import (
    DISTRIBUTION_NAME,
    DistKey,
    DistributionRow,
    expected_keys,
    prepare_distribution,
    read_distribution,
    run_unit,
    units,
)
from baselines.evaluation.grid import PAPER_GRID, QUICK_GRID, Grid
from baselines.evaluation.learned_paper import (
    LEARNED_METHOD,
    LEARNED_NAME,
    LearnedKey,
    LearnedRow,
    LearnedSuite,
    load_suite,
    prepare_learned,
)
from baselines.evaluation.learned_run import LearnedOutcome, run_learned_part
from baselines.evaluation.learned_study import DEFAULT_LEARNED_TARGETS
from baselines.evaluation.lock import LOCK_NAME, OutputBusyError, output_lock, prepare_output_dir
from baselines.evaluation.paper_outcome import PaperInterrupted, PaperRun, SolveError, append_units
from baselines.evaluation.paper_solves import prepare_results, solve_key, start_results
from baselines.evaluation.pool import run_pool
from baselines.evaluation.progress import Progress
from baselines.evaluation.report import write_report
from baselines.evaluation.report.figures import paper_figures
from baselines.evaluation.report.learned import LearnedReport
from baselines.evaluation.results_csv import (
    RESULTS,
    Key,
    ResultRow,
    read_results,
)
from chain_env.kinematics import validate_count

__all__ = [
    "DEFAULT_PAPER_OUT",
    "DISTRIBUTION_NAME",
    "LEARNED_NAME",
    "LOCK_NAME",
    "REPORT_NAME",
    "RESULTS_NAME",
    "OutputBusyError",
    "PaperInterrupted",
    "PaperRun",
    "SolveError",
    "output_lock",
    "prepare_output_dir",
    "prepare_results",
    "run_paper",
    "solve_key",
]

RESULTS_NAME = "results.csv"
REPORT_NAME = "report.md"
FIGURES_NAME = "figures"
DEFAULT_PAPER_OUT = Path("results/paper")


# ---------------------------------------------------------------------------------------------
# Running the solves
# ---------------------------------------------------------------------------------------------


def _run_serial(keys: Sequence[Key], sink: Callable[[ResultRow], None], grid: Grid) -> None:
    for key in keys:
        try:
            row = solve_key(key, grid)
        except Exception as exc:
            raise SolveError(f"solve {key} failed: {exc!r}") from exc
        sink(row)


def _failed(key: Key, exc: BaseException) -> None:
    raise SolveError(f"solve {key} failed: {exc!r}") from exc


def _run_pool(
    keys: Sequence[Key], workers: int, sink: Callable[[ResultRow], None], grid: Grid
) -> None:
    run_pool(
        solve_key,
        keys,
        workers,
        lambda key, row: sink(row),
        args_of=lambda key: (key, grid),
        on_error=_failed,
    )


def _check_workers(workers: object) -> int:
    if workers is None:  # check_workers takes None for every core: not here
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    try:
        return check_workers(workers, stacklevel=4)
    except ValueError:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}") from None


def _written(results: Path, ours: Mapping[Key, ResultRow]) -> tuple[dict[Key, ResultRow], int]:
    """The rows of ``results.csv`` by key, and how many of ``ours`` are in it as written."""
    try:
        rows, _ = read_results(results)
    except (OSError, ValueError):
        return {}, 0
    in_file: dict[Key, ResultRow] = {}
    for row in rows:
        in_file.setdefault(row.key, row)
    return in_file, sum(in_file.get(key) == row for key, row in ours.items())


def run_paper(
    out: str | Path = DEFAULT_PAPER_OUT,
    *,
    workers: int = 1,
    resume: bool = False,
    quick: bool = False,
    progress: bool = True,
    grid: Grid | None = None,
    targets: int | None = None,
    study_workers: int | None = None,
    learned: bool = False,
    learned_dir: str | Path | None = None,
    learned_targets: int | None = None,
) -> PaperRun:
    """Run the paper's evaluation into ``out`` (what ``nlink-eval paper`` does).

    Args:
        out: Output directory (created); ``results.csv``, ``distribution.csv``, ``report.md``
            and ``figures/``.
        workers: Processes solving in parallel; 1 solves in this process. More than
            :func:`available_cores` warns and uses that many.
        resume: Keep the rows of an existing ``results.csv`` and run only the missing solves
            (and those whose rows were impossible or run under other settings), and the units
            of an existing ``distribution.csv`` whose rows are all there and current; without
            it both files are replaced.
        quick: Use :data:`~baselines.evaluation.grid.QUICK_GRID` instead of
            :data:`~baselines.evaluation.grid.PAPER_GRID`.
        progress: Show a tqdm progress bar (on stderr).
        grid: Override the grid (tests, custom studies); wins over ``quick``.
        targets: Random targets per cell of the distribution study, >= 0 (0 skips it);
            ``None`` for the grid's (1000, or 100 with ``quick``).
        study_workers: Threads of the study's compiled batches; ``None`` for every available
            core. More than :func:`available_cores` warns and uses that many.
        learned: Also evaluate the shipped learned policy on the paper's points and paths
            (every n and every max step of the grid it supports) into ``learned.csv``, and in
            the distribution study on the first ``learned_targets`` targets of each cell it
            supports (``distribution.csv``'s ``"learned"`` rows), and report it.
        learned_dir: Evaluate the exported policy in this directory instead (implies
            ``learned``).
        learned_targets: ``K`` of the learned study rows, >= 0 (0 skips them); ``None`` for
            :data:`~baselines.evaluation.learned_study.DEFAULT_LEARNED_TARGETS`.

    Returns:
        A :class:`PaperRun`.

    Raises:
        ValueError: On bad arguments (``workers < 1``, ``targets < 0``, ``out`` not a
            directory this process can write, a foreign ``results.csv`` or
            ``distribution.csv`` with ``resume``), and with ``learned`` a policy whose files are
            missing or malformed or that supports none of the grid's cells
            (:class:`~baselines.learned.UnsupportedSettingsError`), before any solve.
        OutputBusyError: If another run holds ``out``'s lock.
        SolveError: If a solve raised; the finished rows are kept in ``results.csv`` (and
            ``distribution.csv``).
        PaperInterrupted: On Ctrl-C; the finished rows are kept in ``results.csv`` (and the
            finished units in ``distribution.csv``).
    """
    given = workers
    workers = _check_workers(workers)
    if study_workers is not None:
        same = study_workers == given and not isinstance(study_workers, bool)
        study_workers = workers if same else _check_workers(study_workers)
    chosen = grid if grid is not None else (QUICK_GRID if quick else PAPER_GRID)
    if targets is not None:
        chosen = dataclasses.replace(chosen, targets=targets)  # validated by Grid
    learned_k = validate_count(
        "learned_targets",
        DEFAULT_LEARNED_TARGETS if learned_targets is None else learned_targets,
        0,
    )
    suite = load_suite(chosen, learned_dir) if learned or learned_dir is not None else None
    files = (RESULTS_NAME, DISTRIBUTION_NAME, REPORT_NAME)
    if suite is not None:
        files += (LEARNED_NAME,)
    out_dir = prepare_output_dir(out, files=files, directories=("figures",))
    with output_lock(out_dir):
        return _run_locked(
            out_dir, chosen, workers, resume, progress, study_workers, suite, learned_k
        )


def _run_study(
    path: Path,
    grid: Grid,
    todo: Sequence[int],
    threads: int,
    progress: bool,
    ours: dict[DistKey, DistributionRow],
) -> None:
    """Run the units (sizes) ``todo`` of ``grid``'s study, appending their rows to ``path``.

    A unit's rows are appended, each flushed, once the whole unit is solved, and recorded in
    ``ours``.
    """
    total = len(units(grid))
    bar = Progress(
        "nlink-eval distribution", total, unit="n", initial=total - len(todo), enabled=progress
    )
    append_units(path, todo, functools.partial(run_unit, grid, workers=threads),
                 "distribution unit", bar, ours)  # fmt: skip


def _run_locked(
    out_dir: Path,
    grid: Grid,
    workers: int,
    resume: bool,
    progress: bool,
    study_workers: int | None = None,
    suite: LearnedSuite | None = None,
    learned_targets: int = DEFAULT_LEARNED_TARGETS,
) -> PaperRun:
    start = time.perf_counter()
    results = out_dir / RESULTS_NAME
    distribution = out_dir / DISTRIBUTION_NAME
    learned_path = out_dir / LEARNED_NAME
    ours: dict[Key, ResultRow] = {}
    kept: dict[Key, ResultRow] = {}
    study_ours: dict[DistKey, DistributionRow] = {}
    learned_kept: dict[LearnedKey, LearnedRow] = {}
    learned_notes: list[str] = []
    try:
        kept, notes = start_results(results, resume, grid)
        redo = LEARNED_METHOD if suite is not None else None
        study_kept, study_notes = prepare_distribution(distribution, resume, grid, redo)
        if suite is not None:
            learned_kept, learned_notes = prepare_learned(learned_path, resume, grid, suite)
        keys = grid.keys()
        todo = [key for key in keys if key not in kept]
        used = max(1, min(workers, len(todo)))
        bar = Progress(
            "nlink-eval paper",
            len(keys),
            unit="solve",
            initial=len(keys) - len(todo),
            enabled=progress,
        )

        try:
            with RESULTS.appender(results) as appender:

                def sink(row: ResultRow) -> None:
                    appender.write(row)
                    ours[row.key] = row
                    bar.update(1)

                if used == 1:
                    _run_serial(todo, sink, grid)
                else:
                    _run_pool(todo, used, sink, grid)
        finally:
            bar.close()
        solve_wall = time.perf_counter() - start
        # What this run has written is what the file holds: read it back.
        in_file, written = _written(results, ours)
        grid_rows = tuple(in_file[key] for key in keys if key in in_file)

        study_start = time.perf_counter()
        sizes = units(grid)
        study_todo = [
            n for n in sizes if not all(key in study_kept for key in expected_keys(grid, n))
        ]
        threads = 0
        if study_todo:
            threads = available_cores() if study_workers is None else study_workers
        # The paper's figures need only the solves: they are drawn in a thread while the
        # study's compiled batches (which release the GIL) run, instead of after them.
        with ThreadPoolExecutor(1, thread_name_prefix="nlink-figures") as drawing:
            drawn = drawing.submit(paper_figures, out_dir / "figures", grid_rows, grid)
            _run_study(distribution, grid, study_todo, threads, progress, study_ours)
            study_wall = time.perf_counter() - study_start
            paper_drawn = drawn.result()
        study_in_file, study_written = _study_written(distribution, study_ours)
        study_keys = [key for n in sizes for key in expected_keys(grid, n)]
        study_rows = tuple(study_in_file[key] for key in study_keys if key in study_in_file)
        units_computed = sum(
            all(study_in_file.get(key) == study_ours.get(key) for key in expected_keys(grid, n))
            for n in study_todo
        )
        outcome: LearnedOutcome | None = None
        learned_report: LearnedReport | None = None
        if suite is not None:
            outcome = run_learned_part(
                learned_path,
                distribution,
                grid,
                suite,
                learned_kept,
                learned_targets,
                available_cores() if study_workers is None else study_workers,
                progress,
            )
            learned_report = LearnedReport.from_suite(
                suite, outcome.rows, outcome.study_rows, learned_targets
            )
        cores = os.cpu_count() or 1
        run_info = {
            "this run": (
                f"{written} solves computed, {len(keys) - len(todo)} taken from an earlier run "
                f"(--resume), in {solve_wall:.1f} s of wall time with {used} worker(s)"
            ),
            "sum of the solves' own times": f"{sum(r.time_s for r in grid_rows):.2f} s",
            "distribution study": _study_info(
                grid, units_computed, len(sizes) - len(study_todo), study_wall, threads
            ),
            **({"learned policy": outcome.text} if outcome is not None else {}),
            "machine": (
                f"{platform.machine()}, {cores} cores, Python {platform.python_version()}, "
                f"numpy {np.__version__}"
            ),
        }
        report, figures = write_report(
            out_dir,
            grid_rows,
            grid,
            run_info,
            distribution=study_rows,
            drawn=paper_drawn,
            learned=learned_report,
        )
    except KeyboardInterrupt:
        # The file held the kept rows alone, then this run's: count the new ones there (a row
        # may be in the file before the sink has recorded it).
        in_file, _ = _written(results, {})
        written = sum(key not in kept for key in in_file)
        raise PaperInterrupted(results, written, len(in_file)) from None
    return PaperRun(
        results=results,
        report=report,
        figures=figures,
        rows=grid_rows,
        computed=written,
        resumed=len(keys) - len(todo),
        dropped=len(notes),
        wall_s=time.perf_counter() - start,
        dropped_lines=tuple(notes),
        lost=len(ours) - written,
        workers=used,
        distribution=distribution,
        distribution_rows=study_rows,
        units_computed=units_computed,
        units_resumed=len(sizes) - len(study_todo),
        distribution_dropped_lines=tuple(study_notes),
        distribution_lost=len(study_ours) - study_written,
        study_workers=threads,
        learned=learned_path if suite is not None else None,
        learned_identity=suite.identity if suite is not None else None,
        learned_rows=outcome.rows if outcome is not None else (),
        learned_computed=outcome.computed if outcome is not None else 0,
        learned_resumed=outcome.resumed if outcome is not None else 0,
        learned_dropped_lines=tuple(learned_notes),
        learned_lost=outcome.lost + outcome.study_lost if outcome is not None else 0,
        learned_not_evaluated=tuple(suite.not_evaluated()) if suite is not None else (),
    )


def _study_written(
    path: Path, ours: Mapping[DistKey, DistributionRow]
) -> tuple[dict[DistKey, DistributionRow], int]:
    """The rows of ``distribution.csv`` by key, and how many of ``ours`` are in it as written."""
    try:
        rows, _ = read_distribution(path)
    except (OSError, ValueError):
        return {}, 0
    in_file: dict[DistKey, DistributionRow] = {}
    for row in rows:
        in_file.setdefault(row.key, row)
    return in_file, sum(in_file.get(key) == row for key, row in ours.items())


def _study_info(grid: Grid, computed: int, resumed: int, wall_s: float, threads: int) -> str:
    if not grid.distribution_cells():
        return "skipped (0 targets per cell)"
    return (
        f"{computed} of {len(units(grid))} sizes computed, {resumed} taken from an earlier run "
        f"(--resume); {grid.targets} random targets per cell (seed {grid.seed}), each paper "
        f"point moved by {grid.sensitivity_radius:g} in {grid.sensitivity_directions} "
        f"directions; {wall_s:.1f} s of wall time with {max(threads, 1)} thread(s)"
    )
