"""The two-joint comparator: an exact two-link plan executed under the step limit.

Only the base joint ``0`` and one other joint ``k`` turn; every other joint ends straight
(``q_j = 0``). The chain is then a two-link arm: segment A (links ``0..k-1``, length
``a = l_0 + ... + l_{k-1}``) and segment B (links ``k..n-1``, length ``b = L - a``), which
reaches exactly the annulus ``|a - b| <= |t| <= a + b = L``.

**Choice of the second joint.** ``k`` is the joint that balances the two segments, the one
minimising ``|a - b|``: that makes the inner hole ``|t| < |a - b|`` as small as the chain allows
(none at all for an even number of equal links, radius one link for an odd number; then both
balanced joints are tried). Of the candidate joints and the two elbow solutions
``q_k = +-acos((|t|^2 - a^2 - b^2) / (2 a b))`` the plan with the fewest cycles is taken.

**Executing the plan** from ``q0`` (in CCD's joint order, stopping at the cycle cap like every
method): each joint is turned from ``q0_j`` to its planned angle in single-joint moves of at
most the max step, ``cycles = sum_j ceil(|wrap(plan_j - q0_j)| /
max_step)`` (:func:`baselines.fabrik.moves_to`), which includes straightening the other joints
when ``q0`` is not straight; position updates follow the paper's cost model. From the straight
chain it is two joints' worth of moves, a near-optimal count to set CCD's and iCCD's against.
Outside the two-link annulus the plan stretches the chain towards the target (``|t| > L``) or
folds it (``|t| < |a - b|``) and is reported as not reached.
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from baselines.fabrik import execute_moves, moves_to
from chain_env.kinematics import FloatArray, end_point, wrap_angle

__all__ = ["TwoJointPlan", "balanced_joints", "plan_two_joint"]


class TwoJointPlan(NamedTuple):
    """The outcome of :func:`plan_two_joint`.

    Attributes:
        q: Planned final angles [rad] in ``(-pi, pi]``.
        second_joint: The joint ``k`` that turns with the base (``None`` for one link).
        elbow: ``"ccw"`` (``q_k > 0``), ``"cw"`` (``q_k < 0``), ``"straight"``/``"folded"``
            where the target is outside the two-link annulus (or on its boundary), or
            ``"start"`` where the start was already within the error limit.
        cycles: Single-joint moves from ``q0`` to ``q``.
        joint_updates: Equal to ``cycles``.
        position_updates: ``sum (n - i)`` over the moves.
        time_s: Wall time of the planning [s].
    """

    q: FloatArray
    second_joint: int | None
    elbow: str
    cycles: int
    joint_updates: int
    position_updates: int
    time_s: float


def balanced_joints(link_lengths: npt.ArrayLike) -> list[int]:
    """The joints ``k`` in ``1..n-1`` that minimise ``|a_k - b_k|`` (one or two of them).

    >>> balanced_joints([1.0] * 10), balanced_joints([1.0] * 5), balanced_joints([3.0, 1.0, 1.0])
    ([5], [2, 3], [1])
    """
    lengths = np.asarray(link_lengths, dtype=np.float64)
    n = lengths.shape[0]
    if n < 2:
        return []
    total = float(lengths.sum())
    a = np.cumsum(lengths)[:-1]  # a[k - 1] = length of links 0..k-1
    imbalance = np.abs(2.0 * a - total)
    best = float(imbalance.min())
    # Equal links give exact ties up to rounding; a relative tolerance keeps both candidates.
    return [int(k) + 1 for k in np.flatnonzero(imbalance <= best + 1e-12 * total)]


def _candidates(
    a: float, b: float, base: float, tx: float, ty: float
) -> list[tuple[float, float, str]]:
    """``(q_0, q_k, elbow)`` solutions of the two-link arm ``a, b`` for the target ``t``."""
    r = math.hypot(tx, ty)
    heading = math.atan2(ty, tx)
    if r >= a + b:
        return [(heading, 0.0, "straight")]
    if r <= abs(a - b):
        # Folded: the end lies |a - b| from the base, on the side of the longer segment.
        if r == 0.0:
            return [(base, math.pi, "folded")]
        return [(heading if a >= b else heading + math.pi, math.pi, "folded")]
    cos_k = min(1.0, max(-1.0, (r * r - a * a - b * b) / (2.0 * a * b)))
    out = []
    for sign, elbow in ((1.0, "ccw"), (-1.0, "cw")):
        q_k = sign * math.acos(cos_k)
        q_0 = heading - math.atan2(b * math.sin(q_k), a + b * math.cos(q_k))
        out.append((q_0, q_k, elbow))
    return out


def plan_two_joint(
    link_lengths: npt.ArrayLike,
    q0: npt.ArrayLike,
    target: npt.ArrayLike,
    max_step: float,
    error_limit: float | None = None,
    max_cycles: int | None = None,
) -> TwoJointPlan:
    """Plan the two-joint solution for ``target`` from ``q0`` and count its moves.

    Args:
        link_lengths: Shape ``(n,)``.
        q0: Start angles [rad], shape ``(n,)``.
        target: Shape ``(2,)``.
        max_step: Max step of one joint per move [rad].
        error_limit: If given and the start is already within it, the plan is to stay (0
            cycles, elbow ``"start"``), as every solver checks the error before its first cycle.
        max_cycles: If given, the plan's moves stop at this cap (in CCD's joint order,
            :func:`baselines.fabrik.execute_moves`), and ``q`` is where they stopped.

    Returns:
        The plan with the fewest cycles (see the module docstring).
    """
    lengths = np.asarray(link_lengths, dtype=np.float64)
    start_q = np.asarray(q0, dtype=np.float64)
    tx, ty = (float(v) for v in np.asarray(target, dtype=np.float64))
    n = lengths.shape[0]
    clock = time.perf_counter()
    plans: list[tuple[int, int, FloatArray, int | None, str]] = []
    start_error = math.hypot(*(end_point(start_q, lengths) - (tx, ty)))
    if error_limit is not None and start_error < error_limit:
        joints = balanced_joints(lengths)
        plans.append((0, 0, start_q.copy(), joints[0] if joints else None, "start"))
    elif n == 1:
        q = np.array([math.atan2(ty, tx)])
        plans.append((*moves_to(start_q, q, max_step), q, None, "straight"))
    else:
        total = float(lengths.sum())
        for k in balanced_joints(lengths):
            a = float(lengths[:k].sum())
            for q_0, q_k, elbow in _candidates(a, total - a, float(start_q[0]), tx, ty):
                q = np.zeros(n)
                q[0] = q_0
                q[k] = q_k
                plans.append((*moves_to(start_q, q, max_step), q, k, elbow))
    # Fewest cycles; the first candidate (smaller k, "ccw") wins a tie.
    cycles, position_updates, q, k, elbow = min(plans, key=lambda plan: plan[0])
    if max_cycles is not None and cycles > max_cycles:
        q, cycles, position_updates = execute_moves(start_q, q, max_step, max_cycles)
    elapsed = time.perf_counter() - clock
    return TwoJointPlan(
        q=wrap_angle(q),
        second_joint=k,
        elbow=elbow,
        cycles=cycles,
        joint_updates=cycles,
        position_updates=position_updates,
        time_s=elapsed,
    )
