"""``train.shared`` and ``--features shared``: the size-generalising policies, end to end.

The cyclic policy's action is a gain on CCD's step (:class:`train.shared.CCDGainVecEnv`); its
actor is exported into :mod:`baselines.learned` and acts at any ``n``. The joints-mode policy
has weights that do not depend on ``n``. A ``--features shared`` run exports its actor and is
evaluated zero-shot at ``eval_n_links``. (The pickle trap of an exported policy lives in
``tests/baselines/test_learned.py``.)
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from baselines.learned import LearnedPolicy, LearnedSettings, load_learned
from chain_env import task
from train import ppo, sweep
from train.config import Args, ArgsError
from train.evaluate import evaluate_run
from train.sb3_vec import make_sb3_vec_env
from train.shared import (
    LEARNED_SUBDIR,
    CCDGainVecEnv,
    SharedCyclicPolicy,
    SharedJointsPolicy,
    export_actor,
    export_run,
    joints_policy_at,
    ship_run,
)

MAX_STEP_DEG = 10.0
MAX_STEP = math.radians(MAX_STEP_DEG)
ARCH = [8, 8]


class _Recorder(VecEnvWrapper):
    """Passes everything through and keeps the actions the wrapped env received."""

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.sent: list[np.ndarray] = []

    def reset(self) -> Any:
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        self.sent.append(np.array(actions, copy=True))
        self.venv.step_async(actions)

    def step_wait(self) -> Any:
        return self.venv.step_wait()


def _cyclic_venv(
    n_links: int, num_envs: int = 4, max_cycles: int = 10**6, seed: int = 0
) -> tuple[CCDGainVecEnv, _Recorder]:
    """A gain env over a recorder over the native cyclic vector env (random starts)."""
    inner = make_sb3_vec_env(
        "NLinkChain-v0",
        num_envs=num_envs,
        seed=seed,
        n_links=n_links,
        max_step_deg=MAX_STEP_DEG,
        max_cycles=max_cycles,
        start="random",
        action_mode="cyclic",
    )
    recorder = _Recorder(inner)
    return CCDGainVecEnv(recorder, MAX_STEP), recorder


def _ccd(obs: np.ndarray) -> np.ndarray:
    """CCD's action ``clip(phi / max_step, -1, 1)`` of cyclic observations, ``(batch, 1)``."""
    n = (obs.shape[1] - 10) // 3
    phi = np.arctan2(obs[:, 3 * n + 9].astype(np.float64), obs[:, 3 * n + 8].astype(np.float64))
    return np.clip(phi / MAX_STEP, -1.0, 1.0)[:, None]


def _unclipped_ccd(obs: np.ndarray) -> np.ndarray:
    n = (obs.shape[1] - 10) // 3
    phi = np.arctan2(obs[:, 3 * n + 9].astype(np.float64), obs[:, 3 * n + 8].astype(np.float64))
    return (phi / MAX_STEP)[:, None]


def _cyclic_observations(n_links: int, steps: int = 30, seed: int = 1) -> np.ndarray:
    """Real cyclic observations: random gains for a few steps, then CCD's own (gain 0)."""
    env, _ = _cyclic_venv(n_links, num_envs=4, seed=seed)
    rng = np.random.default_rng(seed)
    obs = env.reset()
    rows = [obs]
    for step in range(steps):
        gain = rng.uniform(-1.0, 1.0, (env.num_envs, 1)) if step < 4 else np.zeros((4, 1))
        obs, _, _, _ = env.step(gain.astype(np.float32))
        rows.append(obs)
    env.close()
    return np.concatenate(rows).astype(np.float32)


def _joints_observations(n_links: int, steps: int = 5, seed: int = 2) -> np.ndarray:
    """Real joints-mode observations from random actions."""
    env = make_sb3_vec_env("NLinkChain-v0", num_envs=3, seed=seed, n_links=n_links, start="random")
    rng = np.random.default_rng(seed)
    rows = [env.reset()]
    for _ in range(steps):
        action = rng.uniform(-1.0, 1.0, (3, n_links)).astype(np.float32)
        rows.append(env.step(action)[0])
    env.close()
    return np.concatenate(rows).astype(np.float32)


def _cyclic_policy_at(n_links: int) -> SharedCyclicPolicy:
    low, high = task.observation_bounds(n_links, True)
    return SharedCyclicPolicy(
        gymnasium.spaces.Box(low, high, dtype=np.float32),
        gymnasium.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32),
        lambda _: 3e-4,
        net_arch={"pi": ARCH, "vf": ARCH},
        max_step=MAX_STEP,
    )


def _joints_policy(n_links: int, seed: int = 0) -> SharedJointsPolicy:
    torch.manual_seed(seed)
    low, high = task.observation_bounds(n_links, False)
    return SharedJointsPolicy(
        gymnasium.spaces.Box(low, high, dtype=np.float32),
        gymnasium.spaces.Box(-1.0, 1.0, (n_links,), dtype=np.float32),
        lambda _: 3e-4,
        net_arch=ARCH,
    )


def _gain(policy: SharedCyclicPolicy, obs: np.ndarray) -> np.ndarray:
    """The SB3 policy's deterministic gain, as float64 ``(batch, 1)``."""
    return np.asarray(policy.predict(obs, deterministic=True)[0], dtype=np.float64)


def _residual(obs: np.ndarray, gain: np.ndarray) -> np.ndarray:
    return np.clip(_unclipped_ccd(obs) * (1.0 + np.clip(gain, -1.0, 1.0)), -1.0, 1.0)


# --- the cyclic shared policy ------------------------------------------------------------------


def test_cyclic_shared_policy_starts_as_ccd_and_exports_to_any_n(tmp_path: Path) -> None:
    """Pins the SB3 side of the learned policy: untrained, its gain is ~0 and the env gets
    ``clip(c (1 + g))``, within ``|g c|`` of CCD's clipped step (exactly CCD's with a zero head);
    its exported actor gives ``clip(c (1 + clip(g)), -1, 1)`` for the SB3
    policy's gain ``g`` at the trained n and, with the same weights, at n = 3, 12, 40;
    ``export_run`` then ``load_learned`` gives the same predictions and keeps the provenance."""
    torch.manual_seed(0)
    env, recorder = _cyclic_venv(5, num_envs=4)
    model = PPO(
        SharedCyclicPolicy,
        env,
        n_steps=32,
        batch_size=64,
        n_epochs=1,
        policy_kwargs={"net_arch": {"pi": ARCH, "vf": ARCH}, "max_step": MAX_STEP},
        seed=0,
        device="cpu",
    )
    # Untrained: gain ~0 (SB3's head starts at 0.01 scale), and the env receives CCD's clipped
    # action times 1 + g: within |g| |c| < 0.05 of CCD's.
    obs = env.reset()
    for _ in range(25):
        gain = _gain(model.policy, obs)
        assert gain.shape == (4, 1)
        assert np.all(np.abs(gain) < 0.05), gain
        next_obs = env.step(gain.astype(np.float32))[0]
        np.testing.assert_allclose(recorder.sent[-1], _residual(obs, gain), rtol=0, atol=1e-6)
        gap = np.abs(recorder.sent[-1] - _ccd(obs))
        assert np.all(gap <= np.abs(gain * _unclipped_ccd(obs)) + 1e-6)
        obs = next_obs
    # With the head at exactly 0, the policy is CCD: the env gets CCD's clipped action.
    with torch.no_grad():
        model.policy.action_net.weight.zero_()
        model.policy.action_net.bias.zero_()
    for _ in range(10):
        gain = _gain(model.policy, obs)
        assert np.all(gain == 0.0)
        next_obs = env.step(gain.astype(np.float32))[0]
        np.testing.assert_allclose(recorder.sent[-1], _ccd(obs), rtol=0, atol=1e-6)
        obs = next_obs
    # A gain far from 0, so that the exported actor is checked on more than CCD's rule.
    with torch.no_grad():
        torch.nn.init.normal_(model.policy.action_net.weight, std=1.0)
        torch.nn.init.normal_(model.policy.action_net.bias, std=0.3)
    observations = _cyclic_observations(5)
    gain = _gain(model.policy, observations)
    assert np.ptp(gain) > 0.1  # the head now departs from CCD
    learned = LearnedPolicy(export_actor(model.policy), LearnedSettings(net_arch=(8, 8)), 10.0)
    actions = learned.predict(observations)[0]
    assert actions.shape == (len(observations), 1) and actions.dtype == np.float32
    np.testing.assert_allclose(actions, _residual(observations, gain), rtol=0, atol=1e-5)

    # The same weights at other n: an SB3 policy of that n loads them, and the export agrees.
    for n in (3, 12, 40):
        obs_n = _cyclic_observations(n, steps=10)
        first = learned.predict(obs_n)[0]
        assert first.shape == (len(obs_n), 1)
        np.testing.assert_array_equal(learned.predict(obs_n)[0], first)
        assert np.all(np.abs(first) <= 1.0)
        other = _cyclic_policy_at(n)
        other.load_state_dict(model.policy.state_dict())
        np.testing.assert_allclose(first, _residual(obs_n, _gain(other, obs_n)), rtol=0, atol=1e-5)

    provenance = {"trained_n_links": 5, "seed": 0, "note": "test_shared"}
    folder = export_run(
        model.policy,
        tmp_path / "learned",
        schedule="ccd",
        max_step_deg=(10.0,),
        provenance=provenance,
    )
    loaded = load_learned(10.0, folder)
    np.testing.assert_array_equal(loaded.predict(observations)[0], actions)
    obs_12 = _cyclic_observations(12, steps=10)
    np.testing.assert_array_equal(loaded.predict(obs_12)[0], learned.predict(obs_12)[0])
    saved = json.loads((folder / "cyclic_shared.json").read_text())
    assert saved["provenance"] == provenance
    assert saved["net_arch"] == ARCH and saved["activation"] == "tanh"
    assert saved["schedule"] == "ccd" and saved["max_step_deg"] == [10.0]
    assert (folder / "cyclic_shared.pt").is_file()
    env.close()


# --- CCDGainVecEnv -----------------------------------------------------------------------------


def _q(env: VecEnv) -> np.ndarray:
    return np.array(env.get_attr("q"), dtype=np.float64)


def test_gain_env_turns_gains_into_ccd_steps() -> None:
    """Pins ``CCDGainVecEnv``'s action map: gain 0 sends CCD's action, gain -1 (or below) sends
    0 so that no joint moves, a gain beyond 1 acts as 1 (twice CCD's angle, clipped), and the
    observations pass through unchanged."""
    env, recorder = _cyclic_venv(5, num_envs=4)
    obs = env.reset()
    for _ in range(5):  # gain 0: CCD's own step
        new = env.step(np.zeros((4, 1), dtype=np.float32))[0]
        np.testing.assert_allclose(recorder.sent[-1], _ccd(obs), rtol=0, atol=1e-6)
        obs = new
    for gain in (-1.0, -1.5, -40.0):  # no move: q and the end point stay
        q = _q(env)
        new = env.step(np.full((4, 1), gain, dtype=np.float32))[0]
        np.testing.assert_array_equal(recorder.sent[-1], np.zeros((4, 1), dtype=np.float32))
        np.testing.assert_array_equal(_q(env), q)
        np.testing.assert_array_equal(new[:, 10:12], obs[:, 10:12])  # p_n / L, n = 5
        obs = new
    for big in (1.0, 3.0, 1e6):  # clipped to 1: clip(2 c, -1, 1)
        new = env.step(np.full((4, 1), big, dtype=np.float32))[0]
        expected = np.clip(2.0 * _unclipped_ccd(obs), -1.0, 1.0)
        np.testing.assert_allclose(recorder.sent[-1], expected, rtol=0, atol=1e-6)
        obs = new
    # A gain in between: c (1 + g), clipped to the action space.
    gains = np.array([[-0.5], [0.25], [0.0], [0.75]], dtype=np.float32)
    env.step(gains)
    np.testing.assert_allclose(
        recorder.sent[-1], _residual(obs, gains.astype(np.float64)), rtol=0, atol=1e-6
    )
    env.close()


def test_gain_env_reads_ccd_from_the_reset_observation_after_an_end() -> None:
    """Pins that after an episode ends, the next step's CCD action is read from the reset
    observation the env returned (the new episode), not from the terminal one."""
    env, recorder = _cyclic_venv(4, num_envs=3, max_cycles=3)
    obs = env.reset()
    ends: list[tuple[np.ndarray, np.ndarray]] = []  # (terminal, reset) observations
    for step in range(10):
        new, _, dones, infos = env.step(np.zeros((3, 1), dtype=np.float32))
        # Every step, the ends before it included: CCD's action of the observation returned.
        np.testing.assert_allclose(recorder.sent[-1], _ccd(obs), rtol=0, atol=1e-6)
        for k in np.flatnonzero(dones):
            assert step < 9  # the step after this end is checked too
            ends.append((infos[k]["terminal_observation"][None, :], new[k : k + 1]))
        obs = new
    assert len(ends) == 9  # three envs, three cycles an episode, ten steps
    for terminal, reset in ends:
        assert not np.array_equal(terminal, reset)  # the returned one is a new episode's
    # The remembered action is the reset observation's, which differs from the terminal one's.
    assert any(not np.allclose(_ccd(t), _ccd(r), atol=1e-3) for t, r in ends)
    env.close()


# --- the joints-mode shared policy -------------------------------------------------------------


def test_joints_policy_has_no_weight_of_size_n() -> None:
    """Pins ``SharedJointsPolicy``: one log std shared by every joint, the same parameter shapes
    at n = 3 and n = 7, and an optimizer that holds the replaced head and log std."""
    small, large = _joints_policy(3), _joints_policy(7)
    assert small.log_std.shape == (1,)
    shapes = {k: tuple(v.shape) for k, v in small.state_dict().items()}
    assert shapes == {k: tuple(v.shape) for k, v in large.state_dict().items()}
    optimized = {id(p) for group in small.optimizer.param_groups for p in group["params"]}
    assert {id(p) for p in small.parameters()} == optimized
    assert id(small.log_std) in optimized
    assert id(small.action_net.linear.weight) in optimized


def test_joints_policy_acts_at_any_n_with_the_same_weights() -> None:
    """Pins ``joints_policy_at``: the policy's weights act at n = 3, 6, 11 with actions of shape
    (n,) (or (batch, n)), deterministically, and at the policy's own n exactly as it does."""
    policy = _joints_policy(7, seed=3)
    with torch.no_grad():  # a head that departs from 0, so that the comparison means something
        torch.nn.init.normal_(policy.action_net.linear.weight, std=0.5)
    own = _joints_observations(7)
    expected = policy.predict(own, deterministic=True)[0]
    assert np.ptp(expected) > 0.01
    np.testing.assert_array_equal(
        joints_policy_at(policy, 7).predict(own, deterministic=True)[0], expected
    )
    for n in (3, 6, 11):
        other = joints_policy_at(policy, n)
        obs = _joints_observations(n)
        batch = other.predict(obs, deterministic=True)[0]
        assert batch.shape == (len(obs), n)
        np.testing.assert_array_equal(other.predict(obs, deterministic=True)[0], batch)
        single = other.predict(obs[0], deterministic=True)[0]
        assert single.shape == (n,)
        np.testing.assert_allclose(single, batch[0], rtol=0, atol=1e-6)
        for name, value in other.state_dict().items():
            torch.testing.assert_close(value, policy.state_dict()[name], rtol=0, atol=0)


@pytest.mark.training
def test_joints_policy_trains_in_ppo_with_one_log_std() -> None:
    """Pins that SB3's PPO trains ``SharedJointsPolicy`` in joints mode: the shared log std
    stays one number and moves (the optimizer holds it)."""
    env = make_sb3_vec_env("NLinkChain-v0", num_envs=2, seed=0, n_links=4, max_cycles=50)
    model = PPO(
        SharedJointsPolicy,
        env,
        n_steps=32,
        batch_size=32,
        n_epochs=2,
        learning_rate=1e-2,
        policy_kwargs={"net_arch": ARCH},
        seed=0,
        device="cpu",
    )
    before = model.policy.log_std.detach().clone()
    model.learn(total_timesteps=64)
    assert model.policy.log_std.shape == (1,)
    assert not torch.equal(model.policy.log_std.detach(), before)
    env.close()


# --- Args ----------------------------------------------------------------------------------------

SHARED = {"features": "shared", "action_mode": "cyclic"}


def test_args_refuse_normalize_and_eval_n_links_outside_shared() -> None:
    """Pins the cross-field checks: features 'shared' refuses normalize, and eval_n_links needs
    features 'shared'; each error names its field."""
    with pytest.raises(ArgsError, match="normalize") as caught:
        Args(**SHARED, normalize=True)
    assert caught.value.field == "normalize"
    with pytest.raises(ArgsError, match="eval_n_links") as caught:
        Args(features="kinematic", action_mode="cyclic", eval_n_links=(3,))
    assert caught.value.field == "eval_n_links"
    Args(**SHARED, normalize_reward=True, eval_n_links=(3,))  # allowed


@pytest.mark.parametrize(
    "sizes",
    [(0,), (1001,), tuple(range(2, 19)), (True,), (3.0,), (3, -2), "3", 3],
    ids=["zero", "1001", "17-entries", "bool", "float", "negative", "string", "int"],
)
def test_args_refuse_bad_eval_n_links(sizes: Any) -> None:
    """Pins eval_n_links' bounds: up to 16 integers in [1, 1000], no bools or floats."""
    with pytest.raises(ArgsError, match="eval_n_links") as caught:
        Args(**SHARED, eval_n_links=sizes)
    assert caught.value.field == "eval_n_links"


def test_args_eval_n_links_round_trip_and_eval_sizes() -> None:
    """Pins eval_n_links through to_json / from_json (as JSON), a list becoming a tuple, and
    eval_sizes: n_links first, then eval_n_links in order without duplicates."""
    args = Args(**SHARED, n_links=4, eval_n_links=[6, 4, 3, 6], out_dir="somewhere")
    assert args.eval_n_links == (6, 4, 3, 6)
    assert args.eval_sizes == (4, 6, 3)
    data = json.loads(json.dumps(args.to_json()))
    assert data["eval_n_links"] == [6, 4, 3, 6]
    back = Args.from_json(data)
    assert back == args and back.eval_n_links == (6, 4, 3, 6)
    assert Args(**SHARED, n_links=4).eval_sizes == (4,)
    full = tuple(range(985, 1001))  # 16 lengths, up to 1000
    assert Args(**SHARED, eval_n_links=full).eval_sizes == (5, *full)


# --- end to end --------------------------------------------------------------------------------


@pytest.mark.training
def test_shared_run_exports_and_evaluates_zero_shot(tmp_path: Path) -> None:
    """Pins a ``--features shared`` run: it exports the trained actor (the trained weights) into
    ``learned/`` with its provenance, ``evaluate_run`` writes PPO, CCD and iCCD at n = 4, 3, 6
    in ``eval.csv`` and ``episodes.csv``, and the sweep's ``run_rows`` gives one row per n."""
    args = Args(
        features="shared",
        action_mode="cyclic",
        n_links=4,
        eval_n_links=(3, 6),
        total_timesteps=256,
        num_envs=2,
        n_steps=64,
        batch_size=64,
        n_epochs=1,
        net_arch=(8, 8),
        eval_episodes=2,
        eval_max_cycles=200,
        out_dir=str(tmp_path),
    )
    run = ppo.train(args)
    run_dir = run.run_dir
    learned_dir = run_dir / LEARNED_SUBDIR
    assert (learned_dir / "cyclic_shared.json").is_file()
    assert (learned_dir / "cyclic_shared.pt").is_file()
    config = json.loads((run_dir / "config.json").read_text())
    assert config["status"] == "trained" and config["args"]["eval_n_links"] == [3, 6]
    saved = json.loads((learned_dir / "cyclic_shared.json").read_text())
    assert saved["provenance"] == {
        "trained_n_links": 4,
        "seed": 0,
        "timesteps": config["timesteps"],
        "run": run_dir.name,
    }
    assert saved["net_arch"] == [8, 8] and saved["max_step_deg"] == [10.0]
    # The exported weights are the trained policy's.
    loaded = load_learned(10.0, learned_dir)
    obs = _cyclic_observations(4, steps=10)
    np.testing.assert_allclose(
        loaded.predict(obs)[0], _residual(obs, _gain(run.model.policy, obs)), rtol=0, atol=1e-5
    )

    table = evaluate_run(run_dir)
    pairs = [(row["n_links"], row["policy"]) for row in table]
    assert pairs == [(n, p) for n in (4, 3, 6) for p in ("PPO", "CCD", "iCCD")]
    with (run_dir / "eval.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [(int(r["n_links"]), r["policy"]) for r in rows] == pairs
    assert all(int(r["episodes"]) == 2 for r in rows)
    assert all(r["action_mode"] == "cyclic" for r in rows)
    with (run_dir / "episodes.csv").open(newline="") as handle:
        episodes = list(csv.DictReader(handle))
    assert len(episodes) == 3 * 3 * 2
    for n in (4, 3, 6):
        block = [e for e in episodes if int(e["n_links"]) == n]
        assert sorted(e["policy"] for e in block) == ["CCD", "CCD", "PPO", "PPO", "iCCD", "iCCD"]
        assert all(int(e["max_cycles"]) == 200 for e in block)
        # PPO, CCD and iCCD see the same targets at one n.
        targets = {
            p: [(e["target_x"], e["target_y"]) for e in block if e["policy"] == p]
            for p in ("PPO", "CCD", "iCCD")
        }
        assert targets["PPO"] == targets["CCD"] == targets["iCCD"]
    assert "zero-shot" in (run_dir / "eval.md").read_text()

    trial = sweep.Trial(index=0, args=args, run=run_dir.name)
    sweep_rows = sweep.run_rows(tmp_path, trial)
    assert [r["n_links"] for r in sweep_rows] == [4, 3, 6]
    assert all(r["train_n_links"] == 4 for r in sweep_rows)
    assert all(r["eval_max_cycles"] == 200 for r in sweep_rows)
    by_n = {int(r["n_links"]): r for r in rows if r["policy"] == "CCD"}
    for row in sweep_rows:
        assert row["ccd_success_rate"] == pytest.approx(float(by_n[row["n_links"]]["success_rate"]))
    assert dataclasses.replace(args, eval_n_links=()).eval_sizes == (4,)

    # Shipping the run: the same weights, and the run's settings and evaluation as provenance.
    shipped = ship_run(run_dir, tmp_path / "shipped")
    policy = load_learned(10.0, shipped)
    np.testing.assert_array_equal(policy.predict(obs)[0], loaded.predict(obs)[0])
    provenance = policy.settings.provenance
    assert provenance["args"]["eval_n_links"] == [3, 6] and provenance["run"] == run_dir.name
    assert [(int(r["n_links"]), r["policy"]) for r in provenance["evaluation"]] == pairs
    with pytest.raises(ValueError, match="not a trained run of features 'shared'"):
        config["args"]["features"] = "kinematic"
        (run_dir / "config.json").write_text(json.dumps(config))
        ship_run(run_dir, tmp_path / "other")
