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
  ``j`` the schedule names at the environment's current cycle count, ``action = delta /
  max_step``: ``delta`` is ``atan2(cross(u, w), dot(u, w))`` with ``u = p_n - p_j`` and
  ``w = t - p_j``, clipped to the max step. In cyclic mode the environment moves that joint (its
  schedule must be the policy's); in joints mode the action is zero except at that joint. Driven
  through the environment they give the cycles, reached flag and final ``q`` (modulo 2 pi) of
  :func:`baselines.solve` on the same episode, but for the near ties of ``docs/semantics.md``
  section 8 (``solve`` carries the positions by rotations, the policies compute them from ``q``;
  at an angle near +-pi the last bits can pick the other turn). ``p_j`` and ``p_n`` come from
  one compiled pass over ``q`` (no array), with the float64 operations of
  :func:`chain_env.kinematics.forward_kinematics` in its order; the cosines, sines and
  ``atan2`` are the C library's (numpy's ``arctan2`` can differ from it in the last bit). The
  settings (``n``, link lengths, max step, action mode) are fixed when the environment is built
  and are read once, when the policy is; ``q``, the target and the cycle count are read at
  every call.
* :class:`JacobianTransposePolicy`, :class:`DLSPolicy` (joints mode only): the clipped step of
  :func:`baselines.jacobian.jacobian_delta` over ``max_step``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import gymnasium
import numba
import numpy as np
import numpy.typing as npt

from baselines.jacobian import JacobianMode, jacobian_delta
from chain_env.kinematics import FloatArray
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

    def _action(self) -> npt.NDArray[np.float64]:
        """The action for the environment's current state, shape ``(action_dim,)``."""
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
        obs_shape = observation.shape if type(observation) is np.ndarray else np.shape(observation)
        if obs_shape == self._obs_shape:
            batched = False
        elif obs_shape == (1, *self._obs_shape):
            batched = True
        else:
            raise ValueError(
                f"observation must have shape {self._obs_shape} or {(1, *self._obs_shape)} "
                f"(one environment), got shape {obs_shape}"
            )
        action = self._action()
        return (action[None, :] if batched else action), state


@numba.njit(cache=True)
def _ccd_delta(
    q: FloatArray, lengths: FloatArray, tx: float, ty: float, joint: int, max_step: float
) -> float:
    """The CCD cycle's change of ``joint``: ``atan2(cross(u, w), dot(u, w))`` clipped to the step.

    ``u = p_n - p_joint`` and ``w = t - p_joint``, the positions of one pass over the links:
    ``theta_i = q_0 + ... + q_i`` and ``p_{i+1} = p_i + l_i (cos theta_i, sin theta_i)`` summed
    in turn from ``p_1 = l_0 (cos q_0, sin q_0)`` (``p_0`` the origin), the float64 operations
    of :func:`chain_env.kinematics.forward_kinematics` and
    :func:`~chain_env.kinematics.signed_angle` in their order, without an array (so ``cross``
    and ``dot`` are numpy's bit for bit); ``cos``, ``sin`` and ``atan2`` are the C library's.

    Args:
        q: Joint angles [rad], shape ``(n,)``.
        lengths: Link lengths, shape ``(n,)``.
        tx: Target x.
        ty: Target y.
        joint: The joint ``j``, ``0 <= j < n``.
        max_step: The max step [rad], > 0.

    Returns:
        The angle [rad] clipped to ``[-max_step, max_step]`` (as ``min(max(angle, -max_step),
        max_step)``); 0 where ``u`` or ``w`` is zero.
    """
    theta = 0.0
    px = 0.0
    py = 0.0
    bx = 0.0
    by = 0.0
    for i in range(q.shape[0]):
        if i == joint:
            bx = px
            by = py
        if i == 0:
            theta = q[0]
            px = lengths[0] * math.cos(theta)
            py = lengths[0] * math.sin(theta)
        else:
            theta += q[i]
            px += lengths[i] * math.cos(theta)
            py += lengths[i] * math.sin(theta)
    ux = px - bx
    uy = py - by
    wx = tx - bx
    wy = ty - by
    angle = math.atan2(ux * wy - uy * wx, ux * wx + uy * wy)
    if angle < -max_step:
        return -max_step
    if angle > max_step:
        return max_step
    return angle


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
        # The environment's settings are frozen (its ChainConfig): read them once.
        self._n = int(unwrapped.n_links)
        self._lengths = np.ascontiguousarray(unwrapped.link_lengths, dtype=np.float64)
        self._step = float(unwrapped.max_step)
        self._cyclic = unwrapped.action_mode == "cyclic"

    def _action(self) -> npt.NDArray[np.float64]:
        env = self._unwrapped
        n = self._n
        joint = joint_at(self.schedule, env.cycles, n)
        tx, ty = env.target.tolist()
        step = self._step
        # The CCD cycle: turn joint `joint` towards the target, by at most the max step.
        action = _ccd_delta(env.q, self._lengths, tx, ty, joint, step) / step
        if self._cyclic:
            return np.array([action])
        out = np.zeros(n)
        out[joint] = action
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

    def _action(self) -> npt.NDArray[np.float64]:
        env = self._unwrapped
        step = env.max_step
        return jacobian_delta(self.mode, env.link_lengths, env.q, env.target, step) / step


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
