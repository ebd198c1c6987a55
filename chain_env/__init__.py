"""NLinkChain: the CCD / iCCD inverse-kinematics benchmark as Gymnasium environments.

Importing the package registers the environments (Gymnasium 1.x has no plugin entry point):

>>> import gymnasium as gym
>>> import chain_env
>>> env = gym.make("NLinkChain-v0", n_links=5, max_step_deg=10)
>>> env.spec.id in chain_env.ENV_IDS
True

The benchmark suite (:data:`SUITE_IDS`, :data:`GOAL_SUITE_IDS`) has fixed settings and a
training horizon in the spec, for clients that take only an id:

>>> env = gym.make("NLinkChain-n10-cyclic-v0")
>>> env.spec.max_episode_steps, env.unwrapped.n_links, env.unwrapped.action_mode
(1000, 10, 'cyclic')

``gym.make("chain_env:NLinkChain-v0")`` imports the package itself, which is the form to use in
worker processes (``SubprocVecEnv``).

The environments' kernels are numba-compiled and cached on disk. With an empty cache (a fresh
installation, a new container), a process runs them interpreted (the same source, the same
bits) while ``python -m chain_env.warmup --background`` compiles them, then switches to the
compiled ones (:mod:`chain_env._switch`); ``python -m chain_env.warmup`` fills the cache
beforehand, and ``NLINKCHAIN_COMPILE=foreground`` compiles in the calling process instead.
"""

from __future__ import annotations

from typing import Any

from chain_env.registration import ENV_IDS, GOAL_SUITE_IDS, SUITE_IDS, register_all

__version__ = "0.2.0"

__all__ = [
    "ENV_IDS",
    "GOAL_SUITE_IDS",
    "SUITE_IDS",
    "ChainConfig",
    "NLinkChainEnv",
    "NLinkChainGoalEnv",
    "NLinkChainVectorEnv",
    "__version__",
]

register_all()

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
