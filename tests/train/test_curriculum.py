"""``train.curriculum``: targets near the start end point, the wrapper and the vector sampler."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env

import chain_env  # noqa: F401  (registers NLinkChain-v0)
from chain_env.kinematics import forward_kinematics
from train import make_sb3_vec_env
from train.curriculum import (
    FULL_RADIUS_FRACTION,
    DistanceCurriculum,
    TargetCurriculum,
    check_radius_fraction,
    radius_fraction_at,
    sample_target_near,
)


def test_sample_target_near_stays_in_the_disc_and_reachable() -> None:
    rng = np.random.default_rng(0)
    lengths = np.ones(4)
    center = np.array([4.0, 0.0])  # the straight chain's end, on the outer rim
    for _ in range(200):
        t = sample_target_near(rng, center, 0.5, lengths)
        assert np.hypot(*(t - center)) <= 0.5
        assert np.hypot(*t) <= 4.0
    for radius in (0.0, -1.0, math.nan, math.inf, True):
        with pytest.raises(ValueError, match="radius"):
            sample_target_near(rng, center, radius, lengths)  # type: ignore[arg-type]


def test_target_curriculum_draws_near_the_start_and_respects_options() -> None:
    env = TargetCurriculum(
        gym.make("NLinkChain-v0", n_links=5, start="random"), radius_fraction=0.1
    )
    for seed in range(20):
        env.reset(seed=seed)
        base = env.unwrapped
        start_end = forward_kinematics(base.q, base.link_lengths)[-1]
        assert np.hypot(*(base.target - start_end)) <= 0.1 * base.total_length
    env.reset(options={"target": (1.0, 2.0), "q": np.zeros(5)})
    assert env.unwrapped.target.tolist() == [1.0, 2.0]
    with pytest.raises(ValueError, match="radius fraction"):
        env.set_radius_fraction(-1.0)


def test_full_curriculum_radius_is_the_envs_own_distribution() -> None:
    wrapped = TargetCurriculum(gym.make("NLinkChain-v0", n_links=5), radius_fraction=2.0)
    plain = gym.make("NLinkChain-v0", n_links=5)
    for seed in range(5):
        a, _ = wrapped.reset(seed=seed)
        b, _ = plain.reset(seed=seed)
        np.testing.assert_array_equal(a, b)
    sampler = DistanceCurriculum(3.0)
    assert sampler.radius_fraction == FULL_RADIUS_FRACTION
    assert sampler(np.random.default_rng(0), np.array([5.0, 0.0]), np.ones(5)) is None


def _wrapper(fraction: Any) -> TargetCurriculum:
    return TargetCurriculum(gym.make("NLinkChain-v0", n_links=3), radius_fraction=fraction)


CARRIERS = {
    "wrapper": _wrapper,
    "sampler": DistanceCurriculum,
}


@pytest.mark.parametrize("carrier", sorted(CARRIERS))
@pytest.mark.parametrize(
    ("fraction", "expected"),
    [(0.5, 0.5), (np.float32(0.5), 0.5), (np.float64(0.25), 0.25), (1, 1.0), (np.int64(3), 2.0)],
)
def test_both_curricula_accept_the_same_fractions(
    carrier: str, fraction: Any, expected: float
) -> None:
    made = CARRIERS[carrier](fraction)
    assert made.radius_fraction == expected
    assert type(made.radius_fraction) is float
    made.set_radius_fraction(fraction)
    assert made.radius_fraction == expected


@pytest.mark.parametrize("carrier", sorted(CARRIERS))
@pytest.mark.parametrize("fraction", [True, False, 0.0, -0.5, math.nan, math.inf, "0.5", None])
def test_both_curricula_refuse_the_same_fractions(carrier: str, fraction: Any) -> None:
    with pytest.raises(ValueError, match="radius fraction"):
        CARRIERS[carrier](fraction)
    made = CARRIERS[carrier](0.3)
    with pytest.raises(ValueError, match="radius fraction"):
        made.set_radius_fraction(fraction)
    assert made.radius_fraction == 0.3
    with pytest.raises(ValueError, match="radius fraction"):
        check_radius_fraction(fraction)


def test_radius_grows_linearly_to_the_full_radius() -> None:
    assert radius_fraction_at(0, 1000, 0.1, 0.5) == 0.1
    assert radius_fraction_at(250, 1000, 0.1, 0.5) == pytest.approx(0.1 + 1.9 / 2)
    assert radius_fraction_at(500, 1000, 0.1, 0.5) == FULL_RADIUS_FRACTION
    assert radius_fraction_at(900, 1000, 0.1, 0.5) == FULL_RADIUS_FRACTION
    # A zero growth fraction jumps to the full radius at the first step.
    assert radius_fraction_at(1, 1000, 0.1, 0.0) == FULL_RADIUS_FRACTION


def test_curriculum_matches_the_single_env_wrapper() -> None:
    """The native sampler draws the same targets as the TargetCurriculum wrapper."""
    kwargs = {"n_links": 4, "start": "random", "max_cycles": 10}
    ours = make_sb3_vec_env(num_envs=3, seed=5, curriculum=0.2, monitor=False, **kwargs)
    theirs = make_vec_env(
        "chain_env:NLinkChain-v0",
        n_envs=3,
        seed=5,
        env_kwargs=kwargs,
        wrapper_class=TargetCurriculum,
        wrapper_kwargs={"radius_fraction": 0.2},
    )
    assert ours.reset().tobytes() == theirs.reset().tobytes()
    rng = np.random.default_rng(0)
    for step in range(60):
        if step == 25:
            for env in (ours, theirs):
                env.env_method("set_radius_fraction", 0.7)
        actions = rng.uniform(-1, 1, (3, 4)).astype(np.float32)
        for a, b in zip(ours.step(actions)[:3], theirs.step(actions)[:3], strict=True):
            assert a.tobytes() == b.tobytes()
    with pytest.raises(ValueError, match="radius fraction"):
        DistanceCurriculum(0.0)
