"""The classical solvers as policies for ``NLinkChain-v0``, with SB3's ``predict`` signature.

``policy.predict(observation, state=None, episode_start=None, deterministic=True)`` returns
``(actions, state)`` like a stable-baselines3 model, so one evaluation loop runs these and a
trained agent. A classical controller reads its joint encoders: the policies read the exact
state (``q``, target, cycle count, link lengths, max step) from the environment's
``env.unwrapped`` properties, because the float32 observation is too coarse to replay
:func:`baselines.solve` exactly. The observation only decides the shape of the answer: one
observation gives one action, a batch of one (``(1, obs_dim)``, a one-env ``VecEnv``) gives
``(1, action_dim)``. The actions are float64, which the environment keeps (a float32 cast would
change the trajectory).

* :class:`CCDPolicy`, :class:`ICCDPolicy`: the CCD cycle (``docs/semantics.md``) for the joint
  the schedule names at the environment's current cycle count, ``action = delta / max_step``.
  In cyclic mode the environment moves that joint (its schedule must be the policy's); in
  joints mode the action is zero except at that joint. Driven through the environment they give
  the cycles, reached flag and final ``q`` (modulo 2 pi) of :func:`baselines.solve` on the same
  episode.
* :class:`JacobianTransposePolicy`, :class:`DLSPolicy` (joints mode only): the clipped step of
  :func:`baselines.jacobian.jacobian_delta` over ``max_step``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
import numpy.typing as npt

from baselines.jacobian import JacobianMode, jacobian_delta
from chain_env.kinematics import forward_kinematics, signed_angle
from chain_env.schedules import Schedule, joint_at

__all__ = ["CCDPolicy", "DLSPolicy", "ICCDPolicy", "JacobianTransposePolicy"]

_STATE = ("n_links", "link_lengths", "max_step", "action_mode", "schedule", "q", "target", "cycles")


class _ChainPolicy:
    """Shared plumbing: the environment binding, the SB3 signature and the output shape."""

    #: Action modes the policy can drive.
    modes: tuple[str, ...] = ("joints", "cyclic")

    def __init__(self, env: Any) -> None:
        unwrapped = getattr(env, "unwrapped", env)
        if hasattr(unwrapped, "num_envs"):
            raise ValueError(
                f"{type(self).__name__} drives one environment, got the vector env {env!r} "
                f"({unwrapped.num_envs} sub-envs): make one policy per single env (e.g. the "
                "sub-envs of a SyncVectorEnv) instead"
            )
        missing = [name for name in _STATE if not hasattr(type(unwrapped), name)]
        if missing:
            raise ValueError(
                f"{type(self).__name__} needs an NLinkChain environment, got {env!r} "
                f"(missing {missing})"
            )
        if unwrapped.action_mode not in self.modes:
            raise ValueError(
                f"{type(self).__name__} drives action_mode {self.modes}, got "
                f"{unwrapped.action_mode!r}"
            )
        self.env = env
        self._unwrapped = unwrapped
        space = env.observation_space
        # The goal env's dict observation: its "observation" entry gives the shape.
        self._dict_obs = isinstance(space, gymnasium.spaces.Dict)
        self._obs_shape = tuple((space["observation"] if self._dict_obs else space).shape)

    def _delta(self, joint_q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        raise NotImplementedError  # pragma: no cover

    def predict(
        self,
        observation: npt.ArrayLike,
        state: Any = None,
        episode_start: npt.ArrayLike | None = None,
        deterministic: bool = True,
    ) -> tuple[npt.NDArray[np.float64], Any]:
        """The action for the environment's current state (SB3's ``predict`` signature).

        Args:
            observation: The environment's observation, shape ``(obs_dim,)`` or
                ``(1, obs_dim)`` (the goal env's dict: its ``"observation"`` entry); only its
                shape is used (see the module docstring).
            state: Recurrent state; returned unchanged (the policy keeps none).
            episode_start: Ignored (the environment's cycle count restarts with the episode).
            deterministic: Ignored (the policy is deterministic).

        Returns:
            ``(action, state)``: float64, shape ``(action_dim,)`` or ``(1, action_dim)``.

        Raises:
            ValueError: If the observation's shape is not the environment's (or a batch of one).
        """
        if self._dict_obs:
            if not isinstance(observation, Mapping) or "observation" not in observation:
                raise ValueError(
                    f"observation must be the goal env's dict (with an 'observation' entry), "
                    f"got {type(observation).__name__}"
                )
            observation = observation["observation"]
        obs_shape = np.shape(observation)
        if obs_shape == self._obs_shape:
            batched = False
        elif obs_shape == (1, *self._obs_shape):
            batched = True
        else:
            raise ValueError(
                f"observation must have shape {self._obs_shape} or {(1, *self._obs_shape)} "
                f"(one environment), got shape {obs_shape}"
            )
        env = self._unwrapped
        action = self._delta(env.q) / env.max_step
        return (action[None, :] if batched else action), state


class _CyclicPolicy(_ChainPolicy):
    schedule: Schedule = "ccd"

    def __init__(self, env: Any) -> None:
        super().__init__(env)
        unwrapped = self._unwrapped
        if unwrapped.action_mode == "cyclic" and unwrapped.schedule != self.schedule:
            raise ValueError(
                f"{type(self).__name__} follows schedule {self.schedule!r} but the environment "
                f"moves joints in schedule {unwrapped.schedule!r}"
            )

    def _delta(self, joint_q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        env = self._unwrapped
        n = env.n_links
        joint = joint_at(self.schedule, env.cycles, n)
        positions = forward_kinematics(joint_q, env.link_lengths)
        target = env.target
        # The CCD cycle: turn joint `joint` towards the target, by at most the max step.
        step = env.max_step
        angle = float(signed_angle(positions[n] - positions[joint], target - positions[joint]))
        delta = min(max(angle, -step), step)
        if env.action_mode == "cyclic":
            return np.array([delta])
        out = np.zeros(n)
        out[joint] = delta
        return out


class CCDPolicy(_CyclicPolicy):
    """CCD (joints ``n-1, ..., 0`` and again) as a policy; see the module docstring.

    Args:
        env: An ``NLinkChain-v0`` environment (wrapped or not), cyclic mode with
            ``schedule="ccd"`` or joints mode.

    Raises:
        ValueError: If ``env`` is not an NLinkChain environment or its cyclic schedule differs.
    """

    schedule: Schedule = "ccd"


class ICCDPolicy(_CyclicPolicy):
    """iCCD (growing windows of the last joints) as a policy; see the module docstring.

    Args:
        env: An ``NLinkChain-v0`` environment, cyclic mode with ``schedule="iccd"`` or joints
            mode.

    Raises:
        ValueError: If ``env`` is not an NLinkChain environment or its cyclic schedule differs.
    """

    schedule: Schedule = "iccd"


class _JacobianPolicy(_ChainPolicy):
    modes = ("joints",)
    mode: JacobianMode = "jt"

    def _delta(self, joint_q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        env = self._unwrapped
        return jacobian_delta(self.mode, env.link_lengths, joint_q, env.target, env.max_step)


class JacobianTransposePolicy(_JacobianPolicy):
    """The ``"jt"`` comparator as a joints-mode policy (every joint moves every step).

    Args:
        env: An ``NLinkChain-v0`` environment in joints mode.

    Raises:
        ValueError: If ``env`` is not an NLinkChain environment in joints mode.
    """

    mode: JacobianMode = "jt"


class DLSPolicy(_JacobianPolicy):
    """The ``"dls"`` comparator (default damping) as a joints-mode policy.

    Args:
        env: An ``NLinkChain-v0`` environment in joints mode.

    Raises:
        ValueError: If ``env`` is not an NLinkChain environment in joints mode.
    """

    mode: JacobianMode = "dls"
