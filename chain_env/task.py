"""The reaching task: paper targets and paths, target sampling, reward, success, observation.

This module is the one definition of the paper's points and paths (``docs/semantics.md``,
"The paper's tasks") and of the task side of the environment (success, observation layout;
the reward is :mod:`chain_env.reward`'s, re-exported here). It knows no Gymnasium; the
single and the vector environment both call it, and the environment hands it its RNG.

Every ``build_*``/``compute_*`` function is batched over leading axes.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from chain_env.constants import (
    DEFAULT_PATH_SPACING,  # re-exported beside the paths
    MAX_WAYPOINTS,
)
from chain_env.kinematics import FloatArray, reach_limits, validate_point, validate_positive
from chain_env.observation import ObservationLayout
from chain_env.reward import REWARD_TYPES, SUCCESS_BONUS, compute_reward  # re-exported

PAPER_POINTS: tuple[int, ...] = (1, 2, 3)
PAPER_PATHS: tuple[int, ...] = (1, 2, 3)
TARGET_NAMES: tuple[str, ...] = ("point1", "point2", "point3", "random")
START_NAMES: tuple[str, ...] = ("straight", "random")
FINE_SCALE = 10.0  # fine offset features saturate beyond FINE_SCALE * error_limit
# Relative tolerance on the outer radius: the paper's start (L, 0) is the straight chain,
# so a target at exactly |t| = L must count as reachable despite rounding.
REACH_RTOL = 1e-9

RewardType = Literal["log", "dense", "sparse"]

__all__ = [
    "DEFAULT_PATH_SPACING",
    "PAPER_PATHS",
    "PAPER_POINTS",
    "REWARD_TYPES",
    "START_NAMES",
    "SUCCESS_BONUS",
    "TARGET_NAMES",
    "build_observation",
    "check_reachable",
    "compute_reward",
    "is_success",
    "observation_bounds",
    "observation_size",
    "paper_path",
    "paper_point",
    "sample_angles",
    "sample_targets",
    "straight_path",
]


def paper_point(index: int, link_lengths: npt.ArrayLike) -> FloatArray:
    """Target point ``index`` (1, 2 or 3) of the paper, scaled by the total length ``L``.

    For unit links (``L = n``): point 1 ``(n/2, n/2)``, point 2 ``(0, n/2)``, point 3
    ``(-n/2, n/2)``; otherwise ``n`` is replaced by ``L``.

    >>> paper_point(1, [1.0] * 10).tolist()
    [5.0, 5.0]

    Raises:
        ValueError: If ``index`` is not 1, 2 or 3.
    """
    if isinstance(index, bool) or index not in PAPER_POINTS:
        raise ValueError(f"paper point index must be one of {PAPER_POINTS}, got {index!r}")
    half = 0.5 * float(np.sum(link_lengths))
    x = {1: half, 2: 0.0, 3: -half}[int(index)]
    return np.array([x, half], dtype=np.float64)


def straight_path(start: npt.ArrayLike, goal: npt.ArrayLike, spacing: float) -> FloatArray:
    """Waypoints on the segment from ``start`` to ``goal``, ``m = ceil(length / spacing)`` steps.

    Waypoint ``j = start + (goal - start) * j / m`` for ``j = 1..m`` (the start itself is not a
    waypoint; the last one is ``goal``). A zero-length segment gives the single waypoint ``goal``.

    Returns:
        Shape ``(m, 2)``.

    Raises:
        ValueError: If ``spacing`` is not a finite number > 0 (bools are not numbers), or so
            small that the path would have more than ``MAX_WAYPOINTS`` (10**6) waypoints.
    """
    step = validate_positive("path spacing", spacing)
    a = np.asarray(start, dtype=np.float64)
    b = np.asarray(goal, dtype=np.float64)
    steps = float(np.hypot(*(b - a))) / step
    if steps > MAX_WAYPOINTS:
        raise ValueError(
            f"path spacing {spacing!r} is too small for a segment of length "
            f"{float(np.hypot(*(b - a))):g}: it would make {steps:.3g} waypoints "
            f"(at most {MAX_WAYPOINTS})"
        )
    m = max(1, math.ceil(steps))
    j = np.arange(1, m + 1, dtype=np.float64)[:, None]
    waypoints = a + (b - a) * j / m
    waypoints[-1] = b  # exact goal, free of rounding in (b - a) * m / m
    return waypoints


def paper_path(
    index: int, link_lengths: npt.ArrayLike, spacing: float = DEFAULT_PATH_SPACING
) -> FloatArray:
    """Waypoints of the paper's path ``index``, from ``(L, 0)`` to :func:`paper_point` ``index``.

    ``(L, 0)`` is the straight chain's end; the segment is cut into ``m = ceil(length /
    spacing)`` equal steps (spacing ``chain_env.constants.DEFAULT_PATH_SPACING``).

    Returns:
        Shape ``(m, 2)``.

    Raises:
        ValueError: On a bad ``index`` or ``spacing``.
    """
    if isinstance(index, bool) or index not in PAPER_PATHS:
        raise ValueError(f"paper path index must be one of {PAPER_PATHS}, got {index!r}")
    total = float(np.sum(link_lengths))
    return straight_path((total, 0.0), paper_point(index, link_lengths), spacing)


def check_reachable(target: Any, link_lengths: npt.ArrayLike, name: str = "target") -> FloatArray:
    """Validate a fixed target and require it inside the reachable annulus.

    Returns:
        The target as a fresh float64 array of shape ``(2,)``.

    Raises:
        ValueError: If the target is malformed or outside ``r_min <= |t| <= L``.
    """
    xy = validate_point(target, name)
    r_min, r_max = reach_limits(link_lengths)
    r = float(np.hypot(xy[0], xy[1]))
    if r > r_max * (1.0 + REACH_RTOL) or r < r_min * (1.0 - REACH_RTOL):
        raise ValueError(
            f"{name} {xy.tolist()} is outside the reachable region {r_min:g} <= |t| <= {r_max:g} "
            f"(its distance from the base is {r:g})"
        )
    return xy


def sample_targets(
    rng: np.random.Generator, link_lengths: npt.ArrayLike, size: int | None = None
) -> FloatArray:
    """Targets uniform over the reachable annulus ``r_min <= |t| <= L`` (uniform in area).

    Args:
        rng: The environment's generator; the only source of randomness.
        link_lengths: Shape ``(n,)``.
        size: ``None`` for one target, else the number of targets.

    Returns:
        Shape ``(2,)`` or ``(size, 2)``.
    """
    r_min, r_max = reach_limits(link_lengths)
    shape = () if size is None else (size,)
    radius = np.sqrt(rng.uniform(r_min * r_min, r_max * r_max, size=shape))
    angle = rng.uniform(-np.pi, np.pi, size=shape)
    return np.stack((radius * np.cos(angle), radius * np.sin(angle)), axis=-1)


def sample_angles(rng: np.random.Generator, n_links: int, size: int | None = None) -> FloatArray:
    """Joint angles uniform in ``[-pi, pi)``, shape ``(n_links,)`` or ``(size, n_links)``."""
    shape = (n_links,) if size is None else (size, n_links)
    return rng.uniform(-np.pi, np.pi, size=shape)


def is_success(error: npt.ArrayLike, error_limit: float) -> npt.NDArray[np.bool_]:
    """Reached means ``error < error_limit`` (strict; ``docs/semantics.md``, "The chain")."""
    return np.asarray(error) < error_limit


def observation_size(n_links: int, cyclic: bool) -> int:
    """Length of the observation vector (:class:`~chain_env.observation.ObservationLayout`)."""
    return ObservationLayout(n_links, cyclic).size


def observation_bounds(n_links: int, cyclic: bool) -> tuple[npt.NDArray[np.float32], ...]:
    """``(low, high)`` float32 bounds matching :func:`build_observation`."""
    return ObservationLayout(n_links, cyclic).bounds()


def build_observation(
    q: npt.ArrayLike,
    end: npt.ArrayLike,
    target: npt.ArrayLike,
    total_length: float,
    error_limit: float,
    next_joint: npt.ArrayLike | None = None,
    next_joint_position: npt.ArrayLike | None = None,
) -> npt.NDArray[np.float32]:
    """The observation vector, float32, batched over leading axes.

    Layout (``n`` joints; rows ``2n + 8`` on only in cyclic mode;
    :class:`~chain_env.observation.ObservationLayout` names them):

    ==============  ==========================================================  =====  ====
    index           meaning                                                     min    max
    ==============  ==========================================================  =====  ====
    0 .. n-1        ``cos q_i``                                                  -1     1
    n .. 2n-1       ``sin q_i``                                                  -1     1
    2n, 2n+1        end point ``p_n / L``                                        -1     1
    2n+2, 2n+3      target ``t / L``                                             -1     1
    2n+4, 2n+5      offset ``(t - p_n) / L``                                     -2     2
    2n+6, 2n+7      fine offset ``tanh((t - p_n) / (10 eps))``                   -1     1
    2n+8 .. 3n+7    one-hot of the joint the schedule moves next                  0     1
    3n+8, 3n+9      ``cos, sin`` of the angle from ``p_n - p_i`` to ``t - p_i``  -1     1
    ==============  ==========================================================  =====  ====

    ``p_i`` is the next joint's position; the last two rows are ``(1, 0)`` where either vector
    is zero (where the CCD update's ``delta`` is 0).

    Args:
        q: Shape ``(..., n)`` [rad].
        end: Shape ``(..., 2)``.
        target: Shape ``(..., 2)``.
        total_length: ``L``.
        error_limit: ``eps``.
        next_joint: Integer shape ``(...)``, cyclic mode only.
        next_joint_position: Shape ``(..., 2)``, cyclic mode only.

    Returns:
        Shape ``(..., observation_size(n, cyclic))``, float32, clipped to the bounds.
    """
    q = np.asarray(q, dtype=np.float64)
    end = np.asarray(end, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    offset = target - end
    parts = [
        np.cos(q),
        np.sin(q),
        end / total_length,
        target / total_length,
        offset / total_length,
        np.tanh(offset / (FINE_SCALE * error_limit)),
    ]
    if next_joint is not None:
        n = q.shape[-1]
        joint = np.asarray(next_joint)
        parts.append((np.arange(n) == joint[..., None]).astype(np.float64))
        pivot = np.asarray(next_joint_position, dtype=np.float64)
        u = end - pivot
        w = target - pivot
        cross = u[..., 0] * w[..., 1] - u[..., 1] * w[..., 0]
        dot = u[..., 0] * w[..., 0] + u[..., 1] * w[..., 1]
        norm = np.hypot(cross, dot)
        safe = np.where(norm > 0.0, norm, 1.0)
        parts.append(np.stack((np.where(norm > 0.0, dot / safe, 1.0), cross / safe), axis=-1))
    obs = np.concatenate(parts, axis=-1)
    # Rounding can push |p_n| / L a hair past 1; keep the observation inside its Box.
    layout = ObservationLayout(q.shape[-1], next_joint is not None)
    offset_rows = obs[..., layout.offset]
    np.clip(offset_rows, -2.0, 2.0, out=offset_rows)
    points = obs[..., layout.end.start : layout.target.stop]
    np.clip(points, -1.0, 1.0, out=points)
    return obs.astype(np.float32)
