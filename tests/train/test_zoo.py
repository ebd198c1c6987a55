"""train.zoo: Args <-> RL Zoo entries, the shipped hyperparameter files, the Zoo training them."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from train.config import Args
from train.zoo import (
    HYPERPARAMS_DIR,
    KINEMATIC_EXTRACTOR,
    REFERENCE_IDS,
    args_from_zoo,
    reference_entries,
    write_reference_files,
    write_zoo_yaml,
    zoo_entry,
)

ROOT = Path(__file__).resolve().parents[2]
KINEMATIC = (
    f"features_extractor_class={KINEMATIC_EXTRACTOR}, features_extractor_kwargs=dict(n_links=10)"
)

# The entries of each algorithm at its defaults, written out by hand (the known answers).
KNOWN = {
    ("ppo", "NLinkChain-n10-joints-v0"): {
        "n_timesteps": 1_000_000,
        "policy": "MlpPolicy",
        "n_envs": 16,
        "normalize": False,
        "learning_rate": 3e-4,
        "gamma": 0.8,
        "n_steps": 256,
        "batch_size": 1024,
        "n_epochs": 10,
        "gae_lambda": 0.95,
        "clip_range": 0.2,
        "ent_coef": 0.0,
        "vf_coef": 0.5,
        "max_grad_norm": 0.5,
        "policy_kwargs": (
            f"dict(net_arch=[128, 128], activation_fn=nn.Tanh, log_std_init=-1.0, {KINEMATIC})"
        ),
    },
    ("a2c", "NLinkChain-n10-cyclic-v0"): {
        "n_timesteps": 1_000_000,
        "policy": "MlpPolicy",
        "n_envs": 16,
        "normalize": False,
        "learning_rate": 7e-4,
        "gamma": 0.8,
        "n_steps": 5,
        "gae_lambda": 1.0,
        "ent_coef": 0.0,
        "vf_coef": 0.5,
        "max_grad_norm": 0.5,
        "policy_kwargs": (
            f"dict(net_arch=[128, 128], activation_fn=nn.Tanh, log_std_init=-1.0, {KINEMATIC})"
        ),
    },
    ("sac", "NLinkChainGoal-n10-joints-v0"): {
        "n_timesteps": 1_000_000,
        "policy": "MultiInputPolicy",
        "n_envs": 1,
        "normalize": False,
        "learning_rate": 3e-4,
        "gamma": 0.8,
        "buffer_size": 1_000_000,
        "learning_starts": 100,
        "batch_size": 256,
        "tau": 0.005,
        "train_freq": 1,
        "gradient_steps": 1,
        "replay_buffer_class": "HerReplayBuffer",
        "replay_buffer_kwargs": "dict(n_sampled_goal=4, goal_selection_strategy='future')",
        "policy_kwargs": "dict(net_arch=[128, 128], activation_fn=nn.ReLU, log_std_init=-3.0)",
    },
    ("td3", "NLinkChain-n10-joints-v0"): {
        "n_timesteps": 1_000_000,
        "policy": "MlpPolicy",
        "n_envs": 1,
        "normalize": False,
        "learning_rate": 1e-3,
        "gamma": 0.8,
        "buffer_size": 1_000_000,
        "learning_starts": 100,
        "batch_size": 256,
        "tau": 0.005,
        "train_freq": 1,
        "gradient_steps": 1,
        "policy_delay": 2,
        "target_policy_noise": 0.2,
        "target_noise_clip": 0.5,
        "noise_type": "normal",
        "noise_std": 0.1,
        "policy_kwargs": f"dict(net_arch=[128, 128], activation_fn=nn.ReLU, {KINEMATIC})",
    },
}


@pytest.mark.parametrize(("algo", "env_id"), sorted(KNOWN))
def test_zoo_entry_known_answer(algo: str, env_id: str) -> None:
    entry = zoo_entry(Args(algo=algo, env_id=env_id))
    assert entry == KNOWN[algo, env_id]
    assert list(entry)[:2] == ["n_timesteps", "policy"]


@pytest.mark.parametrize(("algo", "env_id"), sorted(KNOWN))
def test_args_from_zoo_known_answer(algo: str, env_id: str) -> None:
    assert args_from_zoo(env_id, KNOWN[algo, env_id], algo) == Args(algo=algo, env_id=env_id)


@pytest.mark.parametrize(
    ("algo", "env_id", "fields"),
    [
        ("ppo", "NLinkChain-n20-cyclic-v0", {"learning_rate": 1e-3, "lr_schedule": "linear"}),
        ("ppo", "NLinkChain-n10-joints-v0", {"features": "raw", "normalize": True}),
        ("ppo", "NLinkChain-n10-joints-v0", {"reward_type": "dense", "target_kl": 0.05}),
        ("a2c", "NLinkChain-n10-joints-v0", {"net_arch": (64,), "activation": "relu"}),
        ("sac", "NLinkChain-n10-joints-v0", {"ent_coef": 0.01, "train_freq": 4}),
        ("td3", "NLinkChain-n10-joints-v0", {"action_noise_std": 0.0}),
        ("td3", "NLinkChainGoal-n20-joints-v0", {"n_sampled_goal": 8}),
        ("sac", "NLinkChain-v0", {"n_links": 4, "action_mode": "cyclic", "start": "random"}),
    ],
)
def test_round_trip_through_yaml(tmp_path: Path, algo: str, env_id: str, fields: dict) -> None:
    args = Args(algo=algo, env_id=env_id, total_timesteps=5000, **fields)
    path = tmp_path / "h.yml"
    write_zoo_yaml(path, {env_id: args})
    entry = yaml.safe_load(path.read_text())[env_id]
    assert args_from_zoo(env_id, entry, algo) == args


def test_missing_keys_take_sb3_defaults() -> None:
    args = args_from_zoo(
        "NLinkChain-n10-joints-v0", {"n_timesteps": 1e4, "policy": "MlpPolicy"}, "ppo"
    )
    assert (args.gamma, args.n_steps, args.batch_size, args.num_envs) == (0.99, 2048, 64, 1)
    assert (args.net_arch, args.features, args.log_std_init) == ((64, 64), "raw", 0.0)
    td3 = args_from_zoo(
        "NLinkChain-n10-joints-v0", {"n_timesteps": 10, "policy": "MlpPolicy"}, "td3"
    )
    assert (td3.net_arch, td3.action_noise_std, td3.activation) == ((400, 300), 0.0, "relu")


@pytest.mark.parametrize(
    ("algo", "env_id", "change", "match"),
    [
        ("ppo", "NLinkChain-n10-joints-v0", {"frame_stack": 4}, "frame_stack"),
        ("ppo", "NLinkChain-n10-joints-v0", {"buffer_size": 10}, "buffer_size"),
        ("ppo", "NLinkChain-n10-joints-v0", {"policy": "CnnPolicy"}, "MlpPolicy"),
        ("ppo", "NLinkChain-n10-joints-v0", {"learning_rate": "cos_1e-3"}, "learning_rate"),
        ("ppo", "NLinkChain-n10-joints-v0", {"env_kwargs": {"render_mode": "x"}}, "render_mode"),
        ("ppo", "NLinkChain-n10-joints-v0", {"policy_kwargs": "dict(ortho_init=False)"}, "ortho"),
        ("ppo", "NLinkChain-n10-joints-v0", {"policy_kwargs": "__import__('os')"}, "dict"),
        ("ppo", "NLinkChain-n10-joints-v0", {"n_timesteps": 1.5}, "n_timesteps"),
        ("sac", "NLinkChainGoal-n10-joints-v0", {"replay_buffer_class": None}, "HerReplayBuffer"),
        ("sac", "NLinkChain-n10-joints-v0", {"noise_type": "normal"}, "TD3"),
        ("td3", "NLinkChain-n10-joints-v0", {"noise_type": "ornstein-uhlenbeck"}, "normal"),
    ],
)
def test_args_from_zoo_refuses(algo: str, env_id: str, change: dict, match: str) -> None:
    entry = {**zoo_entry(Args(algo=algo, env_id=env_id)), **change}
    entry = {key: value for key, value in entry.items() if value is not None}
    with pytest.raises(ValueError, match=match):
        args_from_zoo(env_id, entry, algo)


def test_args_from_zoo_refuses_a_missing_policy_and_another_extractor_size() -> None:
    entry = dict(KNOWN["ppo", "NLinkChain-n10-joints-v0"])
    entry["policy_kwargs"] = entry["policy_kwargs"].replace("n_links=10", "n_links=20")
    with pytest.raises(ValueError, match="n_links=20"):
        args_from_zoo("NLinkChain-n10-joints-v0", entry, "ppo")
    del entry["policy"]
    with pytest.raises(ValueError, match="'policy'"):
        args_from_zoo("NLinkChain-n10-joints-v0", entry, "ppo")


@pytest.mark.parametrize(
    ("fields", "match"),
    [
        ({"curriculum": "distance"}, "curriculum"),
        ({"features": "shared", "action_mode": "cyclic"}, "features"),
    ],
)
def test_zoo_entry_refuses_what_the_zoo_cannot_train(fields: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        zoo_entry(Args(algo="ppo", env_id="NLinkChain-v0", **fields))


def test_write_zoo_yaml_refuses_an_entry_of_another_id(tmp_path: Path) -> None:
    path = tmp_path / "h.yml"
    path.write_text("kept\n")
    with pytest.raises(ValueError, match="NLinkChain-n20-joints-v0"):
        write_zoo_yaml(path, {"NLinkChain-n20-joints-v0": Args(env_id="NLinkChain-n10-joints-v0")})
    assert path.read_text() == "kept\n"


def test_shipped_files_are_what_the_generator_writes(tmp_path: Path) -> None:
    written = write_reference_files(tmp_path)
    assert sorted(p.name for p in written) == ["a2c.yml", "ppo.yml", "sac.yml", "td3.yml"]
    for path in written:
        shipped = HYPERPARAMS_DIR / path.name
        assert shipped.read_text() == path.read_text(), f"{shipped}: run python -m train.zoo"
        data = yaml.safe_load(shipped.read_text())
        algo = path.stem
        assert tuple(data) == REFERENCE_IDS[algo]
        for env_id, entry in data.items():
            assert args_from_zoo(env_id, entry, algo) == reference_entries(algo)[env_id]


def _zoo_train(tmp_path: Path, algo: str, env_id: str, *extra: str) -> dict:
    from stable_baselines3.common.save_util import load_from_zip_file

    command = [
        sys.executable, "-m", "rl_zoo3.train",
        "--algo", algo, "--env", env_id, "--gym-packages", "chain_env",
        "-conf", str(HYPERPARAMS_DIR / f"{algo}.yml"),
        "-n", "300", "--num-threads", "1", "--eval-freq", "-1", "--seed", "0",
        "--device", "cpu", "--log-folder", str(tmp_path), *extra,
    ]  # fmt: skip
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    model = tmp_path / algo / f"{env_id}_1" / f"{env_id}.zip"
    assert model.is_file(), done.stdout[-2000:]
    data, _, _ = load_from_zip_file(model, device="cpu", load_data=True)
    return data


@pytest.mark.subprocess
@pytest.mark.slow
def test_rl_zoo_trains_ppo_from_the_shipped_file(tmp_path: Path) -> None:
    data = _zoo_train(tmp_path, "ppo", "NLinkChain-n10-joints-v0")
    assert data["num_timesteps"] == 16 * 256  # one rollout of the file's 16 envs x 256 steps
    kwargs = data["policy_kwargs"]
    assert kwargs["features_extractor_class"].__name__ == "KinematicFeatures"
    assert (kwargs["net_arch"], data["gamma"]) == ([128, 128], 0.8)


@pytest.mark.subprocess
@pytest.mark.slow
def test_rl_zoo_trains_sac_with_her_from_the_shipped_file(tmp_path: Path) -> None:
    env_id = "NLinkChainGoal-n10-joints-v0"
    data = _zoo_train(
        tmp_path, "sac", env_id, "--hyperparams", "learning_starts:210", "buffer_size:1000"
    )
    assert data["num_timesteps"] == 300
    assert data["replay_buffer_class"].__name__ == "HerReplayBuffer"
    assert data["_n_updates"] == 23  # one a step of the 4 envs after learning_starts
