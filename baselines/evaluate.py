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
from typing import Any, Protocol

import numpy as np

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
DEFAULT_POLICIES_OUT = Path("results/policies")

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
# Policies
# ---------------------------------------------------------------------------------------------


class Predictor(Protocol):
    """Anything with SB3's ``predict`` (a trained model or a baseline policy)."""

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = False,
    ) -> tuple[Any, Any]:
        """Return ``(action, next_state)``."""
        ...


def _make_agent(policy: Any, env: Any) -> Any:
    # A class (CCDPolicy) or any other callable without ``predict`` is a factory taking the
    # env, since the baseline policies read the env's exact state; anything else is used as is.
    if isinstance(policy, type) or (callable(policy) and not hasattr(policy, "predict")):
        return policy(env)
    if not hasattr(policy, "predict"):
        raise ValueError(
            f"policy must have a predict method or build one from the env, got {policy!r}"
        )
    return policy


def evaluate_policy(
    policy: Predictor | Callable[[Any], Predictor],
    env_kwargs: Mapping[str, Any],
    episodes: int,
    seed: int,
    max_cycles: int | None,
    *,
    name: str | None = None,
) -> list[dict[str, Any]]:
    """Run ``policy`` on ``episodes`` seeded episodes of ``NLinkChain-v0``.

    Episode ``e`` starts with ``reset(seed=seed + e)`` (random targets unless ``env_kwargs``
    fixes one), so every policy given the same ``env_kwargs`` and ``seed`` sees the same
    episodes. It runs until the env terminates (reached) or truncates at ``max_cycles`` env
    steps (cycles in cyclic mode; steps moving every joint in joints mode).

    Args:
        policy: An object with SB3's ``predict(obs, state, episode_start, deterministic)``, or a
            factory called once with the env (e.g. the class ``CCDPolicy``).
        env_kwargs: Keyword arguments of ``gymnasium.make("NLinkChain-v0", ...)``, without
            ``max_cycles``.
        episodes: Number of episodes, >= 1.
        seed: Seed of the first episode.
        max_cycles: The cap in env steps; ``None`` for the env's default ``10000 n``.
        name: The ``policy`` column; default the class name of the policy.

    Returns:
        One dict per episode: ``policy``, ``episode``, ``seed``, ``success``, ``cycles``,
        ``joint_updates``, ``final_error``, ``episode_return``, ``time_s``, ``target_x``,
        ``target_y``, and the env settings ``n_links``, ``max_step_deg``, ``action_mode``,
        ``schedule``, ``max_cycles``.

    Raises:
        ValueError: On ``episodes < 1``, a non-integer ``seed``, ``max_cycles`` in
            ``env_kwargs`` or a bad ``policy``.
    """
    import gymnasium

    import chain_env  # noqa: F401  (registers NLinkChain-v0)

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if "max_cycles" in env_kwargs:
        raise ValueError("pass the cap as max_cycles, not in env_kwargs")
    kwargs = dict(env_kwargs)
    if max_cycles is not None:
        kwargs["max_cycles"] = max_cycles
    env = gymnasium.make("NLinkChain-v0", **kwargs)
    try:
        agent = _make_agent(policy, env)
        label = name or type(agent).__name__
        base = env.unwrapped
        cap = base.max_cycles
        episodes_out: list[dict[str, Any]] = []
        for episode in range(episodes):
            obs, info = env.reset(seed=seed + episode)
            target = base.target
            state = None
            episode_start = np.ones((1,), dtype=bool)
            terminated = truncated = False
            total = 0.0
            steps = 0
            start = time.perf_counter()
            # The env truncates itself at its cap; the step count is a guard for one that does not.
            while not (terminated or truncated) and steps < cap:
                action, state = agent.predict(
                    obs, state=state, episode_start=episode_start, deterministic=True
                )
                episode_start = np.zeros((1,), dtype=bool)
                obs, reward, terminated, truncated, info = env.step(action)
                total += float(reward)
                steps += 1
            episodes_out.append(
                {
                    "policy": label,
                    "episode": episode,
                    "seed": seed + episode,
                    "success": bool(info["is_success"]),
                    "cycles": int(info["cycles"]),
                    "joint_updates": int(info["joint_updates"]),
                    "final_error": float(info["error"]),
                    "episode_return": total,
                    "time_s": time.perf_counter() - start,
                    "target_x": float(target[0]),
                    "target_y": float(target[1]),
                    "n_links": int(base.n_links),
                    "max_step_deg": math.degrees(base.max_step),
                    "action_mode": str(base.action_mode),
                    "schedule": str(base.schedule),
                    "max_cycles": int(cap),
                }
            )
        return episodes_out
    finally:
        env.close()


POLICY_COLUMNS: tuple[str, ...] = (
    "policy",
    "episode",
    "seed",
    "success",
    "cycles",
    "joint_updates",
    "final_error",
    "episode_return",
    "time_s",
    "target_x",
    "target_y",
    "n_links",
    "max_step_deg",
    "action_mode",
    "schedule",
    "max_cycles",
)

PPO_WARNING = (
    "loading an SB3 model unpickles code from its zip file: load only models you trained "
    "yourself (SB3 #1831)"
)


def _baseline_policies(action_mode: str) -> list[tuple[str, Any, str]]:
    """``(name, class, schedule)`` of every baseline policy that drives ``action_mode``.

    CCD and iCCD first, then the comparator policies of :mod:`baselines.policies` whose
    ``modes`` include ``action_mode`` (JT and DLS move every joint: joints mode only).
    """
    from baselines import policies

    names = ["CCDPolicy", "ICCDPolicy"]
    names += [name for name in policies.__all__ if name not in names]
    found: list[tuple[str, Any, str]] = []
    for name in names:
        cls = getattr(policies, name)
        if action_mode in getattr(cls, "modes", ()):
            found.append((name, cls, str(getattr(cls, "schedule", "ccd"))))
    return found


def _percentile(values: Sequence[float], q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=np.float64), q)) if values else math.nan


def _policies_markdown(rows: Sequence[Mapping[str, Any]], settings: Mapping[str, Any]) -> str:
    from baselines.report import format_count, format_sig, markdown_table

    lines = [
        "# NLinkChain: policies on seeded episodes",
        "",
        ", ".join(f"{k} = {v}" for k, v in settings.items()),
        "",
        "Success = error under 0.01 within the cap. Cycles are env steps (one joint moved in "
        "cyclic mode; every joint may move in joints mode); their median and 90th percentile "
        "are over the successful episodes only. Joint updates and final error are medians over "
        "all episodes.",
        "",
    ]
    body = []
    names = list(dict.fromkeys(str(r["policy"]) for r in rows))
    for name in names:
        mine = [r for r in rows if r["policy"] == name]
        ok = [r for r in mine if r["success"]]
        cycles = [float(r["cycles"]) for r in ok]
        body.append(
            [
                name,
                f"{len(ok)} / {len(mine)} ({100.0 * len(ok) / len(mine):.0f} %)",
                format_count(_percentile(cycles, 50)),
                format_sig(_percentile(cycles, 90)),
                format_count(_percentile([float(r["joint_updates"]) for r in mine], 50)),
                f"{_percentile([float(r['final_error']) for r in mine], 50):.4g}",
            ]
        )
    lines += markdown_table(
        [
            "policy",
            "success",
            "median cycles (successes)",
            "p90 cycles (successes)",
            "median joint updates",
            "median final error",
        ],
        body,
    )
    return "\n".join(lines) + "\n"


def run_policies(
    n_links: int,
    max_step_deg: float,
    episodes: int,
    seed: int,
    *,
    action_mode: str = "cyclic",
    ppo: str | Path | None = None,
    ppo_schedule: str = "ccd",
    out: str | Path = DEFAULT_POLICIES_OUT,
    max_cycles: int | None = None,
) -> tuple[Path, Path, list[dict[str, Any]]]:
    """Evaluate the baseline policies (and a PPO model) on the same seeded episodes.

    In cyclic mode each cyclic policy runs in an env with its own schedule (CCD in a ``ccd``
    env, iCCD in an ``iccd`` env); the episodes (targets) are the same since the schedule draws
    nothing from the RNG. A PPO model runs in an env with this command's settings (in cyclic
    mode with ``ppo_schedule``, the schedule it was trained with).

    Args:
        n_links: Links of the chain.
        max_step_deg: Max step [deg].
        episodes: Episodes per policy.
        seed: Episode ``e`` resets with ``seed + e``.
        action_mode: ``"cyclic"`` or ``"joints"``.
        ppo: Path of an SB3 PPO ``.zip`` (unpickled: only a model you trained), or ``None``.
        ppo_schedule: Schedule of the PPO model's env in cyclic mode.
        out: Output directory.
        max_cycles: Cap in env steps; ``None`` for ``10000 * n_links``.

    Returns:
        The paths of ``policies.csv`` and ``policies.md`` and the rows.

    Raises:
        ValueError: On bad arguments, or a PPO file that does not exist.
    """
    out_dir = Path(out)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"out {str(out_dir)!r} exists and is not a directory")
    if action_mode not in ("joints", "cyclic"):
        raise ValueError(f"action_mode must be 'joints' or 'cyclic', got {action_mode!r}")
    if ppo is not None and not Path(ppo).is_file():
        raise ValueError(f"PPO model {str(ppo)!r} is not a file")
    if ppo is not None and (Path(ppo).parent / "vecnormalize.pkl").is_file():
        # The zip alone would see unnormalised observations and be evaluated wrongly.
        raise ValueError(
            f"PPO model {str(ppo)!r} was trained with VecNormalize (vecnormalize.pkl beside it); "
            "evaluate it with train.ppo.evaluate_run(run_dir), which restores the statistics"
        )
    if ppo_schedule not in ("ccd", "iccd"):
        raise ValueError(f"ppo_schedule must be 'ccd' or 'iccd', got {ppo_schedule!r}")
    base_kwargs = {"n_links": n_links, "max_step_deg": max_step_deg, "action_mode": action_mode}
    cyclic = action_mode == "cyclic"
    rows: list[dict[str, Any]] = []
    for name, factory, schedule in _baseline_policies(action_mode):
        # The schedule only means something in cyclic mode (the env warns otherwise).
        kwargs = dict(base_kwargs, schedule=schedule) if cyclic else base_kwargs
        rows += evaluate_policy(factory, kwargs, episodes, seed, max_cycles, name=name)
    if ppo is not None:
        warnings.warn(PPO_WARNING, stacklevel=2)
        from stable_baselines3 import PPO

        model = PPO.load(str(ppo), device="cpu")
        kwargs = dict(base_kwargs, schedule=ppo_schedule) if cyclic else base_kwargs
        rows += evaluate_policy(model, kwargs, episodes, seed, max_cycles, name="PPO")
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "policies.csv"
    with csv_path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=POLICY_COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row[k] for k in POLICY_COLUMNS})
    settings = {
        "n_links": n_links,
        "max step": f"{max_step_deg:g}°",
        "action mode": action_mode,
        "episodes": episodes,
        "seeds": f"{seed}..{seed + episodes - 1}",
        "cap": rows[0]["max_cycles"] if rows else max_cycles,
    }
    md_path = out_dir / "policies.md"
    md_path.write_text(_policies_markdown(rows, settings), encoding="utf-8")
    return csv_path, md_path, rows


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
