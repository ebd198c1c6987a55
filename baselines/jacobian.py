"""Jacobian comparators: Jacobian transpose (``"jt"``) and damped least squares (``"dls"``).

Unlike CCD, every step moves all joints at once. With ``p_i`` the joint positions, ``e = p_n``
the end point and ``r = t - e`` the error vector, column ``i`` of the planar Jacobian is
``J_i = perp(e - p_i) = (-(e - p_i)_y, (e - p_i)_x)``; each step is O(n) (``J J^T`` is 2x2):

* **JT** (Buss, "Introduction to inverse kinematics with Jacobian transpose, pseudoinverse and
  damped least squares methods", 2004, eq. 6): ``dq = alpha J^T r`` with Buss's step
  ``alpha = <r, J J^T r> / <J J^T r, J J^T r>``, the step that minimises the linearised error
  along ``J^T r``.
* **DLS** (Buss 2004, eq. 10; Wampler, Nakamura and Hanafusa): ``dq = J^T (J J^T + lambda^2
  I)^-1 r``. The damping is ``lambda = DLS_DAMPING * L`` with ``L`` the chain's total length
  (lambda has the units of ``J``, a length): large enough to keep the straight chain (singular
  ``J J^T``) from taking wild steps, small next to ``J J^T`` (of order ``n L^2``) elsewhere, so
  the convergence stays close to Gauss-Newton's.

Then each ``dq_i`` is clipped to ``[-max_step, max_step]`` on its own (the benchmark's step
limit per joint per cycle) and added to ``q``. A step is a cycle; the joint updates are the
joints it moved; the position updates are ``n - i_min`` with ``i_min`` the lowest joint moved
(the paper's cost model: the positions above the lowest moved joint are recomputed). The error
is tested before the first step and after every step, against the cap of ``max_steps``.
Positions are recomputed from ``q`` every step (2n trigonometric calls per step).
"""

from __future__ import annotations

import math
import time
from typing import Literal, NamedTuple

import numba
import numpy as np
import numpy.typing as npt

from chain_env.kinematics import FloatArray, wrap_angle

__all__ = ["DLS_DAMPING", "JacobianRun", "jacobian_delta", "jacobian_kernel", "run_jacobian"]

JacobianMode = Literal["jt", "dls"]
DLS_DAMPING = 0.05  # lambda = DLS_DAMPING * total length (see the module docstring)


@numba.njit(cache=True)
def _positions(lengths: FloatArray, q: FloatArray, px: FloatArray, py: FloatArray) -> None:
    """Forward kinematics of ``q`` into ``px, py`` (shape ``(n + 1,)``, ``p_0`` at the origin)."""
    theta = 0.0
    px[0] = 0.0
    py[0] = 0.0
    for i in range(lengths.shape[0]):
        theta += q[i]
        px[i + 1] = px[i] + lengths[i] * math.cos(theta)
        py[i + 1] = py[i] + lengths[i] * math.sin(theta)


@numba.njit(cache=True)
def _step(
    px: FloatArray,
    py: FloatArray,
    tx: float,
    ty: float,
    max_step: float,
    damped: bool,
    damping: float,
    delta: FloatArray,
) -> None:
    """Fill ``delta`` with the clipped JT (``damped=False``) or DLS step at positions ``p``."""
    n = delta.shape[0]
    ex = px[n]
    ey = py[n]
    rx = tx - ex
    ry = ty - ey
    if damped:
        # A = J J^T + lambda^2 I (symmetric 2x2), then f = A^-1 r and dq_i = J_i . f.
        a = damping * damping
        b = 0.0
        d = damping * damping
        for i in range(n):
            jx = -(ey - py[i])
            jy = ex - px[i]
            a += jx * jx
            b += jx * jy
            d += jy * jy
        det = a * d - b * b
        if det > 0.0:
            fx = (d * rx - b * ry) / det
            fy = (a * ry - b * rx) / det
        else:
            fx = 0.0
            fy = 0.0
        for i in range(n):
            delta[i] = -(ey - py[i]) * fx + (ex - px[i]) * fy
    else:
        # g = J^T r; alpha = |g|^2 / |J g|^2 (Buss's step).
        gg = 0.0
        sx = 0.0
        sy = 0.0
        for i in range(n):
            jx = -(ey - py[i])
            jy = ex - px[i]
            g = jx * rx + jy * ry
            delta[i] = g
            gg += g * g
            sx += jx * g
            sy += jy * g
        ss = sx * sx + sy * sy
        alpha = gg / ss if ss > 0.0 else 0.0
        for i in range(n):
            delta[i] *= alpha
    for i in range(n):
        if delta[i] > max_step:
            delta[i] = max_step
        elif delta[i] < -max_step:
            delta[i] = -max_step


@numba.njit(cache=True)
def jacobian_kernel(
    lengths: FloatArray,
    q: FloatArray,
    tx: float,
    ty: float,
    max_step: float,
    limit_sq: float,
    max_steps: int,
    damped: bool,
    damping: float,
) -> tuple[int, int, int, bool]:
    """Run JT or DLS steps from ``q`` (updated in place) until reached or ``max_steps``.

    Returns:
        ``(steps, joint_updates, position_updates, reached)``.
    """
    n = lengths.shape[0]
    px = np.empty(n + 1)
    py = np.empty(n + 1)
    delta = np.empty(n)
    _positions(lengths, q, px, py)
    dx = px[n] - tx
    dy = py[n] - ty
    reached = dx * dx + dy * dy < limit_sq
    steps = 0
    joint_updates = 0
    position_updates = 0
    while not reached and steps < max_steps:
        _step(px, py, tx, ty, max_step, damped, damping, delta)
        lowest = n
        for i in range(n - 1, -1, -1):
            if delta[i] != 0.0:
                q[i] += delta[i]
                joint_updates += 1
                lowest = i
        steps += 1
        position_updates += n - lowest
        _positions(lengths, q, px, py)
        dx = px[n] - tx
        dy = py[n] - ty
        reached = dx * dx + dy * dy < limit_sq
    return steps, joint_updates, position_updates, reached


class JacobianRun(NamedTuple):
    """The raw outcome of :func:`run_jacobian`.

    Attributes:
        q: Final joint angles [rad] in ``(-pi, pi]``.
        steps: Steps run (each one cycle).
        joint_updates: Joints moved, summed over steps.
        position_updates: ``sum (n - i_min)`` over steps.
        reached: The kernel's own squared-distance test.
        damping: The DLS ``lambda`` (0 for JT).
        time_s: Wall time of the kernel call [s].
    """

    q: FloatArray
    steps: int
    joint_updates: int
    position_updates: int
    reached: bool
    damping: float
    time_s: float


def _mode(mode: object) -> bool:
    if mode not in ("jt", "dls"):
        raise ValueError(f"mode must be 'jt' or 'dls', got {mode!r}")
    return mode == "dls"


_compiled = False


def _ensure_compiled() -> None:
    # Compile (or load from numba's cache) outside the timed region, once per process.
    global _compiled
    if not _compiled:
        jacobian_kernel(np.ones(1), np.zeros(1), 0.0, 1.0, 0.1, 1e-4, 1, False, 0.0)
        _compiled = True


def run_jacobian(
    mode: JacobianMode,
    link_lengths: npt.ArrayLike,
    q0: npt.ArrayLike,
    target: npt.ArrayLike,
    max_step: float,
    error_limit: float,
    max_steps: int,
    *,
    damping: float | None = None,
) -> JacobianRun:
    """Run the compiled JT or DLS solver on one target (inputs validated by ``solve``).

    Args:
        mode: ``"jt"`` or ``"dls"``.
        link_lengths: Shape ``(n,)``.
        q0: Start angles [rad], shape ``(n,)``.
        target: Shape ``(2,)``.
        max_step: Max change of one joint in one step [rad].
        error_limit: Reached means error ``< error_limit``.
        max_steps: Step cap.
        damping: DLS ``lambda``; ``None`` for ``DLS_DAMPING * L``. Ignored by JT.

    Returns:
        A :class:`JacobianRun`.

    Raises:
        ValueError: On an unknown mode or a negative or non-finite damping.
    """
    damped = _mode(mode)
    lengths = np.ascontiguousarray(link_lengths, dtype=np.float64)
    q = np.array(q0, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    lam = _damping(damping, lengths) if damped else 0.0
    _ensure_compiled()
    start = time.perf_counter()
    steps, joint_updates, position_updates, reached = jacobian_kernel(
        lengths, q, float(t[0]), float(t[1]), float(max_step), float(error_limit) ** 2,
        int(max_steps), damped, lam,
    )  # fmt: skip
    elapsed = time.perf_counter() - start
    return JacobianRun(
        q=wrap_angle(q),
        steps=int(steps),
        joint_updates=int(joint_updates),
        position_updates=int(position_updates),
        reached=bool(reached),
        damping=lam,
        time_s=elapsed,
    )


def _damping(damping: float | None, lengths: FloatArray) -> float:
    if damping is None:
        return DLS_DAMPING * float(lengths.sum())
    lam = float(damping)
    if not math.isfinite(lam) or lam < 0.0:
        raise ValueError(f"damping must be a finite number >= 0, got {damping!r}")
    return lam


def jacobian_delta(
    mode: JacobianMode,
    link_lengths: npt.ArrayLike,
    q: npt.ArrayLike,
    target: npt.ArrayLike,
    max_step: float,
    *,
    damping: float | None = None,
) -> FloatArray:
    """The clipped step ``dq`` that :func:`run_jacobian` takes from ``q`` (for the policies).

    Args:
        mode: ``"jt"`` or ``"dls"``.
        link_lengths: Shape ``(n,)``.
        q: Joint angles [rad], shape ``(n,)``.
        target: Shape ``(2,)``.
        max_step: Max change of one joint [rad].
        damping: DLS ``lambda``; ``None`` for ``DLS_DAMPING * L``.

    Returns:
        ``dq`` [rad], shape ``(n,)``, every entry within ``[-max_step, max_step]``.
    """
    damped = _mode(mode)
    lengths = np.ascontiguousarray(link_lengths, dtype=np.float64)
    angles = np.ascontiguousarray(q, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    n = lengths.shape[0]
    px = np.empty(n + 1)
    py = np.empty(n + 1)
    delta = np.empty(n)
    lam = _damping(damping, lengths) if damped else 0.0
    _positions(lengths, angles, px, py)
    _step(px, py, float(t[0]), float(t[1]), float(max_step), damped, lam, delta)
    return delta
