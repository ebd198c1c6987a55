"""``nlink-train sweep``: both backends, resume, bad input; and the progress of long commands."""

from __future__ import annotations

import csv
import io
import json
import shutil
import socket
import sys
from collections.abc import Callable
from importlib.util import find_spec
from pathlib import Path
from typing import Any

import pytest

from train import cli, ppo, sweep
from train.config import Args
from train.config_cli import parse_args, split_progress
from train.sweep import backends, progress, runs

pytestmark = pytest.mark.skipif(
    find_spec("rliable") is None,
    reason='rliable is not installed: pip install -e ".[stats]" (make install installs it)',
)
needs_ray = pytest.mark.skipif(
    find_spec("ray") is None,
    reason='ray is not installed: pip install -e ".[scale]" (make install installs it)',
)

BUDGET = 512  # steps of each trial: four rollouts (what the tests check needs no more)

# The trainer of every trial: one 2 x 64-step rollout at a time, a 16 x 16 network, short
# evaluation episodes.
TRAINER = [
    "--num-envs", "2",
    "--n-steps", "64",
    "--batch-size", "64",
    "--n-epochs", "1",
    "--net-arch", "16", "16",
    "--eval-max-cycles", "100",
]  # fmt: skip
GRID = {
    "--n-links": ["3"],
    "--seed": ["0", "1"],
    "--action-mode": ["joints"],
    "--total-timesteps": [str(BUDGET)],
    "--episodes": ["3"],
}


def _argv(out: Path, *extra: str, progress: bool = False, **grid: list[str]) -> list[str]:
    """``nlink-train sweep`` argv: GRID with ``grid`` (``n_links=["0"]``) replacing its flags."""
    flags = dict(GRID)
    for name, values in grid.items():
        flags["--" + name.replace("_", "-")] = values
    argv = ["sweep"]
    for flag, values in flags.items():
        argv += [flag, *values]
    quiet = [] if progress else ["--no-progress"]
    return [*argv, *TRAINER, *quiet, *extra, "--out", str(out)]


def _config() -> sweep.SweepConfig:
    return sweep.SweepConfig(
        n_links=(3,),
        seeds=(0, 1),
        action_modes=("joints",),
        total_timesteps=BUDGET,
        eval_episodes=3,
        base=parse_args(TRAINER),
    )


def _rows(out: Path) -> list[dict[str, str]]:
    with (out / sweep.RUNS_CSV).open(newline="") as handle:
        reader = csv.DictReader(handle)
        assert tuple(reader.fieldnames or ()) == sweep.RUN_COLUMNS
        return list(reader)


def _untimed(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k not in sweep.TIME_COLUMNS} for r in rows]


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sweep") / "local"
    assert cli.main(_argv(out, "--workers", "2")) == 0
    return out


def test_local_sweep_writes_a_run_per_trial_runs_csv_and_the_leaderboard(
    local_sweep: Path,
) -> None:
    rows = _rows(local_sweep)
    assert [(r["n_links"], r["action_mode"], r["seed"]) for r in rows] == [
        ("3", "joints", "0"),
        ("3", "joints", "1"),
    ]
    for row in rows:
        run_dir = local_sweep / row["run"]
        assert run_dir.parent.name == "n3__joints__10deg"
        config = json.loads((run_dir / "config.json").read_text())
        assert config["status"] == "trained"
        assert config["args"]["seed"] == int(row["seed"])
        assert run_dir.name == ppo.run_dir_for(Args.from_json(config["args"])).name
        with (run_dir / "eval.csv").open() as handle:
            table = {r["policy"]: r for r in csv.DictReader(handle)}
        assert row["success_rate"] == table["PPO"]["success_rate"]
        assert row["ccd_cycles_median"] == table["CCD"]["cycles_median"]
        assert int(row["timesteps"]) >= BUDGET and row["eval_max_cycles"] == "100"
        assert json.loads(row["overrides"])["net_arch"] == [16, 16]
    # The leaderboard is that of runs.csv.
    from train.leaderboard import leaderboard_rows

    with (local_sweep / "leaderboard.csv").open(newline="") as handle:
        board = list(csv.DictReader(handle))
    assert [(r["policy"], r["action_mode"], r["runs"]) for r in board] == [
        ("PPO", "joints", "2"),
        ("CCD", "cyclic", ""),
        ("iCCD", "cyclic", ""),
    ]
    again = leaderboard_rows(sweep.read_runs_csv(local_sweep / sweep.RUNS_CSV))
    assert float(board[0]["success_iqm"]) == again[0]["success_iqm"]
    assert float(board[0]["success_ci_high"]) == again[0]["success_ci_high"]
    assert "| 3 | 10° | PPO | joints | 2 |" in (local_sweep / "leaderboard.md").read_text()
    assert (local_sweep / "performance_profile.png").read_bytes()[:4] == b"\x89PNG"


@needs_ray
@pytest.mark.ray
def test_ray_backend_gives_the_local_backends_rows(local_sweep: Path, tmp_path: Path) -> None:
    out = tmp_path / "ray"
    assert cli.main(_argv(out, "--backend", "ray", "--workers", "2")) == 0
    assert _untimed(_rows(out)) == _untimed(_rows(local_sweep))
    import ray

    assert not ray.is_initialized()  # the sweep's own local instance is shut down


class _Queue:
    def __init__(self) -> None:
        self.items: list[Any] = []

    def put_nowait(self, item: Any) -> None:
        self.items.append(item)


def test_a_worker_without_the_sweep_directory_sends_the_run_back(
    local_sweep: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    trial = _config().trials(tmp_path)[1]
    done = local_sweep / trial.run

    places: list[str] = []

    def fake_trial(args_json: dict[str, Any], report: Callable[[int], None]) -> None:
        # Stands in for training: the run the local backend trained under the same settings.
        args = Args.from_json(args_json)
        places.append(args.out_dir)
        report(0)
        if args.out_dir != trial.args.out_dir:
            shutil.copytree(done, Path(args.out_dir) / done.name)
        report(args.total_timesteps)

    monkeypatch.setattr(backends, "execute_trial", fake_trial)
    queue = _Queue()
    # The token does not match: the worker sees another file system, trains in a temporary
    # directory and returns the run's files.
    files = backends.ray_trial(1, trial.args.to_json(), queue, str(tmp_path), "not-this-one")
    assert files is not None and {"model.zip", "config.json", "eval.csv"} <= set(files)
    assert queue.items == [(1, 0), (1, BUDGET)]
    assert places[0] != trial.args.out_dir  # a temporary directory of the worker
    backends.unpack(files, tmp_path / trial.run, trial.args)
    (row,) = runs.trial_rows(tmp_path, trial)
    expected = _rows(local_sweep)[1]
    assert runs.RUNS_TABLE.to_csv(row) == expected
    as_mappings = sweep.run_rows(tmp_path, trial)  # the public form: mappings (nan != nan)
    assert [runs.RUNS_TABLE.to_csv(sweep.RunRow(**r)) for r in as_mappings] == [expected]
    config = json.loads((tmp_path / trial.run / "config.json").read_text())
    assert config["args"]["out_dir"] == trial.args.out_dir
    assert config["run_dir"] == str(tmp_path / trial.run)
    # A worker that sees the sweep directory trains in place and sends nothing.
    (tmp_path / backends.TOKEN_FILE).write_text("this-one")
    assert backends.ray_trial(1, trial.args.to_json(), queue, str(tmp_path), "this-one") is None
    assert places[1] == trial.args.out_dir
    with pytest.raises(ValueError, match="outside its run directory"):
        backends.unpack({"../x": b"", "config.json": b"{}"}, tmp_path / "bad", trial.args)


@pytest.mark.training
def test_resume_keeps_finished_runs_and_redoes_an_interrupted_one(
    local_sweep: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "resumed"
    shutil.copytree(local_sweep, out)
    first, second = (out / r["run"] for r in _rows(out))
    kept_model = (first / "model.zip").stat().st_mtime_ns
    # The second run was cut short: still "training", and its row never written.
    config = json.loads((second / "config.json").read_text())
    config["status"] = "training"
    (second / "config.json").write_text(json.dumps(config))
    (second / "model.zip").unlink()
    lines = (out / sweep.RUNS_CSV).read_text().splitlines()
    (out / sweep.RUNS_CSV).write_text("\n".join(lines[:2]) + "\n")

    result = sweep.run_sweep(_config(), out, workers=1, progress=True, bootstrap_reps=100)
    assert (result.kept, result.computed, result.discarded, result.failed) == (1, 1, 1, [])
    assert _untimed(_rows(out)) == _untimed(_rows(local_sweep))
    assert (first / "model.zip").stat().st_mtime_ns == kept_model
    err = capsys.readouterr().err
    assert "2 trials: 1 finished before (kept), 1 to run (local backend, 1 worker)" in err
    assert "[2/2 done, 0 running, 0 left] n=3 joints 10deg seed=1: success" in err

    # Everything finished: nothing runs again.
    again = sweep.run_sweep(_config(), out, progress=False, bootstrap_reps=100)
    assert (again.kept, again.computed, again.discarded) == (2, 0, 0)
    assert _untimed(_rows(out)) == _untimed(_rows(local_sweep))


def test_a_finished_run_under_other_settings_is_refused(
    local_sweep: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "other"
    shutil.copytree(local_sweep, out)
    before = (out / sweep.RUNS_CSV).read_text()
    with pytest.raises(SystemExit) as exc:
        cli.main([*_argv(out), "--gamma", "0.5"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "gamma 0.8 (this sweep: 0.5)" in err and "NLinkChain-v0__ppo__0" in err
    assert (out / sweep.RUNS_CSV).read_text() == before


def test_failed_trials_are_reported_and_exit_1(
    local_sweep: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    out = tmp_path / "failing"
    shutil.copytree(local_sweep, out)
    shutil.rmtree(out / _rows(local_sweep)[1]["run"])  # seed 1 runs again, and fails

    def failing_backend(todo: list[sweep.Trial], workers: int, progress: Any, sink: Any) -> None:
        for trial in todo:
            progress.update(trial.index, 0)
            sink(trial, None, "RuntimeError: boom")

    monkeypatch.setattr(backends, "run_local", failing_backend)
    assert cli.main(_argv(out, progress=True)) == 1
    captured = capsys.readouterr()
    assert "[1/2 done, 0 running, 0 left, 1 failed] n=3 joints 10deg seed=1: FAILED" in captured.err
    assert "trial n=3 joints 10deg seed=1 failed: RuntimeError: boom" in captured.err
    assert "1 of 2 runs finished (1 kept, 0 run" in captured.out
    assert [r["seed"] for r in _rows(out)] == ["0"]  # the leaderboard of the finished run
    with (out / "leaderboard.csv").open() as handle:
        assert next(csv.DictReader(handle))["runs"] == "1"


def test_a_busy_directory_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from filelock import FileLock

    out = tmp_path / "busy"
    out.mkdir()
    with FileLock(str(out / sweep.LOCK_NAME)):
        assert cli.main(_argv(out)) == 2
    assert "in use by another nlink-train sweep" in capsys.readouterr().err
    assert not (out / sweep.RUNS_DIR).exists()


@pytest.mark.parametrize(
    ("extra", "grid", "needle"),
    [
        ([], {"seed": ["0", "0"]}, "argument --seed/--seeds: seeds lists 0 twice"),
        (
            [],
            {"seed": ["0", "-1"]},
            "argument --seed/--seeds: seeds must be non-negative integers, got -1",
        ),
        ([], {"seed": ["4294967296"]}, "argument --seed/--seeds: seed must be an integer in"),
        ([], {"n_links": ["3", "0"]}, "argument --n-links: n_links must be integers >= 1, got 0"),
        ([], {"n_links": ["5000"]}, "argument --n-links: n_links must be an integer in [1, 1000]"),
        ([], {"action_mode": ["joints", "spiral"]}, "got 'spiral'"),
        ([], {"max_step_deg": ["0"]}, "argument --max-step-deg"),
        ([], {"total_timesteps": ["0"]}, "argument --total-timesteps: total_timesteps must be"),
        ([], {"episodes": ["0"]}, "argument --episodes/--eval-episodes: eval_episodes must be"),
        (["--workers", "0"], {}, "argument --workers: workers must be an integer >= 1, got 0"),
        (["--backend", "spark"], {}, "'spark'"),
        (["--ray-address", "127.0.0.1:1"], {}, "--ray-address: needs --backend ray"),
        (["--num-envs", "0"], {}, "--num-envs"),
        (["--n-links", "x"], {}, "argument --n-links: expected an integer, got 'x'"),
        (["--overwrite"], {}, "argument --overwrite: a sweep keeps its finished runs"),
        (["--progress-bar"], {}, "--no-progress"),
        (["--bogus"], {}, "unrecognized arguments: --bogus"),
    ],
)
def test_bad_settings_exit_2_naming_the_value_before_any_trial(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    extra: list[str],
    grid: dict[str, list[str]],
    needle: str,
) -> None:
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        cli.main(_argv(out, *extra, **grid))
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert needle in err
    assert err.startswith("nlink-train sweep: error: ") and err.count("\n") == 1, err
    assert not out.exists()


def test_old_spellings_are_aliases_and_help_lists_every_flag_with_its_default(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    parser = sweep.build_parser()
    old = parser.parse_args(
        "--n-links 3 --seeds 0 1 --action-mode joints --total-timesteps 64 "
        f"--eval-episodes 2 --out-dir {tmp_path} --num-envs 2".split()
    )
    new = parser.parse_args(
        "--n-links 3 --seed 0 1 --action-mode joints --total-timesteps 64 "
        f"--episodes 2 --out {tmp_path} --num-envs 2".split()
    )
    assert old == new and new.seeds == [0, 1] and new.eval_episodes == 2 and new.num_envs == 2
    with pytest.raises(SystemExit) as exc:
        cli.main(["sweep", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for flag in ("--seed S [S ...], --seeds S [S ...]", "--episodes E, --eval-episodes E"):
        assert flag in out
    for flag in ("--workers", "--no-progress", "--out DIR, --out-dir DIR", "--num-envs"):
        assert flag in out
    assert "--overwrite" not in out and "--progress-bar" not in out
    # Every flag's help states its default (or that it is required).
    helps = [a.help for a in parser._actions if a.option_strings and a.dest != "help"]
    assert all("(default:" in h or "(required)" in h for h in helps), helps


def test_python_api_validates_too(tmp_path: Path) -> None:
    with pytest.raises(sweep.SweepError, match="action_modes must be one of"):
        sweep.SweepConfig(n_links=(3,), seeds=(0,), action_modes=("both",), total_timesteps=1)
    with pytest.raises(sweep.SweepError, match="n_links must be a list"):
        sweep.SweepConfig(n_links=3, seeds=(0,), action_modes=("joints",), total_timesteps=1)  # type: ignore[arg-type]
    with pytest.raises(sweep.SweepError, match="backend must be one of"):
        sweep.run_sweep(_config(), tmp_path / "x", backend="dask")
    assert not (tmp_path / "x").exists()


def test_ray_backend_without_ray_exits_2_with_the_install_command(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)
    out = tmp_path / "out"
    assert cli.main(_argv(out, "--backend", "ray")) == 2
    err = capsys.readouterr().err
    assert 'pip install "nlink-chain[scale]"' in err and "--backend ray" in err
    assert not out.exists()


@needs_ray
@pytest.mark.ray
def test_an_unreachable_ray_address_exits_2_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with socket.socket() as probe:  # a port that nothing listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    address = f"127.0.0.1:{port}"
    out = tmp_path / "out"
    assert cli.main(_argv(out, "--backend", "ray", "--ray-address", address)) == 2
    err = capsys.readouterr().err
    assert f"--ray-address '{address}': cannot reach a Ray cluster there" in err
    assert not (out / sweep.RUNS_DIR).exists()


# ---------------------------------------------------------------------------------------------
# Progress: nlink-train ppo, nlink-train sweep, nlink-eval policies
# ---------------------------------------------------------------------------------------------


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_sweep_progress_draws_bars_on_a_terminal(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    trials = _config().trials(tmp_path)
    shown = progress.SweepProgress(True, trials, kept=0, backend="local", workers=2)
    shown.update(1, 0)
    shown.update(1, BUDGET // 2)
    assert set(shown.running) == {1} and shown.running[1].bar.n == BUDGET // 2
    shown.finished(1, None, None)
    shown.update(0, 0)
    shown.finished(0, None, "RuntimeError: boom")
    shown.close()
    text = terminal.getvalue()
    assert "nlink-train sweep" in text and "trial" in text
    assert "n=3 joints 10deg seed=1" in text and f"/{BUDGET}" in text
    assert "seed=0 FAILED: RuntimeError: boom" in text


def test_ppo_shows_progress_lines_off_a_terminal_and_none_with_no_progress(
    tmp_path: Path, tiny_argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [*tiny_argv, "--total-timesteps", "256", "--eval-episodes", "2"]
    argv += ["--eval-max-cycles", "20"]
    assert ppo.main([*argv, "--out-dir", str(tmp_path / "a")]) == 0
    err = capsys.readouterr().err
    assert "nlink-train ppo: 128 / 256 steps (50 %)" in err
    assert "nlink-train ppo: 256 / 256 steps (100 %)" in err
    assert "evaluating PPO, CCD and iCCD on 2 episodes (cap 20 cycles)" in err
    assert ppo.main([*argv, "--no-progress", "--out-dir", str(tmp_path / "b")]) == 0
    assert capsys.readouterr().err == ""


def test_ppo_progress_mode(monkeypatch: pytest.MonkeyPatch) -> None:
    assert ppo.progress_mode(Args(progress_bar=True), False) is None  # --no-progress wins
    assert ppo.progress_mode(Args(progress_bar=True), True) == "bar"
    # From Python, train() stays silent unless asked (progress=True, or progress_bar).
    assert ppo.progress_mode(Args()) is None
    assert ppo.progress_mode(Args(progress_bar=True)) == "bar"
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    assert ppo.progress_mode(Args(), True) == "lines"
    monkeypatch.setattr(sys, "stderr", _Terminal())
    assert ppo.progress_mode(Args(), True) == "bar"
    assert split_progress(["--no-progress", "--n-links", "3"]) == (["--n-links", "3"], False)
    assert split_progress(["--n-links", "3"]) == (["--n-links", "3"], True)
    assert parse_args(["--progress-bar"]).progress_bar is True


@pytest.mark.training
def test_ppo_bar_and_hook(tmp_path: Path, tiny_args: Callable[..., Args]) -> None:
    terminal = _Terminal()
    seen: list[int] = []
    args = tiny_args(tmp_path, "--total-timesteps", "256")
    callback = ppo.ProgressCallback(args.total_timesteps, "bar", seen.append)
    import contextlib

    with contextlib.redirect_stderr(terminal):
        from stable_baselines3 import PPO

        from train.ppo import make_train_env

        model = PPO("MlpPolicy", make_train_env(args), n_steps=64, batch_size=64, n_epochs=1)
        model.learn(total_timesteps=256, callback=callback)
    assert seen == [128, 256]
    assert "256/256" in terminal.getvalue()


def test_policies_progress_lines_bar_and_no_progress(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from baselines.evaluation.cli import main as nlink_eval
    from baselines.evaluation.policy_eval import run_policies

    argv = ["policies", "--n-links", "3", "--max-step-deg", "10", "--episodes", "2"]
    argv += ["--seed", "1", "--max-cycles", "40", "--out", str(tmp_path)]
    assert nlink_eval(argv) == 0
    err = capsys.readouterr().err
    assert "nlink-eval policies: [1/2] CCDPolicy: " in err
    assert "nlink-eval policies: [2/2] ICCDPolicy: " in err
    assert nlink_eval([*argv, "--no-progress"]) == 0
    assert capsys.readouterr().err == ""
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    run_policies(3, 10.0, 2, 1, max_cycles=40, out=tmp_path, progress=True)
    assert "4/4" in terminal.getvalue() and "episode" in terminal.getvalue()
