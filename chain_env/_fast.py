"""Compiled step kernels of :class:`~chain_env.envs.nlink_chain.NLinkChainEnv` (numba).

The environment keeps its whole episode state in one preallocated float64 vector, so that a
step is one compiled call with few arguments (numba's dispatch cost grows with each argument):

==================  ==============================================
slice               content
==================  ==============================================
``[0, n)``          joint angles ``q`` [rad], unwrapped
``[n, 2n)``         link lengths ``l``
``2n, 2n+1``        target ``t``
``2n+2, 2n+3``      end point ``p_n`` (forward kinematics of ``q``)
``2n+4``            total length ``L``
``2n+5``            error limit ``eps``
``2n+6``            ``FINE_SCALE * eps`` (fine-offset scale)
``2n+7``            max step [rad]
``2n+8``            error ``|p_n - t|`` after the last update
==================  ==============================================

Each kernel writes the observation into a fresh float32 vector that the caller allocates. The
observation is the one :func:`chain_env.task.build_observation` defines (that function stays the
reference; ``tests/test_env.py`` compares the two): the same float64 operations in the same
order, clipped in float64 and rounded once to float32. ``cos`` and ``sin`` come from the C
library in both (numpy 2 uses it for float64), but numpy may use its own SIMD ``tanh`` and
``hypot``, which can differ from the C library's in the last float64 bit. A float64 difference
of one unit in the last place changes the float32 rounding only at a tie, so the fast
observation equals the reference bit for bit almost always and within one float32 ulp always.

The kernels validate the action (finite) before they change anything, so a rejected action
leaves the state untouched.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from chain_env.task import FINE_SCALE

__all__ = [
    "STATE_SCALARS",
    "end_slice",
    "error_index",
    "forward_into",
    "new_state",
    "step_cyclic",
    "step_joints",
    "target_slice",
]

STATE_SCALARS = 9  # entries after the 2n angles and lengths (module docstring)


def new_state(
    link_lengths: npt.NDArray[np.float64], error_limit: float, max_step: float
) -> npt.NDArray[np.float64]:
    """A zeroed state vector for a chain with ``link_lengths`` (see the module docstring).

    Args:
        link_lengths: Shape ``(n,)``.
        error_limit: ``eps``.
        max_step: The largest joint change per step [rad].

    Returns:
        Shape ``(2n + 9,)``: ``q = 0``, the lengths and the constants set; the target, end
        point and error are zero until the caller sets the target and calls
        :func:`forward_into`.
    """
    n = link_lengths.shape[0]
    state = np.zeros(2 * n + STATE_SCALARS, dtype=np.float64)
    state[n : 2 * n] = link_lengths
    base = 2 * n
    state[base + 4] = float(link_lengths.sum())
    state[base + 5] = error_limit
    state[base + 6] = FINE_SCALE * error_limit
    state[base + 7] = max_step
    return state


def target_slice(n: int) -> slice:
    """Slice of the target ``t`` in the state vector of an ``n``-link chain."""
    return slice(2 * n, 2 * n + 2)


def error_index(n: int) -> int:
    """Index of the error ``|p_n - t|`` in the state vector of an ``n``-link chain."""
    return 2 * n + 8


def end_slice(n: int) -> slice:
    """Slice of the end point ``p_n`` in the state vector of an ``n``-link chain."""
    return slice(2 * n + 2, 2 * n + 4)


@njit(cache=True, nogil=True)
def _clip(value: float, low: float, high: float) -> float:
    # NaN cannot reach here (actions are checked first, geometry is finite).
    if value < low:
        return low
    if value > high:
        return high
    return value


@njit(cache=True, nogil=True)
def forward_into(state: np.ndarray, n: int, next_joint: int, obs: np.ndarray) -> float:
    """Forward kinematics of the state's ``q``, then the observation; returns the error.

    Writes the end point and the error into ``state`` and the observation of
    :func:`chain_env.task.build_observation` into ``obs`` (cyclic layout when
    ``next_joint >= 0``, with ``next_joint`` the joint the next step moves).
    """
    base = 2 * n
    total = state[base + 4]
    fine = state[base + 6]
    theta = 0.0
    x = 0.0
    y = 0.0
    pivot_x = 0.0
    pivot_y = 0.0
    for i in range(n):
        if i == next_joint:
            pivot_x = x
            pivot_y = y
        qi = state[i]
        # The same sequential sums as numpy's cumsum in kinematics.forward_kinematics.
        theta = qi if i == 0 else theta + qi
        length = state[n + i]
        step_x = length * math.cos(theta)
        step_y = length * math.sin(theta)
        if i == 0:
            x = step_x
            y = step_y
        else:
            x += step_x
            y += step_y
        obs[i] = math.cos(qi)
        obs[n + i] = math.sin(qi)
    tx = state[base]
    ty = state[base + 1]
    state[base + 2] = x
    state[base + 3] = y
    dx = tx - x
    dy = ty - y
    error = math.hypot(dx, dy)
    state[base + 8] = error
    obs[base] = _clip(x / total, -1.0, 1.0)
    obs[base + 1] = _clip(y / total, -1.0, 1.0)
    obs[base + 2] = _clip(tx / total, -1.0, 1.0)
    obs[base + 3] = _clip(ty / total, -1.0, 1.0)
    obs[base + 4] = _clip(dx / total, -2.0, 2.0)
    obs[base + 5] = _clip(dy / total, -2.0, 2.0)
    obs[base + 6] = math.tanh(dx / fine)
    obs[base + 7] = math.tanh(dy / fine)
    if next_joint >= 0:
        for k in range(n):
            obs[base + 8 + k] = 1.0 if k == next_joint else 0.0
        ux = x - pivot_x
        uy = y - pivot_y
        wx = tx - pivot_x
        wy = ty - pivot_y
        cross = ux * wy - uy * wx
        dot = ux * wx + uy * wy
        norm = math.hypot(cross, dot)
        if norm > 0.0:
            obs[3 * n + 8] = dot / norm
            obs[3 * n + 9] = cross / norm
        else:
            obs[3 * n + 8] = 1.0
            obs[3 * n + 9] = cross
    return error


@njit(cache=True, nogil=True)
def step_joints(
    state: np.ndarray, n: int, action: np.ndarray, obs: np.ndarray
) -> tuple[int, float]:
    """Move every joint: ``q_i += clip(a_i, -1, 1) * max_step``; observation into ``obs``.

    Args:
        state: The state vector (module docstring), updated in place.
        n: Number of joints.
        action: Shape ``(n,)``, float32 or float64, read in float64 and never written.
        obs: Fresh float32 output of the joints-mode observation.

    Returns:
        ``(moved, error)``: the number of joints whose change was not zero and the new error,
        or ``(-1, nan)`` without any change to ``state`` if an action component is NaN or inf.
    """
    for i in range(n):
        if not math.isfinite(action[i]):
            return -1, math.nan
    max_step = state[2 * n + 7]
    moved = 0
    for i in range(n):
        delta = _clip(np.float64(action[i]), -1.0, 1.0) * max_step
        if delta != 0.0:
            state[i] += delta
            moved += 1
    return moved, forward_into(state, n, -1, obs)


@njit(cache=True, nogil=True)
def step_cyclic(
    state: np.ndarray, n: int, action: np.ndarray, joint: int, next_joint: int, obs: np.ndarray
) -> tuple[int, float]:
    """Move joint ``joint`` only, by ``clip(a_0, -1, 1) * max_step``; observation into ``obs``.

    Args:
        state: The state vector (module docstring), updated in place.
        n: Number of joints.
        action: Shape ``(1,)``, float32 or float64, never written.
        joint: The joint the schedule moves now.
        next_joint: The joint it moves at the next step (for the observation).
        obs: Fresh float32 output of the cyclic-mode observation.

    Returns:
        As :func:`step_joints`.
    """
    value = action[0]
    if not math.isfinite(value):
        return -1, math.nan
    delta = _clip(np.float64(value), -1.0, 1.0) * state[2 * n + 7]
    moved = 0
    if delta != 0.0:
        state[joint] += delta
        moved = 1
    return moved, forward_into(state, n, next_joint, obs)
