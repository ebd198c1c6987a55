"""``train.ppo`` and ``train.evaluate``: run directory, training, ``nlink-train ppo`` end to end."""

from __future__ import annotations

import csv
import dataclasses
import json
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from baselines.cli import main as nlink_eval
from baselines.episodes import EPISODE_COLUMNS, SUMMARY_COLUMNS
from tests.train.test_policy import observations
from train import cli, ppo
from train.config import Args
from train.evaluate import evaluate_run
from train.policy import load_policy


def test_public_names_keep_their_old_import_paths() -> None:
    import train

    assert ppo.Args is Args
    assert ppo.evaluate_run is evaluate_run and ppo.load_policy is load_policy  # docs/ppo.md
    assert callable(ppo.train) and callable(ppo.main)
    assert train.SB3VecEnv.__module__ == "train.sb3_vec"
    assert train.make_sb3_vec_env.__module__ == "train.sb3_vec"
    with pytest.raises(AttributeError):
        train.no_such_name  # noqa: B018


def test_run_dir_is_env_algo_seed(tmp_path: Path) -> None:
    assert ppo.run_dir_for(Args(out_dir=str(tmp_path), seed=7)) == (
        tmp_path / "NLinkChain-v0__ppo__7"
    )


def test_existing_run_needs_overwrite(tmp_path: Path, tiny_args: Callable[..., Args]) -> None:
    args = tiny_args(tmp_path)
    ppo.train(args)
    with pytest.raises(ValueError, match="overwrite"):
        ppo.train(args)
    ppo.train(dataclasses.replace(args, overwrite=True))


def test_native_and_dummy_backends_train_the_same_model(
    tmp_path: Path, tiny_args: Callable[..., Args]
) -> None:
    params = []
    for backend in ("native", "dummy"):
        args = tiny_args(tmp_path / backend, "--vec-backend", backend)
        model = ppo.train(args).model
        params.append([p.detach().clone() for p in model.policy.parameters()])
    for a, b in zip(*params, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_curriculum_trains_on_both_backends_and_grows(
    tmp_path: Path, tiny_args: Callable[..., Args]
) -> None:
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
        # Two rollouts: the second starts at half the budget, where the radius is full.
        env = run.model.get_env()
        if backend == "dummy":
            assert env.get_attr("radius_fraction") == [2.0] * args.num_envs
        else:  # the sub-envs share one sampler, an extension of the adapter
            assert env.unwrapped.extensions["curriculum"].radius_fraction == 2.0


def test_nlink_train_ppo_end_to_end(
    tmp_path: Path, tiny_argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [
        "ppo",
        *tiny_argv,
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
        reader = csv.DictReader(fh)
        table = list(reader)
    assert reader.fieldnames == list(SUMMARY_COLUMNS)
    assert [r["policy"] for r in table] == ["PPO", "CCD", "iCCD"]
    assert all(int(r["episodes"]) == 3 for r in table)
    with (run_dir / "episodes.csv").open() as fh:
        episodes = list(csv.DictReader(fh))
    assert list(episodes[0]) == list(EPISODE_COLUMNS)
    # Every policy saw the same three targets.
    by_policy: dict[str, list[tuple[str, str]]] = {}
    for r in episodes:
        by_policy.setdefault(r["policy"], []).append((r["target_x"], r["target_y"]))
    assert len(by_policy) == 3 and len(by_policy["PPO"]) == 3
    assert by_policy["PPO"] == by_policy["CCD"] == by_policy["iCCD"]
    # CCD at n = 3 reaches these targets well within 60 cycles.
    ccd = next(r for r in table if r["policy"] == "CCD")
    assert float(ccd["success_rate"]) == 1.0
    out = capsys.readouterr().out
    assert "PPO" in out and "success = error < 0.01 within 60 cycles" in out
    # Re-evaluating the saved run reproduces the table.
    again = evaluate_run(run_dir)
    assert [r["successes"] for r in again] == [int(r["successes"]) for r in table]
    assert (run_dir / "eval.md").read_text() in out
    # A second run in the same directory is refused with status 2 unless --overwrite.
    assert cli.main(argv) == 2
    assert "overwrite" in capsys.readouterr().err


def test_evaluate_run_needs_a_run_directory(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="not a run directory"):
        evaluate_run(tmp_path)


def test_nlink_eval_policies_runs_a_trained_model(
    tmp_path: Path, tiny_args: Callable[..., Args]
) -> None:
    run = ppo.train(tiny_args(tmp_path, "--features", "kinematic", "--no-normalize"))
    out = tmp_path / "eval"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = nlink_eval(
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
    obs = observations(3, "joints", 8)
    from stable_baselines3 import PPO

    plain = PPO.load(run.run_dir / "model.zip", device="cpu")
    np.testing.assert_array_equal(
        plain.predict(obs, deterministic=True)[0], load_policy(run.run_dir).predict(obs)[0]
    )
