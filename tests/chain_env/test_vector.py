"""The native vector env: equivalence with the single env, autoreset modes, validation."""

from __future__ import annotations

import math
import pickle
from copy import deepcopy
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from hypothesis import given
from hypothesis import strategies as st

import chain_env
from chain_env import task
from chain_env.envs.nlink_chain import NLinkChainEnv
from chain_env.envs.vector import NLinkChainVectorEnv
from chain_env.kinematics import forward_kinematics, signed_angle

# Configurations that cross many episode boundaries: short caps (truncation) and a policy that
# mostly solves the task (termination), in both action modes and both schedules.
EQUIV_CONFIGS: list[dict[str, Any]] = [
    {"n_links": 4, "max_step_deg": 20.0, "max_cycles": 60, "start": "random"},
    {"n_links": 5, "action_mode": "cyclic", "max_step_deg": 20.0, "max_cycles": 80},
    {
        "n_links": 6,
        "action_mode": "cyclic",
        "schedule": "iccd",
        "start": "random",
        "max_cycles": 120,
        "max_step_deg": 25.0,
        "error_limit": 0.05,
        "reward_type": "dense",
    },
    {
        "n_links": 3,
        "link_lengths": [0.7, 1.3, 0.4],
        "action_mode": "cyclic",
        "target": "point2",
        "max_cycles": 40,
        "reward_type": "sparse",
        "max_step_deg": 30.0,
    },
    {"n_links": 9, "target": (3.0, -2.5), "max_cycles": 50, "error_limit": 0.2},
    {"n_links": 1, "action_mode": "cyclic", "max_cycles": 2, "max_step_deg": 45.0},
]


def ccd_actions(
    q: np.ndarray,
    target: np.ndarray,
    cycles: np.ndarray,
    lengths: np.ndarray,
    max_step: float,
    cyclic: bool,
    schedule: str = "ccd",
) -> np.ndarray:
    """CCD from the exact state: the scheduled joint turns toward the target (batched)."""
    n = q.shape[1]
    rows = np.arange(q.shape[0])
    positions = forward_kinematics(q, lengths)
    joint = chain_env.schedules.joint_at(schedule, cycles, n)
    pivot = positions[rows, joint]
    delta = signed_angle(positions[:, n] - pivot, target - pivot)
    step = np.clip(delta / max_step, -1.0, 1.0)
    if cyclic:
        return step[:, None]
    actions = np.zeros_like(q)
    actions[rows, joint] = step
    return actions


def mixed_actions(
    rng: np.random.Generator, venv: NLinkChainVectorEnv, p_random: float = 0.3
) -> np.ndarray:
    """Mostly CCD (episodes that succeed), some random rows (and out-of-bounds values)."""
    cyclic = venv.action_mode == "cyclic"
    actions = ccd_actions(
        venv.q, venv.target, venv.cycles, venv.link_lengths, venv.max_step, cyclic, venv.schedule
    )
    noisy = rng.random(venv.num_envs) < p_random
    actions[noisy] = rng.uniform(-1.5, 1.5, actions[noisy].shape)
    return actions


def assert_same(a: Any, b: Any, where: str = "") -> None:
    """Exact equality: arrays bit for bit with dtype and shape, dicts key by key."""
    if isinstance(a, (tuple, list)):
        assert type(a) is type(b) and len(a) == len(b), (where, a, b)
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), (where, a.keys(), b)
        for key in a:
            assert_same(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert isinstance(b, np.ndarray) and b.dtype == object and a.shape == b.shape, where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), (where, b)
        assert a.dtype == b.dtype and a.shape == b.shape, (where, a.dtype, b.dtype, a.shape)
        assert a.tobytes() == b.tobytes(), (where, a, b)
    else:
        assert type(a) is type(b) and a == b, (where, a, b)


@pytest.mark.parametrize("kwargs", EQUIV_CONFIGS)
def test_vector_equals_single_envs_across_episodes(kwargs: dict[str, Any]) -> None:
    num_envs, seed = 5, 11
    venv = NLinkChainVectorEnv(num_envs, **kwargs)
    singles = [NLinkChainEnv(**kwargs) for _ in range(num_envs)]
    obs, info = venv.reset(seed=seed)
    for k, env in enumerate(singles):
        o, i = env.reset(seed=seed + k)
        assert obs[k].tobytes() == o.tobytes()
        for key, value in i.items():
            assert_same(np.asarray(info[key][k]), np.asarray(value), key)
    rng = np.random.default_rng(0)
    finished = np.zeros(num_envs, dtype=bool)
    terminations = truncations = 0
    for _ in range(400):
        actions = mixed_actions(rng, venv)
        obs, rewards, terminated, truncated, info = venv.step(actions)
        assert rewards.dtype == np.float64 and terminated.dtype == np.bool_
        for k, env in enumerate(singles):
            if finished[k]:  # NEXT_STEP: this step resets the sub-env, its action is ignored
                o, i = env.reset()
                r, te, tr = 0.0, False, False
            else:
                o, r, te, tr, i = env.step(actions[k])
            assert obs[k].tobytes() == o.tobytes(), k
            assert rewards[k] == r and type(r) is float
            assert terminated[k] == te and truncated[k] == tr
            for key, value in i.items():
                assert_same(np.asarray(info[key][k]), np.asarray(value), key)
                assert info[f"_{key}"][k]
            finished[k] = te or tr
            terminations += te
            truncations += tr
    # The test is only worth something if it crossed both kinds of episode end.
    assert terminations >= 5 and truncations >= 5, (terminations, truncations)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize("kwargs", EQUIV_CONFIGS[:3])
def test_vector_equals_sync_vector_env(kwargs: dict[str, Any], mode: AutoresetMode) -> None:
    """Gymnasium's SyncVectorEnv of single envs is the reference, info layout included."""
    num_envs = 4
    venv = NLinkChainVectorEnv(num_envs, autoreset_mode=mode, **kwargs)
    sync = SyncVectorEnv(
        [lambda: NLinkChainEnv(**kwargs) for _ in range(num_envs)], autoreset_mode=mode
    )
    assert venv.metadata["autoreset_mode"] == sync.metadata["autoreset_mode"] == mode
    assert venv.observation_space == sync.observation_space
    assert venv.action_space == sync.action_space
    assert_same(venv.reset(seed=3), sync.reset(seed=3))
    rng = np.random.default_rng(1)
    ends = 0
    for _ in range(300):
        actions = mixed_actions(rng, venv)
        ours = venv.step(actions)
        theirs = sync.step(actions)
        for a, b in zip(ours, theirs, strict=True):
            assert_same(a, b)
        ends += int(np.sum(ours[2] | ours[3]))
    assert ends >= 8
    sync.close()


def test_disabled_autoreset_and_masked_reset_match_sync_vector_env() -> None:
    kwargs = {"n_links": 3, "action_mode": "cyclic", "max_cycles": 7, "start": "random"}
    mode = AutoresetMode.DISABLED
    venv = NLinkChainVectorEnv(3, autoreset_mode=mode, **kwargs)
    sync = SyncVectorEnv([lambda: NLinkChainEnv(**kwargs) for _ in range(3)], autoreset_mode=mode)
    assert_same(venv.reset(seed=0), sync.reset(seed=0))
    rng = np.random.default_rng(2)
    for t in range(40):
        actions = rng.uniform(-1, 1, (3, 1))
        ours, theirs = venv.step(actions), sync.step(actions)
        for a, b in zip(ours, theirs, strict=True):
            assert_same(a, b)
        done = ours[2] | ours[3]
        if done.any():
            mask = done.copy()
            obs_a, info_a = venv.reset(seed=[100 + t, None, 7], options={"reset_mask": mask})
            obs_b, info_b = sync.reset(seed=[100 + t, None, 7], options={"reset_mask": mask})
            assert obs_a[mask].tobytes() == obs_b[mask].tobytes()
            for key, value in info_b.items():
                assert_same(info_a[key][mask], value[mask], key)
            assert np.array_equal(info_a["_cycles"], mask)
    # Sub-envs that are not masked keep their state through a masked reset.
    q_before = venv.q
    venv.reset(options={"reset_mask": np.array([True, False, False])})
    assert np.array_equal(venv.q[1:], q_before[1:])


def test_disabled_mode_keeps_stepping_an_ended_sub_env() -> None:
    venv = NLinkChainVectorEnv(2, n_links=2, max_cycles=3, autoreset_mode="Disabled")
    venv.reset(seed=0)
    for _ in range(3):
        *_, info = venv.step(np.full((2, 2), 0.1))
    assert info["cycles"].tolist() == [3, 3]
    _, _, _, truncated, info = venv.step(np.full((2, 2), 0.1))
    assert info["cycles"].tolist() == [4, 4] and truncated.all()


def test_next_step_autoreset_semantics() -> None:
    """The step after an end resets: reset obs/info, reward 0, no flags, action ignored."""
    venv = NLinkChainVectorEnv(2, n_links=3, max_cycles=5, target="point1")
    obs0, _ = venv.reset(seed=0)
    for _ in range(5):
        _, rewards, terminated, truncated, info = venv.step(np.full((2, 3), 0.2))
    assert truncated.all() and not terminated.any() and info["cycles"].tolist() == [5, 5]
    obs, rewards, terminated, truncated, info = venv.step(np.full((2, 3), 1.0))
    assert obs.tobytes() == obs0.tobytes()  # straight start and a fixed target: the first obs
    assert rewards.tolist() == [0.0, 0.0] and not (terminated | truncated).any()
    assert info["cycles"].tolist() == [0, 0] and info["joint_updates"].tolist() == [0, 0]
    assert np.array_equal(venv.q, np.zeros((2, 3)))


def test_same_step_autoreset_reports_final_obs_and_info() -> None:
    venv = NLinkChainVectorEnv(2, n_links=3, max_cycles=4, autoreset_mode=AutoresetMode.SAME_STEP)
    first, _ = venv.reset(seed=4)
    for _ in range(3):
        venv.step(np.zeros((2, 3)))
    _, _, _, truncated, info = venv.step(np.zeros((2, 3)))
    assert truncated.all()
    assert info["cycles"].tolist() == [0, 0]  # the new episodes' infos
    assert info["final_info"]["cycles"].tolist() == [4, 4]
    assert info["_final_obs"].all() and info["_final_info"].all()
    assert np.array_equal(info["final_obs"][0], first[0])  # q = 0 all along: the same obs


def test_make_vec_returns_native_env_with_time_limit() -> None:
    envs = gym.make_vec("NLinkChain-v0", num_envs=3, n_links=4, action_mode="cyclic")
    assert isinstance(envs, NLinkChainVectorEnv)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    obs, info = envs.reset(seed=0)
    assert obs.shape == (3, task.observation_size(4, True)) and obs.dtype == np.float32
    assert obs in envs.observation_space
    assert set(info) == {
        "error",
        "_error",
        "is_success",
        "_is_success",
        "cycles",
        "_cycles",
        "joint_updates",
        "_joint_updates",
        "end_point",
        "_end_point",
        "next_joint",
        "_next_joint",
    }
    # max_episode_steps truncates like TimeLimit (even a terminating step), as make does.
    kwargs = {"n_links": 3, "error_limit": 0.5, "max_step_deg": 30.0}
    ours = gym.make_vec(
        "NLinkChain-v0", 3, vectorization_mode="vector_entry_point", max_episode_steps=6, **kwargs
    )
    theirs = gym.make_vec(
        "NLinkChain-v0", 3, vectorization_mode="sync", max_episode_steps=6, **kwargs
    )
    assert isinstance(ours, NLinkChainVectorEnv) and ours.max_episode_steps == 6
    assert_same(ours.reset(seed=9), theirs.reset(seed=9))
    rng = np.random.default_rng(3)
    for _ in range(40):
        actions = mixed_actions(rng, ours, p_random=0.5)
        for a, b in zip(ours.step(actions), theirs.step(actions), strict=True):
            assert_same(a, b)


def ulps32(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance in float32 units in the last place (sign-magnitude order mapped to integers)."""
    ia = a.view(np.int32).astype(np.int64)
    ib = b.view(np.int32).astype(np.int64)
    ia = np.where(ia < 0, -(ia & 0x7FFFFFFF), ia)
    ib = np.where(ib < 0, -(ib & 0x7FFFFFFF), ib)
    return np.abs(ia - ib)


def test_fast_observation_matches_build_observation() -> None:
    """The compiled observation is task.build_observation's of the exact state, within 1 ulp.

    The kernels' sin/cos/tanh and end point differ from numpy's and from forward kinematics by
    a few float64 ulp (chain_env/_step.py), so after the one rounding to float32 an entry is
    bit for bit the reference's almost always, and one float32 ulp off at most.
    """
    for mode in ("joints", "cyclic"):
        n = 7
        venv = NLinkChainVectorEnv(64, n_links=n, action_mode=mode, start="random")
        venv.reset(seed=1)
        rng = np.random.default_rng(4)
        identical = total = 0
        for _ in range(60):
            obs, *_, info = venv.step(mixed_actions(rng, venv, p_random=0.5))
            positions = forward_kinematics(venv.q, venv.link_lengths)
            cyclic = mode == "cyclic"
            joint = info["next_joint"] if cyclic else None
            pivot = positions[np.arange(64), joint] if cyclic else None
            ref = task.build_observation(
                venv.q, positions[:, n], venv.target, venv.total_length, 0.01, joint, pivot
            )
            assert ulps32(obs, ref).max() <= 1
            identical += int(np.sum(obs == ref))
            total += obs.size
        assert identical >= 0.999 * total, (identical, total)


@pytest.mark.parametrize(
    ("mode", "schedule"), [("cyclic", "ccd"), ("cyclic", "iccd"), ("joints", "ccd")]
)
@pytest.mark.slow
def test_end_point_tracks_forward_kinematics_over_1e5_steps(mode: str, schedule: str) -> None:
    """No drift: the end point stays within 1e-12 of forward kinematics of q; q is exact.

    Cyclic steps rotate the end point about the moved joint and rebuild the positions once per
    pass; joints steps chain complex products. q itself is the exact running sum of the
    clipped, scaled actions (the same float64 additions as the contract's ``q_i += delta``).
    """
    lengths = np.linspace(0.5, 1.5, 8)
    num_envs = 8
    venv = NLinkChainVectorEnv(
        num_envs,
        n_links=8,
        action_mode=mode,
        schedule=schedule,
        start="random",
        link_lengths=lengths,
        max_cycles=10**9,
        autoreset_mode=AutoresetMode.DISABLED,  # one episode of 1e5 steps per sub-env
    )
    venv.reset(seed=2)
    q = venv.q
    rows = np.arange(num_envs)
    rng = np.random.default_rng(5)
    n_steps = 100_000 if mode == "cyclic" else 20_000
    worst = 0.0
    for k in range(n_steps):
        actions = rng.uniform(-1.2, 1.2, venv.action_space.shape)
        delta = np.clip(actions, -1.0, 1.0) * venv.max_step
        if mode == "cyclic":
            joint = venv.next_joint
            q[rows, joint] = np.where(
                delta[:, 0] != 0.0, q[rows, joint] + delta[:, 0], q[rows, joint]
            )
        else:
            q = np.where(delta != 0.0, q + delta, q)
        venv.step(actions)
        if k % 97 == 0 or k == n_steps - 1:
            assert venv.q.tobytes() == q.tobytes()
            end = forward_kinematics(q, lengths)[:, -1]
            worst = max(worst, float(np.abs(venv.end_point - end).max()))
            np.testing.assert_allclose(
                venv.error, np.hypot(*(venv.target - end).T), rtol=0, atol=1e-12
            )
    assert worst < 1e-12, worst
    assert venv.cycles.tolist() == [n_steps] * num_envs


@pytest.mark.parametrize("schedule", ["ccd", "iccd"])
@pytest.mark.parametrize("n_links", [1, 2, 5, 7])
def test_next_joint_follows_the_schedule_across_resets(schedule: str, n_links: int) -> None:
    """The kernel's schedule (inlined) is schedules.joint_at's, also after masked resets."""
    venv = NLinkChainVectorEnv(
        4,
        n_links=n_links,
        action_mode="cyclic",
        schedule=schedule,
        max_cycles=10**6,
        autoreset_mode=AutoresetMode.DISABLED,
    )
    _, info = venv.reset(seed=0)
    rng = np.random.default_rng(n_links)
    for t in range(3 * n_links * (n_links + 1) + 5):
        expected = [chain_env.schedules.joint_at(schedule, int(c), n_links) for c in info["cycles"]]
        assert info["next_joint"].tolist() == expected == venv.next_joint.tolist()
        if t % 7 == 3:  # restart some sub-envs: their schedule starts again at joint n - 1
            mask = rng.random(4) < 0.5
            mask[t % 4] = True
            _, info = venv.reset(options={"reset_mask": mask})
            continue
        *_, info = venv.step(rng.uniform(-1, 1, (4, 1)))


def exact_positions(q: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Joint positions from products of the exact unit rotations ``e^{i q_k}``.

    ``forward_kinematics`` sums the angles first, which loses bits once they are huge; this
    keeps each ``q_k`` exact (numpy's cos/sin of it), as the kernels do.
    """
    directions = np.cumprod(np.cos(q) + 1j * np.sin(q), axis=-1)
    points = np.cumsum(lengths * directions, axis=-1)
    points = np.concatenate((np.zeros((*q.shape[:-1], 1)), points), axis=-1)
    return np.stack((points.real, points.imag), axis=-1)


@pytest.mark.parametrize("mode", ["joints", "cyclic"])
def test_huge_angles_use_the_c_library(mode: str) -> None:
    """Beyond 1e6 rad the kernels' sincos falls back to the C library: still exact."""
    q0 = np.array([2.5e6, -3.7e7, 0.25, 1e12])
    lengths = np.ones(4)
    venv = NLinkChainVectorEnv(2, n_links=4, action_mode=mode, max_step_deg=1.0)
    obs, _ = venv.reset(seed=0, options={"q": q0})
    for _ in range(5):
        obs, *_ = venv.step(np.full(venv.action_space.shape, 0.5))
    q = venv.q
    positions = exact_positions(q, lengths)
    joint = venv.next_joint
    ref = task.build_observation(
        q,
        positions[:, -1],
        venv.target,
        4.0,
        0.01,
        joint,
        None if joint is None else positions[np.arange(2), joint],
    )
    assert ulps32(obs, ref).max() <= 1
    np.testing.assert_allclose(venv.end_point, positions[:, -1], rtol=0, atol=1e-12)


def test_pickle_round_trip_mid_episode() -> None:
    """A pickled vector env (a pending NEXT_STEP reset included) continues identically."""
    venv = NLinkChainVectorEnv(3, n_links=4, action_mode="cyclic", max_cycles=6, start="random")
    venv.reset(seed=5)
    rng = np.random.default_rng(6)
    for _ in range(6):  # the sixth step truncates: the next one resets
        venv.step(rng.uniform(-1, 1, (3, 1)))
    twin = pickle.loads(pickle.dumps(venv))
    copy = deepcopy(venv)
    for _ in range(10):
        actions = rng.uniform(-1, 1, (3, 1))
        ours = venv.step(actions)
        assert_same(ours, twin.step(actions))
        assert_same(ours, copy.step(actions))


def test_seeding_lists_and_continuation() -> None:
    kwargs = {"n_links": 3, "start": "random"}
    venv = NLinkChainVectorEnv(3, **kwargs)
    obs_int, _ = venv.reset(seed=7)
    obs_list, _ = venv.reset(seed=[7, 8, 9])
    assert obs_int.tobytes() == obs_list.tobytes()
    obs_next, _ = venv.reset()  # continues each generator
    single = NLinkChainEnv(**kwargs)
    single.reset(seed=8)
    assert obs_next[1].tobytes() == single.reset()[0].tobytes()
    assert not np.array_equal(obs_next, obs_int)
    mixed, _ = venv.reset(seed=[7, None, None])
    assert mixed[0].tobytes() == obs_int[0].tobytes()


def test_reset_options_shared_and_per_env() -> None:
    venv = NLinkChainVectorEnv(2, n_links=3, action_mode="cyclic")
    _, info = venv.reset(seed=0, options={"target": (1.0, 1.0), "q": [0.1, 0.2, 0.3]})
    assert np.array_equal(venv.target, [[1.0, 1.0], [1.0, 1.0]])
    assert np.array_equal(venv.q, [[0.1, 0.2, 0.3]] * 2)
    per_env = {"target": [[1.0, 0.5], [-2.0, 0.0]], "q": np.zeros((2, 3))}
    _, info = venv.reset(options=per_env)
    assert np.array_equal(venv.target, per_env["target"])
    single = NLinkChainEnv(n_links=3, action_mode="cyclic")
    _, i = single.reset(options={"target": (-2.0, 0.0), "q": np.zeros(3)})
    assert info["error"][1] == i["error"]


def test_target_sampler_draws_after_the_env_and_replaces_targets() -> None:
    venv = NLinkChainVectorEnv(3, n_links=4, start="random")
    calls: list[np.ndarray] = []

    def sampler(rng: np.random.Generator, end: np.ndarray, lengths: np.ndarray) -> np.ndarray:
        calls.append(end)
        return end + rng.uniform(-0.01, 0.01, 2)

    venv.set_target_sampler(sampler)
    venv.reset(seed=0)
    assert len(calls) == 3
    assert np.abs(venv.target - venv.end_point).max() <= 0.01
    venv.reset(options={"target": (1.0, 1.0)})  # an explicit target is kept
    assert len(calls) == 3 and np.array_equal(venv.target[0], [1.0, 1.0])
    venv.set_target_sampler(lambda rng, end, lengths: None)  # None keeps the env's own draw
    venv.reset(seed=0)
    plain = NLinkChainVectorEnv(3, n_links=4, start="random")
    plain.reset(seed=0)
    assert np.array_equal(venv.target, plain.target)
    with pytest.raises(ValueError, match="callable"):
        venv.set_target_sampler(3)  # type: ignore[arg-type]


def test_bad_actions_raise_and_leave_state_untouched() -> None:
    venv = NLinkChainVectorEnv(3, n_links=4)
    venv.reset(seed=0)
    venv.step(np.full((3, 4), 0.3))
    before = (venv.q, venv.cycles, venv.joint_updates, venv.error)
    bad_inputs = [
        np.full((3, 4), np.nan),
        np.where(np.eye(3, 4) > 0, np.inf, 0.0),
        np.zeros((3, 3)),
        np.zeros((4, 4)),
        np.zeros(12),
        np.zeros((3, 4), dtype=bool),
        np.zeros((3, 4), dtype=complex),
        np.array([[None] * 4] * 3, dtype=object),
        "abc",
    ]
    for bad in bad_inputs:
        with pytest.raises(ValueError):
            venv.step(bad)
    after = (venv.q, venv.cycles, venv.joint_updates, venv.error)
    for a, b in zip(before, after, strict=True):
        assert np.array_equal(a, b)
    # A list of the right shape is accepted; the input is never modified.
    venv.step([[0.1] * 4] * 3)
    actions = np.full((3, 4), 5.0)
    venv.step(actions)
    assert (actions == 5.0).all()


def test_float64_actions_are_not_rounded_to_float32() -> None:
    action = np.array([[1.0 / 3.0]])
    venv = NLinkChainVectorEnv(1, n_links=2, action_mode="cyclic")
    venv.reset(seed=0)
    venv.step(action)
    assert venv.q[0, 1] == (1.0 / 3.0) * math.radians(10.0)
    float32_env = NLinkChainVectorEnv(1, n_links=2, action_mode="cyclic")
    float32_env.reset(seed=0)
    float32_env.step(action.astype(np.float32))
    assert float32_env.q[0, 1] != venv.q[0, 1]


def test_step_before_reset_raises() -> None:
    venv = NLinkChainVectorEnv(2, n_links=3)
    with pytest.raises(ResetNeeded):
        venv.step(np.zeros((2, 3)))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"num_envs": 0}, "num_envs"),
        ({"num_envs": True}, "num_envs"),
        ({"num_envs": 2, "max_episode_steps": 0}, "max_episode_steps"),
        ({"num_envs": 2, "autoreset_mode": "sometimes"}, "autoreset_mode"),
        ({"num_envs": 2, "render_mode": "human"}, "render_mode"),
        ({"num_envs": 2, "n_links": 0}, "n_links"),
        ({"num_envs": 2, "reward_type": "cubic"}, "reward_type"),
        ({"num_envs": 2, "target": (100.0, 0.0)}, "reachable"),
        ({"num_envs": 2, "max_step_deg": float("nan")}, "max_step_deg"),
    ],
)
def test_bad_constructor_arguments(kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        NLinkChainVectorEnv(**kwargs)


@pytest.mark.parametrize(
    ("seed", "options", "match"),
    [
        (-1, None, "seed"),
        ([1, 2], None, "one entry per sub-env"),
        ("s", None, "seed"),
        (None, {"goal": (1, 1)}, "unknown reset option"),
        (None, {"target": (9.0, 0.0)}, "outside the reachable region"),
        (None, {"target": [[1.0, 0.0]] * 4}, "shape"),
        (None, {"q": [0.0, np.nan, 0.0]}, "finite"),
        (None, {"reset_mask": np.array([1, 0, 1])}, "reset_mask"),
        (None, {"reset_mask": np.zeros(3, dtype=bool)}, "at least one"),
    ],
)
def test_bad_reset_arguments(seed: Any, options: Any, match: str) -> None:
    venv = NLinkChainVectorEnv(3, n_links=3)
    venv.reset(seed=0)
    q = venv.q
    with pytest.raises(ValueError, match=match):
        venv.reset(seed=seed, options=options)
    assert np.array_equal(venv.q, q)


def test_properties_and_render() -> None:
    venv = NLinkChainVectorEnv(
        2, n_links=3, link_lengths=[1.0, 2.0, 0.5], render_mode="rgb_array", action_mode="cyclic"
    )
    venv.reset(seed=0)
    single = NLinkChainEnv(n_links=3, link_lengths=[1.0, 2.0, 0.5], action_mode="cyclic")
    for name in ("n_links", "total_length", "max_step", "error_limit", "max_cycles", "schedule"):
        assert getattr(venv, name) == getattr(single, name)
    assert venv.link_lengths.tolist() == [1.0, 2.0, 0.5]
    assert venv.next_joint.tolist() == [2, 2]
    venv.q[0, 0] = 5.0  # a copy: the state is not changed through it
    assert venv.q[0, 0] == 0.0
    frames = venv.render()
    assert len(frames) == 2 and frames[0].dtype == np.uint8 and frames[0].shape[2] == 3
    assert NLinkChainVectorEnv(1, n_links=2, action_mode="joints").next_joint is None
    assert "num_envs=2" in repr(venv)


@given(
    n_links=st.integers(1, 6),
    cyclic=st.booleans(),
    schedule=st.sampled_from(["ccd", "iccd"]),
    seed=st.integers(0, 2**16),
)
def test_equivalence_property(n_links: int, cyclic: bool, schedule: str, seed: int) -> None:
    kwargs = {
        "n_links": n_links,
        "action_mode": "cyclic" if cyclic else "joints",
        "schedule": schedule if cyclic else "ccd",
        "start": "random",
        "max_cycles": 15,
    }
    venv = NLinkChainVectorEnv(2, **kwargs)
    singles = [NLinkChainEnv(**kwargs) for _ in range(2)]
    venv.reset(seed=seed)
    for k, env in enumerate(singles):
        env.reset(seed=seed + k)
    rng = np.random.default_rng(seed)
    finished = [False, False]
    for _ in range(20):
        actions = rng.uniform(-1.5, 1.5, venv.action_space.shape)
        obs, rewards, *_ = venv.step(actions)
        for k, env in enumerate(singles):
            if finished[k]:
                o, _ = env.reset()
                finished[k] = False
            else:
                o, r, te, tr, _ = env.step(actions[k])
                assert rewards[k] == r
                finished[k] = te or tr
            assert obs[k].tobytes() == o.tobytes()
