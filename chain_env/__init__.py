"""NLinkChain: the CCD / iCCD inverse-kinematics benchmark as Gymnasium environments.

Importing the package registers the environments (Gymnasium 1.x has no plugin entry point):

>>> import gymnasium as gym
>>> import chain_env
>>> env = gym.make("NLinkChain-v0", n_links=5, max_step_deg=10)
>>> env.spec.id in chain_env.ENV_IDS
True

``gym.make("chain_env:NLinkChain-v0")`` imports the package itself, which is the form to use in
worker processes (``SubprocVecEnv``).
"""

from __future__ import annotations

from typing import Any

import gymnasium

__version__ = "0.1.0"

ENV_IDS: tuple[str, ...] = ("NLinkChain-v0", "NLinkChainGoal-v0")

__all__ = [
    "ENV_IDS",
    "ChainConfig",
    "NLinkChainEnv",
    "NLinkChainGoalEnv",
    "NLinkChainVectorEnv",
    "__version__",
]

# The environment does its own truncation at ``max_cycles`` (it depends on ``n_links``), so the
# registration sets no TimeLimit. The entry points wrap the env in ``EnvChecker``: Gymnasium's
# passive checker without a bug that a refused first reset triggers (chain_env.envs.checker).
gymnasium.register(
    id="NLinkChain-v0",
    entry_point="chain_env.envs.checker:make_nlink_chain",
    vector_entry_point="chain_env.envs.vector:NLinkChainVectorEnv",
    max_episode_steps=None,
    disable_env_checker=True,
)
# Dict observations for HER (``observation``, ``achieved_goal``, ``desired_goal``); the same
# dynamics and self-truncation as NLinkChain-v0.
gymnasium.register(
    id="NLinkChainGoal-v0",
    entry_point="chain_env.envs.checker:make_nlink_chain_goal",
    max_episode_steps=None,
    disable_env_checker=True,
)

_LAZY = {
    "ChainConfig": "chain_env.config",
    "NLinkChainEnv": "chain_env.envs.nlink_chain",
    "NLinkChainVectorEnv": "chain_env.envs.vector",
    "NLinkChainGoalEnv": "chain_env.envs.goal",
}


def __getattr__(name: str) -> Any:
    # Lazy, so that ``import chain_env`` (which registrations need) stays cheap and the
    # kinematics can be used without building an environment.
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'chain_env' has no attribute {name!r}")
