"""The goal-conditioned variant NLinkChainGoal-v0: layout, reward, checkers, HER."""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import chain_env  # noqa: F401  (registers the ids)
from chain_env import task
from chain_env.envs.goal import NLinkChainGoalEnv, goal_observation_indices
from chain_env.envs.nlink_chain import NLinkChainEnv

CONFIGS: list[dict[str, Any]] = [
    {"n_links": 4, "max_cycles": 50},
    {"n_links": 5, "action_mode": "cyclic", "schedule": "iccd", "start": "random"},
    {"n_links": 3, "reward_type": "log", "link_lengths": [0.5, 1.0, 2.0], "target": "point3"},
    {"n_links": 6, "reward_type": "dense", "action_mode": "cyclic"},
]


@pytest.mark.parametrize("kwargs", CONFIGS)
def test_checkers_pass_without_warnings(kwargs: dict[str, Any]) -> None:
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = NLinkChainGoalEnv(**kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
        sb3_checker.check_env(env, warn=True)
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("kwargs", CONFIGS)
def test_same_episode_as_the_single_env(kwargs: dict[str, Any]) -> None:
    goal_env = NLinkChainGoalEnv(**kwargs)
    single = NLinkChainEnv(**{"reward_type": "sparse", "max_cycles": 50, **kwargs})
    n = single.n_links
    cyclic = single.action_mode == "cyclic"
    rows = goal_observation_indices(n, cyclic)
    obs, info = goal_env.reset(seed=4)
    flat, flat_info = single.reset(seed=4)
    goal_env.action_space.seed(4)
    for _ in range(120):
        assert obs in goal_env.observation_space
        assert obs["observation"].tobytes() == flat[rows].tobytes()
        assert obs["achieved_goal"].tobytes() == flat[2 * n : 2 * n + 2].tobytes()
        assert obs["desired_goal"].tobytes() == flat[2 * n + 2 : 2 * n + 4].tobytes()
        assert info.keys() == flat_info.keys() and info["error"] == flat_info["error"]
        action = goal_env.action_space.sample()
        obs, reward, terminated, truncated, info = goal_env.step(action)
        flat, flat_reward, flat_terminated, flat_truncated, flat_info = single.step(action)
        assert (terminated, truncated) == (flat_terminated, flat_truncated)
        assert type(reward) is float
        # The reward comes from the float32 goals: the single env's up to that rounding.
        assert reward == pytest.approx(flat_reward, abs=1e-5)
        if terminated or truncated:
            obs, info = goal_env.reset()
            flat, flat_info = single.reset()


@pytest.mark.parametrize("reward_type", ["sparse", "log", "dense"])
def test_compute_reward_is_batched_and_is_the_step_reward(reward_type: str) -> None:
    env = NLinkChainGoalEnv(n_links=4, reward_type=reward_type, max_cycles=30, start="random")
    obs, info = env.reset(seed=0)
    achieved, desired, infos, rewards = [], [], [], []
    for _ in range(30):
        obs, reward, *_, info = env.step(env.action_space.sample())
        assert reward == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        infos.append(info)
        rewards.append(reward)
    batch = env.compute_reward(np.stack(achieved), np.stack(desired), np.array(infos))
    assert batch.shape == (30,) and batch.tolist() == rewards
    # A goal reached by construction pays the success reward.
    same = env.compute_reward(np.stack(achieved), np.stack(achieved), None)
    assert (same == (0.0 if reward_type == "sparse" else task.SUCCESS_BONUS)).all()
    # Broadcast over more leading axes.
    grid = env.compute_reward(np.zeros((3, 5, 2)), np.full((1, 5, 2), 0.5), None)
    assert grid.shape == (3, 5)
    with pytest.raises(ValueError, match="achieved_goal must have a last axis of 2"):
        env.compute_reward(np.zeros(3), np.zeros(2), None)
    with pytest.raises(ValueError, match="desired_goal must have a last axis of 2"):
        env.compute_reward(np.zeros(2), np.zeros(3), None)
    with pytest.raises(ValueError, match=r"shape \(3, 2\) and desired_goal of shape \(4, 2\)"):
        env.compute_reward(np.zeros((3, 2)), np.zeros((4, 2)), None)
    with pytest.raises(ValueError, match="desired_goal must be numbers"):
        env.compute_reward(np.zeros(2), ["a", "b"], None)


def test_sparse_reward_and_success_by_default() -> None:
    env = NLinkChainGoalEnv(n_links=2, max_step_deg=90.0, max_cycles=20)
    assert env.reward_type == "sparse"
    env.reset(seed=0, options={"target": (1.0, 1.0)})  # reached by q = (90 deg, -90 deg)
    _, reward, terminated, _, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
    assert reward == -1.0 and not terminated and not info["is_success"]
    _, reward, terminated, _, info = env.step(np.array([0.0, -1.0], dtype=np.float32))
    assert reward == 0.0 and terminated and info["is_success"]


def test_observation_holds_no_goal() -> None:
    """HER relabels goals, so the observation must not change with the target."""
    for mode in ("joints", "cyclic"):
        env = NLinkChainGoalEnv(n_links=4, action_mode=mode)
        q = np.array([0.3, -0.2, 0.9, 0.1])
        a, _ = env.reset(options={"target": (1.0, 2.0), "q": q})
        b, _ = env.reset(options={"target": (-3.0, 0.5), "q": q})
        assert a["observation"].tobytes() == b["observation"].tobytes()
        assert not np.array_equal(a["desired_goal"], b["desired_goal"])
        assert env.observation_space["observation"].shape == (10 + (4 if mode == "cyclic" else 0),)


@pytest.mark.training
def test_sac_her_smoke() -> None:
    sb3 = pytest.importorskip("stable_baselines3")
    import torch

    torch.set_num_threads(1)
    env = NLinkChainGoalEnv(n_links=3, max_cycles=25, max_step_deg=20.0)
    model = sb3.SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=sb3.HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
        learning_starts=500,
        train_freq=10,
        gradient_steps=1,
        batch_size=32,
        policy_kwargs={"net_arch": [32, 32]},
        seed=0,
        device="cpu",
    )
    # 24 episodes of 25 steps, 10 gradient steps after 500: what is checked needs no more.
    model.learn(total_timesteps=600)
    assert model.num_timesteps == 600
    buffer = model.replay_buffer
    sample = buffer.sample(256)
    # Relabelled transitions carry the reward compute_reward gives their (new) goals.
    expected = env.compute_reward(
        sample.next_observations["achieved_goal"].cpu().numpy(),
        sample.observations["desired_goal"].cpu().numpy(),
        None,
    )
    assert np.array_equal(sample.rewards.cpu().numpy().ravel(), expected.astype(np.float32))
    assert set(np.unique(expected)) <= {-1.0, 0.0}
    action, _ = model.predict(env.reset(seed=1)[0], deterministic=True)
    assert action.shape == (3,)


def test_registered_id_make_render_and_pickle() -> None:
    import pickle

    import gymnasium as gym

    env = gym.make("NLinkChainGoal-v0", n_links=4, max_cycles=40, render_mode="rgb_array")
    assert isinstance(env.unwrapped, NLinkChainGoalEnv)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)  # with a spec: the render modes are checked too
    assert [str(w.message) for w in caught] == []
    env.reset(seed=2)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3
    raw = env.unwrapped
    raw.action_space.seed(2)
    for _ in range(17):
        raw.step(raw.action_space.sample())
    twin = pickle.loads(pickle.dumps(raw))
    for _ in range(60):
        action = raw.action_space.sample()
        a, b = raw.step(action), twin.step(action.copy())
        for key in a[0]:
            assert a[0][key].tobytes() == b[0][key].tobytes()
        assert a[1:4] == b[1:4]
        if a[2] or a[3]:
            assert (
                raw.reset()[0]["desired_goal"].tobytes()
                == twin.reset()[0]["desired_goal"].tobytes()
            )


@pytest.mark.training
@pytest.mark.parametrize("algo", ["SAC", "TD3"])
def test_her_learns_on_the_default_kwargs(algo: str) -> None:
    # As given: the id, no kwargs. Episodes end after 50 steps (the goal env's default cap), so
    # HerReplayBuffer can sample once two have ended: 150 steps, gradient updates after 100.
    sb3 = pytest.importorskip("stable_baselines3")
    import torch

    torch.set_num_threads(1)
    model = getattr(sb3, algo)(
        "MultiInputPolicy",
        "NLinkChainGoal-v0",
        replay_buffer_class=sb3.HerReplayBuffer,
        learning_starts=100,
        batch_size=32,
        policy_kwargs={"net_arch": [32, 32]},
        seed=0,
        device="cpu",
    )
    untrained = [p.detach().clone() for p in model.actor.parameters()]
    model.learn(total_timesteps=150)
    # The updates ran on HER's batches: the actor moved.
    trained = list(model.actor.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(untrained, trained, strict=True))
    buffer = model.replay_buffer
    assert (buffer.ep_length[: buffer.pos].ravel() == 50).all()  # three whole episodes
    # HER relabels goals with achieved ones and asks the env for their rewards: a batch holds
    # goals reached (reward 0), which the env's own targets almost never are for a fresh policy,
    # and each reward is the env's compute_reward of its goals.
    batch = buffer.sample(256)
    rewards = batch.rewards.numpy().ravel()
    assert set(np.unique(rewards)) <= {-1.0, 0.0} and (rewards == 0.0).any()
    env = gym.make("NLinkChainGoal-v0").unwrapped
    achieved = batch.next_observations["achieved_goal"].numpy()
    desired = batch.observations["desired_goal"].numpy()
    np.testing.assert_array_equal(rewards, env.compute_reward(achieved, desired, None))


def test_goal_env_api_batched() -> None:
    env = gym.make("NLinkChainGoal-v0", n_links=3).unwrapped
    achieved = np.array([[0.5, 0.0], [0.2, 0.2], [0.0, 0.0]])
    desired = np.array([[0.5, 0.0], [0.2, 0.2 + 0.004 / 3], [0.3, 0.0]])  # L = 3: 0, 0.004, 0.9
    np.testing.assert_array_equal(env.compute_terminated(achieved, desired, None), [1, 1, 0])
    np.testing.assert_array_equal(env.compute_truncated(achieved, desired, None), [0, 0, 0])
    assert env.compute_truncated(achieved, desired, None).dtype == np.bool_
    np.testing.assert_array_equal(env.compute_reward(achieved, desired, None), [0.0, 0.0, -1.0])


def test_sb3_check_env_on_the_unwrapped_goal_env() -> None:
    # Gymnasium 1.x wrappers (OrderEnforcing, TimeLimit, ...) forward no attribute, so SB3's
    # checker, which calls compute_reward on the env it is given, needs .unwrapped (as for every
    # registered GoalEnv); SB3's VecEnv reaches the method itself (env_method).
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make("NLinkChainGoal-v0")
    with pytest.raises(AttributeError, match="compute_reward"):
        env.compute_reward  # noqa: B018
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_checker.check_env(env.unwrapped, warn=True)
    assert [str(w.message) for w in caught] == []
