"""The compiled step of the single and the vector environment (numba).

Stages, each a loop over the ``m`` chains of the state laid out in :mod:`chain_env._state`,
and four entry points: :func:`step_batch` (the vector env: a step and its autoresets),
:func:`step_single` (the single env, ``m = 1``), and, from :mod:`chain_env._reset` (the
episode starts: draws, the cached rows, the first observation), :func:`reset_rows` (start
episodes from given ``q`` and targets) and :func:`draw_rows` (draw them first). A chain's
results depend only on its own state and action, through the same float64 operations in the
same order whatever ``m`` is, hence the vector env equals ``m`` single envs bit for bit by
construction; ``tests/chain_env/test_vector.py`` checks it.

Arithmetic (against :func:`chain_env.task.build_observation`, the reference)
    * ``sin``, ``cos``, ``tanh`` and the norm are :mod:`chain_env._libm`'s; the reward is
      :func:`chain_env.reward.step_reward`, the definition every env shares (its ``log1p``
      :mod:`chain_env._libm`'s too, so that the rewards' loop vectorises).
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

Autoresets (:func:`step_batch`; the starts themselves are :mod:`chain_env._reset`'s)
    ``NEXT_STEP``: a chain that ended is flagged; the next call draws and prepares it before
    moving the others, and its own stages observe it, unmoved (joints mode recomputes
    everything from ``q`` anyway). ``SAME_STEP``: the chains that ended have their final
    observation and info copied out, then start, in the same call. A chain without a known
    generator, or every chain when the caller says so (a target sampler, a Python callback),
    is listed for the caller to reset instead. The outputs (rewards, flags, info entries) are
    loops of their own over the chains, which vectorise; only the lists of the chains that
    ended are built chain by chain (branch-free).

Every kernel checks the actions (finite) before it changes anything, so a rejected action
leaves the state untouched.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from chain_env._libm import TRIG_LIMIT, clip, sincos
from chain_env._reset import (
    DENSE,
    _draw,
    _final_outputs,
    _finish,
    _pivot_rows,
    _restart_flagged,
    _start,
    _store_observation,
    draw_rows,
    reset_rows,
)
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
    PARAM_LOG_SCALE,
    PARAM_MAX_STEP,
    PARAM_RANDOM_START,
    PARAM_REWARD,
    PARAM_TOTAL,
    PASS_END,
    RESTARTED,
    RNG_NEXT_DOUBLE,
    SCRATCH_ACTIONS,
    SCRATCH_NEW,
    SKIP,
    SKIPPED,
    UPDATES,
)
from chain_env.reward import LOG, step_reward

__all__ = [
    "DISABLED",
    "NEXT_STEP",
    "SAME_STEP",
    "draw_rows",
    "reset_rows",
    "step_batch",
    "step_single",
]

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


@njit(**_JIT)
def _load_actions(actions: np.ndarray, scratch: np.ndarray) -> int:  # pragma: no cover - compiled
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


# --- outputs ----------------------------------------------------------------------------------


@njit(**_JIT)
def _info_rows(
    state: np.ndarray,
    counters: np.ndarray,
    params: np.ndarray,
    flags: np.ndarray,
    errors: np.ndarray,
    ends: np.ndarray,
    out_counts: np.ndarray,
    r0: int,
    r1: int,
) -> None:  # pragma: no cover - compiled
    """The info entries of :func:`step_batch`'s outputs of chains ``r0 .. r1-1``, from state.

    ``errors`` (``(m,)``) and ``ends`` (``(m, 2)``) are views of :func:`step_batch`'s values.
    """
    n = params.shape[0] - PARAM_COUNT
    eps = params[PARAM_EPS]
    E = 7 * n + ERROR
    P = 7 * n + END
    for r in range(np.uint64(r0), np.uint64(r1)):  # unsigned: see chain_env._reset
        error = state[E, r]
        flags[2, r] = error < eps
        errors[r] = error
        ends[r, 0] = state[P, r]
        ends[r, 1] = state[P + 1, r]
        out_counts[0, r] = counters[CYCLES, r]
        out_counts[1, r] = counters[UPDATES, r]
        out_counts[2, r] = counters[NEXT, r]


@njit(**_JIT)
def _rewards(
    state: np.ndarray, counters: np.ndarray, params: np.ndarray, values: np.ndarray, m: int
) -> None:  # pragma: no cover - compiled
    """The step rewards of the ``m`` chains into ``values[:m]`` (0 for the chains not stepped).

    A loop of its own, over :func:`chain_env.reward.step_reward` (selects, its ``log1p``
    branch-free), so that it vectorises; the ``"log"`` case with the code as a constant, so
    that LLVM drops the other cases from it (and ``log1p`` from the others).
    """
    n = params.shape[0] - PARAM_COUNT
    eps = params[PARAM_EPS]
    total = params[PARAM_TOTAL]
    scale = params[PARAM_LOG_SCALE]
    code = np.int64(params[PARAM_REWARD])
    E = 7 * n + ERROR
    if code == LOG:
        for r in range(m):
            reward = step_reward(state[E, r], eps, total, scale, LOG)
            values[r] = reward if counters[SKIP, r] == 0 else 0.0
    else:
        for r in range(m):
            reward = step_reward(state[E, r], eps, total, scale, code)
            values[r] = reward if counters[SKIP, r] == 0 else 0.0


@njit(**_JIT)
def _flags_and_info(
    state: np.ndarray,
    counters: np.ndarray,
    params: np.ndarray,
    flags: np.ndarray,
    values: np.ndarray,
    out_counts: np.ndarray,
    m: int,
    max_cycles: int,
    time_limit: int,
) -> int:  # pragma: no cover - compiled
    """:func:`step_batch`'s flags and info entries of the ``m`` chains (vectorised loops).

    Also clears the ``RESTARTED`` flags (those chains are stepped chains again from now on).
    Returns how many chains are still ``SKIPPED`` (``NEXT_STEP``: not drawn for by this call).
    """
    n = params.shape[0] - PARAM_COUNT
    eps = params[PARAM_EPS]
    E = 7 * n + ERROR
    errors = values[m : 2 * m]
    ends = values[2 * m : 4 * m].reshape(m, 2)
    pending = 0
    for r in range(m):
        skip = counters[SKIP, r]
        live = skip == 0
        cycles = counters[CYCLES, r]
        done = state[E, r] < eps
        flags[0, r] = live and done
        flags[1, r] = live and ((not done and cycles >= max_cycles) or cycles >= time_limit)
        pending += skip == SKIPPED
        counters[SKIP, r] = 0 if skip == RESTARTED else skip
    _info_rows(state, counters, params, flags, errors, ends, out_counts, 0, m)
    for k in range(3, flags.shape[0]):
        for r in range(m):
            flags[k, r] = True
    return pending


# --- entry points -----------------------------------------------------------------------------

# Autoreset modes of step_batch (gymnasium.vector.AutoresetMode).
DISABLED, NEXT_STEP, SAME_STEP = range(3)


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
    rngs: np.ndarray,
    rows_out: np.ndarray,
    final_obs: np.ndarray,
    final_values: np.ndarray,
    final_counts: np.ndarray,
    final_flags: np.ndarray,
    max_cycles: int,
    time_limit: int,
    autoreset: int,
    draw: bool,
) -> tuple[int, int, int]:  # pragma: no cover - compiled
    """One step of every chain whose skip flag is clear (the vector env), its outputs, resets.

    A chain that ends (terminated or truncated) is reset as ``autoreset`` says: ``NEXT_STEP``
    sets its skip flag, so the next call skips it and resets it (reward 0, both flags
    ``False``, the reset's info); ``SAME_STEP`` records its final observation and info, then
    resets it in this call (the outputs other than reward and flags become the reset's);
    ``DISABLED`` leaves it. A reset draws from the chain's generator (:func:`_draw`) if
    ``draw`` and ``rngs`` has one for it; else the chain is listed for the caller to reset.

    Args:
        state: Float state ``(7n + 5, c)``, ``c >= m`` columns (:func:`chain_env._state.columns`;
            the chains are the first ``m``), updated.
        counters: Integer state ``(COUNTER_ROWS, c)``, updated.
        params: Constants (:func:`chain_env._state.new_params`).
        scratch: Scratch ``(scratch_rows(n), c)``.
        actions: Actions ``(m, n)`` (joints mode) or ``(m, 1)`` (cyclic mode), float32 or
            float64, read in float64, never written.
        obs: Observations ``(m, size)`` float32, updated in place (a chain left for the caller
            to reset keeps its row).
        flags: Output bool ``(k, m)``, ``k >= 3``: terminated (``error < eps``), truncated
            (``cycles >= max_cycles`` without termination, or ``cycles >= time_limit``),
            both ``False`` for skipped chains, and ``error < eps``; rows ``3 ..`` are set to
            ``True`` (the info's masks).
        values: Output float64 ``(4m,)``: the rewards (0 for skipped chains), the errors,
            then the end points ``(m, 2)``.
        out_counts: Output int64 ``(3, m)``: cycles, joint updates, next joint.
        rngs: The chains' generators (:mod:`chain_env._state`), ``(RNG_ROWS, m)``.
        rows_out: Output int64 ``(3, m)``: row 0 the chains that ended, row 1 those left for
            the caller to reset (counts returned), row 2 scratch (the chains reset here).
        final_obs: ``SAME_STEP``: output float32 ``(m, size)``, the ended chains'
            observations before their reset, in the order of ``rows_out[0]``.
        final_values: ``SAME_STEP``: output float64 ``(3m,)``, the errors and end points of
            ``values`` before the resets, 0 for the chains that did not end.
        final_counts: ``SAME_STEP``: output int64 ``(3, m)``, ``out_counts`` before the
            resets, 0 for the chains that did not end.
        final_flags: ``SAME_STEP``: output bool ``(k, m)``: ``error < eps`` before the resets
            (``False`` for the chains that did not end), then ``k - 1`` rows of the mask of
            the chains that ended.
        max_cycles: The env's cycle cap.
        time_limit: ``max_episode_steps`` (``TimeLimit`` semantics), or a huge number.
        autoreset: ``DISABLED``, ``NEXT_STEP`` or ``SAME_STEP``.
        draw: Whether chains with a generator are reset here (``False``: all are listed).

    Returns:
        ``(bad, ended, left)``: ``bad`` is -1, or the first row of ``actions`` with a NaN or
        inf (then nothing has changed); ``ended`` and ``left`` count ``rows_out``'s rows.
    """
    bad = _load_actions(actions, scratch)
    if bad >= 0:
        return bad, 0, 0
    m = actions.shape[0]
    restart = rows_out[2]
    if autoreset == NEXT_STEP and draw:  # those that ended at the last step start now
        _restart_flagged(state, counters, params, scratch, obs, rngs, restart, m)
    _advance(state, counters, params, scratch, obs, m)
    _rewards(state, counters, params, values, m)
    pending = _flags_and_info(
        state, counters, params, flags, values, out_counts, m, max_cycles, time_limit
    )
    ended = 0
    for r in range(m):  # the chains that ended, in order: branch-free compaction
        rows_out[0, ended] = r
        ended += flags[0, r] or flags[1, r]
    left = 0
    if pending:  # NEXT_STEP: chains still flagged that this call could not draw for
        for r in range(m):
            if counters[SKIP, r] == SKIPPED:
                rows_out[1, left] = r
                left += 1
    if autoreset == NEXT_STEP:
        for k in range(ended):
            counters[SKIP, rows_out[0, k]] = SKIPPED
    if autoreset == SAME_STEP and ended:
        _final_outputs(
            obs,
            flags,
            values,
            out_counts,
            rows_out[0],
            ended,
            final_obs,
            final_values,
            final_counts,
            final_flags,
        )
        count = 0
        for k in range(ended):
            r = rows_out[0, k]
            if draw and rngs[RNG_NEXT_DOUBLE, r] != 0:
                restart[count] = r
                count += 1
            else:
                rows_out[1, left] = r
                left += 1
        if count:
            straight = params[PARAM_RANDOM_START] == 0.0  # then _draw sets q = +0.0
            _draw(state, params, rngs, restart, count)
            _start(state, counters, params, scratch, obs, restart, count, True, straight)
            errors = values[m : 2 * m]
            ends = values[2 * m : 4 * m].reshape(m, 2)
            # The reset's info entries; over the span if dense (the others' are recomputed
            # from their unchanged state, as they are).
            low = restart[0]
            high = restart[count - 1] + 1  # rows_out[0] is in increasing order
            if DENSE * count >= high - low:
                _info_rows(state, counters, params, flags, errors, ends, out_counts, low, high)
            else:
                for k in range(count):
                    r = restart[k]
                    _info_rows(state, counters, params, flags, errors, ends, out_counts, r, r + 1)
    return -1, ended, left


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
