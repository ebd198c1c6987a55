"""The run directories of a sweep: finished or not, and their rows of ``runs.csv``.

:func:`run_state` sorts a trial's run directory, and deletes nothing: ``"absent"``;
``"unfinished"`` only where that is certain (``config.json`` says ``"training"``, ``"failed"``
or ``"interrupted"``, or ``"trained"`` without ``eval.md``, which the evaluation writes last;
or no ``config.json`` and no model: a trial cut short before its first write); ``"finished"``
(``"trained"``, the model, ``eval.md`` and an ``eval.csv`` of the learned policy, CCD and iCCD
at every chain length it evaluates over the sweep's episodes). Anything else is a damaged run
and refused (:class:`~train.sweep.settings.SweepError` naming the file and what is wrong): a
``config.json`` that does not parse, is not an object, has another status, args that are not
an object or hold a key :class:`~train.config.Args` does not know, or a finished run's
``eval.csv`` cut or incomplete, or of other episodes than its ``config.json`` names (another
split, first seed or count: ``nlink-train evaluate`` rewrote it); so is a finished run trained
under other settings, its evaluation episodes among them (the effective split, first seed and
count, :func:`train.eval_table.eval_range`: a resumed sweep never mixes splits). A
finished run gives one :class:`RunRow` per chain length (:func:`trial_rows`);
:data:`RUNS_TABLE` is ``runs.csv``'s typed table (:class:`baselines.evaluation.table.Table`:
``repr`` floats, appended row by row, rewritten atomically).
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

from baselines.evaluation.paired import PAIRED_COLUMNS
from baselines.evaluation.table import Table, write_atomic
from chain_env.arrays import short_repr
from train.config import CONFIG_FILE, Args
from train.eval_table import EVAL_CSV, EVAL_TABLE, MEASURED, EvalRow, eval_range
from train.sweep.settings import RUNS_DIR, SweepError, Trial, overrides

__all__ = [
    "RUNS_CSV",
    "RUNS_TABLE",
    "RUN_COLUMNS",
    "TIME_COLUMNS",
    "RunRow",
    "count_outside",
    "mark_failed",
    "read_runs_csv",
    "run_rows",
    "run_state",
    "trial_rows",
]

RUNS_CSV = "runs.csv"

Measured = Annotated[float, MEASURED]


@dataclass(frozen=True)
class RunRow:
    """One row of ``runs.csv``: a finished run evaluated at one chain length.

    The run directory (relative to the sweep's), its env id and algorithm, the chain length
    evaluated (``n_links``; a size-generalising run trained at ``train_n_links`` has one row
    per length of its ``eval_n_links``, evaluated zero-shot), the settings (``overrides``: the
    trainer settings that differ from its algorithm's defaults, as JSON), the timesteps
    trained, the learned policy's evaluation (``SUMMARY_COLUMNS`` of
    :mod:`baselines.evaluation.episodes`) on the episodes of ``split`` from ``eval_seed``,
    CCD's and iCCD's success and median cycles on the same episodes, the learned policy's
    paired statistics against CCD and both capped 90th percentiles (from ``eval.csv``:
    :mod:`baselines.evaluation.paired`), and the wall times
    (:data:`TIME_COLUMNS`; ``nan`` where a run did not record them).
    """

    run: str
    env_id: str
    algo: str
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
    split: str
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
    median_ratio: Measured
    median_ratio_ci_low: Measured
    median_ratio_ci_high: Measured
    share_won: Measured
    share_won_ci_low: Measured
    share_won_ci_high: Measured
    share_tied: Measured
    cycles_p90_capped: Measured
    ccd_cycles_p90_capped: Measured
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
_EVAL_FIELDS = frozenset({"eval_split", "eval_episodes", "eval_seed"})
"""Fields compared by what they mean together: the episodes (:func:`eval_range`)."""


_SOLVERS = ("CCD", "iCCD")
"""The eval.csv rows beside the learned policy's (named by its algorithm)."""
_MODEL = "model.zip"
_EVAL_MD = "eval.md"  # written last by the evaluation (train.evaluate imports torch)
_UNFINISHED = ("training", "failed", "interrupted")
"""The statuses ``nlink-train ppo`` leaves in a run it did not finish."""


def _damaged(path: Path, what: str, run_dir: Path | None = None) -> SweepError:
    """The refusal of a damaged run directory (by default ``path``'s): the file, what is wrong."""
    run_dir = path.parent if run_dir is None else run_dir
    return SweepError(
        f"{str(path)!r} {what}: a damaged run, left as it is; repair it, or remove "
        f"{str(run_dir)!r} to train that run again",
        "out",
    )


def read_config(run_dir: Path) -> dict[str, Any]:
    """A run directory's ``config.json``: a JSON object with a status ``nlink-train ppo`` writes.

    Raises:
        SweepError: Naming the file: it cannot be read, does not parse, is not an object, or
            its ``status`` is not one of ``"trained"``, ``"training"``, ``"failed"``,
            ``"interrupted"``.
    """
    path = run_dir / CONFIG_FILE
    try:
        config = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise _damaged(path, f"cannot be read ({exc.strerror or type(exc).__name__})") from None
    except UnicodeDecodeError:
        raise _damaged(path, "is not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        raise _damaged(path, f"does not parse as JSON ({exc})") from None
    except RecursionError:
        raise _damaged(path, "is JSON nested too deep to read") from None
    if not isinstance(config, dict):
        raise _damaged(path, f"holds {type(config).__name__}, not a run's config object")
    status = config.get("status")
    if status != "trained" and status not in _UNFINISHED:
        known = ", ".join(map(repr, ("trained", *_UNFINISHED)))
        raise _damaged(path, f"has status {short_repr(status)}, none of {known}")
    return config


def _check_finished_config(path: Path, config: Mapping[str, Any], args: Args) -> None:
    """Refuse a finished run's ``config.json`` whose args or counts are not a run's."""
    saved = config.get("args")
    if not isinstance(saved, dict):
        raise _damaged(path, f"has args {short_repr(saved)}, not an object of settings")
    unknown = sorted(set(saved) - set(args.to_json()))
    if unknown:
        names = ", ".join(short_repr(name) for name in unknown[:5])
        raise _damaged(path, f"has args of no setting nlink-train ppo knows ({names})")
    differences = _differences(saved, args)
    if differences:
        listed = ", ".join(f"{k} {old!r} (this sweep: {new!r})" for k, old, new in differences)
        raise SweepError(
            f"{str(path.parent)!r} holds a finished run trained under other settings: {listed}; "
            "choose another --out, or remove that run to train it again",
            "out",
        )
    timesteps = config.get("timesteps", 0)
    if isinstance(timesteps, bool) or not isinstance(timesteps, int) or timesteps < 0:
        raise _damaged(path, f"has timesteps {short_repr(timesteps)}, not a count")


def _read_eval(run_dir: Path, args: Args) -> dict[int, dict[str, EvalRow]]:
    """A finished run's ``eval.csv`` by chain length and policy.

    Raises:
        SweepError: Naming the file: missing, cut, not of this table, or without the learned
            policy, CCD and iCCD over the sweep's episodes at every chain length the run
            evaluates.
    """
    path = run_dir / EVAL_CSV
    try:
        rows, dropped = EVAL_TABLE.scan(path)
    except OSError as exc:
        raise _damaged(path, f"cannot be read ({exc.strerror or type(exc).__name__})") from None
    except ValueError as exc:
        raise _damaged(
            path,
            f"is not a run's eval.csv ({exc}; one of an older nlink-train: "
            "`nlink-train evaluate RUN_DIR` writes it again)",
        ) from None
    if dropped:
        raise _damaged(path, f"has {len(dropped)} line(s) that do not parse ({dropped[0]})")
    tables: dict[int, dict[str, EvalRow]] = {}
    for _, row in rows:
        tables.setdefault(row.n_links, {})[row.policy] = row
    for n in args.eval_sizes:
        table = tables.get(n, {})
        lacking = [name for name in _SOLVERS if name not in table]
        if len(set(table) - set(_SOLVERS)) != 1:
            lacking.insert(0, "the learned policy")
        if lacking:
            raise _damaged(path, f"has no row of {', '.join(lacking)} at n_links {n}")
    wanted = eval_range(args)
    for table in tables.values():
        for row in table.values():
            if (row.split, row.episodes, row.first_seed) != tuple(wanted):
                raise _damaged(
                    path,
                    f"has {_episodes_text((row.split, row.episodes, row.first_seed))} of "
                    f"{row.policy} at n_links {row.n_links}, where its config.json says "
                    f"{_episodes_text(wanted)}",
                )
    return tables


def _episodes_text(episodes: tuple[str, int, int]) -> str:
    split, count, seed = episodes
    return f"{count} episodes of the {split} split from seed {seed}"


def _differences(saved: Mapping[str, Any], args: Args) -> list[tuple[str, Any, Any]]:
    """The settings a saved run differs in; its evaluation episodes compared as a range.

    A setting the saved run lacks (its nlink-train predates the field) is compared as the
    field's default, the value that run trained with.
    """
    wanted = args.to_json()
    defaults = Args().to_json()
    found = [
        (name, saved.get(name), value)
        for name, value in wanted.items()
        if name not in _UNCOMPARED | _EVAL_FIELDS and saved.get(name, defaults.get(name)) != value
    ]
    try:
        theirs: Any = _episodes_text(eval_range(Args.from_json(saved)))
    except ValueError:
        theirs = {name: saved.get(name) for name in sorted(_EVAL_FIELDS)}
    mine = _episodes_text(eval_range(args))
    if theirs != mine:
        found.append(("evaluation", theirs, mine))
    return found


def run_state(run_dir: Path, args: Args) -> str:
    """What ``run_dir`` holds for a trial: ``"absent"``, ``"unfinished"`` or ``"finished"``.

    ``"unfinished"`` (to discard and run again) only where ``nlink-train ppo`` provably did not
    finish the run: its status says so, ``eval.md`` (the evaluation's last file) is missing, or
    there is no ``config.json`` (its first file) and no model.

    Raises:
        SweepError: The directory is damaged (naming the file and what is wrong), or holds a
            finished run trained under other settings.
    """
    if not run_dir.exists():
        if run_dir.is_symlink():
            raise _damaged(run_dir, "is a symbolic link to nothing", run_dir)
        return "absent"
    if not run_dir.is_dir():
        raise _damaged(run_dir, "is not a directory", run_dir)
    path = run_dir / CONFIG_FILE
    if not path.exists() and not path.is_symlink():
        if (run_dir / _MODEL).exists():
            raise _damaged(path, f"is missing, yet the directory holds {_MODEL}")
        return "unfinished"
    config = read_config(run_dir)
    if config["status"] != "trained" or not (run_dir / _EVAL_MD).exists():
        return "unfinished"
    _check_finished_config(path, config, args)
    if not (run_dir / _MODEL).is_file():
        raise _damaged(run_dir / _MODEL, "is missing, yet config.json says the run is trained")
    _read_eval(run_dir, args)
    return "finished"


def mark_failed(run_dir: Path, error: str) -> bool:
    """Mark a trial that died without a word failed: its ``config.json`` still says "training".

    Its worker died (a signal) or the backend lost it; ``error`` says so. A ``config.json`` that
    says anything else is left as it is.

    Returns:
        Whether ``config.json`` holds a traceback of the failure (``nlink-train ppo`` wrote it).
    """
    path = run_dir / CONFIG_FILE
    try:
        config = read_config(run_dir)
    except SweepError:
        return False
    if config["status"] == "training":
        kind, _, message = error.partition(": ")
        config["status"] = "failed"
        config["error"] = {"type": kind, "message": message or error, "traceback": None}
        try:
            write_atomic(path, json.dumps(config, indent=2) + "\n")
        except OSError:
            pass  # the failure is reported all the same; the next sweep discards the run
        return False
    error_record = config.get("error")
    return (
        config["status"] == "failed"
        and isinstance(error_record, dict)
        and isinstance(error_record.get("traceback"), str)
    )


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
        ValueError: If the run directory does not hold a finished run's files (a
            :class:`~train.sweep.settings.SweepError` where it is damaged).
    """
    run_dir = Path(sweep_dir) / trial.run
    args = trial.args
    if run_state(run_dir, args) != "finished":
        raise ValueError(f"{str(run_dir)!r} holds no finished run (config.json and eval.csv)")
    config = read_config(run_dir)
    tables = _read_eval(run_dir, args)
    eval_wall = _eval_wall(run_dir, args)
    rows = []
    for n in args.eval_sizes:
        table = tables[n]
        ppo = next(row for name, row in table.items() if name not in _SOLVERS)
        ccd, iccd = (table[name] for name in _SOLVERS)
        rows.append(
            RunRow(
                run=trial.run,
                env_id=args.env_id,
                algo=args.algo,
                n_links=n,
                train_n_links=args.n_links,
                max_step_deg=args.max_step_deg,
                action_mode=args.action_mode,
                schedule=args.schedule,
                seed=args.seed,
                total_timesteps=args.total_timesteps,
                num_envs=args.num_envs,
                eval_episodes=args.eval_episodes,
                eval_seed=eval_range(args).seed,
                split=eval_range(args).split,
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
                **{name: getattr(ppo, name) for name in PAIRED_COLUMNS},
                ccd_cycles_p90_capped=ccd.cycles_p90_capped,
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
