"""The compiled step of the single and the vector environment (numba): its entry points.

Four entry points over the ``m`` chains of the state laid out in :mod:`chain_env._state`:
:func:`step_batch` (the vector env: a step, its outputs and its autoresets), :func:`step_single`
(the single env, ``m = 1``), and, from :mod:`chain_env._reset` (the episode starts: draws, the
cached rows, the first observation), :func:`reset_rows` (start episodes from given ``q`` and
targets) and :func:`draw_rows` (draw them first). The stages are their modules': the moves
(:mod:`chain_env._moves`, its docstring gives the arithmetic and its accuracy), the
observation (:mod:`chain_env._observe`, the rows of :mod:`chain_env.observation`) and the
outputs (:mod:`chain_env._outputs`; the reward is :func:`chain_env.reward.step_reward`, the
definition every env shares, its ``log1p`` :mod:`chain_env._libm`'s so that the rewards' loop
vectorises). A chain's results depend only on its own state and action, through the same
float64 operations in the same order whatever ``m`` is, hence the vector env equals ``m``
single envs bit for bit by construction; ``tests/chain_env/test_vector.py`` checks it.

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

from chain_env._libm import JIT
from chain_env._moves import advance, load_actions
from chain_env._outputs import final_outputs, flags_and_info, info_rows, rewards
from chain_env._reset import (
    DENSE,
    _draw,
    _restart_flagged,
    _start,
    draw_rows,
    reset_rows,
)
from chain_env._state import (
    ERROR,
    NEXT,
    PARAM_COUNT,
    PARAM_EPS,
    PARAM_LOG_SCALE,
    PARAM_RANDOM_START,
    PARAM_REWARD,
    PARAM_TOTAL,
    RNG_NEXT_DOUBLE,
    SCRATCH_ACTIONS,
    SKIP,
    SKIPPED,
    UPDATES,
)
from chain_env._switch import KernelSet
from chain_env.reward import step_reward

__all__ = [
    "DISABLED",
    "KERNELS",
    "NEXT_STEP",
    "SAME_STEP",
    "draw_rows",
    "reset_rows",
    "step_batch",
    "step_single",
]

# Autoreset modes of step_batch (gymnasium.vector.AutoresetMode).
DISABLED, NEXT_STEP, SAME_STEP = range(3)

# numba keys the cached machine code of the entry points defined here by this file's text
# alone, not by the stages they call (chain_env._moves, _observe, _outputs, _reset): a change
# of a stage or of the state's layout must change this line too, or a warm cache goes on
# running the old stages (with a new reset_rows, which _reset.py's text keys: a mixed layout).
STAGES_REVISION = 3  # 3: cyclic mode's cos/sin q and link rows chain by chain (chain_env._state)


@njit(**JIT)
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
    bad = load_actions(actions, scratch)
    if bad >= 0:
        return bad, 0, 0
    m = actions.shape[0]
    restart = rows_out[2]
    if autoreset == NEXT_STEP and draw:  # those that ended at the last step start now
        _restart_flagged(state, counters, params, scratch, obs, rngs, restart, m)
    advance(state, counters, params, scratch, obs, m)
    rewards(state, counters, params, values, m)
    pending = flags_and_info(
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
        final_outputs(
            obs,
            flags,
            values,
            out_counts,
            rows_out[0],
            np.int64(ended),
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
            count = np.int64(count)
            _draw(state, params, rngs, restart, count)
            _start(state, counters, params, scratch, obs, restart, count, np.bool_(True), straight)
            errors = values[m : 2 * m]
            ends = values[2 * m : 4 * m].reshape(m, 2)
            # The reset's info entries; over the span if dense (the others' are recomputed
            # from their unchanged state, as they are).
            low = restart[0]
            high = restart[count - 1] + 1  # rows_out[0] is in increasing order
            if DENSE * count >= high - low:
                info_rows(state, counters, params, flags, errors, ends, out_counts, low, high)
            else:
                for k in range(count):
                    r = restart[k]
                    info_rows(state, counters, params, flags, errors, ends, out_counts, r, r + 1)
    return -1, ended, left


@njit(**JIT)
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
    advance(state, counters, params, scratch, obs, np.int64(1))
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


KERNELS = KernelSet(step_batch, step_single, reset_rows, draw_rows)
"""The entry points as Python calls them (``_step.KERNELS.step_single(...)``): compiled, or
interpreted while numba's cache lacks them (:mod:`chain_env._switch`)."""
