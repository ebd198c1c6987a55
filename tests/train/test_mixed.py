"""``train.mixed``: one shared cyclic policy trained on a mix of chain lengths and max steps.

The mixed env observes each group's named-joint features and acts with the gain on CCD's step;
the trained ``MlpPolicy`` exports to the shipped files, whose ``LearnedPolicy`` acts on raw
observations of every group exactly as the training policy's mean action did.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecNormalize

from baselines.learned import N_CYCLIC_FEATURES, cyclic_joint_features, load_learned
from train import ppo
from train.config import Args, ArgsError
from train.config_cli import parse_args
from train.mixed import MixedCyclicVecEnv, export_mixed, is_mixed, make_mixed_env, mixed_groups
from train.sb3_vec import make_sb3_vec_env

MIX = {"features": "shared", "action_mode": "cyclic"}


def _group(n: int, step: float, num_envs: int = 2, seed: int = 0, cycles: int = 10**6):
    return make_sb3_vec_env(
        "NLinkChain-v0", num_envs=num_envs, seed=seed, monitor=False, n_links=n,
        max_step_deg=step, max_cycles=cycles, start="straight", action_mode="cyclic",
    )  # fmt: skip


def _features(obs: np.ndarray, step_deg: float) -> tuple[np.ndarray, np.ndarray]:
    ccd, feats = cyclic_joint_features(torch.from_numpy(obs), math.radians(step_deg))
    return ccd.numpy(), feats.numpy()


def test_mixed_groups_share_out_the_envs_and_refuse_empty_groups() -> None:
    """Pins the groups: every (n, step) pair, n major, the extra envs to the first pairs; fewer
    envs than pairs, or no pair, is refused naming the numbers."""
    groups = mixed_groups((10, 20), (1.0, 10.0), 6)
    assert [(g.n_links, g.max_step_deg, g.num_envs) for g in groups] == [
        (10, 1.0, 2), (10, 10.0, 2), (20, 1.0, 1), (20, 10.0, 1),
    ]  # fmt: skip
    with pytest.raises(ValueError, match="num_envs 3 is below the 4"):
        mixed_groups((10, 20), (1.0, 10.0), 3)
    with pytest.raises(ValueError, match="at least one n"):
        mixed_groups((), (1.0,), 3)


def test_mixed_env_observes_features_and_sends_the_gain_on_ccd() -> None:
    """Pins the mixed env against its groups stepped by hand: its observation is each group's
    features (each with its own max step), the env receives ``clip(c (1 + clip(g)), -1, 1)``,
    rewards and dones are the groups', and a finished sub-env's terminal observation is given
    as features."""
    specs = [(3, 10.0, 2), (5, 100.0, 3)]
    mixed = MixedCyclicVecEnv(
        [_group(n, s, k, seed=7 + 10 * i, cycles=6) for i, (n, s, k) in enumerate(specs)],
        [math.radians(s) for _, s, _ in specs],
    )
    hand = [_group(n, s, k, seed=7 + 10 * i, cycles=6) for i, (n, s, k) in enumerate(specs)]
    assert mixed.num_envs == 5 and mixed.observation_space.shape == (N_CYCLIC_FEATURES,)
    obs = mixed.reset()
    raw = [venv.reset() for venv in hand]
    expect = np.concatenate([_features(r, s)[1] for r, (_, s, _) in zip(raw, specs, strict=True)])
    np.testing.assert_array_equal(obs, expect)
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(8):
        gains = rng.uniform(-1.5, 1.5, (5, 1)).astype(np.float32)
        obs, rewards, dones, infos = mixed.step(gains)
        at = 0
        for k, (venv, (_, s, count)) in enumerate(zip(hand, specs, strict=True)):
            ccd = _features(raw[k], s)[0]
            action = np.clip(ccd * (1.0 + np.clip(gains[at : at + count], -1, 1)), -1.0, 1.0)
            raw[k], reward, done, info = venv.step(action)
            np.testing.assert_array_equal(obs[at : at + count], _features(raw[k], s)[1])
            np.testing.assert_array_equal(rewards[at : at + count], reward)
            np.testing.assert_array_equal(dones[at : at + count], done)
            for i in np.flatnonzero(done):
                terminal = info[i]["terminal_observation"][None].astype(np.float32)
                got = infos[at + i]["terminal_observation"]
                np.testing.assert_array_equal(got, _features(terminal, s)[1][0])
                ended += 1
            at += count
    assert ended >= 5  # every sub-env ran past its 6-cycle horizon
    assert mixed.get_attr("n_links") == [3, 3, 5, 5, 5]
    mixed.close()


def test_mixed_reward_normalisation_is_per_group() -> None:
    """Pins ``normalize_reward`` in a mix: each group is scaled by its own running return
    statistics (a ``VecNormalize`` per group, observations untouched), so a group of short
    1-degree steps is not scaled by the returns of another."""
    args = Args(**MIX, n_links=3, train_n_links=(3, 12), train_max_step_deg=(1.0, 10.0),
                normalize_reward=True, num_envs=4, n_steps=32, batch_size=64)  # fmt: skip
    venv = make_mixed_env(args)
    mixed = venv.venv
    assert isinstance(mixed, MixedCyclicVecEnv)
    assert all(isinstance(g, VecNormalize) and not g.norm_obs for g in mixed.groups)
    venv.reset()
    for _ in range(20):
        venv.step(np.zeros((4, 1), dtype=np.float32))
    variances = [float(g.ret_rms.var) for g in mixed.groups]
    assert all(g.ret_rms.count > 20 for g in mixed.groups)
    assert len(set(variances)) == 4, variances  # four statistics, one per group
    venv.close()


def test_exported_mixed_actor_acts_as_the_training_policy(tmp_path: Path) -> None:
    """Pins the export: after a little training on n = 3, 6 at 1 and 100 deg, the shipped files
    load at each max step, and ``LearnedPolicy.predict`` on a group's raw observations equals
    ``clip(c (1 + clip(g)), -1, 1)`` for the training policy's mean gain ``g`` on the features."""
    args = Args(**MIX, n_links=3, train_n_links=(3, 6), train_max_step_deg=(100.0, 1.0),
                max_step_deg=1.0, num_envs=4, n_steps=32, batch_size=64, n_epochs=1,
                net_arch=(8, 8), out_dir=str(tmp_path))  # fmt: skip
    torch.manual_seed(0)
    venv = make_mixed_env(args)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu",
                policy_kwargs={"net_arch": {"pi": [8, 8], "vf": [8, 8]}})  # fmt: skip
    model.learn(128)
    with torch.no_grad():  # a gain far from 0, so more than CCD's rule is compared
        torch.nn.init.normal_(model.policy.action_net.weight, std=1.0)
    folder = export_mixed(model.policy, tmp_path / "learned", args, {"note": "test"})
    saved = json.loads((folder / "cyclic_shared.json").read_text())
    assert saved["max_step_deg"] == [1.0, 100.0] and saved["provenance"] == {"note": "test"}
    spread = 0.0
    for n, step in ((3, 1.0), (6, 100.0), (6, 1.0)):
        group = _group(n, step, num_envs=3, seed=5)
        raw = group.reset()
        rows = [raw]
        for _ in range(12):
            raw = group.step(np.clip(_features(raw, step)[0], -1, 1))[0]
            rows.append(raw)
        raw = np.concatenate(rows)
        ccd, feats = _features(raw, step)
        gain = model.policy.predict(feats, deterministic=True)[0].astype(np.float64)
        spread = max(spread, float(np.ptp(gain)))
        expect = np.clip(ccd * (1.0 + np.clip(gain, -1.0, 1.0)), -1.0, 1.0)
        actions = load_learned(step, folder).predict(raw)[0]
        np.testing.assert_allclose(actions, expect, rtol=0, atol=1e-5)
    assert spread > 0.05


def test_args_refuse_a_mix_outside_shared_cyclic_and_bad_mixes() -> None:
    """Pins the mix's checks, each naming its field and value: a mix needs features 'shared' in
    cyclic mode, max_step_deg among the mix's steps, a sub-env per group, values in bounds."""
    assert not is_mixed(Args(**MIX)) and is_mixed(Args(**MIX, train_n_links=(5, 9)))
    cases = [
        ({"train_n_links": (10, 20)}, "train_n_links", "features 'kinematic'"),
        ({**MIX, "train_max_step_deg": (1.0, 100.0)}, "max_step_deg", "max_step_deg 10.0"),
        ({**MIX, "train_n_links": (2, 3, 4), "train_max_step_deg": (1.0, 10.0), "num_envs": 5},
         "num_envs", "num_envs 5 is below the 6"),
        ({**MIX, "train_n_links": (0,)}, "train_n_links", r"got \(0,\)"),
        ({**MIX, "train_max_step_deg": (10.0, 200.0)}, "train_max_step_deg", "200"),
        ({"features": "shared", "action_mode": "joints", "train_max_step_deg": (10.0,)},
         "train_max_step_deg", "action_mode 'joints'"),
    ]  # fmt: skip
    for kwargs, field, text in cases:
        with pytest.raises(ArgsError, match=text) as caught:
            Args(**kwargs)
        assert caught.value.field == field


def test_cli_refuses_a_mix_without_shared_features(capsys: pytest.CaptureFixture[str]) -> None:
    """Pins the command line: a mix with the default features exits 2 naming the flag."""
    with pytest.raises(SystemExit) as caught:
        parse_args(["--train-n-links", "10", "20"])
    assert caught.value.code == 2
    assert "--train-n-links" in capsys.readouterr().err


@pytest.mark.training
def test_mixed_run_trains_exports_and_evaluates(tmp_path: Path) -> None:
    """Pins ``nlink-train ppo`` with a mix: it trains, writes ``learned/`` supporting every step
    of the mix with the mix in its provenance, and its evaluation runs from those files."""
    args = parse_args([*"--features shared --action-mode cyclic --n-links 4".split(),
                       *"--train-n-links 3 5 --train-max-step-deg 10 100 --num-envs 4".split(),
                       *"--n-steps 32 --batch-size 64 --n-epochs 1 --net-arch 8 8".split(),
                       *"--total-timesteps 128 --episodes 2 --eval-max-cycles 100".split(),
                       "--out", str(tmp_path)])  # fmt: skip
    run = ppo.train(args)
    saved = json.loads((run.run_dir / "learned" / "cyclic_shared.json").read_text())
    assert saved["max_step_deg"] == [10.0, 100.0]
    assert saved["provenance"]["trained_n_links"] == [3, 5]
    assert saved["provenance"]["trained_max_step_deg"] == [10.0, 100.0]
    config = json.loads((run.run_dir / "config.json").read_text())
    assert config["args"]["train_n_links"] == [3, 5] and config["status"] == "trained"
    assert Args.from_json(config["args"]).train_max_step_deg == (10.0, 100.0)
    table = ppo.evaluate_run(run.run_dir)
    assert [row["policy"] for row in table] == ["PPO", "CCD", "iCCD"]
