"""The sweep itself: check everything, keep the finished runs, run the others, rank them.

:func:`run_sweep` checks the grid, the backend, rliable and the sweep directory before any
trial (:func:`baselines.evaluation.lock.prepare_output_dir`), locks the directory to this sweep
(:func:`baselines.evaluation.lock.output_lock`), sorts every trial's run directory
(:func:`train.sweep.runs.run_state`: a damaged one, or a finished run under other settings, is
refused before anything is deleted), keeps the finished runs, discards the unfinished ones,
runs the other trials on the backend (:mod:`train.sweep.backends`), appends each finished
run's rows to ``runs.csv`` as it ends (a trial that died without a word, its ``config.json``
still ``"training"``, is marked ``"failed"``), then rewrites ``runs.csv`` in grid order and
writes the leaderboard (:mod:`train.leaderboard`, on the runs' reported split),
``selection.md`` (:mod:`train.selection`: the run chosen per task or action mode and max
step, and algorithm, on the runs' ``validation.csv``) and the learning curves over the seeds
(:mod:`train.curves`: ``curves.csv``, ``figures/curve__<task>.png``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import shutil
import time
import uuid
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from baselines.cores import available_cores
from baselines.evaluation.lock import output_lock, prepare_output_dir
from train.config import CONFIG_FILE
from train.curves import CURVES_CSV, FIGURES_DIR, Curves, write_curves
from train.leaderboard import Leaderboard
from train.selection import SELECTION_MD, write_selection
from train.sweep import backends
from train.sweep.progress import SweepProgress
from train.sweep.runs import (
    RUNS_CSV,
    RUNS_TABLE,
    RunRow,
    count_outside,
    mark_failed,
    run_state,
    trial_rows,
)
from train.sweep.settings import (
    BACKENDS,
    LEGACY_ENV_ID,
    PROG,
    RUNS_DIR,
    BackendUnavailableError,
    SweepBusyError,
    SweepConfig,
    SweepError,
    SweepInterruptedError,
    Trial,
    check_trial_workers,
    is_count,
)

__all__ = ["LOCK_NAME", "SweepResult", "run_sweep"]

LOCK_NAME = ".nlink-train-sweep.lock"
"""The lock file of a sweep's directory: one sweep writes it at a time."""


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes:
        out: The sweep directory.
        runs_csv: ``runs.csv``.
        rows: Its rows (every finished run of the grid), in grid order, as mappings.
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
        selection: ``selection.md``, the run chosen on the runs' ``validation.csv`` per task
            and algorithm (:mod:`train.selection`), or ``None`` without a finished run.
        curves: ``curves.csv`` and the figures (:func:`train.curves.write_curves`), or
            ``None`` without a finished run.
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
    selection: Path | None = None
    curves: Curves | None = None


def _check_arguments(config: Any, backend: Any, ray_address: Any, bootstrap_reps: Any) -> int:
    """Refuse bad arguments of :func:`run_sweep`; the bootstrap resamples to use."""
    from train import leaderboard as board

    if backend not in BACKENDS:
        raise SweepError(f"backend must be one of {BACKENDS}, got {backend!r}", "backend")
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
    if not is_count(reps, 1):
        raise SweepError(
            f"bootstrap_reps must be an integer >= 1, got {bootstrap_reps!r}", "bootstrap_reps"
        )
    if not isinstance(config, SweepConfig):
        raise SweepError(f"config must be a SweepConfig, got {config!r}", "config")
    return reps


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
            run; :func:`baselines.cores.available_cores`) or the cluster's CPUs (Ray). With
            Ray and no ``ray_address`` it is also the local instance's CPU count.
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
    reps = _check_arguments(config, backend, ray_address, bootstrap_reps)
    workers = check_trial_workers(workers)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        trials = config.trials(out)
    for message in dict.fromkeys(str(w.message) for w in caught):
        warnings.warn(message, UserWarning, stacklevel=2)  # once each, not once per trial
    if backend == "ray":
        backends.import_ray()
    try:
        board.require_rliable()
    except ImportError as exc:
        raise BackendUnavailableError(str(exc)) from exc
    try:
        out_dir = prepare_output_dir(
            out,
            files=(
                RUNS_CSV,
                board.LEADERBOARD_CSV,
                board.LEADERBOARD_MD,
                board.PROFILE_PNG,
                SELECTION_MD,
                CURVES_CSV,
            ),
            directories=(RUNS_DIR, FIGURES_DIR),
        )
    except ValueError as exc:
        raise SweepError(str(exc), "out") from None
    with output_lock(
        out_dir,
        LOCK_NAME,
        owner=PROG,
        busy=SweepBusyError,
        error=lambda text: SweepError(text, "out"),
    ):
        return _run_locked(trials, out_dir, backend, workers, ray_address, progress, reps, start)


def _flatten(done: Mapping[int, Sequence[RunRow]]) -> list[RunRow]:
    """The rows of the finished trials, in grid order."""
    return [row for index in sorted(done) for row in done[index]]


def _sort_out(trials: Sequence[Trial], out: Path) -> tuple[dict[int, list[RunRow]], list[Trial]]:
    """The rows of the finished trials (by index) and the trials left unfinished in ``out``.

    Raises:
        SweepError: A run directory is damaged, or a finished run was trained under other
            settings (nothing deleted yet).
    """
    done: dict[int, list[RunRow]] = {}
    stale: list[Trial] = []
    for trial in trials:
        state = run_state(out / trial.run, trial.args)
        if state == "finished":
            done[trial.index] = trial_rows(out, trial)
        elif state == "unfinished":
            stale.append(trial)
    return done, stale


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

    done, stale = _sort_out(trials, out)
    todo = [t for t in trials if t.index not in done]
    kept = len(done)
    runs_csv = out / RUNS_CSV
    failed: list[tuple[str, str]] = []
    computed = 0
    used_workers = 0
    session: contextlib.AbstractContextManager[Any] = contextlib.nullcontext(None)
    if backend == "ray" and todo:
        session = backends.ray_session(ray_address, workers)
    with session as ray:  # connected (or refused) before anything is discarded
        for trial in stale:
            shutil.rmtree(out / trial.run, ignore_errors=True)
        RUNS_TABLE.write(runs_csv, _flatten(done))
        if ray is not None:
            cluster = int(ray.cluster_resources().get("CPU", 1))
            used_workers = workers or max(1, cluster)
        elif todo:
            used_workers = workers or max(1, min(available_cores(), len(todo)))
        progress = SweepProgress(show, trials, kept, backend, used_workers)

        with RUNS_TABLE.appender(runs_csv) as appender:

            def sink(trial: Trial, files: Mapping[str, bytes] | None, error: str | None) -> None:
                nonlocal computed
                rows = None
                if error is None:
                    try:
                        if files is not None:
                            backends.unpack(files, out / trial.run, trial.args)
                        rows = trial_rows(out, trial)
                    except (OSError, ValueError, KeyError) as exc:
                        error = f"{type(exc).__name__}: {exc}"
                if rows is None:
                    error = error or "unknown error"
                    if mark_failed(out / trial.run, error):
                        error += f" (traceback in {out / trial.run / CONFIG_FILE})"
                    failed.append((trial.label, error))
                else:
                    done[trial.index] = rows
                    computed += 1
                    for row in rows:
                        appender.write(row)
                progress.finished(trial.index, None if rows is None else rows[0], error)

            try:
                _run_backend(ray, todo, used_workers, progress, sink, out)
            except KeyboardInterrupt:
                progress.close()
                appender.close()
                RUNS_TABLE.write(runs_csv, _flatten(done))
                raise SweepInterruptedError(len(done), len(trials)) from None
            finally:
                progress.close()
    rows = _flatten(done)
    RUNS_TABLE.write(runs_csv, rows)
    mappings = [dataclasses.asdict(row) for row in rows]
    result_board = board.write_leaderboard(mappings, out, reps=reps) if rows else None
    finished = [t for t in trials if t.index in done]
    selection = _write_selection(out, finished) if rows else None
    curves = write_curves(out, [out / t.run for t in finished]) if rows else None
    return SweepResult(
        out=out,
        runs_csv=runs_csv,
        rows=mappings,
        kept=kept,
        computed=computed,
        discarded=len(stale),
        failed=failed,
        leaderboard=result_board,
        selection=selection,
        curves=curves,
        outside=count_outside(out, list(trials)),
        backend=backend,
        workers=used_workers,
        wall_s=time.perf_counter() - start,
    )


def _write_selection(out: Path, finished: Sequence[Trial]) -> Path:
    """``selection.md``: the run chosen on validation per task and algorithm.

    A task is an env id, or on ``NLinkChain-v0`` an action mode and max step (its chain
    lengths together, as before algorithms were a grid axis: PPO's titles are unchanged).
    """
    groups: dict[str, list[Path]] = {}
    for trial in finished:
        a = trial.args
        algo = a.algo
        if a.env_id == LEGACY_ENV_ID:
            title = f"{a.action_mode} mode, max step {a.max_step_deg:g} deg"
            title += "" if algo == "ppo" else f", {algo.upper()}"
        else:
            title = f"{a.env_id}, {algo.upper()}"
        groups.setdefault(title, []).append(out / trial.run)
    return write_selection(out / SELECTION_MD, list(groups.items()))


def _run_backend(
    ray: Any,
    todo: Sequence[Trial],
    workers: int,
    progress: SweepProgress,
    sink: backends.Sink,
    out: Path,
) -> None:
    """The trials ``todo`` on Ray (``ray`` connected) or the local pool."""
    if not todo:
        return
    if ray is None:
        backends.run_local(todo, workers, progress, sink)
        return
    token = uuid.uuid4().hex
    token_path = out / backends.TOKEN_FILE
    token_path.write_text(token, encoding="utf-8")
    try:
        backends.run_ray(ray, todo, workers, progress, sink, out, token)
    finally:
        token_path.unlink(missing_ok=True)
