"""``nlink-train``: the training command line (``run``, ``ppo``, ``sweep``, ``evaluate``, ...).

Each subcommand hands its remaining arguments to the ``main(argv)`` of its module, so
``nlink-train ppo --help`` and ``python -m train.ppo --help`` show the same flags (and
``nlink-train sweep --help`` those of ``python -m train.sweep``).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

__all__ = ["main"]

SUBCOMMANDS: dict[str, str] = {
    "run": "train an SB3 algorithm (--algo ppo, a2c, sac, td3) on an NLinkChain id, evaluate it",
    "ppo": "train SB3 PPO on NLinkChain-v0 and evaluate it against CCD and iCCD (run --algo ppo)",
    "evaluate": "evaluate saved runs again against CCD and iCCD (their own settings)",
    "sweep": "a grid of ppo runs (n, mode, seeds) on a process pool or Ray, and its leaderboard",
    "learned-table": "a learned policy against CCD at every n and max step, on a split",
    "tune": "search an algorithm's hyperparameters on Ray Tune (Optuna, ASHA): best as Zoo yaml",
}


def main(argv: Sequence[str] | None = None) -> int:
    """Dispatch ``nlink-train <algo> ...`` to the algorithm's script.

    Returns:
        The exit status of the subcommand; 2 for an unknown or missing subcommand.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="nlink-train",
        description="Train RL comparators on NLinkChain-v0.",
        epilog="Run 'nlink-train <command> --help' for the flags of one command.",
    )
    parser.add_argument(
        "algo",
        choices=sorted(SUBCOMMANDS),
        help="; ".join(f"{k}: {v}" for k, v in SUBCOMMANDS.items()),
    )
    if not argv or argv[0] in ("-h", "--help"):
        parser.parse_args(argv)  # prints help (exit 0) or the missing-argument error (exit 2)
    algo = parser.parse_args(argv[:1]).algo
    if algo == "run":
        from train import run

        return run.main(argv[1:], prog="nlink-train run")
    if algo == "ppo":
        from train import ppo

        return ppo.main(argv[1:], prog="nlink-train ppo")
    if algo == "evaluate":
        from train import evaluate

        return evaluate.main(argv[1:], prog="nlink-train evaluate")
    if algo == "sweep":
        from train import sweep

        return sweep.main(argv[1:], prog="nlink-train sweep")
    if algo == "learned-table":
        from train import learned_table

        return learned_table.main(argv[1:], prog="nlink-train learned-table")
    if algo == "tune":
        from train import tune

        return tune.main(argv[1:], prog="nlink-train tune")
    parser.error(f"unknown algorithm {algo!r}")  # pragma: no cover - choices catch it first
    return 2  # pragma: no cover


if __name__ == "__main__":
    raise SystemExit(main())
