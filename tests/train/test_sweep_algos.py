"""``nlink-train sweep --algo A ... --env-id ID ...``: the grid, its refusals, a local sweep."""

from __future__ import annotations

import csv
import json
from importlib.util import find_spec
from pathlib import Path

import pytest

from train import cli, sweep
from train.config import Args

pytestmark = pytest.mark.skipif(
    find_spec("rliable") is None,
    reason='rliable is not installed: pip install -e ".[stats]" (make install installs it)',
)

ENV_ID = "NLinkChain-n10-joints-v0"
# Every trial: one 2 x 64-step rollout at a time (PPO: one epoch of 64), a 16 x 16 network,
# two short evaluation and curve episodes; --batch-size and --n-epochs are PPO's only.
TRAINER = [
    "--num-envs", "2",
    "--n-steps", "64",
    "--batch-size", "64",
    "--n-epochs", "1",
    "--net-arch", "16", "16",
    "--eval-max-cycles", "50",
    "--curve-every", "128",
    "--curve-episodes", "2",
]  # fmt: skip


def _argv(out: Path, *grid: str) -> list[str]:
    return ["sweep", *grid, "--total-timesteps", "256", "--episodes", "2", *TRAINER,
            "--no-progress", "--out", str(out)]  # fmt: skip


@pytest.mark.parametrize(
    ("grid", "said"),
    [
        (["--env-id", ENV_ID, "--n-links", "3", "--seed", "0"],
         "argument --n-links: not allowed with argument --env-id"),
        (["--env-id", ENV_ID, "--max-step-deg", "5", "--seed", "0"],
         "argument --max-step-deg: not allowed with argument --env-id"),
        (["--seed", "0"], "required: --n-links, --action-mode (or --env-id"),
        (["--env-id", "NLinkChain-v0", "--seed", "0"], "argument --env-id: env_ids must be one of"),
        (["--env-id", ENV_ID, "--algo", "dqn", "--seed", "0"], "argument --algo: algos must be"),
        (["--env-id", ENV_ID, "--algo", "ppo", "ppo", "--seed", "0"], "algos lists 'ppo' twice"),
        (["--env-id", ENV_ID, "--algo", "ppo", "a2c", "--buffer-size", "100", "--seed", "0"],
         "argument --buffer-size: buffer_size is a setting of none of the algorithms"),
    ],
)  # fmt: skip
def test_bad_grids_exit_2_naming_the_flags(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], grid: list[str], said: str
) -> None:
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        cli.main(_argv(out, *grid))
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert said in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_the_suite_grid_gives_each_algorithm_its_own_settings(tmp_path: Path) -> None:
    config = sweep.SweepConfig(
        env_ids=(ENV_ID, "NLinkChain-n10-cyclic-v0"),
        algos=("ppo", "sac"),
        seeds=(0, 1),
        total_timesteps=10_000,
        trainer={"buffer_size": 1000, "n_steps": 512, "net_arch": (16, 16)},
    )
    trials = config.trials(tmp_path)
    assert [t.run for t in trials[:4]] == [
        f"runs/{ENV_ID}/{ENV_ID}__{algo}__{seed}" for algo in ("ppo", "sac") for seed in (0, 1)
    ]
    assert trials[4].run.startswith("runs/NLinkChain-n10-cyclic-v0/")
    ppo, sac = trials[0].args, trials[2].args
    assert (ppo.algo, ppo.n_steps, ppo.buffer_size, ppo.net_arch) == ("ppo", 512, None, (16, 16))
    assert (sac.algo, sac.n_steps, sac.buffer_size, sac.net_arch) == ("sac", None, 1000, (16, 16))
    assert (sac.n_links, sac.action_mode, sac.gamma) == (10, "joints", Args(algo="sac").gamma)
    assert trials[2].label == f"{ENV_ID} sac seed=0"
    assert json.loads(sweep.settings.overrides(sac)) == {"buffer_size": 1000, "net_arch": [16, 16]}
    with pytest.raises(sweep.SweepError, match=r"n_links \(3,\) cannot be given with env_ids"):
        sweep.SweepConfig(env_ids=(ENV_ID,), n_links=(3,), seeds=(0,), total_timesteps=1)
    with pytest.raises(TypeError, match=r"'bogus' is no train\.config\.Args field"):
        sweep.SweepConfig(env_ids=(ENV_ID,), seeds=(0,), total_timesteps=1, trainer={"bogus": 1})
    with pytest.raises(sweep.SweepError, match="'seed' is the sweep's own"):
        sweep.SweepConfig(env_ids=(ENV_ID,), seeds=(0,), total_timesteps=1, trainer={"seed": 1})


def test_the_n_links_grid_takes_algorithms_and_keeps_ppos_directories(tmp_path: Path) -> None:
    config = sweep.SweepConfig(
        n_links=(3,), action_modes=("joints",), algos=("ppo", "a2c"), seeds=(0,),
        total_timesteps=2048, base=Args(n_steps=64, n_epochs=2),
    )  # fmt: skip
    ppo, a2c = config.trials(tmp_path)
    assert ppo.run == "runs/n3__joints__10deg/NLinkChain-v0__ppo__0"
    assert a2c.run == "runs/n3__joints__10deg/NLinkChain-v0__a2c__0"
    assert (ppo.label, a2c.label) == ("n=3 joints 10deg seed=0", "n=3 joints 10deg a2c seed=0")
    assert (ppo.args.n_epochs, a2c.args.n_epochs, a2c.args.n_steps) == (2, None, 64)
    assert config.max_step_degs == (10.0,)


@pytest.fixture(scope="module")
def suite_sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("suite") / "sweep"
    argv = _argv(out, "--env-id", ENV_ID, "--algo", "ppo", "a2c", "--seed", "0", "--workers", "2")
    assert cli.main(argv) == 0
    return out


def test_a_local_sweep_over_two_algorithms_on_a_suite_id(suite_sweep: Path) -> None:
    with (suite_sweep / sweep.RUNS_CSV).open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["env_id"], r["algo"], r["n_links"], r["seed"]) for r in rows] == [
        (ENV_ID, "ppo", "10", "0"),
        (ENV_ID, "a2c", "10", "0"),
    ]
    for row in rows:
        run_dir = suite_sweep / row["run"]
        assert run_dir == suite_sweep / "runs" / ENV_ID / f"{ENV_ID}__{row['algo']}__0"
        config = json.loads((run_dir / "config.json").read_text())
        assert config["status"] == "trained" and config["args"]["algo"] == row["algo"]
        assert (run_dir / "curve.csv").is_file()
    a2c = json.loads((suite_sweep / rows[1]["run"] / "config.json").read_text())["args"]
    assert a2c["n_steps"] == 64 and a2c["n_epochs"] is None and a2c["batch_size"] is None
    with (suite_sweep / "leaderboard.csv").open(newline="") as handle:
        board = [(r["env_id"], r["policy"], r["runs"]) for r in csv.DictReader(handle)]
    assert board == [(ENV_ID, "PPO", "1"), (ENV_ID, "A2C", "1"), (ENV_ID, "CCD", ""),
                     (ENV_ID, "iCCD", "")]  # fmt: skip
    with (suite_sweep / "curves.csv").open(newline="") as handle:
        curve = list(csv.DictReader(handle))
    assert {r["algo"] for r in curve} == {"ppo", "a2c"} and {r["task"] for r in curve} == {ENV_ID}
    assert (suite_sweep / "figures" / f"curve__{ENV_ID}.png").read_bytes()[:4] == b"\x89PNG"
    assert f"## {ENV_ID}, PPO" in (suite_sweep / "selection.md").read_text()


@pytest.mark.skipif(find_spec("ray") is None, reason="ray is not installed")
def test_recording_the_node_outside_a_ray_worker_starts_no_ray(tmp_path: Path) -> None:
    import ray

    from train.sweep.backends import NODE_KEY, record_node

    (tmp_path / "config.json").write_text(json.dumps({"status": "trained"}))
    record_node(tmp_path, sent=True)
    assert not ray.is_initialized()
    node = json.loads((tmp_path / "config.json").read_text())[NODE_KEY]
    assert node["node_id"] is None and node["files"] == "sent" and node["backend"] == "ray"


def test_the_reference_table_of_two_sweeps_is_the_leaderboard_of_their_runs(
    suite_sweep: Path, tmp_path: Path
) -> None:
    from train import reference

    # The sweep's runs split into one sweep per algorithm, as the two families are.
    with (suite_sweep / sweep.RUNS_CSV).open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    header = list(rows[0])
    parts = []
    for algo in ("ppo", "a2c"):
        part = tmp_path / algo
        (part / "runs" / ENV_ID).mkdir(parents=True)
        with (part / sweep.RUNS_CSV).open("w", newline="") as handle:
            writer = csv.DictWriter(handle, header)
            writer.writeheader()
            writer.writerows(r for r in rows if r["algo"] == algo)
        run = next(r["run"] for r in rows if r["algo"] == algo)
        (part / run).symlink_to(suite_sweep / run)
        parts.append(part)
    out = tmp_path / "reference"
    assert reference.main([*map(str, parts), "--out", str(out)]) == 0
    assert (out / "leaderboard.csv").read_text() == (suite_sweep / "leaderboard.csv").read_text()
    wall = (out / reference.WALL_TIMES_MD).read_text()
    assert f"| {ENV_ID} | PPO | 1 | 256 |" in wall and f"| {ENV_ID} | A2C | 1 | 256 |" in wall
    with (out / "curves.csv").open(newline="") as handle:
        assert {r["algo"] for r in csv.DictReader(handle)} == {"ppo", "a2c"}
    assert (out / "figures" / f"curve__{ENV_ID}.png").is_file()
    with pytest.raises(SystemExit) as caught:
        reference.main([str(tmp_path / "none"), "--out", str(out)])
    assert caught.value.code == 2


@pytest.mark.pool
@pytest.mark.training
def test_a_local_sweep_of_sac_and_td3_with_her_on_a_goal_id(tmp_path: Path) -> None:
    goal = "NLinkChainGoal-n10-joints-v0"
    argv = ["sweep", "--env-id", goal, "--algo", "sac", "td3", "--seed", "0", "--workers", "2"]
    argv += ["--total-timesteps", "160", "--learning-starts", "60", "--batch-size", "16"]
    argv += ["--net-arch", "16", "16", "--episodes", "2", "--eval-max-cycles", "20"]
    argv += [
        "--curve-every",
        "80",
        "--curve-episodes",
        "2",
        "--no-progress",
        "--out",
        str(tmp_path),
    ]
    assert cli.main(argv) == 0
    with (tmp_path / sweep.RUNS_CSV).open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["env_id"], r["algo"]) for r in rows] == [(goal, "sac"), (goal, "td3")]
    for row in rows:
        config = json.loads((tmp_path / row["run"] / "config.json").read_text())
        assert config["status"] == "trained" and config["args"]["learning_starts"] == 60
    with (tmp_path / "leaderboard.csv").open(newline="") as handle:
        board = [(r["policy"], r["runs"]) for r in csv.DictReader(handle)]
    assert board[:4] == [("SAC", "1"), ("TD3", "1"), ("CCD", ""), ("iCCD", "")]
