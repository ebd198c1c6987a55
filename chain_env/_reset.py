"""Episode starts of the compiled step (numba): draws, the cached rows, the first observation.

:mod:`chain_env._step` steps the chains; this module starts their episodes, for the vector
env's resets (automatic or not) and the single env's: :func:`reset_rows` starts chains from
the ``q`` and targets in the state, :func:`draw_rows` draws those first, and
:func:`_restart_flagged` restarts the chains that ended for :func:`chain_env._step.step_batch`'s
``NEXT_STEP`` autoreset. A start ends with the observation stages that a step ends with
(:mod:`chain_env._observe`). The state's layout is :mod:`chain_env._state`'s, the
observation's :mod:`chain_env.observation`'s.

* Draws: each chain draws from its own ``np.random.Generator``, through the C ``next_double``
  of its bit generator (:func:`chain_env._libm.next_double`; the addresses are the ``rngs``
  rows of :mod:`chain_env._state`), the values and the order of
  :func:`chain_env.task.sample_targets` and :func:`~chain_env.task.sample_angles`
  (``Generator.uniform`` is ``low + (high - low) * next_double()``; the target's ``cos`` and
  ``sin`` are the C library's, as NumPy's are), so the generators end where the single env's
  do (``tests/chain_env/test_autoreset.py`` checks both).
* A start rebuilds a chain's cached rows from ``q`` stage by stage over the chains that start
  (one state row at a time, not chain by chain down the columns: fewer cache conflicts; the
  links of cyclic mode, laid out chain by chain (:mod:`chain_env._state`), chain by chain), the
  straight start's as the constants they are (a row of consecutive chains, as those that
  started together end together, by vectorised stores; chains scattered over the batch, as
  staggered episodes end, column by column: walking each row's few runs cost about three
  times the stores themselves), then its error and observation; over
  the span of the chains when they are dense in it, since those stages give every other chain
  what it already has. Joints mode rebuilds only what its stages read (the ``cos``/``sin``
  rows and the end point): they recompute everything else from ``q``.
* ``NEXT_STEP``: a chain that ended is flagged; the next step draws and prepares it
  (:func:`_restart_flagged`) before moving the others, and its own stages observe it,
  unmoved. ``SAME_STEP``: the chains that ended have their final observation and info copied
  out (:func:`chain_env._outputs.final_outputs`), then start (:func:`_draw`, :func:`_start`),
  in the same call.

Loops over a range of chains that does not start at a constant 0 index with unsigned integers,
as :mod:`chain_env._observe`'s (its docstring says why).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from chain_env._libm import JIT, TRIG_LIMIT, next_double, sincos
from chain_env._observe import finish, pivot_rows, store_observation
from chain_env._state import (
    CYCLES,
    LOW,
    NEXT,
    PARAM_COUNT,
    PARAM_CYCLIC,
    PARAM_ICCD,
    PARAM_R2_LOW,
    PARAM_R2_SPAN,
    PARAM_RANDOM_START,
    PARAM_RANDOM_TARGET,
    PARAM_TARGET_X,
    PARAM_TARGET_Y,
    PASS_END,
    RESTARTED,
    RNG_NEXT_DOUBLE,
    RNG_STATE,
    SCRATCH_NEW,
    SKIP,
    SKIPPED,
    TARGET,
    UPDATES,
)
from chain_env.observation import COS_BLOCK, SIN_BLOCK, TASK_BLOCK, TASK_ROWS

__all__ = ["draw_rows", "reset_rows"]

# A start's last stages run over the span of its chains when they fill at least 1 / DENSE of
# it: one vectorised pass costs about as much per chain as a quarter of a chain-by-chain pass.
DENSE = 4


# --- episode starts ---------------------------------------------------------------------------


@njit(**JIT)
def _runs(rows: np.ndarray, count: int) -> tuple[np.ndarray, int]:  # pragma: no cover - compiled
    """The runs of consecutive columns in ``rows[:count]`` (increasing): starts and lengths.

    Sub-envs that started together end together, so a start's chains are mostly long runs
    (the few that terminated early break them): :func:`_fill` fills each run of a row by
    vectorised stores instead of one indexed store per chain. Returns ``(runs, number)``,
    ``runs[0]`` the first columns, ``runs[1]`` the lengths.
    """
    runs = np.empty((2, max(count, 1)), dtype=np.int64)
    number = 0
    for k in range(count):
        r = rows[k]
        if number and r == runs[0, number - 1] + runs[1, number - 1]:
            runs[1, number - 1] += 1
        else:
            runs[0, number] = r
            runs[1, number] = 1
            number += 1
    return runs, number


@njit(**JIT)
def _fill(
    array: np.ndarray, row: int, value: float, runs: np.ndarray, number: int
) -> None:  # pragma: no cover - compiled
    """``array[row, c] = value`` for the columns ``c`` of the runs ``runs[:, :number]``."""
    for j in range(number):
        start = runs[0, j]
        length = runs[1, j]
        if length == 1:
            array[row, start] = value
        else:
            for r in range(np.uint64(start), np.uint64(start + length)):  # module docstring
                array[row, r] = value


@njit(**JIT)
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
    if params[PARAM_RANDOM_START] == 0.0:
        runs, number = _runs(rows, count)
        if DENSE * number > count:  # scattered chains: column by column (module docstring)
            for k in range(count):
                r = rows[k]
                for i in range(n):
                    state[i, r] = 0.0
            return
        for i in range(n):
            _fill(state, i, 0.0, runs, number)
        return
    for i in range(n):
        for k in range(count):
            r = rows[k]
            u = next_double(rngs[RNG_NEXT_DOUBLE, r], rngs[RNG_STATE, r])
            state[i, r] = low + span * u


@njit(**JIT)
def _restart_counters(
    counters: np.ndarray, params: np.ndarray, rows: np.ndarray, count: int
) -> None:  # pragma: no cover - compiled
    """The counters and schedule of chains ``rows[:count]`` at a start (joint ``n - 1``, pass 1)."""
    n = params.shape[0] - PARAM_COUNT
    last = n - 1 if params[PARAM_ICCD] != 0.0 else 0
    runs, number = _runs(rows, count)
    if DENSE * number > count:  # scattered chains: column by column (module docstring)
        for k in range(count):
            r = rows[k]
            counters[CYCLES, r] = 0
            counters[UPDATES, r] = 0
            counters[NEXT, r] = n - 1
            counters[PASS_END, r] = last
            counters[LOW, r] = n
        return
    zero = np.int64(0)  # np.int64, not literals: chain_env._libm.JIT says why
    _fill(counters, np.int64(CYCLES), zero, runs, number)
    _fill(counters, np.int64(UPDATES), zero, runs, number)
    _fill(counters, np.int64(NEXT), n - 1, runs, number)
    _fill(counters, np.int64(PASS_END), np.int64(last), runs, number)
    _fill(counters, np.int64(LOW), n, runs, number)


@njit(**JIT)
def _end_points_of(
    state: np.ndarray, params: np.ndarray, rows: np.ndarray, count: int
) -> None:  # pragma: no cover - compiled
    """The end points of chains ``rows[:count]``, as :func:`chain_env._moves._end_points` sums.

    Joints mode: its start needs no more, since its stages recompute everything from ``q``;
    it leaves the cyclic rows (directions and joint positions) alone, as a joints step does.
    """
    n = params.shape[0] - PARAM_COUNT
    C = 3 * n
    S = 4 * n
    X = 7 * n
    Y = 7 * n + 1
    length = params[PARAM_COUNT]
    for k in range(count):
        r = rows[k]
        c = state[n, r]
        s = state[2 * n, r]
        state[C, r] = c
        state[S, r] = s
        state[X, r] = 0.0 + length * c
        state[Y, r] = 0.0 + length * s
    for i in range(1, n):
        length = params[PARAM_COUNT + i]
        for k in range(count):
            r = rows[k]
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

    The cached rows up to the end point (:func:`chain_env._moves._rebuild`'s products and
    sums, stage by stage; in joints mode only the ``cos``/``sin`` rows and the end point,
    :func:`_end_points_of`), the joints' observation entries, the counters and the schedule
    (joint ``n - 1``, pass 1). The error and the task rows are the observation stages'
    (:mod:`chain_env._observe`). Uses the scratch rows of the cyclic move's new angles.
    ``straight``: every ``q`` is ``+0.0`` (:func:`_prepare_straight`, the same values).
    """
    n = params.shape[0] - PARAM_COUNT
    if straight:
        _prepare_straight(state, counters, params, obs, rows, count)
        return
    cyclic = params[PARAM_CYCLIC] != 0.0
    links = state[n : 7 * n].reshape(state.shape[1], 6 * n)  # chain_env._state: the links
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
            if cyclic:
                links[r, 6 * i] = c
                links[r, 6 * i + 1] = s
            else:
                state[n + i, r] = c
                state[2 * n + i, r] = s
            obs[r, COS_BLOCK * n + i] = c
            obs[r, SIN_BLOCK * n + i] = s
    if not cyclic:
        _end_points_of(state, params, rows, count)
        _restart_counters(counters, params, rows, count)
        return
    for k in range(count):  # chain by chain: a chain's links are one stretch of memory
        r = rows[k]
        x = 0.0
        y = 0.0
        links[r, 4] = x
        links[r, 5] = y
        for i in range(n):
            c = links[r, 6 * i]
            s = links[r, 6 * i + 1]
            if i > 0:
                pc = links[r, 6 * i - 4]
                ps = links[r, 6 * i - 3]
                c, s = pc * c - ps * s, ps * c + pc * s
            links[r, 6 * i + 2] = c
            links[r, 6 * i + 3] = s
            x = x + params[PARAM_COUNT + i] * c
            y = y + params[PARAM_COUNT + i] * s
            if i + 1 < n:  # joint i + 1; the last is the end point, in the state's own rows
                links[r, 6 * i + 10] = x
                links[r, 6 * i + 11] = y
        state[7 * n, r] = x
        state[7 * n + 1, r] = y
    _restart_counters(counters, params, rows, count)
    _one_hot_start(params, obs, rows, count)


@njit(**JIT)
def _one_hot_start(
    params: np.ndarray, obs: np.ndarray, rows: np.ndarray, count: int
) -> None:  # pragma: no cover - compiled
    """Cyclic mode: the next-joint entries of the observation at a start (joint ``n - 1``)."""
    if params[PARAM_CYCLIC] == 0.0:
        return
    n = params.shape[0] - PARAM_COUNT
    hot = TASK_BLOCK * n + TASK_ROWS
    for k in range(count):
        r = rows[k]
        for i in range(n - 1):
            obs[r, hot + i] = 0.0
        obs[r, hot + n - 1] = 1.0


@njit(**JIT)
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
    ``(x_i + l_i * 1, y_i + l_i * 0) = (x_i + l_i, +0)``; the same for every chain. Cyclic
    mode's links chain by chain; joints mode's rows of consecutive chains (:func:`_runs`) by
    vectorised stores.
    """
    n = params.shape[0] - PARAM_COUNT
    cyclic = params[PARAM_CYCLIC] != 0.0
    if cyclic:  # the links, chain by chain (each chain's are one stretch of memory)
        links = state[n : 7 * n].reshape(state.shape[1], 6 * n)  # chain_env._state
        for k in range(count):
            r = rows[k]
            p = 0.0
            for i in range(n):
                links[r, 6 * i] = 1.0
                links[r, 6 * i + 1] = 0.0
                links[r, 6 * i + 2] = 1.0
                links[r, 6 * i + 3] = 0.0
                links[r, 6 * i + 4] = p
                links[r, 6 * i + 5] = 0.0
                p = p + params[PARAM_COUNT + i] * 1.0
            state[7 * n, r] = p  # the end point
            state[7 * n + 1, r] = 0.0
    else:  # joints mode's rows, of consecutive chains by vectorised stores (_runs)
        runs, number = _runs(rows, count)
        scattered = DENSE * number > count
        if scattered:  # the first chain's column row by row, then copied column by column
            number = 1
            runs[1, 0] = 1
        x = 0.0
        for i in range(n):
            x = x + params[PARAM_COUNT + i] * 1.0
            _fill(state, n + i, 1.0, runs, number)
            _fill(state, 2 * n + i, 0.0, runs, number)
        # _end_points_of's values: the last link's direction, the end point
        _fill(state, 3 * n, 1.0, runs, number)
        _fill(state, 4 * n, 0.0, runs, number)
        _fill(state, 7 * n, x, runs, number)
        _fill(state, 7 * n + 1, 0.0, runs, number)
        if scattered:  # (a scattered start touches a cache line per row and chain anyway)
            first = rows[0]
            for k in range(1, count):
                r = rows[k]
                for i in range(n, 3 * n + 1):
                    state[i, r] = state[i, first]
                state[4 * n, r] = state[4 * n, first]
                state[7 * n, r] = state[7 * n, first]
                state[7 * n + 1, r] = state[7 * n + 1, first]
    for k in range(count):  # the observation is row-major: chain by chain
        r = rows[k]
        for i in range(n):
            obs[r, COS_BLOCK * n + i] = 1.0
        for i in range(n):
            obs[r, SIN_BLOCK * n + i] = 0.0
    _restart_counters(counters, params, rows, count)
    _one_hot_start(params, obs, rows, count)


@njit(**JIT)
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
    low = high = np.int64(0)  # not a literal 0: chain_env._libm.JIT says why
    for k in range(count):
        r = rows[k]
        counters[SKIP, r] = 0
        low = r if k == 0 or r < low else low
        high = r + 1 if r >= high else high
    if span and DENSE * count >= high - low:
        finish(state, params, scratch, n, low, high)
        if cyclic:
            pivot_rows(state, counters, scratch, n, low, high)
        store_observation(state, counters, scratch, obs, n, low, high, np.bool_(False))
        return
    for k in range(count):
        r = rows[k]
        finish(state, params, scratch, n, r, r + 1)
        if cyclic:
            pivot_rows(state, counters, scratch, n, r, r + 1)
        store_observation(state, counters, scratch, obs, n, r, r + 1, np.bool_(False))


# --- the NEXT_STEP autoreset of chain_env._step.step_batch ----------------------------------


@njit(**JIT)
def _restart_flagged(
    state: np.ndarray,
    counters: np.ndarray,
    params: np.ndarray,
    scratch: np.ndarray,
    obs: np.ndarray,
    rngs: np.ndarray,
    restart: np.ndarray,
    m: int,
) -> None:  # pragma: no cover - compiled
    """``NEXT_STEP``: draw and prepare the chains flagged ``SKIPPED`` that have a generator.

    They ended at the last step and start again through this step's own stages: drawn and
    prepared now, flagged ``RESTARTED``, then not moved but observed. ``restart`` is scratch
    (the rows drawn); the chains without a generator stay ``SKIPPED``, for the caller.
    """
    count = 0
    for r in range(m):
        if counters[SKIP, r] == SKIPPED and rngs[RNG_NEXT_DOUBLE, r] != 0:
            restart[count] = r
            count += 1
            counters[SKIP, r] = RESTARTED
    if count == 0:
        return
    count = np.int64(count)  # not a literal 0: chain_env._libm.JIT says why
    _draw(state, params, rngs, restart, count)
    if params[PARAM_CYCLIC] != 0.0:  # the cyclic stages update a chain: prepare it
        straight = params[PARAM_RANDOM_START] == 0.0  # then _draw has set q = +0.0
        _prepare(state, counters, params, scratch, obs, restart, count, straight)
    else:  # the joints stages compute all of it from q
        _restart_counters(counters, params, restart, count)


# --- entry points -----------------------------------------------------------------------------


@njit(**JIT)
def reset_rows(
    state: np.ndarray,
    counters: np.ndarray,
    params: np.ndarray,
    scratch: np.ndarray,
    obs: np.ndarray,
    rows: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Start the episodes of chains ``rows`` from the ``q`` and target already in ``state``.

    Rebuilds the cached rows (those its mode reads), the error and the whole observation
    row; resets the counters and the schedule (joint ``n - 1``, pass 1) and clears the skip
    flag.
    """
    no = np.bool_(False)  # not a literal: chain_env._libm.JIT says why
    _start(state, counters, params, scratch, obs, rows, rows.shape[0], no, no)


@njit(**JIT)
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
    no = np.bool_(False)  # not a literal: chain_env._libm.JIT says why
    _start(state, counters, params, scratch, obs, rows, rows.shape[0], no, straight)
