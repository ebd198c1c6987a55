"""The registered suite, as the ecosystem's clients use it (Gymnasium, SB3, CleanRL-style)."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import RecordEpisodeStatistics, TimeAwareObservation

import chain_env
from chain_env import registration
from chain_env.constants import GOAL_EPISODE_STEPS


def test_suite_ids_cover_the_sizes_and_modes() -> None:
    assert len(chain_env.SUITE_IDS) == 8 and len(chain_env.GOAL_SUITE_IDS) == 4
    for n in (10, 20, 50, 100):
        for mode, per_link in (("joints", 50), ("cyclic", 100)):
            spec = gym.spec(f"NLinkChain-n{n}-{mode}-v0")
            assert spec.max_episode_steps == per_link * n == registration.suite_horizon(n, mode)
            assert spec.kwargs == {
                "n_links": n,
                "action_mode": mode,
                "max_step_deg": 10.0,
                "max_cycles": per_link * n,
            }
        assert gym.spec(f"NLinkChainGoal-n{n}-joints-v0").max_episode_steps == GOAL_EPISODE_STEPS
        assert registration.eval_cap(n) == 10_000 * n
    # The configurable id keeps the paper's cap and no TimeLimit.
    assert gym.spec("NLinkChain-v0").max_episode_steps is None
    assert gym.make("NLinkChain-v0", n_links=7).unwrapped.max_cycles == 70_000


@pytest.mark.parametrize("env_id", [*chain_env.SUITE_IDS, *chain_env.GOAL_SUITE_IDS])
def test_gymnasium_check_env_and_time_aware_observation(env_id: str) -> None:
    env = gym.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert [str(w.message) for w in caught] == []
    if not isinstance(env.observation_space, gym.spaces.Dict):
        timed = TimeAwareObservation(env)
        obs, _ = timed.reset(seed=0)
        assert obs.shape == (env.observation_space.shape[0] + 1,)


def test_a_suite_episode_ends_at_its_horizon() -> None:
    env = gym.make("NLinkChain-n10-cyclic-v0")
    env.reset(seed=0)
    steps, truncated, terminated = 0, False, False
    while not (terminated or truncated):
        _, _, terminated, truncated, _ = env.step(np.zeros(1, np.float32))
        steps += 1
    assert truncated and steps == 1000


def test_cleanrl_style_loop_over_a_suite_id() -> None:
    # A CleanRL-style script: make_vec of the id (sync), RecordEpisodeStatistics per sub-env,
    # random actions; episodes end and their returns are logged.
    envs = gym.make_vec(
        "NLinkChain-n10-joints-v0",
        num_envs=4,
        vectorization_mode="sync",
        wrappers=[RecordEpisodeStatistics],
    )
    envs.reset(seed=0)
    envs.action_space.seed(0)
    returns = []
    for _ in range(600):
        _, _, _, _, infos = envs.step(envs.action_space.sample())
        if "episode" in infos:
            returns += infos["episode"]["r"][infos["_episode"]].tolist()
    assert len(returns) >= 4 and np.isfinite(returns).all()


@pytest.mark.pool
def test_native_and_async_vector_envs_of_a_suite_id() -> None:
    native = gym.make_vec("NLinkChain-n10-joints-v0", num_envs=2)
    assert native.max_episode_steps == 500 and native.max_cycles == 500
    envs = gym.make_vec("NLinkChain-n10-cyclic-v0", num_envs=2, vectorization_mode="async")
    try:
        obs, _ = envs.reset(seed=0)
        assert obs.shape == (2, 40)
        envs.step(np.zeros((2, 1), np.float32))
    finally:
        envs.close()


@pytest.mark.training
def test_sb3_given_only_the_id_trains_and_logs_episodes() -> None:
    # Given the id alone, SB3 wraps the env in its Monitor and trains: the Monitor logged the
    # episodes the horizon ended (500 steps each, their returns), and the update moved the policy.
    sb3 = pytest.importorskip("stable_baselines3")
    import torch

    torch.set_num_threads(1)
    model = sb3.PPO(
        "MlpPolicy", "NLinkChain-n10-joints-v0", n_steps=1024, batch_size=256, n_epochs=1, seed=0
    )
    untrained = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=1024)
    episodes = list(model.ep_info_buffer)
    assert [e["l"] for e in episodes] == [500, 500]
    assert all(np.isfinite(e["r"]) and e["r"] != 0.0 for e in episodes)
    trained = list(model.policy.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(untrained, trained, strict=True))


@pytest.mark.pool
@pytest.mark.subprocess
def test_subproc_vec_env_with_the_module_prefixed_id() -> None:
    vec_env = pytest.importorskip("stable_baselines3.common.vec_env")
    from stable_baselines3.common.env_util import make_vec_env

    envs = make_vec_env(
        "chain_env:NLinkChain-n10-cyclic-v0",
        n_envs=2,
        vec_env_cls=vec_env.SubprocVecEnv,
        vec_env_kwargs={"start_method": "spawn"},
        seed=0,
    )
    try:
        obs = envs.reset()
        assert obs.shape == (2, 40)
        envs.step(np.zeros((2, 1), np.float32))
    finally:
        envs.close()


def test_the_readme_suite_table_is_the_registry() -> None:
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text(encoding="utf-8")
    rows = [
        [cell.strip() for cell in line.strip("|").split("|")]
        for line in readme.splitlines()
        if line.startswith("| `NLinkChain-n")
    ]
    assert [row[0].strip("`") for row in rows] == list(chain_env.SUITE_IDS)
    for env_id, n, mode, step, horizon, cap in rows:
        spec = gym.spec(env_id.strip("`"))
        assert int(n) == spec.kwargs["n_links"] and mode == spec.kwargs["action_mode"]
        assert float(step.rstrip("°")) == spec.kwargs["max_step_deg"]
        assert int(horizon.replace(" ", "")) == spec.max_episode_steps
        assert int(cap.replace(" ", "")) == registration.eval_cap(int(n))
