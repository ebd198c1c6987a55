"""The step reward, defined once and compiled: every environment and the batched API call it.

With ``e = |p_n - t|`` the error after the step, ``eps`` the error limit and ``L`` the total
length:

* ``"log"`` (default): ``1`` if ``e < eps``, else ``-log(1 + e / eps) / log(1 + 2 L / eps)``,
  in ``[-1, 0)``. Dense and scale-free: every halving of the error pays about the same, so the
  last hundredths before the limit still carry signal, where ``-e / L`` would be flat; the
  success bonus and the negative step reward both reward finishing in few cycles.
* ``"dense"``: ``1`` if ``e < eps``, else ``-e / L`` (``e <= 2 L``).
* ``"sparse"``: ``0`` if ``e < eps``, else ``-1`` (panda-gym's, for HER).

:func:`step_reward` is the definition (numba, scalar). The compiled step of the single and
the vector environment call it inside their kernels, and :func:`compute_reward` (batched over
any shape, used by the goal environment's ``compute_reward`` and by anyone recomputing
rewards) loops over it, so all of them agree bit for bit.

``log1p`` is :func:`chain_env._libm.log1p` (within 1 ulp of the C library's; the normaliser
uses it too, so ``e = 2 L`` gives exactly ``-1``), and :func:`step_reward` is written as
selects, every case computed, not as branches: the loop of the vector env's kernel over the
sub-envs then vectorises (a C-library ``log1p`` is a call per sub-env, which stops it).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

from chain_env._libm import JIT, log1p
from chain_env._switch import KernelSet
from chain_env._twins import entry

__all__ = [
    "REWARD_TYPES",
    "SUCCESS_BONUS",
    "compute_reward",
    "log_scale",
    "reward_code",
    "step_reward",
]

REWARD_TYPES: tuple[str, ...] = ("log", "dense", "sparse")
SUCCESS_BONUS = 1.0
"""Reward of the step that reaches the target (``"log"`` and ``"dense"``)."""

LOG, DENSE, SPARSE = range(3)  # codes of REWARD_TYPES in the compiled functions


def reward_code(reward_type: object) -> int:
    """The compiled functions' integer code of ``reward_type``.

    Raises:
        ValueError: If ``reward_type`` is not one of :data:`REWARD_TYPES`.
    """
    if not isinstance(reward_type, str) or reward_type not in REWARD_TYPES:
        raise ValueError(f"reward_type must be one of {REWARD_TYPES}, got {reward_type!r}")
    return REWARD_TYPES.index(reward_type)


@njit(**JIT)
def _log_scale(total_length: float, error_limit: float) -> float:  # pragma: no cover - compiled
    return log1p(2.0 * total_length / error_limit)


_LOG_SCALE = entry(_log_scale)


def log_scale(total_length: float, error_limit: float) -> float:
    """The ``"log"`` reward's normaliser ``log(1 + 2 L / eps)``, as the kernels compute it.

    Once per env: the kernel's body run by Python (:mod:`chain_env._twins`, the same bits),
    so that making an env compiles nothing.
    """
    return float(_LOG_SCALE(total_length, error_limit))


# Inlined into its callers (numba IR), as log1p is: LLVM would not inline a function this size,
# and a call stops the callers' loops from vectorising. The callers compile with
# error_model="numpy" (the inlined divisions take the caller's error model).
@njit(inline="always", **JIT)
def step_reward(
    error: float, error_limit: float, total_length: float, scale: float, code: int
) -> float:  # pragma: no cover - compiled
    """The reward of a step that leaves the error at ``error`` (module docstring).

    Branch-free: each case is computed and the result selected, so that a loop over errors
    vectorises; a caller that knows ``code`` (a constant) lets LLVM drop the other cases.

    Args:
        error: ``e = |p_n - t|`` after the step.
        error_limit: ``eps``.
        total_length: ``L``.
        scale: :func:`log_scale` of ``L`` and ``eps``.
        code: :func:`reward_code` of the reward type.
    """
    log = -log1p(error / error_limit) / scale
    dense = -error / total_length
    failed = log if code == LOG else (dense if code == DENSE else -1.0)
    reached = 0.0 if code == SPARSE else SUCCESS_BONUS
    return reached if error < error_limit else failed


@njit(**JIT)
def _rewards_into(
    errors: np.ndarray, out: np.ndarray, error_limit: float, total_length: float, code: int
) -> None:  # pragma: no cover - compiled
    scale = _log_scale(total_length, error_limit)
    if code == LOG:  # the constant lets LLVM drop the other cases: a lean vectorised loop
        for k in range(errors.shape[0]):
            out[k] = step_reward(errors[k], error_limit, total_length, scale, LOG)
    else:
        for k in range(errors.shape[0]):
            out[k] = step_reward(errors[k], error_limit, total_length, scale, code)


def compute_reward(
    error: npt.ArrayLike, total_length: float, error_limit: float, reward_type: str = "log"
) -> npt.NDArray[np.float64]:
    """Step rewards for errors of any shape (batched :func:`step_reward`).

    >>> compute_reward([0.005, 0.01, 1.0], 10.0, 0.01, "dense").tolist()
    [1.0, -0.001, -0.1]

    Args:
        error: Errors after the steps, any shape.
        total_length: ``L``.
        error_limit: ``eps``.
        reward_type: One of :data:`REWARD_TYPES`.

    Returns:
        float64 array of the shape of ``error``.

    Raises:
        ValueError: On an unknown ``reward_type``.
    """
    code = reward_code(reward_type)
    errors = np.asarray(error, dtype=np.float64)
    out = np.empty(errors.shape, dtype=np.float64)
    flat = np.ascontiguousarray(errors).reshape(-1)
    _KERNELS._rewards_into(flat, out.reshape(-1), float(error_limit), float(total_length), code)
    return out


_KERNELS = KernelSet(_rewards_into)
"""The batched reward as Python calls it: compiled, or interpreted until it is
(:mod:`chain_env._switch`)."""
