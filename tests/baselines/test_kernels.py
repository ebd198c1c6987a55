"""The compiled CCD / iCCD kernel against the contract: schedule, cycle, cost model, drift."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.kernels import run_cyclic
from baselines.result import position_updates_for
from chain_env.kinematics import forward_kinematics, signed_angle, wrap_angle
from chain_env.schedules import joint_at, joint_sequence
from chain_env.task import paper_point


def spec_reference(
    schedule: str,
    lengths: np.ndarray,
    q0: np.ndarray,
    target: np.ndarray,
    max_step: float,
    error_limit: float,
    max_cycles: int,
) -> tuple[np.ndarray, int]:
    """The contract's cycle, literally: atan2, clip, full forward kinematics each cycle."""
    q = np.array(q0, dtype=np.float64)
    n = q.shape[0]
    p = forward_kinematics(q, lengths)
    if np.hypot(*(p[-1] - target)) < error_limit:
        return q, 0
    for cycle in range(max_cycles):
        i = joint_at(schedule, cycle, n)
        delta = float(signed_angle(p[-1] - p[i], target - p[i]))
        q[i] += min(max(delta, -max_step), max_step)
        p = forward_kinematics(q, lengths)
        if np.hypot(*(p[-1] - target)) < error_limit:
            return q, cycle + 1
    return q, max_cycles


def angle_gap(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(wrap_angle(np.asarray(a) - np.asarray(b))).max())


@pytest.mark.parametrize("schedule", ["ccd", "iccd"])
@pytest.mark.parametrize("n", [1, 2, 3, 4, 7])
def test_trace_follows_spec_schedule(schedule: str, n: int) -> None:
    # An unreachable target keeps the kernel running to its cap; three iCCD rounds include the
    # window restart after pass n.
    cycles = 3 * n * (n + 1) // 2 + 5
    run = run_cyclic(
        schedule, np.ones(n), np.zeros(n), np.array([-5.0 * n, 1.0]), 0.1, 0.01, cycles,
        record=True,
    )  # fmt: skip
    assert run.cycles == cycles
    assert run.joints is not None
    np.testing.assert_array_equal(run.joints, joint_sequence(schedule, n, cycles))
    assert run.position_updates == position_updates_for(run.joints, n)


@pytest.mark.parametrize("schedule", ["ccd", "iccd"])
def test_capped_runs_move_the_scheduled_joint(schedule: str) -> None:
    # Without the trace: stop the kernel after k cycles for k = 1..K and see which joint moved.
    rng = np.random.default_rng(3)
    n = 5
    lengths = rng.uniform(0.5, 1.5, n)
    q0 = rng.uniform(-1.0, 1.0, n)
    target = np.array([0.4, 1.9])
    previous = q0
    for k in range(1, 3 * n * (n + 1) // 2 + 1):
        q = run_cyclic(schedule, lengths, q0, target, 0.05, 1e-12, k).q
        moved = np.flatnonzero(np.abs(wrap_angle(q - previous)) > 1e-13)
        assert moved.tolist() == [joint_at(schedule, k - 1, n)], f"cycle {k}"
        previous = q


@pytest.mark.parametrize("schedule", ["ccd", "iccd"])
@pytest.mark.parametrize(
    ("n", "point", "step_deg"),
    [(2, 1, 1.0), (3, 3, 10.0), (5, 2, 100.0), (6, 3, 180.0), (10, 3, 10.0), (10, 1, 100.0)],
)
def test_kernel_matches_spec_reference(schedule: str, n: int, point: int, step_deg: float) -> None:
    lengths = np.ones(n)
    target = paper_point(point, lengths)
    step = math.radians(step_deg)
    q_ref, cycles_ref = spec_reference(
        schedule, lengths, np.zeros(n), target, step, 0.01, 10000 * n
    )
    run = run_cyclic(schedule, lengths, np.zeros(n), target, step, 0.01, 10000 * n)
    assert run.cycles == cycles_ref
    assert run.reached
    assert angle_gap(run.q, q_ref) < 1e-9


def test_kernel_matches_reference_from_random_starts() -> None:
    rng = np.random.default_rng(11)
    for _ in range(12):
        n = int(rng.integers(2, 9))
        lengths = rng.uniform(0.3, 1.5, n)
        q0 = rng.uniform(-np.pi, np.pi, n)
        radius = rng.uniform(0.2, 0.9) * lengths.sum()
        angle = rng.uniform(-np.pi, np.pi)
        target = radius * np.array([math.cos(angle), math.sin(angle)])
        step = math.radians(float(rng.choice([1.0, 10.0, 45.0, 100.0, 180.0])))
        schedule = str(rng.choice(["ccd", "iccd"]))
        q_ref, cycles_ref = spec_reference(schedule, lengths, q0, target, step, 0.01, 2000)
        run = run_cyclic(schedule, lengths, q0, target, step, 0.01, 2000)
        assert run.cycles == cycles_ref
        assert angle_gap(run.q, q_ref) < 1e-9


@pytest.mark.parametrize("schedule", ["ccd", "iccd"])
def test_end_point_does_not_drift_over_a_million_cycles(schedule: str) -> None:
    # A far target and a tiny step keep every joint moving for the whole million cycles.
    n = 100
    lengths = np.ones(n)
    run = run_cyclic(schedule, lengths, np.zeros(n), np.array([-300.0, 1.0]), 1.7e-4, 0.01, 10**6)
    assert run.cycles == 10**6
    assert not run.reached
    assert run.joint_moves > 0.99 * 10**6
    fk_end = forward_kinematics(run.q, lengths)[-1]
    np.testing.assert_allclose(run.end_point, fk_end, rtol=0.0, atol=1e-9)


def test_cost_model_hand_worked() -> None:
    # n = 3, four cycles: CCD visits joints 2, 1, 0, 2 -> 1 + 2 + 3 + 1; iCCD 2, 2, 1, 2 -> 5.
    far = np.array([-20.0, 1.0])
    ccd = run_cyclic("ccd", np.ones(3), np.zeros(3), far, 0.1, 0.01, 4)
    iccd = run_cyclic("iccd", np.ones(3), np.zeros(3), far, 0.1, 0.01, 4)
    assert (ccd.cycles, ccd.position_updates) == (4, 7)
    assert (iccd.cycles, iccd.position_updates) == (4, 5)


def test_zero_vector_does_not_move() -> None:
    # Target on the joint itself: w = 0, so delta = 0 ("A cycle", step 2); the joint stays put.
    lengths = np.array([1.0, 1.0])
    run = run_cyclic("ccd", lengths, np.zeros(2), np.array([1.0, 0.0]), 0.5, 1e-6, 1)
    assert run.joint_moves == 0
    np.testing.assert_array_equal(run.q, [0.0, 0.0])


def test_half_turn_takes_the_positive_sign() -> None:
    # u and w opposite: atan2(+0, -1) = +pi, so the clamped step is +max_step (the contract's).
    run = run_cyclic("ccd", np.ones(1), np.zeros(1), np.array([-1.0, 0.0]), 0.25, 1e-6, 1)
    assert run.q[0] == pytest.approx(0.25, abs=1e-15)


def test_bad_schedule_and_shapes() -> None:
    with pytest.raises(ValueError, match="schedule"):
        run_cyclic("fabrik", np.ones(2), np.zeros(2), np.ones(2), 0.1, 0.01, 5)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="shapes"):
        run_cyclic("ccd", np.ones(2), np.zeros(3), np.ones(2), 0.1, 0.01, 5)
