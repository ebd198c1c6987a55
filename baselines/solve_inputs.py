"""The validated inputs of the solvers: the chain (cached), a target, a start, rows of points.

:func:`chain_of` validates a solve's chain settings through
:class:`~chain_env.config.ChainConfig` (the validation every environment uses) and keeps the
result (:class:`Chain`: the lengths, the kernel's constants, the paper's points) for plain
scalar settings, so that a loop of :func:`baselines.solve.solve` calls validates once.
:func:`target_of` and :func:`check_start` check one target and one start, and the row helpers
(:func:`real_rows`, :func:`finite_rows`, :func:`rows_text`) the arrays of a path or a batch;
a malformed value raises ``ValueError`` naming it (the first bad rows, never the whole input),
an unreachable target warns once (:func:`warn_unreachable`). :mod:`baselines.solve` and
:mod:`baselines.batch` share them.
"""

from __future__ import annotations

import math
import warnings
from typing import Any, NamedTuple

import numpy as np

from chain_env import task
from chain_env.arrays import real_array, short_repr
from chain_env.config import ChainConfig
from chain_env.kinematics import FloatArray, validate_angles, validate_point

__all__ = [
    "Chain",
    "chain_of",
    "check_start",
    "check_target",
    "finite_rows",
    "real_rows",
    "rows_text",
    "target_of",
    "warn_unreachable",
]


class Chain(NamedTuple):
    """A validated chain and the kernel's constants, kept between calls of ``solve``."""

    lengths: FloatArray
    max_step: float
    max_step_deg: float
    error_limit: float
    cap: int
    kernel_constants: tuple[float, float, bool, float, int]
    inside: tuple[float, float]
    points: dict[int, tuple[float, float]]
    straight: FloatArray


# Settings given as plain scalars (the usual call, ``solve("ccd", 10, 1, 10.0)``) are
# validated once; the key holds each value's type, so that 10, 10.0 and True are told apart.
_CHAINS: dict[tuple[Any, ...], Chain] = {}
_CHAIN_CACHE_SIZE = 512
_SCALARS = frozenset({type(None), int, float})
_REACH_MARGIN = 1e-12
# How many bad or unreachable row indices a message lists.
_SHOWN_ROWS = 5


def _new_chain(chain: ChainConfig) -> Chain:
    lengths = chain.lengths
    r_min, r_max = task.reach_limits(lengths)
    # Targets strictly inside these bounds pass task.check_reachable; only the others are
    # looked at again by it (so the rare target at the border warns exactly when it should).
    inside = (
        r_min * (1.0 - task.REACH_RTOL) * (1.0 + _REACH_MARGIN),
        r_max * (1.0 + task.REACH_RTOL) * (1.0 - _REACH_MARGIN),
    )
    points = {}
    for index in task.PAPER_POINTS:
        x, y = task.paper_point(index, lengths)
        points[index] = (float(x), float(y))
    step = chain.max_step
    limit = chain.error_limit  # squared by multiplication: ** 2 raises OverflowError at 1e308
    return Chain(
        lengths=lengths,
        max_step=step,
        max_step_deg=chain.max_step_deg,
        error_limit=chain.error_limit,
        cap=chain.cycle_cap,
        # cos and sin of the step, whether it clamps at all, the squared limit, the cap
        kernel_constants=(
            math.cos(step),
            math.sin(step),
            step < math.pi,
            limit * limit,
            chain.cycle_cap,
        ),
        inside=inside,
        points=points,
        straight=np.zeros(chain.n_links),
    )


def chain_of(
    n_links: object,
    max_step_deg: object,
    error_limit: object,
    max_cycles: object,
    link_lengths: object,
    config: object,
) -> Chain:
    """The validated chain of a ``solve`` call (from the cache for plain scalar settings)."""
    key = None
    if config is None and type(link_lengths) in _SCALARS:
        key = (
            n_links, type(n_links), max_step_deg, type(max_step_deg), error_limit,
            type(error_limit), max_cycles, type(max_cycles), link_lengths, type(link_lengths),
        )  # fmt: skip
        try:
            found = _CHAINS.get(key)
        except TypeError:  # an unhashable setting: validation names it below
            key = found = None
        if found is not None:
            return found
    given = {
        "n_links": n_links,
        "link_lengths": link_lengths,
        "max_step_deg": max_step_deg,
        "error_limit": error_limit,
        "max_cycles": max_cycles,
    }
    settings = {name: value for name, value in given.items() if value is not None}
    if config is None and ("n_links" not in settings or "max_step_deg" not in settings):
        raise ValueError("n_links and max_step_deg are required unless a config is given")
    config = ChainConfig.from_settings(config, **settings)  # type: ignore[arg-type]
    chain = _new_chain(config)
    # A chain whose settings warn (ChainConfig's max step over 180 degrees, error limit not
    # below L) is not kept, so that every call warns as ChainConfig does.
    quiet = config.max_step_deg <= 180.0 and config.error_limit < config.total_length
    if key is not None and quiet:
        if len(_CHAINS) >= _CHAIN_CACHE_SIZE:
            _CHAINS.clear()
        _CHAINS[key] = chain
    return chain


def target_of(target: object, chain: Chain) -> tuple[float, float]:
    """A validated target as ``(x, y)``; an unreachable one warns (see ``solve``)."""
    kind = type(target)
    if kind is int and target in chain.points:
        return chain.points[target]  # type: ignore[index]
    if (kind is tuple or kind is list) and len(target) == 2:  # type: ignore[arg-type]
        x, y = target  # type: ignore[misc]
        if type(x) in (int, float) and type(y) in (int, float):
            x, y = float(x), float(y)
            if math.isfinite(x) and math.isfinite(y):
                low, high = chain.inside
                if not low < math.hypot(x, y) < high:
                    warn_unreachable(np.array([x, y]), chain.lengths)
                return x, y
    point = check_target(target, chain.lengths)
    warn_unreachable(point, chain.lengths)
    return float(point[0]), float(point[1])


def check_target(target: object, lengths: FloatArray) -> FloatArray:
    """A paper point 1, 2 or 3 or an ``(x, y)`` pair as a float64 point ``(2,)``."""
    if isinstance(target, (int, np.integer)) and not isinstance(target, bool):
        if target not in task.PAPER_POINTS:
            raise ValueError(
                f"target must be a paper point 1, 2 or 3 or an (x, y) pair, got {target!r}"
            )
        return task.paper_point(int(target), lengths)
    if isinstance(target, bool):
        raise ValueError(
            f"target must be a paper point 1, 2 or 3 or an (x, y) pair, got {target!r}"
        )
    return validate_point(real_array(target, "target", "an (x, y) pair of real numbers"), "target")


def check_start(q0: object, n: int) -> FloatArray:
    """``q0`` of one solve as a fresh float64 array of shape ``(n,)`` (real numbers only)."""
    return validate_angles(real_array(q0, "q0"), n, "q0")


def rows_text(rows: np.ndarray) -> str:
    """Row indices for a message: the first :data:`_SHOWN_ROWS`, then how many in all."""
    shown = ", ".join(str(int(k)) for k in rows[:_SHOWN_ROWS])
    more = f", ... ({rows.size} rows)" if rows.size > _SHOWN_ROWS else ""
    return f"{shown}{more}"


def real_rows(value: object, name: str, what: str) -> FloatArray:
    """``value`` (a path, a batch's rows) as a fresh float64 array, if it is real numbers.

    Raises ``ValueError`` on a bool, a string, ``None`` or a kind other than real numbers
    (:func:`chain_env.arrays.real_array`: a list's first bad row named, never the whole list).
    """
    if isinstance(value, (bool, str)) or value is None:
        raise ValueError(f"{name} must be {what}, got {short_repr(value)}")
    return np.array(real_array(value, name, what), dtype=np.float64)


def finite_rows(rows: FloatArray, name: str, show: bool = True) -> None:
    """Raise ``ValueError`` naming the rows of the 2-D ``rows`` that hold a NaN or inf."""
    bad = np.flatnonzero(~np.isfinite(rows).all(axis=1))
    if bad.size:
        first = f" (row {int(bad[0])} is {short_repr(rows[bad[0]].tolist())})" if show else ""
        raise ValueError(f"{name} must be finite: row(s) {rows_text(bad)} are not{first}")


def warn_unreachable(points: FloatArray, lengths: FloatArray) -> None:
    """Warn once if any of ``points`` ``(2,)`` or ``(m, 2)`` is out of the chain's reach."""
    for point in np.atleast_2d(points):
        try:
            task.check_reachable(point, lengths)
        except ValueError as exc:
            warnings.warn(
                f"{exc}; solving anyway: it is reported as not reached unless the end point "
                "gets within error_limit",
                stacklevel=3,
            )
            return
