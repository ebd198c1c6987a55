"""Resolving and checking the algorithm and env-id fields of :class:`train.config.Args`.

:func:`resolve_fields` fills the fields left at ``None`` (``()`` for ``net_arch``) in place:
first the settings a suite id fixes (:func:`train.algos.suite_settings`; a field set to another
value is refused, naming both), then the configurable ids' defaults, then the algorithm's
hyperparameters (:data:`train.algos.ALGO_DEFAULTS`). :func:`check_algo_fields` refuses what
the algorithm or the env id cannot train, naming the field.
"""

from __future__ import annotations

from typing import Any

from chain_env.arrays import short_repr
from chain_env.constants import GOAL_EPISODE_STEPS
from train.algos import (
    ALGO_DEFAULTS,
    ALGOS,
    OFF_POLICY,
    TRAIN_ENV_IDS,
    is_goal_id,
    suite_settings,
    unused_fields,
)
from train.bounds import MAX_ROLLOUT_VALUES, ArgsError

__all__ = ["CONFIGURABLE_DEFAULTS", "check_algo_fields", "resolve_fields"]

CONFIGURABLE_DEFAULTS: dict[str, Any] = {
    "n_links": 5,
    "max_step_deg": 10.0,
    "action_mode": "joints",
    "start": "random",
}
"""The env settings of a run on ``NLinkChain-v0`` (or ``NLinkChainGoal-v0``) left at ``None``."""


def resolve_fields(args: Any) -> None:
    """Fill ``args``' fields left at ``None`` from its env id and algorithm (module docstring).

    An unknown ``algo`` or ``env_id`` is left for :meth:`train.config.Args.validate` to name.

    Raises:
        ArgsError: If a field a suite id fixes holds another value, naming both.
    """
    if args.env_id not in TRAIN_ENV_IDS or args.algo not in ALGOS:
        return
    suite = suite_settings(args.env_id)
    if suite is not None:
        for name in ("n_links", "max_step_deg", "action_mode", "start", "target"):
            value = getattr(args, name)
            if value is None:
                setattr(args, name, suite[name])
            elif value != suite[name]:
                raise ArgsError(
                    name,
                    f"{name}={short_repr(value)} conflicts with {args.env_id}, which fixes "
                    f"{name}={suite[name]!r}: leave it out, or train on NLinkChain-v0",
                )
        if args.train_cycles_per_link is not None:
            raise ArgsError(
                "train_cycles_per_link",
                f"train_cycles_per_link={short_repr(args.train_cycles_per_link)} conflicts with "
                f"{args.env_id}, whose horizon is {suite['train_max_cycles']} steps: leave it "
                "out, or train on NLinkChain-v0",
            )
    for name, value in CONFIGURABLE_DEFAULTS.items():
        if getattr(args, name) is None:
            setattr(args, name, value)
    goal = is_goal_id(args.env_id)
    for name, plain, on_goal in (
        ("reward_type", "log", "sparse"),
        ("features", "kinematic", "raw"),
        ("vec_backend", "native", "dummy"),
    ):
        if getattr(args, name) is None:
            setattr(args, name, on_goal if goal else plain)
    learning_starts = args.learning_starts
    for name, value in ALGO_DEFAULTS[args.algo].items():
        given = getattr(args, name)
        if (given == ()) if name == "net_arch" else (given is None):
            setattr(args, name, value)
    if goal and args.algo in OFF_POLICY and learning_starts is None:
        # HerReplayBuffer samples only once an episode has ended in every env.
        episode = suite["train_max_cycles"] if suite is not None else GOAL_EPISODE_STEPS
        args.learning_starts = max(args.learning_starts, (episode + 1) * args.num_envs)


def check_algo_fields(args: Any) -> None:
    """Refuse a field ``args.algo`` does not have, and what it cannot train on ``args.env_id``.

    Raises:
        ArgsError: Naming the field and its value.
    """
    for name in unused_fields(args.algo):
        value = getattr(args, name)
        if value not in (None, ()):
            users = [a for a in ALGOS if name not in unused_fields(a)]
            raise ArgsError(
                name,
                f"{name}={short_repr(value)} is not a setting of {args.algo} (it is of "
                f"{', '.join(users)}): leave it out",
            )
    if args.algo != "ppo" and args.features == "shared":
        raise ArgsError(
            "features",
            f"features 'shared' (one set of weights for every n) is PPO's, got algo {args.algo!r}",
        )
    if is_goal_id(args.env_id):
        fixed = (
            ("features", "raw"),
            ("vec_backend", "dummy"),
            ("curriculum", "none"),
            ("normalize", False),
            ("normalize_reward", False),
        )
        for name, allowed in fixed:
            if getattr(args, name) != allowed:
                raise ArgsError(
                    name,
                    f"{name}={getattr(args, name)!r} does not fit {args.env_id}'s dict "
                    f"observations: a goal id trains with {name}={allowed!r}",
                )
    if args.algo in OFF_POLICY:
        values = args.buffer_size * (2 * args.transition_values + 3)
        if values > MAX_ROLLOUT_VALUES * 4:
            raise ArgsError(
                "buffer_size",
                f"a replay buffer of {args.buffer_size} transitions of {args.transition_values} "
                f"float32 values (n_links={args.n_links}, action_mode={args.action_mode!r}) would "
                f"hold {values} values, over {MAX_ROLLOUT_VALUES * 4} (16 GiB): lower buffer_size",
            )
        if args.normalize_reward or args.normalize:
            name = "normalize" if args.normalize else "normalize_reward"
            raise ArgsError(
                name,
                f"{name} is an on-policy option here (VecNormalize's statistics drift under a "
                f"replay buffer): got algo {args.algo!r}",
            )
