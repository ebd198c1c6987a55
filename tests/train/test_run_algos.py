"""``nlink-train run --algo``: every algorithm trains, saves, draws its curve and is evaluated.

Tiny budgets (a few hundred steps): what is asserted is what the run produced (its model
loads by its algorithm and acts, its curve's rows, its evaluation's rows beside CCD and iCCD on
the same episodes), never that it learned.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from baselines.evaluation.cli import main as nlink_eval
from chain_env.splits import TEST, VALIDATION
from train import cli
from train.algos import ALGO_DEFAULTS
from train.config import Args
from train.curve import CURVE_COLUMNS, read_curve
from train.policy import load_policy
from train.run import run_dir_for

pytestmark = pytest.mark.training

PPO_TINY = ["--num-envs", "2", "--n-steps", "64", "--batch-size", "32"]
# (algo, env id, extra flags): each algorithm once, TD3 on a goal id with HER (SAC's goal run
# is the nlink-eval test's).
CASES = [
    ("ppo", "NLinkChain-n10-cyclic-v0", PPO_TINY),
    ("a2c", "NLinkChain-n10-joints-v0", ["--num-envs", "2"]),
    ("sac", "NLinkChain-n10-joints-v0", ["--learning-starts", "50", "--batch-size", "32"]),
    ("td3", "NLinkChainGoal-n10-joints-v0", ["--learning-starts", "60", "--batch-size", "32"]),
]  # fmt: skip
SAC_GOAL = ["--learning-starts", "60", "--batch-size", "32"]


def _run(tmp_path: Path, algo: str, env_id: str, extra: list[str]) -> Path:
    argv = ["run", "--algo", algo, "--env-id", env_id, "--total-timesteps", "128"]
    argv += ["--net-arch", "16", "16", "--curve-every", "64", "--curve-episodes", "3"]
    argv += ["--episodes", "4", "--eval-cycles-per-link", "3", "--no-progress"]
    argv += ["--out", str(tmp_path), *extra]
    assert cli.main(argv) == 0
    return tmp_path / f"{env_id}__{algo}__0"


@pytest.mark.parametrize(("algo", "env_id", "extra"), CASES)
def test_every_algorithm_trains_draws_its_curve_and_is_evaluated(
    tmp_path: Path, algo: str, env_id: str, extra: list[str]
) -> None:
    run_dir = _run(tmp_path, algo, env_id, extra)
    config = json.loads((run_dir / "config.json").read_text())
    assert config["algo"] == algo and config["status"] == "trained"
    assert config["args"]["env_id"] == env_id and config["timesteps"] >= 128
    # The curve: a point at every 64 steps and the end, on the validation split's episodes.
    curve = read_curve(run_dir)
    assert [row.timesteps for row in curve][:2] == [64, 128]
    assert all(
        row.split == VALIDATION.name and row.first_seed == VALIDATION.first_seed for row in curve
    )
    assert all(
        row.episodes == 3 and row.max_cycles == Args(env_id=env_id, algo=algo).train_max_cycles
        for row in curve
    )
    assert all(0.0 <= row.success_rate <= 1.0 for row in curve)
    with (run_dir / "curve.csv").open() as handle:
        assert tuple(next(csv.reader(handle))) == CURVE_COLUMNS
    # The evaluation: the algorithm's rows beside CCD's and iCCD's, same episodes, cap 3 n.
    with (run_dir / "eval.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert [row["policy"] for row in rows] == [algo.upper(), "CCD", "iCCD"]
    assert {row["max_cycles"] for row in rows} == {"30"}
    assert {row["split"] for row in rows} == {TEST.name}
    with (run_dir / "episodes.csv").open() as handle:
        episodes = list(csv.DictReader(handle))
    by_policy = {
        p: [e["target_x"] for e in episodes if e["policy"] == p] for p in ("CCD", algo.upper())
    }
    assert by_policy["CCD"] == by_policy[algo.upper()] and len(by_policy["CCD"]) == 4
    # The saved model loads by its algorithm and acts on the single env's flat observation.
    policy = load_policy(run_dir)
    assert type(policy.model).__name__ == algo.upper()
    obs = __import__("numpy").zeros((2, *policy.observation_space.shape), dtype="float32")
    actions, _ = policy.predict(obs)
    assert actions.shape == (2, *policy.action_space.shape)


def test_nlink_eval_policies_evaluates_a_sac_run_of_a_goal_id(tmp_path: Path) -> None:
    run_dir = _run(tmp_path / "runs", "sac", "NLinkChainGoal-n10-joints-v0", SAC_GOAL)
    assert json.loads((run_dir / "config.json").read_text())["args"]["n_sampled_goal"] == 4
    out = tmp_path / "eval"
    argv = ["policies", "--ppo", str(run_dir), "--episodes", "3", "--max-cycles", "20"]
    assert nlink_eval([*argv, "--out", str(out), "--no-progress"]) == 0
    with (out / "policies.csv").open() as handle:
        names = {row["policy"] for row in csv.DictReader(handle)}
    assert "SAC" in names and "CCDPolicy" in names


def test_nlink_train_ppo_is_run_with_algo_ppo_and_has_no_algo_flag(tmp_path: Path) -> None:
    with pytest.raises(SystemExit) as caught:
        cli.main(["ppo", "--algo", "sac", "--out", str(tmp_path)])
    assert caught.value.code == 2
    args = Args(env_id="NLinkChain-n20-joints-v0")
    assert run_dir_for(args).name == "NLinkChain-n20-joints-v0__ppo__0"


def test_fields_resolve_to_the_ids_settings_and_the_algorithms_defaults() -> None:
    sac = Args(algo="sac", env_id="NLinkChain-n50-cyclic-v0")
    assert (sac.n_links, sac.action_mode, sac.start, sac.train_max_cycles) == (
        50,
        "cyclic",
        "straight",
        5000,
    )
    assert sac.ent_coef is None and sac.n_steps is None and sac.num_envs == 1
    assert {k: getattr(sac, k) for k in ALGO_DEFAULTS["sac"]} == dict(ALGO_DEFAULTS["sac"])
    goal = Args(algo="td3", env_id="NLinkChainGoal-n20-joints-v0")
    assert (goal.train_max_cycles, goal.features, goal.reward_type, goal.vec_backend) == (
        50,
        "raw",
        "sparse",
        "dummy",
    )
    ppo = Args()  # NLinkChain-v0 and PPO: the settings of before (n 5, random start, gamma 0.8)
    assert (ppo.n_links, ppo.start, ppo.gamma, ppo.batch_size, ppo.net_arch) == (
        5,
        "random",
        0.8,
        1024,
        (128, 128),
    )
    assert Args(eval_cycles_per_link=100, n_links=7).eval_cap(7) == 700


@pytest.mark.parametrize(
    ("kwargs", "field", "words"),
    [
        ({"algo": "sac", "n_epochs": 3}, "n_epochs", "not a setting of sac"),
        ({"algo": "ppo", "buffer_size": 10}, "buffer_size", "it is of sac, td3"),
        ({"env_id": "NLinkChain-n10-joints-v0", "n_links": 20}, "n_links", "fixes n_links=10"),
        (
            {"env_id": "NLinkChain-n10-joints-v0", "start": "random"},
            "start",
            "fixes start='straight'",
        ),
        (
            {"env_id": "NLinkChain-n10-cyclic-v0", "train_cycles_per_link": 5},
            "train_cycles_per_link",
            "horizon is 1000",
        ),
        (
            {"env_id": "NLinkChainGoal-n10-joints-v0", "features": "kinematic"},
            "features",
            "dict observations",
        ),
        ({"algo": "a2c", "features": "shared"}, "features", "PPO's"),
        ({"algo": "td3", "normalize": True, "features": "raw"}, "normalize", "on-policy option"),
        ({"algo": "dqn"}, "algo", "must be one of"),
        ({"eval_cycles_per_link": 5, "eval_max_cycles": 9}, "eval_cycles_per_link", "give one"),
    ],
)
def test_what_an_algorithm_or_an_id_cannot_train_is_refused_naming_it(
    kwargs: dict[str, object], field: str, words: str
) -> None:
    with pytest.raises(ValueError, match=words) as caught:
        Args(**kwargs)  # type: ignore[arg-type]
    assert caught.value.field == field  # type: ignore[attr-defined]
