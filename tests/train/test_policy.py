"""``train.policy``: the kinematic features, the trained policy's predict, loading a run."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import chain_env  # noqa: F401  (registers NLinkChain-v0)
from chain_env.kinematics import forward_kinematics, signed_angle
from train import ppo
from train.config import Args
from train.policy import KinematicFeatures, load_policy


def observations(n_links: int, mode: str, count: int = 32) -> np.ndarray:
    env = gym.make("NLinkChain-v0", n_links=n_links, start="random", action_mode=mode)
    return np.stack([env.reset(seed=s)[0] for s in range(count)])


@pytest.mark.parametrize("mode", ["joints", "cyclic"])
def test_kinematic_features_are_the_chain_geometry(mode: str) -> None:
    env = gym.make("NLinkChain-v0", n_links=6, start="random", action_mode=mode).unwrapped
    extractor = KinematicFeatures(env.observation_space, 6)
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        feats = extractor(torch.as_tensor(obs[None])).numpy()[0]
        n, size, scale = 6, obs.size, env.total_length
        assert feats.shape == (size + 6 * n,)
        np.testing.assert_array_equal(feats[:size], obs)
        p = forward_kinematics(env.q, env.link_lengths)
        u = p[-1] - p[:-1]
        np.testing.assert_allclose(feats[size : size + 2 * n], (u / scale).ravel(), atol=1e-6)
        angle = signed_angle(u, env.target - p[:-1])
        np.testing.assert_allclose(feats[size + 2 * n : size + 3 * n], np.cos(angle), atol=1e-5)
        np.testing.assert_allclose(feats[size + 3 * n : size + 4 * n], np.sin(angle), atol=1e-5)
        offset = (env.target - p[-1]) / scale
        jt = (u[:, 0] * offset[1] - u[:, 1] * offset[0]) / scale
        np.testing.assert_allclose(feats[size + 4 * n : size + 5 * n], jt, atol=1e-6)
        fine = np.tanh((env.target - p[-1]) / (10 * env.error_limit))
        jt_fine = (u[:, 0] * fine[1] - u[:, 1] * fine[0]) / scale
        np.testing.assert_allclose(feats[size + 5 * n :], jt_fine, atol=1e-5)


def test_kinematic_features_refuse_a_wrong_chain() -> None:
    env = gym.make("NLinkChain-v0", n_links=4)
    with pytest.raises(ValueError, match="n_links"):
        KinematicFeatures(env.observation_space, 5)


@pytest.mark.parametrize(
    "extra",
    [
        ["--features", "raw", "--normalize"],
        ["--features", "kinematic", "--no-normalize", "--action-mode", "cyclic"],
    ],
    ids=["raw-normalized", "kinematic-cyclic"],
)
def test_round_trip_gives_identical_deterministic_actions(
    tmp_path: Path, tiny_args: Callable[..., Args], extra: list[str]
) -> None:
    args = tiny_args(tmp_path, *extra)
    run = ppo.train(args)
    assert (run.run_dir / "model.zip").is_file()
    assert (run.run_dir / "vecnormalize.pkl").is_file() == args.normalize
    loaded = load_policy(run.run_dir / "model.zip")
    obs = observations(args.n_links, args.action_mode)
    before, _ = run.policy.predict(obs)
    after, _ = loaded.predict(obs)
    np.testing.assert_array_equal(before, after)
    # The fast predict is SB3's own predict, one observation at a time.
    for o in obs[:4]:
        sb3, _ = loaded.model.predict(loaded.normalize(o), deterministic=True)
        np.testing.assert_array_equal(loaded.predict(o)[0], sb3)
    if args.normalize:
        # The statistics moved away from the identity during training and are applied.
        assert not np.allclose(loaded.normalize(obs), obs)
    # A run directory loads like its model file.
    np.testing.assert_array_equal(load_policy(run.run_dir).predict(obs)[0], after)
    with pytest.raises(ValueError, match="observation must have shape"):
        loaded.predict(obs[:, :-1])


def test_load_policy_needs_an_existing_model(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no PPO model"):
        load_policy(tmp_path)
