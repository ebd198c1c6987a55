"""The compiled step of the single and the vector environment (numba).

Stages, each a loop over the ``m`` chains of the state laid out in :mod:`chain_env._state`,
and four entry points: :func:`reset_rows` (start episodes from given ``q`` and targets),
:func:`draw_rows` (draw them first), :func:`step_batch` (the vector env: a step and its
autoresets) and :func:`step_single` (the single env, ``m = 1``). A chain's results depend
only on its own state and action, through the same float64 operations in the same order
whatever ``m`` is, hence the vector env equals ``m`` single envs bit for bit by construction;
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

Episode starts (the vector env's resets, automatic or not)
    * Draws: each chain draws from its own ``np.random.Generator``, through the C
      ``next_double`` of its bit generator (:func:`chain_env._libm.next_double`; the addresses
      are the ``rngs`` rows of :mod:`chain_env._state`), the values and the order of
      :func:`chain_env.task.sample_targets` and :func:`~chain_env.task.sample_angles`
      (``Generator.uniform`` is ``low + (high - low) * next_double()``; the target's ``cos``
      and ``sin`` are the C library's, as NumPy's are), so the generators end where the single
      env's do (``tests/chain_env/test_autoreset.py`` checks both).
    * A start rebuilds a chain's cached rows from ``q`` stage by stage over the chains that
      start (one state row at a time, not chain by chain down the columns: fewer cache
      conflicts), the straight start's as the constants they are, then its error and
      observation; over the span of the chains when they are dense in it, since those stages
      give every other chain what it already has.
    * ``NEXT_STEP``: a chain that ended is flagged; the next :func:`step_batch` draws and
      prepares it before moving the others, and its own stages observe it, unmoved (joints
      mode recomputes everything from ``q`` anyway). ``SAME_STEP``: the chains that ended
      have their final observation and info copied out, then start, in the same call. A
      chain without a known generator, or every chain when the caller says so (a target
      sampler, a Python callback), is listed for the caller to reset instead.

Every kernel checks the actions (finite) before it changes anything, so a rejected action
leaves the state untouched.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from chain_env._libm import (
    SQ_HIGH,
    SQ_LOW,
    TRIG_LIMIT,
    clip,
    next_double,
    norm,
    sincos,
    tanh,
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
    PARAM_INV_FINE,
    PARAM_INV_TOTAL,
    PARAM_LOG_SCALE,
    PARAM_MAX_STEP,
    PARAM_R2_LOW,
    PARAM_R2_SPAN,
    PARAM_RANDOM_START,
    PARAM_RANDOM_TARGET,
    PARAM_REWARD,
    PARAM_TARGET_X,
    PARAM_TARGET_Y,
    PARAM_TOTAL,
    PASS_END,
    RESTARTED,
    RNG_NEXT_DOUBLE,
    RNG_STATE,
    SCRATCH_ACTIONS,
    SCRATCH_NEW,
    SCRATCH_TASK,
    SKIP,
    SKIPPED,
    TARGET,
    UPDATES,
)
from chain_env.reward import step_reward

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
# A start's last stages run over the span of its chains when they fill at least 1 / _DENSE of
# it: one vectorised pass costs about as much per chain as a quarter of a chain-by-chain pass.
_DENSE = 4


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
        if counters[SKIP, r] == SKIPPED:  # its reset is left to the caller: keep its last row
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


# --- episode starts ------------------------------------------------------------------------
# A start visits the chains ``rows[:count]`` stage by stage (one state row for all of them,
# then the next), not chain by chain: a chain's column crosses every state row, and with
# ``m`` a power of two its entries fall into one cache set, which a chain-by-chain walk thrashes.


@njit(**_JIT)
def _draw(
    state: np.ndarray, params: np.ndarray, rngs: np.ndarray, rows: np.ndarray, count: int
) -> None:  # pragma: no cover - compiled
    """The targets and ``q`` of chains ``rows[:count]``, as ``NLinkChainEnv.reset`` draws them.

    Each chain draws from its own generator (``rngs``), in the single env's order: the
    target first (:func:`chain_env.task.sample_targets`: ``sqrt`` of a uniform squared radius,
    a uniform angle in ``[-pi, pi)``, the C library's ``cos`` and ``sin``, which NumPy's are
    here), then ``q_0 .. q_{n-1}`` (:func:`chain_env.task.sample_angles`), each only if random.
    Drawing all the targets before the angles keeps every chain's own order.
    """
    n = params.shape[0] - PARAM_COUNT
    low = -math.pi
    span = math.pi - low  # high - low, as Generator.uniform computes it
    t = 7 * n + TARGET
    random_target = params[PARAM_RANDOM_TARGET] != 0.0
    for k in range(count):
        r = rows[k]
        if random_target:
            function = rngs[RNG_NEXT_DOUBLE, r]
            address = rngs[RNG_STATE, r]
            u = next_double(function, address)
            radius = math.sqrt(params[PARAM_R2_LOW] + params[PARAM_R2_SPAN] * u)
            angle = low + span * next_double(function, address)
            state[t, r] = radius * math.cos(angle)
            state[t + 1, r] = radius * math.sin(angle)
        else:
            state[t, r] = params[PARAM_TARGET_X]
            state[t + 1, r] = params[PARAM_TARGET_Y]
    random_start = params[PARAM_RANDOM_START] != 0.0
    for i in range(n):
        for k in range(count):
            r = rows[k]
            if random_start:
                u = next_double(rngs[RNG_NEXT_DOUBLE, r], rngs[RNG_STATE, r])
                state[i, r] = low + span * u
            else:
                state[i, r] = 0.0


@njit(**_JIT)
def _restart_counters(
    counters: np.ndarray, params: np.ndarray, rows: np.ndarray, count: int
) -> None:  # pragma: no cover - compiled
    """The counters and schedule of chains ``rows[:count]`` at a start (joint ``n - 1``, pass 1)."""
    n = params.shape[0] - PARAM_COUNT
    last = n - 1 if params[PARAM_ICCD] != 0.0 else 0
    for k in range(count):
        r = rows[k]
        counters[CYCLES, r] = 0
        counters[UPDATES, r] = 0
        counters[NEXT, r] = n - 1
        counters[PASS_END, r] = last
        counters[LOW, r] = n


@njit(**_JIT)
def _prepare(
    state: np.ndarray,
    counters: np.ndarray,
    params: np.ndarray,
    scratch: np.ndarray,
    obs: np.ndarray,
    rows: np.ndarray,
    count: int,
    straight: bool,
) -> None:  # pragma: no cover - compiled
    """Start the episodes of chains ``rows[:count]`` from their ``q``, short of the task rows.

    The cached rows up to the end point (:func:`_rebuild`'s products and sums, stage by
    stage), the joints' observation entries, the counters and the schedule (joint ``n - 1``,
    pass 1). The error and the task rows are :func:`_finish`'s and
    :func:`_store_observation`'s. Uses the scratch rows of the cyclic move's new angles.
    ``straight``: every ``q`` is ``+0.0`` (:func:`_prepare_straight`, the same values).
    """
    n = params.shape[0] - PARAM_COUNT
    if straight:
        _prepare_straight(state, counters, params, obs, rows, count)
        return
    Q, SIN, COS = SCRATCH_NEW, SCRATCH_NEW + 1, SCRATCH_NEW + 2
    for i in range(n):
        # q_i of the chains gathered into a scratch row, so that sincos runs vectorised.
        moved = 0
        for k in range(count):
            q = state[i, rows[k]]
            scratch[Q, k] = q
            moved += q != 0.0
        if moved:
            big = 0
            for k in range(count):
                q = scratch[Q, k]
                s, c = sincos(q)
                big += abs(q) > TRIG_LIMIT
                scratch[SIN, k] = s
                scratch[COS, k] = c
            if big:
                for k in range(count):
                    q = scratch[Q, k]
                    if abs(q) > TRIG_LIMIT:
                        scratch[SIN, k] = math.sin(q)
                        scratch[COS, k] = math.cos(q)
        for k in range(count):
            r = rows[k]
            # All zero (the straight start): sincos(+-0.0) is (+-0.0, 1.0) exactly.
            s = scratch[SIN, k] if moved else scratch[Q, k]
            c = scratch[COS, k] if moved else 1.0
            state[n + i, r] = c
            state[2 * n + i, r] = s
            obs[r, i] = c
            obs[r, n + i] = s
    for k in range(count):
        state[5 * n, rows[k]] = 0.0
        state[5 * n + 1, rows[k]] = 0.0
    for i in range(n):
        length = params[PARAM_COUNT + i]
        for k in range(count):
            r = rows[k]
            c = state[n + i, r]
            s = state[2 * n + i, r]
            if i > 0:
                pc = state[3 * n + i - 1, r]
                ps = state[4 * n + i - 1, r]
                c, s = pc * c - ps * s, ps * c + pc * s
            state[3 * n + i, r] = c
            state[4 * n + i, r] = s
            state[5 * n + 2 * i + 2, r] = state[5 * n + 2 * i, r] + length * c
            state[5 * n + 2 * i + 3, r] = state[5 * n + 2 * i + 1, r] + length * s
    _restart_counters(counters, params, rows, count)
    _one_hot_start(params, obs, rows, count)


@njit(**_JIT)
def _one_hot_start(
    params: np.ndarray, obs: np.ndarray, rows: np.ndarray, count: int
) -> None:  # pragma: no cover - compiled
    """Cyclic mode: the next-joint entries of the observation at a start (joint ``n - 1``)."""
    if params[PARAM_CYCLIC] == 0.0:
        return
    n = params.shape[0] - PARAM_COUNT
    for k in range(count):
        for i in range(n):
            obs[rows[k], 2 * n + 8 + i] = 1.0 if i == n - 1 else 0.0


@njit(**_JIT)
def _prepare_straight(
    state: np.ndarray,
    counters: np.ndarray,
    params: np.ndarray,
    obs: np.ndarray,
    rows: np.ndarray,
    count: int,
) -> None:  # pragma: no cover - compiled
    """:func:`_prepare` of chains whose ``q`` is ``+0.0`` (the straight start): constants only.

    The values :func:`_prepare` computes from ``q = +0.0``, exactly: ``(cos, sin) = (1, +0)``,
    directions ``1 * 1 - 0 * 0 = 1`` and ``0 * 1 + 1 * 0 = +0``, joint ``i + 1`` at
    ``(x_i + l_i * 1, y_i + l_i * 0) = (x_i + l_i, +0)``; the same for every chain.
    """
    n = params.shape[0] - PARAM_COUNT
    x = 0.0
    for k in range(count):
        state[5 * n, rows[k]] = 0.0
        state[5 * n + 1, rows[k]] = 0.0
    for i in range(n):
        x = x + params[PARAM_COUNT + i] * 1.0
        for k in range(count):
            r = rows[k]
            state[n + i, r] = 1.0
            state[2 * n + i, r] = 0.0
            state[3 * n + i, r] = 1.0
            state[4 * n + i, r] = 0.0
            state[5 * n + 2 * i + 2, r] = x
            state[5 * n + 2 * i + 3, r] = 0.0
            obs[r, i] = 1.0
            obs[r, n + i] = 0.0
    _restart_counters(counters, params, rows, count)
    _one_hot_start(params, obs, rows, count)


@njit(**_JIT)
def _start(
    state: np.ndarray,
    counters: np.ndarray,
    params: np.ndarray,
    scratch: np.ndarray,
    obs: np.ndarray,
    rows: np.ndarray,
    count: int,
    span: bool,
    straight: bool,
) -> None:  # pragma: no cover - compiled
    """Start the episodes of chains ``rows[:count]`` from the ``q`` and target in ``state``.

    :func:`_prepare`, then the error and the whole observation row; clears the skip flags.
    With ``span`` (every other chain's observation is that of its state: right after a
    step), where the chains are dense enough in their span, the last stages run vectorised
    over the whole span, which gives the other chains what they have. ``straight``: as
    :func:`_prepare`'s.
    """
    n = params.shape[0] - PARAM_COUNT
    _prepare(state, counters, params, scratch, obs, rows, count, straight)
    cyclic = params[PARAM_CYCLIC] != 0.0
    low = high = 0
    for k in range(count):
        r = rows[k]
        counters[SKIP, r] = 0
        low = r if k == 0 or r < low else low
        high = r + 1 if r >= high else high
    if span and _DENSE * count >= high - low:
        _finish(state, params, scratch, n, low, high)
        if cyclic:
            _pivot_rows(state, counters, scratch, n, low, high)
        _store_observation(state, counters, scratch, obs, n, low, high, False)
        return
    for k in range(count):
        r = rows[k]
        _finish(state, params, scratch, n, r, r + 1)
        if cyclic:
            _pivot_rows(state, counters, scratch, n, r, r + 1)
        _store_observation(state, counters, scratch, obs, n, r, r + 1, False)


@njit(**_JIT)
def _info_rows(
    state: np.ndarray,
    counters: np.ndarray,
    params: np.ndarray,
    flags: np.ndarray,
    values: np.ndarray,
    out_counts: np.ndarray,
    r0: int,
    r1: int,
) -> None:  # pragma: no cover - compiled
    """The info entries of :func:`step_batch`'s outputs of chains ``r0 .. r1-1``, from state."""
    n = params.shape[0] - PARAM_COUNT
    m = out_counts.shape[1]
    eps = params[PARAM_EPS]
    for r in range(r0, r1):
        error = state[7 * n + ERROR, r]
        flags[2, r] = error < eps
        values[m + r] = error
        values[2 * m + 2 * r] = state[7 * n + END, r]
        values[2 * m + 2 * r + 1] = state[7 * n + END + 1, r]
        out_counts[0, r] = counters[CYCLES, r]
        out_counts[1, r] = counters[UPDATES, r]
        out_counts[2, r] = counters[NEXT, r]


# --- entry points ------------------------------------------------------------------------------

# Autoreset modes of step_batch (gymnasium.vector.AutoresetMode).
DISABLED, NEXT_STEP, SAME_STEP = range(3)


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
    _start(state, counters, params, scratch, obs, rows, rows.shape[0], False, False)


@njit(**_JIT)
def draw_rows(
    state: np.ndarray,
    counters: np.ndarray,
    params: np.ndarray,
    scratch: np.ndarray,
    obs: np.ndarray,
    rngs: np.ndarray,
    rows: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Draw the targets and ``q`` of chains ``rows`` from their generators, then start them.

    ``rngs`` (:mod:`chain_env._state`) must hold a generator for every row of ``rows``.
    """
    _draw(state, params, rngs, rows, rows.shape[0])
    straight = params[PARAM_RANDOM_START] == 0.0  # then _draw has set q = +0.0
    _start(state, counters, params, scratch, obs, rows, rows.shape[0], False, straight)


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
    straight = params[PARAM_RANDOM_START] == 0.0  # the draws set q = +0.0
    if autoreset == NEXT_STEP and draw:
        # The chains that ended at the last step start again here, through this step's own
        # stages: drawn and prepared now, then not moved but observed (flag RESTARTED).
        count = 0
        for r in range(m):
            if counters[SKIP, r] == SKIPPED and rngs[RNG_NEXT_DOUBLE, r] != 0:
                restart[count] = r
                count += 1
                counters[SKIP, r] = RESTARTED
        if count:
            _draw(state, params, rngs, restart, count)
            if params[PARAM_CYCLIC] != 0.0:  # the cyclic stages update a chain: prepare it
                _prepare(state, counters, params, scratch, obs, restart, count, straight)
            else:  # the joints stages compute all of it from q
                _restart_counters(counters, params, restart, count)
    _advance(state, counters, params, scratch, obs, m)
    n = params.shape[0] - PARAM_COUNT
    eps = params[PARAM_EPS]
    total = params[PARAM_TOTAL]
    scale = params[PARAM_LOG_SCALE]
    code = np.int64(params[PARAM_REWARD])
    ended = 0
    left = 0
    for r in range(m):
        skip = counters[SKIP, r]
        live = skip == 0
        if skip == RESTARTED:
            counters[SKIP, r] = 0
        elif skip == SKIPPED:  # NEXT_STEP: a chain this call could not draw for
            rows_out[1, left] = r
            left += 1
        cycles = counters[CYCLES, r]
        error = state[7 * n + ERROR, r]
        done = error < eps
        terminated = live and done
        truncated = live and ((not done and cycles >= max_cycles) or cycles >= time_limit)
        flags[0, r] = terminated
        flags[1, r] = truncated
        for k in range(3, flags.shape[0]):
            flags[k, r] = True
        values[r] = step_reward(error, eps, total, scale, code) if live else 0.0
        _info_rows(state, counters, params, flags, values, out_counts, r, r + 1)
        if terminated or truncated:
            rows_out[0, ended] = r
            ended += 1
            if autoreset == NEXT_STEP:
                counters[SKIP, r] = SKIPPED
    if autoreset == SAME_STEP and ended:
        size = obs.shape[1]
        for k in range(ended):
            r = rows_out[0, k]
            for j in range(size):
                final_obs[k, j] = obs[r, j]
        # SyncVectorEnv's final_info layout: zeros where a sub-env did not end (selects over
        # every chain, vectorised, rather than scattered writes).
        for r in range(m):
            final_values[r] = values[m + r] if flags[0, r] or flags[1, r] else 0.0
        for r in range(2 * m):
            final_values[m + r] = values[2 * m + r] if flags[0, r // 2] or flags[1, r // 2] else 0.0
        for i in range(3):
            for r in range(m):
                final_counts[i, r] = out_counts[i, r] if flags[0, r] or flags[1, r] else 0
        for r in range(m):
            final_flags[0, r] = flags[2, r] and (flags[0, r] or flags[1, r])
        for i in range(1, final_flags.shape[0]):
            for r in range(m):
                final_flags[i, r] = flags[0, r] or flags[1, r]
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
            _draw(state, params, rngs, restart, count)
            _start(state, counters, params, scratch, obs, restart, count, True, straight)
            # The reset's info entries; over the span if dense (the others' are recomputed
            # from their unchanged state, as they are).
            low = restart[0]
            high = restart[count - 1] + 1  # rows_out[0] is in increasing order
            if _DENSE * count >= high - low:
                _info_rows(state, counters, params, flags, values, out_counts, low, high)
            else:
                for k in range(count):
                    r = restart[k]
                    _info_rows(state, counters, params, flags, values, out_counts, r, r + 1)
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
