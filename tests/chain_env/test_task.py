"""The reaching task: paper targets and paths, sampling, reward and observation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from chain_env import kinematics, task


@pytest.mark.parametrize("n", [1, 2, 10, 55, 100])
def test_paper_points_for_unit_links(n: int) -> None:
    lengths = np.ones(n)
    assert task.paper_point(1, lengths).tolist() == [n / 2, n / 2]
    assert task.paper_point(2, lengths).tolist() == [0.0, n / 2]
    assert task.paper_point(3, lengths).tolist() == [-n / 2, n / 2]


def test_paper_points_scale_with_total_length() -> None:
    lengths = [0.5, 2.0, 1.5]  # L = 4
    assert task.paper_point(1, lengths).tolist() == [2.0, 2.0]
    assert task.paper_point(3, lengths).tolist() == [-2.0, 2.0]


@pytest.mark.parametrize("bad", [0, 4, -1, True, "1", 1.5])
def test_paper_point_rejects_bad_index(bad: object) -> None:
    with pytest.raises(ValueError, match="paper point"):
        task.paper_point(bad, [1.0] * 3)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="paper path"):
        task.paper_path(bad, [1.0] * 3)  # type: ignore[arg-type]


@pytest.mark.parametrize("n", [10, 20, 50, 100])
@pytest.mark.parametrize("k", task.PAPER_PATHS)
def test_paper_paths(n: int, k: int) -> None:
    lengths = np.ones(n)
    start = np.array([float(n), 0.0])
    goal = task.paper_point(k, lengths)
    path = task.paper_path(k, lengths)
    m = math.ceil(np.hypot(*(goal - start)) / task.DEFAULT_PATH_SPACING)
    assert path.shape == (m, 2)
    np.testing.assert_array_equal(path[-1], goal)
    steps = np.diff(np.vstack((start, path)), axis=0)
    # m equal steps, none longer than the spacing, all along the straight segment.
    np.testing.assert_allclose(np.hypot(*steps.T), np.hypot(*(goal - start)) / m, rtol=1e-9)
    assert np.hypot(*steps.T).max() <= task.DEFAULT_PATH_SPACING + 1e-12
    direction = (goal - start) / np.hypot(*(goal - start))
    cross = steps[:, 0] * direction[1] - steps[:, 1] * direction[0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-9)
    j = np.arange(1, m + 1)[:, None]
    np.testing.assert_allclose(path, start + (goal - start) * j / m, atol=1e-12)
    # Every waypoint is reachable.
    assert (np.hypot(*path.T) <= n + 1e-9).all()


def test_path_spacing_is_a_parameter() -> None:
    lengths = np.ones(10)
    coarse = task.paper_path(2, lengths, spacing=2.0)
    assert coarse.shape[0] == math.ceil(math.hypot(10.0, 5.0) / 2.0)
    assert task.straight_path([1.0, 1.0], [1.0, 1.0], 0.5).tolist() == [[1.0, 1.0]]
    for bad in (0.0, -1.0, float("nan"), float("inf"), "0.5"):
        with pytest.raises(ValueError, match="spacing"):
            task.straight_path([0.0, 0.0], [1.0, 0.0], bad)  # type: ignore[arg-type]


def test_check_reachable() -> None:
    lengths = [1.0] * 4
    np.testing.assert_array_equal(task.check_reachable((4.0, 0.0), lengths), [4.0, 0.0])
    assert task.check_reachable((0.0, 0.0), lengths).tolist() == [0.0, 0.0]
    with pytest.raises(ValueError, match=r"\[4\.5, 0\.0\] is outside"):
        task.check_reachable((4.5, 0.0), lengths)
    # An annulus: with a long first link the base's neighbourhood is out of reach.
    with pytest.raises(ValueError, match="outside the reachable region 1"):
        task.check_reachable((0.5, 0.0), [3.0, 1.0, 1.0])
    for bad in ((np.nan, 0.0), (1.0,), "point1", None):
        with pytest.raises(ValueError, match="target"):
            task.check_reachable(bad, lengths)


@pytest.mark.parametrize("lengths", [[1.0] * 10, [3.0, 1.0, 0.5], [2.0]])
def test_sample_targets_cover_the_annulus_uniformly(lengths: list[float]) -> None:
    rng = np.random.default_rng(3)
    r_min, r_max = kinematics.reach_limits(lengths)
    targets = task.sample_targets(rng, lengths, size=20000)
    assert targets.shape == (20000, 2)
    r = np.hypot(*targets.T)
    assert (r >= r_min * (1 - 1e-12)).all() and (r <= r_max * (1 + 1e-12)).all()
    if r_max > r_min:
        # Uniform in area: r^2 is uniform on [r_min^2, r_max^2].
        u = (r**2 - r_min**2) / (r_max**2 - r_min**2)
        hist = np.histogram(u, bins=10, range=(0, 1))[0] / u.size
        np.testing.assert_allclose(hist, 0.1, atol=0.015)
    angle_hist = np.histogram(np.arctan2(targets[:, 1], targets[:, 0]), bins=8)[0] / r.size
    np.testing.assert_allclose(angle_hist, 1 / 8, atol=0.015)
    single = task.sample_targets(np.random.default_rng(3), lengths)
    assert single.shape == (2,)
    np.testing.assert_array_equal(single, task.sample_targets(np.random.default_rng(3), lengths))


def test_sample_angles() -> None:
    q = task.sample_angles(np.random.default_rng(0), 7, size=1000)
    assert q.shape == (1000, 7)
    assert (q >= -np.pi).all() and (q < np.pi).all()
    assert task.sample_angles(np.random.default_rng(0), 7).shape == (7,)


@pytest.mark.parametrize("cyclic", [False, True])
@pytest.mark.parametrize("n", [1, 2, 10])
def test_observation_size_and_bounds(n: int, cyclic: bool) -> None:
    size = task.observation_size(n, cyclic)
    assert size == 2 * n + 8 + (n + 2 if cyclic else 0)
    low, high = task.observation_bounds(n, cyclic)
    assert low.dtype == high.dtype == np.float32
    assert low.shape == high.shape == (size,)
    assert (low < high).all()
    np.testing.assert_array_equal(high[2 * n + 4 : 2 * n + 6], 2.0)


@pytest.mark.parametrize("cyclic", [False, True])
def test_build_observation_stays_in_bounds_and_batches(cyclic: bool) -> None:
    rng = np.random.default_rng(11)
    n, batch = 6, 500
    lengths = rng.uniform(0.5, 1.5, n)
    total = float(lengths.sum())
    q = rng.uniform(-10, 10, (batch, n))
    p = kinematics.forward_kinematics(q, lengths)
    target = task.sample_targets(rng, lengths, size=batch)
    joint = rng.integers(0, n, batch) if cyclic else None
    pivot = p[np.arange(batch), joint] if cyclic else None
    obs = task.build_observation(q, p[:, -1], target, total, 0.01, joint, pivot)
    low, high = task.observation_bounds(n, cyclic)
    assert obs.dtype == np.float32 and obs.shape == (batch, task.observation_size(n, cyclic))
    assert ((obs >= low) & (obs <= high)).all()
    np.testing.assert_allclose(obs[:, :n], np.cos(q), atol=1e-7)
    np.testing.assert_allclose(obs[:, 2 * n + 2 : 2 * n + 4], target / total, atol=1e-7)
    for b in (0, 17, batch - 1):
        one = task.build_observation(
            q[b],
            p[b, -1],
            target[b],
            total,
            0.01,
            None if joint is None else joint[b],
            None if pivot is None else pivot[b],
        )
        np.testing.assert_array_equal(one, obs[b])
    if cyclic:
        np.testing.assert_array_equal(obs[:, 2 * n + 8 : 3 * n + 8].argmax(axis=1), joint)
        np.testing.assert_array_equal(obs[:, 2 * n + 8 : 3 * n + 8].sum(axis=1), 1.0)
        np.testing.assert_allclose(np.hypot(obs[:, -2], obs[:, -1]), 1.0, atol=1e-6)


def test_cyclic_direction_rows_are_one_zero_for_a_zero_vector() -> None:
    q = np.zeros(3)
    end = np.array([3.0, 0.0])
    # Target on the pivot: w = 0.
    obs = task.build_observation(q, end, [2.0, 0.0], 3.0, 0.01, 2, [2.0, 0.0])
    assert obs[-2:].tolist() == [1.0, 0.0]
    # Target straight ahead of u: angle 0; to the left: +90 degrees.
    ahead = task.build_observation(q, end, [2.5, 0.0], 3.0, 0.01, 0, [0.0, 0.0])
    assert ahead[-2:].tolist() == [1.0, 0.0]
    left = task.build_observation(q, end, [0.0, 3.0], 3.0, 0.01, 0, [0.0, 0.0])
    np.testing.assert_allclose(left[-2:], [0.0, 1.0], atol=1e-7)


def test_is_success_is_strict_and_batched() -> None:
    assert task.is_success(0.01, 0.01) == np.False_
    assert task.is_success([0.0, 0.00999, 0.01, 1.0], 0.01).tolist() == [True, True, False, False]
