"""The target curriculum of ``nlink-train ppo --curriculum distance`` (a training aid).

Each training episode's target is drawn within a radius of the start end point
(:func:`sample_target_near`), the radius a fraction of the total length ``L`` that grows during
training (:func:`radius_fraction_at`). At ``2 L`` (:data:`FULL_RADIUS_FRACTION`) the disc about
any reachable end point covers the whole reachable annulus, so the draw equals the env's own
uniform target distribution and the curriculum steps aside.

Two carriers of the same draws, one per training backend:

* :class:`TargetCurriculum`, a ``gymnasium.Wrapper`` of one env (SB3's ``DummyVecEnv``);
* :class:`DistanceCurriculum`, a target sampler for
  :meth:`chain_env.envs.vector.NLinkChainVectorEnv.set_target_sampler` (the native backend,
  through :mod:`train.sb3_vec`).

Both take the radius through ``set_radius_fraction`` (what SB3's ``env_method`` calls), checked
by the one validator :func:`check_radius_fraction`.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium
import numpy as np
import numpy.typing as npt

from chain_env.kinematics import reach_limits, validate_positive

__all__ = [
    "FULL_RADIUS_FRACTION",
    "DistanceCurriculum",
    "TargetCurriculum",
    "check_radius_fraction",
    "radius_fraction_at",
    "sample_target_near",
]

FULL_RADIUS_FRACTION = 2.0
"""A radius of ``2 L`` covers the reachable annulus from any reachable point: no curriculum."""


def check_radius_fraction(fraction: Any) -> float:
    """``fraction`` as a float clipped to :data:`FULL_RADIUS_FRACTION`.

    Any real number finite and > 0 passes, numpy scalars included; bools do not.

    Raises:
        ValueError: Naming the radius fraction otherwise.
    """
    return min(validate_positive("radius fraction", fraction), FULL_RADIUS_FRACTION)


def radius_fraction_at(
    timesteps: int, total_timesteps: int, start: float, fraction: float
) -> float:
    """The curriculum radius (a fraction of ``L``) after ``timesteps`` of training.

    It grows linearly from ``start`` to :data:`FULL_RADIUS_FRACTION` over the first
    ``fraction * total_timesteps`` steps, and stays there.
    """
    horizon = max(1.0, fraction * total_timesteps)
    progress = min(1.0, timesteps / horizon)
    return start + (FULL_RADIUS_FRACTION - start) * progress


def sample_target_near(
    rng: np.random.Generator,
    center: npt.ArrayLike,
    radius: float,
    link_lengths: npt.ArrayLike,
    max_tries: int = 1000,
) -> npt.NDArray[np.float64]:
    """A reachable target uniform over the disc of ``radius`` about ``center`` (rejection).

    ``center`` is a reachable point (the end point of a start configuration), so the disc always
    overlaps the reachable annulus; rejection keeps the draw uniform over the overlap.

    Raises:
        ValueError: If ``radius`` is not finite and > 0.
    """
    radius = validate_positive("curriculum radius", radius)
    c = np.asarray(center, dtype=np.float64)
    r_min, r_max = reach_limits(link_lengths)
    for _ in range(max_tries):
        rho = radius * math.sqrt(rng.uniform())
        phi = rng.uniform(-math.pi, math.pi)
        t = c + rho * np.array([math.cos(phi), math.sin(phi)])
        if r_min <= math.hypot(t[0], t[1]) <= r_max:
            return t
    # The overlap always contains the center itself, so this is only reached for a disc far
    # smaller than rounding can resolve; the center is then the nearest reachable draw.
    return c.copy()


class TargetCurriculum(gymnasium.Wrapper):
    """Draw each episode's target within a radius of the start end point (one env).

    The radius is a fraction of the total length ``L`` that a callback raises during training
    (:meth:`set_radius_fraction`). From :data:`FULL_RADIUS_FRACTION` on the wrapper leaves the
    target to the env. Explicit ``options`` pass through.

    Randomness comes only from the wrapped env's ``np_random``, so a seeded reset stays
    reproducible.

    Raises:
        ValueError: On a bad ``radius_fraction`` (:func:`check_radius_fraction`).
    """

    def __init__(self, env: gymnasium.Env, radius_fraction: float = 0.1) -> None:
        super().__init__(env)
        self.radius_fraction = check_radius_fraction(radius_fraction)

    def set_radius_fraction(self, fraction: float) -> None:
        """Set the curriculum radius to ``fraction * L`` (clipped to ``2 L``).

        Raises:
            ValueError: If ``fraction`` is not finite and > 0 (:func:`check_radius_fraction`).
        """
        self.radius_fraction = check_radius_fraction(fraction)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the env, then redraw the target near the start end point (see class doc)."""
        obs, info = self.env.reset(seed=seed, options=options)
        if (options and "target" in options) or self.radius_fraction >= FULL_RADIUS_FRACTION:
            return obs, info
        base = self.env.unwrapped
        lengths = base.link_lengths
        t = sample_target_near(
            base.np_random, base.end_point, self.radius_fraction * base.total_length, lengths
        )
        # The second reset gets both keys, so it draws nothing from the env's RNG.
        return self.env.reset(options={"target": t, "q": base.q})


class DistanceCurriculum:
    """The vector env's target sampler: the draws of :class:`TargetCurriculum`, batched env.

    Installed with ``NLinkChainVectorEnv.set_target_sampler``; each sub-env's draw comes from
    its own generator through :func:`sample_target_near`, so it matches the wrapper on the same
    seeds. Raised by ``env_method("set_radius_fraction", f)``. From
    :data:`FULL_RADIUS_FRACTION` on it returns ``None`` and the env's own uniform draw is kept.

    Args:
        radius_fraction: Initial radius as a fraction of ``L``, finite and > 0.

    Raises:
        ValueError: On a bad ``radius_fraction`` (:func:`check_radius_fraction`).
    """

    def __init__(self, radius_fraction: float = 0.1) -> None:
        self.radius_fraction = check_radius_fraction(radius_fraction)

    def set_radius_fraction(self, fraction: float) -> None:
        """Set the radius to ``fraction * L`` (clipped to ``2 L``).

        Raises:
            ValueError: If ``fraction`` is not finite and > 0 (:func:`check_radius_fraction`).
        """
        self.radius_fraction = check_radius_fraction(fraction)

    def __call__(
        self,
        rng: np.random.Generator,
        end_point: npt.NDArray[np.float64],
        link_lengths: npt.NDArray[np.float64],
    ) -> npt.NDArray[np.float64] | None:
        """A target near ``end_point``, or ``None`` (keep the uniform one) from ``2 L`` on."""
        if self.radius_fraction >= FULL_RADIUS_FRACTION:
            return None
        radius = self.radius_fraction * float(np.sum(link_lengths))
        return sample_target_near(rng, end_point, radius, link_lengths)
