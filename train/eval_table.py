"""The schema of a PPO run's ``eval.csv`` (and ``validation.csv``): a row per length and policy.

:class:`EvalRow` is a row (the chain length evaluated, the split and first seed of the
episodes, then :data:`baselines.evaluation.episodes.SUMMARY_COLUMNS`, then the paired
statistics against CCD, :data:`baselines.evaluation.paired.PAIRED_COLUMNS`); :data:`EVAL_TABLE`
is its typed table (:class:`baselines.evaluation.table.Table`): ``nlink-train ppo`` writes the
files through it (:mod:`train.evaluate`) and ``nlink-train sweep`` reads them back
(:mod:`train.sweep.runs`, :mod:`train.selection`). ``eval.csv`` holds the run's evaluation
(the test split by default: what is reported); ``validation.csv`` the same columns on the
validation split's episodes (:data:`VALIDATION_CSV`: what choosing a run reads).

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
from baselines.evaluation.episode_split import EpisodeRange, resolve_episodes
from baselines.evaluation.episodes import MEASURED, SUMMARY_COLUMNS
from baselines.evaluation.paired import PAIRED_COLUMNS
from baselines.evaluation.table import Table
from train.config import Args

__all__ = [
    "EVAL_COLUMNS",
    "EVAL_CSV",
    "EVAL_TABLE",
    "MEASURED",
    "VALIDATION_CSV",
    "EvalRow",
    "eval_range",
    "eval_row",
]

EVAL_CSV = "eval.csv"
VALIDATION_CSV = "validation.csv"
"""A run's summary on the validation split (:data:`EVAL_TABLE`'s columns): what chooses."""

Measured = Annotated[float, MEASURED]
Count = Annotated[int, NON_NEGATIVE]


@dataclass(frozen=True)
class EvalRow:
    """One row of ``eval.csv``: a policy's summary at one chain length.

    Attributes:
        n_links: The chain length evaluated.
        split: The split of the episodes: ``test``, ``validation`` or ``custom``
            (:func:`baselines.evaluation.episode_split.split_label`).
        first_seed: Episode ``e`` was ``reset(seed=first_seed + e)``.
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
        median_ratio: Median over the episodes of the cycles over CCD's on the same episode
            (unreached at the cap, both sides; :mod:`baselines.evaluation.paired`).
        median_ratio_ci_low: Its 95 % bootstrap interval's low end.
        median_ratio_ci_high: Its high end.
        share_won: Fraction of the episodes needing strictly fewer cycles than CCD.
        share_won_ci_low: Its 95 % bootstrap interval's low end.
        share_won_ci_high: Its high end.
        share_tied: Fraction needing as many.
        cycles_p90_capped: 90th percentile of the cycles over every episode, unreached ones at
            the cap (``cycles_p90`` is over the successes).
    """

    n_links: Count
    split: str
    first_seed: Count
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
    median_ratio: Measured
    median_ratio_ci_low: Measured
    median_ratio_ci_high: Measured
    share_won: Measured
    share_won_ci_low: Measured
    share_won_ci_high: Measured
    share_tied: Measured
    cycles_p90_capped: Measured

    @property
    def key(self) -> tuple[int, str]:
        """The row's identity: chain length and policy."""
        return (self.n_links, self.policy)


EVAL_COLUMNS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(EvalRow))
"""The columns of ``eval.csv``: the chain length, the split and first seed, the policy's summary,
its paired statistics."""

EVAL_TABLE: Table[EvalRow] = Table(EvalRow, kind="run's eval.csv", writer="nlink-train ppo")


def eval_range(args: Args) -> EpisodeRange:
    """The episodes of a run's ``eval.csv``: ``eval_episodes`` from ``eval_seed`` or the split's.

    A seed overrides ``eval_split``; the range's ``split`` is then the split holding it, else
    ``"custom"`` (:func:`baselines.evaluation.episode_split.resolve_episodes`).
    """
    return resolve_episodes(args.eval_split, args.eval_episodes, args.eval_seed, minimum=0)


def eval_row(n_links: int, summary: Mapping[str, Any]) -> EvalRow:
    """The row of one policy's summary (:func:`baselines.evaluation.episodes.summarize`).

    ``summary`` also holds ``split``, ``first_seed`` and the paired columns.
    """
    names = ("split", "first_seed", *SUMMARY_COLUMNS, *PAIRED_COLUMNS)
    return EvalRow(
        n_links=n_links, **{name: EVAL_TABLE.coerce(name, summary[name]) for name in names}
    )
