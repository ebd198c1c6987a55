"""The one reward definition (``chain_env.reward``), batched and inside the compiled steps."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import chain_env  # noqa: F401  (registers the ids)
from chain_env import reward, task


@given(st.floats(0.0, 50.0), st.sampled_from([0.01, 0.1, 1.0]), st.sampled_from([1.0, 10.0]))
def test_rewards(error: float, eps: float, total: float) -> None:
    log = float(reward.compute_reward(error, total, eps, "log"))
    dense = float(reward.compute_reward(error, total, eps, "dense"))
    sparse = float(reward.compute_reward(error, total, eps, "sparse"))
    if error < eps:
        assert (log, dense, sparse) == (reward.SUCCESS_BONUS, reward.SUCCESS_BONUS, 0.0)
    else:
        expected = -math.log1p(error / eps) / math.log1p(2 * total / eps)
        assert log == pytest.approx(expected, rel=1e-12)
        assert dense == pytest.approx(-error / total)
        assert sparse == -1.0
        if error <= 2 * total:
            assert -1.0 <= log < 0.0


def test_reward_is_monotone_and_strict_at_the_limit() -> None:
    errors = np.linspace(0.0, 20.0, 2001)
    log = reward.compute_reward(errors, 10.0, 0.01, "log")
    failing = errors >= 0.01
    assert (np.diff(log[failing]) < 0).all()
    assert float(reward.compute_reward(0.01, 10.0, 0.01, "log")) < 0.0  # strict: e = eps fails
    assert float(reward.compute_reward(np.nextafter(0.01, 0), 10.0, 0.01, "log")) == 1.0
    with pytest.raises(ValueError, match="reward_type"):
        reward.compute_reward(1.0, 10.0, 0.01, "shaped")  # type: ignore[arg-type]


def test_known_answers_and_shapes() -> None:
    # L = 10, eps = 0.01: log(1 + 2000) is the normaliser; e = 10 eps gives log(11) / log(2001).
    assert reward.compute_reward(0.1, 10.0, 0.01, "log") == pytest.approx(
        -math.log(11.0) / math.log(2001.0), rel=1e-15
    )
    assert reward.compute_reward([[0.0, 1.0]], 10.0, 0.01, "sparse").tolist() == [[0.0, -1.0]]
    assert reward.compute_reward(0.5, 10.0, 0.01, "dense").shape == ()
    assert task.compute_reward is reward.compute_reward  # one definition, re-exported
    with pytest.raises(ValueError, match="'shaped'"):
        reward.reward_code("shaped")


@pytest.mark.parametrize("reward_type", reward.REWARD_TYPES)
@pytest.mark.parametrize("mode", ["joints", "cyclic"])
def test_env_rewards_are_the_definition_bit_for_bit(reward_type: str, mode: str) -> None:
    # The single env's and the vector env's kernels call step_reward; compute_reward of their
    # errors gives the same floats, success steps included.
    kwargs = {"n_links": 3, "action_mode": mode, "reward_type": reward_type, "target": (2.9, 0.2)}
    env = gym.make("NLinkChain-v0", **kwargs).unwrapped
    vec = gym.make_vec("NLinkChain-v0", num_envs=2, **kwargs)
    env.reset(seed=0)
    vec.reset(seed=0)
    rng = np.random.default_rng(0)
    errors, rewards, vec_errors, vec_rewards = [], [], [], []
    for _ in range(40):
        action = rng.uniform(-1, 1, env.action_space.shape)
        _, r, terminated, _, info = env.step(action)
        errors.append(info["error"])
        rewards.append(r)
        _, vr, _, _, vinfo = vec.step(np.stack([action, action]))
        vec_errors.append(vinfo["error"][1])
        vec_rewards.append(vr[1])
        if terminated:
            break
    expected = reward.compute_reward(errors, env.total_length, env.error_limit, reward_type)
    assert np.array_equal(np.array(rewards), expected)
    assert all(type(r) is float for r in rewards)
    # The vector env's sub-env 1 (seed 1) has its own episode; check it against the definition.
    expected_vec = reward.compute_reward(vec_errors, env.total_length, env.error_limit, reward_type)
    assert np.array_equal(np.array(vec_rewards), expected_vec)


@pytest.mark.parametrize(("total", "eps"), [(10.0, 0.01), (1.0, 0.01), (55.0, 0.01), (3.0, 0.5)])
def test_the_compiled_log_reward_is_numpys_and_the_c_librarys_within_two_ulp(
    total: float, eps: float
) -> None:
    # 0.1.0 computed the log reward with numpy's (SIMD) log1p, 0.2.0 with the C library's; the
    # compiled definition uses chain_env._libm.log1p (within 1 ulp of the C library's), for
    # the error and the normaliser. The rewards differ in the last bits only: at most 2 ulp
    # against either, measured over 1.3e7 errors; e = 2 L gives exactly -1 (the same log1p).
    errors = np.random.default_rng(0).uniform(eps, 2 * total, 200_000)
    compiled = reward.compute_reward(errors, total, eps, "log")
    scale = math.log1p(2 * total / eps)
    numpy_reward = -np.log1p(errors / eps) / scale
    c_reward = np.array([-math.log1p(e / eps) for e in errors.tolist()]) / scale
    for expected in (numpy_reward, c_reward):
        ulps = np.abs(compiled.view(np.int64) - expected.view(np.int64))
        assert ulps.max() <= 2
    assert float(reward.compute_reward(2 * total, total, eps, "log")) == -1.0
