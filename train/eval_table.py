"""The schema of a PPO run's ``eval.csv``: one summary row per chain length and policy.

:class:`EvalRow` is a row (the chain length evaluated, then
:data:`baselines.evaluation.episodes.SUMMARY_COLUMNS`); :data:`EVAL_TABLE` is its typed table
(:class:`baselines.evaluation.table.Table`): ``nlink-train ppo`` writes the file through it
(:mod:`train.evaluate`) and ``nlink-train sweep`` reads it back (:mod:`train.sweep.runs`).

Measured floats may be ``nan`` (no successful episode has a median cycle count):
:data:`MEASURED` (:data:`baselines.evaluation.episodes.MEASURED`) is the float codec without the
finite rule, written as ``repr`` like every float of the project's tables. This module imports
neither torch nor stable-baselines3.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated, Any

from baselines.evaluation.csv_fields import NON_NEGATIVE
from baselines.evaluation.episodes import MEASURED, SUMMARY_COLUMNS
from baselines.evaluation.table import Table

__all__ = ["EVAL_COLUMNS", "EVAL_CSV", "EVAL_TABLE", "MEASURED", "EvalRow", "eval_row"]

EVAL_CSV = "eval.csv"

Measured = Annotated[float, MEASURED]
Count = Annotated[int, NON_NEGATIVE]


@dataclass(frozen=True)
class EvalRow:
    """One row of ``eval.csv``: a policy's summary at one chain length.

    Attributes:
        n_links: The chain length evaluated.
        policy: ``PPO``, ``CCD`` or ``iCCD``.
        action_mode: The policy's action mode.
        schedule: Its joint schedule.
        episodes: Episodes run.
        successes: Episodes that reached the target.
        success_rate: ``successes / episodes``.
        cycles_median: Median cycles of the successful episodes (``nan`` without one).
        cycles_p90: Their 90th percentile.
        joint_updates_median: Median joint updates over all episodes.
        final_error_median: Median final error over all episodes.
        max_cycles: The episodes' cycle cap.
    """

    n_links: Count
    policy: str
    action_mode: str
    schedule: str
    episodes: Count
    successes: Count
    success_rate: Measured
    cycles_median: Measured
    cycles_p90: Measured
    joint_updates_median: Measured
    final_error_median: Measured
    max_cycles: Count

    @property
    def key(self) -> tuple[int, str]:
        """The row's identity: chain length and policy."""
        return (self.n_links, self.policy)


EVAL_COLUMNS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(EvalRow))
"""The columns of ``eval.csv``: the chain length evaluated, then the policy's summary."""

EVAL_TABLE: Table[EvalRow] = Table(EvalRow, kind="run's eval.csv", writer="nlink-train ppo")


def eval_row(n_links: int, summary: Mapping[str, Any]) -> EvalRow:
    """The row of one policy's summary (:func:`baselines.evaluation.episodes.summarize`)."""
    return EvalRow(
        n_links=n_links,
        **{name: EVAL_TABLE.coerce(name, summary[name]) for name in SUMMARY_COLUMNS},
    )
