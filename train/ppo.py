"""``nlink-train ppo``: :mod:`train.run` with the algorithm fixed to PPO.

``nlink-train ppo ...`` (and ``python -m train.ppo ...``) is ``nlink-train run --algo ppo
...``: the same flags but ``--algo``, the same run directory (``<env_id>__ppo__<seed>``) and
files. The names README.md and docs/ppo.md use from here are :mod:`train.run`'s
(:func:`train`, :func:`run_dir_for`, ...), :class:`train.config.Args`,
:func:`train.evaluate.evaluate_run` and :func:`train.policy.load_policy`.
"""

from __future__ import annotations

from collections.abc import Sequence

from train.config import Args
from train.evaluate import evaluate_run
from train.policy import load_policy
from train.run import (
    EXIT_INTERRUPTED,
    EXIT_TRAINING_FAILED,
    ProgressCallback,
    ProgressMode,
    RunDirError,
    TrainedRun,
    make_train_env,
    prepare_run_dir,
    progress_mode,
    run_dir_for,
    seed_everything,
    train,
)
from train.run import main as run_main

# Public names of the PPO entry point (README.md, docs/ppo.md), defined in the modules above.
__all__ = [
    "EXIT_INTERRUPTED",
    "EXIT_TRAINING_FAILED",
    "Args",
    "ProgressCallback",
    "ProgressMode",
    "RunDirError",
    "TrainedRun",
    "evaluate_run",
    "load_policy",
    "main",
    "make_train_env",
    "prepare_run_dir",
    "progress_mode",
    "run_dir_for",
    "seed_everything",
    "train",
]


def main(argv: Sequence[str] | None = None, prog: str = "nlink-train ppo") -> int:
    """``nlink-train ppo``: :func:`train.run.main` with ``--algo ppo`` (exit statuses there)."""
    return run_main(argv, prog, algo="ppo")


if __name__ == "__main__":
    raise SystemExit(main(prog="python -m train.ppo"))
