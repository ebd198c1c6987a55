"""Compiled CCD and iCCD kernels (numba): an amortised O(1) update per cycle.

One kernel, :func:`cyclic_kernel`, runs both joint schedules (``docs/semantics.md``, "A
cycle" and "Joint schedules"); :func:`run_cyclic` is its typed Python front end and
:func:`solve_cyclic` the one-solve call of ``solve`` (``solve_batch`` runs the same operations
on many rows side by side: :mod:`baselines.lanes`). The cycle is the contract's, computed
without a transcendental function:

* Joint rotations are kept as unit complex numbers ``z_i = (cos q_i, sin q_i)``; the absolute
  rotation of link ``i`` is ``z_0 z_1 ... z_i``.
* During a pass (the schedule walking down from joint ``n-1``) the joints below the current one
  do not move, so only the end point is tracked, in O(1) per cycle. Joint positions are rebuilt
  once per pass, from the lowest joint the previous pass moved, out of the unit-complex absolute
  rotations. The rebuild also resets the tracked end point to the exact chain, so it cannot
  drift; each ``z_i`` it touches is renormalised (one Newton step, no square root).
* With ``u = p_n - p_i`` and ``w = t - p_i``: ``delta = atan2(cross(u, w), dot(u, w))`` exceeds
  the max step exactly when ``dot(u, w) < cos(max_step) |u| |w|``; that test is done on squares
  (no square root). A clamped update rotates by the precomputed ``(cos, sin)`` of the step; an
  unclamped one aligns ``u`` with ``w``, so the new end point is ``p_i + w |u| / |w|``. A max
  step of pi or more never clamps. A zero ``u`` or ``w`` (or ``u`` already along ``w``) does not
  move the joint.
* The error test is on the squared distance.

The cost model of the paper (``position_updates = sum (n - i)`` over cycles) is counted here;
the kernel itself does about the same work for every cycle whatever ``i``. The schedules are
inlined (``chain_env.schedules`` is the definition; a test ties the two through the optional
joint trace).
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numba
import numpy as np
import numpy.typing as npt

from chain_env.kinematics import FloatArray, wrap_angle
from chain_env.schedules import Schedule, validate_schedule

__all__ = [
    "CyclicRun",
    "cyclic_kernel",
    "cyclic_work",
    "end_errors",
    "pairwise_sum",
    "run_cyclic",
    "solve_cyclic",
]

IntArray = npt.NDArray[np.int64]
CyclicWork = tuple[FloatArray, FloatArray, FloatArray, FloatArray]
"""The scratch of :func:`cyclic_kernel`: absolute rotations (cos, sin), shapes ``(n,)``, and
joint positions (x, y), shapes ``(n + 1,)``."""


def cyclic_work(n: int) -> CyclicWork:
    """Fresh scratch arrays of :func:`cyclic_kernel` for a chain of ``n`` links."""
    return np.empty(n), np.empty(n), np.empty(n + 1), np.empty(n + 1)


@numba.njit(cache=True)
def _rebuild(
    lengths: FloatArray,
    zc: FloatArray,
    zs: FloatArray,
    ac: FloatArray,
    a_s: FloatArray,
    px: FloatArray,
    py: FloatArray,
    start: int,
) -> None:
    """Recompute absolute rotations and positions of links ``start..n-1`` (and the end point)."""
    n = lengths.shape[0]
    # The running rotation and position stay in registers: read back from the arrays, each link
    # would wait for the store of the one before it.
    if start == 0:
        rot_c = 1.0
        rot_s = 0.0
        x = px[0]
        y = py[0]
    else:
        rot_c = ac[start - 1]
        rot_s = a_s[start - 1]
        x = px[start]
        y = py[start]
    for j in range(start, n):
        c = zc[j]
        s = zs[j]
        # One Newton step towards |z| = 1 keeps the unit complex joints from drifting in length.
        scale = 0.5 * (3.0 - (c * c + s * s))
        c *= scale
        s *= scale
        zc[j] = c
        zs[j] = s
        if j == 0:
            rot_c, rot_s = c, s
        else:
            rot_c, rot_s = rot_c * c - rot_s * s, rot_c * s + rot_s * c
        ac[j] = rot_c
        a_s[j] = rot_s
        x = x + lengths[j] * rot_c
        y = y + lengths[j] * rot_s
        px[j + 1] = x
        py[j + 1] = y


@numba.njit(inline="always")
def _cycle(
    i: int,
    ex: float,
    ey: float,
    tx: float,
    ty: float,
    px: FloatArray,
    py: FloatArray,
    zc: FloatArray,
    zs: FloatArray,
    cos_step: float,
    sin_step: float,
    clamp: bool,
    cos_sq: float,
) -> tuple[float, float, bool]:
    """One cycle at joint ``i``: rotate ``(zc[i], zs[i])`` and move the end point ``(ex, ey)``.

    ``(px[i], py[i])`` is the joint's position (it does not move during a pass). Returns the new
    end point and whether the joint moved.
    """
    bx = px[i]
    by = py[i]
    ux = ex - bx
    uy = ey - by
    wx = tx - bx
    wy = ty - by
    uu = ux * ux + uy * uy
    ww = wx * wx + wy * wy
    prod = uu * ww
    d = ux * wx + uy * wy
    c = ux * wy - uy * wx
    if not (prod > 0.0 and (c != 0.0 or d < 0.0)):
        return ex, ey, False
    # |delta| > max_step  <=>  d < cos_step |u| |w|, decided on squares.
    if not clamp:
        clamped = False
    elif cos_step >= 0.0:
        clamped = d < 0.0 or d * d < cos_sq * prod
    else:
        clamped = d < 0.0 and d * d > cos_sq * prod
    if clamped:
        rc = cos_step
        rs = math.copysign(sin_step, c)
        ex = bx + rc * ux - rs * uy
        ey = by + rs * ux + rc * uy
    else:
        # 1 / |w| depends only on the fixed joint, not on the moving end point, so the CPU
        # computes it off the cycle-to-cycle dependency chain.
        inv_w = 1.0 / math.sqrt(ww)
        norm_u = math.sqrt(uu)
        k = norm_u * inv_w
        ex = bx + wx * k
        ey = by + wy * k
        inv = inv_w / norm_u  # 1 / (|u| |w|)
        rc = d * inv
        rs = c * inv
    zci = zc[i]
    zc[i] = zci * rc - zs[i] * rs
    zs[i] = zci * rs + zs[i] * rc
    return ex, ey, True


@numba.njit(cache=True)
def cyclic_kernel(
    lengths: FloatArray,
    zc: FloatArray,
    zs: FloatArray,
    tx: float,
    ty: float,
    cos_step: float,
    sin_step: float,
    clamp: bool,
    limit_sq: float,
    max_cycles: int,
    iccd: bool,
    trace: IntArray,
    end: FloatArray,
    work: CyclicWork,
) -> tuple[int, int, int, bool]:
    """Run CCD (``iccd=False``) or iCCD (``iccd=True``) from the joints ``(zc, zs)``.

    Args:
        lengths: Link lengths, shape ``(n,)``.
        zc: ``cos q``, shape ``(n,)``; updated in place to the final joints.
        zs: ``sin q``, shape ``(n,)``; updated in place.
        tx: Target x.
        ty: Target y.
        cos_step: ``cos(max_step)``.
        sin_step: ``sin(max_step)``.
        clamp: ``max_step < pi`` (otherwise no update is ever clamped).
        limit_sq: ``error_limit ** 2``; reached means squared error ``< limit_sq``.
        max_cycles: The cycle cap.
        iccd: Which schedule.
        trace: Empty, or an int64 array of at least ``max_cycles`` entries that receives the joint
            updated at every cycle (for the tests that tie the inlined schedule to
            :mod:`chain_env.schedules`).
        end: Shape ``(2,)``; receives the kernel's end point.
        work: :func:`cyclic_work` of ``n``, overwritten (the caller allocates it: numpy's
            allocators compiled into the kernel were a second of a cold start).

    Returns:
        ``(cycles, position_updates, joint_moves, reached)``: ``joint_moves`` counts the cycles
        that moved their joint (``delta != 0``).
    """
    n = lengths.shape[0]
    ac, a_s, px, py = work
    px[0] = 0.0
    py[0] = 0.0
    _rebuild(lengths, zc, zs, ac, a_s, px, py, np.int64(0))
    ex = px[n]
    ey = py[n]
    record = trace.shape[0] > 0
    cos_sq = cos_step * cos_step
    cycles = 0
    position_updates = 0
    moves = 0
    dx = ex - tx
    dy = ey - ty
    reached = dx * dx + dy * dy < limit_sq
    window = n if not iccd else 1
    dirty = n  # lowest joint moved since the last rebuild (n: none)
    while not reached and cycles < max_cycles:
        if dirty < n:
            _rebuild(lengths, zc, zs, ac, a_s, px, py, dirty)
            ex = px[n]
            ey = py[n]
            dirty = n
        # The pass is cut short where the cap falls, so the loop needs no per-cycle cap test.
        lowest = n - min(window, max_cycles - cycles)
        for i in range(n - 1, lowest - 1, -1):
            ex, ey, moved = _cycle(
                i, ex, ey, tx, ty, px, py, zc, zs, cos_step, sin_step, clamp, cos_sq
            )
            if moved:
                dirty = i
                moves += 1
            cycles += 1
            position_updates += n - i
            if record:
                trace[cycles - 1] = i
            dx = ex - tx
            dy = ey - ty
            if dx * dx + dy * dy < limit_sq:
                reached = True
                break
        if iccd:
            window = window + 1 if window < n else 1
    end[0] = ex
    end[1] = ey
    return cycles, position_updates, moves, reached


@numba.njit(cache=True)
def solve_cyclic(
    lengths: FloatArray,
    q0: FloatArray,
    tx: float,
    ty: float,
    cos_step: float,
    sin_step: float,
    clamp: bool,
    limit_sq: float,
    max_cycles: int,
    iccd: bool,
    zc: FloatArray,
    zs: FloatArray,
    trace: IntArray,
    end: FloatArray,
    work: CyclicWork,
) -> tuple[int, int, int]:
    """:func:`cyclic_kernel` from the angles ``q0``: one compiled call per solve.

    ``zc`` and ``zs`` (shape ``(n,)``) receive ``cos q0`` and ``sin q0`` (the values of
    ``np.cos`` and ``np.sin``: both are the C library's) and leave with the final joints;
    ``trace``, ``end`` and ``work`` are :func:`cyclic_kernel`'s.

    Returns:
        ``(cycles, position_updates, joint_moves)``.
    """
    for i in range(q0.shape[0]):
        zc[i] = math.cos(q0[i])
        zs[i] = math.sin(q0[i])
    cycles, position_updates, moves, _ = cyclic_kernel(
        lengths, zc, zs, tx, ty, cos_step, sin_step, clamp, limit_sq, max_cycles, iccd, trace,
        end, work,
    )  # fmt: skip
    return cycles, position_updates, moves


@numba.njit(cache=True)
def _block_sum(values: FloatArray, start: int, count: int) -> float:
    """The sum of at most 128 float64 values, as numpy adds them (see :func:`pairwise_sum`)."""
    if count < 8:
        total = 0.0
        for i in range(start, start + count):
            total += values[i]
        return total
    r = values[start : start + 8].copy()
    i = 8
    whole = count - count % 8
    while i < whole:
        for k in range(8):
            r[k] += values[start + i + k]
        i += 8
    total = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < count:
        total += values[start + i]
        i += 1
    return total


@numba.njit(cache=True)
def pairwise_sum(values: FloatArray) -> float:
    """``values.sum()`` in numpy's order of additions, bit for bit.

    numpy sums a float64 array pairwise: below 8 values in turn, up to 128 in eight running
    sums combined as a tree, and above that as the sum of two halves (the left one a multiple
    of 8). The halving is done with an explicit stack: numba's cache does not take recursion.
    """
    count = values.shape[0]
    if count <= 128:
        return _block_sum(values, np.int64(0), count)
    starts = np.empty(64, dtype=np.int64)
    counts = np.empty(64, dtype=np.int64)
    phase = np.zeros(64, dtype=np.int64)
    left = np.empty(64)
    starts[0] = 0
    counts[0] = count
    depth = 1
    result = 0.0  # the value of the segment finished last
    while depth > 0:
        top = depth - 1
        size = counts[top]
        if size <= 128:
            result = _block_sum(values, starts[top], size)
            depth -= 1
            continue
        half = size // 2
        half -= half % 8
        if phase[top] == 0:  # sum the left half first
            phase[top] = 1
            starts[depth] = starts[top]
            counts[depth] = half
            phase[depth] = 0
            depth += 1
        elif phase[top] == 1:  # then the right half
            left[top] = result
            phase[top] = 2
            starts[depth] = starts[top] + half
            counts[depth] = size - half
            phase[depth] = 0
            depth += 1
        else:
            result = left[top] + result
            depth -= 1
    return result


def end_errors(q: FloatArray, lengths: FloatArray, points: FloatArray) -> FloatArray:
    """Wrap every row of ``q`` into ``(-pi, pi]`` in place and return each ``|p_n(q) - t|``.

    ``q`` has shape ``(rows, n)`` (a 1-row view for one solve), ``points`` ``(rows, 2)``. The
    float64 operations of ``hypot(*(end_point(wrap_angle(q), lengths) - t))`` row by row
    (:func:`chain_env.kinematics.end_point`: numpy's wrap, a running sum along the row, the
    cosines and sines, numpy's pairwise row sums), so that ``solve`` and ``solve_batch`` give
    one row the same bits; numpy, not a compiled kernel, so that nothing is compiled for it.
    """
    q[...] = wrap_angle(q)
    theta = np.cumsum(q, axis=1)
    x = (lengths * np.cos(theta)).sum(axis=1)
    y = (lengths * np.sin(theta)).sum(axis=1)
    return np.hypot(x - points[:, 0], y - points[:, 1])


class CyclicRun(NamedTuple):
    """The raw outcome of :func:`run_cyclic`.

    Attributes:
        q: Final joint angles [rad] in ``(-pi, pi]``, shape ``(n,)``.
        end_point: The kernel's tracked end point, shape ``(2,)``.
        cycles: Cycles run.
        position_updates: The paper's cost model ``sum (n - i)``.
        joint_moves: Cycles whose joint moved (``delta != 0``).
        reached: The kernel's own test (squared error under the squared limit).
        joints: The joint of every cycle (``record=True``), else ``None``.
        time_s: Wall time of the kernel call [s].
    """

    q: FloatArray
    end_point: FloatArray
    cycles: int
    position_updates: int
    joint_moves: int
    reached: bool
    joints: IntArray | None
    time_s: float


_compiled = False


def _ensure_compiled() -> None:
    # Compile (or load from numba's cache) outside the timed region, once per process.
    global _compiled
    if not _compiled:
        end = np.empty(2)
        cyclic_kernel(
            np.ones(1), np.ones(1), np.zeros(1), 0.5, 0.5, 1.0, 0.0, True, 1e-4, 1, False,
            np.empty(0, dtype=np.int64), end, cyclic_work(1),
        )  # fmt: skip
        _compiled = True


def run_cyclic(
    schedule: Schedule,
    link_lengths: npt.ArrayLike,
    q0: npt.ArrayLike,
    target: npt.ArrayLike,
    max_step: float,
    error_limit: float,
    max_cycles: int,
    *,
    record: bool = False,
) -> CyclicRun:
    """Run the compiled CCD or iCCD kernel on one target.

    Inputs are taken as already validated (see :func:`baselines.solve.solve`, the public entry);
    only the schedule and the array shapes are checked here.

    Args:
        schedule: ``"ccd"`` or ``"iccd"``.
        link_lengths: Shape ``(n,)``.
        q0: Start angles [rad], shape ``(n,)``.
        target: Shape ``(2,)``.
        max_step: Max step per cycle [rad], > 0.
        error_limit: Reached means error ``< error_limit``.
        max_cycles: Cycle cap, >= 0.
        record: Also return the joint updated at every cycle.

    Returns:
        A :class:`CyclicRun`.

    Raises:
        ValueError: On an unknown schedule or mismatched shapes.
    """
    iccd = validate_schedule(schedule) == "iccd"
    lengths = np.ascontiguousarray(link_lengths, dtype=np.float64)
    q_start = np.asarray(q0, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    if lengths.ndim != 1 or q_start.shape != lengths.shape or t.shape != (2,):
        raise ValueError(
            f"link_lengths {lengths.shape}, q0 {q_start.shape} and target {t.shape} must have "
            "shapes (n,), (n,) and (2,)"
        )
    cap = int(max_cycles)
    zc = np.cos(q_start)
    zs = np.sin(q_start)
    trace = np.zeros(cap if record else 0, dtype=np.int64)
    end = np.empty(2)
    clamp = float(max_step) < math.pi
    _ensure_compiled()
    start = time.perf_counter()
    cycles, position_updates, moves, reached = cyclic_kernel(
        lengths, zc, zs, float(t[0]), float(t[1]), math.cos(max_step), math.sin(max_step),
        clamp, float(error_limit) ** 2, cap, iccd, trace, end, cyclic_work(lengths.shape[0]),
    )  # fmt: skip
    elapsed = time.perf_counter() - start
    q = wrap_angle(np.arctan2(zs, zc))
    return CyclicRun(
        q=q,
        end_point=end,
        cycles=int(cycles),
        position_updates=int(position_updates),
        joint_moves=int(moves),
        reached=bool(reached),
        joints=trace[:cycles].copy() if record else None,
        time_s=elapsed,
    )
