"""``nlink-train sweep``: a grid of runs on one machine or a Ray cluster, and its leaderboard.

A sweep trains and evaluates one ``nlink-train run`` per trial of the grid ``env_id x algo x
seed`` on suite ids, or ``n_links x max_step_deg x action_mode x algo x seed`` on
``NLinkChain-v0`` (:class:`SweepConfig`; every other setting is the trainer's,
:class:`train.config.Args`, a setting of only some algorithms going to those) and writes into
its output directory ``DIR``

* ``DIR/runs/<env_id>/<env_id>__<algo>__<seed>/`` or
  ``DIR/runs/n<N>__<mode>__<step>deg/NLinkChain-v0__<algo>__<seed>/``: one standard run
  directory per trial (``model.zip``, ``config.json``, ``episodes.csv``, ``eval.csv``,
  ``eval.md``, ``curve.csv``; :mod:`train.run`, :mod:`train.evaluate`);
* ``DIR/runs.csv``: one row per finished run and chain length it was evaluated at (a
  size-generalising run's ``eval_n_links``) (:data:`RUN_COLUMNS`: its settings, its
  evaluation, CCD's and iCCD's on the same episodes, and its wall times), appended as each
  trial finishes and rewritten in grid order at the end;
* ``DIR/leaderboard.csv``, ``DIR/leaderboard.md`` and ``DIR/performance_profile.png``: the
  runs aggregated over seeds per task and algorithm with rliable (:mod:`train.leaderboard`);
* ``DIR/curves.csv`` and ``DIR/figures/curve__<task>.png``: the runs' learning curves over
  the seeds, CCD beside (:mod:`train.curves`).

Backends (:data:`BACKENDS`): ``"local"`` runs the trials in a pool of spawned processes, one
process per trial; ``"ray"`` runs each trial as a Ray task (``num_cpus=1``) on a local Ray
instance started for the sweep, or on the running cluster at ``ray_address``. A trial's
results depend only on its :class:`~train.config.Args` (its seed included; one torch thread),
so both give the same ``runs.csv`` rows but for the wall times (:data:`TIME_COLUMNS`). A Ray
worker that does not see ``DIR`` (another node, no shared file system) trains in a temporary
directory and sends the run's files back to the driver, which writes them into ``DIR``; a
Ray trial's ``config.json`` names its node (``"node"``).

Everything is checked before any trial starts: the grid and the trainer's settings (every
trial's ``Args`` is built first, :class:`SweepError` / :class:`~train.config.ArgsError` name
the bad value), the backend and rliable are importable, the Ray cluster answers, ``DIR`` is
writable and not in use by another sweep (:func:`baselines.evaluation.lock.output_lock`), and
no finished run in it was trained under other settings.

The package: :mod:`~train.sweep.settings` (the grid, its trials, the errors),
:mod:`~train.sweep.runs` (run directories, resume, ``runs.csv``), :mod:`~train.sweep.backends`
(the process pool, Ray, file shipping), :mod:`~train.sweep.progress`,
:mod:`~train.sweep.driver` (:func:`run_sweep`), :mod:`~train.sweep.cli` (the command line);
``python -m train.sweep`` runs it.

A sweep resumes: a run whose directory is finished (``config.json`` status ``"trained"``,
its model and a complete evaluation, the same settings) is kept and not run again; a run
directory left unfinished by an interrupted sweep (``"training"``, ``"failed"``,
``"interrupted"``, or an evaluation cut short) is discarded and the trial runs again. A damaged
run directory (a ``config.json`` that does not parse or holds what no run writes, a finished
run's ``eval.csv`` cut) is refused, naming the file, before anything is deleted
(:func:`train.sweep.runs.run_state`). A trial whose worker process dies (the out-of-memory
killer) fails alone; the others run on (:func:`baselines.evaluation.pool.run_pool`).
"""

from __future__ import annotations

from train.sweep.cli import build_parser, main
from train.sweep.driver import LOCK_NAME, SweepResult, run_sweep
from train.sweep.runs import RUN_COLUMNS, RUNS_CSV, TIME_COLUMNS, RunRow, read_runs_csv, run_rows
from train.sweep.settings import (
    ACTION_MODES,
    BACKENDS,
    ENV_IDS,
    RUNS_DIR,
    SCALE_INSTALL,
    SWEEP_FIELDS,
    BackendUnavailableError,
    RayConnectError,
    SweepBusyError,
    SweepConfig,
    SweepError,
    SweepInterruptedError,
    Trial,
)

__all__ = [
    "ACTION_MODES",
    "BACKENDS",
    "ENV_IDS",
    "LOCK_NAME",
    "RUNS_CSV",
    "RUNS_DIR",
    "RUN_COLUMNS",
    "SCALE_INSTALL",
    "SWEEP_FIELDS",
    "TIME_COLUMNS",
    "BackendUnavailableError",
    "RayConnectError",
    "RunRow",
    "SweepBusyError",
    "SweepConfig",
    "SweepError",
    "SweepInterruptedError",
    "SweepResult",
    "Trial",
    "build_parser",
    "main",
    "read_runs_csv",
    "run_rows",
    "run_sweep",
]
