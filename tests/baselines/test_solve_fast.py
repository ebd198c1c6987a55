"""The one-call path of ``solve`` (CCD, iCCD) and its compiled pieces: the same numbers as before.

``solve`` validates plain scalar settings once per process, runs the kernel, the wrap and the
forward-kinematics error in compiled code and computes the shape metrics on first access.
These tests pin that every number is the one the general path (``_solve_sequence``, the
reference kept for paths and the other methods) and numpy give, bit for bit.
"""

from __future__ import annotations

import sys
import warnings

import numpy as np
import pytest

from baselines import solve
from baselines.kernels import end_errors, pairwise_sum
from baselines.result import ShapeMetrics, shape_metrics, shape_metrics_batch
from chain_env.kinematics import count_link_crossings, end_point, forward_kinematics, wrap_angle
from chain_env.task import sample_targets

solve_module = sys.modules["baselines.solve"]  # the package exports the function ``solve``


def reference_shape(q: np.ndarray, lengths: np.ndarray) -> ShapeMetrics:
    bends = np.abs(wrap_angle(-q[1:]))
    return ShapeMetrics(
        total_bend=float(bends.sum()),
        max_bend=float(bends.max()) if bends.size else 0.0,
        crossings=count_link_crossings(forward_kinematics(q, lengths)),
    )


def random_chains(seed: int, sizes: list[int], per_size: int = 8):
    """Random configurations, a quarter of them on right angles (folds, collinear links)."""
    rng = np.random.default_rng(seed)
    for n in sizes:
        for k in range(per_size):
            q = rng.normal(0.0, rng.uniform(0.1, 3.0), n)
            if k % 4 == 0:
                q = np.round(q / (np.pi / 2)) * (np.pi / 2)
            lengths = np.ones(n) if k % 2 else rng.uniform(0.5, 2.0, n)
            yield q, lengths


SIZES = [*range(1, 40), 100, 128, 129, 255, 300, 1000]
FIELDS = ("reached", "cycles", "final_error", "joint_updates", "position_updates", "max_cycles",
          "waypoints", "waypoints_reached", "extra", "error_limit")  # fmt: skip


def test_pairwise_sum_is_numpys_sum_bit_for_bit() -> None:
    # numpy sums pairwise (8 running sums up to 128 values, halves above), not in turn.
    rng = np.random.default_rng(1)
    for n in [*range(0, 300), 1000, 1031, 5000]:
        values = rng.normal(size=n) * 10.0 ** rng.uniform(-3, 3, size=n)
        assert pairwise_sum(values) == values.sum(), n


def test_end_errors_is_numpys_forward_kinematics_bit_for_bit() -> None:
    rng = np.random.default_rng(2)
    for q, lengths in random_chains(2, SIZES, per_size=3):
        q = q * 5.0  # also angles beyond a turn, which the wrap folds back
        target = rng.uniform(-5.0, 5.0, 2)
        wrapped = q.copy()
        error = end_errors(wrapped[None], lengths, target[None])[0]
        np.testing.assert_array_equal(wrapped, wrap_angle(q))
        assert error == float(np.hypot(*(end_point(wrap_angle(q), lengths) - target)))


def test_crossings_and_shape_metrics_equal_the_numpy_reference() -> None:
    found = 0
    for q, lengths in random_chains(3, SIZES[:60]):
        expected = reference_shape(q, lengths)
        assert shape_metrics(q, lengths) == expected
        found += expected.crossings
    assert (
        found > 1000
    )  # the random chains do cross, often (the reference is kinematics.count_link_crossings)


def test_shape_metrics_batch_rows_equal_shape_metrics() -> None:
    rng = np.random.default_rng(4)
    for n in (1, 2, 3, 10, 129):
        q = rng.normal(0.0, 2.0, (25, n))
        lengths = rng.uniform(0.5, 2.0, n)
        total, largest, crossings = shape_metrics_batch(q, lengths)
        for r in range(25):
            assert shape_metrics(q[r], lengths) == ShapeMetrics(
                float(total[r]), float(largest[r]), int(crossings[r])
            )
    with pytest.raises(ValueError, match=r"\(N, n\)"):
        shape_metrics_batch(np.zeros(3), np.ones(3))


@pytest.mark.filterwarnings("ignore:max_step_deg=360.0 exceeds 180")
@pytest.mark.parametrize("method", ["ccd", "iccd"])
@pytest.mark.parametrize("n", [1, 2, 10, 37, 100])
@pytest.mark.parametrize("step", [1.0, 10.0, 100.0, 360.0])
def test_one_call_path_equals_the_general_path(method: str, n: int, step: float) -> None:
    # The reference is the general path every method and path goes through (the kernel's
    # Python front end, numpy's wrap and forward kinematics, the shape computed eagerly).
    rng = np.random.default_rng(n)
    lengths = rng.uniform(0.5, 1.5, n) if n % 2 else np.ones(n)
    targets = sample_targets(rng, lengths, size=6)
    starts = [None, rng.uniform(-np.pi, np.pi, n)]
    for k, target in enumerate(targets):
        q0 = starts[k % 2]
        fast = solve(method, n, tuple(target.tolist()), step, q0=q0, link_lengths=lengths,
                     max_cycles=3000)  # fmt: skip
        start = np.zeros(n) if q0 is None else q0
        slow = solve_module._solve_sequence(
            method, lengths, start, target[None, :], np.radians(step), 0.01, 3000
        )
        for field in FIELDS:
            assert getattr(fast, field) == getattr(slow, field), field
        np.testing.assert_array_equal(fast.q, slow.q)
        assert fast.shape == reference_shape(slow.q, lengths)


def test_shape_is_computed_on_first_access_only() -> None:
    result = solve("ccd", 30, 2, 1.0)
    assert "shape" not in result.__dict__  # a caller who wants cycles does not pay for it
    assert result.crossings == result.shape.crossings
    assert "shape" in result.__dict__
    row = result.as_row()
    assert (row["total_bend"], row["max_bend"], row["crossings"]) == (
        result.total_bend,
        result.max_bend,
        result.crossings,
    )
    assert "link_lengths" not in row and "q" not in row


def test_cached_settings_keep_their_types_apart() -> None:
    # 10, 10.0 and True hash alike; a cached chain for 10 must not let 10.0 or True through.
    solve("ccd", 10, 1, 10.0)
    for bad in (10.0, True):
        with pytest.raises(ValueError, match="n_links"):
            solve("ccd", bad, 1, 10.0)
    assert solve("ccd", 10, 1, 10).cycles == solve("ccd", 10, 1, 10.0).cycles
    assert solve("ccd", np.int64(10), 1, np.float64(10.0)).cycles == solve("ccd", 10, 1, 10).cycles


def test_suspicious_settings_warn_at_every_call() -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(3):
            solve("ccd", 5, 1, 200.0)
    assert sum("exceeds 180" in str(w.message) for w in caught) == 3


@pytest.mark.parametrize("scale", [1.0, 1.0 + 5e-10])
def test_targets_on_the_border_are_reachable_without_warning(scale: float) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        solve("ccd", 4, (4.0 * scale, 0.0), 10.0)
        solve("ccd", 4, [0.0, 4.0 * scale], 10.0)


@pytest.mark.parametrize("target", [(4.0 * (1 + 3e-9), 0.0), (9.0, 1.0), np.array([0.0, 5.0])])
def test_targets_beyond_reach_warn(target: object) -> None:
    with pytest.warns(UserWarning, match="outside the reachable region"):
        result = solve("ccd", 4, target, 10.0, max_cycles=50)
    # Just out of reach is within the error limit of the straight chain: reached, honestly.
    assert result.reached == (float(np.hypot(*target)) - 4.0 < 0.01)


@pytest.mark.parametrize(
    ("target", "match"),
    [((np.nan, 1.0), "finite"), ((1.0, np.inf), "finite"), ((1.0, 2.0, 3.0), "shape"),
     ((1.0, None), "target"), (4, "paper point")],
)  # fmt: skip
def test_fast_target_check_still_names_bad_targets(target: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        solve("ccd", 4, target, 10.0)
