"""The comparators: Jacobian transpose, DLS, FABRIK and the two-joint plan."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines import METHODS, solve, solve_path
from baselines.fabrik import execute_moves, moves_to, run_fabrik
from baselines.jacobian import DLS_DAMPING, jacobian_delta, run_jacobian
from baselines.two_joint import balanced_joints, plan_two_joint
from chain_env.kinematics import end_point, forward_kinematics, wrap_angle
from chain_env.task import paper_path, paper_point

COMPARATORS = ("jt", "dls", "fabrik", "two_joint")


def fk_error(q: np.ndarray, target: np.ndarray, lengths: np.ndarray | None = None) -> float:
    return float(np.hypot(*(forward_kinematics(q, lengths)[-1] - target)))


@pytest.mark.parametrize("method", COMPARATORS)
@pytest.mark.parametrize("n", [2, 10, 20])
@pytest.mark.parametrize("point", [1, 2, 3])
def test_comparators_reach_paper_points(method: str, n: int, point: int) -> None:
    target = paper_point(point, np.ones(n))
    r = solve(method, n, point, 10.0)
    assert r.reached, r
    assert r.final_error == pytest.approx(fk_error(r.q, target), abs=1e-12)
    assert r.final_error < 0.01
    assert np.all(r.q > -math.pi) and np.all(r.q <= math.pi)
    assert r.cycles >= 1 and r.joint_updates >= r.cycles
    assert r.time_s >= 0.0


@pytest.mark.parametrize("method", COMPARATORS)
def test_comparators_report_unreachable_honestly(method: str) -> None:
    with pytest.warns(UserWarning, match="outside the reachable region"):
        r = solve(method, 4, (0.0, 6.0), 10.0, max_cycles=500)
    assert not r.reached and r.waypoints_reached == 0
    # Nothing gets nearer than the stretched chain, 2 away.
    assert r.final_error >= 2.0 - 1e-9
    assert r.final_error == pytest.approx(fk_error(r.q, np.array([0.0, 6.0])), abs=1e-12)
    if method in ("jt", "dls"):
        assert r.cycles == 500


@pytest.mark.parametrize("method", COMPARATORS)
def test_comparators_start_within_limit(method: str) -> None:
    r = solve(method, 3, (2.998, 0.0), 10.0)
    assert (r.reached, r.cycles, r.joint_updates, r.position_updates) == (True, 0, 0, 0)


# --- Jacobian transpose and DLS ------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["jt", "dls"])
def test_jacobian_steps_within_limit_and_counted(mode: str) -> None:
    rng = np.random.default_rng(5)
    n = 6
    lengths = rng.uniform(0.5, 1.5, n)
    q0 = rng.uniform(-1.0, 1.0, n)
    target = np.array([1.0, 2.0])
    step = math.radians(5.0)
    previous = q0
    for k in range(1, 15):
        r = solve(mode, n, target, 5.0, q0=q0, link_lengths=lengths, max_cycles=k, error_limit=1e-6)
        moved = np.abs(wrap_angle(r.q - previous))
        assert moved.max() <= step + 1e-12
        previous = r.q
    run = run_jacobian(mode, lengths, q0, target, step, 1e-6, 14)  # type: ignore[arg-type]
    # Every joint moves in every step from here, so the cost model is n per step.
    assert run.steps == 14
    assert run.joint_updates == n * 14
    assert run.position_updates == n * 14


@pytest.mark.parametrize("mode", ["jt", "dls"])
def test_jacobian_delta_is_the_kernel_step(mode: str) -> None:
    lengths = np.array([1.0, 0.7, 1.2, 0.4])
    q0 = np.array([0.3, -0.5, 0.8, 0.1])
    target = np.array([-0.5, 1.8])
    step = math.radians(10.0)
    delta = jacobian_delta(mode, lengths, q0, target, step)  # type: ignore[arg-type]
    assert np.all(np.abs(delta) <= step)
    one = run_jacobian(mode, lengths, q0, target, step, 1e-6, 1)  # type: ignore[arg-type]
    np.testing.assert_allclose(wrap_angle(q0 + delta), one.q, atol=1e-15)


def test_jt_step_is_buss_alpha_times_gradient() -> None:
    # Unclipped (huge max step): dq = alpha J^T r with alpha = |J^T r|^2 / |J J^T r|^2.
    lengths = np.ones(3)
    q = np.array([0.2, 0.4, -0.3])
    target = np.array([1.0, 1.5])
    p = forward_kinematics(q, lengths)
    e = p[-1]
    r = target - e
    jac = np.stack([-(e[1] - p[:-1, 1]), e[0] - p[:-1, 0]])  # shape (2, n)
    g = jac.T @ r
    alpha = (g @ g) / np.sum((jac @ g) ** 2)
    np.testing.assert_allclose(
        jacobian_delta("jt", lengths, q, target, 10.0), alpha * g, rtol=1e-12
    )


def test_dls_step_formula_and_default_damping() -> None:
    lengths = np.array([1.0, 2.0, 0.5])
    q = np.array([0.1, 0.9, -0.4])
    target = np.array([0.5, 2.0])
    p = forward_kinematics(q, lengths)
    e = p[-1]
    jac = np.stack([-(e[1] - p[:-1, 1]), e[0] - p[:-1, 0]])
    lam = DLS_DAMPING * lengths.sum()
    expected = jac.T @ np.linalg.solve(jac @ jac.T + lam**2 * np.eye(2), target - e)
    np.testing.assert_allclose(
        jacobian_delta("dls", lengths, q, target, 10.0), expected, rtol=1e-12
    )
    assert solve("dls", 3, target, 10.0, link_lengths=lengths).extra["damping"] == lam
    with pytest.raises(ValueError, match="damping"):
        run_jacobian("dls", lengths, q, target, 0.1, 0.01, 5, damping=-1.0)
    with pytest.raises(ValueError, match="mode"):
        jacobian_delta("ccd", lengths, q, target, 0.1)  # type: ignore[arg-type]


# --- FABRIK ---------------------------------------------------------------------------------------


def test_moves_to_hand_worked() -> None:
    # Turns 0.25, -0.1 and 0 rad with 0.1 rad moves: 3 + 1 + 0 moves, costing 3*3 + 1*2.
    assert moves_to(np.zeros(3), np.array([0.25, -0.1, 0.0]), 0.1) == (4, 11)
    # The turn is taken the short way round: from 3 rad to -3 rad is 0.28 rad.
    assert moves_to(np.array([3.0]), np.array([-3.0]), 0.1) == (3, 3)


def test_fabrik_counts_moves_from_its_pose() -> None:
    lengths = np.ones(8)
    q0 = np.linspace(-0.3, 0.4, 8)
    target = paper_point(3, lengths)
    run = run_fabrik(lengths, q0, target, math.radians(10.0), 0.01)
    assert run.converged and 1 <= run.iterations <= run.max_iterations
    assert fk_error(run.q, target) < 0.01
    cycles, position_updates = moves_to(q0, run.q, math.radians(10.0))
    assert (run.cycles, run.position_updates, run.joint_updates) == (
        cycles, position_updates, cycles,
    )  # fmt: skip
    r = solve("fabrik", 8, 3, 10.0, q0=q0)
    assert (r.cycles, r.extra["iterations"]) == (run.cycles, run.iterations)
    np.testing.assert_allclose(r.q, run.q, atol=1e-15)


def test_fabrik_iteration_cap_and_stretch() -> None:
    lengths = np.ones(5)
    capped = run_fabrik(lengths, np.zeros(5), np.array([-2.0, 2.0]), 0.1, 1e-12, max_iterations=2)
    assert capped.iterations == 2 and not capped.converged
    far = run_fabrik(lengths, np.zeros(5), np.array([0.0, 9.0]), 0.1, 0.01)
    assert far.iterations == 1 and not far.converged
    np.testing.assert_allclose(far.q, [math.pi / 2, 0, 0, 0, 0], atol=1e-12)
    with pytest.raises(ValueError, match="max_iterations"):
        run_fabrik(lengths, np.zeros(5), np.array([1.0, 1.0]), 0.1, 0.01, max_iterations=0)


def test_fabrik_inner_hole_is_not_reached() -> None:
    # A long first link leaves a hole of radius 1 around the base; FABRIK runs to its cap.
    lengths = np.array([3.0, 1.0, 1.0])
    with pytest.warns(UserWarning):
        r = solve("fabrik", 3, (0.2, 0.1), 10.0, link_lengths=lengths)
    assert not r.reached
    assert r.extra["iterations"] == r.extra["max_iterations"]


# --- Two-joint plan ------------------------------------------------------------------------------


def test_two_joint_known_answers() -> None:
    # n = 10, a = b = 5. Point 1 (5, 5): q_5 = 90 deg, q_0 = 0 -> 90 one-degree moves.
    r = solve("two_joint", 10, 1, 1.0)
    assert (r.reached, r.cycles, r.extra["second_joint"]) == (True, 90, 5)
    expected = np.zeros(10)
    expected[5] = math.pi / 2
    np.testing.assert_allclose(r.q, expected, atol=1e-12)
    assert r.position_updates == 90 * (10 - 5)
    # Point 2 (0, 5): cos q_5 = -1/2, q_5 = +-120 deg, q_0 = 90 -+ 60 deg; the ccw elbow needs
    # 30 + 120 = 150 moves, the cw one 150 + 120.
    r2 = solve("two_joint", 10, 2, 1.0)
    assert (r2.cycles, r2.extra["elbow"]) == (150, "ccw")
    assert r2.position_updates == 30 * 10 + 120 * 5
    np.testing.assert_allclose(r2.q[[0, 5]], np.radians([30.0, 120.0]), atol=1e-12)


def test_two_joint_straightens_a_bent_start() -> None:
    q0 = np.zeros(10)
    q0[3] = 0.35  # four 0.1 rad moves to straighten, costing 4 * (10 - 3)
    bent = plan_two_joint(np.ones(10), q0, paper_point(1, np.ones(10)), 0.1)
    straight = plan_two_joint(np.ones(10), np.zeros(10), paper_point(1, np.ones(10)), 0.1)
    assert bent.cycles == straight.cycles + 4
    assert bent.position_updates == straight.position_updates + 4 * 7
    assert bent.q[3] == 0.0


def test_two_joint_balanced_choice_and_hole() -> None:
    assert balanced_joints([1.0] * 6) == [3]
    assert balanced_joints([1.0] * 7) == [3, 4]
    assert balanced_joints([0.5, 0.5, 2.0, 1.0]) == [2, 3]
    assert balanced_joints([1.0]) == []
    # Odd n: the balanced arm misses |t| < 1 and says so.
    r = solve("two_joint", 5, (0.5, 0.0), 10.0)
    assert not r.reached and r.extra["elbow"] == "folded"
    assert r.final_error == pytest.approx(0.5, abs=1e-12)
    # Even n reaches the base itself.
    assert solve("two_joint", 6, (0.0, 0.0), 10.0).reached


def test_two_joint_one_link() -> None:
    r = solve("two_joint", 1, (0.0, 1.0), 30.0)
    assert (r.reached, r.cycles, r.extra["second_joint"]) == (True, 3, None)


# --- Paths ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", COMPARATORS)
def test_comparator_paths_carry_the_configuration(method: str) -> None:
    n = 6
    waypoints = paper_path(3, np.ones(n))
    r = solve_path(method, n, 3, 10.0)
    q = np.zeros(n)
    cycles = updates = 0
    for waypoint in waypoints:
        step = solve(method, n, waypoint, 10.0, q0=q)
        assert step.reached
        q = step.q
        cycles += step.cycles
        updates += step.position_updates
    assert r.reached and r.waypoints_reached == waypoints.shape[0]
    assert (r.cycles, r.position_updates) == (cycles, updates)
    np.testing.assert_allclose(r.q, q, atol=1e-12)
    if method == "fabrik":
        assert r.extra["iterations"] >= waypoints.shape[0] - 1


# --- The cap holds for every method --------------------------------------------------------------


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("cap", [1, 5])
def test_every_method_stops_at_the_cap_and_reports_honestly(method: str, cap: int) -> None:
    # Point 3 of a 10-link chain takes every method more than 5 cycles at 10 degrees.
    r = solve(method, 10, 3, 10.0, max_cycles=cap)
    assert r.cycles <= cap
    assert not r.reached
    target = np.array([-5.0, 5.0])
    assert r.final_error == pytest.approx(float(np.hypot(*(end_point(r.q) - target))), abs=1e-12)


@pytest.mark.parametrize("method", ["fabrik", "two_joint"])
def test_plans_longer_than_the_default_cap_are_cut(method: str) -> None:
    # At 0.001 degrees the plans need about 180 000 moves; the cap is 10000 n = 100 000.
    r = solve(method, 10, 3, 0.001)
    assert (r.reached, r.cycles, r.max_cycles) == (False, 100_000, 100_000)
    assert r.position_updates <= 10 * r.cycles


def test_execute_moves_goes_in_ccd_order_and_stops_at_the_cap() -> None:
    step = math.radians(10.0)
    q0 = np.zeros(3)
    goal = np.array([0.25, -0.6, 0.5])  # 2, 4 and 3 moves: 9 in all
    q, cycles, updates = execute_moves(q0, goal, step, 100)
    np.testing.assert_array_equal(q, goal)
    assert (cycles, updates) == (9, 2 * 3 + 4 * 2 + 3 * 1) == moves_to(q0, goal, step)
    # Cut after 5 moves: joint 2 done (3 moves), joint 1 turned by 2 whole steps, joint 0 not.
    q, cycles, updates = execute_moves(q0, goal, step, 5)
    np.testing.assert_allclose(q, [0.0, -2 * step, 0.5], atol=1e-15)
    assert (cycles, updates) == (5, 3 * 1 + 2 * 2)


def test_move_counts_do_not_overflow() -> None:
    # A half turn in steps of 1e-9 degrees: 1.8e11 moves per joint, exact as Python ints.
    cycles, updates = moves_to(np.zeros(2), np.array([math.pi, math.pi]), math.radians(1e-9))
    assert cycles == 2 * 180_000_000_000 and updates == 3 * 180_000_000_000
