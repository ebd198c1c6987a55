"""The settings every NLinkChain environment exposes, read-only (single and vector env alike)."""

from __future__ import annotations

from chain_env.kinematics import FloatArray

__all__ = ["ChainSettings"]


class ChainSettings:
    """Read-only properties of a chain's fixed settings, shared by the environment classes.

    The class that mixes it in sets ``_n``, ``_lengths``, ``_total``, ``_max_step``,
    ``_error_limit``, ``_max_cycles``, ``_action_mode``, ``_schedule`` and ``_reward_type`` in
    its constructor, after validating them.
    """

    _n: int
    _lengths: FloatArray
    _total: float
    _max_step: float
    _error_limit: float
    _max_cycles: int
    _action_mode: str
    _schedule: str
    _reward_type: str

    @property
    def n_links(self) -> int:
        """Number of links and joints ``n``."""
        return self._n

    @property
    def link_lengths(self) -> FloatArray:
        """Link lengths, shape ``(n,)`` (a copy)."""
        return self._lengths.copy()

    @property
    def total_length(self) -> float:
        """``L``, the sum of the link lengths."""
        return self._total

    @property
    def max_step(self) -> float:
        """Largest joint change per step [rad]."""
        return self._max_step

    @property
    def error_limit(self) -> float:
        """Success radius ``eps``: reached means ``error < error_limit``."""
        return self._error_limit

    @property
    def max_cycles(self) -> int:
        """Steps after which an episode that has not terminated is truncated."""
        return self._max_cycles

    @property
    def action_mode(self) -> str:
        """``"joints"`` or ``"cyclic"``."""
        return self._action_mode

    @property
    def schedule(self) -> str:
        """Joint order of cyclic mode, ``"ccd"`` or ``"iccd"``."""
        return self._schedule

    @property
    def reward_type(self) -> str:
        """``"log"``, ``"dense"`` or ``"sparse"`` (:func:`chain_env.task.compute_reward`)."""
        return self._reward_type
