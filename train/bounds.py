"""The bounds of the settings of a ``nlink-train ppo`` run, and the checks against them.

The settings are :class:`train.config.Args`; a check refuses a value with an
:class:`ArgsError` naming the field.

Ints beyond these are refused before anything is built: past them a run would exhaust memory
(one allocation per env, step or unit), overflow numpy's 32-bit seeds, or never finish. Each
field's docstring in :class:`train.config.Args` states its own bounds (``docs/decisions.md``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from baselines.learned_settings import MAX_HIDDEN_LAYERS, MAX_HIDDEN_SIZE
from chain_env.arrays import short_repr

__all__ = [
    "FLOAT_BOUNDS",
    "INT_BOUNDS",
    "MAX_BUFFER_SIZE",
    "MAX_COEFFICIENT",
    "MAX_EPISODE_CYCLES",
    "MAX_EVAL_EPISODES",
    "MAX_EVAL_N_LINKS",
    "MAX_EVAL_SIZES",
    "MAX_HIDDEN_LAYERS",
    "MAX_HIDDEN_SIZE",
    "MAX_NOISE",
    "MAX_NUM_ENVS",
    "MAX_N_EPOCHS",
    "MAX_N_LINKS",
    "MAX_N_STEPS",
    "MAX_ROLLOUT_VALUES",
    "MAX_SEED",
    "MAX_TORCH_THREADS",
    "MAX_TOTAL_TIMESTEPS",
    "MIN_STEP_DEG",
    "ArgsError",
    "check_float",
    "check_int",
    "plain_number",
]

MAX_SEED = 2**32 - 1
"""Largest seed: numpy's legacy ``np.random.seed`` (and SB3's ``set_random_seed``) take 32 bits."""
MAX_N_LINKS = 1000
"""Most links of a trained chain (observations and kinematic features grow with ``n``)."""
MAX_NUM_ENVS = 2**16
"""Most parallel training environments."""
MAX_N_STEPS = 2**20
"""Longest rollout per environment."""
MAX_ROLLOUT_VALUES = 2**30
"""Most float32 values in SB3's rollout buffer (4 GiB; SB3 copies it once more to train)."""
MAX_TOTAL_TIMESTEPS = 10**12
"""Most training timesteps (days at a million steps/s; counters stay far inside int64)."""
MAX_N_EPOCHS = 1000
"""Most passes over one rollout."""
MAX_EPISODE_CYCLES = 2**31 - 1
"""Largest training or evaluation cycle cap: counts, and ``n`` times them, fit int64."""
MAX_EVAL_EPISODES = 100_000
"""Most evaluation episodes (the lockstep evaluation holds one env per episode)."""
MAX_EVAL_SIZES = 16
"""Most extra chain lengths of a zero-shot evaluation (``eval_n_links``)."""
MAX_EVAL_N_LINKS = 1000
"""Longest chain of a zero-shot evaluation (the shipped policy's own bound)."""
MAX_TORCH_THREADS = 1024
"""Most torch threads."""
MAX_COEFFICIENT = 1000.0
"""Largest clip range, loss coefficient, gradient-norm clip and target KL (float32 stays finite)."""
MIN_STEP_DEG = 1e-6
"""Smallest ``max_step_deg`` [deg]."""
MAX_BUFFER_SIZE = 10**8
"""Most replay-buffer transitions (SB3 allocates the whole buffer up front)."""
MAX_NOISE = 10.0
"""Largest exploration or target-smoothing noise, in action units (actions lie in [-1, 1])."""

INT_BOUNDS: dict[str, tuple[int, int]] = {
    "n_links": (1, MAX_N_LINKS),
    "train_cycles_per_link": (1, MAX_EPISODE_CYCLES),
    "total_timesteps": (1, MAX_TOTAL_TIMESTEPS),
    "num_envs": (1, MAX_NUM_ENVS),
    "seed": (0, MAX_SEED),
    "n_steps": (1, MAX_N_STEPS),
    "batch_size": (2, MAX_N_STEPS * MAX_NUM_ENVS),
    "n_epochs": (1, MAX_N_EPOCHS),
    "torch_threads": (1, MAX_TORCH_THREADS),
    "eval_episodes": (0, MAX_EVAL_EPISODES),
    "eval_seed": (0, MAX_SEED),
    "eval_max_cycles": (1, MAX_EPISODE_CYCLES),
    "eval_cycles_per_link": (1, MAX_EPISODE_CYCLES),
    "verbose": (0, 2),
    "buffer_size": (1, MAX_BUFFER_SIZE),
    "learning_starts": (0, MAX_TOTAL_TIMESTEPS),
    "train_freq": (1, MAX_N_STEPS),
    "gradient_steps": (1, MAX_N_STEPS),
    "policy_delay": (1, MAX_N_EPOCHS),
    "n_sampled_goal": (1, MAX_N_EPOCHS),
    "curve_every": (0, MAX_TOTAL_TIMESTEPS),
    "curve_episodes": (1, MAX_EVAL_EPISODES),
    "curve_max_cycles": (1, MAX_EPISODE_CYCLES),
}
"""``[low, high]`` of every integer field (``batch_size`` is also at most one rollout)."""

FLOAT_BOUNDS: dict[str, tuple[float, float, bool]] = {
    "max_step_deg": (MIN_STEP_DEG, 180.0, False),
    "curriculum_start": (0.0, 2.0, True),
    "curriculum_fraction": (0.0, 1.0, False),
    "learning_rate": (0.0, 1.0, True),
    "gamma": (0.0, 1.0, False),
    "gae_lambda": (0.0, 1.0, False),
    "clip_range": (0.0, MAX_COEFFICIENT, True),
    "ent_coef": (0.0, MAX_COEFFICIENT, False),
    "vf_coef": (0.0, MAX_COEFFICIENT, False),
    "max_grad_norm": (0.0, MAX_COEFFICIENT, True),
    "target_kl": (0.0, MAX_COEFFICIENT, True),
    "log_std_init": (-20.0, 5.0, False),
    "tau": (0.0, 1.0, True),
    "action_noise_std": (0.0, MAX_NOISE, False),
    "target_policy_noise": (0.0, MAX_NOISE, False),
    "target_noise_clip": (0.0, MAX_NOISE, False),
}
"""``(low, high, low_open)`` of every float field: finite, in ``[low, high]`` or ``(low, high]``."""


class ArgsError(ValueError):
    """A bad :class:`Args` field: a ``ValueError`` whose message names it.

    Attributes:
        field: The field (``n_links``); :func:`parse_args` names its flag (``--n-links``).
    """

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


def check_int(name: str, value: Any, minimum: int, maximum: int) -> None:
    """Refuse ``value`` unless it is an integer in ``[minimum, maximum]`` (not a bool)."""
    ok = (
        not isinstance(value, bool)
        and isinstance(value, (int, np.integer))
        and minimum <= value <= maximum
    )
    if not ok:
        raise ArgsError(
            name, f"{name} must be an integer in [{minimum}, {maximum}], got {short_repr(value)}"
        )


def check_float(name: str, value: Any, low: float, high: float, low_open: bool = False) -> None:
    """Refuse ``value`` unless it is a finite number in ``[low, high]`` (``(low, high]``)."""
    ok = (
        not isinstance(value, bool)
        and isinstance(value, (int, float, np.floating, np.integer))
        and math.isfinite(value)
        and (value > low if low_open else value >= low)
        and value <= high
    )
    if not ok:
        bracket = "(" if low_open else "["
        raise ArgsError(
            name,
            f"{name} must be a finite number in {bracket}{low:g}, {high:g}], "
            f"got {short_repr(value)}",
        )


def plain_number(value: Any) -> Any:
    """A numpy integer or float as the Python number (other values, numpy bools too, as given)."""
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value
