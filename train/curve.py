"""A run's learning curve: its policy on fixed validation episodes at regular timesteps.

:class:`CurveCallback` evaluates the model in training every ``curve_every`` timesteps (by
default a tenth of ``total_timesteps``) and at the end, on the validation split's first
``curve_episodes`` episodes (``chain_env.splits``: the same targets at every point and in every
run, never the test split), random targets from the evaluation's start, under the cap
``curve_max_cycles`` (by default the training horizon: a curve point costs about a training
episode per validation episode, not a benchmark evaluation), and appends one row to
``curve.csv`` in the run directory (:data:`CURVE_TABLE`). The episodes run through the harness's
one lockstep loop (:func:`baselines.evaluation.episodes.run_episodes_lockstep`), the model
acting deterministically through :class:`train.policy.PPOPolicy` with the observation
statistics of the moment (``--normalize``).

A run with ``--features shared`` acts through its exported actor, not the env's action, so it
draws no curve (the callback writes nothing).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from baselines.evaluation.episodes import run_episodes_lockstep
from baselines.evaluation.table import Table
from chain_env.splits import VALIDATION
from train.algos import policy_label
from train.config import Args
from train.policy import PPOPolicy

__all__ = [
    "CURVE_COLUMNS",
    "CURVE_CSV",
    "CURVE_TABLE",
    "CurveCallback",
    "CurveRow",
    "curve_cap",
    "curve_every",
    "read_curve",
]

CURVE_CSV = "curve.csv"


@dataclass(frozen=True)
class CurveRow:
    """One point of a learning curve (a row of ``curve.csv``).

    Attributes:
        timesteps: Env steps trained when the point was taken.
        success_rate: Share of the episodes that reached the error limit, in [0, 1].
        median_cycles: Median cycles over all episodes, an unreached one counted at
            ``max_cycles`` (the paired statistics' convention).
        mean_return: Mean undiscounted episode return (the env's reward).
        episodes: Validation episodes evaluated.
        max_cycles: Their cap.
        split: ``"validation"``.
        first_seed: Episode ``e`` is ``reset(seed=first_seed + e)``.
        wall_s: Seconds since training started.
    """

    timesteps: int
    success_rate: float
    median_cycles: float
    mean_return: float
    episodes: int
    max_cycles: int
    split: str
    first_seed: int
    wall_s: float


CURVE_TABLE: Table[CurveRow] = Table(
    CurveRow,
    kind="learning curve",
    rules=(
        ("success_rate in [0, 1]", lambda r: 0.0 <= r.success_rate <= 1.0),
        ("median_cycles in [0, max_cycles]", lambda r: 0 <= r.median_cycles <= r.max_cycles),
    ),
)
"""The typed table of ``curve.csv``."""
CURVE_COLUMNS: tuple[str, ...] = CURVE_TABLE.columns


def curve_every(args: Args) -> int:
    """Timesteps between curve points: ``curve_every``, or a tenth of the training (0: none)."""
    if args.curve_every is not None:
        return args.curve_every
    return max(1, args.total_timesteps // 10)


def curve_cap(args: Args) -> int:
    """The cycle cap of the curve's episodes: ``curve_max_cycles`` or the training horizon."""
    if args.curve_max_cycles is not None:
        return args.curve_max_cycles
    return args.train_max_cycles


def read_curve(run_dir: str | Path) -> list[CurveRow]:
    """The rows of a run's ``curve.csv`` (lines that do not parse are dropped)."""
    return CURVE_TABLE.read(Path(run_dir) / CURVE_CSV)[0]


class _FrozenStatistics:
    """A copy of ``VecNormalize``'s observation statistics of the moment, normalising as it does."""

    def __init__(self, vecnormalize: Any) -> None:
        self.norm_obs = vecnormalize.norm_obs
        self.training = False
        self.norm_reward = False
        self._normalize = copy.deepcopy(vecnormalize.obs_rms)
        self._clip = vecnormalize.clip_obs
        self._epsilon = vecnormalize.epsilon

    def normalize_obs(self, obs: np.ndarray) -> np.ndarray:
        scaled = (obs - self._normalize.mean) / np.sqrt(self._normalize.var + self._epsilon)
        return np.clip(scaled, -self._clip, self._clip).astype(np.float32)


class CurveCallback(BaseCallback):
    """Evaluate the model on validation episodes every ``curve_every`` timesteps (module doc).

    Args:
        args: The run.
        run_dir: Where ``curve.csv`` is written (replaced at the start of training).
        on_point: Called with each :class:`CurveRow` once it is written (a tuner reports it).
    """

    def __init__(
        self,
        args: Args,
        run_dir: str | Path,
        on_point: Callable[[CurveRow], None] | None = None,
    ) -> None:
        super().__init__()
        self.args = args
        self.path = Path(run_dir) / CURVE_CSV
        self.on_point = on_point
        self.every = curve_every(args)
        self.active = self.every > 0 and args.features != "shared"
        self._next = self.every
        self._last = -1
        self._start = 0.0
        self._kwargs = {
            "n_links": args.n_links,
            "max_step_deg": args.max_step_deg,
            "action_mode": args.action_mode,
            "schedule": args.schedule,
            "reward_type": args.reward_type,
            "target": "random",
            "start": args.eval_start,
        }

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()
        if self.active:
            CURVE_TABLE.write(self.path)

    def _on_step(self) -> bool:
        if self.active and self.num_timesteps >= self._next:
            self._point()
            while self._next <= self.num_timesteps:
                self._next += self.every
        return True

    def _on_training_end(self) -> None:
        if self.active and self._last != self.num_timesteps:
            self._point()

    def _point(self) -> None:
        vecnormalize = self.model.get_vec_normalize_env()
        statistics = None if vecnormalize is None else _FrozenStatistics(vecnormalize)
        policy = PPOPolicy(self.model, statistics, env_kwargs=self._kwargs)
        cap = curve_cap(self.args)
        episodes = self.args.curve_episodes
        rows = run_episodes_lockstep(
            policy,
            self._kwargs,
            episodes,
            VALIDATION.first_seed,
            cap,
            name=policy_label(self.args.algo),
        )
        cycles = [row["cycles"] if row["success"] else cap for row in rows]
        point = CurveRow(
            timesteps=int(self.num_timesteps),
            success_rate=float(np.mean([row["success"] for row in rows])),
            median_cycles=float(np.median(cycles)),
            mean_return=float(np.mean([row["episode_return"] for row in rows])),
            episodes=episodes,
            max_cycles=cap,
            split=VALIDATION.name,
            first_seed=VALIDATION.first_seed,
            wall_s=round(time.perf_counter() - self._start, 3),
        )
        with CURVE_TABLE.appender(self.path) as appender:
            appender.write(point)
        self._last = self.num_timesteps
        if self.on_point is not None:
            self.on_point(point)
