"""``nlink-eval``: the paper's evaluation (``paper``) and the policy evaluation (``policies``).

``nlink-eval paper [--out DIR] [--workers K] [--resume] [--quick]`` runs the grid of Trebuna and
Bobovsky (2011) under ``shared/SPEC.md`` and writes

* ``DIR/results.csv``: one row per solve (columns :data:`baselines.report.CSV_COLUMNS`),
  appended and flushed as each solve finishes, so an interrupted run loses nothing;
* ``DIR/report.md``: the paper's Tables 1-4 with our numbers, the agreement on reached / not
  reached, the shape study, the paper's claims against our numbers and the comparators;
* ``DIR/figures/*.png``: the paper's Fig. 2-8 and a comparator figure.

The grid (:data:`PAPER_GRID`): n = 10, 20, ..., 100; max step 1°, 10°, 100°; CCD and iCCD on
points 1-3 and paths 1-3; the comparators (JT, DLS, FABRIK, two-joint) on the points only;
then the shape study (n = 100, point 2, 1°, 90°, 180°, CCD and iCCD), stored as rows with task
``shape`` whose ``q`` column holds the final joint angles (the figures of the final chains are
drawn from them). ``--quick`` (:data:`QUICK_GRID`) runs n = 10, 20 and the shape study at
n = 20, with the same outputs.

``nlink-eval policies`` runs the baseline policies (and, if given, an SB3 PPO model) through
``gymnasium.make("NLinkChain-v0", ...)`` on the same seeded episodes; see
:func:`evaluate_policy` and :func:`run_policies`.

Both commands are also ``python -m baselines.evaluate``, and :func:`main` takes the same
arguments from Python. The worker pool uses the ``spawn`` start method (safe everywhere; each
worker compiles or loads the numba kernels once).
"""

from __future__ import annotations

import argparse
import csv
import functools
import math
import multiprocessing
import os
import platform
import sys
import time
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_EXCEPTION, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.policy_eval import (
    DEFAULT_POLICIES_OUT,
    PPO_WARNING,
    Predictor,
    evaluate_policy,
    run_policies,
)
from baselines.report import (
    CSV_COLUMNS,
    Grid,
    Key,
    ResultRow,
    read_results,
    write_report,
)

__all__ = [
    "PAPER_GRID",
    "QUICK_GRID",
    "RESULTS_NAME",
    "PaperRun",
    "Predictor",
    "build_parser",
    "evaluate_policy",
    "main",
    "prepare_results",
    "run_paper",
    "run_policies",
    "solve_key",
]

RESULTS_NAME = "results.csv"
DEFAULT_PAPER_OUT = Path("results/paper")

PAPER_GRID = Grid(n_values=tuple(range(10, 101, 10)), steps=(1.0, 10.0, 100.0))
"""The paper's grid and its shape study (``shared/SPEC.md``)."""

QUICK_GRID = Grid(n_values=(10, 20), steps=(1.0, 10.0, 100.0), shape_n=20)
"""A small grid for smoke tests: the same rows, tables and figures at n = 10 and 20."""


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
    with the SPEC's defaults (error limit 0.01, a cap of ``10000 n`` per solve or waypoint,
    waypoints every 0.5 link lengths). Shape rows keep their final ``q``.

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
# results.csv: fresh, resumed, appended
# ---------------------------------------------------------------------------------------------


def _write_header(path: Path, rows: Iterable[ResultRow] = ()) -> None:
    # Through a temporary file and os.replace, so that the old results survive a crash here.
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow(row.to_csv())
    os.replace(tmp, path)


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
    _write_header(target, kept.values())
    return kept, dropped


class _Appender:
    """Appends rows to ``results.csv`` and flushes each one."""

    def __init__(self, path: Path) -> None:
        self._handle = path.open("a", newline="", encoding="utf-8")
        self._writer = csv.DictWriter(self._handle, fieldnames=CSV_COLUMNS)

    def write(self, row: ResultRow) -> None:
        self._writer.writerow(row.to_csv())
        self._handle.flush()

    def close(self) -> None:
        self._handle.close()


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
        quick: Use :data:`QUICK_GRID` instead of :data:`PAPER_GRID`.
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
    appender = _Appender(results)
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


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------


def _int_at_least(minimum: int) -> Callable[[str], int]:
    """An argparse ``type`` accepting integers >= ``minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = minimum - 1
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {text!r}")
        return value

    return parse


_positive_int = _int_at_least(1)
_nonnegative_int = _int_at_least(0)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}") from None
    if not math.isfinite(value) or value <= 0.0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def _add_paper_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "paper",
        help="run the paper's grid and write results.csv, report.md and figures",
        description=(
            "Run the grid of Trebuna and Bobovsky (2011): n = 10..100 by 10, max step 1/10/100 "
            "degrees, CCD and iCCD on points 1-3 and paths 1-3, the comparators (jt, dls, "
            "fabrik, two_joint) on the points, then the shape study (n = 100, point 2, "
            "1/90/180 degrees). Writes DIR/results.csv (one row per solve, appended as each "
            "finishes), DIR/report.md and DIR/figures/*.png."
        ),
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_PAPER_OUT,
        metavar="DIR",
        help=f"output directory (default: {DEFAULT_PAPER_OUT})",
    )
    parser.add_argument(
        "--workers",
        type=_positive_int,
        default=1,
        metavar="K",
        help=(
            "solver processes (spawn); 1 solves in this process (default: 1). With several, "
            "the solves' times are measured while they share the cores"
        ),
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help=(
            "keep the rows of an existing DIR/results.csv and run only the missing solves "
            "(keyed on method, task, index, max step, n); without it an existing "
            "results.csv is REPLACED"
        ),
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="a small grid (n = 10, 20; shape study at n = 20) with the same outputs",
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.set_defaults(handler=functools.partial(_paper_command, parser))


def _paper_command(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {str(args.out)!r} exists and is not a directory")
    if (args.out / RESULTS_NAME).is_dir():
        parser.error(f"{args.out / RESULTS_NAME} is a directory, not a results file")
    try:
        run = run_paper(
            args.out,
            workers=args.workers,
            resume=args.resume,
            quick=args.quick,
            progress=not args.no_progress,
        )
    except ValueError as exc:
        parser.error(str(exc))
    except SolveError as exc:
        print(f"nlink-eval paper: {exc}", file=sys.stderr)
        print("the finished rows are kept; rerun with --resume to continue", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(
            f"\nnlink-eval paper: interrupted; the finished rows are in "
            f"{args.out / RESULTS_NAME}; rerun with --resume to continue",
            file=sys.stderr,
        )
        return 130
    if run.dropped:
        print(f"dropped {run.dropped} incomplete or duplicate line(s) of the old results.csv")
    print(
        f"{run.computed} solves run, {run.resumed} resumed, in {run.wall_s:.1f} s\n"
        f"results: {run.results}\nreport:  {run.report}\n"
        f"figures: {len(run.figures)} PNG files in {run.report.parent / 'figures'}"
    )
    return 0


def _add_policies_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "policies",
        help="run the baseline policies (and a PPO model) on seeded episodes",
        description=(
            "Run CCDPolicy, ICCDPolicy (and the comparator policies that fit the action mode) "
            "and optionally an SB3 PPO model through gymnasium.make('NLinkChain-v0') on the "
            "same episodes (reset(seed=SEED + e), random targets), up to the cap. Writes "
            "DIR/policies.csv (one row per policy and episode) and DIR/policies.md."
        ),
    )
    parser.add_argument("--n-links", type=_positive_int, required=True, metavar="N")
    parser.add_argument("--max-step-deg", type=_positive_float, required=True, metavar="S")
    parser.add_argument("--episodes", type=_positive_int, required=True, metavar="E")
    parser.add_argument("--seed", type=_nonnegative_int, required=True, metavar="K")
    parser.add_argument("--action-mode", choices=("joints", "cyclic"), default="cyclic")
    parser.add_argument(
        "--max-cycles",
        type=_positive_int,
        default=None,
        metavar="C",
        help="cap in env steps per episode (default: 10000 * n)",
    )
    parser.add_argument(
        "--ppo",
        type=Path,
        default=None,
        metavar="PATH",
        help=(
            "an SB3 PPO model.zip to evaluate too. WARNING: SB3 zips are unpickled, which runs "
            "code: give only a model you trained yourself"
        ),
    )
    parser.add_argument(
        "--ppo-schedule",
        choices=("ccd", "iccd"),
        default="ccd",
        help="schedule of the PPO model's env in cyclic mode (the one it was trained with)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_POLICIES_OUT,
        metavar="DIR",
        help=f"output directory (default: {DEFAULT_POLICIES_OUT})",
    )
    parser.set_defaults(handler=functools.partial(_policies_command, parser))


def _policies_command(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {str(args.out)!r} exists and is not a directory")
    if args.ppo is not None:
        if not args.ppo.is_file():
            parser.error(f"--ppo {str(args.ppo)!r} is not a file")
        print(f"warning: {PPO_WARNING}", file=sys.stderr)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="loading an SB3 model")
            csv_path, md_path, rows = run_policies(
                args.n_links,
                args.max_step_deg,
                args.episodes,
                args.seed,
                action_mode=args.action_mode,
                ppo=args.ppo,
                ppo_schedule=args.ppo_schedule,
                out=args.out,
                max_cycles=args.max_cycles,
            )
    except ValueError as exc:
        parser.error(str(exc))
    print(f"{len(rows)} episodes\nresults: {csv_path}\nreport:  {md_path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``nlink-eval`` parser: one subparser per command (``paper``, ``policies``)."""
    parser = argparse.ArgumentParser(
        prog="nlink-eval",
        description="Evaluate CCD / iCCD and their comparators: the paper's grid, or policies.",
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_paper_parser(subparsers)
    _add_policies_parser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``nlink-eval`` (and ``python -m baselines.evaluate``).

    Args:
        argv: Arguments without the program name; ``None`` for ``sys.argv[1:]``.

    Returns:
        The exit status (bad arguments exit through :meth:`argparse.ArgumentParser.error`,
        status 2).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    # Each handler is bound to its own subparser, whose error() names the command.
    return int(args.handler(args))


if __name__ == "__main__":
    sys.exit(main())
