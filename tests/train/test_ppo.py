"""``train.ppo`` and ``train.evaluate``: run directory, training, ``nlink-train ppo`` end to end."""

from __future__ import annotations

import csv
import dataclasses
import errno
import json
import os
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import stable_baselines3
import torch

from baselines.evaluation.cli import main as nlink_eval
from baselines.evaluation.episodes import EPISODE_COLUMNS, SUMMARY_COLUMNS
from baselines.evaluation.paired import PAIRED_COLUMNS
from tests.train.test_policy import observations
from train import cli, ppo
from train import run as train_run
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


def test_training_leaves_no_folder_in_the_temp_directory(
    tmp_path: Path,
    tiny_args: Callable[..., Args],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    # SB3's default logger makes tempdir/SB3-<date> on every learn() without a log folder.
    temp = tmp_path / "temp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    ppo.train(tiny_args(tmp_path / "quiet"))
    ppo.train(tiny_args(tmp_path / "verbose", "--verbose", "1"))
    assert [p.name for p in temp.iterdir() if p.name.startswith("SB3-")] == []
    assert "total_timesteps" in capsys.readouterr().out  # verbose still logs to stdout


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
    paired = list(PAIRED_COLUMNS)
    assert reader.fieldnames == ["n_links", "split", "first_seed", *SUMMARY_COLUMNS, *paired]
    assert [r["policy"] for r in table] == ["PPO", "CCD", "iCCD"]
    assert {r["n_links"] for r in table} == {"3"}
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
    # nlink-train evaluate rewrites the same tables (but for the episodes' times).
    before = (run_dir / "eval.csv").read_bytes()
    assert cli.main(["evaluate", str(run_dir)]) == 0
    assert (run_dir / "eval.csv").read_bytes() == before
    assert "evaluated in" in capsys.readouterr().out
    # A second run in the same directory is refused with status 2 unless --overwrite.
    assert cli.main(argv) == 2
    assert "overwrite" in capsys.readouterr().err


def test_evaluate_run_needs_a_run_directory(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="not a run directory"):
        evaluate_run(tmp_path)


def test_nlink_train_evaluate_refuses_a_directory_without_a_run_before_any(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from train import evaluate

    monkeypatch.setattr(evaluate, "evaluate_run", lambda *a: pytest.fail("evaluated"))
    assert cli.main(["evaluate", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a run directory" in err and str(tmp_path) in err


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


# --- the output path and the run's status -------------------------------------------------------


def _no_env_built(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if a training env is built (the output must be checked before)."""

    def refuse(args: Args) -> None:
        raise AssertionError("the training env was built before the output was checked")

    monkeypatch.setattr(train_run, "make_train_env", refuse)


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert cli.main(["ppo", *argv]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1, err
    return err


def test_out_dir_that_is_a_file_exits_2_naming_it(
    tmp_path: Path,
    tiny_argv: list[str],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    _no_env_built(monkeypatch)
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    for out in (a_file, a_file / "below"):
        err = _refused([*tiny_argv, "--out", str(out)], capsys)
        assert "--out " in err and str(out) in err
    # The run directory itself in the way as a file.
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "NLinkChain-v0__ppo__0").write_text("")
    err = _refused([*tiny_argv, "--out-dir", str(tmp_path / "runs")], capsys)
    assert "NLinkChain-v0__ppo__0" in err


@pytest.mark.skipif(
    not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root writes to read-only dirs"
)
def test_read_only_out_dir_exits_2_naming_it(
    tmp_path: Path,
    tiny_argv: list[str],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    _no_env_built(monkeypatch)
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        err = _refused([*tiny_argv, "--out-dir", str(locked)], capsys)
    finally:
        locked.chmod(0o700)
    assert str(locked) in err


@pytest.mark.parametrize("errno_code", [errno.EROFS, errno.EACCES, errno.ENOSPC])
def test_unwritable_run_dir_exits_2_naming_it(
    tmp_path: Path,
    tiny_argv: list[str],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    errno_code: int,
) -> None:
    """Any OSError of the write check (here a simulated one, as root passes permissions)."""
    _no_env_built(monkeypatch)

    def unwritable(*args: object, **kwargs: object) -> None:
        raise OSError(errno_code, os.strerror(errno_code))

    # The write check creates a probe file (baselines.evaluation.lock.prepare_output_dir).
    monkeypatch.setattr(Path, "touch", unwritable)
    err = _refused([*tiny_argv, "--out-dir", str(tmp_path / "out")], capsys)
    assert str(tmp_path / "out") in err and os.strerror(errno_code) in err


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux /proc")
def test_pseudo_file_system_out_dir_exits_2(
    tiny_argv: list[str], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _no_env_built(monkeypatch)
    err = _refused([*tiny_argv, "--out-dir", "/proc/self/nlink-runs"], capsys)
    assert "/proc/self/nlink-runs" in err


def test_huge_num_envs_is_refused_before_a_run_directory_exists(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["ppo", "--num-envs", "1000000000", "--out-dir", str(tmp_path / "runs")])
    assert exc.value.code == 2
    assert "--num-envs" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def _config(run_dir: Path) -> dict[str, object]:
    return json.loads((run_dir / "config.json").read_text())


@pytest.mark.parametrize("backend", ["native", "dummy"])
def test_a_failed_training_is_marked_failed_and_exits_1(
    tmp_path: Path,
    tiny_argv: list[str],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    backend: str,
) -> None:
    def out_of_memory(self: object, *args: object, **kwargs: object) -> None:
        raise MemoryError("Unable to allocate 74.5 GiB for an array")

    monkeypatch.setattr(stable_baselines3.PPO, "learn", out_of_memory)
    argv = ["ppo", *tiny_argv, "--out-dir", str(tmp_path), "--vec-backend", backend]
    assert cli.main(argv) == ppo.EXIT_TRAINING_FAILED == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "MemoryError" in err and "Traceback" not in err
    run_dir = tmp_path / "NLinkChain-v0__ppo__0"
    saved = _config(run_dir)
    assert saved["status"] == "failed"
    assert saved["error"]["type"] == "MemoryError"  # type: ignore[index]
    assert "74.5 GiB" in saved["error"]["message"]  # type: ignore[index]
    assert "out_of_memory" in saved["error"]["traceback"]  # type: ignore[index]
    assert saved["timesteps"] == 0
    assert not (run_dir / "model.zip").exists()
    # The Python API re-raises the original exception after marking the run.
    with pytest.raises(MemoryError):
        ppo.train(Args.from_json(saved["args"]))  # type: ignore[arg-type]
    assert _config(run_dir)["status"] == "failed"
    # A failed run holds no model, so a rerun needs no --overwrite.
    monkeypatch.undo()
    assert cli.main([*argv, "--eval-episodes", "0"]) == 0
    assert _config(run_dir)["status"] == "trained"


def test_a_failure_building_the_env_is_marked_failed(
    tmp_path: Path, tiny_args: Callable[..., Args], monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(args: Args) -> None:
        raise RuntimeError("no env today")

    monkeypatch.setattr(train_run, "make_train_env", broken)
    with pytest.raises(RuntimeError, match="no env today"):
        ppo.train(tiny_args(tmp_path))
    saved = _config(tmp_path / "NLinkChain-v0__ppo__0")
    assert saved["status"] == "failed" and "timesteps" not in saved
    error = saved["error"]
    assert isinstance(error, dict)
    assert (error["type"], error["message"]) == ("RuntimeError", "no env today")


def test_an_interrupted_training_is_marked_and_exits_130(
    tmp_path: Path,
    tiny_argv: list[str],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    def interrupted(self: object, *args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(stable_baselines3.PPO, "learn", interrupted)
    assert cli.main(["ppo", *tiny_argv, "--out-dir", str(tmp_path)]) == 130
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "interrupted" in err and "Traceback" not in err
    saved = _config(tmp_path / "NLinkChain-v0__ppo__0")
    assert saved["status"] == "interrupted"
    assert saved["error"]["type"] == "KeyboardInterrupt"  # type: ignore[index]


def test_an_interrupted_evaluation_exits_130_keeping_the_trained_run(
    tmp_path: Path,
    tiny_argv: list[str],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    def interrupted(run_dir: Path) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(train_run, "evaluate_run", interrupted)
    assert cli.main(["ppo", *tiny_argv, "--out-dir", str(tmp_path)]) == 130
    assert "evaluation" in capsys.readouterr().err
    run_dir = tmp_path / "NLinkChain-v0__ppo__0"
    assert _config(run_dir)["status"] == "trained" and (run_dir / "model.zip").is_file()
