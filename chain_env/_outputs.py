"""The outputs of the compiled step (numba): rewards, flags, info entries, the final ones.

Loops of their own over the ``m`` chains of the state (:mod:`chain_env._state`), which
vectorise: :func:`rewards` (:func:`chain_env.reward.step_reward`, the definition every env
shares), :func:`flags_and_info` and :func:`info_rows` (terminated, truncated and the info
entries), and, for the ``SAME_STEP`` autoreset, :func:`final_outputs` (the last observation and
info of the chains that ended, before they start again). :func:`chain_env._step.step_batch`
calls them.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from chain_env._libm import JIT
from chain_env._state import (
    CYCLES,
    END,
    ERROR,
    NEXT,
    PARAM_COUNT,
    PARAM_EPS,
    PARAM_LOG_SCALE,
    PARAM_REWARD,
    PARAM_TOTAL,
    RESTARTED,
    SKIP,
    SKIPPED,
    UPDATES,
)
from chain_env.reward import LOG, step_reward

__all__ = ["final_outputs", "flags_and_info", "info_rows", "rewards"]


@njit(**JIT)
def info_rows(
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
    for r in range(np.uint64(r0), np.uint64(r1)):  # unsigned: see chain_env._observe
        error = state[E, r]
        flags[2, r] = error < eps
        errors[r] = error
        ends[r, 0] = state[P, r]
        ends[r, 1] = state[P + 1, r]
        out_counts[0, r] = counters[CYCLES, r]
        out_counts[1, r] = counters[UPDATES, r]
        out_counts[2, r] = counters[NEXT, r]


@njit(**JIT)
def rewards(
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


@njit(**JIT)
def flags_and_info(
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
    info_rows(state, counters, params, flags, errors, ends, out_counts, np.int64(0), m)
    for k in range(3, flags.shape[0]):
        for r in range(m):
            flags[k, r] = True
    return pending


@njit(**JIT)
def final_outputs(
    obs: np.ndarray,
    flags: np.ndarray,
    values: np.ndarray,
    out_counts: np.ndarray,
    ended_rows: np.ndarray,
    ended: int,
    final_obs: np.ndarray,
    final_values: np.ndarray,
    final_counts: np.ndarray,
    final_flags: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """``SAME_STEP``: the last observation and info of the chains ``ended_rows[:ended]``.

    Before they start again: their observation rows into ``final_obs[:ended]``, in that order,
    and :func:`chain_env._step.step_batch`'s info outputs into the final ones in
    ``SyncVectorEnv``'s layout, zeros where a sub-env did not end: cleared (LLVM makes memsets
    of these loops), then the entries of the chains that ended (scattered stores: a few per
    step, unless a batch that started together ends together).
    """
    m = flags.shape[1]
    size = obs.shape[1]
    for k in range(ended):
        r = ended_rows[k]
        for j in range(size):
            final_obs[k, j] = obs[r, j]
    for j in range(final_values.shape[0]):
        final_values[j] = 0.0
    for i in range(final_counts.shape[0]):
        for j in range(m):
            final_counts[i, j] = 0
    for i in range(final_flags.shape[0]):
        for j in range(m):
            final_flags[i, j] = False
    for k in range(ended):
        r = ended_rows[k]
        final_values[r] = values[m + r]
        final_values[m + 2 * r] = values[2 * m + 2 * r]
        final_values[m + 2 * r + 1] = values[2 * m + 2 * r + 1]
        for i in range(final_counts.shape[0]):
            final_counts[i, r] = out_counts[i, r]
        final_flags[0, r] = flags[2, r]
        for i in range(1, final_flags.shape[0]):
            final_flags[i, r] = True
