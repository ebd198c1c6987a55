"""Planar serial-chain kinematics: pure numpy, batched, no Gymnasium.

Conventions (``docs/semantics.md``, "The chain"):

* ``n`` revolute joints, joint ``i`` at ``p_i``, link ``i`` from ``p_i`` to ``p_{i+1}`` with
  length ``l_i``; ``p_0`` is the origin.
* ``q_i`` is relative to the previous link; the absolute angle of link ``i`` is
  ``theta_i = q_0 + ... + q_i`` and ``p_{i+1} = p_i + l_i (cos theta_i, sin theta_i)``.
* Angles are in radians, lengths in the units of ``link_lengths`` (link lengths for the
  paper's unit chain).

Every function accepts any number of leading batch axes ``...``; the last axis is the joint
axis (length ``n``) or the coordinate axis (length 2).

Validation policy (shared by the whole project): invalid input raises ``ValueError`` naming
the bad value; legal but suspicious input warns through :func:`warnings.warn`. Never
``assert`` for validation.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from chain_env.arrays import real_array, short_repr
from chain_env.constants import LINK_LENGTH_RANGE, MAX_LINKS

FloatArray = npt.NDArray[np.float64]

__all__ = [
    "FloatArray",
    "absolute_angles",
    "count_link_crossings",
    "end_point",
    "forward_kinematics",
    "reach_limits",
    "rotate_about",
    "signed_angle",
    "validate_angles",
    "validate_count",
    "validate_link_lengths",
    "validate_point",
    "validate_positive",
    "wrap_angle",
]


def validate_link_lengths(n_links: int, link_lengths: Any = None) -> FloatArray:
    """Check ``n_links`` and ``link_lengths`` and return the lengths as float64.

    Args:
        n_links: Number of links (and joints), an integer in ``[1, MAX_LINKS]``.
        link_lengths: ``None`` for unit links, one length for all links, or a sequence of
            ``n_links`` lengths, each in :data:`~chain_env.constants.LINK_LENGTH_RANGE`.

    Returns:
        Array of shape ``(n_links,)``, a fresh copy.

    Raises:
        ValueError: If ``n_links`` is not an integer in range, a length is not finite or out
            of range, or the number of lengths differs from ``n_links``.
    """
    n = validate_count("n_links", n_links, maximum=MAX_LINKS)
    if link_lengths is None:
        return np.ones(n, dtype=np.float64)
    if isinstance(link_lengths, (bool, str, bytes)):
        raise ValueError(f"link_lengths must be numbers, got {link_lengths!r}")
    try:
        lengths = np.array(link_lengths, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ValueError(f"link_lengths must be numbers, got {link_lengths!r}") from exc
    if lengths.ndim == 0:
        lengths = np.full(n, float(lengths))
    if lengths.shape != (n,):
        raise ValueError(
            f"link_lengths must have shape ({n},) for n_links={n}, got shape {lengths.shape}"
        )
    low, high = LINK_LENGTH_RANGE
    bad = ~np.isfinite(lengths) | (lengths < low) | (lengths > high)
    if bad.any():
        raise ValueError(
            f"link_lengths must be finite and in [{low:g}, {high:g}], got "
            f"{lengths[bad][:10].tolist()} at index {np.flatnonzero(bad)[:10].tolist()}"
        )
    return lengths


def validate_positive(
    name: str, value: Any, minimum: float | None = None, maximum: float | None = None
) -> float:
    """Return ``value`` as a float if it is a real number, finite, > 0 and within the bounds.

    Args:
        name: The argument's name, for the message.
        value: The value to check (bools are not numbers here).
        minimum: Smallest allowed value (inclusive); ``None``: any value > 0.
        maximum: Largest allowed value (inclusive); ``None``: any finite value.

    Raises:
        ValueError: Naming ``name`` and the value otherwise.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    try:
        number = float(value)
    except OverflowError:
        number = math.inf
    if not (math.isfinite(number) and number > 0.0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    if (minimum is not None and number < minimum) or (maximum is not None and number > maximum):
        low = "0 (exclusive)" if minimum is None else f"{minimum:g}"
        high = "any" if maximum is None else f"{maximum:g}"
        raise ValueError(f"{name} must be in [{low}, {high}], got {value!r}")
    return number


def validate_count(name: str, value: Any, minimum: int = 1, maximum: int | None = None) -> int:
    """Return ``value`` as an int if it is an integer in ``[minimum, maximum]`` (bools are not).

    Raises:
        ValueError: Naming ``name`` and the value otherwise.
    """
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
    if not ok or value < minimum or (maximum is not None and value > maximum):
        wanted = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
        raise ValueError(f"{name} must be an integer {wanted}, got {value!r}")
    return int(value)


def validate_angles(q: Any, n_links: int, name: str = "q") -> FloatArray:
    """Return ``q`` as a fresh float64 array of shape ``(n_links,)``.

    Raises:
        ValueError: On a wrong shape, a non-numeric value or a NaN or inf.
    """
    angles = np.array(real_array(q, name, f"{n_links} real numbers"), dtype=np.float64)
    if angles.shape != (n_links,):
        raise ValueError(f"{name} must have shape ({n_links},), got shape {angles.shape}")
    bad = np.flatnonzero(~np.isfinite(angles))
    if bad.size:
        raise ValueError(
            f"{name} must be finite, got {short_repr(angles[bad[0]].item())} at index "
            f"{int(bad[0])} ({bad.size} non-finite of {n_links})"
        )
    return angles


def validate_point(point: Any, name: str = "target") -> FloatArray:
    """Return a finite 2-D point as a fresh float64 array of shape ``(2,)``.

    Raises:
        ValueError: On a wrong shape, a non-numeric value or a NaN or inf.
    """
    xy = np.array(real_array(point, name, "an (x, y) pair of real numbers"), dtype=np.float64)
    if xy.shape != (2,):
        raise ValueError(f"{name} must be an (x, y) pair of shape (2,), got shape {xy.shape}")
    if not np.isfinite(xy).all():
        raise ValueError(f"{name} must be finite, got {xy.tolist()}")
    return xy


def absolute_angles(q: npt.ArrayLike) -> FloatArray:
    """Absolute link angles ``theta_i = q_0 + ... + q_i``.

    Args:
        q: Relative joint angles [rad], shape ``(..., n)``.

    Returns:
        Shape ``(..., n)`` [rad].
    """
    return np.cumsum(np.asarray(q, dtype=np.float64), axis=-1)


def forward_kinematics(q: npt.ArrayLike, link_lengths: npt.ArrayLike | None = None) -> FloatArray:
    """Positions of every joint and of the end point.

    Args:
        q: Relative joint angles [rad], shape ``(..., n)``.
        link_lengths: Shape ``(n,)`` (or broadcastable to ``(..., n)``); ``None`` for unit links.

    Returns:
        ``p`` of shape ``(..., n + 1, 2)``: ``p[..., 0, :]`` is the origin, ``p[..., i, :]`` joint
        ``i`` and ``p[..., n, :]`` the end point.
    """
    theta = absolute_angles(q)
    lengths = 1.0 if link_lengths is None else np.asarray(link_lengths, dtype=np.float64)
    steps = np.stack((lengths * np.cos(theta), lengths * np.sin(theta)), axis=-1)
    positions = np.zeros((*theta.shape[:-1], theta.shape[-1] + 1, 2), dtype=np.float64)
    np.cumsum(steps, axis=-2, out=positions[..., 1:, :])
    return positions


def end_point(q: npt.ArrayLike, link_lengths: npt.ArrayLike | None = None) -> FloatArray:
    """End point ``p_n`` of the chain, shape ``(..., 2)`` (see :func:`forward_kinematics`)."""
    theta = absolute_angles(q)
    lengths = 1.0 if link_lengths is None else np.asarray(link_lengths, dtype=np.float64)
    return np.stack(
        ((lengths * np.cos(theta)).sum(axis=-1), (lengths * np.sin(theta)).sum(axis=-1)), axis=-1
    )


def signed_angle(u: npt.ArrayLike, w: npt.ArrayLike) -> FloatArray:
    """Signed angle from ``u`` to ``w``, ``atan2(cross(u, w), dot(u, w))``, in ``(-pi, pi]``.

    It is 0 where ``u`` or ``w`` is the zero vector (``docs/semantics.md``, "A cycle"), which
    ``atan2(0, 0) = 0`` gives without a special case.

    Args:
        u: Shape ``(..., 2)``.
        w: Shape ``(..., 2)``.

    Returns:
        Shape ``(...)`` [rad].
    """
    u = np.asarray(u, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    cross = u[..., 0] * w[..., 1] - u[..., 1] * w[..., 0]
    dot = u[..., 0] * w[..., 0] + u[..., 1] * w[..., 1]
    return np.arctan2(cross, dot)


def rotate_about(points: npt.ArrayLike, pivot: npt.ArrayLike, angle: npt.ArrayLike) -> FloatArray:
    """Rotate ``points`` by ``angle`` [rad] counter-clockwise about ``pivot``.

    Args:
        points: Shape ``(..., 2)``.
        pivot: Shape broadcastable to ``points``.
        angle: Shape broadcastable to ``points.shape[:-1]``.

    Returns:
        Shape ``(..., 2)``.
    """
    points = np.asarray(points, dtype=np.float64)
    pivot = np.asarray(pivot, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    d = points - pivot
    return pivot + np.stack((c * d[..., 0] - s * d[..., 1], s * d[..., 0] + c * d[..., 1]), axis=-1)


def wrap_angle(q: npt.ArrayLike) -> FloatArray:
    """Wrap angles [rad] into ``(-pi, pi]``, the range of :func:`signed_angle` (``atan2``).

    The one wrap of the project: every solver's returned ``q`` and every angle difference.

    >>> wrap_angle([np.pi, -np.pi, 3 * np.pi]).tolist() == [np.pi] * 3
    True
    """
    q = np.asarray(q, dtype=np.float64)
    return np.pi - (np.pi - q) % (2.0 * np.pi)


def reach_limits(link_lengths: npt.ArrayLike) -> tuple[float, float]:
    """Inner and outer radius of the reachable annulus of the end point.

    The chain reaches every distance from the base between ``r_min = max(0, 2 l_max - L)`` and
    ``r_max = L`` (sum of the lengths): the longest link can be folded back by all the others.

    Args:
        link_lengths: Shape ``(n,)``.

    Returns:
        ``(r_min, r_max)``.
    """
    lengths = np.asarray(link_lengths, dtype=np.float64)
    total = float(lengths.sum())
    return max(0.0, 2.0 * float(lengths.max()) - total), total


def count_link_crossings(positions: npt.ArrayLike) -> int:
    """Number of pairs of non-adjacent links that properly cross each other.

    Two links cross when each one's end points lie strictly on opposite sides of the other
    (beyond a tolerance of ``1e-12`` times the chain's scale); links that only touch do not count.

    Args:
        positions: Joint positions of one chain, shape ``(n + 1, 2)`` (from
            :func:`forward_kinematics`).

    Returns:
        The count over pairs ``(i, j)`` with ``j >= i + 2``.
    """
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 2 or p.shape[-1] != 2:
        raise ValueError(f"positions must have shape (n + 1, 2), got shape {p.shape}")
    a, b = p[:-1], p[1:]
    n = a.shape[0]
    if n < 3:
        return 0
    i, j = np.triu_indices(n, k=2)

    def orient(o: FloatArray, x: FloatArray, y: FloatArray) -> FloatArray:
        return (x[:, 0] - o[:, 0]) * (y[:, 1] - o[:, 1]) - (x[:, 1] - o[:, 1]) * (y[:, 0] - o[:, 0])

    # A tolerance relative to the chain's scale keeps collinear or touching links (a chain
    # folded exactly onto itself) from counting through rounding noise.
    eps = 1e-12 * float(np.abs(p).max() + 1.0)
    d1 = orient(a[j], b[j], a[i])
    d2 = orient(a[j], b[j], b[i])
    d3 = orient(a[i], b[i], a[j])
    d4 = orient(a[i], b[i], b[j])
    proper = ((d1 > eps) & (d2 < -eps) | (d1 < -eps) & (d2 > eps)) & (
        (d3 > eps) & (d4 < -eps) | (d3 < -eps) & (d4 > eps)
    )
    return int(np.count_nonzero(proper))
