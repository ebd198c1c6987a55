"""CCD and iCCD on many rows per thread, side by side in SIMD lanes (numba, LLVM vectors).

:func:`solve_cyclic_lanes` runs :data:`LANES` rows of one chain at once, each in its own lane:
every lane does :func:`baselines.kernels.cyclic_kernel`'s operations in its order, so each row
stays bit for bit ``solve``'s (cycles, position updates, joint moves, final joints). What
makes lanes exact is that the cycle has no transcendental function: IEEE add, multiply,
divide and square root give the same bits in a vector register as in a scalar one, and no
fused multiply-add is emitted.

The lanes walk their passes in phase: one joint ``i`` for every lane at a time (so each load
and store of the joint arrays, laid out ``(joint, lane)``, is one contiguous vector), from
``n - 1`` down to the lowest joint any lane's pass reaches. A lane whose own pass (iCCD: its
window; the cap) stops above ``i``, or whose row reached the target, idles under a mask: its
cycle is computed and thrown away (selects, no branch). At the end of the pass each lane
turns as :func:`~baselines.kernels.cyclic_kernel` turns. The rebuild of positions runs for all
lanes at once from the lowest ``dirty`` joint among them; a lane whose own ``dirty`` joint
lies higher recomputes its lower links from the joints it stored the last time (the same
operations on the same values: the same bits) but does not renormalise them, since only the
joints a pass moved are renormalised in the one-row kernel. All of that, one round, is
:func:`baselines.lane_ir.lane_round` (LLVM IR on vectors of lanes); this module's compiled
code runs only where a row finishes: it stores the row and loads the next one into the lane.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from baselines.lane_ir import (
    CYCLES,
    DIRTY,
    FIELDS,
    FRESH,
    LANES,
    LIVE,
    MOVES,
    TX,
    TY,
    UPDATES,
    WINDOW,
    lane_round,
)
from chain_env.kinematics import FloatArray

__all__ = ["LANES", "LaneWork", "lane_work", "solve_cyclic_lanes"]

IntArray = npt.NDArray[np.int64]

# numba keys the cached machine code of solve_cyclic_lanes by this file's text alone, not by
# the IR that baselines/lane_ir.py emits into it: the digest of that file keeps the key honest
# (tests/baselines/test_batch_lanes.py fails until it is updated after an edit of lane_ir.py).
LANE_IR_SHA256 = "fe34ae448b256281"


@numba.njit(inline="always")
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


LaneWork = tuple[
    FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, IntArray
]
"""The scratch of :func:`solve_cyclic_lanes` (:func:`lane_work`)."""


def lane_work(n: int) -> LaneWork:
    """Fresh scratch of :func:`solve_cyclic_lanes` for a chain of ``n`` links (one thread's).

    The joints' cos and sin and the absolute rotations, shapes ``(n, LANES)``, the positions,
    ``(n + 1, LANES)``, the lanes' state of :func:`baselines.lane_ir.lane_round` and each
    lane's row; allocated by the caller, since numpy's allocators compiled into the kernel
    cost its cold start.
    """
    return (
        np.empty((n, LANES)), np.empty((n, LANES)), np.empty((n, LANES)), np.empty((n, LANES)),
        np.zeros((n + 1, LANES)), np.zeros((n + 1, LANES)), np.zeros((FIELDS, LANES)),
        np.full(LANES, -1, dtype=np.int64),
    )  # fmt: skip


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
    work: LaneWork,
) -> None:
    """``solve_cyclic`` on the rows ``first, first + stride, ...``, :data:`LANES` at a time.

    Row ``k`` is bit for bit ``solve_cyclic(lengths, q0[k], *targets[k], ...)`` (the module
    docstring says why).

    Args:
        lengths: Link lengths, shape ``(n,)``.
        q0: Start angles, shape ``(rows, n)``.
        targets: Shape ``(rows, 2)``.
        cos_step: ``cos(max_step)``.
        sin_step: ``sin(max_step)``.
        clamp: ``max_step < pi``.
        limit_sq: ``error_limit ** 2``.
        max_cycles: The cycle cap.
        iccd: Which schedule.
        zc_out: Receives each row's final ``cos q``, shape ``(rows, n)``.
        zs_out: Its ``sin q``.
        cycles_out: Each row's cycles, shape ``(rows,)``.
        updates_out: Its position updates.
        moves_out: Its joint moves.
        first: The first row of this call.
        stride: The step between its rows (one call per thread).
        work: :func:`lane_work` of ``n`` (overwritten).
    """
    n = lengths.shape[0]
    rows = targets.shape[0]
    zc, zs, ac, a_s, px, py, state, row_of = work
    for lane in range(LANES):
        px[0, lane] = 0.0
        py[0, lane] = 0.0
        row_of[lane] = -1
        state[LIVE, lane] = 0.0
        state[FRESH, lane] = 0.0
    next_row = first
    live = 0
    finished = (1 << LANES) - 1  # every lane takes a row
    while True:
        # Store the finished rows.
        for lane in range(LANES):
            if (finished >> lane) & 1 and row_of[lane] >= 0:
                _store_lane(
                    lane, row_of[lane], zc, zs, np.int64(state[CYCLES, lane]),
                    np.int64(state[UPDATES, lane]), np.int64(state[MOVES, lane]), zc_out,
                    zs_out, cycles_out, updates_out, moves_out,
                )  # fmt: skip
                row_of[lane] = -1
                state[LIVE, lane] = 0.0
                live -= 1
        # Give the idle lanes the next rows that need a cycle. In iCCD only when the live
        # lanes' next pass has window 1, a new row's first: then every lane's window is the
        # same in every pass, whereas a lane out of phase would idle under its mask for the
        # rest of each longer pass (about half of every lane's time). Waiting costs a lane at
        # most one round of n passes per row.
        in_phase = True
        if iccd and live > 0:
            for lane in range(LANES):
                if row_of[lane] >= 0 and state[WINDOW, lane] != 1.0:
                    in_phase = False
        for lane in range(LANES):
            if row_of[lane] >= 0 or not in_phase:
                continue
            if next_row < rows:
                # The round rebuilds the lane from joint 0 (renormalising every joint) and
                # tests the start against the limit, as cyclic_kernel does.
                row = next_row
                next_row += stride
                for j in range(n):
                    zc[j, lane] = math.cos(q0[row, j])
                    zs[j, lane] = math.sin(q0[row, j])
                row_of[lane] = row
                state[TX, lane] = targets[row, 0]
                state[TY, lane] = targets[row, 1]
                state[WINDOW, lane] = float(n) if not iccd else 1.0
                state[DIRTY, lane] = 0.0
                state[CYCLES, lane] = 0.0
                state[UPDATES, lane] = 0.0
                state[MOVES, lane] = 0.0
                state[LIVE, lane] = 1.0
                state[FRESH, lane] = 1.0
                live += 1
        if live == 0:
            return
        finished = lane_round(
            lengths, zc, zs, ac, a_s, px, py, state, cos_step, sin_step, limit_sq, max_cycles,
            clamp, iccd,
        )  # fmt: skip
