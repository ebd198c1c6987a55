"""The compiled step of the single and the vector environment (numba).

Stages, each a loop over the ``m`` chains of the state laid out in :mod:`chain_env._state`,
and three entry points: :func:`reset_rows` (start episodes), :func:`step_batch` (the vector
env) and :func:`step_single` (the single env, ``m = 1``). A chain's results depend only on
its own state and action, through the same float64 operations in the same order whatever
``m`` is, hence the vector env equals ``m`` single envs bit for bit by construction;
``tests/chain_env/test_vector.py`` checks it.

Arithmetic (against :func:`chain_env.task.build_observation`, the reference)
    * ``sin``, ``cos``, ``tanh`` and the norm are :mod:`chain_env._libm`'s; the reward is
      :func:`chain_env.reward.step_reward`, the definition every env shares.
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

Every kernel checks the actions (finite) before it changes anything, so a rejected action
leaves the state untouched.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from chain_env._libm import SQ_HIGH, SQ_LOW, TRIG_LIMIT, clip, norm, sincos, sincos_checked, tanh
from chain_env._state import (
    CYCLES,
    END,
    ERROR,
    LOW,
    NEXT,
    PARAM_COUNT,
    PARAM_CYCLIC,
    PARAM_EPS,
    PARAM_ICCD,
    PARAM_INV_FINE,
    PARAM_INV_TOTAL,
    PARAM_LOG_SCALE,
    PARAM_MAX_STEP,
    PARAM_REWARD,
    PARAM_TOTAL,
    PASS_END,
    SCRATCH_ACTIONS,
    SCRATCH_NEW,
    SCRATCH_TASK,
    SKIP,
    UPDATES,
)
from chain_env.reward import step_reward

__all__ = ["reset_rows", "step_batch", "step_single"]

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


@njit(**_JIT)
def _load_actions(actions: np.ndarray, scratch: np.ndarray) -> int:  # pragma: no cover - compiled
    """Copy the actions ``(m, w)`` into scratch rows ``SCRATCH_ACTIONS + i``; the first bad row.

    Transposed, so that the stages' loops over the chains vectorise. Returns the first row
    with a NaN or inf, or -1; only scratch is written, so a rejected batch changes no state.
    """
    bad = 0
    for r in range(actions.shape[0]):
        for i in range(actions.shape[1]):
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


@njit(**_JIT)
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


@njit(**_JIT)
def _rebuild(
    state: np.ndarray, params: np.ndarray, r: int, n: int, low: int
) -> None:  # pragma: no cover
    """Directions and positions of links ``low .. n-1`` of chain ``r`` (end point included).

    ``theta_i``'s direction is ``theta_{i-1}``'s times ``(cos q_i, sin q_i)``; joints
    ``0 .. low`` and links ``0 .. low-1`` are unchanged and read from the state.
    """
    if low == 0:
        c = 1.0
        s = 0.0
    else:
        c = state[3 * n + low - 1, r]
        s = state[4 * n + low - 1, r]
    x = state[5 * n + 2 * low, r]
    y = state[5 * n + 2 * low + 1, r]
    for i in range(low, n):
        cq = state[n + i, r]
        sq = state[2 * n + i, r]
        if i == 0:
            c = cq
            s = sq
        else:
            c, s = c * cq - s * sq, s * cq + c * sq
        state[3 * n + i, r] = c
        state[4 * n + i, r] = s
        length = params[PARAM_COUNT + i]
        x += length * c
        y += length * s
        state[5 * n + 2 * i + 2, r] = x  # row 7n, 7n + 1 for i = n - 1: the end point
        state[5 * n + 2 * i + 3, r] = y


@njit(**_JIT)
def _end_points(state: np.ndarray, params: np.ndarray, n: int, m: int) -> None:  # pragma: no cover
    """End point of every chain, :func:`_rebuild`'s sums vectorised (joints mode).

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


@njit(**_JIT)
def _finish(
    state: np.ndarray, params: np.ndarray, scratch: np.ndarray, n: int, r0: int, r1: int
) -> None:  # pragma: no cover - compiled
    """Error and the 8 task rows of the observation of chains ``r0 .. r1-1``, into the scratch.

    Vectorised: the results go to contiguous float64 rows of the scratch (a separate array,
    so that LLVM needs few run-time alias checks); :func:`_store_observation` copies them into
    the (row-major) observation.
    """
    inv = params[PARAM_INV_TOTAL]
    inv_fine = params[PARAM_INV_FINE]
    X = 7 * n
    T = SCRATCH_TASK
    odd = 0
    for r in range(r0, r1):
        x = state[X, r]
        y = state[X + 1, r]
        tx = state[X + 2, r]
        ty = state[X + 3, r]
        dx = tx - x
        dy = ty - y
        scratch[T, r] = clip(x * inv, -1.0, 1.0)
        scratch[T + 1, r] = clip(y * inv, -1.0, 1.0)
        scratch[T + 2, r] = clip(tx * inv, -1.0, 1.0)
        scratch[T + 3, r] = clip(ty * inv, -1.0, 1.0)
        scratch[T + 4, r] = clip(dx * inv, -2.0, 2.0)
        scratch[T + 5, r] = clip(dy * inv, -2.0, 2.0)
        scratch[T + 6, r] = tanh(dx * inv_fine)
        scratch[T + 7, r] = tanh(dy * inv_fine)
        s = dx * dx + dy * dy
        odd += not (SQ_LOW < s < SQ_HIGH)
        state[X + 4, r] = math.sqrt(s)
    if odd:
        for r in range(r0, r1):
            dx = state[X + 2, r] - state[X, r]
            dy = state[X + 3, r] - state[X + 1, r]
            state[X + 4, r] = norm(dx, dy)


@njit(**_JIT)
def _pivot_rows(
    state: np.ndarray,
    counters: np.ndarray,
    scratch: np.ndarray,
    n: int,
    r0: int,
    r1: int,
) -> None:  # pragma: no cover - compiled
    """The last two cyclic rows (direction from ``p_n - p_j`` to ``t - p_j``) into the scratch."""
    X = 7 * n
    T = SCRATCH_TASK
    for r in range(r0, r1):
        j = counters[NEXT, r]
        px = state[5 * n + 2 * j, r]
        py = state[5 * n + 2 * j + 1, r]
        ux = state[X, r] - px
        uy = state[X + 1, r] - py
        wx = state[X + 2, r] - px
        wy = state[X + 3, r] - py
        cross = ux * wy - uy * wx
        dot = ux * wx + uy * wy
        size = norm(cross, dot)
        if size > 0.0:
            scratch[T + 8, r] = dot / size
            scratch[T + 9, r] = cross / size
        else:
            scratch[T + 8, r] = 1.0
            scratch[T + 9, r] = cross


@njit(**_JIT)
def _store_observation(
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
    rows = 10 if obs.shape[1] > 2 * n + 8 else 8
    for r in range(r0, r1):
        if counters[SKIP, r]:
            continue
        if angles:
            for i in range(n):
                obs[r, i] = state[n + i, r]
                obs[r, n + i] = state[2 * n + i, r]
        for k in range(8):
            obs[r, 2 * n + k] = scratch[T + k, r]
        if rows == 10:
            obs[r, 3 * n + 8] = scratch[T + 8, r]
            obs[r, 3 * n + 9] = scratch[T + 9, r]


@njit(**_JIT)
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


@njit(**_JIT)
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
    hot = 2 * n + 8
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
            co = state[n + j, r]
            so = state[2 * n + j, r]
            state[n + j, r] = cn
            state[2 * n + j, r] = sn
            obs[r, j] = cn
            obs[r, n + j] = sn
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
            _rebuild(state, params, r, n, low)
            low = n
        elif moved:  # joints 0 .. j keep their place: rotate the end point about p_j
            px = state[5 * n + 2 * j, r]
            py = state[5 * n + 2 * j + 1, r]
            ux = state[7 * n, r] - px
            uy = state[7 * n + 1, r] - py
            state[7 * n, r] = px + (rc * ux - rs * uy)
            state[7 * n + 1, r] = py + (rs * ux + rc * uy)
        counters[LOW, r] = low
        obs[r, hot + j] = 0.0
        obs[r, hot + nj] = 1.0
        counters[UPDATES, r] += moved
        counters[CYCLES, r] += 1


@njit(**_JIT)
def _advance(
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
    _finish(state, params, scratch, n, 0, m)
    if cyclic:
        _pivot_rows(state, counters, scratch, n, 0, m)
    _store_observation(state, counters, scratch, obs, n, 0, m, not cyclic)


# --- entry points ------------------------------------------------------------------------------


@njit(**_JIT)
def reset_rows(
    state: np.ndarray,
    counters: np.ndarray,
    params: np.ndarray,
    scratch: np.ndarray,
    obs: np.ndarray,
    rows: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Start the episodes of chains ``rows`` from the ``q`` and target already in ``state``.

    Rebuilds every cached row, the error and the whole observation row; resets the counters
    and the schedule (joint ``n - 1``, pass 1) and clears the skip flag.
    """
    n = params.shape[0] - PARAM_COUNT
    cyclic = params[PARAM_CYCLIC] != 0.0
    for k in range(rows.shape[0]):
        r = rows[k]
        for i in range(n):
            s, c = sincos_checked(state[i, r])
            state[n + i, r] = c
            state[2 * n + i, r] = s
            obs[r, i] = c
            obs[r, n + i] = s
        state[5 * n, r] = 0.0
        state[5 * n + 1, r] = 0.0
        _rebuild(state, params, r, n, 0)
        counters[CYCLES, r] = 0
        counters[UPDATES, r] = 0
        counters[NEXT, r] = n - 1
        counters[PASS_END, r] = n - 1 if params[PARAM_ICCD] != 0.0 else 0
        counters[LOW, r] = n
        counters[SKIP, r] = 0
        if cyclic:
            for i in range(n):
                obs[r, 2 * n + 8 + i] = 1.0 if i == n - 1 else 0.0
        _finish(state, params, scratch, n, r, r + 1)
        if cyclic:
            _pivot_rows(state, counters, scratch, n, r, r + 1)
        _store_observation(state, counters, scratch, obs, n, r, r + 1, False)


@njit(**_JIT)
def step_batch(
    state: np.ndarray,
    counters: np.ndarray,
    params: np.ndarray,
    scratch: np.ndarray,
    actions: np.ndarray,
    obs: np.ndarray,
    flags: np.ndarray,
    values: np.ndarray,
    out_counts: np.ndarray,
    max_cycles: int,
    time_limit: int,
) -> int:  # pragma: no cover - compiled
    """One step of every chain whose skip flag is clear (the vector env), and its outputs.

    Args:
        state: Float state ``(7n + 5, m)``, updated.
        counters: Integer state ``(COUNTER_ROWS, m)``, updated.
        params: Constants (:func:`chain_env._state.new_params`).
        scratch: Scratch ``(scratch_rows(n), m)``.
        actions: Actions ``(m, n)`` (joints mode) or ``(m, 1)`` (cyclic mode), float32 or
            float64, read in float64, never written.
        obs: Observations ``(m, size)`` float32, updated in place (skipped rows untouched).
        flags: Output bool ``(k, m)``, ``k >= 3``: terminated (``error < eps``), truncated
            (``cycles >= max_cycles`` without termination, or ``cycles >= time_limit``),
            both ``False`` for skipped chains, and ``error < eps``; rows ``3 ..`` are set to
            ``True`` (the info's masks).
        values: Output float64 ``(4m,)``: the rewards (0 for skipped chains), the errors,
            then the end points ``(m, 2)``.
        out_counts: Output int64 ``(3, m)``: cycles, joint updates, next joint.
        max_cycles: The env's cycle cap.
        time_limit: ``max_episode_steps`` (``TimeLimit`` semantics), or a huge number.

    Returns:
        -1, or the first row of ``actions`` with a NaN or inf (then nothing has changed).
    """
    bad = _load_actions(actions, scratch)
    if bad >= 0:
        return bad
    m = actions.shape[0]
    _advance(state, counters, params, scratch, obs, m)
    n = params.shape[0] - PARAM_COUNT
    eps = params[PARAM_EPS]
    total = params[PARAM_TOTAL]
    scale = params[PARAM_LOG_SCALE]
    code = np.int64(params[PARAM_REWARD])
    for r in range(m):
        live = counters[SKIP, r] == 0
        cycles = counters[CYCLES, r]
        error = state[7 * n + ERROR, r]
        done = error < eps
        flags[0, r] = live and done
        flags[1, r] = live and ((not done and cycles >= max_cycles) or cycles >= time_limit)
        flags[2, r] = done
        for k in range(3, flags.shape[0]):
            flags[k, r] = True
        values[r] = step_reward(error, eps, total, scale, code) if live else 0.0
        values[m + r] = error
        values[2 * m + 2 * r] = state[7 * n + END, r]
        values[2 * m + 2 * r + 1] = state[7 * n + END + 1, r]
        out_counts[0, r] = cycles
        out_counts[1, r] = counters[UPDATES, r]
        out_counts[2, r] = counters[NEXT, r]
    return -1


@njit(**_JIT)
def step_single(
    state: np.ndarray,
    counters: np.ndarray,
    params: np.ndarray,
    scratch: np.ndarray,
    action: np.ndarray,
    obs: np.ndarray,
) -> tuple[int, float, int, float]:  # pragma: no cover - compiled
    """One step of a single chain (``m = 1``): the single env's kernel.

    Args:
        state: Float state ``(7n + 5, 1)``.
        counters: Integer state ``(COUNTER_ROWS, 1)``.
        params: Constants (:func:`chain_env._state.new_params`).
        scratch: Scratch ``(scratch_rows(n), 1)``.
        action: ``(n,)`` or ``(1,)``, float32 or float64, never written.
        obs: ``(1, size)`` float32, updated in place.

    Returns:
        ``(joint updates since the reset, error, next joint, reward)``, or
        ``(-1, nan, -1, nan)`` without any change if the action has a NaN or inf.
    """
    for i in range(action.shape[0]):
        if not math.isfinite(action[i]):
            return -1, math.nan, -1, math.nan
    for i in range(action.shape[0]):
        scratch[SCRATCH_ACTIONS + i, 0] = action[i]
    _advance(state, counters, params, scratch, obs, 1)
    n = params.shape[0] - PARAM_COUNT
    error = state[7 * n + ERROR, 0]
    reward = step_reward(
        error,
        params[PARAM_EPS],
        params[PARAM_TOTAL],
        params[PARAM_LOG_SCALE],
        np.int64(params[PARAM_REWARD]),
    )
    return counters[UPDATES, 0], error, counters[NEXT, 0], reward
