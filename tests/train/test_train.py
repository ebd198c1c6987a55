"""The PPO comparator (``train/``): CLI from the dataclass, run dir, train/save/load/evaluate."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

import chain_env  # noqa: F401  (registers NLinkChain-v0)
from baselines.policy_eval import POLICY_COLUMNS, evaluate_policy
from chain_env.kinematics import forward_kinematics, signed_angle
from train import cli, ppo
from train.ppo import Args

torch.set_num_threads(1)

# A budget that trains in about a second: one rollout of 2 envs x 64 steps, one epoch.
TINY = [
    "--n-links", "3",
    "--total-timesteps", "128",
    "--num-envs", "2",
    "--n-steps", "64",
    "--batch-size", "64",
    "--n-epochs", "1",
    "--net-arch", "16", "16",
]  # fmt: skip


def tiny_args(tmp_path: Path, *extra: str) -> Args:
    return ppo.parse_args([*TINY, "--out-dir", str(tmp_path), "--eval-episodes", "0", *extra])


# --- the command line --------------------------------------------------------------------------


def test_every_field_has_a_flag_whose_help_is_its_docstring() -> None:
    parser = ppo.build_parser()
    docs = ppo.field_docs(Args)
    actions = {a.dest: a for a in parser._actions}
    for f in dataclasses.fields(Args):
        assert f.name in actions, f.name
        action = actions[f.name]
        assert "--" + f.name.replace("_", "-") in action.option_strings
        assert action.help == docs[f.name]
        assert docs[f.name], f.name


def test_help_lists_every_flag_and_exits_zero(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["ppo", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for f in dataclasses.fields(Args):
        assert "--" + f.name.replace("_", "-") in out


def test_defaults_of_the_parser_are_the_dataclass_defaults() -> None:
    assert ppo.parse_args([]) == Args()


def test_flags_parse_to_typed_fields() -> None:
    args = ppo.parse_args(
        ["--net-arch", "32", "8", "--no-normalize", "--target-kl", "none", "--gamma", "0.5"]
    )
    assert args.net_arch == (32, 8)
    assert args.normalize is False
    assert args.target_kl is None
    assert args.gamma == 0.5
    assert ppo.parse_args(["--eval-max-cycles", "77"]).eval_max_cycles == 77


def test_training_horizon_defaults_per_mode() -> None:
    assert Args(n_links=4).train_max_cycles == 200
    assert Args(n_links=4, action_mode="cyclic").train_max_cycles == 400
    assert Args(n_links=4, train_cycles_per_link=7).train_max_cycles == 28
    with pytest.raises(ValueError, match="train_cycles_per_link"):
        Args(train_cycles_per_link=0)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--n-links", "0"], "n_links"),
        (["--n-links", "two"], "--n-links"),
        (["--action-mode", "torque"], "--action-mode"),
        (["--env-id", "pkg.module:Evil"], "--env-id"),
        (["--gamma", "1.5"], "gamma"),
        (["--learning-rate", "nan"], "learning_rate"),
        (["--net-arch", "0"], "net_arch"),
        (["--batch-size", "99999"], "batch_size"),
        (["--features", "kinematic", "--normalize"], "normalize"),
        (["--curriculum", "distance", "--target", "point1"], "curriculum"),
    ],
)
def test_bad_values_exit_with_status_2_naming_them(
    argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["ppo", *argv])
    assert exc.value.code == 2
    assert needle in capsys.readouterr().err


def test_unknown_algorithm_exits_with_status_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["dqn"])
    assert exc.value.code == 2
    assert "dqn" in capsys.readouterr().err


def test_args_raise_value_error_naming_the_field() -> None:
    with pytest.raises(ValueError, match="num_envs"):
        Args(num_envs=0)
    with pytest.raises(ValueError, match="schedule"):
        Args(schedule="random")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="max_step_deg"):
        Args(max_step_deg=math.inf)


def test_rollout_not_a_multiple_of_batch_size_warns() -> None:
    with pytest.warns(UserWarning, match="batch_size"):
        Args(num_envs=3, n_steps=100, batch_size=64)


def test_field_docs_refuses_an_undocumented_field() -> None:
    @dataclasses.dataclass
    class Partial:
        documented: int = 1
        """Has help."""
        bare: int = 2

    with pytest.raises(ValueError, match="bare"):
        ppo.field_docs(Partial)


def test_module_entry_point_runs() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "train.ppo", "--help"], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0
    assert "--total-timesteps" in done.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "train.ppo", "--n-links", "-3"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert bad.returncode == 2
    assert "n_links" in bad.stderr


# --- run directory -------------------------------------------------------------------------


def test_run_dir_is_env_algo_seed(tmp_path: Path) -> None:
    assert ppo.run_dir_for(Args(out_dir=str(tmp_path), seed=7)) == (
        tmp_path / "NLinkChain-v0__ppo__7"
    )


def test_existing_run_needs_overwrite(tmp_path: Path) -> None:
    args = tiny_args(tmp_path)
    ppo.train(args)
    with pytest.raises(ValueError, match="overwrite"):
        ppo.train(args)
    ppo.train(dataclasses.replace(args, overwrite=True))


# --- training aids and features ------------------------------------------------------------


def test_sample_target_near_stays_in_the_disc_and_reachable() -> None:
    rng = np.random.default_rng(0)
    lengths = np.ones(4)
    center = np.array([4.0, 0.0])  # the straight chain's end, on the outer rim
    for _ in range(200):
        t = ppo.sample_target_near(rng, center, 0.5, lengths)
        assert np.hypot(*(t - center)) <= 0.5
        assert np.hypot(*t) <= 4.0
    with pytest.raises(ValueError, match="radius"):
        ppo.sample_target_near(rng, center, 0.0, lengths)


def test_target_curriculum_draws_near_the_start_and_respects_options() -> None:
    env = ppo.TargetCurriculum(
        gym.make("NLinkChain-v0", n_links=5, start="random"), radius_fraction=0.1
    )
    for seed in range(20):
        env.reset(seed=seed)
        base = env.unwrapped
        start_end = forward_kinematics(base.q, base.link_lengths)[-1]
        assert np.hypot(*(base.target - start_end)) <= 0.1 * base.total_length
    env.reset(options={"target": (1.0, 2.0), "q": np.zeros(5)})
    assert env.unwrapped.target.tolist() == [1.0, 2.0]
    with pytest.raises(ValueError, match="radius fraction"):
        env.set_radius_fraction(-1.0)


def test_full_curriculum_radius_is_the_envs_own_distribution() -> None:
    wrapped = ppo.TargetCurriculum(gym.make("NLinkChain-v0", n_links=5), radius_fraction=2.0)
    plain = gym.make("NLinkChain-v0", n_links=5)
    for seed in range(5):
        a, _ = wrapped.reset(seed=seed)
        b, _ = plain.reset(seed=seed)
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("mode", ["joints", "cyclic"])
def test_kinematic_features_are_the_chain_geometry(mode: str) -> None:
    env = gym.make("NLinkChain-v0", n_links=6, start="random", action_mode=mode).unwrapped
    extractor = ppo.KinematicFeatures(env.observation_space, 6)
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
        ppo.KinematicFeatures(env.observation_space, 5)


# --- train, save, load, evaluate --------------------------------------------------------------


def _observations(n_links: int, mode: str, count: int = 32) -> np.ndarray:
    env = gym.make("NLinkChain-v0", n_links=n_links, start="random", action_mode=mode)
    return np.stack([env.reset(seed=s)[0] for s in range(count)])


@pytest.mark.parametrize(
    "extra",
    [
        ["--features", "raw", "--normalize"],
        ["--features", "kinematic", "--no-normalize", "--action-mode", "cyclic"],
    ],
    ids=["raw-normalized", "kinematic-cyclic"],
)
def test_round_trip_gives_identical_deterministic_actions(tmp_path: Path, extra: list[str]) -> None:
    args = tiny_args(tmp_path, *extra)
    run = ppo.train(args)
    assert (run.run_dir / "model.zip").is_file()
    assert (run.run_dir / "vecnormalize.pkl").is_file() == args.normalize
    loaded = ppo.load_policy(run.run_dir / "model.zip")
    obs = _observations(args.n_links, args.action_mode)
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


def test_load_policy_needs_an_existing_model(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no PPO model"):
        ppo.load_policy(tmp_path)


def test_native_and_dummy_backends_train_the_same_model(tmp_path: Path) -> None:
    params = []
    for backend in ("native", "dummy"):
        args = tiny_args(tmp_path / backend, "--vec-backend", backend)
        model = ppo.train(args).model
        params.append([p.detach().clone() for p in model.policy.parameters()])
    for a, b in zip(*params, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_curriculum_trains_on_both_backends_and_grows(tmp_path: Path) -> None:
    for backend in ("native", "dummy"):
        args = tiny_args(
            tmp_path / backend,
            "--vec-backend", backend,
            "--curriculum", "distance",
            "--curriculum-start", "0.2",
            "--curriculum-fraction", "0.5",
            "--total-timesteps", "256",
        )  # fmt: skip
        run = ppo.train(args)
        assert (run.run_dir / "model.zip").is_file()
        if backend == "dummy":
            # Two rollouts: the second starts at half the budget, where the radius is full.
            radii = run.model.get_env().get_attr("radius_fraction")
            assert radii == [2.0] * args.num_envs


def test_nlink_train_ppo_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = [
        "ppo",
        *TINY,
        "--out-dir", str(tmp_path),
        "--seed", "3",
        "--features", "kinematic",
        "--no-normalize",
        "--eval-episodes", "3",
        "--eval-max-cycles", "60",
    ]  # fmt: skip
    assert cli.main(argv) == 0
    run_dir = tmp_path / "NLinkChain-v0__ppo__3"
    for name in ("model.zip", "config.json", "eval.csv", "eval.md", "episodes.csv"):
        assert (run_dir / name).is_file(), name
    config = json.loads((run_dir / "config.json").read_text())
    assert config["args"]["seed"] == 3
    assert config["args"]["net_arch"] == [16, 16]
    assert config["status"] == "trained"
    assert config["timesteps"] >= 128
    assert config["train_max_cycles"] == 50 * 3
    assert config["eval_max_cycles"] == 60
    with (run_dir / "eval.csv").open() as fh:
        table = list(csv.DictReader(fh))
    assert [r["policy"] for r in table] == ["PPO", "CCD", "iCCD"]
    assert all(int(r["episodes"]) == 3 for r in table)
    with (run_dir / "episodes.csv").open() as fh:
        episodes = list(csv.DictReader(fh))
    assert list(episodes[0]) == list(POLICY_COLUMNS)
    # Every policy saw the same three targets.
    by_policy: dict[str, list[tuple[str, str]]] = {}
    for r in episodes:
        by_policy.setdefault(r["policy"], []).append((r["target_x"], r["target_y"]))
    assert len(by_policy) == 3 and len(by_policy["PPO"]) == 3
    assert by_policy["PPO"] == by_policy["CCD"] == by_policy["iCCD"]
    # CCD at n = 3 reaches these targets well within 60 cycles.
    ccd = next(r for r in table if r["policy"] == "CCD")
    assert float(ccd["success_rate"]) == 1.0
    assert "PPO" in capsys.readouterr().out
    # Re-evaluating the saved run reproduces the table.
    again = ppo.evaluate_run(run_dir)
    assert [r["successes"] for r in again] == [int(r["successes"]) for r in table]


class _RowwiseCCD:
    """CCD from the cyclic observation alone (cos, sin of the CCD angle): row-wise, batchable."""

    def __init__(self, max_step: float) -> None:
        self.max_step = max_step

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:  # fmt: skip
        obs = np.asarray(observation, dtype=np.float64)
        delta = np.arctan2(obs[..., -1], obs[..., -2])
        return np.clip(delta / self.max_step, -1.0, 1.0)[..., None], None


def test_batched_evaluation_equals_the_sequential_loop_for_a_rowwise_policy() -> None:
    kwargs = {"n_links": 4, "max_step_deg": 10.0, "action_mode": "cyclic", "start": "random"}
    policy = _RowwiseCCD(math.radians(10.0))
    batched = ppo.evaluate_batched(policy, kwargs, 6, 11, 300, name="rowwise")
    sequential = evaluate_policy(policy, kwargs, 6, 11, 300, name="rowwise")
    assert any(r["success"] for r in batched)
    for a, b in zip(batched, sequential, strict=True):
        a.pop("time_s")
        b.pop("time_s")
        assert a == b
    with pytest.raises(ValueError, match="max_cycles"):
        ppo.evaluate_batched(policy, dict(kwargs, max_cycles=3), 2, 0, 10)


def test_summarize_follows_nlink_eval() -> None:
    rows = [
        {"policy": "p", "action_mode": "joints", "schedule": "ccd", "success": ok,
         "cycles": c, "joint_updates": 3 * c, "final_error": e, "max_cycles": 100}
        for ok, c, e in [(True, 10, 0.005), (True, 30, 0.009), (False, 100, 0.5)]
    ]  # fmt: skip
    row = ppo.summarize(rows)
    assert row["successes"] == 2
    assert row["success_rate"] == pytest.approx(2 / 3)
    assert row["cycles_median"] == 20.0  # over the successes only
    assert row["joint_updates_median"] == 90.0  # over all episodes
    assert row["final_error_median"] == 0.009
    with pytest.raises(ValueError, match="one policy"):
        ppo.summarize([*rows, dict(rows[0], policy="q")])


def test_nlink_eval_policies_runs_a_trained_model(tmp_path: Path) -> None:
    from baselines import evaluate

    run = ppo.train(tiny_args(tmp_path, "--features", "kinematic", "--no-normalize"))
    out = tmp_path / "eval"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = evaluate.main(
            [
                "policies",
                "--n-links", "3",
                "--max-step-deg", "10",
                "--episodes", "2",
                "--seed", "0",
                "--action-mode", "joints",
                "--max-cycles", "40",
                "--ppo", str(run.run_dir / "model.zip"),
                "--out", str(out),
            ]
        )  # fmt: skip
    assert code == 0
    with (out / "policies.csv").open() as fh:
        rows = [r for r in csv.DictReader(fh) if r["policy"] == "PPO"]
    assert len(rows) == 2
    # nlink-eval's plain SB3 load acts like our loader on the same observations.
    obs = _observations(3, "joints", 8)
    from stable_baselines3 import PPO

    plain = PPO.load(run.run_dir / "model.zip", device="cpu")
    np.testing.assert_array_equal(
        plain.predict(obs, deterministic=True)[0], ppo.load_policy(run.run_dir).predict(obs)[0]
    )
