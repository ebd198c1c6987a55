"""``train.policy``: the kinematic features, the trained policy's predict, loading a run."""

from __future__ import annotations

import pickle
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
from train.policy import KinematicFeatures, load_policy, load_vecnormalize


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
    stats = run.run_dir / "vecnormalize.pkl" if args.normalize else None
    loaded = load_policy(run.run_dir / "model.zip", vecnormalize=stats)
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
    np.testing.assert_array_equal(load_policy(run.run_dir, stats).predict(obs)[0], after)
    if args.normalize:
        # The statistics are loaded only when asked: without them the model is refused.
        with pytest.raises(ValueError, match="vecnormalize"):
            load_policy(run.run_dir)
    with pytest.raises(ValueError, match="observation must have shape"):
        loaded.predict(obs[:, :-1])


def test_load_policy_needs_an_existing_model(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no PPO model"):
        load_policy(tmp_path)


class _Planted:
    """Unpickling this runs ``open(path, "w")``: the marker of a pickle that ran code."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self) -> tuple[object, tuple[str, str]]:
        return (open, (str(self.path), "w"))


def test_vecnormalize_beside_a_model_is_never_unpickled_unasked(tmp_path: Path) -> None:
    marker = tmp_path / "code-ran"
    (tmp_path / "model.zip").write_bytes(b"not read: the sibling check comes first")
    (tmp_path / "vecnormalize.pkl").write_bytes(pickle.dumps(_Planted(marker)))
    for path in (tmp_path, tmp_path / "model.zip"):
        with pytest.raises(ValueError, match="vecnormalize=") as exc:
            load_policy(path)
        assert "vecnormalize.pkl" in str(exc.value)
    assert not marker.exists()
    # Given explicitly, it goes through the restricted unpickler: the global is refused.
    with pytest.raises(ValueError, match="refused"):
        load_policy(tmp_path, vecnormalize=tmp_path / "vecnormalize.pkl")
    with pytest.raises(ValueError, match="refused"):
        load_vecnormalize(tmp_path / "vecnormalize.pkl")
    assert not marker.exists()


def test_load_vecnormalize_checks_what_it_reads(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="not a file"):
        load_vecnormalize(tmp_path / "missing.pkl")
    allowed_but_wrong = tmp_path / "array.pkl"
    allowed_but_wrong.write_bytes(pickle.dumps(np.zeros(3)))
    with pytest.raises(ValueError, match="does not hold VecNormalize"):
        load_vecnormalize(allowed_but_wrong)
    garbage = tmp_path / "garbage.pkl"
    garbage.write_bytes(b"\x80\x05garbage")
    with pytest.raises(ValueError, match="does not hold VecNormalize"):
        load_vecnormalize(garbage)
    # Real statistics round-trip through the restricted unpickler.
    from stable_baselines3.common.vec_env import VecNormalize

    from train import make_sb3_vec_env

    venv = VecNormalize(make_sb3_vec_env(num_envs=2, seed=0, n_links=3), gamma=0.8)
    venv.reset()
    venv.save(str(tmp_path / "vecnormalize.pkl"))
    loaded = load_vecnormalize(tmp_path / "vecnormalize.pkl")
    assert isinstance(loaded, VecNormalize)
    np.testing.assert_array_equal(loaded.obs_rms.mean, venv.obs_rms.mean)


def test_load_policy_knows_its_run_and_refuses_conflicting_settings(
    tmp_path: Path, tiny_args: Callable[..., Args]
) -> None:
    import json
    import shutil

    args = tiny_args(tmp_path, "--action-mode", "cyclic", "--schedule", "iccd",
                     "--max-step-deg", "15")  # fmt: skip
    run = ppo.train(args)
    for path in (run.run_dir, run.run_dir / "model.zip"):
        policy = load_policy(path)
        assert policy.args == args
        assert policy.env_kwargs == {"n_links": 3, "max_step_deg": 15.0, "action_mode": "cyclic",
                                     "schedule": "iccd", "reward_type": "log"}  # fmt: skip
        env = gym.make("NLinkChain-v0", **policy.env_kwargs)  # an env the policy acts in
        assert env.observation_space.shape == policy.observation_space.shape
        policy.predict(env.reset(seed=0)[0])
    # Settings equal to the run's are accepted; different ones are refused, naming both.
    load_policy(run.run_dir, n_links=3, max_step_deg=15, action_mode="cyclic", schedule="iccd")
    for name, value, saved in (
        ("n_links", 4, 3),
        ("max_step_deg", 10.0, 15.0),
        ("action_mode", "joints", "cyclic"),
        ("schedule", "ccd", "iccd"),
    ):
        with pytest.raises(ValueError) as exc:
            load_policy(run.run_dir, **{name: value})
        message = str(exc.value)
        assert f"{name}={value!r} conflicts with the run's {name}={saved!r}" in message
        assert "config.json" in message
    # Without a config.json the policy knows what it is told, checked against its shapes.
    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copy(run.run_dir / "model.zip", bare / "model.zip")
    alone = load_policy(bare)
    assert alone.args is None and alone.env_kwargs == {}
    told = load_policy(bare, n_links=3, action_mode="cyclic", schedule="iccd")
    assert told.env_kwargs == {"n_links": 3, "action_mode": "cyclic", "schedule": "iccd"}
    with pytest.raises(ValueError, match=r"observations of shape \(19,\)"):
        load_policy(bare, n_links=3, action_mode="joints")
    # A config.json that lies about the chain is caught by the shapes too.
    config = json.loads((run.run_dir / "config.json").read_text())
    config["args"]["n_links"] = 4
    (bare / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match="n_links 4 in action mode 'cyclic'"):
        load_policy(bare)


def test_a_conflict_is_refused_before_the_model_is_unpickled(tmp_path: Path) -> None:
    import json

    (tmp_path / "model.zip").write_bytes(b"not read: the settings are checked first")
    (tmp_path / "config.json").write_text(json.dumps({"args": Args().to_json()}))
    with pytest.raises(ValueError, match="n_links=4 conflicts with the run's n_links=5"):
        load_policy(tmp_path, n_links=4)
