"""The SB3 adapter of the native vector env: SB3's DummyVecEnv semantics, SB3's own wrappers."""

from __future__ import annotations

import functools
import warnings
from typing import Any

import gymnasium
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch
from gymnasium.vector import AutoresetMode
from stable_baselines3 import PPO
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import KVWriter, Logger
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

from chain_env.envs.nlink_chain import NLinkChainEnv
from chain_env.envs.vector import NLinkChainVectorEnv
from tests.chain_env.test_vector import ccd_actions
from train import SB3VecEnv, make_sb3_vec_env

CONFIGS: list[dict[str, Any]] = [
    {"n_links": 4, "max_step_deg": 20.0, "max_cycles": 70, "start": "random"},
    {"n_links": 5, "action_mode": "cyclic", "max_step_deg": 20.0, "max_cycles": 60},
    {
        "n_links": 3,
        "action_mode": "cyclic",
        "schedule": "iccd",
        "max_cycles": 30,
        "max_step_deg": 30.0,
    },
]


def dummy(num_envs: int, seed: int, **kwargs: Any) -> DummyVecEnv:
    """SB3's reference: a DummyVecEnv of single envs, seeded as make_vec_env seeds it."""
    venv = DummyVecEnv([functools.partial(NLinkChainEnv, **kwargs) for _ in range(num_envs)])
    venv.seed(seed)
    return venv


def policy_actions(adapter: SB3VecEnv, rng: np.random.Generator) -> np.ndarray:
    """CCD from the exact state with some random rows, as float32 (what SB3 passes)."""
    native = adapter.venv
    actions = ccd_actions(
        native.q,
        native.target,
        native.cycles,
        native.link_lengths,
        native.max_step,
        native.action_mode == "cyclic",
        native.schedule,
    )
    noisy = rng.random(native.num_envs) < 0.3
    actions[noisy] = rng.uniform(-1.2, 1.2, actions[noisy].shape)
    return actions.astype(np.float32)


def same_infos(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.keys() == y.keys(), (x.keys(), y.keys())
        for key in x:
            if isinstance(x[key], np.ndarray):
                assert x[key].dtype == y[key].dtype and x[key].tobytes() == y[key].tobytes()
            else:
                assert type(x[key]) is type(y[key]) and x[key] == y[key], key


@pytest.mark.parametrize("kwargs", CONFIGS)
def test_adapter_equals_dummy_vec_env(kwargs: dict[str, Any]) -> None:
    num_envs, seed = 4, 21
    ours = make_sb3_vec_env(num_envs=num_envs, seed=seed, monitor=False, **kwargs)
    theirs = dummy(num_envs, seed, **kwargs)
    assert isinstance(ours, SB3VecEnv)
    assert ours.observation_space == theirs.observation_space
    assert ours.action_space == theirs.action_space
    assert ours.reset().tobytes() == theirs.reset().tobytes()
    same_infos(ours.reset_infos, theirs.reset_infos)
    rng = np.random.default_rng(0)
    successes = timeouts = 0
    for _ in range(250):
        actions = policy_actions(ours, rng)
        obs_a, rew_a, done_a, infos_a = ours.step(actions)
        obs_b, rew_b, done_b, infos_b = theirs.step(actions)
        assert obs_a.dtype == np.float32 and rew_a.dtype == np.float32 and done_a.dtype == bool
        assert obs_a.tobytes() == obs_b.tobytes()
        assert rew_a.tobytes() == rew_b.tobytes()
        assert np.array_equal(done_a, done_b)
        same_infos(infos_a, infos_b)
        same_infos(ours.reset_infos, theirs.reset_infos)
        for info, done in zip(infos_a, done_a, strict=True):
            assert ("terminal_observation" in info) == done
            successes += done and info["is_success"]
            timeouts += info["TimeLimit.truncated"]
    assert successes >= 5 and timeouts >= 5, (successes, timeouts)


def test_seed_and_set_options_apply_at_the_next_reset_only() -> None:
    kwargs = {"n_links": 3, "max_cycles": 5, "start": "random"}
    ours = make_sb3_vec_env(num_envs=3, monitor=False, **kwargs)
    theirs = dummy(3, 0, **kwargs)
    for env in (ours, theirs):
        env.seed(8)
        # Different option keys per sub-env: the adapter resets them in groups.
        env.set_options([{"target": (1.0, 1.0)}, {}, {"q": [0.1, 0.2, 0.3], "target": (0, 2)}])
    assert ours.reset().tobytes() == theirs.reset().tobytes()
    same_infos(ours.reset_infos, theirs.reset_infos)
    assert np.array_equal(ours.venv.target[0], [1.0, 1.0])
    assert np.array_equal(ours.venv.q[2], [0.1, 0.2, 0.3])
    for _ in range(12):  # automatic resets draw fresh episodes, without the options
        actions = np.zeros((3, 3), dtype=np.float32)
        for a, b in zip(ours.step(actions)[:3], theirs.step(actions)[:3], strict=True):
            assert a.tobytes() == b.tobytes()
    assert not np.array_equal(ours.venv.target[0], [1.0, 1.0])
    # A plain dict applies to every sub-env; the seed list is used once.
    ours.set_options({"target": (0.5, 0.5)})
    ours.reset()
    assert np.array_equal(ours.venv.target, [[0.5, 0.5]] * 3)
    assert ours._seeds == [None] * 3


@pytest.mark.training
def test_vec_monitor_and_ppo_log_success_rate() -> None:
    torch.set_num_threads(1)
    records: list[dict[str, Any]] = []

    class Capture(KVWriter):
        def write(self, key_values: dict[str, Any], *args: Any, **kwargs: Any) -> None:
            records.append(dict(key_values))

    env = make_sb3_vec_env(num_envs=4, seed=0, n_links=3, max_cycles=16, action_mode="cyclic")
    assert isinstance(env, VecMonitor)
    env = VecNormalize(env, gamma=0.9)
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=64, n_epochs=2, seed=0, device="cpu")
    model.set_logger(Logger(folder=None, output_formats=[Capture()]))
    model.learn(total_timesteps=384)
    assert model.num_timesteps >= 384
    assert any("rollout/success_rate" in r for r in records), records
    assert any("rollout/ep_rew_mean" in r for r in records)
    # evaluate_policy sees the monitored adapter (no "not wrapped with Monitor" warning).
    eval_env = make_sb3_vec_env(num_envs=2, seed=1, n_links=3, max_cycles=16, action_mode="cyclic")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        mean, _ = evaluate_policy(model, VecNormalize(eval_env, training=False), n_eval_episodes=4)
    assert np.isfinite(mean)
    assert not [w for w in caught if "Monitor" in str(w.message)]


def test_vec_monitor_episode_info_has_success() -> None:
    env = make_sb3_vec_env(num_envs=2, seed=0, n_links=2, max_cycles=3)
    env.reset()
    for _ in range(3):
        _, _, dones, infos = env.step(np.zeros((2, 2), dtype=np.float32))
    assert dones.all()
    episode = infos[0]["episode"]
    assert episode["l"] == 3 and episode["is_success"] is False


def test_attributes_and_methods() -> None:
    adapter = make_sb3_vec_env(num_envs=3, seed=0, monitor=False, n_links=4)
    adapter.reset()
    assert adapter.get_attr("n_links") == [4, 4, 4]
    assert adapter.get_attr("max_step", indices=[1]) == [adapter.venv.max_step]
    q = adapter.get_attr("q")
    assert len(q) == 3 and np.array_equal(np.stack(q), adapter.venv.q)
    assert adapter.get_attr("next_joint", indices=0) == [None]
    assert adapter.env_is_wrapped(Monitor) == [False, False, False]
    assert adapter.has_attr("target") and not adapter.has_attr("no_such_attribute")
    assert adapter.env_method("__repr__", indices=[0, 2]) == [repr(adapter.venv)] * 2
    adapter.set_attr("render_mode", None)
    with pytest.raises(ValueError, match="all 3"):
        adapter.set_attr("render_mode", None, indices=[0])
    with pytest.raises(RuntimeError):
        adapter.step_wait()


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="SAME_STEP"):
        SB3VecEnv(NLinkChainVectorEnv(2, n_links=2))
    with pytest.raises(ValueError, match="NLinkChainVectorEnv"):
        SB3VecEnv(object())  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="env_id"):
        make_sb3_vec_env("CartPole-v1")
    with pytest.raises(ValueError, match="autoreset_mode"):
        make_sb3_vec_env(autoreset_mode=AutoresetMode.NEXT_STEP)
    adapter = make_sb3_vec_env(num_envs=2, monitor=False, n_links=2)
    adapter.set_options({"goal": (1.0, 0.0)})
    with pytest.raises(ValueError, match="unknown reset option"):
        adapter.reset()


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"env_id": None}, "env_id"),
        ({"env_id": 3}, "env_id"),
        ({"env_id": ""}, "env_id"),
        ({"seed": "0"}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"seed": -1}, "seed"),
        ({"seed": True}, "seed"),
        ({"seed": 2**32}, "seed"),
        ({"num_envs": 0}, "num_envs"),
        ({"num_envs": "2"}, "num_envs"),
        ({"num_envs": 2.0}, "num_envs"),
        ({"num_envs": 10**9}, "num_envs"),
        ({"num_envs": np.bool_(True)}, "num_envs"),
        ({"curriculum": 0}, "curriculum"),
        ({"curriculum": float("nan")}, "curriculum"),
        ({"curriculum": "0.5"}, "curriculum"),
        ({"monitor": "yes"}, "monitor"),
        ({"monitor": None}, "monitor"),
        ({"no_such_setting": 1}, "no_such_setting"),
        ({"n_links": 0}, "n_links"),
    ],
)
def test_every_bad_argument_raises_value_error_naming_it(kwargs: dict[str, Any], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        make_sb3_vec_env(**kwargs)


def test_argument_bounds_and_numpy_integers() -> None:
    env = make_sb3_vec_env(num_envs=np.int64(2), seed=np.uint32(2**32 - 1), n_links=2)
    assert env.num_envs == 2
    env.reset()
    assert make_sb3_vec_env(num_envs=2**16, seed=0, monitor=False, n_links=1).num_envs == 2**16
    assert make_sb3_vec_env("chain_env:NLinkChain-v0", num_envs=1, curriculum=5.0) is not None


@pytest.mark.parametrize(
    "env_id", ["NLinkChain-n10-joints-v0", "chain_env:NLinkChain-n10-cyclic-v0"]
)
def test_suite_id_takes_the_registered_settings_and_horizon(env_id: str) -> None:
    num_envs, seed = 2, 7
    spec = gymnasium.spec(env_id.removeprefix("chain_env:"))
    ours = make_sb3_vec_env(env_id, num_envs=num_envs, seed=seed, monitor=False)
    assert ours.get_attr("n_links")[0] == spec.kwargs["n_links"]
    assert ours.get_attr("action_mode")[0] == spec.kwargs["action_mode"]
    assert ours.get_attr("max_cycles")[0] == spec.max_episode_steps
    singles = [gymnasium.make(spec.id) for _ in range(num_envs)]
    assert ours.observation_space == singles[0].observation_space
    assert ours.action_space == singles[0].action_space
    first = [env.reset(seed=seed + k)[0] for k, env in enumerate(singles)]
    assert ours.reset().tobytes() == np.stack(first).tobytes()
    rng = np.random.default_rng(1)
    ends = 0
    for t in range(spec.max_episode_steps + 5):
        actions = rng.uniform(-1, 1, (num_envs, *ours.action_space.shape)).astype(np.float32)
        obs, rewards, dones, infos = ours.step(actions)
        for k, env in enumerate(singles):
            single, reward, terminated, truncated, _ = env.step(actions[k])
            assert bool(dones[k]) == (terminated or truncated), (t, k)
            assert rewards[k] == np.float32(reward)
            if dones[k]:
                ends += 1
                assert infos[k]["terminal_observation"].tobytes() == single.tobytes()
                assert infos[k]["TimeLimit.truncated"] == (truncated and not terminated)
                single, _ = env.reset()
            assert obs[k].tobytes() == single.tobytes(), (t, k)
    assert ends >= num_envs  # every sub-env crossed the horizon


def test_suite_id_refuses_a_conflicting_setting_naming_both() -> None:
    with pytest.raises(ValueError, match=r"n_links=20.*NLinkChain-n10-joints-v0.*n_links=10"):
        make_sb3_vec_env("NLinkChain-n10-joints-v0", n_links=20)
    with pytest.raises(ValueError, match=r"max_cycles=50.*max_cycles=500"):
        make_sb3_vec_env("NLinkChain-n10-joints-v0", max_cycles=50)
    with pytest.raises(ValueError, match=r"action_mode='cyclic'.*action_mode='joints'"):
        make_sb3_vec_env("NLinkChain-n100-joints-v0", action_mode="cyclic")
    # The registered value itself, and settings the id leaves open, are accepted.
    env = make_sb3_vec_env(
        "NLinkChain-n20-cyclic-v0", num_envs=1, monitor=False, n_links=20, reward_type="dense"
    )
    assert env.get_attr("reward_type") == ["dense"]
    assert env.get_attr("max_cycles") == [2000]
    with pytest.raises(ValueError, match="env_id"):
        make_sb3_vec_env("NLinkChainGoal-n10-joints-v0")  # dict observations: no native vector env
