"""``solve`` and ``solve_path`` for CCD and iCCD: the contract's properties, known answers."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from baselines import METHODS, SolveResult, solve, solve_path
from chain_env.config import ChainConfig
from chain_env.kinematics import end_point, forward_kinematics, wrap_angle
from chain_env.schedules import joint_at
from chain_env.task import paper_path, paper_point

CYCLIC = ("ccd", "iccd")


def angle_gap(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(wrap_angle(np.asarray(a) - np.asarray(b))).max())


def fk_error(result: SolveResult, target: np.ndarray, lengths: np.ndarray | None = None) -> float:
    return float(np.hypot(*(forward_kinematics(result.q, lengths)[-1] - target)))


@pytest.mark.parametrize("method", METHODS)
def test_every_method_solves_and_reports_itself(method: str) -> None:
    # Every name in METHODS is dispatched to a solver that reaches an easy target and reports
    # its own name, an honest flag (error recomputed by FK) and costs within the cap.
    target = np.array([3.0, 2.0])
    r = solve(method, 5, target, 10.0)
    assert r.method == method
    assert r.reached and r.final_error < 0.01
    assert fk_error(r, target) == pytest.approx(r.final_error, abs=1e-12)
    assert 1 <= r.cycles <= r.max_cycles == 50_000
    assert r.joint_updates >= r.cycles if method in ("jt", "dls") else r.joint_updates >= 1


def test_unknown_method_is_named() -> None:
    with pytest.raises(ValueError, match="'newton'"):
        solve("newton", 5, 1, 10.0)


def test_config_gives_the_chain_settings() -> None:
    # A ChainConfig (an environment's settings) instead of the arguments; the arguments given
    # beside it replace its values, as in the environments.
    config = ChainConfig(n_links=12, max_step_deg=5.0, link_lengths=0.5, max_cycles=77)
    by_config = solve("ccd", target=1, config=config)
    by_args = solve("ccd", 12, 1, 5.0, link_lengths=0.5, max_cycles=77)
    assert (by_config.cycles, by_config.reached, by_config.max_cycles) == (
        by_args.cycles,
        by_args.reached,
        77,
    )
    np.testing.assert_array_equal(by_config.q, by_args.q)
    assert solve("ccd", target=1, config=config, max_cycles=5).max_cycles == 5
    with pytest.raises(ValueError, match="n_links and max_step_deg are required"):
        solve("ccd", target=1)
    with pytest.raises(ValueError, match="config must be a ChainConfig"):
        solve("ccd", target=1, config={"n_links": 3})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="target is required"):
        solve("ccd", 3, max_step_deg=10.0)


# --- Known answers computed by hand -------------------------------------------------------------


@pytest.mark.parametrize("method", CYCLIC)
def test_one_link_known_answer(method: str) -> None:
    # One unit link, target at 25 deg, 10 deg steps: 10 + 10 + 5. After two cycles the error is
    # 2 sin(2.5 deg) = 0.087 > 0.01, after the third it is 0.
    target = (math.cos(math.radians(25.0)), math.sin(math.radians(25.0)))
    r = solve(method, 1, target, 10.0)
    assert (r.reached, r.cycles, r.joint_updates, r.position_updates) == (True, 3, 3, 3)
    assert r.q[0] == pytest.approx(math.radians(25.0), abs=1e-12)
    assert r.final_error < 1e-12
    assert (r.total_bend, r.max_bend, r.crossings) == (0.0, 0.0, 0)


def test_one_link_half_turn() -> None:
    # Target straight behind: delta = +pi (atan2(+0, -1)), clamped to +10 deg each cycle, so
    # 18 cycles end at q = pi, reported as pi in (-pi, pi].
    r = solve("ccd", 1, (-1.0, 0.0), 10.0)
    assert (r.reached, r.cycles) == (True, 18)
    assert r.q[0] == pytest.approx(math.pi, abs=1e-12)


def test_two_links_ccd_known_answer() -> None:
    # Cycle 1, joint 1: w is 85 deg away, clamped to 45 deg; the end is (1 + cos45, sin45) at
    # 22.5 deg, as far from the base as the target (built as that point turned by 30 deg).
    # Cycle 2, joint 0: delta = 30 deg < 45, aligning the end with the target exactly.
    radius = math.hypot(1.0 + math.cos(math.pi / 4), math.sin(math.pi / 4))
    angle = math.radians(22.5 + 30.0)
    target = (radius * math.cos(angle), radius * math.sin(angle))
    r = solve("ccd", 2, target, 45.0)
    assert (r.reached, r.cycles, r.position_updates) == (True, 2, 1 + 2)
    np.testing.assert_allclose(r.q, [math.radians(30.0), math.radians(45.0)], atol=1e-12)


def test_two_links_iccd_known_answer() -> None:
    # Target on the unit circle about joint 1, 60 deg up. iCCD pass 1 (joint 1) is clamped to
    # 45 deg; pass 2 starts again at joint 1, turns it the remaining 15 deg and lands on the target.
    target = (1.0 + math.cos(math.pi / 3), math.sin(math.pi / 3))
    r = solve("iccd", 2, target, 45.0)
    assert (r.reached, r.cycles, r.position_updates) == (True, 2, 2)
    np.testing.assert_allclose(r.q, [0.0, math.pi / 3], atol=1e-12)
    # CCD turns joint 0 in its second cycle instead and needs more.
    assert solve("ccd", 2, target, 45.0).cycles > 2


@pytest.mark.parametrize("method", CYCLIC)
def test_start_within_limit_takes_no_cycle(method: str) -> None:
    r = solve(method, 4, (3.995, 0.005), 10.0)
    assert (r.reached, r.cycles, r.joint_updates, r.position_updates) == (True, 0, 0, 0)
    np.testing.assert_array_equal(r.q, np.zeros(4))


def test_paper_points_reached_small_grid() -> None:
    for method in CYCLIC:
        for n in (10, 20):
            for point in (1, 2, 3):
                for step in (1.0, 10.0, 100.0):
                    r = solve(method, n, point, step)
                    assert r.reached, (method, n, point, step)
                    assert r.joint_updates == r.cycles
                    assert r.final_error == pytest.approx(
                        fk_error(r, paper_point(point, np.ones(n)))
                    )


# --- Contract properties--------------------------------------------------------------------------


@pytest.mark.parametrize("method", CYCLIC)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_update_never_increases_error_nor_exceeds_step(method: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 7))
    lengths = rng.uniform(0.5, 1.5, n)
    q0 = rng.uniform(-np.pi, np.pi, n)
    target = rng.uniform(-0.6, 0.6, 2) * lengths.sum()
    step_deg = float(rng.choice([1.0, 10.0, 30.0, 100.0, 180.0]))
    step = math.radians(step_deg)
    previous_q = q0
    previous_error = float(np.hypot(*(end_point(q0, lengths) - target)))
    for k in range(1, 60):
        r = solve(method, n, target, step_deg, q0=q0, link_lengths=lengths, max_cycles=k,
                  error_limit=1e-9)  # fmt: skip
        moved = wrap_angle(r.q - previous_q)
        i = joint_at(method, k - 1, n)  # type: ignore[arg-type]
        assert np.all(np.delete(np.abs(moved), i) < 1e-12)
        assert abs(moved[i]) <= step + 1e-12
        assert r.final_error <= previous_error + 1e-12
        previous_q, previous_error = r.q, r.final_error
        if r.reached:
            break


@pytest.mark.parametrize("method", CYCLIC)
def test_hitting_the_cap_means_not_reached(method: str) -> None:
    r = solve(method, 20, 3, 1.0, max_cycles=50)
    assert (r.reached, r.cycles, r.waypoints_reached) == (False, 50, 0)
    assert r.final_error >= r.error_limit
    assert r.max_cycles == 50


@pytest.mark.parametrize("method", CYCLIC)
def test_unreachable_target_warns_and_runs_to_cap(method: str) -> None:
    with pytest.warns(UserWarning, match="outside the reachable region"):
        r = solve(method, 3, (5.0, 0.0), 10.0, max_cycles=300)
    assert (r.reached, r.cycles) == (False, 300)
    assert r.final_error == pytest.approx(2.0, abs=1e-9)


def test_default_cap_is_ten_thousand_per_link() -> None:
    with pytest.warns(UserWarning):
        r = solve("ccd", 2, (0.0, 5.0), 10.0)
    assert (r.reached, r.cycles, r.max_cycles) == (False, 20000, 20000)


@given(
    method=st.sampled_from(CYCLIC),
    n=st.integers(1, 12),
    radius=st.floats(0.0, 1.0),
    angle=st.floats(-math.pi, math.pi),
    step=st.sampled_from([1.0, 7.5, 10.0, 45.0, 100.0, 180.0]),
    limit=st.sampled_from([0.01, 0.05, 1e-4]),
)
def test_reached_implies_fk_error_under_limit(
    method: str, n: int, radius: float, angle: float, step: float, limit: float
) -> None:
    target = radius * n * np.array([math.cos(angle), math.sin(angle)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # n = 1 targets off the unit circle
        r = solve(method, n, target, step, error_limit=limit, max_cycles=3000)
    assert math.isfinite(r.final_error)
    assert r.final_error == pytest.approx(fk_error(r, target), abs=1e-12)
    assert r.reached == (r.final_error < limit)
    if not r.reached:
        assert r.cycles == 3000
    assert np.all(r.q > -math.pi) and np.all(r.q <= math.pi)
    assert r.joint_updates == r.cycles
    assert r.cycles <= r.position_updates <= n * r.cycles


def test_link_lengths_and_q0_are_used() -> None:
    lengths = np.array([2.0, 0.5, 1.5])
    q0 = np.array([0.3, -0.2, 0.4])
    target = np.array([1.0, 2.5])
    r = solve("iccd", 3, target, 10.0, q0=q0, link_lengths=lengths)
    assert r.reached
    assert fk_error(r, target, lengths) < 0.01
    assert r.final_error == pytest.approx(fk_error(r, target, lengths), abs=1e-12)
    # Point indices scale with the total length L = 4.
    r3 = solve("ccd", 3, 2, 10.0, link_lengths=lengths)
    assert fk_error(r3, np.array([0.0, 2.0]), lengths) < 0.01


def test_result_is_frozen_and_q_read_only() -> None:
    r = solve("ccd", 5, 1, 10.0)
    with pytest.raises(AttributeError):
        r.cycles = 0  # type: ignore[misc]
    with pytest.raises(ValueError):
        r.q[0] = 1.0
    row = r.as_row()
    assert row["n_links"] == 5 and row["method"] == "ccd" and "q" not in row
    assert r.extra["joint_moves"] <= r.cycles


# --- Paths ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", CYCLIC)
def test_path_carries_the_configuration(method: str) -> None:
    waypoints = paper_path(2, np.ones(8))
    r = solve_path(method, 8, 2, 10.0)
    q = np.zeros(8)
    cycles = position_updates = 0
    for waypoint in waypoints:
        step = solve(method, 8, waypoint, 10.0, q0=q)
        assert step.reached
        q = step.q
        cycles += step.cycles
        position_updates += step.position_updates
    assert r.reached and r.waypoints == r.waypoints_reached == waypoints.shape[0]
    assert (r.cycles, r.position_updates, r.joint_updates) == (cycles, position_updates, cycles)
    assert angle_gap(r.q, q) < 1e-12
    assert r.final_error < 0.01
    assert r.final_error == pytest.approx(fk_error(r, waypoints[-1]), abs=1e-12)


def test_path_array_stops_at_first_unreached_waypoint() -> None:
    path = np.array([[2.0, 2.0], [0.0, 9.0], [0.0, 3.0]])  # the middle one is out of reach
    with pytest.warns(UserWarning, match="outside the reachable region"):
        r = solve_path("ccd", 4, path, 10.0, max_cycles=400)
    first = solve("ccd", 4, path[0], 10.0)
    assert (r.reached, r.waypoints, r.waypoints_reached) == (False, 3, 1)
    assert r.cycles == first.cycles + 400
    assert r.final_error == pytest.approx(fk_error(r, path[1]), abs=1e-12)


def test_path_spacing_parameter() -> None:
    coarse = solve_path("iccd", 10, 1, 10.0, spacing=2.0)
    assert coarse.reached and coarse.waypoints == paper_path(1, np.ones(10), 2.0).shape[0] == 4


def test_path_from_start_within_limit_counts_waypoints() -> None:
    r = solve_path("ccd", 3, np.array([[3.0, 0.0], [2.9, 0.3]]), 10.0)
    assert r.reached and r.waypoints_reached == 2


# --- Bad input -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"method": "newton"}, "newton"),
        ({"method": 3}, "method"),
        ({"n_links": 0}, "n_links"),
        ({"n_links": 2.5}, "n_links"),
        ({"n_links": True}, "n_links"),
        ({"max_step_deg": 0.0}, "max_step_deg"),
        ({"max_step_deg": -1.0}, "max_step_deg"),
        ({"max_step_deg": float("nan")}, "max_step_deg"),
        ({"max_step_deg": "10"}, "max_step_deg"),
        ({"error_limit": 0.0}, "error_limit"),
        ({"error_limit": float("inf")}, "error_limit"),
        ({"max_cycles": 0}, "max_cycles"),
        ({"max_cycles": 10.0}, "max_cycles"),
        ({"q0": [0.0, 0.0]}, "q0"),
        ({"q0": [0.0, float("nan"), 0.0]}, "q0"),
        ({"link_lengths": [1.0, -1.0, 1.0]}, "link_lengths"),
        ({"target": 4}, "paper point"),
        ({"target": True}, "target"),
        ({"target": (1.0, 2.0, 3.0)}, "target"),
        ({"target": (float("nan"), 0.0)}, "target"),
        ({"target": "point1"}, "target"),
    ],
)
def test_solve_rejects_bad_input(kwargs: dict, match: str) -> None:
    args = {"method": "ccd", "n_links": 3, "target": 1, "max_step_deg": 10.0, **kwargs}
    positional = [args.pop(k) for k in ("method", "n_links", "target", "max_step_deg")]
    with pytest.raises(ValueError, match=match):
        solve(*positional, **args)


@pytest.mark.parametrize(
    ("path", "match"),
    [
        (4, "paper path"),
        (np.zeros((0, 2)), "m >= 1"),
        (np.zeros((3, 3)), "shape"),
        (np.zeros(2), "shape"),
        ([[0.0, float("inf")]], "finite"),
        ("path1", "path"),
        (True, "path"),
    ],
)
def test_solve_path_rejects_bad_input(path: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        solve_path("iccd", 3, path, 10.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="spacing"):
        solve_path("iccd", 3, 1, 10.0, spacing=0.0)
