"""The FABRIK comparator: unconstrained, planar, its pose counted in single-joint moves.

FABRIK is Aristidou and Lasenby's "FABRIK: a fast, iterative solver for the inverse kinematics
problem" (Graphical Models 73(5), 2011). It works on joint positions, not on joint angles, and
knows no max step. It is run for its own solve time and iteration count; its final pose is
then turned into the benchmark's currency: the single-joint moves that take the start
configuration ``q0`` to FABRIK's angles ``q`` under the step limit,
``cycles = sum_i ceil(|wrap(q_i - q0_i)| / max_step)`` (each joint moved once, in as few
max-step moves as its total turn needs; the order does not change the final pose), and
``position_updates = sum_i (n - i) ceil(...)`` (the paper's cost model). Like every method it
stops at the cycle cap: the moves go in CCD's joint order (:func:`execute_moves`), and a plan
longer than the cap ends after ``max_cycles`` of them. Whether it is reached is decided by
forward kinematics of the final ``q``.

One iteration is a forward pass (end point put on the target, back to the base) and a backward
pass (base put back on the origin, out to the end). The tolerance is the error limit: the
iterations stop once ``|p_n - t| < error_limit``, or after :data:`FABRIK_MAX_ITERATIONS`. A
target beyond the total length ``L`` gets the classic one-step answer: the chain stretched
straight towards it (one iteration, not reached).
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numba
import numpy as np
import numpy.typing as npt

from chain_env.kinematics import FloatArray, forward_kinematics, wrap_angle

__all__ = [
    "FABRIK_MAX_ITERATIONS",
    "FabrikRun",
    "execute_moves",
    "fabrik_kernel",
    "moves_to",
    "run_fabrik",
]

FABRIK_MAX_ITERATIONS = 10_000  # iteration cap; FABRIK needs tens on the paper's targets
# Slack in ceil(|turn| / max_step), in steps: a turn of k steps up to rounding is k moves, and a
# joint FABRIK left where it was (a turn of rounding noise) is no move.
_CEIL_SLACK = 1e-9


@numba.njit(cache=True)
def _place(ax: float, ay: float, bx: float, by: float, length: float) -> tuple[float, float]:
    """The point at ``length`` from ``a`` towards ``b`` (along +x if they coincide)."""
    dx = bx - ax
    dy = by - ay
    dist = math.sqrt(dx * dx + dy * dy)
    if dist == 0.0:
        return ax + length, ay
    k = length / dist
    return ax + dx * k, ay + dy * k


@numba.njit(cache=True)
def fabrik_kernel(
    lengths: FloatArray,
    px: FloatArray,
    py: FloatArray,
    tx: float,
    ty: float,
    tol: float,
    max_iterations: int,
) -> tuple[int, bool]:
    """Iterate FABRIK on the positions ``px, py`` (shape ``(n + 1,)``, updated in place).

    Returns:
        ``(iterations, reached)`` with reached meaning ``|p_n - t| < tol``.
    """
    n = lengths.shape[0]
    total = 0.0
    for i in range(n):
        total += lengths[i]
    tol_sq = tol * tol
    dx = px[n] - tx
    dy = py[n] - ty
    if dx * dx + dy * dy < tol_sq:
        return 0, True
    if tx * tx + ty * ty > total * total:
        for i in range(n):
            px[i + 1], py[i + 1] = _place(px[i], py[i], tx, ty, lengths[i])
        dx = px[n] - tx
        dy = py[n] - ty
        return 1, dx * dx + dy * dy < tol_sq
    iterations = 0
    while iterations < max_iterations:
        px[n] = tx
        py[n] = ty
        for i in range(n - 1, -1, -1):
            px[i], py[i] = _place(px[i + 1], py[i + 1], px[i], py[i], lengths[i])
        px[0] = 0.0
        py[0] = 0.0
        for i in range(n):
            px[i + 1], py[i + 1] = _place(px[i], py[i], px[i + 1], py[i + 1], lengths[i])
        iterations += 1
        dx = px[n] - tx
        dy = py[n] - ty
        if dx * dx + dy * dy < tol_sq:
            return iterations, True
    return iterations, False


class FabrikRun(NamedTuple):
    """The outcome of :func:`run_fabrik`.

    Attributes:
        q: FABRIK's final joint angles [rad] in ``(-pi, pi]``, or where the moves towards them
            stopped at the cycle cap.
        iterations: FABRIK iterations run.
        max_iterations: The iteration cap used.
        converged: FABRIK's own test on its positions.
        cycles: Single-joint moves from ``q0`` to ``q`` under the step limit.
        joint_updates: Equal to ``cycles`` (each move is one joint update).
        position_updates: ``sum (n - i)`` over those moves.
        time_s: Wall time of the FABRIK iterations and the angle extraction [s].
    """

    q: FloatArray
    iterations: int
    max_iterations: int
    converged: bool
    cycles: int
    joint_updates: int
    position_updates: int
    time_s: float


def _move_counts(q0: FloatArray, q: FloatArray, max_step: float) -> FloatArray:
    """Max-step moves per joint from ``q0`` to ``q``, as floats (no int64 overflow)."""
    turn = np.abs(wrap_angle(q - q0))
    return np.maximum(np.ceil(turn / max_step - _CEIL_SLACK), 0.0)


def moves_to(q0: npt.ArrayLike, q: npt.ArrayLike, max_step: float) -> tuple[int, int]:
    """Single-joint moves of at most ``max_step`` that turn ``q0`` into ``q``, and their cost.

    Returns:
        ``(cycles, position_updates)``: ``sum ceil(|wrap(q_i - q0_i)| / max_step)`` and the same
        sum weighted by ``n - i`` (Python ints, exact whatever their size). Turns within
        ``1e-9`` steps of a whole number of steps are rounded to it, so rounding noise is not
        counted as a move.
    """
    moves = _move_counts(np.asarray(q0, np.float64), np.asarray(q, np.float64), max_step)
    n = moves.shape[0]
    counts = [int(m) for m in moves.tolist()]
    return sum(counts), sum(c * (n - i) for i, c in enumerate(counts))


def execute_moves(
    q0: npt.ArrayLike, q: npt.ArrayLike, max_step: float, max_cycles: int
) -> tuple[FloatArray, int, int]:
    """Carry out the moves from ``q0`` to ``q`` within the cycle cap.

    The moves go joint by joint in CCD's order (``n-1`` down to 0), each joint's turn in moves
    of ``max_step`` and a last, shorter one. Within the cap the result is ``q`` itself; beyond
    it the plan stops after ``max_cycles`` moves: the joints done have their planned angle,
    the one in progress has turned by whole steps, the others are still at ``q0``.

    Returns:
        ``(q_end, cycles, position_updates)``, ``cycles <= max_cycles``.
    """
    start = np.asarray(q0, dtype=np.float64)
    goal = np.asarray(q, dtype=np.float64)
    moves = _move_counts(start, goal, max_step)
    n = moves.shape[0]
    counts = [int(m) for m in moves.tolist()]
    total = sum(counts)
    if total <= max_cycles:
        return goal.copy(), total, sum(c * (n - i) for i, c in enumerate(counts))
    end = start.copy()
    left = max_cycles
    position_updates = 0
    for i in range(n - 1, -1, -1):
        if left == 0:
            break
        done = min(counts[i], left)
        left -= done
        position_updates += done * (n - i)
        if done == counts[i]:
            end[i] = goal[i]
        else:
            turn = float(wrap_angle(goal[i] - start[i]))
            end[i] = start[i] + math.copysign(done * max_step, turn)
    return wrap_angle(end), max_cycles, position_updates


_compiled = False


def _ensure_compiled() -> None:
    # Compile (or load from numba's cache) outside the timed region, once per process.
    global _compiled
    if not _compiled:
        fabrik_kernel(np.ones(1), np.array([0.0, 1.0]), np.zeros(2), 0.0, 1.0, 1e-3, 1)
        _compiled = True


def run_fabrik(
    link_lengths: npt.ArrayLike,
    q0: npt.ArrayLike,
    target: npt.ArrayLike,
    max_step: float,
    error_limit: float,
    max_cycles: int | None = None,
    *,
    max_iterations: int = FABRIK_MAX_ITERATIONS,
) -> FabrikRun:
    """Solve one target with FABRIK from the pose of ``q0`` and count its moves.

    Args:
        link_lengths: Shape ``(n,)``.
        q0: Start angles [rad], shape ``(n,)``.
        target: Shape ``(2,)``.
        max_step: Max step of one joint per move [rad], for the move count.
        error_limit: FABRIK's tolerance.
        max_cycles: The cycle cap of the moves (:func:`execute_moves`); ``None``: no cap.
        max_iterations: Iteration cap, >= 1.

    Returns:
        A :class:`FabrikRun`.

    Raises:
        ValueError: If ``max_iterations`` is not an integer >= 1.
    """
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer)):
        raise ValueError(f"max_iterations must be an integer >= 1, got {max_iterations!r}")
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be an integer >= 1, got {max_iterations!r}")
    lengths = np.ascontiguousarray(link_lengths, dtype=np.float64)
    start_q = np.asarray(q0, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    positions = forward_kinematics(start_q, lengths)
    px = np.ascontiguousarray(positions[:, 0])
    py = np.ascontiguousarray(positions[:, 1])
    _ensure_compiled()
    start = time.perf_counter()
    iterations, converged = fabrik_kernel(
        lengths, px, py, float(t[0]), float(t[1]), float(error_limit), int(max_iterations)
    )
    theta = np.arctan2(np.diff(py), np.diff(px))
    q = wrap_angle(np.diff(theta, prepend=0.0))
    elapsed = time.perf_counter() - start
    if max_cycles is None:
        cycles, position_updates = moves_to(start_q, q, max_step)
    else:
        q, cycles, position_updates = execute_moves(start_q, q, max_step, max_cycles)
    return FabrikRun(
        q=q,
        iterations=int(iterations),
        max_iterations=int(max_iterations),
        converged=bool(converged),
        cycles=cycles,
        joint_updates=cycles,
        position_updates=position_updates,
        time_s=elapsed,
    )
