"""``NLinkChainGoal-v0``: the chain task with goal-conditioned dict observations (for HER).

:class:`NLinkChainGoalEnv` is :class:`~chain_env.envs.nlink_chain.NLinkChainEnv` (a subclass:
the same constructor kwargs and validation, dynamics, termination, truncation, info and
read-only properties) with the observation split the way SB3's ``HerReplayBuffer`` and
Gymnasium-Robotics' ``GoalEnv`` expect:

==================  ===========================================================  ============
key                 content                                                      shape
==================  ===========================================================  ============
``observation``     the single env's observation without its target-dependent    ``2n + 2``
                    rows: ``cos q``, ``sin q``, ``p_n / L`` and, in cyclic mode,  (``3n + 2``
                    the one-hot of the next joint                                 cyclic)
``achieved_goal``   end point ``p_n / L``                                        ``2``
``desired_goal``    target ``t / L``                                             ``2``
==================  ===========================================================  ============

All float32, with the single env's bounds. The rows left out (``t / L``, the offset, the fine
offset and, in cyclic mode, the angle to the target about the next joint) are functions of the
goal; HER relabels the goal of stored transitions, so no goal may hide in ``observation``.

Reward
    :meth:`compute_reward` is batched over leading axes and is the step reward:
    ``task.compute_reward(L * |achieved_goal - desired_goal|, L, eps, reward_type)``. The
    distance comes from the float32 goals, as HER recomputes it; it differs from the float64
    error by float32 rounding (``~1e-7 L``), so within that margin of ``error_limit`` the reward
    and ``info["is_success"]`` (and termination, both from the exact error) can disagree.
    ``reward_type`` defaults to ``"sparse"`` (0 on success, -1 otherwise), HER's usual choice.

Episodes
    HER needs episodes that end: by default the goal env's cap is
    ``chain_env.constants.GOAL_EPISODE_STEPS`` = 50 steps (as Gymnasium-Robotics' reach
    tasks), and the registration's ``max_episode_steps`` is the same, so SB3's
    ``HerReplayBuffer`` works with the default kwargs. Pass ``max_cycles`` (and
    ``max_episode_steps`` to ``gymnasium.make``) for longer ones. ``compute_terminated`` and
    ``compute_truncated`` complete Gymnasium-Robotics' ``GoalEnv`` API (batched).

SB3's ``check_env`` and ``HerReplayBuffer`` call ``compute_reward`` on the env they are given;
Gymnasium 1.x wrappers do not forward it (nor do those around Gymnasium-Robotics' envs), so
give them ``gymnasium.make(...).unwrapped`` for the check; ``HerReplayBuffer`` reaches the
method through the VecEnv's ``env_method``, which finds it.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import numpy as np
import numpy.typing as npt
from gymnasium import spaces

from chain_env import task
from chain_env.config import ChainConfig
from chain_env.constants import GOAL_EPISODE_STEPS
from chain_env.envs.nlink_chain import NLinkChainEnv
from chain_env.observation import ObservationLayout

__all__ = ["NLinkChainGoalEnv", "goal_observation_indices"]

GoalObs = dict[str, npt.NDArray[np.float32]]


def goal_observation_indices(n_links: int, cyclic: bool) -> npt.NDArray[np.int64]:
    """Rows of the single env's observation that form the goal env's ``observation``.

    ``cos q``, ``sin q``, ``p_n / L`` and, in cyclic mode, the one-hot of the next joint (the
    :class:`~chain_env.observation.ObservationLayout` rows ``cos``, ``sin``, ``end`` and
    ``next_joint``, in that order).
    """
    layout = ObservationLayout(n_links, cyclic)
    parts = (layout.cos, layout.sin, layout.end, layout.next_joint)
    return np.concatenate([np.arange(part.start, part.stop) for part in parts])


class NLinkChainGoalEnv(NLinkChainEnv):
    """The chain task with ``observation``/``achieved_goal``/``desired_goal`` dict observations.

    See the module docstring for the layout and the reward; every argument is the single
    env's (:class:`~chain_env.envs.nlink_chain.NLinkChainEnv`), with ``reward_type``
    defaulting to ``"sparse"`` and ``max_cycles`` to 50 (when no ``config`` is given).

    Example:
        >>> import gymnasium as gym
        >>> import chain_env
        >>> env = gym.make("NLinkChainGoal-v0", n_links=3)
        >>> obs, info = env.reset(seed=0)
        >>> sorted(obs), obs["observation"].shape, env.unwrapped.max_cycles
        (['achieved_goal', 'desired_goal', 'observation'], (8,), 50)
        >>> float(env.unwrapped.compute_reward(obs["achieved_goal"], obs["achieved_goal"], info))
        0.0
        >>> env.unwrapped.compute_terminated(obs["achieved_goal"], obs["desired_goal"], info)
        np.False_
    """

    def __init__(
        self,
        config: ChainConfig | None = None,
        *,
        render_mode: str | None = None,
        **settings: Any,
    ) -> None:
        super().__init__(config, render_mode=render_mode, **settings)
        self._rows = goal_observation_indices(self.n_links, self._layout.cyclic)
        low, high = self._layout.bounds()
        goal = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(low[self._rows], high[self._rows], dtype=np.float32),
                "achieved_goal": goal,
                "desired_goal": goal,
            }
        )

    @staticmethod
    def _default_settings(config: ChainConfig | None, settings: dict[str, Any]) -> dict[str, Any]:
        # HER's usual reward and a short episode, unless the caller chose them (in the
        # settings or in ``config``).
        if config is None:
            return {"reward_type": "sparse", "max_cycles": GOAL_EPISODE_STEPS, **settings}
        return settings

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[GoalObs, dict[str, Any]]:  # type: ignore[override]
        """Reset as the single env does (same options); see ``NLinkChainEnv.reset``."""
        flat, info = super().reset(seed=seed, options=options)
        return self._split(flat), info

    def step(
        self, action: npt.NDArray[np.floating]
    ) -> tuple[GoalObs, SupportsFloat, bool, bool, dict[str, Any]]:  # type: ignore[override]
        """Step as the single env does; the reward is :meth:`compute_reward` of the goals."""
        flat, _, terminated, truncated, info = super().step(action)
        obs = self._split(flat)
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))
        return obs, reward, terminated, truncated, info

    def compute_reward(
        self, achieved_goal: npt.ArrayLike, desired_goal: npt.ArrayLike, info: Any
    ) -> npt.NDArray[np.float64]:
        """The step reward for goals ``(..., 2)`` (in units of ``L``), batched.

        Args:
            achieved_goal: End points ``p_n / L``, shape ``(..., 2)``.
            desired_goal: Targets ``t / L``, shape ``(..., 2)``.
            info: Unused (the reward is a function of the goals); HER passes the infos.

        Returns:
            float64, shape ``(...)``.

        Raises:
            ValueError: If the goals' last axis is not 2 or their shapes do not broadcast.
        """
        distance = self._goal_distance(achieved_goal, desired_goal)
        return task.compute_reward(distance, self.total_length, self.error_limit, self.reward_type)

    def compute_terminated(
        self, achieved_goal: npt.ArrayLike, desired_goal: npt.ArrayLike, info: Any
    ) -> npt.NDArray[np.bool_]:
        """Whether the goals are reached, ``L |achieved - desired| < error_limit``, batched.

        Gymnasium-Robotics' ``GoalEnv`` API; from the float32 goals, as :meth:`compute_reward`
        (see the module docstring for the margin against the exact error).

        Returns:
            bool, shape ``(...)``.

        Raises:
            ValueError: As :meth:`compute_reward`.
        """
        return self._goal_distance(achieved_goal, desired_goal) < self.error_limit

    def compute_truncated(
        self, achieved_goal: npt.ArrayLike, desired_goal: npt.ArrayLike, info: Any
    ) -> npt.NDArray[np.bool_]:
        """``False`` for every transition, batched: truncation depends on time, not on goals.

        (The episode is truncated by its cycle cap and the ``TimeLimit`` of the registration.)

        Returns:
            bool, shape ``(...)``.

        Raises:
            ValueError: As :meth:`compute_reward`.
        """
        return np.zeros(self._goal_distance(achieved_goal, desired_goal).shape, dtype=np.bool_)

    def _goal_distance(
        self, achieved_goal: npt.ArrayLike, desired_goal: npt.ArrayLike
    ) -> npt.NDArray[np.float64]:
        """``L |achieved_goal - desired_goal|``, validated and batched."""
        goals = {}
        for name, value in (("achieved_goal", achieved_goal), ("desired_goal", desired_goal)):
            try:
                goals[name] = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError, OverflowError) as exc:
                raise ValueError(f"{name} must be numbers, got {value!r}") from exc
            if goals[name].shape[-1:] != (2,):
                raise ValueError(
                    f"{name} must have a last axis of 2, got shape {goals[name].shape}"
                )
        a, g = goals["achieved_goal"], goals["desired_goal"]
        try:
            np.broadcast_shapes(a.shape, g.shape)
        except ValueError as exc:
            raise ValueError(
                f"achieved_goal of shape {a.shape} and desired_goal of shape {g.shape} do not "
                "broadcast"
            ) from exc
        d = a - g
        return self.total_length * np.hypot(d[..., 0], d[..., 1])

    def _split(self, flat: npt.NDArray[np.float32]) -> GoalObs:
        return {
            "observation": flat[self._rows],
            "achieved_goal": flat[self._layout.end].copy(),
            "desired_goal": flat[self._layout.target].copy(),
        }
