"""Training against the benchmark: the SB3 PPO comparator and the SB3 adapter of the vector env.

Modules: :mod:`train.config` (the run's :class:`~train.config.Args` and command line),
:mod:`train.bounds` (the bounds of its settings), :mod:`train.dataclass_flags` (argparse flags
from a dataclass's fields), :mod:`train.curriculum` (the target curriculum),
:mod:`train.policy` (features extractor, trained policy, loading), :mod:`train.ppo` (training,
``nlink-train ppo``), :mod:`train.evaluate` (a run against CCD and iCCD),
:mod:`train.eval_table` (its ``eval.csv``), :mod:`train.sweep` (``nlink-train sweep``, a
package), :mod:`train.leaderboard` (a sweep's leaderboard), :mod:`train.sb3_vec` (the SB3
``VecEnv`` adapter), :mod:`train.shared` (the size-generalising policy), :mod:`train.cli`
(``nlink-train``).

The package exports are lazy, so that ``import train`` does not import stable-baselines3 and
torch.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["SB3VecEnv", "make_sb3_vec_env"]

# Each lazy export and the module that defines it.
_HOMES = {"SB3VecEnv": "train.sb3_vec", "make_sb3_vec_env": "train.sb3_vec"}


def __getattr__(name: str) -> Any:
    if name in _HOMES:
        return getattr(importlib.import_module(_HOMES[name]), name)
    raise AttributeError(f"module 'train' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
