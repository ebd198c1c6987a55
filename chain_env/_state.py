"""The layout of the compiled step's state: which row of which array holds what.

One set of kernels (:mod:`chain_env._step`) advances ``m`` chains at once: the single env
runs them with ``m = 1``, the vector env with ``m = num_envs``. Their state is a structure of
arrays, one column per chain, so that the kernels' stages are loops over the chains that LLVM
vectorises. Four arrays:

``state`` (float64, ``(float_rows(n), m)`` = ``(7n + 5, m)``)

    ==================  ==================================================================
    rows                content
    ==================  ==================================================================
    ``[0, n)``          joint angles ``q_i`` [rad], unwrapped
    ``[n, 2n)``         ``cos q_i`` (recomputed from ``q_i`` whenever it changes)
    ``[2n, 3n)``        ``sin q_i``
    ``[3n, 4n)``        ``cos theta_i``, ``theta_i = q_0 + ... + q_i`` (cyclic mode)
    ``[4n, 5n)``        ``sin theta_i`` (cyclic mode)
    ``[5n, 7n)``        joint ``i``'s position ``p_i`` at rows ``5n + 2i``, ``5n + 2i + 1``
                        (cyclic mode; valid up to the lowest joint moved since a rebuild)
    ``7n + END``        end point ``p_n`` (x, y)
    ``7n + TARGET``     target ``t`` (x, y)
    ``7n + ERROR``      error ``|p_n - t|``
    ==================  ==================================================================

``counters`` (int64, ``(COUNTER_ROWS, m)``)
    ``CYCLES`` (steps since the reset), ``UPDATES`` (joint updates), ``NEXT`` (the joint the
    next cyclic step moves), ``PASS_END`` (the last joint of the current pass), ``LOW`` (the
    lowest joint moved since the positions were rebuilt) and ``SKIP`` (set by the vector env
    for a sub-env that it resets after the step).

``params`` (float64, ``(PARAM_COUNT + n,)``, :func:`new_params`)
    The constants of a configuration: max step, ``1 / L``, ``1 / (10 eps)``, ``eps``, the mode
    and schedule flags, ``L``, the reward's normaliser and code, then the link lengths.

``scratch`` (float64, ``(scratch_rows(n), m)``)
    The stages' intermediate rows (the task rows of the observation, the cyclic move's new
    angle with its sin and cos, the actions transposed): a separate array, so that the
    vectorised loops need few run-time alias checks.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from chain_env.config import ChainConfig
from chain_env.reward import log_scale
from chain_env.task import FINE_SCALE

__all__ = [
    "COUNTER_ROWS",
    "CYCLES",
    "END",
    "ERROR",
    "LOW",
    "NEXT",
    "PASS_END",
    "SKIP",
    "TARGET",
    "UPDATES",
    "float_rows",
    "new_params",
    "new_state",
    "scratch_rows",
]

# Rows of ``counters``.
CYCLES, UPDATES, NEXT, PASS_END, LOW, SKIP = range(6)
COUNTER_ROWS = 6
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
) = range(9)
PARAM_COUNT = 9


def float_rows(n: int) -> int:
    """Number of rows of the float ``state`` of ``n``-link chains (``7n + 5``)."""
    return 7 * n + 5


def scratch_rows(n: int) -> int:
    """Number of rows of the kernels' float ``scratch`` for ``n``-link chains."""
    return SCRATCH_ACTIONS + n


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
    return np.concatenate((head, config.lengths))


def new_state(
    n: int, m: int
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """Zeroed ``(state, counters, scratch)`` for ``m`` chains of ``n`` links."""
    return (
        np.zeros((float_rows(n), m), dtype=np.float64),
        np.zeros((COUNTER_ROWS, m), dtype=np.int64),
        np.zeros((scratch_rows(n), m), dtype=np.float64),
    )
