"""``nlink-train sweep``: a grid of PPO runs on one machine or a Ray cluster, and its leaderboard.

A sweep trains and evaluates one ``nlink-train ppo`` run per trial of the grid ``n_links x
max_step_deg x action_mode x seed`` (:class:`SweepConfig`; every other setting is the
trainer's, :class:`train.config.Args`) and writes into its output directory ``DIR``

* ``DIR/runs/n<N>__<mode>__<step>deg/NLinkChain-v0__ppo__<seed>/``: one standard run
  directory per trial (``model.zip``, ``config.json``, ``episodes.csv``, ``eval.csv``,
  ``eval.md``; :mod:`train.ppo`, :mod:`train.evaluate`);
* ``DIR/runs.csv``: one row per finished run and chain length it was evaluated at (a
  size-generalising run's ``eval_n_links``) (:data:`RUN_COLUMNS`: its settings, its
  evaluation, CCD's and iCCD's on the same episodes, and its wall times), appended as each
  trial finishes and rewritten in grid order at the end;
* ``DIR/leaderboard.csv``, ``DIR/leaderboard.md`` and ``DIR/performance_profile.png``: the
  runs aggregated over seeds with rliable (:mod:`train.leaderboard`).

Backends (:data:`BACKENDS`): ``"local"`` runs the trials in a pool of spawned processes, one
process per trial; ``"ray"`` runs each trial as a Ray task (``num_cpus=1``) on a local Ray
instance started for the sweep, or on the running cluster at ``ray_address``. A trial's
results depend only on its :class:`~train.config.Args` (its seed included; one torch thread),
so both give the same ``runs.csv`` rows but for the wall times (:data:`TIME_COLUMNS`). A Ray
worker that does not see ``DIR`` (another node, no shared file system) trains in a temporary
directory and sends the run's files back to the driver, which writes them into ``DIR``.

Everything is checked before any trial starts: the grid and the trainer's settings (every
trial's ``Args`` is built first, :class:`SweepError` / :class:`~train.config.ArgsError` name
the bad value), the backend and rliable are importable, the Ray cluster answers, ``DIR`` is
writable and not in use by another sweep (a :mod:`filelock` lock), and no finished run in it
was trained under other settings.

A sweep resumes: a run whose directory is finished (``config.json`` status ``"trained"``,
its model and a complete evaluation, the same settings) is kept and not run again; a run
directory left unfinished by an interrupted sweep (``"training"``, ``"failed"``,
``"interrupted"``, or an evaluation cut short) is discarded and the trial runs again.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import json
import logging
import math
import multiprocessing
import os
import shutil
import signal
import socket
import sys
import tempfile
import threading
import time
import uuid
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from train.config import CONFIG_FILE, Args, ArgsError, flag_of, parse_args
from train.leaderboard import Leaderboard

__all__ = [
    "ACTION_MODES",
    "BACKENDS",
    "LOCK_NAME",
    "RUNS_CSV",
    "RUNS_DIR",
    "RUN_COLUMNS",
    "SCALE_INSTALL",
    "SWEEP_FIELDS",
    "TIME_COLUMNS",
    "BackendUnavailableError",
    "RayConnectError",
    "SweepBusyError",
    "SweepConfig",
    "SweepError",
    "SweepInterruptedError",
    "SweepResult",
    "Trial",
    "main",
    "read_runs_csv",
    "run_rows",
    "run_sweep",
]

BACKENDS: tuple[str, ...] = ("local", "ray")
ACTION_MODES: tuple[str, ...] = ("joints", "cyclic")
RUNS_CSV = "runs.csv"
RUNS_DIR = "runs"
LOCK_NAME = ".nlink-train-sweep.lock"
"""The lock file of a sweep's directory: one sweep writes it at a time."""
SCALE_INSTALL = 'pip install "nlink-chain[scale]"'
"""How to install Ray (in a checkout: ``pip install -e ".[scale]"``)."""
_TOKEN_FILE = ".nlink-train-sweep.token"
_ALGO = "ppo"
_PROG = "nlink-train sweep"
_PROBE_TIMEOUT_S = 5.0

SWEEP_FIELDS: tuple[str, ...] = (
    "n_links",
    "max_step_deg",
    "action_mode",
    "seed",
    "total_timesteps",
    "eval_episodes",
    "out_dir",
    "overwrite",
    "progress_bar",
)
"""The :class:`~train.config.Args` fields the sweep sets itself for every trial."""
_UNCOMPARED = frozenset({"out_dir", "overwrite", "progress_bar"})
"""Fields a kept run may differ in (where it lies, how it showed its progress)."""

RUN_COLUMNS: tuple[str, ...] = (
    "run",
    "env_id",
    "n_links",
    "train_n_links",
    "max_step_deg",
    "action_mode",
    "schedule",
    "seed",
    "total_timesteps",
    "num_envs",
    "eval_episodes",
    "eval_seed",
    "eval_max_cycles",
    "overrides",
    "timesteps",
    "successes",
    "success_rate",
    "cycles_median",
    "cycles_p90",
    "joint_updates_median",
    "final_error_median",
    "ccd_success_rate",
    "ccd_cycles_median",
    "iccd_success_rate",
    "iccd_cycles_median",
    "train_wall_s",
    "train_fps",
    "eval_wall_s",
)
"""The columns of ``runs.csv``: the run directory (relative to the sweep's), the chain length
evaluated (``n_links``; a size-generalising run trained at ``train_n_links`` has one row per
length of its ``eval_n_links``, evaluated zero-shot), the settings
(``overrides``: the trainer settings that differ from ``nlink-train ppo``'s defaults, as JSON),
the timesteps trained, PPO's evaluation (:data:`baselines.evaluation.episodes.SUMMARY_COLUMNS`),
CCD's and iCCD's success and median cycles on the same episodes, and the wall times."""
TIME_COLUMNS: tuple[str, ...] = ("train_wall_s", "train_fps", "eval_wall_s")
"""The columns of ``runs.csv`` that depend on the machine, not on the run's settings."""

_INT_COLUMNS = frozenset(
    {
        "n_links",
        "train_n_links",
        "seed",
        "total_timesteps",
        "num_envs",
        "eval_episodes",
        "eval_seed",
        "eval_max_cycles",
        "timesteps",
        "successes",
    }
)
_FLOAT_COLUMNS = frozenset(
    set(RUN_COLUMNS) - _INT_COLUMNS - {"run", "env_id", "action_mode", "schedule", "overrides"}
)


class SweepError(ValueError):
    """Bad sweep settings, or a sweep directory that refuses the sweep.

    Attributes:
        field: The :class:`SweepConfig` field or :func:`run_sweep` argument at fault
            (``"seeds"``), or ``None``.
    """

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


class BackendUnavailableError(ImportError):
    """The backend (Ray) or the leaderboard's rliable is not installed; names the install."""


class RayConnectError(ConnectionError):
    """The Ray cluster at ``--ray-address`` cannot be reached (or refuses the connection)."""


class SweepBusyError(RuntimeError):
    """Another sweep holds the directory's lock."""


class SweepInterruptedError(KeyboardInterrupt):
    """Ctrl-C stopped the sweep; the finished runs are kept (run it again to resume).

    Attributes:
        finished: Runs finished (kept and new).
        total: Trials of the grid.
    """

    def __init__(self, finished: int, total: int) -> None:
        super().__init__(f"interrupted with {finished} of {total} runs finished")
        self.finished = finished
        self.total = total


# ---------------------------------------------------------------------------------------------
# The grid
# ---------------------------------------------------------------------------------------------


def _step_text(step: float) -> str:
    """``max_step_deg`` in a directory name: ``10``, ``0.5``, exact (``repr``) when needed."""
    short = f"{step:g}"
    return short if float(short) == step else repr(step)


@dataclass(frozen=True)
class Trial:
    """One run of the grid.

    Attributes:
        index: Position in the grid order.
        args: The run's settings (validated).
        run: The run directory relative to the sweep's (``runs/n3__joints__10deg/...``).
    """

    index: int
    args: Args
    run: str

    @property
    def label(self) -> str:
        """How progress lines name it: ``n=3 joints 10deg seed=0``."""
        a = self.args
        return f"n={a.n_links} {a.action_mode} {_step_text(a.max_step_deg)}deg seed={a.seed}"


def _check_values(
    name: str, values: Any, check: Callable[[Any], bool], what: str
) -> tuple[Any, ...]:
    if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
        raise SweepError(f"{name} must be a list of {what}, got {values!r}", name)
    items = tuple(values)
    if not items:
        raise SweepError(f"{name} must hold at least one value", name)
    for value in items:
        if not check(value):
            raise SweepError(f"{name} must be {what}, got {value!r}", name)
    seen: set[Any] = set()
    for value in items:
        if value in seen:
            raise SweepError(f"{name} lists {value!r} twice", name)
        seen.add(value)
    return items


def _is_int(value: Any, minimum: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= minimum


def _is_step(value: Any) -> bool:
    return (
        isinstance(value, (int, float))
        and not isinstance(value, bool)
        and math.isfinite(value)
        and value > 0
    )


@dataclass(frozen=True)
class SweepConfig:
    """The grid of a sweep and the trainer settings of every trial.

    Attributes:
        n_links: Chain lengths, each >= 1 (and within ``Args``' bound).
        seeds: Seeds, non-negative integers without duplicates.
        action_modes: ``"joints"`` and / or ``"cyclic"``.
        total_timesteps: Training timesteps of every run, >= 1.
        eval_episodes: Evaluation episodes of every run, >= 1.
        max_step_degs: Largest joint moves [deg], each > 0.
        base: The trainer's other settings (:class:`~train.config.Args`); its
            :data:`SWEEP_FIELDS` are replaced per trial.

    Raises:
        SweepError: A ``ValueError`` naming the field and the bad value.
    """

    n_links: tuple[int, ...]
    seeds: tuple[int, ...]
    action_modes: tuple[str, ...]
    total_timesteps: int
    eval_episodes: int = 100
    max_step_degs: tuple[float, ...] = (10.0,)
    base: Args = field(default_factory=Args)

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen
        set_(
            self,
            "n_links",
            _check_values("n_links", self.n_links, lambda v: _is_int(v, 1), "integers >= 1"),
        )
        set_(
            self,
            "seeds",
            _check_values("seeds", self.seeds, lambda v: _is_int(v, 0), "non-negative integers"),
        )
        set_(
            self,
            "action_modes",
            _check_values(
                "action_modes",
                self.action_modes,
                lambda v: v in ACTION_MODES,
                f"one of {ACTION_MODES}",
            ),
        )
        steps = _check_values("max_step_degs", self.max_step_degs, _is_step, "finite numbers > 0")
        set_(self, "max_step_degs", tuple(float(s) for s in steps))
        for name in ("total_timesteps", "eval_episodes"):
            if not _is_int(getattr(self, name), 1):
                raise SweepError(
                    f"{name} must be an integer >= 1, got {getattr(self, name)!r}", name
                )
        if not isinstance(self.base, Args):
            raise SweepError(f"base must be train.config.Args, got {self.base!r}", "base")

    def trials(self, out: str | Path) -> list[Trial]:
        """Every trial's :class:`Trial`, in grid order (n, max step, action mode, seed).

        Each trial's ``Args`` is built (and so validated) here, before any trial runs; the
        run directories lie under ``out/runs`` (absolute: Ray workers do not share the cwd).

        Raises:
            ArgsError: A ``ValueError`` naming the first bad field of a trial's settings.
        """
        root = Path(out).absolute() / RUNS_DIR
        trials: list[Trial] = []
        for n_links in self.n_links:
            for step in self.max_step_degs:
                for mode in self.action_modes:
                    group = f"n{n_links}__{mode}__{_step_text(step)}deg"
                    for seed in self.seeds:
                        args = dataclasses.replace(
                            self.base,
                            n_links=n_links,
                            max_step_deg=step,
                            action_mode=mode,
                            seed=seed,
                            total_timesteps=self.total_timesteps,
                            eval_episodes=self.eval_episodes,
                            out_dir=str(root / group),
                            overwrite=False,
                            progress_bar=False,
                        )
                        run = f"{RUNS_DIR}/{group}/{_run_name(args)}"
                        trials.append(Trial(len(trials), args, run))
        return trials


def _run_name(args: Args) -> str:
    """The run directory's name, as :func:`train.ppo.run_dir_for` names it (no torch import)."""
    return f"{args.env_id}__{_ALGO}__{args.seed}"


def _overrides(args: Args) -> str:
    """The trainer settings of ``args`` that differ from the defaults, as compact JSON."""
    defaults = Args().to_json()
    mine = args.to_json()
    changed = {k: v for k, v in mine.items() if k not in SWEEP_FIELDS and defaults.get(k) != v}
    return json.dumps(changed, sort_keys=True, separators=(",", ":"))


# ---------------------------------------------------------------------------------------------
# Run directories: finished or not, and their runs.csv row
# ---------------------------------------------------------------------------------------------


def _read_config(run_dir: Path) -> dict[str, Any] | None:
    try:
        config = json.loads((run_dir / CONFIG_FILE).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return config if isinstance(config, dict) and isinstance(config.get("args"), dict) else None


def _read_eval(run_dir: Path, args: Args) -> dict[int, dict[str, dict[str, str]]] | None:
    """``eval.csv`` by chain length and policy; ``None`` unless every length has all three."""
    tables: dict[int, dict[str, dict[str, str]]] = {}
    try:
        with (run_dir / "eval.csv").open(newline="", encoding="utf-8") as handle:
            for row in csv.DictReader(handle):
                n = int(row.get("n_links") or args.n_links)
                tables.setdefault(n, {})[row.get("policy", "")] = row
    except (OSError, UnicodeDecodeError, csv.Error, ValueError):
        return None
    complete = set(tables) == set(args.eval_sizes) and all(
        {"PPO", "CCD", "iCCD"} <= set(table) for table in tables.values()
    )
    return tables if complete else None


def _differences(saved: Mapping[str, Any], args: Args) -> list[tuple[str, Any, Any]]:
    wanted = args.to_json()
    return [
        (name, saved.get(name), value)
        for name, value in wanted.items()
        if name not in _UNCOMPARED and saved.get(name) != value
    ]


def _finished(run_dir: Path, args: Args) -> tuple[bool, list[tuple[str, Any, Any]]]:
    """Whether ``run_dir`` holds a finished run, and how its settings differ from ``args``.

    Finished: ``config.json`` says ``"trained"``, the model is there, and ``eval.csv`` holds
    PPO, CCD and iCCD over ``args.eval_episodes`` episodes, with ``eval.md`` (written last).
    """
    config = _read_config(run_dir)
    if config is None or config.get("status") != "trained":
        return False, []
    if not (run_dir / "model.zip").is_file() or not (run_dir / "eval.md").is_file():
        return False, []
    differences = _differences(config["args"], args)
    if differences:
        return True, differences
    tables = _read_eval(run_dir, args)
    if tables is None:
        return False, []
    try:
        complete = all(
            int(row["episodes"]) == args.eval_episodes
            for table in tables.values()
            for row in table.values()
        )
    except (KeyError, ValueError):
        complete = False
    return complete, []


def _number(text: Any) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def run_rows(sweep_dir: str | Path, trial: Trial) -> list[dict[str, Any]]:
    """The ``runs.csv`` rows of a finished trial, one per chain length it was evaluated at.

    Raises:
        ValueError: If the run directory does not hold a finished run's files.
    """
    run_dir = Path(sweep_dir) / trial.run
    args = trial.args
    config = _read_config(run_dir)
    tables = _read_eval(run_dir, args)
    if config is None or tables is None:
        raise ValueError(f"{str(run_dir)!r} holds no finished run (config.json and eval.csv)")
    eval_wall: dict[int, float] = {}
    try:
        with (run_dir / "episodes.csv").open(newline="", encoding="utf-8") as handle:
            for episode in csv.DictReader(handle):
                n = int(episode.get("n_links") or args.n_links)
                eval_wall[n] = eval_wall.get(n, 0.0) + _number(episode.get("time_s"))
    except (OSError, UnicodeDecodeError, csv.Error, ValueError):
        eval_wall = {}
    rows = []
    for n in args.eval_sizes:
        table = tables[n]
        ppo, ccd, iccd = table["PPO"], table["CCD"], table["iCCD"]
        rows.append(
            {
                "run": trial.run,
                "env_id": args.env_id,
                "n_links": n,
                "train_n_links": args.n_links,
                "max_step_deg": args.max_step_deg,
                "action_mode": args.action_mode,
                "schedule": args.schedule,
                "seed": args.seed,
                "total_timesteps": args.total_timesteps,
                "num_envs": args.num_envs,
                "eval_episodes": args.eval_episodes,
                "eval_seed": args.eval_seed,
                "eval_max_cycles": args.eval_cap(n),
                "overrides": _overrides(args),
                "timesteps": int(config.get("timesteps", 0)),
                "successes": int(ppo["successes"]),
                "success_rate": _number(ppo["success_rate"]),
                "cycles_median": _number(ppo["cycles_median"]),
                "cycles_p90": _number(ppo["cycles_p90"]),
                "joint_updates_median": _number(ppo["joint_updates_median"]),
                "final_error_median": _number(ppo["final_error_median"]),
                "ccd_success_rate": _number(ccd["success_rate"]),
                "ccd_cycles_median": _number(ccd["cycles_median"]),
                "iccd_success_rate": _number(iccd["success_rate"]),
                "iccd_cycles_median": _number(iccd["cycles_median"]),
                "train_wall_s": _number(config.get("train_wall_s")),
                "train_fps": _number(config.get("train_fps")),
                "eval_wall_s": round(eval_wall.get(n, math.nan), 3),
            }
        )
    return rows


def _flatten(finished: Mapping[int, Sequence[dict[str, Any]]]) -> list[dict[str, Any]]:
    """The rows of the finished trials, in grid order."""
    return [row for index in sorted(finished) for row in finished[index]]


def _csv_value(value: Any) -> str:
    return repr(value) if isinstance(value, float) else str(value)


def _write_runs_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Write ``runs.csv`` whole (a temporary file renamed over it)."""
    partial = path.with_name(f".{path.name}.partial")
    with partial.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(RUN_COLUMNS)
        for row in rows:
            writer.writerow([_csv_value(row[c]) for c in RUN_COLUMNS])
    os.replace(partial, path)


def _append_runs_csv(path: Path, row: Mapping[str, Any]) -> None:
    with path.open("a", newline="", encoding="utf-8") as handle:
        csv.writer(handle).writerow([_csv_value(row[c]) for c in RUN_COLUMNS])
        handle.flush()


def read_runs_csv(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a ``runs.csv``, typed (ints, floats; ``nan`` where a value is missing).

    Raises:
        ValueError: If the file cannot be read or its header is not :data:`RUN_COLUMNS`.
    """
    try:
        with Path(path).open(newline="", encoding="utf-8") as handle:
            reader = csv.DictReader(handle)
            if tuple(reader.fieldnames or ()) != RUN_COLUMNS:
                raise ValueError(f"{str(path)!r} is not a sweep's runs.csv (its header differs)")
            text_rows = list(reader)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ValueError(f"cannot read {str(path)!r}: {exc}") from exc
    rows = []
    for text in text_rows:
        row: dict[str, Any] = dict(text)
        for name in _INT_COLUMNS:
            row[name] = int(text[name])
        for name in _FLOAT_COLUMNS:
            row[name] = _number(text[name])
        rows.append(row)
    return rows


# ---------------------------------------------------------------------------------------------
# The trial itself (runs in a worker process: a pool process or a Ray worker)
# ---------------------------------------------------------------------------------------------

Report = Callable[[int], None]


def _execute_trial(args_json: Mapping[str, Any], report: Report | None) -> None:
    """Train and evaluate one run in this process (``report(0)`` first, then its steps)."""
    from train.evaluate import evaluate_run
    from train.ppo import train

    args = Args.from_json(args_json)
    if report is not None:
        report(0)
    run = train(args, progress=False, on_progress=report)
    evaluate_run(run.run_dir)


def _pack(run_dir: Path) -> dict[str, bytes]:
    """Every file of a run directory, by its path relative to it (for a driver elsewhere)."""
    files = {}
    for path in sorted(run_dir.rglob("*")):
        if path.is_file() and not path.name.startswith(".write-test-"):
            files[path.relative_to(run_dir).as_posix()] = path.read_bytes()
    return files


def _unpack(files: Mapping[str, bytes], run_dir: Path, args: Args) -> None:
    """Write a run's files sent by a worker into ``run_dir``; ``config.json`` names it.

    Raises:
        ValueError: On a file name that would land outside ``run_dir``.
    """
    for name in files:
        relative = Path(name)
        if relative.is_absolute() or ".." in relative.parts or not relative.parts:
            raise ValueError(f"a worker sent a file outside its run directory: {name!r}")
    if CONFIG_FILE not in files:
        raise ValueError(f"a worker sent no {CONFIG_FILE} for {str(run_dir)!r}")
    run_dir.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        if name == CONFIG_FILE:
            continue
        target = run_dir / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
    # config.json last (a run is finished only once it says so), naming where the run now lies.
    config = json.loads(files[CONFIG_FILE].decode("utf-8"))
    config["args"]["out_dir"] = args.out_dir
    config["run_dir"] = str(run_dir)
    partial = run_dir / f".{CONFIG_FILE}.partial"
    partial.write_text(json.dumps(config, indent=2) + "\n", encoding="utf-8")
    os.replace(partial, run_dir / CONFIG_FILE)


def _sees_sweep_dir(sweep_dir: str, token: str) -> bool:
    try:
        return (Path(sweep_dir) / _TOKEN_FILE).read_text(encoding="utf-8") == token
    except (OSError, UnicodeDecodeError):
        return False


def _ray_trial(
    index: int, args_json: dict[str, Any], queue: Any, sweep_dir: str, token: str
) -> dict[str, bytes] | None:
    """A Ray task: one trial; its files when this worker does not see the sweep directory."""

    def report(steps: int) -> None:
        with contextlib.suppress(Exception):  # progress is best effort
            queue.put_nowait((index, steps))

    if _sees_sweep_dir(sweep_dir, token):
        _execute_trial(args_json, report)
        return None
    args = Args.from_json(args_json)
    with tempfile.TemporaryDirectory(prefix="nlink-sweep-") as tmp:
        local = dataclasses.replace(args, out_dir=str(Path(tmp) / "run"))
        _execute_trial(local.to_json(), report)
        return _pack(Path(local.out_dir) / _run_name(local))


_QUEUE: Any = None


def _init_local_worker(parent: int, queue: Any) -> None:  # pragma: no cover - in the workers
    global _QUEUE
    _QUEUE = queue
    # Ctrl-C reaches the whole process group; the driver alone handles it and stops the pool.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True).start()


def _exit_with_parent(parent: int) -> None:  # pragma: no cover - runs in the workers
    while True:  # a worker whose driver was killed (SIGKILL) would wait forever: leave
        time.sleep(0.5)
        if os.getppid() != parent:
            os._exit(1)


def _local_trial(index: int, args_json: dict[str, Any]) -> None:  # pragma: no cover - workers
    queue = _QUEUE

    def report(steps: int) -> None:
        if queue is not None:
            with contextlib.suppress(Exception):
                queue.put_nowait((index, steps))

    _execute_trial(args_json, report)


# ---------------------------------------------------------------------------------------------
# Progress
# ---------------------------------------------------------------------------------------------


class _Progress:
    """The sweep's progress on stderr: bars on a terminal, else a line per finished trial."""

    def __init__(
        self, enabled: bool, trials: Sequence[Trial], kept: int, backend: str, workers: int
    ) -> None:
        self.enabled = enabled
        self.total = len(trials)
        self.done = kept
        self.failed = 0
        self.running: dict[int, Any] = {}
        self.slots: dict[int, int] = {}
        self.bar: Any = None
        self.labels = {t.index: t.label for t in trials}
        self.steps = {t.index: t.args.total_timesteps for t in trials}
        terminal = False
        with contextlib.suppress(AttributeError, ValueError):
            terminal = sys.stderr.isatty()
        self.terminal = enabled and terminal
        if not enabled:
            return
        todo = self.total - kept
        if self.terminal:
            from tqdm import tqdm

            self.bar = tqdm(
                total=self.total,
                initial=kept,
                desc=_PROG,
                unit="trial",
                position=0,
                dynamic_ncols=True,
                file=sys.stderr,
            )
            self._postfix()
        elif todo:
            self._line(
                f"{self.total} trials: {kept} finished before (kept), {todo} to run "
                f"({backend} backend, {workers} worker{'s' if workers != 1 else ''})"
            )
        else:
            self._line(f"all {self.total} trials finished before (kept): nothing to run")

    def _line(self, text: str) -> None:
        print(f"{_PROG}: {text}", file=sys.stderr, flush=True)

    def _counts(self) -> str:
        left = self.total - self.done - self.failed - len(self.running)
        failed = f", {self.failed} failed" if self.failed else ""
        return f"{self.done}/{self.total} done, {len(self.running)} running, {left} left{failed}"

    def _postfix(self) -> None:
        if self.bar is not None:
            left = self.total - self.done - self.failed - len(self.running)
            failed = f", {self.failed} failed" if self.failed else ""
            self.bar.set_postfix_str(f"{len(self.running)} running, {left} left{failed}")

    def update(self, index: int, steps: int) -> None:
        """A trial reported its steps (0: it started)."""
        if not self.enabled:
            return
        if index not in self.running:
            bar = None
            if self.terminal:
                from tqdm import tqdm

                slot = min(set(range(1, len(self.running) + 2)) - set(self.slots.values()))
                self.slots[index] = slot
                bar = tqdm(
                    total=self.steps[index],
                    desc=f"  {self.labels[index]}",
                    unit="step",
                    position=slot,
                    leave=False,
                    dynamic_ncols=True,
                    file=sys.stderr,
                )
            self.running[index] = bar
            self._postfix()
        bar = self.running[index]
        if bar is not None:
            bar.update(min(steps, self.steps[index]) - bar.n)

    def finished(self, index: int, row: Mapping[str, Any] | None, error: str | None) -> None:
        """A trial finished (``row``) or failed (``error``)."""
        if not self.enabled:
            return
        bar = self.running.pop(index, None)
        self.slots.pop(index, None)
        if bar is not None:
            bar.close()
        if error is None:
            self.done += 1
        else:
            self.failed += 1
        if self.bar is not None:
            if error is None:
                self.bar.update(1)
            else:
                self.bar.write(f"{_PROG}: {self.labels[index]} FAILED: {error}", file=sys.stderr)
            self._postfix()
            return
        if error is not None:
            self._line(f"[{self._counts()}] {self.labels[index]}: FAILED: {error}")
            return
        assert row is not None
        cycles = row["cycles_median"]
        cycles_text = f"{cycles:.0f}" if math.isfinite(cycles) else "-"
        self._line(
            f"[{self._counts()}] {self.labels[index]}: success {100 * row['success_rate']:.0f} %, "
            f"median cycles {cycles_text} (train {row['train_wall_s']:.1f} s, "
            f"eval {row['eval_wall_s']:.1f} s)"
        )

    def close(self) -> None:
        """Close every bar."""
        for bar in self.running.values():
            if bar is not None:
                bar.close()
        self.running.clear()
        if self.bar is not None:
            self.bar.close()
            self.bar = None


# ---------------------------------------------------------------------------------------------
# Backends
# ---------------------------------------------------------------------------------------------

Sink = Callable[[Trial, "Mapping[str, bytes] | None", "str | None"], None]
"""``sink(trial, files, error)``: a trial ended (files from a remote worker, or None)."""


def _available_cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _drain(progress: _Progress, get_all: Callable[[], list[Any]]) -> None:
    for index, steps in get_all():
        progress.update(index, steps)


def _run_local(todo: Sequence[Trial], workers: int, progress: _Progress, sink: Sink) -> None:
    """The trials in a pool of ``workers`` spawned processes, one fresh process per trial."""
    # BLAS threads per worker would oversubscribe the cores the workers already fill.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    context = multiprocessing.get_context("spawn")
    queue = context.Queue()
    extra: dict[str, Any] = {}
    if sys.version_info >= (3, 11):
        extra["max_tasks_per_child"] = 1
    executor = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=context,
        initializer=_init_local_worker,
        initargs=(os.getpid(), queue),
        **extra,
    )

    def get_all() -> list[Any]:
        items = []
        with contextlib.suppress(Exception):
            while True:
                items.append(queue.get_nowait())
        return items

    pending: dict[Future[None], Trial] = {}
    try:
        with _sigint_ignored():  # the workers are spawned by the first submits
            for trial in todo:
                pending[executor.submit(_local_trial, trial.index, trial.args.to_json())] = trial
        while pending:
            done, _ = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            _drain(progress, get_all)
            for future in done:
                trial = pending.pop(future)
                exc = future.exception()
                sink(trial, None, None if exc is None else f"{type(exc).__name__}: {exc}")
    except BaseException:
        # Interrupted: stop the running trials now rather than wait for them.
        for future in pending:
            future.cancel()
        for process in list((getattr(executor, "_processes", None) or {}).values()):
            with contextlib.suppress(Exception):
                process.terminate()
        raise
    finally:
        executor.shutdown(wait=True, cancel_futures=True)
        queue.close()
        queue.join_thread()


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Ignore ``SIGINT`` while workers start: they inherit it, so none prints a traceback."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise BackendUnavailableError(
            f"--backend ray needs Ray, which is not installed ({exc}): {SCALE_INSTALL} "
            '(in a checkout: pip install -e ".[scale]")'
        ) from exc
    return ray


def _probe(address: str) -> None:
    """Refuse a ``host:port`` (or ``ray://host:port``) address that no server listens on.

    ``ray.init`` waits for an unreachable cluster without a bound; a TCP connection with a
    timeout tells first. Other forms (``auto``) are left to Ray.

    Raises:
        RayConnectError: Naming the address and why.
    """
    hostport = address.split("://", 1)[1] if "://" in address else address
    host, sep, port_text = hostport.rpartition(":")
    if not sep or not port_text.isdigit():
        return
    host = host.strip("[]") or "127.0.0.1"
    try:
        with socket.create_connection((host, int(port_text)), timeout=_PROBE_TIMEOUT_S):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise RayConnectError(
            f"--ray-address {address!r}: cannot reach a Ray cluster there ({reason}); start one "
            "with 'ray start --head' on that machine, or check the address and port"
        ) from None


@contextlib.contextmanager
def _ray_session(address: str | None, workers: int | None) -> Iterator[Any]:
    """``ray``, connected: a new local instance (``address`` None), or the cluster's.

    An instance this process already started (``ray.init`` before the sweep) is used as is.

    Raises:
        BackendUnavailableError: Ray is not installed.
        RayConnectError: The cluster cannot be reached or refuses the connection.
    """
    ray = _import_ray()
    if ray.is_initialized():
        yield ray
        return
    quiet = {"log_to_driver": False, "logging_level": logging.WARNING}
    if address is None:
        # The local instance's workers inherit it: BLAS threads would oversubscribe the cores.
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
        ray.init(address="local", num_cpus=workers, include_dashboard=False, **quiet)
    else:
        _probe(address)
        try:
            ray.init(address=address, **quiet)
        except (ConnectionError, RuntimeError, ValueError, TimeoutError) as exc:
            with contextlib.suppress(Exception):
                ray.shutdown()
            raise RayConnectError(
                f"--ray-address {address!r}: cannot connect to the Ray cluster there "
                f"({type(exc).__name__}: {exc})"
            ) from None
    try:
        yield ray
    finally:
        ray.shutdown()


def _run_ray(
    ray: Any,
    todo: Sequence[Trial],
    workers: int,
    progress: _Progress,
    sink: Sink,
    sweep_dir: Path,
    token: str,
) -> None:
    """The trials as Ray tasks (one CPU each), at most ``workers`` in flight."""
    from ray.util.queue import Queue

    queue = Queue(actor_options={"num_cpus": 0})
    # One CPU a task: Ray sets OMP_NUM_THREADS=1 in its workers, torch gets one thread.
    task = ray.remote(_ray_trial).options(num_cpus=1)

    def get_all() -> list[Any]:
        with contextlib.suppress(Exception):
            size = queue.qsize()
            if size:
                return list(queue.get_nowait_batch(size))
        return []

    waiting = list(todo)
    pending: dict[Any, Trial] = {}
    try:
        while waiting or pending:
            while waiting and len(pending) < workers:
                trial = waiting.pop(0)
                ref = task.remote(trial.index, trial.args.to_json(), queue, str(sweep_dir), token)
                pending[ref] = trial
            done, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            _drain(progress, get_all)
            for ref in done:
                trial = pending.pop(ref)
                try:
                    files = ray.get(ref)
                except Exception as exc:  # the task raised, or its worker died
                    cause = getattr(exc, "cause", None) or exc
                    sink(trial, None, f"{type(cause).__name__}: {cause}")
                else:
                    sink(trial, files, None)
    except BaseException:
        for ref in pending:
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
        raise
    finally:
        with contextlib.suppress(Exception):
            queue.shutdown()


# ---------------------------------------------------------------------------------------------
# The sweep
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes:
        out: The sweep directory.
        runs_csv: ``runs.csv``.
        rows: Its rows (every finished run of the grid), in grid order.
        kept: Runs finished before this call, kept.
        computed: Runs trained and evaluated by this call.
        discarded: Unfinished run directories discarded (their trials ran again).
        failed: ``(trial label, error)`` of each trial that failed.
        leaderboard: What :func:`train.leaderboard.write_leaderboard` wrote, or ``None``
            without a finished run.
        outside: Finished run directories in ``DIR/runs`` that are not of this grid (left
            as they are, not in ``runs.csv``).
        backend: The backend.
        workers: Trials run at once.
        wall_s: Wall time [s].
    """

    out: Path
    runs_csv: Path
    rows: list[dict[str, Any]]
    kept: int
    computed: int
    discarded: int
    failed: list[tuple[str, str]]
    leaderboard: Leaderboard | None
    outside: int
    backend: str
    workers: int
    wall_s: float


@contextlib.contextmanager
def _sweep_lock(out: Path) -> Iterator[None]:
    from filelock import FileLock, Timeout

    path = out / LOCK_NAME
    lock = FileLock(str(path), timeout=0)
    try:
        lock.acquire()
    except Timeout:  # a TimeoutError, so an OSError: caught first
        raise SweepBusyError(
            f"{str(out)!r} is in use by another nlink-train sweep (it holds {str(path)!r}); "
            "wait for it to finish or choose another --out"
        ) from None
    except OSError as exc:
        raise SweepError(f"cannot create the lock file {str(path)!r}: {exc}", "out") from None
    try:
        yield
    finally:
        lock.release()


def _count_outside(out: Path, trials: Sequence[Trial]) -> int:
    ours = {t.run for t in trials}
    found = 0
    for config in (out / RUNS_DIR).glob(f"*/*/{CONFIG_FILE}"):
        run = config.parent.relative_to(out).as_posix()
        if run not in ours:
            found += 1
    return found


def _check_workers(workers: Any) -> int | None:
    if workers is None:
        return None
    if not _is_int(workers, 1):
        raise SweepError(f"workers must be an integer >= 1, got {workers!r}", "workers")
    return int(workers)


def run_sweep(
    config: SweepConfig,
    out: str | Path,
    *,
    backend: str = "local",
    workers: int | None = None,
    ray_address: str | None = None,
    progress: bool = True,
    bootstrap_reps: int | None = None,
) -> SweepResult:
    """Run the grid's trials that are not finished in ``out``, then write the leaderboard.

    Args:
        config: The grid and the trainer's settings.
        out: The sweep directory (created).
        backend: ``"local"`` (a process pool) or ``"ray"``.
        workers: Trials at once; default the available cores (local, at most the trials to
            run) or the cluster's CPUs (Ray). With Ray and no ``ray_address`` it is also the
            local instance's CPU count.
        ray_address: The running Ray cluster (``host:6379``, ``ray://host:10001``, ``auto``);
            ``None`` starts a local instance for the sweep. Only with ``backend="ray"``.
        progress: Show progress on stderr (bars on a terminal, else a line per trial).
        bootstrap_reps: Bootstrap resamples of the leaderboard's intervals (default
            :data:`train.leaderboard.BOOTSTRAP_REPS`).

    Returns:
        What was done (:class:`SweepResult`); failed trials are listed there, not raised.

    Raises:
        SweepError: Bad arguments, ``out`` not writable, or a finished run in ``out`` trained
            under other settings (before any trial runs).
        ArgsError: A trial's settings are bad (before any trial runs).
        BackendUnavailableError: Ray (``backend="ray"``) or rliable is not installed.
        RayConnectError: The Ray cluster cannot be reached.
        SweepBusyError: Another sweep holds ``out``.
        SweepInterruptedError: Ctrl-C (the finished runs are kept; call again to resume).
    """
    from train import leaderboard as board

    start = time.perf_counter()
    if backend not in BACKENDS:
        raise SweepError(f"backend must be one of {BACKENDS}, got {backend!r}", "backend")
    workers = _check_workers(workers)
    if ray_address is not None:
        if backend != "ray":
            raise SweepError(
                f"ray_address {ray_address!r} needs backend 'ray', got {backend!r}", "ray_address"
            )
        if not isinstance(ray_address, str) or not ray_address.strip():
            raise SweepError(
                f"ray_address must be a non-empty address, got {ray_address!r}", "ray_address"
            )
    reps = board.BOOTSTRAP_REPS if bootstrap_reps is None else bootstrap_reps
    if not _is_int(reps, 1):
        raise SweepError(
            f"bootstrap_reps must be an integer >= 1, got {bootstrap_reps!r}", "bootstrap_reps"
        )
    if not isinstance(config, SweepConfig):
        raise SweepError(f"config must be a SweepConfig, got {config!r}", "config")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        trials = config.trials(out)
    for message in dict.fromkeys(str(w.message) for w in caught):
        warnings.warn(message, UserWarning, stacklevel=2)  # once each, not once per trial
    if backend == "ray":
        _import_ray()
    try:
        board.require_rliable()
    except ImportError as exc:
        raise BackendUnavailableError(str(exc)) from exc
    from baselines.evaluation.runner import prepare_output_dir

    try:
        out_dir = prepare_output_dir(
            out,
            files=(RUNS_CSV, board.LEADERBOARD_CSV, board.LEADERBOARD_MD, board.PROFILE_PNG),
            directories=(RUNS_DIR,),
        )
    except ValueError as exc:
        raise SweepError(str(exc), "out") from None
    with _sweep_lock(out_dir):
        return _run_locked(trials, out_dir, backend, workers, ray_address, progress, reps, start)


def _run_locked(
    trials: Sequence[Trial],
    out: Path,
    backend: str,
    workers: int | None,
    ray_address: str | None,
    show: bool,
    reps: int,
    start: float,
) -> SweepResult:
    from train import leaderboard as board

    finished: dict[int, list[dict[str, Any]]] = {}
    stale: list[Trial] = []
    for trial in trials:
        run_dir = out / trial.run
        done, differences = _finished(run_dir, trial.args)
        if differences:
            listed = ", ".join(f"{k} {old!r} (this sweep: {new!r})" for k, old, new in differences)
            raise SweepError(
                f"{str(run_dir)!r} holds a finished run trained under other settings: {listed}; "
                "choose another --out, or remove that run to train it again",
                "out",
            )
        if done:
            finished[trial.index] = run_rows(out, trial)
        elif run_dir.exists():
            stale.append(trial)
    todo = [t for t in trials if t.index not in finished]
    kept = len(finished)
    runs_csv = out / RUNS_CSV
    failed: list[tuple[str, str]] = []
    computed = 0
    used_workers = 0
    session: contextlib.AbstractContextManager[Any] = contextlib.nullcontext(None)
    if backend == "ray" and todo:
        session = _ray_session(ray_address, workers)
    with session as ray:  # connected (or refused) before anything is discarded
        for trial in stale:
            shutil.rmtree(out / trial.run, ignore_errors=True)
        _write_runs_csv(runs_csv, _flatten(finished))
        if ray is not None:
            cluster = int(ray.cluster_resources().get("CPU", 1))
            used_workers = workers or max(1, cluster)
        elif todo:
            used_workers = workers or max(1, min(_available_cores(), len(todo)))
        progress = _Progress(show, trials, kept, backend, used_workers)

        def sink(trial: Trial, files: Mapping[str, bytes] | None, error: str | None) -> None:
            nonlocal computed
            rows = None
            if error is None:
                try:
                    if files is not None:
                        _unpack(files, out / trial.run, trial.args)
                    rows = run_rows(out, trial)
                except (OSError, ValueError, KeyError) as exc:
                    error = f"{type(exc).__name__}: {exc}"
            if rows is None:
                failed.append((trial.label, error or "unknown error"))
            else:
                finished[trial.index] = rows
                computed += 1
                for row in rows:
                    _append_runs_csv(runs_csv, row)
            progress.finished(trial.index, None if rows is None else rows[0], error)

        try:
            if todo and ray is not None:
                token = uuid.uuid4().hex
                token_path = out / _TOKEN_FILE
                token_path.write_text(token, encoding="utf-8")
                try:
                    _run_ray(ray, todo, used_workers, progress, sink, out, token)
                finally:
                    token_path.unlink(missing_ok=True)
            elif todo:
                _run_local(todo, used_workers, progress, sink)
        except KeyboardInterrupt:
            progress.close()
            _write_runs_csv(runs_csv, _flatten(finished))
            raise SweepInterruptedError(len(finished), len(trials)) from None
        finally:
            progress.close()
    rows = _flatten(finished)
    _write_runs_csv(runs_csv, rows)
    result_board = board.write_leaderboard(rows, out, reps=reps) if rows else None
    return SweepResult(
        out=out,
        runs_csv=runs_csv,
        rows=rows,
        kept=kept,
        computed=computed,
        discarded=len(stale),
        failed=failed,
        leaderboard=result_board,
        outside=_count_outside(out, trials),
        backend=backend,
        workers=used_workers,
        wall_s=time.perf_counter() - start,
    )


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------

_FLAGS = {
    "n_links": "--n-links",
    "seeds": "--seeds",
    "seed": "--seeds",
    "action_modes": "--action-mode",
    "action_mode": "--action-mode",
    "max_step_degs": "--max-step-deg",
    "max_step_deg": "--max-step-deg",
    "total_timesteps": "--total-timesteps",
    "eval_episodes": "--eval-episodes",
    "workers": "--workers",
    "backend": "--backend",
    "ray_address": "--ray-address",
    "out": "--out",
    "out_dir": "--out",
}
"""The flag of each setting a message names."""

_SWEPT_FLAGS = {
    "seed": "the sweep sets each run's seed: use --seeds S [S ...]",
    "out_dir": "the sweep places the runs: use --out DIR",
    "overwrite": "a sweep keeps its finished runs: remove a run directory to train it again",
    "progress_bar": "the sweep shows its own progress: use --no-progress to hide it",
}


def _int_flag(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None


def _float_flag(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None


def build_parser(prog: str = _PROG) -> argparse.ArgumentParser:
    """The parser of the sweep's own flags (the trainer's other flags pass through)."""
    parser = argparse.ArgumentParser(
        prog=prog,
        allow_abbrev=False,
        description=(
            "Train and evaluate one nlink-train ppo run per trial of the grid n-links x "
            "max-step-deg x action-mode x seeds, on a process pool or a Ray cluster. Writes "
            "DIR/runs/n<N>__<mode>__<step>deg/NLinkChain-v0__ppo__<seed>/ (one standard run "
            "directory per trial), DIR/runs.csv (one row per run and length evaluated: settings "
            "and evaluation), "
            "DIR/leaderboard.csv and .md (IQM and 95 % stratified-bootstrap CIs over the "
            "seeds, rliable) and DIR/performance_profile.png. Rerunning the same command "
            "resumes: finished runs are kept, unfinished ones run again."
        ),
        epilog=(
            "Every other flag of 'nlink-train ppo' (see its --help) sets the trainer of every "
            "trial, e.g. --num-envs 8 --curriculum distance --eval-max-cycles 5000. Exit "
            "status: 0; 1 if a trial failed (the others are kept); 2 on bad input, a missing "
            "package, an unreachable Ray cluster or a busy DIR (before any trial); 130 on "
            "Ctrl-C (rerun to resume)."
        ),
    )
    parser.add_argument("--n-links", type=_int_flag, nargs="+", required=True, metavar="N")
    parser.add_argument("--seeds", type=_int_flag, nargs="+", required=True, metavar="S")
    parser.add_argument(
        "--action-mode",
        nargs="+",
        required=True,
        metavar="M",
        help="joints and / or cyclic",
    )
    parser.add_argument(
        "--max-step-deg",
        type=_float_flag,
        nargs="+",
        default=[10.0],
        metavar="S",
        help="largest joint moves per step [deg] (default: 10)",
    )
    parser.add_argument(
        "--total-timesteps", type=_int_flag, required=True, metavar="T", help="per run"
    )
    parser.add_argument(
        "--eval-episodes",
        type=_int_flag,
        default=100,
        metavar="E",
        help="evaluation episodes per run (default: 100)",
    )
    parser.add_argument(
        "--backend",
        default="local",
        metavar="{local,ray}",
        help="local: a process pool (default); ray: Ray tasks (" + SCALE_INSTALL + ")",
    )
    parser.add_argument(
        "--workers",
        type=_int_flag,
        default=None,
        metavar="K",
        help=(
            "trials at once (default: the available cores, at most the trials to run; with "
            "Ray the cluster's CPUs). More than the cores only slows each trial"
        ),
    )
    parser.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help=(
            "a running Ray cluster (HEAD:6379, ray://HEAD:10001, or auto); default: a local "
            "Ray instance started for the sweep. Needs --backend ray"
        ),
    )
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="sweep directory")
    parser.add_argument(
        "--no-progress",
        action="store_true",
        help=(
            "hide the progress (by default bars of the trials and their steps when stderr is "
            "a terminal, else a line per finished trial)"
        ),
    )
    return parser


def _refuse_swept(parser: argparse.ArgumentParser, rest: Sequence[str]) -> None:
    for token in rest:
        if not token.startswith("--"):
            continue
        name = token[2:].split("=", 1)[0].replace("-", "_")
        for field_name in (name, name[3:] if name.startswith("no_") else None):
            if field_name in _SWEPT_FLAGS:
                parser.error(f"argument {token.split('=', 1)[0]}: {_SWEPT_FLAGS[field_name]}")


def _flag_for(field_name: str | None) -> str:
    if field_name is None:
        return ""
    return _FLAGS.get(field_name) or flag_of(field_name)


@contextlib.contextmanager
def _warnings_as_lines(prog: str) -> Iterator[None]:
    """Show each distinct warning once, as one ``prog: warning: ...`` line on stderr."""
    seen: set[str] = set()

    def show(message: Any, category: Any, filename: Any, lineno: Any, *rest: Any) -> None:
        text = str(message)
        if text not in seen:
            seen.add(text)
            print(f"{prog}: warning: {text}", file=sys.stderr)

    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = show
        yield


def main(argv: Sequence[str] | None = None, prog: str = _PROG) -> int:
    """Command-line entry of ``nlink-train sweep``.

    Returns:
        The exit status: 0; 1 if a trial failed (the finished runs are kept and in the
        leaderboard); 2 on bad input, a missing package (Ray, rliable), an unreachable Ray
        cluster, a busy or unwritable ``--out``, or a finished run trained under other
        settings (all before any trial); 130 on Ctrl-C.
    """
    parser = build_parser(prog)
    options, rest = parser.parse_known_args(list(sys.argv[1:] if argv is None else argv))
    _refuse_swept(parser, rest)
    if options.backend not in BACKENDS:
        parser.error(f"argument --backend: must be one of {BACKENDS}, got {options.backend!r}")
    if options.ray_address is not None and options.backend != "ray":
        parser.error(f"argument --ray-address: needs --backend ray (got {options.backend!r})")
    try:
        with _warnings_as_lines(prog):
            base = parse_args(list(rest), prog)  # the trainer's flags; exits 2 naming one
            config = SweepConfig(
                n_links=tuple(options.n_links),
                seeds=tuple(options.seeds),
                action_modes=tuple(options.action_mode),
                total_timesteps=options.total_timesteps,
                eval_episodes=options.eval_episodes,
                max_step_degs=tuple(options.max_step_deg),
                base=base,
            )
            result = run_sweep(
                config,
                options.out,
                backend=options.backend,
                workers=options.workers,
                ray_address=options.ray_address,
                progress=not options.no_progress,
            )
    except (SweepError, ArgsError) as exc:
        flag = _flag_for(exc.field)
        parser.error(f"argument {flag}: {exc}" if flag else str(exc))
    except (BackendUnavailableError, RayConnectError, SweepBusyError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except SweepInterruptedError as exc:
        print(
            f"{prog}: interrupted: {exc.finished} of {exc.total} runs finished (kept); run the "
            "same command again to resume",
            file=sys.stderr,
        )
        return 130
    except KeyboardInterrupt:
        print(f"{prog}: interrupted before any trial ran", file=sys.stderr)
        return 130
    print(
        f"{len(result.rows)} of {len(result.rows) + len(result.failed)} runs finished "
        f"({result.kept} kept, {result.computed} run, {result.discarded} unfinished discarded) "
        f"on {result.backend} in {result.wall_s:.1f} s\nruns:        {result.runs_csv}"
    )
    if result.leaderboard is not None:
        print(
            f"leaderboard: {result.leaderboard.md_path}\n"
            f"             {result.leaderboard.csv_path}\n"
            f"figure:      {result.leaderboard.figure}\n"
        )
        print(result.leaderboard.md_path.read_text(encoding="utf-8"), end="")
    if result.outside:
        print(
            f"note: {result.outside} run director{'ies' if result.outside != 1 else 'y'} under "
            f"{result.out / RUNS_DIR} are not of this grid (left as they are, not in runs.csv)"
        )
    if result.failed:
        for label, error in result.failed:
            print(f"{prog}: error: trial {label} failed: {error}", file=sys.stderr)
        print(
            f"{prog}: {len(result.failed)} trial(s) failed; their config.json holds the "
            "traceback; run the same command again to retry them",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main(prog="python -m train.sweep"))
