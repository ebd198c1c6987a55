"""What every solve reports: :class:`SolveResult`, the shape metrics and the paper's cost model.

``docs/semantics.md``, "What every solve reports": cycles, reached, final error, wall time,
joint updates, the paper's position updates ``sum over cycles of (n - i)`` and the shape of the
chain after the solve (total absolute bend ``sum |q_i|`` for ``i >= 1``, the largest ``|q_i|``
and the number of crossing pairs of non-adjacent links).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from chain_env.constants import DEFAULT_ERROR_LIMIT
from chain_env.kinematics import FloatArray, count_link_crossings, forward_kinematics, wrap_angle

__all__ = ["ShapeMetrics", "SolveResult", "position_updates_for", "shape_metrics"]


@dataclass(frozen=True)
class ShapeMetrics:
    """The chain's shape after a solve (paper section 4, "twist").

    Attributes:
        total_bend: ``sum |q_i|`` over ``i >= 1`` [rad], angles wrapped to ``(-pi, pi]``.
        max_bend: The largest ``|q_i|`` over ``i >= 1`` [rad] (0 for one link).
        crossings: Pairs of non-adjacent links that cross.
    """

    total_bend: float
    max_bend: float
    crossings: int


def shape_metrics(q: npt.ArrayLike, link_lengths: npt.ArrayLike | None = None) -> ShapeMetrics:
    """Shape metrics of the configuration ``q`` (shape ``(n,)``).

    The base angle ``q_0`` only orients the chain, so it is left out of the bends.
    """
    angles = np.asarray(q, dtype=np.float64)
    # |wrap(-q)| is |wrap(q)|; of the two roundings this is the one of the bends published by
    # 0.1.0 (its wrap had the opposite convention), so results stay identical to the last bit.
    bends = np.abs(wrap_angle(-angles[1:]))
    return ShapeMetrics(
        total_bend=float(bends.sum()),
        max_bend=float(bends.max()) if bends.size else 0.0,
        crossings=count_link_crossings(forward_kinematics(angles, link_lengths)),
    )


def position_updates_for(joints: npt.ArrayLike, n_links: int) -> int:
    """The paper's cost model for a sequence of updated joints: ``sum (n - i)``.

    After updating joint ``i`` the paper recomputes the positions of joints ``i+1 .. n``.

    >>> position_updates_for([2, 1, 0], 3)
    6
    """
    joints = np.asarray(joints, dtype=np.int64)
    return int((n_links - joints).sum())


@dataclass(frozen=True)
class SolveResult:
    """The outcome of one solve (one target, or one whole path).

    Attributes:
        method: ``"ccd"``, ``"iccd"``, ``"jt"``, ``"dls"``, ``"fabrik"`` or ``"two_joint"``.
        reached: ``final_error < error_limit``; ``False`` when the cycle cap was hit.
        cycles: Single-joint updates (CCD, iCCD) or steps (JT, DLS); summed over waypoints.
        final_error: ``|p_n - t|`` at the end, recomputed by forward kinematics.
        q: Final joint angles [rad], shape ``(n,)`` (read-only).
        joint_updates: Joints moved, counting each joint a multi-joint step moves.
        position_updates: The paper's cost model ``sum (n - i)`` over single-joint updates.
        time_s: Wall time of the solve [s].
        total_bend: See :class:`ShapeMetrics`.
        max_bend: See :class:`ShapeMetrics`.
        crossings: See :class:`ShapeMetrics`.
        error_limit: The limit the solve ran to.
        max_cycles: The cap per solve (per waypoint on a path).
        waypoints: Number of targets solved in sequence (1 for a point).
        waypoints_reached: How many of them were reached before the solve stopped.
        extra: Method-specific counters (e.g. FABRIK iterations), JSON-friendly values.
    """

    method: str
    reached: bool
    cycles: int
    final_error: float
    q: FloatArray
    joint_updates: int
    position_updates: int
    time_s: float
    total_bend: float
    max_bend: float
    crossings: int
    error_limit: float = DEFAULT_ERROR_LIMIT
    max_cycles: int = 0
    waypoints: int = 1
    waypoints_reached: int = 0
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        q = np.array(self.q, dtype=np.float64)
        q.setflags(write=False)
        object.__setattr__(self, "q", q)

    @property
    def n_links(self) -> int:
        """Number of links of the solved chain."""
        return int(self.q.shape[0])

    def as_row(self) -> dict[str, Any]:
        """The scalar fields as a flat dict (one CSV row), without ``q`` and ``extra``."""
        row = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        del row["q"], row["extra"]
        row["n_links"] = self.n_links
        return row
