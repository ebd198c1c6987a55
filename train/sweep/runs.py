"""The run directories of a sweep: finished or not, and their rows of ``runs.csv``.

A run directory is finished when its ``config.json`` says ``"trained"``, its model is there
and its ``eval.csv`` (:data:`train.eval_table.EVAL_TABLE`) holds PPO, CCD and iCCD at every
chain length it evaluates, over the sweep's episodes, with ``eval.md`` (written last). A
finished run gives one :class:`RunRow` per chain length (:func:`trial_rows`); :data:`RUNS_TABLE`
is ``runs.csv``'s typed table (:class:`baselines.evaluation.table.Table`: ``repr`` floats,
appended row by row, rewritten atomically).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from baselines.evaluation.table import Table
from train.config import CONFIG_FILE, Args
from train.eval_table import EVAL_CSV, EVAL_TABLE, MEASURED, EvalRow
from train.sweep.settings import RUNS_DIR, Trial, overrides

__all__ = [
    "RUNS_CSV",
    "RUNS_TABLE",
    "RUN_COLUMNS",
    "TIME_COLUMNS",
    "RunRow",
    "count_outside",
    "finished",
    "read_runs_csv",
    "run_rows",
    "trial_rows",
]

RUNS_CSV = "runs.csv"

Measured = Annotated[float, MEASURED]


@dataclass(frozen=True)
class RunRow:
    """One row of ``runs.csv``: a finished run evaluated at one chain length.

    The run directory (relative to the sweep's), the chain length evaluated (``n_links``; a
    size-generalising run trained at ``train_n_links`` has one row per length of its
    ``eval_n_links``, evaluated zero-shot), the settings (``overrides``: the trainer settings
    that differ from ``nlink-train ppo``'s defaults, as JSON), the timesteps trained, PPO's
    evaluation (:data:`baselines.evaluation.episodes.SUMMARY_COLUMNS`), CCD's and iCCD's
    success and median cycles on the same episodes, and the wall times (:data:`TIME_COLUMNS`;
    ``nan`` where a run did not record them).
    """

    run: str
    env_id: str
    n_links: int
    train_n_links: int
    max_step_deg: float
    action_mode: str
    schedule: str
    seed: int
    total_timesteps: int
    num_envs: int
    eval_episodes: int
    eval_seed: int
    eval_max_cycles: int
    overrides: str
    timesteps: int
    successes: int
    success_rate: Measured
    cycles_median: Measured
    cycles_p90: Measured
    joint_updates_median: Measured
    final_error_median: Measured
    ccd_success_rate: Measured
    ccd_cycles_median: Measured
    iccd_success_rate: Measured
    iccd_cycles_median: Measured
    train_wall_s: Measured
    train_fps: Measured
    eval_wall_s: Measured

    @property
    def key(self) -> tuple[str, int]:
        """The row's identity: run directory and chain length."""
        return (self.run, self.n_links)


RUNS_TABLE: Table[RunRow] = Table(RunRow, kind="sweep's runs.csv", writer="nlink-train sweep")
RUN_COLUMNS: tuple[str, ...] = RUNS_TABLE.columns
"""The columns of ``runs.csv`` (:class:`RunRow`'s fields)."""
TIME_COLUMNS: tuple[str, ...] = ("train_wall_s", "train_fps", "eval_wall_s")
"""The columns of ``runs.csv`` that depend on the machine, not on the run's settings."""
_UNCOMPARED = frozenset({"out_dir", "overwrite", "progress_bar"})
"""Fields a kept run may differ in (where it lies, how it showed its progress)."""


def read_config(run_dir: Path) -> dict[str, Any] | None:
    """A run directory's ``config.json``, or ``None`` where it is missing or holds no args."""
    try:
        config = json.loads((run_dir / CONFIG_FILE).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return config if isinstance(config, dict) and isinstance(config.get("args"), dict) else None


def _read_eval(run_dir: Path, args: Args) -> dict[int, dict[str, EvalRow]] | None:
    """``eval.csv`` by chain length and policy; ``None`` unless every length has all three."""
    tables: dict[int, dict[str, EvalRow]] = {}
    try:
        rows, dropped = EVAL_TABLE.read(run_dir / EVAL_CSV)
    except (OSError, ValueError):
        return None
    if dropped:
        return None
    for row in rows:
        tables.setdefault(row.n_links, {})[row.policy] = row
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


def finished(run_dir: Path, args: Args) -> tuple[bool, list[tuple[str, Any, Any]]]:
    """Whether ``run_dir`` holds a finished run, and how its settings differ from ``args``.

    Finished: ``config.json`` says ``"trained"``, the model is there, and ``eval.csv`` holds
    PPO, CCD and iCCD over ``args.eval_episodes`` episodes, with ``eval.md`` (written last).
    """
    config = read_config(run_dir)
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
    complete = all(
        row.episodes == args.eval_episodes for table in tables.values() for row in table.values()
    )
    return complete, []


def _number(text: Any) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def _eval_wall(run_dir: Path, args: Args) -> dict[int, float]:
    """Seconds of the evaluation episodes by chain length, from ``episodes.csv``."""
    wall: dict[int, float] = {}
    try:
        with (run_dir / "episodes.csv").open(newline="", encoding="utf-8") as handle:
            for episode in csv.DictReader(handle):
                n = int(episode.get("n_links") or args.n_links)
                wall[n] = wall.get(n, 0.0) + _number(episode.get("time_s"))
    except (OSError, UnicodeDecodeError, csv.Error, ValueError):
        return {}
    return wall


def run_rows(sweep_dir: str | Path, trial: Trial) -> list[dict[str, Any]]:
    """The ``runs.csv`` rows of a finished trial as mappings (:func:`trial_rows`).

    Raises:
        ValueError: If the run directory does not hold a finished run's files.
    """
    return [dataclasses.asdict(row) for row in trial_rows(sweep_dir, trial)]


def trial_rows(sweep_dir: str | Path, trial: Trial) -> list[RunRow]:
    """The ``runs.csv`` rows of a finished trial, one per chain length it was evaluated at.

    Raises:
        ValueError: If the run directory does not hold a finished run's files.
    """
    run_dir = Path(sweep_dir) / trial.run
    args = trial.args
    config = read_config(run_dir)
    tables = _read_eval(run_dir, args)
    if config is None or tables is None:
        raise ValueError(f"{str(run_dir)!r} holds no finished run (config.json and eval.csv)")
    eval_wall = _eval_wall(run_dir, args)
    rows = []
    for n in args.eval_sizes:
        table = tables[n]
        ppo, ccd, iccd = table["PPO"], table["CCD"], table["iCCD"]
        rows.append(
            RunRow(
                run=trial.run,
                env_id=args.env_id,
                n_links=n,
                train_n_links=args.n_links,
                max_step_deg=args.max_step_deg,
                action_mode=args.action_mode,
                schedule=args.schedule,
                seed=args.seed,
                total_timesteps=args.total_timesteps,
                num_envs=args.num_envs,
                eval_episodes=args.eval_episodes,
                eval_seed=args.eval_seed,
                eval_max_cycles=args.eval_cap(n),
                overrides=overrides(args),
                timesteps=int(config.get("timesteps", 0)),
                successes=ppo.successes,
                success_rate=ppo.success_rate,
                cycles_median=ppo.cycles_median,
                cycles_p90=ppo.cycles_p90,
                joint_updates_median=ppo.joint_updates_median,
                final_error_median=ppo.final_error_median,
                ccd_success_rate=ccd.success_rate,
                ccd_cycles_median=ccd.cycles_median,
                iccd_success_rate=iccd.success_rate,
                iccd_cycles_median=iccd.cycles_median,
                train_wall_s=_number(config.get("train_wall_s")),
                train_fps=_number(config.get("train_fps")),
                eval_wall_s=round(eval_wall.get(n, math.nan), 3),
            )
        )
    return rows


def read_runs_csv(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a ``runs.csv``, typed (ints, floats; ``nan`` where a value is missing).

    Raises:
        ValueError: If the file cannot be read, its header is not :data:`RUN_COLUMNS`, or a
            line does not parse.
    """
    try:
        rows, dropped = RUNS_TABLE.read(path)
    except OSError as exc:
        raise ValueError(f"cannot read {str(path)!r}: {exc}") from exc
    if dropped:
        raise ValueError(f"{str(path)!r}: {dropped} line(s) do not parse as runs.csv rows")
    return [dataclasses.asdict(row) for row in rows]


def count_outside(out: Path, trials: list[Trial]) -> int:
    """Finished-looking run directories under ``out/runs`` that are not of ``trials``."""
    ours = {t.run for t in trials}
    found = 0
    for config in (out / RUNS_DIR).glob(f"*/*/{CONFIG_FILE}"):
        if config.parent.relative_to(out).as_posix() not in ours:
            found += 1
    return found
