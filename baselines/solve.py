"""One entry point for every solver: :func:`solve` (one target) and :func:`solve_path`.

Methods (:data:`METHODS`):

* ``"ccd"``, ``"iccd"``: the benchmark's cyclic solvers, in the compiled kernel of
  :mod:`baselines.kernels`.
* ``"jt"``, ``"dls"``: Jacobian transpose and damped least squares (:mod:`baselines.jacobian`);
  every step moves all joints, each by at most the max step.
* ``"fabrik"``: unconstrained FABRIK (:mod:`baselines.fabrik`), its pose turned into the
  single-joint moves that reach it under the step limit.
* ``"two_joint"``: the analytic two-joint plan of :mod:`baselines.two_joint`.
* ``"learned"``: the learned policy's env episode, compiled (:mod:`baselines.learned_solve`):
  the shipped policy for the max step, or the one given as ``policy``.

Semantics shared by all methods (``docs/semantics.md``, "A cycle" and "What every solve
reports"):

* The error is checked once before the first cycle: a start already within the limit takes 0
  cycles and is reached. After that it is checked after every cycle (step).
* The cap is ``max_cycles`` cycles (steps) per solve, per waypoint on a path, ``10000 * n``
  by default (:data:`chain_env.constants.MAX_CYCLES_PER_LINK`). Hitting it means not reached.
* ``final_error`` is recomputed by forward kinematics of the returned ``q``, and
  ``reached = final_error < error_limit`` always holds. (In the rare case where a solver's own
  running error was a rounding error under the limit while forward kinematics is not, the
  result honestly says not reached with fewer cycles than the cap.)
* The returned ``q`` is wrapped to ``(-pi, pi]``.
* ``time_s`` is the wall time of the solver proper (the compiled kernel, the FABRIK iterations,
  the two-joint plan), without input validation and the result's shape metrics; numba
  compilation is done before the clock starts.
* Unreachable targets are accepted (with a warning): the solve runs to its cap and reports
  ``reached=False`` (unless the end point gets within the limit of a target just out of reach).
  Only malformed input raises ``ValueError``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from baselines.kernels import cyclic_work, end_errors, run_cyclic, solve_cyclic
from baselines.learned import LearnedPolicy
from baselines.learned_solve import policy_for, solve_learned
from baselines.result import SolveResult
from baselines.solve_inputs import (
    Chain,
    chain_of,
    check_start,
    finite_rows,
    real_rows,
    target_of,
    warn_unreachable,
)
from chain_env import task
from chain_env.config import ChainConfig
from chain_env.constants import DEFAULT_PATH_SPACING
from chain_env.kinematics import FloatArray, end_point

__all__ = ["METHODS", "solve", "solve_path"]

METHODS: tuple[str, ...] = ("ccd", "iccd", "jt", "dls", "fabrik", "two_joint", "learned")

# Extra counters that describe a choice rather than count work: a path keeps the last
# waypoint's value instead of summing them.
_LAST_VALUE_KEYS = frozenset({"second_joint", "elbow", "damping", "max_iterations"})


class _Outcome(NamedTuple):
    """What a method runner returns for one target."""

    q: FloatArray
    cycles: int
    joint_updates: int
    position_updates: int
    time_s: float
    extra: dict[str, Any]


Runner = Callable[[FloatArray, FloatArray, FloatArray, float, float, int], _Outcome]


def _cyclic_runner(schedule: str) -> Runner:
    def run(
        lengths: FloatArray,
        q0: FloatArray,
        target: FloatArray,
        max_step: float,
        error_limit: float,
        max_cycles: int,
    ) -> _Outcome:
        out = run_cyclic(schedule, lengths, q0, target, max_step, error_limit, max_cycles)  # type: ignore[arg-type]
        # The contract: joint updates equal cycles for CCD and iCCD; joint_moves is what an
        # environment counting only non-zero deltas would report.
        return _Outcome(
            out.q,
            out.cycles,
            out.cycles,
            out.position_updates,
            out.time_s,
            {"joint_moves": out.joint_moves},
        )

    return run


def _jacobian_runner(mode: str) -> Runner:
    def run(
        lengths: FloatArray,
        q0: FloatArray,
        target: FloatArray,
        max_step: float,
        error_limit: float,
        max_cycles: int,
    ) -> _Outcome:
        from baselines.jacobian import run_jacobian

        out = run_jacobian(mode, lengths, q0, target, max_step, error_limit, max_cycles)  # type: ignore[arg-type]
        extra: dict[str, Any] = {}
        if mode == "dls":
            extra["damping"] = out.damping
        return _Outcome(
            out.q, out.steps, out.joint_updates, out.position_updates, out.time_s, extra
        )

    return run


def _fabrik_runner(
    lengths: FloatArray,
    q0: FloatArray,
    target: FloatArray,
    max_step: float,
    error_limit: float,
    max_cycles: int,
) -> _Outcome:
    from baselines.fabrik import run_fabrik

    out = run_fabrik(lengths, q0, target, max_step, error_limit, max_cycles)
    return _Outcome(
        out.q,
        out.cycles,
        out.joint_updates,
        out.position_updates,
        out.time_s,
        {"iterations": out.iterations, "max_iterations": out.max_iterations},
    )


def _two_joint_runner(
    lengths: FloatArray,
    q0: FloatArray,
    target: FloatArray,
    max_step: float,
    error_limit: float,
    max_cycles: int,
) -> _Outcome:
    from baselines.two_joint import plan_two_joint

    out = plan_two_joint(lengths, q0, target, max_step, error_limit, max_cycles)
    return _Outcome(
        out.q,
        out.cycles,
        out.joint_updates,
        out.position_updates,
        out.time_s,
        {"second_joint": out.second_joint, "elbow": out.elbow},
    )


_RUNNERS: dict[str, Runner] = {
    "ccd": _cyclic_runner("ccd"),
    "iccd": _cyclic_runner("iccd"),
    "jt": _jacobian_runner("jt"),
    "dls": _jacobian_runner("dls"),
    "fabrik": _fabrik_runner,
    "two_joint": _two_joint_runner,
}


def _check_method(method: object, policy: object = None) -> str:
    if not isinstance(method, str) or method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if policy is not None and method != "learned":
        raise ValueError(f"policy is only used by method 'learned', got method {method!r}")
    return method


def _learned_runner(chain: Chain, policy: object) -> Runner:
    """The runner of method ``"learned"``: the policy for ``chain``, checked once."""
    acting = policy_for(policy, chain.lengths.shape[0], chain.max_step_deg)  # type: ignore[arg-type]

    def run(
        lengths: FloatArray,
        q0: FloatArray,
        target: FloatArray,
        max_step: float,
        error_limit: float,
        max_cycles: int,
    ) -> _Outcome:
        rows = solve_learned(acting, lengths, q0[None], target[None], error_limit, max_cycles)
        cycles = int(rows.cycles[0])
        position_updates = int(rows.position_updates[0])
        extra = {"joint_moves": int(rows.joint_moves[0])}
        return _Outcome(rows.q[0], cycles, cycles, position_updates, rows.time_s, extra)

    return run


def _solve_cyclic(method: str, chain: Chain, start: FloatArray, x: float, y: float) -> SolveResult:
    """CCD or iCCD on one target in one compiled call (see :func:`solve`)."""
    n = start.shape[0]
    zc, zs = np.empty(n), np.empty(n)
    _ensure_compiled()
    clock = time.perf_counter()
    lengths = chain.lengths
    cycles, position_updates, moves = solve_cyclic(
        lengths, start, x, y, *chain.kernel_constants, method == "iccd", zc, zs, _NO_TRACE,
        np.empty(2), cyclic_work(n),
    )  # fmt: skip
    elapsed = time.perf_counter() - clock
    q = np.arctan2(zs, zc)  # numpy's, as run_cyclic: the C library's atan2 differs in the last bit
    final_error = float(end_errors(q[None], lengths, np.array([[x, y]]))[0])  # wraps q in place
    reached = final_error < chain.error_limit
    return SolveResult.of_one_target(
        method,
        reached,
        cycles,
        final_error,
        q,
        cycles,
        position_updates,
        elapsed,
        chain.error_limit,
        chain.cap,
        {"joint_moves": moves},
        lengths,
    )


_compiled = False
_NO_TRACE = np.empty(0, dtype=np.int64)  # solve records no joint trace (nothing is written)


def _ensure_compiled() -> None:
    # Compile (or load from numba's cache) outside the timed region, once per process.
    global _compiled
    if not _compiled:
        one = np.ones(1)
        # Read-only lengths, as every chain's (_new_chain): a writable array is another type,
        # which numba would compile (seconds) besides the one the calls use.
        lengths = one.copy()
        lengths.flags.writeable = False
        solve_cyclic(
            lengths, np.zeros(1), 0.5, 0.5, 1.0, 0.0, True, 1e-4, 1, False, one.copy(), one.copy(),
            _NO_TRACE, np.empty(2), cyclic_work(1),
        )  # fmt: skip
        _compiled = True


def _solve_sequence(
    method: str,
    lengths: FloatArray,
    q0: FloatArray,
    waypoints: FloatArray,
    max_step: float,
    error_limit: float,
    max_cycles: int,
    runner: Runner | None = None,
) -> SolveResult:
    runner = _RUNNERS[method] if runner is None else runner
    q = q0
    cycles = joint_updates = position_updates = 0
    time_s = 0.0
    extra: dict[str, Any] = {}
    reached_count = 0
    final_error = float("nan")
    for waypoint in waypoints:
        out = runner(lengths, q, waypoint, max_step, error_limit, max_cycles)
        q = out.q
        cycles += out.cycles
        joint_updates += out.joint_updates
        position_updates += out.position_updates
        time_s += out.time_s
        for key, value in out.extra.items():
            numeric = isinstance(value, (int, float)) and not isinstance(value, bool)
            if numeric and key not in _LAST_VALUE_KEYS and key in extra:
                extra[key] += value
            else:
                extra[key] = value
        final_error = float(np.hypot(*(end_point(q, lengths) - waypoint)))
        if not final_error < error_limit:
            break
        reached_count += 1
    return SolveResult(
        method=method,
        reached=reached_count == waypoints.shape[0],
        cycles=int(cycles),
        final_error=final_error,
        q=q,
        joint_updates=int(joint_updates),
        position_updates=int(position_updates),
        time_s=time_s,
        error_limit=error_limit,
        max_cycles=max_cycles,
        waypoints=int(waypoints.shape[0]),
        waypoints_reached=reached_count,
        extra=extra,
        link_lengths=lengths,
    )


def solve(
    method: str,
    n_links: int | None = None,
    target: int | npt.ArrayLike | None = None,
    max_step_deg: float | None = None,
    *,
    error_limit: float | None = None,
    max_cycles: int | None = None,
    q0: npt.ArrayLike | None = None,
    link_lengths: npt.ArrayLike | None = None,
    config: ChainConfig | None = None,
    policy: LearnedPolicy | str | Path | None = None,
) -> SolveResult:
    """Solve one target with ``method``, starting from ``q0`` (straight chain by default).

    >>> r = solve("ccd", 10, 1, 10.0)
    >>> r.reached, r.cycles, r.cycles == r.joint_updates
    (True, 41, True)

    Args:
        method: One of :data:`METHODS`.
        n_links: Number of links, >= 1.
        target: A paper point index 1, 2 or 3 (:func:`chain_env.task.paper_point`) or an
            ``(x, y)`` pair. An unreachable pair is accepted, with a warning, and reported as not
            reached after the cap.
        max_step_deg: Max step of one joint in one cycle [deg], > 0 (180 or more never clamps).
        error_limit: Reached means error ``< error_limit``; > 0; ``None`` for 0.01.
        max_cycles: Cycle (step) cap; ``None`` for ``10000 * n_links``.
        q0: Start angles [rad], shape ``(n_links,)``; ``None`` for the straight chain.
        link_lengths: ``None`` for unit links, a scalar, or ``n_links`` positive lengths.
        config: The chain's settings as one :class:`~chain_env.config.ChainConfig` (e.g. an
            environment's ``config``); ``n_links`` and ``max_step_deg`` may then be left out,
            and the chain arguments given replace its values. Its env-only fields (target,
            start, action mode, schedule, reward) are not used.
        policy: Method ``"learned"`` only: ``None`` for the shipped policy of
            ``max_step_deg``, an exported policy directory or a
            :class:`~baselines.learned.LearnedPolicy`.

    Returns:
        A :class:`~baselines.result.SolveResult` with ``waypoints = 1``.

    Raises:
        ValueError: On an unknown method or a malformed argument (named in the message); the
            arrays are real numbers, as the env's actions (:func:`chain_env.arrays.real_array`).
    """
    name = _check_method(method, policy)
    chain = chain_of(n_links, max_step_deg, error_limit, max_cycles, link_lengths, config)
    n = chain.lengths.shape[0]
    start = chain.straight if q0 is None else check_start(q0, n)
    if target is None:
        raise ValueError("target is required: a paper point 1, 2 or 3 or an (x, y) pair")
    runner = _learned_runner(chain, policy) if name == "learned" else None
    x, y = target_of(target, chain)
    if name == "ccd" or name == "iccd":
        return _solve_cyclic(name, chain, start, x, y)
    point = np.array([[x, y]])
    return _solve_sequence(
        name, chain.lengths, start, point, chain.max_step, chain.error_limit, chain.cap, runner
    )


def solve_path(
    method: str,
    n_links: int | None = None,
    path: int | npt.ArrayLike | None = None,
    max_step_deg: float | None = None,
    *,
    error_limit: float | None = None,
    max_cycles: int | None = None,
    q0: npt.ArrayLike | None = None,
    link_lengths: npt.ArrayLike | None = None,
    spacing: float = DEFAULT_PATH_SPACING,
    config: ChainConfig | None = None,
    policy: LearnedPolicy | str | Path | None = None,
) -> SolveResult:
    """Solve the waypoints of ``path`` in order, the chain keeping its configuration.

    Each waypoint is solved like :func:`solve`, with its own cap of ``max_cycles`` and its
    schedule started afresh; cycles, joint updates, position updates and time are summed. The
    solve stops at the first waypoint that is not reached: ``reached`` is then ``False``,
    ``waypoints_reached`` counts the waypoints reached before it, ``final_error`` is the error
    to that waypoint and ``q`` the configuration it was left in. On success ``final_error`` is
    the error to the last waypoint. Numeric ``extra`` counters are summed over waypoints.

    >>> r = solve_path("iccd", 10, 1, 10.0)
    >>> r.reached, r.waypoints == r.waypoints_reached == 15
    (True, True)

    Args:
        method: One of :data:`METHODS`.
        n_links: Number of links, >= 1.
        path: A paper path index 1, 2 or 3 (:func:`chain_env.task.paper_path`, waypoints every
            ``spacing`` link lengths) or waypoints of shape ``(m, 2)``, ``m >= 1``.
        max_step_deg: Max step of one joint in one cycle [deg], > 0.
        error_limit: Reached means error ``< error_limit`` at every waypoint; ``None`` for 0.01.
        max_cycles: Cap per waypoint; ``None`` for ``10000 * n_links``.
        q0: Start angles [rad]; ``None`` for the straight chain.
        link_lengths: ``None`` for unit links, a scalar, or ``n_links`` positive lengths.
        spacing: Waypoint spacing of a paper path [link lengths]; ignored for an array path.
        config: As in :func:`solve`.
        policy: As in :func:`solve` (method ``"learned"`` only).

    Returns:
        A :class:`~baselines.result.SolveResult`.

    Raises:
        ValueError: On an unknown method or a malformed argument (named in the message).
    """
    name = _check_method(method, policy)
    chain = chain_of(n_links, max_step_deg, error_limit, max_cycles, link_lengths, config)
    lengths = chain.lengths
    start = np.zeros(lengths.shape[0]) if q0 is None else check_start(q0, lengths.shape[0])
    runner = _learned_runner(chain, policy) if name == "learned" else None
    if path is None:
        raise ValueError("path is required: a paper path 1, 2 or 3 or (m, 2) waypoints")
    if isinstance(path, (int, np.integer)) and not isinstance(path, bool):
        waypoints = task.paper_path(int(path), lengths, spacing)
    else:
        if isinstance(path, (bool, str)):
            raise ValueError(f"path must be 1, 2, 3 or an (m, 2) array of waypoints, got {path!r}")
        waypoints = real_rows(path, "path", "an (m, 2) array of waypoints")
        if waypoints.ndim != 2 or waypoints.shape[1] != 2 or waypoints.shape[0] < 1:
            raise ValueError(
                f"path must be an (m, 2) array of waypoints with m >= 1, got shape "
                f"{waypoints.shape}"
            )
        finite_rows(waypoints, "path waypoints")
        warn_unreachable(waypoints, lengths)
    return _solve_sequence(
        name, lengths, start, waypoints, chain.max_step, chain.error_limit, chain.cap, runner
    )
