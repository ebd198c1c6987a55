"""Running a grid of solves into ``results.csv``, then the report: what ``nlink-eval paper`` does.

:func:`run_paper` solves every key of a :class:`baselines.grid.Grid` (:func:`solve_key`), in
this process or in a pool of ``spawn`` workers (safe everywhere; each worker compiles or loads
the numba kernels once), appending and flushing each row as it finishes so that an interrupted
run loses nothing; ``resume`` keeps the rows of an earlier run (:func:`prepare_results`) and
solves only the missing keys. It then writes ``report.md`` and the figures
(:func:`baselines.report.write_report`).
"""

from __future__ import annotations

import multiprocessing
import os
import platform
import sys
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_EXCEPTION, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.grid import PAPER_GRID, QUICK_GRID, Grid
from baselines.report import write_report
from baselines.results_csv import Key, ResultAppender, ResultRow, read_results, write_results

__all__ = [
    "DEFAULT_PAPER_OUT",
    "RESULTS_NAME",
    "PaperRun",
    "SolveError",
    "prepare_results",
    "run_paper",
    "solve_key",
]

RESULTS_NAME = "results.csv"
DEFAULT_PAPER_OUT = Path("results/paper")


# ---------------------------------------------------------------------------------------------
# One solve (runs in the worker processes)
# ---------------------------------------------------------------------------------------------

_warm: set[str] = set()


def _warm_up(method: str) -> None:
    # The first call of a method in a process compiles (or loads) its numba code; a throwaway
    # solve keeps that out of the first timed row even for solvers that time their own setup.
    if method in _warm:
        return
    from baselines.solve import solve

    solve(method, 2, (1.0, 1.0), 10.0)
    _warm.add(method)


def solve_key(key: Key) -> ResultRow:
    """Run the solve that ``key = (method, task, index, max_step_deg, n_links)`` names.

    Tasks ``"point"`` and ``"shape"`` call :func:`baselines.solve.solve` on paper point
    ``index``, ``"path"`` calls :func:`baselines.solve.solve_path` on paper path ``index``; all
    with the solvers' defaults (``docs/semantics.md``: the error limit
    :data:`~chain_env.constants.DEFAULT_ERROR_LIMIT`, a cap of
    :data:`~chain_env.constants.MAX_CYCLES_PER_LINK` ``* n`` per solve or waypoint, waypoints
    every :data:`~chain_env.constants.DEFAULT_PATH_SPACING` link lengths). Shape rows keep
    their final ``q``.

    Raises:
        ValueError: On an unknown task (and whatever the solver raises on bad input).
    """
    method, task, index, step, n_links = key
    # Imported in the worker: the report and the CLI code do not depend on the solvers.
    from baselines.solve import solve, solve_path

    _warm_up(method)
    if task == "path":
        result = solve_path(method, n_links, index, step)
    elif task in ("point", "shape"):
        result = solve(method, n_links, index, step)
    else:
        raise ValueError(f"task must be 'point', 'path' or 'shape', got {task!r}")
    return ResultRow.from_result(task, index, step, result, keep_q=task == "shape")


# ---------------------------------------------------------------------------------------------
# results.csv: fresh or resumed
# ---------------------------------------------------------------------------------------------


def prepare_results(path: str | Path, resume: bool) -> tuple[dict[Key, ResultRow], int]:
    """Start ``results.csv``: fresh (replacing any old file) or resumed.

    With ``resume`` the complete rows of an existing file are kept (the first of duplicate
    keys), a line cut short by an interrupted write is dropped, and the file is rewritten with
    the kept rows so that new rows append cleanly.

    Returns:
        The kept rows by key and the number of lines dropped.

    Raises:
        ValueError: If ``path`` is a directory, or (with ``resume``) an existing file is not
            one that ``nlink-eval`` wrote.
    """
    target = Path(path)
    if target.is_dir():
        raise ValueError(f"{target} is a directory, not a results file")
    kept: dict[Key, ResultRow] = {}
    dropped = 0
    if resume and target.exists() and target.stat().st_size > 0:
        rows, dropped = read_results(target)
        for row in rows:
            if row.key in kept:
                dropped += 1
            else:
                kept[row.key] = row
    write_results(target, kept.values())
    return kept, dropped


# ---------------------------------------------------------------------------------------------
# Running the solves
# ---------------------------------------------------------------------------------------------


class SolveError(RuntimeError):
    """A solve of the grid raised; the rows finished before it are in ``results.csv``."""


def _progress(total: int, initial: int, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(
        total=total,
        initial=initial,
        desc="nlink-eval paper",
        unit="solve",
        disable=not enabled,
        mininterval=0.5,
        file=sys.stderr,
    )


def _run_serial(keys: Sequence[Key], sink: Callable[[ResultRow], None]) -> None:
    for key in keys:
        try:
            row = solve_key(key)
        except Exception as exc:
            raise SolveError(f"solve {key} failed: {exc!r}") from exc
        sink(row)


def _run_pool(keys: Sequence[Key], workers: int, sink: Callable[[ResultRow], None]) -> None:
    # BLAS threads per worker would oversubscribe the cores the workers already fill.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    context = multiprocessing.get_context("spawn")
    executor = ProcessPoolExecutor(max_workers=workers, mp_context=context)
    try:
        pending: dict[Future[ResultRow], Key] = {executor.submit(solve_key, k): k for k in keys}
        while pending:
            done, _ = wait(pending, return_when=FIRST_EXCEPTION)
            for future in done:
                key = pending.pop(future)
                exc = future.exception()
                if exc is not None:
                    raise SolveError(f"solve {key} failed: {exc!r}") from exc
                sink(future.result())
    finally:
        executor.shutdown(wait=True, cancel_futures=True)


@dataclass(frozen=True)
class PaperRun:
    """What :func:`run_paper` produced.

    Attributes:
        results: Path of ``results.csv``.
        report: Path of ``report.md``.
        figures: Figure title -> PNG path.
        rows: Every row of the grid (kept and new).
        computed: Solves run by this call.
        resumed: Rows taken from an earlier run (``--resume``).
        dropped: Lines of the earlier file dropped (cut short, or duplicates).
        wall_s: Wall time of the call [s].
    """

    results: Path
    report: Path
    figures: Mapping[str, Path]
    rows: tuple[ResultRow, ...]
    computed: int
    resumed: int
    dropped: int
    wall_s: float


def run_paper(
    out: str | Path = DEFAULT_PAPER_OUT,
    *,
    workers: int = 1,
    resume: bool = False,
    quick: bool = False,
    progress: bool = True,
    grid: Grid | None = None,
) -> PaperRun:
    """Run the paper's evaluation into ``out`` (what ``nlink-eval paper`` does).

    Args:
        out: Output directory (created); ``results.csv``, ``report.md`` and ``figures/``.
        workers: Processes solving in parallel; 1 solves in this process.
        resume: Keep the rows of an existing ``results.csv`` and run only the missing solves;
            without it an existing ``results.csv`` is replaced.
        quick: Use :data:`~baselines.grid.QUICK_GRID` instead of
            :data:`~baselines.grid.PAPER_GRID`.
        progress: Show a tqdm progress bar (on stderr).
        grid: Override the grid (tests, custom studies); wins over ``quick``.

    Returns:
        A :class:`PaperRun`.

    Raises:
        ValueError: On bad arguments (``workers < 1``, ``out`` an existing file, a foreign
            ``results.csv`` with ``resume``).
        SolveError: If a solve raised; the finished rows are kept in ``results.csv``.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    cores = os.cpu_count() or 1
    if workers > cores:
        warnings.warn(
            f"workers={workers} exceeds the {cores} CPU cores: the solves share the cores and "
            "their wall times grow",
            stacklevel=2,
        )
    out_dir = Path(out)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"out {str(out_dir)!r} exists and is not a directory")
    out_dir.mkdir(parents=True, exist_ok=True)
    chosen = grid if grid is not None else (QUICK_GRID if quick else PAPER_GRID)
    start = time.perf_counter()
    results = out_dir / RESULTS_NAME
    kept, dropped = prepare_results(results, resume)
    keys = chosen.keys()
    todo = [key for key in keys if key not in kept]
    rows = dict(kept)
    appender = ResultAppender(results)
    bar = _progress(len(keys), len(keys) - len(todo), progress)

    def sink(row: ResultRow) -> None:
        appender.write(row)
        rows[row.key] = row
        bar.update(1)

    try:
        if workers == 1 or len(todo) <= 1:
            _run_serial(todo, sink)
        else:
            _run_pool(todo, workers, sink)
    finally:
        bar.close()
        appender.close()
    solve_wall = time.perf_counter() - start
    grid_rows = tuple(rows[key] for key in keys if key in rows)
    run_info = {
        "this run": (
            f"{len(todo)} solves computed, {len(keys) - len(todo)} taken from an earlier run "
            f"(--resume), in {solve_wall:.1f} s of wall time with {workers} worker(s)"
        ),
        "sum of the solves' own times": f"{sum(r.time_s for r in grid_rows):.2f} s",
        "machine": (
            f"{platform.machine()}, {cores} cores, Python {platform.python_version()}, "
            f"numpy {np.__version__}"
        ),
    }
    report, figures = write_report(out_dir, grid_rows, chosen, run_info)
    return PaperRun(
        results=results,
        report=report,
        figures=figures,
        rows=grid_rows,
        computed=len(todo),
        resumed=len(keys) - len(todo),
        dropped=dropped,
        wall_s=time.perf_counter() - start,
    )
