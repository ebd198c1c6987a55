"""``EnvChecker``: Gymnasium's passive env checker, minus one bug, applied to our registrations.

Gymnasium's :class:`~gymnasium.wrappers.PassiveEnvChecker` (1.4) marks the first ``reset`` as
checked *before* calling the env. When that first reset raises (an invalid ``options``
target, say, which our envs refuse with ``ValueError``), the wrapper is left without the data
it compares the first ``step`` against, and every later first ``step`` raises ``TypeError:
cannot unpack non-iterable NoneType`` after the env has already moved. :class:`EnvChecker`
runs exactly Gymnasium's checks, but counts a reset as checked only once it has returned.

The registrations of ``chain_env`` name :func:`make_nlink_chain` and
:func:`make_nlink_chain_goal` as entry points (they build the env inside an
:class:`EnvChecker`) and set ``disable_env_checker=True``, so that ``gymnasium.make`` does not
add the stock checker as well. The checker stays visible: it is in the wrapper stack
(``<OrderEnforcing<EnvChecker<NLinkChainEnv<NLinkChain-v0>>>>``, where the stock checker
would be) and ``make(env.spec)``
rebuilds the same stack. (``additional_wrappers`` would do the same, but Gymnasium refuses
them beside a ``vector_entry_point``.)
"""

from __future__ import annotations

from typing import Any

from gymnasium.envs.registration import EnvSpec
from gymnasium.utils.passive_env_checker import env_reset_passive_checker
from gymnasium.wrappers import PassiveEnvChecker

from chain_env.envs.goal import NLinkChainGoalEnv
from chain_env.envs.nlink_chain import NLinkChainEnv

__all__ = ["EnvChecker", "make_nlink_chain", "make_nlink_chain_goal"]


class EnvChecker(PassiveEnvChecker):  # type: ignore[type-arg]
    """:class:`~gymnasium.wrappers.PassiveEnvChecker` whose reset check survives a raising reset.

    Example:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> import chain_env
        >>> env = gym.make("NLinkChain-v0", n_links=3)
        >>> env
        <OrderEnforcing<EnvChecker<NLinkChainEnv<NLinkChain-v0>>>>
        >>> try:
        ...     env.reset(options={"target": (9.0, 0.0)})  # out of reach: refused
        ... except ValueError:
        ...     pass
        >>> _ = env.reset(seed=0)
        >>> env.step(np.full(3, 0.5, np.float32))[4]["cycles"]
        1
    """

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset; the first reset that returns is the one checked (Gymnasium's checks)."""
        if not self.checked_reset:
            result = env_reset_passive_checker(self.env, seed=seed, options=options)
            self.checked_reset = True
            self._previous_data = result
            return result
        return self.env.reset(seed=seed, options=options)

    @property
    def spec(self) -> EnvSpec | None:
        """The env's spec as it is: the entry point that applied this wrapper applies it again.

        (Gymnasium's checker stands for itself as ``disable_env_checker=False``, which would
        make ``gymnasium.make(env.spec)`` add the stock checker on top of this one.)
        """
        return self.env.spec


def make_nlink_chain(**settings: Any) -> EnvChecker:
    """The entry point of ``NLinkChain-v0``: the env inside an :class:`EnvChecker`."""
    return EnvChecker(NLinkChainEnv(**settings))


def make_nlink_chain_goal(**settings: Any) -> EnvChecker:
    """The entry point of ``NLinkChainGoal-v0``: the goal env inside an :class:`EnvChecker`."""
    return EnvChecker(NLinkChainGoalEnv(**settings))


# gymnasium.make reads the render modes from the entry point's metadata.
make_nlink_chain.metadata = NLinkChainEnv.metadata  # type: ignore[attr-defined]
make_nlink_chain_goal.metadata = NLinkChainGoalEnv.metadata  # type: ignore[attr-defined]
