"""The layout of the compiled step's state: which row of which array holds what.

One set of kernels (:mod:`chain_env._step` and the stages it calls, the episode starts
:mod:`chain_env._reset`'s among them) advances ``m`` chains at once: the single env runs them
with ``m = 1``, the vector env with ``m = num_envs``. Their state is a structure of arrays, one
column per chain, so that the kernels' stages are loops over the chains that LLVM vectorises.
The arrays:

``state`` (float64, ``(float_rows(n), m)`` = ``(7n + 5, m)``; the vector env pads the columns,
:func:`columns`)

    ==================  ==================================================================
    rows                content
    ==================  ==================================================================
    ``[0, n)``          joint angles ``q_i`` [rad], unwrapped
    ``[n, 2n)``         joints mode: ``cos q_i`` (recomputed from ``q_i`` whenever it
                        changes); cyclic mode: the links, chain by chain (below)
    ``[2n, 3n)``        joints mode: ``sin q_i``; cyclic mode: the links
    ``[3n, 7n)``        joints mode: rows ``3n`` and ``4n`` accumulate the directions, the
                        others are unused; cyclic mode: the links
    ``7n + END``        end point ``p_n`` (x, y)
    ``7n + TARGET``     target ``t`` (x, y)
    ``7n + ERROR``      error ``|p_n - t|``
    ==================  ==================================================================

In cyclic mode rows ``[n, 7n)`` hold the links chain by chain, not row by row: the kernels
view them as ``links = state[n:7n].reshape(c, 6n)``, and chain ``r``'s link ``i`` is
``links[r, 6i : 6i + 6]`` = ``cos q_i``, ``sin q_i``, ``cos theta_i``, ``sin theta_i``
(``theta_i = q_0 + ... + q_i``) and joint ``i``'s position ``p_i`` (x, y; valid up to the
lowest joint moved since a rebuild). A cyclic step reads and writes one joint's entries of each
chain, a pass end rewrites a chain's links from the lowest joint moved, a start writes them
all: with episodes out of step (each chain at its own joint, its own pass end, its own reset)
these touch a few cache lines of the chain, not one per row. Joints mode keeps every row row by
row: its stages are vectorised loops over the chains, one row at a time.

``counters`` (int64, ``(COUNTER_ROWS, m)``)
    ``CYCLES`` (steps since the reset), ``UPDATES`` (joint updates), ``NEXT`` (the joint the
    next cyclic step moves), ``PASS_END`` (the last joint of the current pass), ``LOW`` (the
    lowest joint moved since the positions were rebuilt) and ``SKIP`` (``SKIPPED``: the
    sub-env ended in ``NEXT_STEP`` mode, so the next step does not move it but resets it;
    ``RESTARTED``: that step has drawn and prepared its new episode, and its stages observe
    it without moving it).

``params`` (float64, ``(PARAM_COUNT + n,)``, :func:`new_params`)
    The constants of a configuration: max step, ``1 / L``, ``1 / (10 eps)``, ``eps``, the mode
    and schedule flags, ``L``, the reward's normaliser and code, what a reset draws (the random
    target flag and the bounds of its squared radius ``r_min^2`` and ``r_max^2 - r_min^2``, or
    the fixed target; the random start flag), then the link lengths.

``rngs`` (int64, ``(RNG_ROWS, m)``, the vector env only)
    Sub-env ``k``'s ``np.random.Generator`` as the compiled reset draws from it: the address
    of its bit generator's ``next_double`` function (``RNG_NEXT_DOUBLE``) and of its state
    (``RNG_STATE``), both from ``BitGenerator.ctypes``; 0 where a sub-env has none (its resets
    then run in Python).

``scratch`` (float64, ``(scratch_rows(n), m)``)
    The stages' intermediate rows (the task rows of the observation, the cyclic move's new
    angle with its sin and cos, the actions transposed): a separate array, so that the
    vectorised loops need few run-time alias checks.
"""

from __future__ import annotations

import ctypes

import numpy as np
import numpy.typing as npt

from chain_env.config import ChainConfig
from chain_env.kinematics import reach_limits
from chain_env.reward import log_scale
from chain_env.task import FINE_SCALE, observation_size

__all__ = [
    "COUNTER_ROWS",
    "CYCLES",
    "END",
    "ERROR",
    "LOW",
    "NEXT",
    "PASS_END",
    "RESTARTED",
    "RNG_NEXT_DOUBLE",
    "RNG_ROWS",
    "RNG_STATE",
    "SKIP",
    "SKIPPED",
    "TARGET",
    "UPDATES",
    "columns",
    "float_rows",
    "generator_addresses",
    "new_params",
    "new_state",
    "scratch_rows",
    "vector_bytes",
]

# Rows of ``counters``.
CYCLES, UPDATES, NEXT, PASS_END, LOW, SKIP = range(6)
COUNTER_ROWS = 6
# Values of ``counters[SKIP]``: stepped; ended (not stepped, until reset); restarted by this
# step (drawn and prepared before it, not moved, observed by it).
SKIPPED, RESTARTED = 1, 2
# Rows of ``rngs``.
RNG_NEXT_DOUBLE, RNG_STATE = range(2)
RNG_ROWS = 2
# Rows 7n + offset of ``state``.
END, TARGET, ERROR = 0, 2, 4
# Rows of ``scratch``: the 10 task rows of the observation, the cyclic move's new angle and its
# sin and cos, then the n actions (transposed).
SCRATCH_TASK, SCRATCH_NEW, SCRATCH_ACTIONS = 0, 10, 13
# Entries of ``params`` before the link lengths.
(
    PARAM_MAX_STEP,
    PARAM_INV_TOTAL,
    PARAM_INV_FINE,
    PARAM_EPS,
    PARAM_CYCLIC,
    PARAM_ICCD,
    PARAM_TOTAL,
    PARAM_LOG_SCALE,
    PARAM_REWARD,
    PARAM_RANDOM_TARGET,
    PARAM_R2_LOW,
    PARAM_R2_SPAN,
    PARAM_TARGET_X,
    PARAM_TARGET_Y,
    PARAM_RANDOM_START,
) = range(15)
PARAM_COUNT = 15


def float_rows(n: int) -> int:
    """Number of rows of the float ``state`` of ``n``-link chains (``7n + 5``)."""
    return 7 * n + 5


def scratch_rows(n: int) -> int:
    """Number of rows of the kernels' float ``scratch`` for ``n``-link chains."""
    return SCRATCH_ACTIONS + n


def columns(m: int) -> int:
    """Columns of the state arrays of ``m`` chains: ``m`` padded by at most 15 unused columns.

    A chain's column crosses every row of ``state``; with rows of a multiple of 4 KiB (``m`` a
    power of two, 1024 say) all its entries fall into one L1 cache set, which the stages that
    walk the chains one by one thrash. Padded to ``8 (2j + 1)`` columns, consecutive rows start
    an odd number of cache lines apart and spread over the sets. The kernels loop over the
    ``m`` chains of their ``actions`` and never touch the padding.
    """
    padded = -(-m // 8) * 8
    return padded if (padded // 8) % 2 else padded + 8


# What a vector env holds per sub-env besides its arrays (its generator, the per-env info and
# counters; measured with tracemalloc).
_SUB_ENV_BYTES = 2560


def vector_bytes(n: int, m: int, cyclic: bool) -> int:
    """About how many bytes a vector env of ``m`` chains of ``n`` links holds at its peak.

    Per sub-env: the float64 ``state`` and ``scratch`` columns, about six float32 observation
    rows (the observations, the final ones, the observation space's bounds, a step's returned
    copy), four float32 action rows (the action space's bounds, a step's actions) and
    :data:`_SUB_ENV_BYTES`; within 20 % of ``tracemalloc``'s peak from 1 to 2,000 links.
    Computed from the sizes alone, before anything is allocated.
    """
    rows = float_rows(n) + scratch_rows(n)
    return m * (8 * rows + 4 * (6 * observation_size(n, cyclic) + 4 * n) + _SUB_ENV_BYTES)


def new_params(config: ChainConfig) -> npt.NDArray[np.float64]:
    """The constant vector ``params`` of the kernels for ``config``.

    Returns:
        Shape ``(PARAM_COUNT + n,)``.
    """
    total = config.total_length
    eps = config.error_limit
    head = np.zeros(PARAM_COUNT, dtype=np.float64)
    head[PARAM_MAX_STEP] = config.max_step
    head[PARAM_INV_TOTAL] = 1.0 / total
    head[PARAM_INV_FINE] = 1.0 / (FINE_SCALE * eps)
    head[PARAM_EPS] = eps
    head[PARAM_CYCLIC] = config.cyclic
    head[PARAM_ICCD] = config.schedule == "iccd"
    head[PARAM_TOTAL] = total
    head[PARAM_LOG_SCALE] = log_scale(total, eps)
    head[PARAM_REWARD] = config.reward_code
    # What task.sample_targets draws: rng.uniform(low, high) is low + (high - low) * u in numpy,
    # with the same float64 operations on the same values as here.
    r_min, r_max = reach_limits(config.lengths)
    fixed = config.fixed_target
    head[PARAM_RANDOM_TARGET] = fixed is None
    head[PARAM_R2_LOW] = r_min * r_min
    head[PARAM_R2_SPAN] = r_max * r_max - r_min * r_min
    if fixed is not None:
        head[PARAM_TARGET_X], head[PARAM_TARGET_Y] = fixed
    head[PARAM_RANDOM_START] = config.random_start
    return np.concatenate((head, config.lengths))


def new_state(
    n: int, m: int
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """Zeroed ``(state, counters, scratch)`` with ``m`` columns, for chains of ``n`` links.

    The vector env asks for :func:`columns` of its count, the single env for 1.
    """
    return (
        np.zeros((float_rows(n), m), dtype=np.float64),
        np.zeros((COUNTER_ROWS, m), dtype=np.int64),
        np.zeros((scratch_rows(n), m), dtype=np.float64),
    )


def generator_addresses(rng: np.random.Generator) -> tuple[int, int]:
    """``(next_double, state)`` addresses of ``rng``'s bit generator, or ``(0, 0)`` if unknown.

    ``np.random.Generator`` draws every float through its bit generator's C ``next_double``;
    ``BitGenerator.ctypes`` exposes it and the state it takes (every NumPy bit generator has
    them). The addresses stay valid while ``rng`` lives: its state changes in place.
    """
    try:
        handles = rng.bit_generator.ctypes
        function = ctypes.cast(handles.next_double, ctypes.c_void_p).value
        state = int(handles.state_address)
    except (AttributeError, TypeError, ctypes.ArgumentError):
        return 0, 0
    if not function or not state or max(function, state) >= 2**63:  # int64 rows
        return 0, 0
    return int(function), state
