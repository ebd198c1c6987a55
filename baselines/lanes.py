"""CCD and iCCD on many rows per thread, side by side in SIMD lanes (numba, AVX2).

:func:`solve_cyclic_lanes` runs :data:`LANES` rows of one chain at once, each in its own lane:
every lane does :func:`baselines.kernels.cyclic_kernel`'s operations in its order, so each row
stays bit for bit ``solve``'s (cycles, position updates, joint moves, final joints). What
makes lanes exact is that the cycle has no transcendental function: IEEE add, multiply,
divide and square root give the same bits in a vector register as in a scalar one, and numba
compiles without fast-math (no fused multiply-add contraction).

The lanes walk their passes in phase: one joint ``i`` for every lane at a time (so each load
and store of the joint arrays, laid out ``(joint, lane)``, is one contiguous vector), from
``n - 1`` down to the lowest joint any lane's pass reaches. A lane whose own pass (iCCD: its
window; the cap) stops above ``i``, or whose row reached the target, idles under a mask: its
cycle is computed and thrown away (``a if c else b`` selects, no branch). At the end of the
group's pass each lane turns as :func:`~baselines.kernels.cyclic_kernel` turns; a finished
lane stores its row and takes the next. The rebuild of positions runs for all lanes at once
from the lowest ``dirty`` joint among them; a lane whose own ``dirty`` joint lies higher
recomputes its lower links from the joints it stored the last time (the same operations on
the same values: the same bits) but does not renormalise them, since only the joints a pass
moved are renormalised in the one-row kernel.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence

import numba
import numpy as np
import numpy.typing as npt
from numba import types
from numba.core.compiler_lock import global_compiler_lock
from numba.extending import intrinsic

from chain_env.kinematics import FloatArray

__all__ = ["LANES", "prepare_lanes", "solve_cyclic_lanes"]

IntArray = npt.NDArray[np.int64]

LANES = 8
"""Rows side by side per thread: two AVX2 vectors of 4 doubles, so that one's dependency
chain fills the other's wait (measured against 4 in ``benchmarks/bench_batch.py``)."""


@intrinsic
def _pick(typingctx, flag, a, b):  # type: ignore[no-untyped-def]
    """``a if flag else b`` as one LLVM ``select``, never a branch.

    numba lowers ``a if c else b`` to a branch, and LLVM then sinks a square root or division
    used by one arm into it: a lane's cycle stops being straight-line code that SLP can
    vectorise. A ``select`` computes both arms (an idle lane's are thrown away).
    """
    if not isinstance(flag, types.Boolean) or a != b:
        return None

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.select(args[0], args[1], args[2])

    return a(flag, a, b), codegen


@numba.njit(cache=True)
def _start_lane(
    lane: int,
    row: int,
    lengths: FloatArray,
    q0: FloatArray,
    targets: FloatArray,
    limit_sq: float,
    max_cycles: int,
    zc: FloatArray,
    zs: FloatArray,
    ac: FloatArray,
    a_s: FloatArray,
    px: FloatArray,
    py: FloatArray,
) -> bool:
    """Load row ``row`` into ``lane`` and rebuild its chain; ``True`` if it needs a cycle.

    The rebuild is :func:`baselines.kernels._rebuild` from joint 0 on this lane's column.
    """
    n = lengths.shape[0]
    rot_c = 1.0
    rot_s = 0.0
    x = 0.0
    y = 0.0
    px[0, lane] = 0.0
    py[0, lane] = 0.0
    for j in range(n):
        c = math.cos(q0[row, j])
        s = math.sin(q0[row, j])
        scale = 0.5 * (3.0 - (c * c + s * s))
        c *= scale
        s *= scale
        zc[j, lane] = c
        zs[j, lane] = s
        if j == 0:
            rot_c, rot_s = c, s
        else:
            rot_c, rot_s = rot_c * c - rot_s * s, rot_c * s + rot_s * c
        ac[j, lane] = rot_c
        a_s[j, lane] = rot_s
        x = x + lengths[j] * rot_c
        y = y + lengths[j] * rot_s
        px[j + 1, lane] = x
        py[j + 1, lane] = y
    dx = x - targets[row, 0]
    dy = y - targets[row, 1]
    return not (dx * dx + dy * dy < limit_sq or max_cycles <= 0)


@numba.njit(cache=True)
def _store_lane(
    lane: int,
    row: int,
    zc: FloatArray,
    zs: FloatArray,
    cycles: int,
    updates: int,
    moves: int,
    zc_out: FloatArray,
    zs_out: FloatArray,
    cycles_out: IntArray,
    updates_out: IntArray,
    moves_out: IntArray,
) -> None:
    """Write a finished row's joints and counters."""
    for j in range(zc.shape[0]):
        zc_out[row, j] = zc[j, lane]
        zs_out[row, j] = zs[j, lane]
    cycles_out[row] = cycles
    updates_out[row] = updates
    moves_out[row] = moves


@numba.njit(inline="always")
def _rebuild_link(
    j: int,
    lane: int,
    s: tuple[float, float, float, float, float],
    length: float,
    zc: FloatArray,
    zs: FloatArray,
) -> tuple[tuple[float, float, float, float, float], float, float]:
    """One lane's link ``j`` of :func:`_rebuild_lanes`: its running rotation and position.

    ``s`` is (rotation cos, rotation sin, x, y, the lane's lowest dirty joint); returns it and
    the joint, renormalised where the lane moved it.
    """
    rot_c, rot_s, x, y, dirty = s
    c0 = zc[j, lane]
    s0 = zs[j, lane]
    scale = 0.5 * (3.0 - (c0 * c0 + s0 * s0))
    renorm = float(j) >= dirty
    c = _pick(renorm, c0 * scale, c0)
    sn = _pick(renorm, s0 * scale, s0)
    first = j == 0
    new_c = _pick(first, c, rot_c * c - rot_s * sn)
    new_s = _pick(first, sn, rot_c * sn + rot_s * c)
    return (new_c, new_s, x + length * new_c, y + length * new_s, dirty), c, sn


@numba.njit(inline="always")
def _link_start(
    lane: int, start: int, ac: FloatArray, a_s: FloatArray, px: FloatArray, py: FloatArray,
    dirty: IntArray,
) -> tuple[float, float, float, float, float]:  # fmt: skip
    k = max(start - 1, 0)
    one = start == 0
    return (
        _pick(one, 1.0, ac[k, lane]), _pick(one, 0.0, a_s[k, lane]), px[start, lane],
        py[start, lane], float(dirty[lane]),
    )  # fmt: skip


@numba.njit(cache=True, error_model="numpy")
def _rebuild_lanes(
    lengths: FloatArray,
    zc: FloatArray,
    zs: FloatArray,
    ac: FloatArray,
    a_s: FloatArray,
    px: FloatArray,
    py: FloatArray,
    dirty: IntArray,
    start: int,
) -> None:
    """:func:`baselines.kernels._rebuild` of every lane from ``start`` (the lowest ``dirty``).

    Lane ``l`` renormalises only its joints from ``dirty[l]`` up; below, it recomputes the
    rotations and positions from the joints it holds, which gives back the stored values.
    Each lane's running values stay in registers and every store comes after the lanes' loads
    (see :data:`_Lane`).
    """
    n = lengths.shape[0]
    r0 = _link_start(0, start, ac, a_s, px, py, dirty)
    r1 = _link_start(1, start, ac, a_s, px, py, dirty)
    r2 = _link_start(2, start, ac, a_s, px, py, dirty)
    r3 = _link_start(3, start, ac, a_s, px, py, dirty)
    r4 = _link_start(4, start, ac, a_s, px, py, dirty)
    r5 = _link_start(5, start, ac, a_s, px, py, dirty)
    r6 = _link_start(6, start, ac, a_s, px, py, dirty)
    r7 = _link_start(7, start, ac, a_s, px, py, dirty)
    for j in range(start, n):
        length = lengths[j]
        r0, c0, s0 = _rebuild_link(j, 0, r0, length, zc, zs)
        r1, c1, s1 = _rebuild_link(j, 1, r1, length, zc, zs)
        r2, c2, s2 = _rebuild_link(j, 2, r2, length, zc, zs)
        r3, c3, s3 = _rebuild_link(j, 3, r3, length, zc, zs)
        r4, c4, s4 = _rebuild_link(j, 4, r4, length, zc, zs)
        r5, c5, s5 = _rebuild_link(j, 5, r5, length, zc, zs)
        r6, c6, s6 = _rebuild_link(j, 6, r6, length, zc, zs)
        r7, c7, s7 = _rebuild_link(j, 7, r7, length, zc, zs)
        zc[j, 0] = c0
        zc[j, 1] = c1
        zc[j, 2] = c2
        zc[j, 3] = c3
        zc[j, 4] = c4
        zc[j, 5] = c5
        zc[j, 6] = c6
        zc[j, 7] = c7
        zs[j, 0] = s0
        zs[j, 1] = s1
        zs[j, 2] = s2
        zs[j, 3] = s3
        zs[j, 4] = s4
        zs[j, 5] = s5
        zs[j, 6] = s6
        zs[j, 7] = s7
        ac[j, 0] = r0[0]
        ac[j, 1] = r1[0]
        ac[j, 2] = r2[0]
        ac[j, 3] = r3[0]
        ac[j, 4] = r4[0]
        ac[j, 5] = r5[0]
        ac[j, 6] = r6[0]
        ac[j, 7] = r7[0]
        a_s[j, 0] = r0[1]
        a_s[j, 1] = r1[1]
        a_s[j, 2] = r2[1]
        a_s[j, 3] = r3[1]
        a_s[j, 4] = r4[1]
        a_s[j, 5] = r5[1]
        a_s[j, 6] = r6[1]
        a_s[j, 7] = r7[1]
        px[j + 1, 0] = r0[2]
        px[j + 1, 1] = r1[2]
        px[j + 1, 2] = r2[2]
        px[j + 1, 3] = r3[2]
        px[j + 1, 4] = r4[2]
        px[j + 1, 5] = r5[2]
        px[j + 1, 6] = r6[2]
        px[j + 1, 7] = r7[2]
        py[j + 1, 0] = r0[3]
        py[j + 1, 1] = r1[3]
        py[j + 1, 2] = r2[3]
        py[j + 1, 3] = r3[3]
        py[j + 1, 4] = r4[3]
        py[j + 1, 5] = r5[3]
        py[j + 1, 6] = r6[3]
        py[j + 1, 7] = r7[3]


# A lane's state through a pass, all float64 so that it stays in vector registers: (end x,
# end y, target x, target y, lowest joint of its pass, running (1/0), the joint at which it
# reached the target (-1: not yet), the lowest joint moved (n: none), joint moves). In arrays,
# numba cannot tell LLVM that the lanes' stores and loads do not alias, and the lanes would not
# share vector instructions; integer counters would be taken apart lane by lane.
_Lane = tuple[float, float, float, float, float, float, float, float, float]


@numba.njit(inline="always")
def _lane_state(
    lane: int,
    n: int,
    ex: FloatArray,
    ey: FloatArray,
    tx: FloatArray,
    ty: FloatArray,
    low: IntArray,
    running: IntArray,
) -> _Lane:
    return (
        ex[lane], ey[lane], tx[lane], ty[lane], float(low[lane]), float(running[lane]), -1.0,
        float(n), 0.0,
    )  # fmt: skip


@numba.njit(inline="always")
def _save_lane(
    lane: int,
    s: _Lane,
    n: int,
    ex: FloatArray,
    ey: FloatArray,
    dirty: IntArray,
    moves: IntArray,
    cycles: IntArray,
    updates: IntArray,
    reached: IntArray,
    running: IntArray,
) -> None:
    """Write a lane's pass back; its cycles are the joints from ``n - 1`` to where it stopped."""
    if running[lane] == 0:
        return
    ex[lane] = s[0]
    ey[lane] = s[1]
    hit = s[6] >= 0.0
    stop = np.int64(s[6]) if hit else _low_of(s)
    count = n - stop
    cycles[lane] += count
    updates[lane] += count * (count + 1) // 2
    moves[lane] += np.int64(s[8])
    dirty[lane] = np.int64(s[7])
    running[lane] = 0 if hit else 1
    reached[lane] = 1 if hit else 0


@numba.njit(inline="always")
def _low_of(s: _Lane) -> int:
    return np.int64(s[4])


@numba.njit(inline="always")
def _lane_cycle(
    i: int,
    fi: float,
    lane: int,
    s: _Lane,
    px: FloatArray,
    py: FloatArray,
    zc: FloatArray,
    zs: FloatArray,
    cos_step: float,
    sin_step: float,
    clamp: bool,
    positive: bool,
    cos_sq: float,
    limit_sq: float,
) -> tuple[_Lane, float, float]:
    """One lane's cycle at joint ``i`` (``fi`` as a float), masked.

    An idle lane (no row, reached, or below its own pass) computes the cycle and keeps its
    state and joint.
    """
    exl, eyl, tx, ty, low, run, hit_at, dirty, moves = s
    act = (run != 0.0) & (fi >= low)
    bx = px[i, lane]
    by = py[i, lane]
    zci = zc[i, lane]
    zsi = zs[i, lane]
    ux = exl - bx
    uy = eyl - by
    wx = tx - bx
    wy = ty - by
    uu = ux * ux + uy * uy
    ww = wx * wx + wy * wy
    prod = uu * ww
    d = ux * wx + uy * wy
    c = ux * wy - uy * wx
    moved = act & (prod > 0.0) & ((c != 0.0) | (d < 0.0))
    dd = d * d
    cp = cos_sq * prod
    negative_d = d < 0.0
    clamped = clamp & (
        (positive & (negative_d | (dd < cp))) | ((positive ^ True) & negative_d & (dd > cp))
    )
    rs_clamp = math.copysign(sin_step, c)
    ex_clamp = bx + cos_step * ux - rs_clamp * uy
    ey_clamp = by + rs_clamp * ux + cos_step * uy
    inv_w = 1.0 / math.sqrt(ww)
    norm_u = math.sqrt(uu)
    k = norm_u * inv_w
    ex_free = bx + wx * k
    ey_free = by + wy * k
    inv = inv_w / norm_u
    rc = _pick(clamped, cos_step, d * inv)
    rs = _pick(clamped, rs_clamp, c * inv)
    exl = _pick(moved, _pick(clamped, ex_clamp, ex_free), exl)
    eyl = _pick(moved, _pick(clamped, ey_clamp, ey_free), eyl)
    zc_new = zci * rc - zsi * rs
    zs_new = zci * rs + zsi * rc
    dx = exl - tx
    dy = eyl - ty
    hit = act & (dx * dx + dy * dy < limit_sq)
    s = (
        exl, eyl, tx, ty, low, _pick(hit, 0.0, run), _pick(hit, fi, hit_at),
        _pick(moved, fi, dirty), moves + _pick(moved, 1.0, 0.0),
    )  # fmt: skip
    return s, _pick(moved, zc_new, zci), _pick(moved, zs_new, zsi)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def solve_cyclic_lanes(
    lengths: FloatArray,
    q0: FloatArray,
    targets: FloatArray,
    cos_step: float,
    sin_step: float,
    clamp: bool,
    limit_sq: float,
    max_cycles: int,
    iccd: bool,
    zc_out: FloatArray,
    zs_out: FloatArray,
    cycles_out: IntArray,
    updates_out: IntArray,
    moves_out: IntArray,
    first: int,
    stride: int,
) -> None:
    """``solve_cyclic`` on the rows ``first, first + stride, ...``, :data:`LANES` at a time.

    Row ``k`` is bit for bit ``solve_cyclic(lengths, q0[k], *targets[k], ...)`` (the module
    docstring says why). Arguments as :func:`baselines.kernels.solve_cyclic_rows`.
    """
    n = lengths.shape[0]
    rows = targets.shape[0]
    cos_sq = cos_step * cos_step
    positive = cos_step >= 0.0
    zc = np.empty((n, LANES))
    zs = np.empty((n, LANES))
    ac = np.empty((n, LANES))
    a_s = np.empty((n, LANES))
    px = np.zeros((n + 1, LANES))
    py = np.zeros((n + 1, LANES))
    ex = np.zeros(LANES)
    ey = np.zeros(LANES)
    tx = np.zeros(LANES)
    ty = np.zeros(LANES)
    # Per lane: its row (-1: none), pass bounds and counters, all int64 so that the masks and
    # counters of a lane share its vector position.
    row_of = np.full(LANES, -1, dtype=np.int64)
    low = np.zeros(LANES, dtype=np.int64)
    window = np.zeros(LANES, dtype=np.int64)
    dirty = np.full(LANES, n, dtype=np.int64)
    running = np.zeros(LANES, dtype=np.int64)
    cycles = np.zeros(LANES, dtype=np.int64)
    updates = np.zeros(LANES, dtype=np.int64)
    moves = np.zeros(LANES, dtype=np.int64)
    reached = np.zeros(LANES, dtype=np.int64)
    next_row = first
    while True:
        # Turn every lane as cyclic_kernel turns at the end of a pass; refill finished lanes.
        rebuild_from = n
        live = 0
        for lane in range(LANES):
            if row_of[lane] >= 0:
                if iccd:
                    window[lane] = window[lane] + 1 if window[lane] < n else 1
                if reached[lane] or cycles[lane] >= max_cycles:
                    _store_lane(
                        lane, row_of[lane], zc, zs, cycles[lane], updates[lane], moves[lane],
                        zc_out, zs_out, cycles_out, updates_out, moves_out,
                    )  # fmt: skip
                    row_of[lane] = -1
            while row_of[lane] < 0 and next_row < rows:
                row = next_row
                next_row += stride
                if _start_lane(
                    lane, row, lengths, q0, targets, limit_sq, max_cycles, zc, zs, ac, a_s,
                    px, py,
                ):  # fmt: skip
                    row_of[lane] = row
                    tx[lane] = targets[row, 0]
                    ty[lane] = targets[row, 1]
                    ex[lane] = px[n, lane]
                    ey[lane] = py[n, lane]
                    window[lane] = n if not iccd else 1
                    dirty[lane] = n
                    cycles[lane] = 0
                    updates[lane] = 0
                    moves[lane] = 0
                    reached[lane] = 0
                else:
                    zero = np.int64(0)
                    _store_lane(
                        lane, row, zc, zs, zero, zero, zero, zc_out, zs_out, cycles_out,
                        updates_out, moves_out,
                    )  # fmt: skip
            if row_of[lane] >= 0:
                live += 1
                rebuild_from = min(rebuild_from, dirty[lane])
        if live == 0:
            return
        if rebuild_from < n:
            _rebuild_lanes(lengths, zc, zs, ac, a_s, px, py, dirty, rebuild_from)
        lowest = n
        for lane in range(LANES):
            has_row = row_of[lane] >= 0
            if has_row and dirty[lane] < n:
                ex[lane] = px[n, lane]
                ey[lane] = py[n, lane]
            dirty[lane] = n
            low[lane] = n - min(window[lane], max_cycles - cycles[lane])
            running[lane] = 1 if has_row else 0
            if has_row:
                lowest = min(lowest, low[lane])
        s0 = _lane_state(0, n, ex, ey, tx, ty, low, running)
        s1 = _lane_state(1, n, ex, ey, tx, ty, low, running)
        s2 = _lane_state(2, n, ex, ey, tx, ty, low, running)
        s3 = _lane_state(3, n, ex, ey, tx, ty, low, running)
        s4 = _lane_state(4, n, ex, ey, tx, ty, low, running)
        s5 = _lane_state(5, n, ex, ey, tx, ty, low, running)
        s6 = _lane_state(6, n, ex, ey, tx, ty, low, running)
        s7 = _lane_state(7, n, ex, ey, tx, ty, low, running)
        for i in range(n - 1, lowest - 1, -1):
            fi = float(i)
            # Every lane's loads come before any store, so that they can share vector loads.
            s0, c0, z0 = _lane_cycle(
                i, fi, 0, s0, px, py, zc, zs, cos_step, sin_step, clamp, positive, cos_sq, limit_sq
            )
            s1, c1, z1 = _lane_cycle(
                i, fi, 1, s1, px, py, zc, zs, cos_step, sin_step, clamp, positive, cos_sq, limit_sq
            )
            s2, c2, z2 = _lane_cycle(
                i, fi, 2, s2, px, py, zc, zs, cos_step, sin_step, clamp, positive, cos_sq, limit_sq
            )
            s3, c3, z3 = _lane_cycle(
                i, fi, 3, s3, px, py, zc, zs, cos_step, sin_step, clamp, positive, cos_sq, limit_sq
            )
            s4, c4, z4 = _lane_cycle(
                i, fi, 4, s4, px, py, zc, zs, cos_step, sin_step, clamp, positive, cos_sq, limit_sq
            )
            s5, c5, z5 = _lane_cycle(
                i, fi, 5, s5, px, py, zc, zs, cos_step, sin_step, clamp, positive, cos_sq, limit_sq
            )
            s6, c6, z6 = _lane_cycle(
                i, fi, 6, s6, px, py, zc, zs, cos_step, sin_step, clamp, positive, cos_sq, limit_sq
            )
            s7, c7, z7 = _lane_cycle(
                i, fi, 7, s7, px, py, zc, zs, cos_step, sin_step, clamp, positive, cos_sq, limit_sq
            )
            zc[i, 0] = c0
            zc[i, 1] = c1
            zc[i, 2] = c2
            zc[i, 3] = c3
            zc[i, 4] = c4
            zc[i, 5] = c5
            zc[i, 6] = c6
            zc[i, 7] = c7
            zs[i, 0] = z0
            zs[i, 1] = z1
            zs[i, 2] = z2
            zs[i, 3] = z3
            zs[i, 4] = z4
            zs[i, 5] = z5
            zs[i, 6] = z6
            zs[i, 7] = z7
            if s0[5] + s1[5] + s2[5] + s3[5] + s4[5] + s5[5] + s6[5] + s7[5] == 0.0:
                break
        _save_lane(0, s0, n, ex, ey, dirty, moves, cycles, updates, reached, running)
        _save_lane(1, s1, n, ex, ey, dirty, moves, cycles, updates, reached, running)
        _save_lane(2, s2, n, ex, ey, dirty, moves, cycles, updates, reached, running)
        _save_lane(3, s3, n, ex, ey, dirty, moves, cycles, updates, reached, running)
        _save_lane(4, s4, n, ex, ey, dirty, moves, cycles, updates, reached, running)
        _save_lane(5, s5, n, ex, ey, dirty, moves, cycles, updates, reached, running)
        _save_lane(6, s6, n, ex, ey, dirty, moves, cycles, updates, reached, running)
        _save_lane(7, s7, n, ex, ey, dirty, moves, cycles, updates, reached, running)


_prepared: set[tuple[object, ...]] = set()
_prepare_lock = threading.Lock()


def prepare_lanes(args: Sequence[object]) -> None:
    """Compile (or load from numba's cache) :func:`solve_cyclic_lanes` for ``args``' types.

    numba leaves LLVM's SLP vectoriser off by default (numba issue 8705, a miscompilation in
    an older LLVM), and SLP is what turns the lanes' straight-line code into vector
    instructions; it is switched on for this one compilation, under numba's compiler lock so
    that no other function compiles meanwhile. The tests pin every lane's results to the
    one-row kernel's, bit for bit. A call of the kernel with other types would compile it
    without SLP: the same results, about half the speed.
    """
    signature = tuple(numba.typeof(a) for a in args)
    if signature in _prepared:
        return
    with _prepare_lock, global_compiler_lock:
        if signature in _prepared:
            return
        previous = numba.config.SLP_VECTORIZE
        numba.config.SLP_VECTORIZE = 1
        try:
            solve_cyclic_lanes.compile(signature)
        finally:
            numba.config.SLP_VECTORIZE = previous
        _prepared.add(signature)
