"""What every solve reports: :class:`SolveResult`, the shape metrics and the paper's cost model.

``docs/semantics.md``, "What every solve reports": cycles, reached, final error, wall time,
joint updates, the paper's position updates ``sum over cycles of (n - i)`` and the shape of the
chain after the solve (total absolute bend ``sum |q_i|`` for ``i >= 1``, the largest ``|q_i|``
and the number of crossing pairs of non-adjacent links).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
import numpy.typing as npt

from baselines.kernels import pairwise_sum
from chain_env.constants import DEFAULT_ERROR_LIMIT
from chain_env.kinematics import FloatArray

__all__ = [
    "ShapeMetrics",
    "SolveResult",
    "position_updates_for",
    "shape_metrics",
    "shape_metrics_batch",
]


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
    """Shape metrics of the configuration ``q`` (shape ``(n,)``), compiled.

    The crossings are :func:`chain_env.kinematics.count_link_crossings`'s (the definition, in
    numpy), counted by a compiled pass over the same pairs: O(n^2), about 10 µs at n = 100.

    The base angle ``q_0`` only orients the chain, so it is left out of the bends, which are
    ``|wrap(-q_i)|``: ``|wrap(q_i)|`` with the rounding of the bends published by 0.1.0 (its wrap
    had the opposite convention), so that results stay identical to the last bit.
    """
    angles = np.asarray(q, dtype=np.float64)
    if angles.ndim != 1:
        raise ValueError(f"q must have shape (n,), got shape {angles.shape}")
    lengths = np.ones(angles.shape[0]) if link_lengths is None else link_lengths
    total, largest, crossings = shape_metrics_batch(angles[None, :], lengths)
    return ShapeMetrics(
        total_bend=float(total[0]), max_bend=float(largest[0]), crossings=int(crossings[0])
    )


def shape_metrics_batch(
    q: npt.ArrayLike, link_lengths: npt.ArrayLike
) -> tuple[FloatArray, FloatArray, npt.NDArray[np.int64]]:
    """:func:`shape_metrics` of every row of ``q`` (shape ``(N, n)``), in one compiled pass.

    Bit for bit the values of :func:`shape_metrics` row by row (the same operations in the
    same order, numpy's pairwise sum included; a test pins it).

    Returns:
        ``(total_bend, max_bend, crossings)``, each of shape ``(N,)``.
    """
    angles = np.ascontiguousarray(q, dtype=np.float64)
    lengths = np.ascontiguousarray(link_lengths, dtype=np.float64)
    if angles.ndim != 2 or lengths.shape != (angles.shape[1],):
        raise ValueError(
            f"q must have shape (N, n) and link_lengths (n,), got {angles.shape} and "
            f"{lengths.shape}"
        )
    rows = angles.shape[0]
    total = np.empty(rows)
    largest = np.empty(rows)
    crossings = np.empty(rows, dtype=np.int64)
    # Read-only views whatever the caller's arrays (the solvers' are read-only): numba compiles
    # one signature per writability, and the cache then holds the one every call uses.
    _shape_rows(_read_only(angles), _read_only(lengths), total, largest, crossings)
    return total, largest, crossings


def _read_only(array: FloatArray) -> FloatArray:
    view = array.view()
    view.flags.writeable = False
    return view


@numba.njit(cache=True, nogil=True)
def _shape_rows(
    q: FloatArray,
    lengths: FloatArray,
    total: FloatArray,
    largest: FloatArray,
    crossings: npt.NDArray[np.int64],
) -> None:  # pragma: no cover - compiled
    rows, n = q.shape
    bends = np.empty(max(n - 1, 0))
    px = np.zeros(n + 1)
    py = np.zeros(n + 1)
    for r in range(rows):
        top = 0.0
        for i in range(1, n):
            bend = abs(math.pi - (math.pi - (-q[r, i])) % (2.0 * math.pi))
            bends[i - 1] = bend
            top = max(top, bend)
        total[r] = pairwise_sum(bends)
        largest[r] = top
        theta = 0.0
        for i in range(n):
            theta = q[r, i] if i == 0 else theta + q[r, i]
            px[i + 1] = px[i] + lengths[i] * math.cos(theta)
            py[i + 1] = py[i] + lengths[i] * math.sin(theta)
        crossings[r] = _link_crossings(px, py)


@numba.njit(cache=True, nogil=True)
def _link_crossings(px: FloatArray, py: FloatArray) -> int:  # pragma: no cover - compiled
    """:func:`chain_env.kinematics.count_link_crossings` of the joints ``(px, py)``, compiled.

    The same test on the same pairs (non-adjacent links whose end points lie strictly, beyond
    ``eps = 1e-12 (max |p| + 1)``, on opposite sides of each other), with each orientation
    ``(x - o) x (y - o)`` written out as numpy computes it, so the counts are equal.
    """
    n = px.shape[0] - 1
    scale = 0.0
    for k in range(n + 1):
        scale = max(scale, abs(px[k]), abs(py[k]))
    eps = 1e-12 * (scale + 1.0)
    count = 0
    for i in range(n):
        ax, ay, bx, by = px[i], py[i], px[i + 1], py[i + 1]
        for j in range(i + 2, n):
            cx, cy, dx, dy = px[j], py[j], px[j + 1], py[j + 1]
            d1 = (dx - cx) * (ay - cy) - (dy - cy) * (ax - cx)
            d2 = (dx - cx) * (by - cy) - (dy - cy) * (bx - cx)
            if not ((d1 > eps and d2 < -eps) or (d1 < -eps and d2 > eps)):
                continue
            d3 = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
            d4 = (bx - ax) * (dy - ay) - (by - ay) * (dx - ax)
            if (d3 > eps and d4 < -eps) or (d3 < -eps and d4 > eps):
                count += 1
    return count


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
        error_limit: The limit the solve ran to.
        max_cycles: The cap per solve (per waypoint on a path).
        waypoints: Number of targets solved in sequence (1 for a point).
        waypoints_reached: How many of them were reached before the solve stopped.
        extra: Method-specific counters (e.g. FABRIK iterations), JSON-friendly values.
        link_lengths: The solved chain's link lengths (``None``: unit links), for the shape.

    The shape metrics :attr:`total_bend`, :attr:`max_bend` and :attr:`crossings` are
    properties, computed once on first access (:attr:`shape`).
    """

    method: str
    reached: bool
    cycles: int
    final_error: float
    q: FloatArray
    joint_updates: int
    position_updates: int
    time_s: float
    error_limit: float = DEFAULT_ERROR_LIMIT
    max_cycles: int = 0
    waypoints: int = 1
    waypoints_reached: int = 0
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)
    link_lengths: FloatArray | None = dataclasses.field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        q = self.q
        # A solver hands over a fresh array it no longer touches; anything else is copied.
        if not (type(q) is np.ndarray and q.dtype == np.float64 and q.ndim == 1):
            q = np.array(q, dtype=np.float64)
            object.__setattr__(self, "q", q)
        q.setflags(write=False)

    @classmethod
    def of_one_target(
        cls,
        method: str,
        reached: bool,
        cycles: int,
        final_error: float,
        q: FloatArray,
        joint_updates: int,
        position_updates: int,
        time_s: float,
        error_limit: float,
        max_cycles: int,
        extra: dict[str, Any],
        link_lengths: FloatArray | None,
    ) -> SolveResult:
        """The result of a one-target solve, from a solver's own values (no checks, no copy).

        The fast constructor of :func:`baselines.solve.solve`: ``q`` must be a fresh float64
        array of shape ``(n,)`` that the caller no longer uses (it is made read-only, not
        copied). The fields are those ``__init__`` would set, with ``waypoints = 1``.
        """
        result = object.__new__(cls)
        q.setflags(write=False)
        # A frozen dataclass's __init__ sets its fields one object.__setattr__ at a time, a
        # third of a short solve's cost; its instances keep them in __dict__ all the same.
        result.__dict__.update(
            method=method,
            reached=reached,
            cycles=cycles,
            final_error=final_error,
            q=q,
            joint_updates=joint_updates,
            position_updates=position_updates,
            time_s=time_s,
            error_limit=error_limit,
            max_cycles=max_cycles,
            waypoints=1,
            waypoints_reached=int(reached),
            extra=extra,
            link_lengths=link_lengths,
        )
        return result

    @functools.cached_property
    def shape(self) -> ShapeMetrics:
        """The final shape (:func:`shape_metrics` of ``q``), computed on first access.

        A caller who wants only cycles does not pay for the O(n^2) crossing count.
        """
        return shape_metrics(self.q, self.link_lengths)

    @property
    def total_bend(self) -> float:
        """See :class:`ShapeMetrics` (computed on first access, with :attr:`shape`)."""
        return self.shape.total_bend

    @property
    def max_bend(self) -> float:
        """See :class:`ShapeMetrics` (computed on first access, with :attr:`shape`)."""
        return self.shape.max_bend

    @property
    def crossings(self) -> int:
        """See :class:`ShapeMetrics` (computed on first access, with :attr:`shape`)."""
        return self.shape.crossings

    @property
    def n_links(self) -> int:
        """Number of links of the solved chain."""
        return int(self.q.shape[0])

    def as_row(self) -> dict[str, Any]:
        """The scalar fields as a flat dict (one CSV row), without ``q`` and ``extra``."""
        row = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        del row["q"], row["extra"], row["link_lengths"]
        row["total_bend"] = self.total_bend
        row["max_bend"] = self.max_bend
        row["crossings"] = self.crossings
        row["n_links"] = self.n_links
        return row
