"""The classical policies driven through NLinkChain-v0 replay ``solve`` exactly."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import chain_env  # noqa: F401  (registers NLinkChain-v0)
from baselines import CCDPolicy, DLSPolicy, ICCDPolicy, JacobianTransposePolicy, solve
from baselines.policies import _ccd_delta
from chain_env.kinematics import forward_kinematics, wrap_angle

POLICIES = {"ccd": CCDPolicy, "iccd": ICCDPolicy, "jt": JacobianTransposePolicy, "dls": DLSPolicy}


def drive(env: gym.Env, policy: Any, options: dict | None = None) -> tuple[int, bool, np.ndarray]:
    obs, info = env.reset(seed=0, options=options)
    terminated = bool(info["is_success"])
    truncated = False
    while not (terminated or truncated):
        action, _ = policy.predict(obs, deterministic=True)
        assert action.dtype == np.float64
        assert np.all(np.abs(action) <= 1.0)
        obs, _, terminated, truncated, info = env.step(action)
    return info["cycles"], terminated, env.unwrapped.q


CYCLIC_CASES = [
    # (n, max_step_deg, target)
    (1, 10.0, (0.0, -1.0)),
    (2, 45.0, (0.3, 1.2)),
    (5, 1.0, "point1"),
    (6, 100.0, "point3"),
    (8, 10.0, "point2"),
    (10, 180.0, "point3"),
    (12, 10.0, (-3.0, -4.0)),
    (20, 10.0, "point1"),
    (25, 100.0, "point2"),
    (30, 1.0, "point2"),
    (30, 10.0, "point3"),
    (50, 10.0, "point1"),
]


def _solve_target(target: Any, n: int) -> Any:
    return int(target[-1]) if isinstance(target, str) else target


@pytest.mark.parametrize("method", ["ccd", "iccd"])
@pytest.mark.parametrize("mode", ["cyclic", "joints"])
@pytest.mark.parametrize(("n", "step", "target"), CYCLIC_CASES)
def test_cyclic_policies_replay_solve(
    method: str, mode: str, n: int, step: float, target: Any
) -> None:
    schedule = method if mode == "cyclic" else "ccd"
    env = gym.make(
        "NLinkChain-v0", n_links=n, max_step_deg=step, target=target, action_mode=mode,
        schedule=schedule,
    )  # fmt: skip
    cycles, reached, q = drive(env, POLICIES[method](env))
    expected = solve(method, n, _solve_target(target, n), step)
    assert (cycles, reached) == (expected.cycles, expected.reached)
    assert expected.reached
    assert np.abs(wrap_angle(q - expected.q)).max() < 1e-9
    # One joint per cycle; a cycle whose delta rounds to exactly 0 moves nothing.
    assert env.unwrapped.joint_updates <= expected.joint_updates == expected.cycles


@pytest.mark.parametrize("method", ["ccd", "iccd"])
def test_cyclic_policies_from_random_starts_and_caps(method: str) -> None:
    rng = np.random.default_rng(21)
    lengths = rng.uniform(0.5, 1.5, 7)
    env = gym.make(
        "NLinkChain-v0", n_links=7, link_lengths=lengths, max_step_deg=5.0, target="random",
        start="random", action_mode="cyclic", schedule=method, max_cycles=150,
    )  # fmt: skip
    policy = POLICIES[method](env)
    for episode in range(4):
        env.reset(seed=episode)
        q0, target = env.unwrapped.q, env.unwrapped.target
        cycles, reached, q = drive(env, policy, {"q": q0, "target": target})
        expected = solve(method, 7, target, 5.0, q0=q0, link_lengths=lengths, max_cycles=150)
        assert (cycles, reached) == (expected.cycles, expected.reached)
        assert np.abs(wrap_angle(q - expected.q)).max() < 1e-9


def test_compiled_delta_is_the_numpy_forward_kinematics() -> None:
    # The compiled pass does forward_kinematics' float64 operations in its order: the cross and
    # dot products are numpy's bit for bit, and the angle is the C library's atan2 of them.
    rng = np.random.default_rng(5)
    for case in range(300):
        n = int(rng.integers(1, 60))
        q = rng.uniform(-np.pi, np.pi, n) * (1.0 if case % 3 else 1e-3)
        lengths = rng.uniform(0.5, 1.5, n) if case % 2 else np.ones(n)
        target = rng.uniform(-n, n, 2)
        joint = int(rng.integers(0, n))
        step = float(rng.choice([np.radians(1.0), np.radians(10.0), np.pi, 2 * np.pi]))
        p = forward_kinematics(q, lengths)
        u, w = p[n] - p[joint], target - p[joint]
        angle = math.atan2(u[0] * w[1] - u[1] * w[0], u[0] * w[0] + u[1] * w[1])
        expected = min(max(angle, -step), step)
        assert _ccd_delta(q, lengths, *target.tolist(), joint, step) == expected
    # A zero w (the target on the joint) does not move it: atan2(0, 0) = 0.
    assert _ccd_delta(np.zeros(2), np.ones(2), 1.0, 0.0, 1, 0.1) == 0.0


JACOBIAN_CASES = [
    (3, 10.0, (1.0, 1.5)),
    (10, 1.0, "point2"),
    (20, 10.0, "point3"),
    (50, 100.0, "point1"),
]


@pytest.mark.parametrize("method", ["jt", "dls"])
@pytest.mark.parametrize(("n", "step", "target"), JACOBIAN_CASES)
def test_jacobian_policies_replay_solve(method: str, n: int, step: float, target: Any) -> None:
    env = gym.make("NLinkChain-v0", n_links=n, max_step_deg=step, target=target)
    cycles, reached, q = drive(env, POLICIES[method](env))
    expected = solve(method, n, _solve_target(target, n), step)
    assert (cycles, reached) == (expected.cycles, expected.reached)
    assert np.abs(wrap_angle(q - expected.q)).max() < 1e-9
    assert env.unwrapped.joint_updates == expected.joint_updates


def test_predict_shapes_and_state() -> None:
    env = gym.make("NLinkChain-v0", n_links=4, target="point1", action_mode="cyclic")
    policy = CCDPolicy(env)
    obs, _ = env.reset(seed=0)
    action, state = policy.predict(obs)
    assert action.shape == (1,) and state is None
    batch, state = policy.predict(obs[None, :], state="keep", episode_start=np.array([True]))
    assert batch.shape == (1, 1) and state == "keep"
    np.testing.assert_array_equal(batch[0], action)
    with pytest.raises(ValueError, match="observation"):
        policy.predict(np.zeros(3))
    joints = gym.make("NLinkChain-v0", n_links=4, target="point1")
    obs, _ = joints.reset(seed=0)
    action, _ = ICCDPolicy(joints).predict(obs)
    assert action.shape == (4,) and np.count_nonzero(action) == 1 and action[3] != 0


def test_policy_binding_errors() -> None:
    cyclic_ccd = gym.make("NLinkChain-v0", n_links=4, action_mode="cyclic", schedule="ccd")
    with pytest.raises(ValueError, match="schedule"):
        ICCDPolicy(cyclic_ccd)
    with pytest.raises(ValueError, match="action_mode"):
        JacobianTransposePolicy(cyclic_ccd)
    with pytest.raises(ValueError, match="NLinkChain"):
        CCDPolicy(gym.make("CartPole-v1"))


@pytest.mark.parametrize("policy_class", [CCDPolicy, ICCDPolicy])
def test_cyclic_policies_drive_the_goal_env(policy_class: type) -> None:
    # The goal env's dict observation: the policy reads its "observation" entry for the shape
    # and gives solve's cycles, as on the flat env.
    env = gym.make(
        "NLinkChainGoal-v0",
        n_links=6,
        action_mode="cyclic",
        schedule=policy_class.schedule,
        target="point1",
    )
    obs, _ = env.reset(seed=0)
    policy = policy_class(env)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy.predict(obs)[0])
        done = terminated or truncated
    assert info["cycles"] == solve(policy_class.schedule, 6, 1, 10.0).cycles
    with pytest.raises(ValueError, match="goal env's dict"):
        policy.predict(obs["observation"])


def test_policies_refuse_vector_envs() -> None:
    for vec in (gym.make_vec("NLinkChain-v0", num_envs=2, n_links=3),):
        for policy_class in (CCDPolicy, ICCDPolicy, JacobianTransposePolicy, DLSPolicy):
            with pytest.raises(ValueError, match="drives one environment"):
                policy_class(vec)


def test_the_env_and_solve_part_after_a_near_tie_both_reaching() -> None:
    # docs/semantics.md, section 8: solve's kernel carries the positions by rotations, the
    # policy computes them from q; at a near tie of the angle at +-pi the last bits pick the
    # turn. Episode 78 of the random targets at n = 100 is such a case (807 against 513).
    env = gym.make("NLinkChain-v0", n_links=100, max_step_deg=10.0, action_mode="cyclic")
    env.reset(seed=12345 + 78)
    target = tuple(env.unwrapped.target)
    cycles, reached, _ = drive(env, CCDPolicy(env))
    expected = solve("ccd", 100, target, 10.0)
    assert reached and expected.reached
    assert cycles != expected.cycles
