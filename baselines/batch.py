"""Many targets in one call: :func:`solve_batch` and its :class:`BatchResult`.

Row ``k`` of a batch is exactly the solve of ``solve(method, n_links, targets[k], ...)``: the
same cycles, reached flag, position and joint updates, final error and ``q``, bit for bit.
Only ``time_s`` differs (one wall time for the whole batch).

* ``"ccd"`` and ``"iccd"`` run in a compiled kernel that solves several rows per thread side
  by side in SIMD lanes, each row with the cycles of the one-solve kernel of ``solve``
  (:func:`baselines.lanes.solve_cyclic_lanes`), on ``workers`` Python threads (the kernel
  releases the GIL); then numpy's ``arctan2`` of the final joints and every row's final error
  in numpy (:func:`baselines.kernels.end_errors`, ``solve``'s too).
* ``"learned"`` runs the learned policy's env episodes in the compiled kernel of
  :func:`baselines.solve.solve` (:mod:`baselines.learned_solve`), one row after another on
  each of ``workers`` threads.
* The other methods (``"jt"``, ``"dls"``, ``"fabrik"``, ``"two_joint"``) loop over the solver
  of :func:`baselines.solve.solve` in this thread.

Input is validated as :func:`~baselines.solve.solve` validates it (the chain's settings through
:class:`~chain_env.config.ChainConfig`, the arrays through
:func:`~chain_env.arrays.real_array`, the env's rule: real numbers only); a malformed target
row, start or ``workers`` raises ``ValueError`` naming it (the first bad rows, never the whole
input). Targets outside the reachable annulus are solved anyway, reported as not reached
(unless the end point gets within the limit), with one warning for the batch. A batch whose
arrays would exceed :data:`~chain_env.constants.MAX_ARRAY_BYTES` (16 GiB, estimated from ``N``
and ``n`` before anything is allocated) is refused with a ``ValueError`` naming the sizes.

Threads: :func:`solve_batch` may be called from several Python threads at once; no numba
threading layer is involved (the rows' threads are plain Python threads).

>>> import numpy as np
>>> from baselines.solve import solve
>>> batch = solve_batch("ccd", 10, np.array([[0.0, 5.0], [3.0, 4.0]]), 10.0)
>>> len(batch), batch.reached.tolist(), batch[0].cycles == solve("ccd", 10, (0.0, 5.0), 10).cycles
(2, [True, True], True)
"""

from __future__ import annotations

import dataclasses
import functools
import time
import types
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from baselines.cores import check_workers, run_threads
from baselines.kernels import end_errors
from baselines.lanes import lane_work, solve_cyclic_lanes
from baselines.learned import LearnedPolicy
from baselines.learned_solve import policy_for, solve_learned
from baselines.result import ShapeMetrics, SolveResult, shape_metrics_batch
from baselines.solve import (
    _check_method,
    _solve_sequence,
)
from baselines.solve_inputs import chain_of, finite_rows, real_rows, rows_text
from chain_env.arrays import short_repr
from chain_env.constants import DEFAULT_ERROR_LIMIT, MAX_ARRAY_BYTES
from chain_env.kinematics import FloatArray
from chain_env.task import REACH_RTOL, reach_limits

__all__ = ["COMPILED_METHODS", "BatchResult", "solve_batch"]

COMPILED_METHODS: tuple[str, ...] = ("ccd", "iccd")
"""The methods :func:`solve_batch` runs in SIMD lanes (``"learned"``: compiled, row by row)."""

IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

# Marks a row whose solve did not report an ``extra`` key that other rows report.
_MISSING = object()
# About what a looped method's SolveResult of one row holds besides its q (measured).
_RESULT_BYTES = 768


def _readonly(array: npt.ArrayLike, dtype: npt.DTypeLike) -> np.ndarray:
    out = np.array(array, dtype=dtype)
    out.setflags(write=False)
    return out


def _shape_arrays(q: FloatArray, lengths: FloatArray) -> tuple[FloatArray, FloatArray, IntArray]:
    """``(total_bend, max_bend, crossings)`` of every row of ``q`` (shape ``(N, n)``)."""
    total, largest, crossings = shape_metrics_batch(q, lengths)
    return (
        _readonly(total, np.float64),
        _readonly(largest, np.float64),
        _readonly(crossings, np.int64),
    )


@dataclass(frozen=True, eq=False)
class BatchResult:
    """The outcome of :func:`solve_batch`: one row per target, every field an array.

    Row ``k`` is what :func:`~baselines.solve.solve` reports for ``targets[k]`` (see
    :class:`~baselines.result.SolveResult` for each field's meaning); ``result[k]`` builds that
    :class:`~baselines.result.SolveResult`. The arrays are read-only. The shape metrics
    (``total_bend``, ``max_bend``, ``crossings``) are computed on first access.

    Attributes:
        method: The method every row was solved with.
        reached: ``final_error < error_limit``, shape ``(N,)``.
        cycles: Cycles (steps) of each row, shape ``(N,)``.
        final_error: ``|p_n - t|`` recomputed by forward kinematics of ``q``, shape ``(N,)``.
        q: Final joint angles [rad] in ``(-pi, pi]``, shape ``(N, n)``.
        joint_updates: Shape ``(N,)``.
        position_updates: The paper's cost model ``sum (n - i)``, shape ``(N,)``.
        time_s: Wall time of the whole batch's solving [s]: the compiled call of the kernels
            (CCD, iCCD: like ``solve``'s, without the wrap and the final error), or the sum
            of the rows' solver times (the other methods); without validation and shape
            metrics.
        targets: The targets, shape ``(N, 2)``.
        link_lengths: The chain's link lengths, shape ``(n,)``.
        error_limit: The limit every row ran to.
        max_cycles: The cap of every row.
        extra: The method's per-row counters of ``SolveResult.extra`` (``joint_moves`` for CCD
            and iCCD) in a read-only mapping, one read-only array of shape ``(N,)`` per key
            (``dtype=object`` where the values' types are mixed).
    """

    method: str
    reached: BoolArray
    cycles: IntArray
    final_error: FloatArray
    q: FloatArray
    joint_updates: IntArray
    position_updates: IntArray
    time_s: float
    targets: FloatArray
    link_lengths: FloatArray
    error_limit: float = DEFAULT_ERROR_LIMIT
    max_cycles: int = 0
    extra: Mapping[str, np.ndarray] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        fields: dict[str, Any] = {
            "reached": _readonly(self.reached, np.bool_),
            "cycles": _readonly(self.cycles, np.int64),
            "final_error": _readonly(self.final_error, np.float64),
            "q": _readonly(self.q, np.float64),
            "joint_updates": _readonly(self.joint_updates, np.int64),
            "position_updates": _readonly(self.position_updates, np.int64),
            "targets": _readonly(self.targets, np.float64),
            "link_lengths": _readonly(self.link_lengths, np.float64),
        }
        extra = {}
        for key, values in self.extra.items():
            array = np.asarray(values)
            extra[key] = _readonly(array, array.dtype)
        fields["extra"] = types.MappingProxyType(extra)
        rows = fields["targets"].shape[0]
        n = fields["link_lengths"].shape[0]
        if fields["targets"].shape != (rows, 2) or fields["q"].shape != (rows, n):
            raise ValueError(
                f"targets {fields['targets'].shape} and q {fields['q'].shape} must have shapes "
                f"(N, 2) and (N, {n})"
            )
        for name, value in fields.items():
            if name in ("q", "targets", "link_lengths", "extra"):
                continue
            if value.shape != (rows,):
                raise ValueError(f"{name} must have shape ({rows},), got {value.shape}")
        for key, value in extra.items():
            if value.shape != (rows,):
                raise ValueError(f"extra[{key!r}] must have shape ({rows},), got {value.shape}")
        for name, value in fields.items():
            object.__setattr__(self, name, value)

    def __len__(self) -> int:
        return int(self.targets.shape[0])

    @property
    def n_links(self) -> int:
        """Number of links of the solved chain."""
        return int(self.link_lengths.shape[0])

    @functools.cached_property
    def _shape(self) -> tuple[FloatArray, FloatArray, IntArray]:
        return _shape_arrays(self.q, self.link_lengths)

    @property
    def total_bend(self) -> FloatArray:
        """``sum |q_i|`` over ``i >= 1`` of every row [rad] (computed on first access)."""
        return self._shape[0]

    @property
    def max_bend(self) -> FloatArray:
        """The largest ``|q_i|`` over ``i >= 1`` of every row [rad] (computed on first access)."""
        return self._shape[1]

    @property
    def crossings(self) -> IntArray:
        """Crossing pairs of non-adjacent links of every row (computed on first access)."""
        return self._shape[2]

    def __getitem__(self, k: int) -> SolveResult:
        """Row ``k`` as the :class:`~baselines.result.SolveResult` that ``solve`` gives.

        Everything equals the single solve of ``targets[k]`` except ``time_s``, which is the
        batch's mean time per row, ``time_s / N``.

        Raises:
            IndexError: If ``k`` is out of range.
            TypeError: If ``k`` is not an integer.
        """
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
            raise TypeError(f"a BatchResult is indexed by an integer row, got {k!r}")
        rows = len(self)
        if not -rows <= k < rows:
            raise IndexError(f"row {k} out of range for a batch of {rows}")
        k = int(k) % rows
        extra: dict[str, Any] = {}
        for key, values in self.extra.items():
            value = values[k]
            if value is _MISSING:
                continue
            extra[key] = value.item() if isinstance(value, np.generic) else value
        row = SolveResult.of_one_target(
            self.method,
            bool(self.reached[k]),
            int(self.cycles[k]),
            float(self.final_error[k]),
            self.q[k].copy(),
            int(self.joint_updates[k]),
            int(self.position_updates[k]),
            self.time_s / rows,
            self.error_limit,
            self.max_cycles,
            extra,
            self.link_lengths,
        )
        if "_shape" in self.__dict__:  # computed for the batch already: the row's are known
            total, largest, crossings = self._shape
            row.__dict__["shape"] = ShapeMetrics(
                total_bend=float(total[k]), max_bend=float(largest[k]), crossings=int(crossings[k])
            )
        return row

    def as_rows(self) -> list[dict[str, Any]]:
        """One flat dict per row: ``self[k].as_row()`` with ``target_x`` and ``target_y``."""
        self._shape  # noqa: B018 - the shape metrics of all rows in one pass
        rows = []
        for k in range(len(self)):
            row = self[k].as_row()
            row["target_x"] = float(self.targets[k, 0])
            row["target_y"] = float(self.targets[k, 1])
            rows.append(row)
        return rows


# ---------------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------------


def _check_targets(targets: object) -> FloatArray:
    points = real_rows(targets, "targets", "an (N, 2) array of points")
    if points.ndim != 2 or points.shape[1] != 2 or points.shape[0] < 1:
        raise ValueError(
            f"targets must have shape (N, 2) with N >= 1, got shape {points.shape}"
            + (" (one target: use solve, or targets[None])" if points.shape == (2,) else "")
        )
    finite_rows(points, "targets")
    return np.ascontiguousarray(points)


def _check_starts(q0: object, rows: int, n: int) -> FloatArray:
    """Start angles of every row, shape ``(rows, n)`` (C-contiguous, a fresh array)."""
    if q0 is None:
        return np.zeros((rows, n))
    starts = real_rows(q0, "q0", f"({n},) or ({rows}, {n}) angles")
    if starts.shape == (n,):
        if not np.isfinite(starts).all():
            raise ValueError(f"q0 must be finite, got {short_repr(starts.tolist())}")
        # A copy: a broadcast of one row to one row would be a read-only view, and numba would
        # compile a second signature of the kernel for it.
        return np.array(np.broadcast_to(starts, (rows, n)))
    if starts.shape != (rows, n):
        raise ValueError(
            f"q0 must have shape ({n},) (one start) or ({rows}, {n}) (one per target), got "
            f"shape {starts.shape}"
        )
    finite_rows(starts, "q0", show=False)
    return np.ascontiguousarray(starts)


def _check_memory(rows: int, n: int, compiled: bool) -> None:
    """Refuse a batch whose arrays would exceed :data:`~chain_env.constants.MAX_ARRAY_BYTES`.

    The estimate, from the sizes before anything is allocated, is the peak of the arrays a
    batch holds at once, measured (``tracemalloc``): five ``(N, n)`` float64 arrays (the starts,
    the final joints' cos and sin, ``q`` and the result's read-only copy) and about 16 float64
    per row (the targets and their copies, the counters, the errors); the looped methods hold a
    :class:`~baselines.result.SolveResult` per row too (about 700 bytes).
    """
    per_row = 8 * (5 * n + 16) + (0 if compiled else _RESULT_BYTES)
    needed = rows * per_row
    if needed > MAX_ARRAY_BYTES:
        raise ValueError(
            f"a batch of N={rows} targets with n_links={n} would take about {needed:,} bytes "
            f"({per_row:,} a row), over the bound of {MAX_ARRAY_BYTES:,} "
            f"(chain_env.constants.MAX_ARRAY_BYTES): split the targets into batches of at most "
            f"{max(1, MAX_ARRAY_BYTES // per_row):,}"
        )


def _warn_unreachable(points: FloatArray, lengths: FloatArray) -> None:
    # The test of chain_env.task.check_reachable, on every row at once.
    r_min, r_max = reach_limits(lengths)
    radius = np.hypot(points[:, 0], points[:, 1])
    outside = np.flatnonzero(
        (radius > r_max * (1.0 + REACH_RTOL)) | (radius < r_min * (1.0 - REACH_RTOL))
    )
    if outside.size:
        warnings.warn(
            f"{outside.size} of {points.shape[0]} targets (row(s) {rows_text(outside)}) are "
            f"outside the reachable region {r_min:g} <= |t| <= {r_max:g}; solving anyway: they "
            "are reported as not reached unless the end point gets within error_limit",
            stacklevel=3,
        )


# ---------------------------------------------------------------------------------------------
# The compiled batch (CCD, iCCD)
# ---------------------------------------------------------------------------------------------


def _solve_cyclic(
    method: str,
    lengths: FloatArray,
    constants: tuple[float, float, bool, float, int],
    starts: FloatArray,
    points: FloatArray,
    error_limit: float,
    max_cycles: int,
    workers: int,
) -> BatchResult:
    """CCD or iCCD on every row, each as :func:`baselines.solve.solve` does it for one."""
    rows, n = starts.shape
    zc = np.empty((rows, n))
    zs = np.empty((rows, n))
    cycles = np.zeros(rows, dtype=np.int64)
    position_updates = np.zeros(rows, dtype=np.int64)
    moves = np.zeros(rows, dtype=np.int64)
    # A read-only copy: one compiled signature, that of solve's kernels and of precompile
    # (a writable array is another type, which numba would compile besides).
    lengths_arg = np.array(lengths, dtype=np.float64)
    lengths_arg.flags.writeable = False
    # More threads than rows would only wait for each other.
    threads = max(1, min(workers, rows))
    iccd = np.bool_(method == "iccd")
    args = [
        (lengths_arg, starts, points, *constants, iccd, zc, zs, cycles, position_updates, moves,
         np.int64(s), np.int64(threads), lane_work(n))
        for s in range(threads)
    ]  # fmt: skip
    clock = time.perf_counter()
    # Thread s takes the rows s, s + threads, ... (so that a batch whose hard targets come
    # together, sorted by radius say, still shares the work evenly); the kernel releases the
    # GIL, so plain Python threads run it side by side.
    run_threads(solve_cyclic_lanes, args)
    elapsed = time.perf_counter() - clock
    # As solve: numpy's atan2 (the C library's differs in the last bit), then the wrap and the
    # forward-kinematics error.
    q = np.arctan2(zs, zc)
    final_error = end_errors(q, lengths, points)
    return BatchResult(
        method=method,
        reached=final_error < error_limit,
        cycles=cycles,
        final_error=final_error,
        q=q,
        joint_updates=cycles,
        position_updates=position_updates,
        time_s=elapsed,
        targets=points,
        link_lengths=lengths,
        error_limit=error_limit,
        max_cycles=max_cycles,
        extra={"joint_moves": moves},
    )


# ---------------------------------------------------------------------------------------------
# The other methods: a loop over the solver of solve
# ---------------------------------------------------------------------------------------------


def _extra_array(values: list[Any]) -> np.ndarray:
    kinds = {type(v) for v in values}
    if len(kinds) == 1 and kinds <= {int, float, bool, str}:
        return np.array(values)
    out = np.empty(len(values), dtype=object)
    out[:] = values
    return out


def _solve_looped(
    method: str,
    lengths: FloatArray,
    starts: FloatArray,
    points: FloatArray,
    max_step: float,
    error_limit: float,
    max_cycles: int,
) -> BatchResult:
    results = [
        _solve_sequence(
            method, lengths, starts[k], points[k : k + 1], max_step, error_limit, max_cycles
        )
        for k in range(points.shape[0])
    ]
    keys: list[str] = []
    for r in results:
        keys.extend(key for key in r.extra if key not in keys)
    extra = {key: _extra_array([r.extra.get(key, _MISSING) for r in results]) for key in keys}
    return BatchResult(
        method=method,
        reached=[r.reached for r in results],
        cycles=[r.cycles for r in results],
        final_error=[r.final_error for r in results],
        q=np.stack([r.q for r in results]),
        joint_updates=[r.joint_updates for r in results],
        position_updates=[r.position_updates for r in results],
        time_s=float(sum(r.time_s for r in results)),
        targets=points,
        link_lengths=lengths,
        error_limit=error_limit,
        max_cycles=max_cycles,
        extra=extra,
    )


def solve_batch(
    method: str,
    n_links: int,
    targets: npt.ArrayLike,
    max_step_deg: float,
    *,
    error_limit: float = DEFAULT_ERROR_LIMIT,
    max_cycles: int | None = None,
    q0: npt.ArrayLike | None = None,
    link_lengths: npt.ArrayLike | None = None,
    workers: int | None = None,
    policy: LearnedPolicy | str | Path | None = None,
) -> BatchResult:
    """Solve every target of ``targets`` with ``method``: row ``k`` is ``solve`` of target k.

    ``"ccd"`` and ``"iccd"`` (:data:`COMPILED_METHODS`) run in one compiled call over
    ``workers`` threads; the other methods solve the rows one after another in this thread
    (``workers`` is then validated but unused). Row ``k`` equals
    ``solve(method, n_links, targets[k], max_step_deg, ...)`` with the same keywords and
    ``q0[k]`` (or the shared ``q0``), bit for bit, except ``time_s``.

    Args:
        method: One of :data:`baselines.solve.METHODS`.
        n_links: Number of links, >= 1.
        targets: ``(N, 2)`` points, ``N >= 1``, finite. Unreachable rows are solved (to the
            cap) and reported as not reached, with one warning for the whole batch.
        max_step_deg: Max step of one joint in one cycle [deg], > 0.
        error_limit: Reached means error ``< error_limit``; > 0.
        max_cycles: Cycle (step) cap of every row; ``None`` for ``10000 * n_links``.
        q0: Start angles [rad]: ``None`` for the straight chain, one start of shape
            ``(n_links,)`` for every row, or one per row, shape ``(N, n_links)``.
        link_lengths: ``None`` for unit links, a scalar, or ``n_links`` positive lengths.
        workers: Threads of the compiled call; ``None`` for every available core. More than the
            cores warns and is capped.
        policy: Method ``"learned"`` only, as in :func:`baselines.solve.solve`.

    Safe to call from several threads at once.

    Returns:
        A :class:`BatchResult` of ``N`` rows.

    Raises:
        ValueError: On an unknown method, a malformed argument (named in the message; a
            kind other than real numbers as in the env's actions) or a batch over
            :data:`~chain_env.constants.MAX_ARRAY_BYTES` (naming ``N``, ``n`` and the bytes).
    """
    if n_links is None or max_step_deg is None:
        raise ValueError("n_links and max_step_deg are required")
    name = _check_method(method, policy)
    # The validated chain and kernel constants of solve itself.
    chain = chain_of(n_links, max_step_deg, error_limit, max_cycles, link_lengths, None)
    lengths = chain.lengths
    points = _check_targets(targets)
    compiled = name in COMPILED_METHODS or name == "learned"
    _check_memory(points.shape[0], lengths.shape[0], compiled)
    starts = _check_starts(q0, points.shape[0], lengths.shape[0])
    threads = check_workers(workers)
    n = lengths.shape[0]
    acting = policy_for(policy, n, chain.max_step_deg) if name == "learned" else None
    _warn_unreachable(points, lengths)
    if acting is not None:
        rows = solve_learned(acting, lengths, starts, points, chain.error_limit, chain.cap, threads)
        return BatchResult(
            method=name,
            reached=rows.final_error < chain.error_limit,
            cycles=rows.cycles,
            final_error=rows.final_error,
            q=rows.q,
            joint_updates=rows.cycles,
            position_updates=rows.position_updates,
            time_s=rows.time_s,
            targets=points,
            link_lengths=lengths,
            error_limit=chain.error_limit,
            max_cycles=chain.cap,
            extra={"joint_moves": rows.joint_moves},
        )
    if name in COMPILED_METHODS:
        return _solve_cyclic(
            name, lengths, chain.kernel_constants, starts, points, chain.error_limit, chain.cap,
            threads,
        )  # fmt: skip
    return _solve_looped(
        name, lengths, starts, points, chain.max_step, chain.error_limit, chain.cap
    )
