"""The moves of the compiled step (numba): the actions, the joints, the cached rows.

Stages, each a loop over the ``m`` chains of the state laid out in :mod:`chain_env._state`:
:func:`load_actions` checks and transposes the actions, :func:`advance` moves every chain
(joints or cyclic mode) and ends with the observation stages (:mod:`chain_env._observe`).
:func:`chain_env._step.step_batch` and :func:`~chain_env._step.step_single` call them.

Arithmetic (against :func:`chain_env.task.build_observation`, the reference)
    * ``sin``, ``cos``, ``tanh`` and the norm are :mod:`chain_env._libm`'s.
    * Link directions are complex products of the ``(cos q_i, sin q_i)`` rows (no second
      trigonometric pass) and lengths are divided by ``L`` as products with ``1 / L``.
    * Joints mode moves every joint: ``n`` ``sincos`` per step, O(n).
    * Cyclic mode is amortised O(1) per step, the CCD kernel's trick: the schedule walks
      down the joints within a pass, and the joints below the moved joint ``j`` keep their
      positions, so a step computes one ``sincos`` (of the new ``q_j``), rotates the end point
      about ``p_j`` by the complex ratio of the new and the old ``(cos q_j, sin q_j)`` and
      updates only joint ``j``'s observation entries. The joint positions and the end point
      are rebuilt from the cached rows once per pass (when the next pivot has moved), from the
      lowest joint moved, which also stops any drift of the end point.

    So the end point equals :func:`chain_env.kinematics.forward_kinematics` of ``q`` within
    ~1e-12 (a few ulp per link and per rotation since the last rebuild;
    ``tests/chain_env/test_vector.py`` pins it over 1e5 steps), ``q`` itself is exact (the sum
    of the clipped, scaled actions), and the observation, rounded once to float32 from those
    float64 values, equals :func:`~chain_env.task.build_observation` bit for bit almost always
    and within one float32 ulp always (``tests/chain_env/test_env.py`` pins both).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from chain_env._libm import JIT, TRIG_LIMIT, clip, sincos
from chain_env._observe import finish, pivot_rows, store_observation
from chain_env._state import (
    CYCLES,
    LOW,
    NEXT,
    PARAM_COUNT,
    PARAM_CYCLIC,
    PARAM_ICCD,
    PARAM_MAX_STEP,
    PASS_END,
    SCRATCH_ACTIONS,
    SCRATCH_NEW,
    SKIP,
    UPDATES,
)
from chain_env.observation import COS_BLOCK, SIN_BLOCK, TASK_BLOCK, TASK_ROWS

__all__ = ["advance", "load_actions"]


@njit(**JIT)
def load_actions(actions: np.ndarray, scratch: np.ndarray) -> int:  # pragma: no cover - compiled
    """Copy the actions ``(m, w)`` into scratch rows ``SCRATCH_ACTIONS + i``; the first bad row.

    Transposed, so that the stages' loops over the chains vectorise. Returns the first row
    with a NaN or inf, or -1; only scratch is written, so a rejected batch changes no state.
    """
    m, w = actions.shape
    bad = 0
    # Blocks of 8 chains, joint by joint: the stores of a block are one vector per scratch row.
    full = m - m % 8
    for r0 in range(0, full, 8):
        for i in range(w):
            for k in range(8):
                a = np.float64(actions[r0 + k, i])
                bad += not math.isfinite(a)
                scratch[SCRATCH_ACTIONS + i, r0 + k] = a
    for r in range(full, m):
        for i in range(w):
            a = np.float64(actions[r, i])
            bad += not math.isfinite(a)
            scratch[SCRATCH_ACTIONS + i, r] = a
    if bad == 0:
        return -1
    for r in range(actions.shape[0]):
        for i in range(actions.shape[1]):
            if not math.isfinite(actions[r, i]):
                return r
    return -1  # unreachable


@njit(**JIT)
def _angle_cosines(state: np.ndarray, n: int, m: int) -> None:  # pragma: no cover - compiled
    """Rows ``cos q_i``, ``sin q_i`` of every chain from ``q`` (one vectorised loop)."""
    big = 0
    for i in range(n):
        for r in range(m):
            q = state[i, r]
            s, c = sincos(q)
            big += abs(q) > TRIG_LIMIT
            state[n + i, r] = c
            state[2 * n + i, r] = s
    if big:
        for i in range(n):
            for r in range(m):
                q = state[i, r]
                if abs(q) > TRIG_LIMIT:
                    state[n + i, r] = math.cos(q)
                    state[2 * n + i, r] = math.sin(q)


@njit(**JIT)
def _rebuild(
    state: np.ndarray, links: np.ndarray, params: np.ndarray, r: int, n: int, low: int
) -> None:  # pragma: no cover
    """Directions and positions of links ``low .. n-1`` of chain ``r`` (end point included).

    ``theta_i``'s direction is ``theta_{i-1}``'s times ``(cos q_i, sin q_i)``; joints
    ``0 .. low`` and links ``0 .. low-1`` are unchanged and read from the chain's row of
    ``links`` (the chain-major view of the state's cyclic rows, :mod:`chain_env._state`).
    """
    if low == 0:
        c = 1.0
        s = 0.0
    else:
        c = links[r, 6 * low - 4]
        s = links[r, 6 * low - 3]
    x = links[r, 6 * low + 4]
    y = links[r, 6 * low + 5]
    for i in range(low, n):
        cq = links[r, 6 * i]
        sq = links[r, 6 * i + 1]
        if i == 0:
            c = cq
            s = sq
        else:
            c, s = c * cq - s * sq, s * cq + c * sq
        links[r, 6 * i + 2] = c
        links[r, 6 * i + 3] = s
        length = params[PARAM_COUNT + i]
        x += length * c
        y += length * s
        if i + 1 < n:  # joint i + 1; the last is the end point, in the state's own rows
            links[r, 6 * i + 10] = x
            links[r, 6 * i + 11] = y
    state[7 * n, r] = x
    state[7 * n + 1, r] = y


@njit(**JIT)
def _end_points(state: np.ndarray, params: np.ndarray, n: int, m: int) -> None:  # pragma: no cover
    """End point of every chain from the ``cos``/``sin`` rows, :func:`_rebuild`'s sums vectorised.

    Only the end point is kept: the direction accumulators use the rows of link 0.
    """
    C = 3 * n
    S = 4 * n
    X = 7 * n
    Y = 7 * n + 1
    length = params[PARAM_COUNT]
    for r in range(m):
        c = state[n, r]
        s = state[2 * n, r]
        state[C, r] = c
        state[S, r] = s
        state[X, r] = 0.0 + length * c
        state[Y, r] = 0.0 + length * s
    for i in range(1, n):
        length = params[PARAM_COUNT + i]
        for r in range(m):
            cq = state[n + i, r]
            sq = state[2 * n + i, r]
            pc = state[C, r]
            ps = state[S, r]
            c = pc * cq - ps * sq
            s = ps * cq + pc * sq
            state[C, r] = c
            state[S, r] = s
            state[X, r] = state[X, r] + length * c
            state[Y, r] = state[Y, r] + length * s


@njit(**JIT)
def _move_joints(
    state: np.ndarray,
    counters: np.ndarray,
    params: np.ndarray,
    scratch: np.ndarray,
    n: int,
    m: int,
) -> None:  # pragma: no cover - compiled
    """Joints mode: ``q_i += clip(a_i, -1, 1) * max_step`` for every chain not skipped.

    The actions are read from the scratch, transposed (rows ``SCRATCH_ACTIONS + i``), so that the
    update vectorises.
    """
    max_step = params[PARAM_MAX_STEP]
    U = SCRATCH_ACTIONS
    for i in range(n):
        for r in range(m):
            delta = clip(scratch[U + i, r], -1.0, 1.0) * max_step
            delta = 0.0 if counters[SKIP, r] else delta
            q = state[i, r]
            moved = delta != 0.0
            state[i, r] = q + delta if moved else q
            counters[UPDATES, r] += moved
    for r in range(m):
        counters[CYCLES, r] += not counters[SKIP, r]


@njit(**JIT)
def _move_cyclic(
    state: np.ndarray,
    counters: np.ndarray,
    params: np.ndarray,
    scratch: np.ndarray,
    obs: np.ndarray,
    n: int,
    m: int,
) -> None:  # pragma: no cover - compiled
    """Cyclic mode: move each chain's scheduled joint (action in scratch row ``SCRATCH_ACTIONS``).

    Three passes over the chains: the new angles, their ``sincos`` (vectorised), then per
    chain the rotation of the end point (or the rebuild at a pass end), the schedule and the
    observation entries of the moved and the next joint.
    """
    max_step = params[PARAM_MAX_STEP]
    iccd = params[PARAM_ICCD] != 0.0
    links = state[n : 7 * n].reshape(state.shape[1], 6 * n)  # chain_env._state: the links
    N = SCRATCH_NEW  # scratch rows: new angle, its sin, its cos
    for r in range(m):
        j = counters[NEXT, r]
        delta = clip(scratch[SCRATCH_ACTIONS, r], -1.0, 1.0) * max_step
        delta = 0.0 if counters[SKIP, r] else delta
        scratch[N, r] = state[j, r] + delta if delta != 0.0 else state[j, r]
    big = 0
    for r in range(m):
        q = scratch[N, r]
        s, c = sincos(q)
        big += abs(q) > TRIG_LIMIT
        scratch[N + 1, r] = s
        scratch[N + 2, r] = c
    if big:
        for r in range(m):
            q = scratch[N, r]
            if abs(q) > TRIG_LIMIT:
                scratch[N + 1, r] = math.sin(q)
                scratch[N + 2, r] = math.cos(q)
    hot = TASK_BLOCK * n + TASK_ROWS  # the one-hot of the next joint
    for r in range(m):
        if counters[SKIP, r]:
            continue
        j = counters[NEXT, r]
        low = counters[LOW, r]
        # Counted when the change is not zero, even if it is below q_j's last bit.
        moved = clip(scratch[SCRATCH_ACTIONS, r], -1.0, 1.0) * max_step != 0.0
        rc = 1.0
        rs = 0.0
        if moved:
            state[j, r] = scratch[N, r]
            sn = scratch[N + 1, r]
            cn = scratch[N + 2, r]
            co = links[r, 6 * j]
            so = links[r, 6 * j + 1]
            links[r, 6 * j] = cn
            links[r, 6 * j + 1] = sn
            obs[r, COS_BLOCK * n + j] = cn
            obs[r, SIN_BLOCK * n + j] = sn
            # Rotation by the effective change q_new - q_old: (cn + i sn) / (co + i so).
            rc = cn * co + sn * so
            rs = sn * co - cn * so
            if j < low:
                low = j
        last = counters[PASS_END, r]
        if j > last:
            nj = j - 1
        else:  # the pass ends: the next starts at joint n - 1
            nj = n - 1
            if iccd:  # pass k + 1 goes one joint further down (after pass n: pass 1 again)
                counters[PASS_END, r] = last - 1 if last > 0 else n - 1
        counters[NEXT, r] = nj
        if nj >= low:  # the next pivot has moved (a pass ends): rebuild from the lowest moved
            _rebuild(state, links, params, r, n, low)
            low = n
        elif moved:  # joints 0 .. j keep their place: rotate the end point about p_j
            px = links[r, 6 * j + 4]
            py = links[r, 6 * j + 5]
            ux = state[7 * n, r] - px
            uy = state[7 * n + 1, r] - py
            state[7 * n, r] = px + (rc * ux - rs * uy)
            state[7 * n + 1, r] = py + (rs * ux + rc * uy)
        counters[LOW, r] = low
        obs[r, hot + j] = 0.0
        obs[r, hot + nj] = 1.0
        counters[UPDATES, r] += moved
        counters[CYCLES, r] += 1


@njit(**JIT)
def advance(
    state: np.ndarray,
    counters: np.ndarray,
    params: np.ndarray,
    scratch: np.ndarray,
    obs: np.ndarray,
    m: int,
) -> None:  # pragma: no cover - compiled
    """One step of the ``m`` chains, with their actions already in the scratch (transposed)."""
    n = params.shape[0] - PARAM_COUNT
    cyclic = params[PARAM_CYCLIC] != 0.0
    if cyclic:
        _move_cyclic(state, counters, params, scratch, obs, n, m)
    else:
        _move_joints(state, counters, params, scratch, n, m)
        _angle_cosines(state, n, m)
        _end_points(state, params, n, m)
    zero = np.int64(0)  # not a literal 0: chain_env._libm.JIT says why
    finish(state, params, scratch, n, zero, m)
    if cyclic:
        pivot_rows(state, counters, scratch, n, zero, m)
    store_observation(state, counters, scratch, obs, n, zero, m, not cyclic)
