"""The checks of a mixed run's settings: ``train_n_links`` and ``train_max_step_deg``.

A ``--features shared --action-mode cyclic`` run may train one set of weights on a mix of chain
lengths and max steps (:mod:`train.mixed`); :func:`check_mix` refuses a mix that is malformed
or that another configuration cannot train, naming the field, as every check of
:class:`train.config.Args` does.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from chain_env.arrays import short_repr
from train.bounds import (
    MAX_EPISODE_CYCLES,
    MAX_EVAL_N_LINKS,
    MAX_EVAL_SIZES,
    MIN_STEP_DEG,
    ArgsError,
    plain_number,
)

__all__ = ["check_mix", "plain_tuple"]


def plain_tuple(value: Any) -> Any:
    """A list or tuple (a JSON list, numpy numbers) as a tuple of Python numbers; else as given."""
    if isinstance(value, (list, tuple)):
        return tuple(plain_number(v) for v in value)
    return value


def check_mix(args: Any) -> None:
    """Refuse a bad mix of a :class:`train.config.Args` ``args``.

    Each of ``train_n_links`` (1 to :data:`~train.bounds.MAX_EVAL_N_LINKS`) and
    ``train_max_step_deg`` (``MIN_STEP_DEG`` to 180) is a tuple of up to
    :data:`~train.bounds.MAX_EVAL_SIZES` numbers, non-empty only with features ``'shared'`` in
    action mode ``'cyclic'``; ``max_step_deg`` (the evaluation's) must be one of the mix's
    steps; ``num_envs`` must give each (n, max step) group a sub-env; and the training horizon
    of the longest chain must fit :data:`~train.bounds.MAX_EPISODE_CYCLES`.

    Raises:
        ArgsError: Naming the field and its value.
    """
    checks = (
        ("train_n_links", (int, np.integer), 1, MAX_EVAL_N_LINKS),
        ("train_max_step_deg", (int, float, np.integer, np.floating), MIN_STEP_DEG, 180.0),
    )
    for name, kinds, low, high in checks:
        values = getattr(args, name)
        if (
            not isinstance(values, tuple)
            or len(values) > MAX_EVAL_SIZES
            or any(
                isinstance(v, bool) or not isinstance(v, kinds) or not low <= v <= high
                for v in values
            )
        ):
            raise ArgsError(
                name,
                f"{name} must be up to {MAX_EVAL_SIZES} numbers in [{low:g}, {high:g}], "
                f"got {short_repr(values)}",
            )
        if values and (args.features, args.action_mode) != ("shared", "cyclic"):
            raise ArgsError(
                name,
                f"{name} {list(values)} trains one set of weights on a mix, which only "
                "features 'shared' in action_mode 'cyclic' has: got features "
                f"{args.features!r}, action_mode {args.action_mode!r}",
            )
    steps = args.train_max_step_deg
    if steps and not any(abs(s - args.max_step_deg) <= 1e-12 * s for s in steps):
        raise ArgsError(
            "max_step_deg",
            f"max_step_deg {args.max_step_deg!r} (the evaluation's) must be one of "
            f"train_max_step_deg {list(steps)}",
        )
    groups = max(len(args.train_n_links), 1) * max(len(steps), 1)
    if args.num_envs < groups:
        raise ArgsError(
            "num_envs",
            f"num_envs {args.num_envs} is below the {groups} (n, max step) groups of "
            "train_n_links x train_max_step_deg: each group needs a sub-env",
        )
    longest = max(args.train_n_links, default=args.n_links)
    cycles = args.train_max_cycles // args.n_links * longest
    if cycles > MAX_EPISODE_CYCLES:
        raise ArgsError(
            "train_cycles_per_link",
            f"train_cycles_per_link * max(train_n_links) = {cycles} exceeds "
            f"{MAX_EPISODE_CYCLES} cycles",
        )
