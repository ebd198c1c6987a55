"""``nlink-train sweep`` against damaged run directories, dying workers and a Ray address
where no Ray cluster answers.

Run directories are written by hand (:func:`write_finished`: what ``nlink-train ppo`` and its
evaluation leave), so that no test here trains: a damaged one is refused (exit 2, the file
named, nothing deleted, no trial run), a provably unfinished one is discarded and its trial run
again, and a trial whose worker process is killed fails alone.
"""

from __future__ import annotations

import json
import os
import signal
import socket
from collections.abc import Callable
from importlib.util import find_spec
from pathlib import Path
from typing import Any

import pytest

from chain_env.splits import TEST, VALIDATION
from train import cli, sweep
from train.config import Args
from train.config_cli import parse_args
from train.eval_table import EVAL_CSV, EVAL_TABLE, VALIDATION_CSV, EvalRow, eval_range
from train.sweep import backends
from train.sweep.settings import run_name

pytestmark = pytest.mark.skipif(
    find_spec("rliable") is None,
    reason='rliable is not installed: pip install -e ".[stats]" (make install installs it)',
)

TRAINER = ["--num-envs", "2", "--n-steps", "64", "--batch-size", "64", "--net-arch", "16", "16"]
BUDGET = 128


def _argv(out: Path, seeds: tuple[int, ...] = (0,), *extra: str) -> list[str]:
    return [
        "sweep",
        "--n-links", "3",
        "--seed", *map(str, seeds),
        "--action-mode", "joints",
        "--total-timesteps", str(BUDGET),
        "--episodes", "3",
        *TRAINER,
        "--no-progress",
        *extra,
        "--out", str(out),
    ]  # fmt: skip


def _config(seeds: tuple[int, ...] = (0,)) -> sweep.SweepConfig:
    return sweep.SweepConfig(
        n_links=(3,),
        seeds=seeds,
        action_modes=("joints",),
        total_timesteps=BUDGET,
        eval_episodes=3,
        base=parse_args(TRAINER),
    )


def write_finished(run_dir: Path, args: Args, status: str = "trained") -> None:
    """The files of a finished run as ``nlink-train ppo`` and its evaluation write them."""
    run_dir.mkdir(parents=True, exist_ok=True)
    config = {
        "args": args.to_json(),
        "run_dir": str(run_dir),
        "algo": "ppo",
        "status": status,
        "timesteps": args.total_timesteps,
        "train_wall_s": 1.5,
        "train_fps": 85.3,
    }
    (run_dir / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    (run_dir / "model.zip").write_bytes(b"PK\x05\x06" + bytes(18))
    EVAL_TABLE.write(run_dir / EVAL_CSV, eval_rows(args, *eval_range(args)))
    validation = ("validation", VALIDATION.default_episodes, VALIDATION.first_seed)
    EVAL_TABLE.write(run_dir / VALIDATION_CSV, eval_rows(args, *validation))
    (run_dir / "eval.md").write_text("# eval\n")


def eval_rows(
    args: Args, split: str, episodes: int, seed: int, ratio: float = 0.9
) -> list[EvalRow]:
    """``eval.csv`` rows of PPO, CCD and iCCD at every length (PPO at ``ratio`` of CCD)."""
    return [
        EvalRow(n, split, seed, policy, mode, "forward", episodes, 2, 2 / 3, 4.0, 5.0, 30.0,
                1e-3, 100, *((1.0,) * 3 if policy == "CCD" else (ratio, ratio - 0.1, ratio + 0.1)),
                0.6, 0.5, 0.7, 0.1, 50.0)
        for n in args.eval_sizes
        for policy, mode in (("PPO", args.action_mode), ("CCD", "cyclic"), ("iCCD", "cyclic"))
    ]  # fmt: skip


def _trial(out: Path, seed: int = 0) -> sweep.Trial:
    return next(t for t in _config((0, 1, 2, 3)).trials(out) if t.args.seed == seed)


def _snapshot(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


@pytest.fixture
def no_trial(monkeypatch: pytest.MonkeyPatch) -> list[sweep.Trial]:
    """The local backend, replaced: it records the trials it is given and fails each."""
    ran: list[sweep.Trial] = []

    def backend(todo: list[sweep.Trial], workers: int, progress: Any, sink: Any) -> None:
        for trial in todo:
            ran.append(trial)
            sink(trial, None, "RuntimeError: not run in this test")

    monkeypatch.setattr(backends, "run_local", backend)
    return ran


def test_a_hand_written_finished_run_is_kept(tmp_path: Path, no_trial: list[sweep.Trial]) -> None:
    trial = _trial(tmp_path)
    write_finished(tmp_path / trial.run, trial.args)
    result = sweep.run_sweep(_config(), tmp_path, progress=False, bootstrap_reps=10)
    assert (result.kept, result.computed, result.discarded, result.failed) == (1, 0, 0, [])
    assert no_trial == [] and result.rows[0]["timesteps"] == BUDGET


def _cut(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _edit_config(change: Callable[[dict[str, Any]], Any]) -> Callable[[Path], None]:
    def edit(run_dir: Path) -> None:
        config = json.loads((run_dir / "config.json").read_text())
        replaced = change(config)
        (run_dir / "config.json").write_text(json.dumps(config if replaced is None else replaced))

    return edit


def _typo(run_dir: Path) -> None:
    path = run_dir / "config.json"
    path.write_text(path.read_text().replace('"status":', '"status";', 1))


def _drop_iccd(run_dir: Path) -> None:
    path = run_dir / EVAL_CSV
    path.write_text("".join(line for line in path.open() if ",iCCD," not in line))


def _as_file(run_dir: Path) -> None:
    for path in run_dir.iterdir():
        path.unlink()
    run_dir.rmdir()
    run_dir.write_text("not a run\n")


DAMAGE: dict[str, tuple[Callable[[Path], None], str, str]] = {
    # name: (the damage, the file named, what the message says)
    "config cut": (lambda d: _cut(d / "config.json"), "config.json", "does not parse as JSON"),
    "config typo": (_typo, "config.json", "does not parse as JSON"),
    "config not utf-8": (
        lambda d: (d / "config.json").write_bytes(b'{"status": "\xff"}'),
        "config.json",
        "is not UTF-8",
    ),
    "config nested deep": (
        lambda d: (d / "config.json").write_text("[" * 100_000 + "]" * 100_000),
        "config.json",
        "nested too deep",
    ),
    "config a list": (_edit_config(lambda c: [c]), "config.json", "holds list"),
    "config a directory": (
        lambda d: ((d / "config.json").unlink(), (d / "config.json").mkdir()),
        "config.json",
        "cannot be read",
    ),
    "args a list": (
        _edit_config(lambda c: c.update(args=[1, 2])),
        "config.json",
        "has args [1, 2]",
    ),
    "args null": (_edit_config(lambda c: c.update(args=None)), "config.json", "has args None"),
    "status typo": (
        _edit_config(lambda c: c.update(status="trainde")),
        "config.json",
        "has status 'trainde', none of 'trained', 'training', 'failed', 'interrupted'",
    ),
    "status missing": (
        _edit_config(lambda c: c.pop("status") and None),
        "config.json",
        "has status None",
    ),
    "unknown args key": (
        _edit_config(lambda c: c["args"].update(gama=0.5)),
        "config.json",
        "has args of no setting nlink-train ppo knows ('gama')",
    ),
    "timesteps text": (
        _edit_config(lambda c: c.update(timesteps="many")),
        "config.json",
        "has timesteps 'many', not a count",
    ),
    "eval.csv cut": (lambda d: _cut(d / EVAL_CSV), EVAL_CSV, "line(s) that do not parse"),
    "eval.csv missing": (lambda d: (d / EVAL_CSV).unlink(), EVAL_CSV, "cannot be read"),
    "eval.csv row dropped": (_drop_iccd, EVAL_CSV, "has no row of iCCD at n_links 3"),
    "eval.csv of another split": (
        lambda d: EVAL_TABLE.write(
            d / EVAL_CSV, eval_rows(_trial(d).args, "validation", 3, VALIDATION.first_seed)
        ),
        EVAL_CSV,
        f"has 3 episodes of the validation split from seed {VALIDATION.first_seed} of PPO at "
        f"n_links 3, where its config.json says 3 episodes of the test split from seed "
        f"{TEST.first_seed}",
    ),
    "eval.csv of an older nlink-train": (
        lambda d: (d / EVAL_CSV).write_text("n_links,policy\r\n3,PPO\r\n"),
        EVAL_CSV,
        "one of an older nlink-train: `nlink-train evaluate RUN_DIR` writes it again",
    ),
    "model missing": (lambda d: (d / "model.zip").unlink(), "model.zip", "is missing"),
    "config missing, model there": (
        lambda d: (d / "config.json").unlink(),
        "config.json",
        "is missing, yet the directory holds model.zip",
    ),
    "run directory a file": (_as_file, "NLinkChain-v0__ppo__0", "is not a directory"),
}


@pytest.mark.parametrize("case", list(DAMAGE))
def test_a_damaged_finished_run_is_refused_naming_the_file_and_nothing_is_deleted(
    case: str,
    tmp_path: Path,
    no_trial: list[sweep.Trial],
    capsys: pytest.CaptureFixture[str],
) -> None:
    damage, name, needle = DAMAGE[case]
    trial = _trial(tmp_path)
    run_dir = tmp_path / trial.run
    write_finished(run_dir, trial.args)
    damage(run_dir)
    before = _snapshot(tmp_path / sweep.RUNS_DIR)
    with pytest.raises(SystemExit) as exc:
        cli.main(_argv(tmp_path))
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert f"{name}'" in err and needle in err and "a damaged run, left as it is" in err, err
    assert f"remove '{run_dir}' to train that run again" in err
    assert no_trial == []
    assert _snapshot(tmp_path / sweep.RUNS_DIR) == before  # nothing deleted, nothing written
    assert not (tmp_path / sweep.RUNS_CSV).exists()


@pytest.mark.parametrize(
    ("saved", "argv", "theirs", "mine"),
    [
        # a run finished on the test split, resumed on the validation split
        ({}, ["--split", "validation"], f"of the test split from seed {TEST.first_seed}",
         f"of the validation split from seed {VALIDATION.first_seed}"),
        # a run of before the splits (eval_seed 12345), resumed by today's default sweep
        ({"eval_seed": VALIDATION.first_seed, "eval_split": None}, [],
         f"of the validation split from seed {VALIDATION.first_seed}",
         f"of the test split from seed {TEST.first_seed}"),
    ],
)  # fmt: skip
def test_a_finished_run_of_other_episodes_is_refused_not_mixed(
    saved: dict[str, Any],
    argv: list[str],
    theirs: str,
    mine: str,
    tmp_path: Path,
    no_trial: list[sweep.Trial],
    capsys: pytest.CaptureFixture[str],
) -> None:
    trial = _trial(tmp_path)
    run_dir = tmp_path / trial.run
    write_finished(run_dir, trial.args)
    config = json.loads((run_dir / "config.json").read_text())
    config["args"].update(saved)
    if config["args"].get("eval_split") is None:
        config["args"].pop("eval_split")  # a config of before the splits has none
    (run_dir / "config.json").write_text(json.dumps(config))
    before = _snapshot(tmp_path / sweep.RUNS_DIR)
    with pytest.raises(SystemExit) as exc:
        cli.main(_argv(tmp_path, (0,), *argv))
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count("\n") == 1, err
    assert "holds a finished run trained under other settings: evaluation" in err
    assert f"3 episodes {theirs}" in err and f"(this sweep: '3 episodes {mine}')" in err, err
    assert no_trial == [] and _snapshot(tmp_path / sweep.RUNS_DIR) == before


def test_runs_csv_names_the_split_and_pairs_with_ccd(
    tmp_path: Path, no_trial: list[sweep.Trial]
) -> None:
    trial = _trial(tmp_path)
    write_finished(tmp_path / trial.run, trial.args)
    result = sweep.run_sweep(_config(), tmp_path, progress=False, bootstrap_reps=10)
    (row,) = sweep.read_runs_csv(result.runs_csv)
    assert (row["split"], row["eval_seed"], row["eval_episodes"]) == ("test", TEST.first_seed, 3)
    assert (row["median_ratio"], row["share_won"], row["ccd_cycles_p90_capped"]) == (
        0.9,
        0.6,
        50.0,
    )


UNFINISHED: dict[str, Callable[[Path], None]] = {
    "training": _edit_config(lambda c: c.update(status="training")),
    "failed": _edit_config(lambda c: c.update(status="failed", args=None)),
    "interrupted": _edit_config(lambda c: c.update(status="interrupted")),
    "evaluation cut short": lambda d: ((d / "eval.md").unlink(), _cut(d / EVAL_CSV)),
    "cut before config.json": lambda d: [p.unlink() for p in d.iterdir()],
}


@pytest.mark.parametrize("case", list(UNFINISHED))
def test_a_provably_unfinished_run_is_discarded_and_run_again(
    case: str, tmp_path: Path, no_trial: list[sweep.Trial]
) -> None:
    trial = _trial(tmp_path)
    write_finished(tmp_path / trial.run, trial.args)
    UNFINISHED[case](tmp_path / trial.run)
    result = sweep.run_sweep(_config(), tmp_path, progress=False, bootstrap_reps=10)
    assert (result.kept, result.discarded) == (0, 1)
    assert [t.index for t in no_trial] == [trial.index]
    assert not (tmp_path / trial.run).exists()


# ---------------------------------------------------------------------------------------------
# Item 5: a worker killed (as the out-of-memory killer does) fails its own trial only
# ---------------------------------------------------------------------------------------------

DOOMED_SEED = 2


def fake_trial(index: int, args_json: dict[str, Any]) -> None:  # runs in the pool's workers
    """Instead of training: a finished run, or for :data:`DOOMED_SEED` a worker's death."""
    args = Args.from_json(args_json)
    run_dir = Path(args.out_dir) / run_name(args)
    write_finished(run_dir, args, status="training")  # ppo writes "training" first
    if args.seed == DOOMED_SEED and os.environ.get("NLINK_TEST_KILL") == "1":
        os.kill(os.getpid(), signal.SIGKILL)
    write_finished(run_dir, args)


@pytest.mark.pool
@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="POSIX signals")
def test_a_killed_worker_fails_only_its_trial_and_says_what_happened(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(backends, "_local_trial", fake_trial)
    monkeypatch.setenv("NLINK_TEST_KILL", "1")  # the spawned workers inherit it
    assert cli.main(_argv(tmp_path, (0, 1, 2, 3), "--workers", "2")) == 1
    captured = capsys.readouterr()
    assert "3 of 4 runs finished (0 kept, 3 run, 0 unfinished discarded)" in captured.out
    assert (
        "trial n=3 joints 10deg seed=2 failed: WorkerDiedError: its worker process died "
        "(killed by signal 9, SIGKILL" in captured.err
    )
    assert "traceback" not in captured.err.lower()
    doomed = _trial(tmp_path, DOOMED_SEED)
    config = json.loads((tmp_path / doomed.run / "config.json").read_text())
    assert config["status"] == "failed"
    assert config["error"]["type"] == "WorkerDiedError"
    assert config["error"]["message"].startswith("its worker process died (killed by signal 9")

    # Run again: the three finished runs are kept, the failed one runs again.
    monkeypatch.setenv("NLINK_TEST_KILL", "0")
    assert cli.main(_argv(tmp_path, (0, 1, 2, 3), "--workers", "2")) == 0
    assert "4 of 4 runs finished (3 kept, 1 run, 1 unfinished discarded)" in capsys.readouterr().out


def test_a_failure_names_the_traceback_only_where_config_json_holds_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def backend(todo: list[sweep.Trial], workers: int, progress: Any, sink: Any) -> None:
        for trial in todo:
            run_dir = tmp_path / trial.run
            write_finished(run_dir, trial.args, status="training")
            if trial.args.seed == 0:  # nlink-train ppo marked it failed, with its traceback
                config = json.loads((run_dir / "config.json").read_text())
                config.update(
                    status="failed", error={"type": "E", "message": "m", "traceback": "T"}
                )
                (run_dir / "config.json").write_text(json.dumps(config))
            sink(trial, None, "RuntimeError: boom")

    monkeypatch.setattr(backends, "run_local", backend)
    assert cli.main(_argv(tmp_path, (0, 1))) == 1
    err = capsys.readouterr().err
    seed0 = tmp_path / _trial(tmp_path, 0).run / "config.json"
    assert f"seed=0 failed: RuntimeError: boom (traceback in {seed0})" in err
    assert "seed=1 failed: RuntimeError: boom\n" in err
    assert "2 trial(s) failed (the finished runs are kept); run the same command again" in err


# ---------------------------------------------------------------------------------------------
# Item 4: --ray-address where something that is not Ray listens
# ---------------------------------------------------------------------------------------------


@pytest.mark.ray
@pytest.mark.subprocess  # the handshake's child process
@pytest.mark.skipif(find_spec("ray") is None, reason='ray is not installed: pip install ".[scale]"')
@pytest.mark.parametrize(
    ("bind", "scheme"), [("127.0.0.1", ""), ("0.0.0.0", ""), ("127.0.0.1", "ray://")]
)
def test_a_ray_address_where_no_ray_cluster_answers_exits_2_naming_it(
    bind: str, scheme: str, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch
) -> None:
    monkeypatch.setattr(backends, "_HANDSHAKE_TIMEOUT_S", 3.0)  # seconds of waiting, not 20
    with socket.socket() as listener:  # accepts connections, never speaks
        listener.bind((bind, 0))
        listener.listen()
        address = f"{scheme}127.0.0.1:{listener.getsockname()[1]}"
        out = tmp_path / "out"
        code = cli.main([*_argv(out), "--backend", "ray", "--ray-address", address])
    assert code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if "error" in line]
    assert lines == [
        f"nlink-train sweep: error: --ray-address '{address}': no Ray cluster answered there "
        "within 3 s (something else listens on that port, or the cluster cannot be reached from "
        "this machine at that address); check the address and port ('ray status' on the head)"
    ], err
    assert not (out / sweep.RUNS_DIR).exists()


def test_the_sweep_chooses_on_validation_csv_not_on_eval_csv(
    tmp_path: Path, no_trial: list[sweep.Trial]
) -> None:
    validation = ("validation", 100, VALIDATION.first_seed)
    for seed, test_ratio, valid_ratio in ((0, 0.5, 0.9), (1, 0.95, 0.7)):
        trial = _trial(tmp_path, seed)
        run_dir = tmp_path / trial.run
        write_finished(run_dir, trial.args)
        EVAL_TABLE.write(run_dir / EVAL_CSV, eval_rows(trial.args, *eval_range(trial.args),
                                                       ratio=test_ratio))  # fmt: skip
        EVAL_TABLE.write(run_dir / VALIDATION_CSV, eval_rows(trial.args, *validation,
                                                             ratio=valid_ratio))  # fmt: skip
    result = sweep.run_sweep(_config((0, 1)), tmp_path, progress=False, bootstrap_reps=10)
    assert result.selection == tmp_path / "selection.md"
    text = result.selection.read_text()
    assert "## joints mode, max step 10 deg" in text
    assert "Chosen: `NLinkChain-v0__ppo__1`" in text, text
    # the reported numbers stay the test split's
    assert [r["median_ratio"] for r in result.rows] == [0.5, 0.95]


def test_a_saved_run_without_a_newer_field_is_compared_as_its_default() -> None:
    # A config.json written before train_n_links / train_max_step_deg existed trained without
    # a mix: it is the same run, not one of other settings.
    from train.config import Args
    from train.sweep.runs import _differences

    args = Args(n_links=4)
    saved = args.to_json()
    for name in ("train_n_links", "train_max_step_deg"):
        saved.pop(name)
    assert _differences(saved, args) == []
    assert [d[0] for d in _differences(saved, Args(n_links=5))] == ["n_links"]
