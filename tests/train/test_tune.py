"""train.tune: the search spaces, a trial's arguments, the metric, and a tiny search on Ray."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest
import yaml

from train.algos import ALGOS
from train.config import Args
from train.tune import (
    BEST_YML,
    METRIC,
    SEARCH_SPACES,
    TRIALS_CSV,
    TUNE_JSON,
    default_point,
    main,
    scheduler,
    score,
    search_space,
    trial_args,
    tune,
)
from train.zoo import args_from_zoo

ENV = "NLinkChain-n10-joints-v0"


def _extremes(algo: str, end: int) -> dict:
    return {name: values[end] for name, (_, *values) in SEARCH_SPACES[algo].items()}


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("end", [0, -1])
def test_every_corner_of_a_space_is_a_valid_run(algo: str, end: int, tmp_path: Path) -> None:
    env_id = "NLinkChainGoal-n10-joints-v0" if algo in ("sac", "td3") and end else ENV
    base = Args(algo=algo, env_id=env_id, total_timesteps=10_000)
    sampled = _extremes(algo, end)
    args = trial_args(base, sampled, tmp_path)
    width = sampled["net_width"]
    assert args.net_arch == (width, width)
    assert (args.out_dir, args.torch_threads, args.overwrite) == (str(tmp_path), 1, True)
    for name, value in sampled.items():
        if name not in ("net_width", "batch_size"):
            assert getattr(args, name) == value, name


def test_trial_args_caps_ppo_batches_and_pairs_off_policy_gradient_steps(tmp_path: Path) -> None:
    ppo = trial_args(Args(env_id=ENV), {"n_steps": 64, "batch_size": 2048}, tmp_path)
    assert (ppo.n_steps, ppo.num_envs, ppo.batch_size) == (64, 16, 1024)
    sac = trial_args(Args(algo="sac", env_id=ENV), {"train_freq": 4}, tmp_path)
    assert (sac.train_freq, sac.gradient_steps) == (4, 4)
    with pytest.raises(ValueError, match="n_epochs"):
        trial_args(Args(algo="sac", env_id=ENV), {"n_epochs": 3}, tmp_path)


@pytest.mark.parametrize("algo", ALGOS)
def test_each_algorithms_defaults_lie_in_its_space(algo: str) -> None:
    base = Args(algo=algo, env_id=ENV)
    point = default_point(base)
    assert point is not None and sorted(point) == sorted(SEARCH_SPACES[algo])
    assert trial_args(base, point, base.out_dir) == Args(
        algo=algo, env_id=ENV, torch_threads=1, overwrite=True
    )
    assert default_point(Args(algo=algo, env_id=ENV, learning_rate=0.5)) is None
    assert default_point(Args(algo=algo, env_id=ENV, net_arch=(128, 64))) is None


def test_asha_stops_only_below_the_budget() -> None:
    from ray.tune.schedulers import ASHAScheduler

    base = Args(env_id=ENV, total_timesteps=1_000_000, curve_every=100_000)
    asha = scheduler(base, 2)
    assert isinstance(asha, ASHAScheduler)
    assert (asha._time_attr, asha._max_t, asha._stop_last_trials) == ("timesteps", 999_999, False)
    assert [milestone for milestone, _ in asha._brackets[0]._rungs] == [600_000, 200_000]
    assert scheduler(base, 10) is None


def test_score_ranks_success_first_then_fewer_median_cycles() -> None:
    assert score(0.5, 10, 100, 20) > score(0.5, 20, 100, 20)
    assert score(0.55, 100, 100, 20) > score(0.5, 0, 100, 20)
    assert score(0.0, 500, 500, 20) == 0.0
    assert score(1.0, 0, 500, 20) == pytest.approx(1.0 + 1 / 40)


def test_search_space_in_tunes_terms() -> None:
    from ray.tune.search.sample import Categorical, Float

    space = search_space("sac")
    assert sorted(space) == sorted(SEARCH_SPACES["sac"])
    assert isinstance(space["learning_rate"], Float)
    assert isinstance(space["train_freq"], Categorical)
    assert space["train_freq"].categories == [1, 4, 8]
    with pytest.raises(ValueError, match="dqn"):
        search_space("dqn")


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--num-samples", "0"], "num_samples"),
        (["--curve-every", "0"], "curve_every"),
        (["--grace-points", "0"], "grace_points"),
    ],
)
def test_refusals_exit_2_with_one_line_before_any_trial(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], match: str
) -> None:
    out = tmp_path / "search"
    status = main(["--out", str(out), "--env-id", ENV, *argv])
    err = capsys.readouterr().err
    assert status == 2
    assert len(err.strip().splitlines()) == 1 and match in err
    assert not (out / TUNE_JSON).exists()


def test_nlink_train_tune_dispatches_here(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from train import cli

    status = cli.main(["tune", "--out", str(tmp_path), "--env-id", ENV, "--num-samples", "0"])
    assert status == 2 and "num_samples" in capsys.readouterr().err


def test_a_missing_optuna_exits_2_naming_the_extra(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "optuna", None)  # import optuna raises ImportError
    assert main(["--out", str(tmp_path / "s"), "--env-id", ENV]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "nlink-chain[zoo]" in err
    assert not (tmp_path / "s").exists()


def test_a_bad_run_flag_exits_2_naming_it(tmp_path: Path) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--out", str(tmp_path), "--algo", "sac", "--env-id", ENV, "--n-epochs", "3"])
    assert exc.value.code == 2


@pytest.fixture
def local_ray():
    import ray

    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.mark.ray
@pytest.mark.training
@pytest.mark.filterwarnings("ignore:total_timesteps 256 is below one rollout")
def test_a_tiny_search_writes_trials_and_the_best_as_a_zoo_entry(
    tmp_path: Path, local_ray: object
) -> None:
    base = Args(
        algo="ppo",
        env_id=ENV,
        total_timesteps=256,
        num_envs=2,
        n_steps=128,
        batch_size=256,
        n_epochs=1,
        curve_every=128,
        curve_episodes=4,
    )
    out = tmp_path / "search"
    rows = tune(base, out, num_samples=2, max_concurrent=2)
    assert len(rows) == 2
    with (out / TRIALS_CSV).open() as handle:
        table = list(csv.DictReader(handle))
    assert [row["trial_id"] for row in table] == sorted(str(row["trial_id"]) for row in rows)
    assert list(table[0])[1 : 1 + len(SEARCH_SPACES["ppo"])] == list(SEARCH_SPACES["ppo"])
    for row in table:
        assert 0.0 <= float(row["success_rate"]) <= 1.0
        assert 0.0 <= float(row["median_cycles"]) <= 500
        assert int(row["timesteps"]) >= 256 and row["status"] == "finished"
        assert float(row[METRIC]) == score(
            float(row["success_rate"]), float(row["median_cycles"]), 500, 4
        )
        run = out / "trials" / row["trial_id"] / f"{ENV}__ppo__0"
        assert (run / "model.zip").is_file() and (run / "curve.csv").is_file()
    entries = yaml.safe_load((out / BEST_YML).read_text())
    assert list(entries) == [ENV]
    best = args_from_zoo(ENV, entries[ENV], "ppo")
    chosen = max(rows, key=lambda row: row[METRIC])
    assert best.total_timesteps == 256 and best.num_envs == 2
    for name, value in chosen["config"].items():
        got = best.net_arch[0] if name == "net_width" else getattr(best, name)
        assert got == value, name
    assert json.loads((out / TUNE_JSON).read_text())["num_samples"] == 2
    defaults = [row for row in table if row["defaults"] == "True"]
    assert len(defaults) == 1  # the command line's values, tried first
    assert {name: float(defaults[0][name]) for name in SEARCH_SPACES["ppo"]} == {
        "learning_rate": 3e-4,
        "gamma": 0.8,
        "n_steps": 128,
        "batch_size": 256,
        "ent_coef": 0.0,
        "net_width": 128,
    }

    # A rerun resumes the finished search (no trial again); other settings are refused.
    again = tune(base, out, num_samples=2, max_concurrent=2)
    assert sorted(r["trial_id"] for r in again) == sorted(r["trial_id"] for r in rows)
    with pytest.raises(ValueError, match="num_samples"):
        tune(base, out, num_samples=3, max_concurrent=2)
