"""The settings every NLinkChain environment exposes, read-only (single and vector env alike)."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from chain_env.config import ChainConfig
from chain_env.kinematics import FloatArray
from chain_env.observation import ObservationLayout

__all__ = ["ChainSettings"]


class ChainSettings:
    """Read-only properties of a chain's fixed settings, read from its :class:`ChainConfig`.

    The class that mixes it in calls :meth:`_adopt` in its constructor.
    """

    _config: ChainConfig

    def _adopt(self, config: ChainConfig) -> None:
        """Keep ``config`` and copy the values the step path reads into plain attributes."""
        self._config = config
        self._n = config.n_links
        self._lengths = config.lengths
        self._error_limit = config.error_limit
        self._max_cycles = config.cycle_cap
        self._cyclic = config.cyclic
        self._fixed_target = config.fixed_target
        self._random_start = config.random_start
        self._layout = ObservationLayout(config.n_links, config.cyclic)

    def _single_spaces(self) -> tuple[spaces.Box, spaces.Box]:
        """``(action_space, observation_space)`` of one env of this config."""
        n = self._n
        action = spaces.Box(-1.0, 1.0, (1,) if self._cyclic else (n,), dtype=np.float32)
        low, high = self._layout.bounds()
        return action, spaces.Box(low, high, dtype=np.float32)

    @property
    def config(self) -> ChainConfig:
        """The validated, frozen settings; ``make(id, config=env.config)`` builds a twin."""
        return self._config

    @property
    def n_links(self) -> int:
        """Number of links and joints ``n``."""
        return self._config.n_links

    @property
    def link_lengths(self) -> FloatArray:
        """Link lengths, shape ``(n,)`` (a copy)."""
        return self._config.lengths.copy()

    @property
    def total_length(self) -> float:
        """``L``, the sum of the link lengths."""
        return self._config.total_length

    @property
    def max_step(self) -> float:
        """Largest joint change per step [rad]."""
        return self._config.max_step

    @property
    def error_limit(self) -> float:
        """Success radius ``eps``: reached means ``error < error_limit``."""
        return self._config.error_limit

    @property
    def max_cycles(self) -> int:
        """Steps after which an episode that has not terminated is truncated."""
        return self._config.cycle_cap

    @property
    def action_mode(self) -> str:
        """``"joints"`` or ``"cyclic"``."""
        return self._config.action_mode

    @property
    def schedule(self) -> str:
        """Joint order of cyclic mode, ``"ccd"`` or ``"iccd"``."""
        return self._config.schedule

    @property
    def reward_type(self) -> str:
        """``"log"``, ``"dense"`` or ``"sparse"`` (:func:`chain_env.reward.compute_reward`)."""
        return self._config.reward_type
