"""The compiled observation writer (numba): the last stages of every step and every start.

After a step (:mod:`chain_env._moves`) or an episode start (:mod:`chain_env._reset`) has
updated a chain's state (:mod:`chain_env._state`'s layout), these stages compute its error and
its observation row, laid out as :class:`chain_env.observation.ObservationLayout` says
(through the layout's module constants: the kernels take ``n`` from their arrays):

* :func:`finish`: the error and the task rows (end point, target, offset, fine offset),
  vectorised into contiguous scratch rows ``SCRATCH_TASK + k`` in the observation's order;
* :func:`pivot_rows`: cyclic mode, ``cos, sin`` of CCD's angle at the next joint, into the
  :data:`~chain_env.observation.CCD_ROWS` scratch rows after them;
* :func:`store_observation`: copies those rows (and, in joints mode, every ``cos``/``sin
  q_i``) into the row-major float32 observation.

Loops over a range of chains that does not start at a constant 0 index with unsigned integers:
numba wraps negative signed indices around (a select per access), which turns a loop's
contiguous loads and stores into gathers and scatters (4x slower over 1024 chains).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from chain_env._libm import JIT, SQ_HIGH, SQ_LOW, clip, norm, tanh
from chain_env._state import (
    NEXT,
    PARAM_INV_FINE,
    PARAM_INV_TOTAL,
    SCRATCH_TASK,
    SKIP,
    SKIPPED,
)
from chain_env.observation import (
    CCD_ROWS,
    COS_BLOCK,
    END,
    FINE,
    OFFSET,
    SIN_BLOCK,
    TARGET,
    TASK_BLOCK,
    TASK_ROWS,
)

__all__ = ["finish", "pivot_rows", "store_observation"]


@njit(**JIT)
def finish(
    state: np.ndarray, params: np.ndarray, scratch: np.ndarray, n: int, r0: int, r1: int
) -> None:  # pragma: no cover - compiled
    """Error and the task rows of the observation of chains ``r0 .. r1-1``, into the scratch.

    Vectorised: the results go to contiguous float64 rows of the scratch (a separate array,
    so that LLVM needs few run-time alias checks); :func:`store_observation` copies them into
    the (row-major) observation.
    """
    inv = params[PARAM_INV_TOTAL]
    inv_fine = params[PARAM_INV_FINE]
    X = 7 * n
    T = SCRATCH_TASK
    odd = 0
    for r in range(np.uint64(r0), np.uint64(r1)):  # unsigned: module docstring
        x = state[X, r]
        y = state[X + 1, r]
        tx = state[X + 2, r]
        ty = state[X + 3, r]
        dx = tx - x
        dy = ty - y
        scratch[T + END, r] = clip(x * inv, -1.0, 1.0)
        scratch[T + END + 1, r] = clip(y * inv, -1.0, 1.0)
        scratch[T + TARGET, r] = clip(tx * inv, -1.0, 1.0)
        scratch[T + TARGET + 1, r] = clip(ty * inv, -1.0, 1.0)
        scratch[T + OFFSET, r] = clip(dx * inv, -2.0, 2.0)
        scratch[T + OFFSET + 1, r] = clip(dy * inv, -2.0, 2.0)
        scratch[T + FINE, r] = tanh(dx * inv_fine)
        scratch[T + FINE + 1, r] = tanh(dy * inv_fine)
        s = dx * dx + dy * dy
        odd += not (SQ_LOW < s < SQ_HIGH)
        state[X + 4, r] = math.sqrt(s)
    if odd:
        for r in range(np.uint64(r0), np.uint64(r1)):
            dx = state[X + 2, r] - state[X, r]
            dy = state[X + 3, r] - state[X + 1, r]
            state[X + 4, r] = norm(dx, dy)


@njit(**JIT)
def pivot_rows(
    state: np.ndarray,
    counters: np.ndarray,
    scratch: np.ndarray,
    n: int,
    r0: int,
    r1: int,
) -> None:  # pragma: no cover - compiled
    """The CCD angle's rows (direction from ``p_n - p_j`` to ``t - p_j``) into the scratch."""
    X = 7 * n
    C = SCRATCH_TASK + TASK_ROWS
    links = state[n : 7 * n].reshape(state.shape[1], 6 * n)  # chain_env._state: the links
    for r in range(np.uint64(r0), np.uint64(r1)):  # unsigned: module docstring
        j = counters[NEXT, r]
        px = links[r, 6 * j + 4]
        py = links[r, 6 * j + 5]
        ux = state[X, r] - px
        uy = state[X + 1, r] - py
        wx = state[X + 2, r] - px
        wy = state[X + 3, r] - py
        cross = ux * wy - uy * wx
        dot = ux * wx + uy * wy
        size = norm(cross, dot)
        if size > 0.0:
            scratch[C, r] = dot / size
            scratch[C + 1, r] = cross / size
        else:
            scratch[C, r] = 1.0
            scratch[C + 1, r] = cross


@njit(**JIT)
def store_observation(
    state: np.ndarray,
    counters: np.ndarray,
    scratch: np.ndarray,
    obs: np.ndarray,
    n: int,
    r0: int,
    r1: int,
    angles: bool,
) -> None:  # pragma: no cover - compiled
    """Copy the task rows (and, if ``angles``, every ``cos``/``sin q_i``) into ``obs``."""
    T = SCRATCH_TASK
    task = TASK_BLOCK * n
    ccd = task + TASK_ROWS + n  # after the one-hot rows, if the observation has them
    cyclic = obs.shape[1] > task + TASK_ROWS
    for r in range(np.uint64(r0), np.uint64(r1)):  # unsigned: module docstring
        if counters[SKIP, r] == SKIPPED:  # its reset is left to the caller: keep its last row
            continue
        if angles:
            for i in range(n):
                obs[r, COS_BLOCK * n + i] = state[n + i, r]
                obs[r, SIN_BLOCK * n + i] = state[2 * n + i, r]
        for k in range(TASK_ROWS):
            obs[r, task + k] = scratch[T + k, r]
        if cyclic:
            for k in range(CCD_ROWS):
                obs[r, ccd + k] = scratch[T + TASK_ROWS + k, r]
