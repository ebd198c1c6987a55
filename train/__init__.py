"""Training against the benchmark: SB3 PPO comparator and the SB3 adapter of the vector env.

The exports are lazy, so that ``import train`` does not import stable-baselines3 and torch.
"""

from __future__ import annotations

from typing import Any

__all__ = ["SB3VecEnv", "make_sb3_vec_env"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from train import sb3_vec

        return getattr(sb3_vec, name)
    raise AttributeError(f"module 'train' has no attribute {name!r}")
