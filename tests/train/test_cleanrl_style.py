"""A CleanRL-style single-file PPO loop on a suite id: what an id-only client does.

CleanRL's ``ppo_continuous_action.py`` pattern, cut to its bones: ``gym.make_vec(id, 4,
vectorization_mode="sync")`` with ``RecordEpisodeStatistics``, a Gaussian actor-critic, rollouts,
GAE and clipped updates. The suite's horizon (in the spec) makes the episodes end, so the loop
logs episode returns out of the box; the test checks what the loop produced: the episodes the
wrapper counted, finite losses at every update, and an actor the updates moved.
"""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest

import chain_env  # noqa: F401  (registers the suite)

torch = pytest.importorskip("torch")
nn = torch.nn


class Agent(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int) -> None:
        super().__init__()
        self.critic = nn.Sequential(nn.Linear(obs_dim, 32), nn.Tanh(), nn.Linear(32, 1))
        self.actor = nn.Sequential(nn.Linear(obs_dim, 32), nn.Tanh(), nn.Linear(32, act_dim))
        self.log_std = nn.Parameter(torch.full((act_dim,), -0.5))

    def act(self, obs: torch.Tensor, action: torch.Tensor | None = None) -> tuple:
        dist = torch.distributions.Normal(self.actor(obs), self.log_std.exp())
        if action is None:
            action = dist.sample()
        return action, dist.log_prob(action).sum(-1), self.critic(obs).squeeze(-1)


@pytest.mark.training
def test_cleanrl_style_ppo_on_a_suite_id_logs_ended_episodes() -> None:
    torch.set_num_threads(1)
    torch.manual_seed(0)
    num_envs, num_steps, iterations, gamma, lam = 4, 64, 10, 0.99, 0.95
    envs = gym.make_vec(
        "NLinkChain-n10-joints-v0",
        num_envs=num_envs,
        vectorization_mode="sync",
        wrappers=[gym.wrappers.RecordEpisodeStatistics],
    )
    obs_dim = envs.single_observation_space.shape[0]
    act_dim = envs.single_action_space.shape[0]
    agent = Agent(obs_dim, act_dim)
    untrained = copy.deepcopy(agent.actor)
    optimizer = torch.optim.Adam(agent.parameters(), lr=3e-4)
    obs_np, _ = envs.reset(seed=0)
    obs = torch.as_tensor(obs_np)
    returns_logged: list[float] = []
    lengths_logged: list[int] = []
    losses: list[float] = []
    for _ in range(iterations):
        buf_obs, buf_act, buf_logp, buf_val, buf_rew, buf_done = [], [], [], [], [], []
        for _ in range(num_steps):
            with torch.no_grad():
                action, logp, value = agent.act(obs)
            obs_np, reward, terminated, truncated, infos = envs.step(action.numpy())
            buf_obs.append(obs)
            buf_act.append(action)
            buf_logp.append(logp)
            buf_val.append(value)
            buf_rew.append(torch.as_tensor(reward, dtype=torch.float32))
            buf_done.append(torch.as_tensor(terminated | truncated, dtype=torch.float32))
            obs = torch.as_tensor(obs_np)
            if "episode" in infos:
                returns_logged += infos["episode"]["r"][infos["_episode"]].tolist()
                lengths_logged += infos["episode"]["l"][infos["_episode"]].tolist()
        with torch.no_grad():
            next_value = agent.act(obs)[2]
        advantages = torch.zeros(num_steps, num_envs)
        last = torch.zeros(num_envs)
        for t in reversed(range(num_steps)):
            value_next = next_value if t == num_steps - 1 else buf_val[t + 1]
            not_done = 1.0 - buf_done[t]
            delta = buf_rew[t] + gamma * value_next * not_done - buf_val[t]
            last = delta + gamma * lam * not_done * last
            advantages[t] = last
        values = torch.stack(buf_val)
        targets = advantages + values
        b_obs, b_act = torch.cat(buf_obs), torch.cat(buf_act)
        b_logp, b_adv, b_tgt = torch.cat(buf_logp), advantages.flatten(), targets.flatten()
        for _ in range(2):
            _, logp, value = agent.act(b_obs, b_act)
            ratio = (logp - b_logp).exp()
            adv = (b_adv - b_adv.mean()) / (b_adv.std() + 1e-8)
            policy_loss = -torch.min(ratio * adv, ratio.clamp(0.8, 1.2) * adv).mean()
            loss = policy_loss + 0.5 * ((value - b_tgt) ** 2).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(loss.item())
    envs.close()
    # 640 steps per sub-env and a 500-step horizon: each sub-env ended exactly one episode, of
    # 500 steps, and RecordEpisodeStatistics logged it with its (nonzero) return.
    assert lengths_logged == [500] * num_envs
    assert np.isfinite(returns_logged).all() and np.all(np.asarray(returns_logged) != 0.0)
    # Every update computed a finite loss, and the updates moved the actor: on the observations
    # of the last rollout its mean actions differ from the untrained actor's.
    assert len(losses) == 2 * iterations and np.isfinite(losses).all()
    with torch.no_grad():
        assert not torch.allclose(agent.actor(b_obs), untrained(b_obs))
