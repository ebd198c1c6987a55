"""The algorithms ``nlink-train run`` trains, their default hyperparameters, and the env ids.

No stable-baselines3 import here: :class:`train.config.Args` resolves its ``None`` fields
through this module when it is built, and building the SB3 model is :mod:`train.algo_models`'s
job.

* :data:`ALGO_DEFAULTS`: what a hyperparameter left at ``None`` becomes, per algorithm. PPO's
  are this project's configuration that learns (``docs/ppo.md``); A2C, SAC and TD3 take SB3's
  defaults but for three choices made for the task, not the algorithm, and shared by all four:
  the discount 0.8 (the log reward pays every step's progress, so a short horizon suffices,
  ``docs/ppo.md``), networks of two hidden layers of 128, and the kinematic features. A field
  an algorithm does not have stays ``None``.
* :func:`suite_settings`: the settings a suite id fixes (``chain_env.registration``): its
  ``n_links``, ``max_step_deg`` and ``action_mode``, the straight start, random targets and its
  training horizon (the spec's ``max_episode_steps``).
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, Literal

from chain_env.constants import GOAL_EPISODE_STEPS, TRAINING_CYCLES_PER_LINK
from chain_env.registration import (
    GOAL_SUITE_IDS,
    SUITE_IDS,
    SUITE_LINKS,
    SUITE_MAX_STEP_DEG,
    SUITE_MODES,
    suite_id,
)

__all__ = [
    "ALGOS",
    "ALGO_DEFAULTS",
    "ALGO_FIELDS",
    "ALGO_KWARGS",
    "CONFIGURABLE_IDS",
    "GOAL_IDS",
    "OFF_POLICY",
    "ON_POLICY",
    "TRAIN_ENV_IDS",
    "AlgoName",
    "SuiteSettings",
    "algo_defaults",
    "is_goal_id",
    "nullable_fields",
    "policy_label",
    "suite_settings",
    "unused_fields",
]

AlgoName = Literal["ppo", "a2c", "sac", "td3"]
ALGOS: tuple[str, ...] = ("ppo", "a2c", "sac", "td3")
ON_POLICY: tuple[str, ...] = ("ppo", "a2c")
OFF_POLICY: tuple[str, ...] = ("sac", "td3")

CONFIGURABLE_IDS: tuple[str, ...] = ("NLinkChain-v0", "NLinkChainGoal-v0")
"""The ids whose settings are the run's own fields."""
TRAIN_ENV_IDS: tuple[str, ...] = (*CONFIGURABLE_IDS, *SUITE_IDS, *GOAL_SUITE_IDS)
"""Every id ``nlink-train`` trains on (a fixed choice, never an entry point)."""
GOAL_IDS: frozenset[str] = frozenset(("NLinkChainGoal-v0", *GOAL_SUITE_IDS))
"""The ids with dict observations (``NLinkChainGoal``): SAC and TD3 train them with HER."""

_COMMON: Mapping[str, Any] = {"gamma": 0.8, "net_arch": (128, 128)}
_ON_POLICY_COMMON: Mapping[str, Any] = {
    **_COMMON,
    "num_envs": 16,
    "ent_coef": 0.0,
    "vf_coef": 0.5,
    "max_grad_norm": 0.5,
    "activation": "tanh",
}
_OFF_POLICY_COMMON: Mapping[str, Any] = {
    **_COMMON,
    "num_envs": 1,
    "batch_size": 256,
    "buffer_size": 1_000_000,
    "learning_starts": 100,
    "tau": 0.005,
    "train_freq": 1,
    "gradient_steps": 1,
    "activation": "relu",
    "n_sampled_goal": 4,
    "goal_selection_strategy": "future",
}

ALGO_DEFAULTS: Mapping[str, Mapping[str, Any]] = MappingProxyType(
    {
        "ppo": MappingProxyType(
            {
                **_ON_POLICY_COMMON,
                "learning_rate": 3e-4,
                "n_steps": 256,
                "batch_size": 1024,
                "n_epochs": 10,
                "gae_lambda": 0.95,
                "clip_range": 0.2,
                "log_std_init": -1.0,
            }
        ),
        "a2c": MappingProxyType(
            {
                **_ON_POLICY_COMMON,
                "learning_rate": 7e-4,
                "n_steps": 5,
                "gae_lambda": 1.0,
                "log_std_init": -1.0,
            }
        ),
        "sac": MappingProxyType(
            {
                **_OFF_POLICY_COMMON,
                "learning_rate": 3e-4,
                "log_std_init": -3.0,
            }
        ),
        "td3": MappingProxyType(
            {
                **_OFF_POLICY_COMMON,
                "learning_rate": 1e-3,
                "action_noise_std": 0.1,
                "policy_delay": 2,
                "target_policy_noise": 0.2,
                "target_noise_clip": 0.5,
            }
        ),
    }
)
"""The value of each hyperparameter left at ``None``, per algorithm (module docstring)."""

ALGO_FIELDS: tuple[str, ...] = tuple(
    sorted({name for defaults in ALGO_DEFAULTS.values() for name in defaults})
)
"""The :class:`~train.config.Args` fields whose ``None`` (``()`` for ``net_arch``) means the
algorithm's default."""

_OFF_POLICY_KWARGS = (
    "buffer_size",
    "learning_starts",
    "batch_size",
    "tau",
    "gamma",
    "train_freq",
    "gradient_steps",
)
ALGO_KWARGS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "ppo": (
            "n_steps",
            "batch_size",
            "n_epochs",
            "gamma",
            "gae_lambda",
            "clip_range",
            "ent_coef",
            "vf_coef",
            "max_grad_norm",
            "target_kl",
        ),
        "a2c": ("n_steps", "gamma", "gae_lambda", "ent_coef", "vf_coef", "max_grad_norm"),
        "sac": (*_OFF_POLICY_KWARGS, "ent_coef"),
        "td3": (*_OFF_POLICY_KWARGS, "policy_delay", "target_policy_noise", "target_noise_clip"),
    }
)
"""The :class:`~train.config.Args` fields each algorithm's SB3 constructor takes under their
own name (beside ``learning_rate`` and what is derived: the policy, the noise, HER). SAC's
``ent_coef`` ``None`` is SB3's ``"auto"``."""

_PPO_ONLY = ("n_epochs", "clip_range", "target_kl")
"""Fields only PPO reads (``target_kl`` has no default: ``None`` is "never")."""


def algo_defaults(algo: str) -> Mapping[str, Any]:
    """:data:`ALGO_DEFAULTS` of ``algo``.

    Raises:
        ValueError: On an algorithm not in :data:`ALGOS`.
    """
    if algo not in ALGO_DEFAULTS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    return ALGO_DEFAULTS[algo]


def unused_fields(algo: str) -> tuple[str, ...]:
    """The hyperparameter fields ``algo`` does not read (they must stay ``None``)."""
    used = set(algo_defaults(algo))
    if algo == "ppo":
        used |= set(_PPO_ONLY)
    if algo == "sac":
        used.add("ent_coef")  # None: learned ("auto")
    return tuple(name for name in (*ALGO_FIELDS, *_PPO_ONLY, "ent_coef") if name not in used)


def policy_label(algo: str) -> str:
    """The ``policy`` column of a run's rows in ``eval.csv`` and ``episodes.csv``: ``"SAC"``."""
    algo_defaults(algo)  # refuses an unknown algorithm
    return algo.upper()


def nullable_fields(algo: str) -> tuple[str, ...]:
    """The hyperparameter fields that may be ``None`` for ``algo``: unused, or "learned"."""
    return (*unused_fields(algo), *(("ent_coef",) if algo == "sac" else ()))


def is_goal_id(env_id: str) -> bool:
    """Whether ``env_id`` has dict observations (a ``NLinkChainGoal`` id)."""
    return env_id in GOAL_IDS


SuiteSettings = Mapping[str, Any]


def suite_settings(env_id: str) -> SuiteSettings | None:
    """The settings a suite id fixes, or ``None`` for a configurable id.

    Returns:
        ``n_links``, ``max_step_deg``, ``action_mode``, ``start`` (``"straight"``, the env's
        default), ``target`` (``"random"``) and ``train_max_cycles`` (the spec's
        ``max_episode_steps``: ``50 n`` joints, ``100 n`` cyclic, 50 for a goal id).
    """
    for n in SUITE_LINKS:
        for mode in SUITE_MODES:
            goal = suite_id(n, mode, goal=True) == env_id and mode == "joints"
            if suite_id(n, mode) == env_id or goal:
                horizon = GOAL_EPISODE_STEPS if goal else TRAINING_CYCLES_PER_LINK[mode] * n
                return MappingProxyType(
                    {
                        "n_links": n,
                        "max_step_deg": SUITE_MAX_STEP_DEG,
                        "action_mode": mode,
                        "start": "straight",
                        "target": "random",
                        "train_max_cycles": horizon,
                    }
                )
    return None
