"""``train.evaluate``: CCD and iCCD solved by ``solve_batch`` give the env episodes' rows."""

from __future__ import annotations

import contextlib
import csv
import json
import math
import shutil
import typing
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from baselines import policies
from baselines.evaluation.episodes import (
    EPISODE_COLUMNS,
    EPISODES,
    run_episodes,
    summarize_by_policy,
    write_episodes,
)
from baselines.evaluation.paired import paired_from_rows
from chain_env.splits import SPLIT_NAMES, TEST, VALIDATION
from train import evaluate
from train.config import Args, SplitName
from train.config_cli import parse_args
from train.eval_table import EVAL_TABLE, VALIDATION_CSV, eval_range
from train.evaluate import SOLVERS, evaluate_policies, evaluate_run, solver_episodes

FACTORIES = {"ccd": policies.CCDPolicy, "iccd": policies.ICCDPolicy}
# Settings an env path and the batched solve must agree on, bit for bit.
SAME = tuple(c for c in EPISODE_COLUMNS if c not in ("episode_return", "time_s", "final_error"))

# (n, max step, start, cap): reached and capped episodes, both starts, the default cap.
CASES = [
    (1, 10.0, "straight", None),
    (3, 10.0, "straight", 60),
    (4, 30.0, "random", None),
    (5, 10.0, "random", 40),
    (7, 5.0, "random", 400),
    (12, 10.0, "straight", 30),
]


def _env_rows(name: str, method: str, kwargs: dict[str, Any], episodes: int, seed: int, cap):
    cyclic = dict(kwargs, action_mode="cyclic", schedule=method)
    return run_episodes(FACTORIES[method], cyclic, episodes, seed, cap, name=name)


def _assert_agree(batched: list[dict[str, Any]], stepped: list[dict[str, Any]]) -> None:
    assert len(batched) == len(stepped)
    for got, want in zip(batched, stepped, strict=True):
        assert list(got) == list(EPISODE_COLUMNS)
        assert {c: got[c] for c in SAME if c != "joint_updates"} == {
            c: want[c] for c in SAME if c != "joint_updates"
        }
        # The env's end point is tracked by rotations, solve's error is forward kinematics of
        # the final angles: the same error but for the last bits.
        assert got["final_error"] == pytest.approx(want["final_error"], rel=1e-9, abs=1e-12)
        # The cycles whose joint moved. CCD: the env's count. iCCD moves joint n - 1 twice in a
        # row once a round of n passes (n (n + 1) / 2 cycles), a move that is 0 but for
        # rounding: whether it is exactly 0 follows each trajectory's last bits.
        n = got["n_links"]
        if got["schedule"] == "ccd":
            assert got["joint_updates"] == want["joint_updates"]
        else:
            repeats = got["cycles"] // (n * (n + 1) // 2) + 1
            assert abs(got["joint_updates"] - want["joint_updates"]) <= repeats
        assert got["joint_updates"] <= got["cycles"]
        assert math.isnan(got["episode_return"]) and got["time_s"] >= 0.0


@pytest.mark.parametrize(("name", "method"), SOLVERS)
@pytest.mark.parametrize(("n", "step", "start", "cap"), CASES)
def test_solver_episodes_are_the_env_episodes(name, method, n, step, start, cap) -> None:
    kwargs = {"n_links": n, "max_step_deg": step, "start": start}
    batched = solver_episodes(name, method, kwargs, 6, 100, cap)
    stepped = _env_rows(name, method, kwargs, 6, 100, cap)
    _assert_agree(batched, stepped)
    if cap is not None:
        assert any(not row["success"] and row["cycles"] == cap for row in batched)


class _Still:
    """A row-wise joints-mode policy that never moves (every episode runs to the cap)."""

    def __init__(self, n: int) -> None:
        self.n = n

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return np.zeros((np.asarray(observation).shape[0], self.n)), state


def _refuse(self: Any) -> Any:
    raise AssertionError("a CCD or iCCD episode stepped the env")


def test_evaluate_policies_solves_ccd_and_iccd_without_env_episodes(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    args = Args(n_links=4, max_step_deg=20.0, eval_episodes=5)
    expected = {
        name: _env_rows(name, method, {"n_links": 4, "max_step_deg": 20.0, "start": "random"},
                        5, 7, 50)
        for name, method in SOLVERS
    }  # fmt: skip
    monkeypatch.setattr(policies._CyclicPolicy, "_action", _refuse)
    rows = evaluate_policies(_Still(4), args, 5, 7, 50, start="random")
    assert [r["policy"] for r in rows] == ["PPO"] * 5 + ["CCD"] * 5 + ["iCCD"] * 5
    for name, _ in SOLVERS:
        _assert_agree([r for r in rows if r["policy"] == name], expected[name])
    # The summaries (eval.csv's rows) are the env path's: no return in them; the error's
    # median but for its last bits, iCCD's joint updates as their rows'.
    summaries = summarize_by_policy(rows)[1:]
    env_summaries = summarize_by_policy([*expected["CCD"], *expected["iCCD"]])
    for got, want in zip(summaries, env_summaries, strict=True):
        loose = ("final_error_median", "joint_updates_median")
        assert {k: v for k, v in got.items() if k not in loose} == {
            k: v for k, v in want.items() if k not in loose
        }
        assert got["final_error_median"] == pytest.approx(want["final_error_median"], rel=1e-9)
        if got["policy"] == "CCD":
            assert got["joint_updates_median"] == want["joint_updates_median"]
    # The dropped return is a value the episodes table takes back.
    write_episodes(tmp_path / "episodes.csv", rows)
    read, dropped = EPISODES.read(tmp_path / "episodes.csv")
    assert dropped == 0 and len(read) == 15
    assert all(math.isnan(r.episode_return) for r in read if r.policy != "PPO")
    assert all(math.isfinite(r.episode_return) for r in read if r.policy == "PPO")


def test_solver_episodes_in_batches_are_one_batch(monkeypatch: pytest.MonkeyPatch) -> None:
    kwargs = {"n_links": 3, "max_step_deg": 10.0, "start": "random"}
    whole = solver_episodes("iCCD", "iccd", kwargs, 5, 3, 80)
    monkeypatch.setattr(evaluate, "SOLVER_BATCH", 2)
    parts = solver_episodes("iCCD", "iccd", kwargs, 5, 3, 80)
    assert [r["episode"] for r in parts] == list(range(5))
    drop = ("time_s", "episode_return")
    assert [{k: v for k, v in r.items() if k not in drop} for r in parts] == [
        {k: v for k, v in r.items() if k not in drop} for r in whole
    ]


def test_solver_episodes_refuse_bad_values() -> None:
    kwargs = {"n_links": 3, "max_step_deg": 10.0}
    with pytest.raises(ValueError, match="'jt'"):
        solver_episodes("JT", "jt", kwargs, 2, 0, 10)
    with pytest.raises(ValueError, match="episodes"):
        solver_episodes("CCD", "ccd", kwargs, 0, 0, 10)
    with pytest.raises(ValueError, match="seed"):
        solver_episodes("CCD", "ccd", kwargs, 1, -1, 10)
    with pytest.raises(ValueError, match="max_cycles"):
        solver_episodes("CCD", "ccd", kwargs, 1, 0, 0)
    with pytest.raises(ValueError, match="max_cycles"):
        solver_episodes("CCD", "ccd", dict(kwargs, max_cycles=5), 1, 0, None)


# --- the splits: a shared cyclic run of the shipped weights (no training, nothing unpickled) ----

SHIPPED = Path(__file__).resolve().parents[2] / "baselines" / "data" / "learned"


def _shipped_args() -> dict[str, Any]:
    """The shipped policy's run settings, as its provenance records them (pre-split keys)."""
    saved = json.loads((SHIPPED / "cyclic_shared.json").read_text(encoding="utf-8"))
    return dict(saved["provenance"]["args"])


def _fake_run(tmp_path: Path, **args: Any) -> Path:
    """A trained shared cyclic run directory holding the shipped weights as its export."""
    run = tmp_path / "run"
    shutil.copytree(SHIPPED, run / "learned")
    config = {"status": "trained", "timesteps": 1, "args": args}
    (run / "config.json").write_text(json.dumps(config), encoding="utf-8")
    return run


def _small(**extra: Any) -> dict[str, Any]:
    args = dict(_shipped_args(), n_links=3, eval_n_links=[], eval_max_cycles=300)
    for key in ("eval_episodes", "eval_seed"):
        args.pop(key)
    return {**args, **extra}


def _csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def test_a_run_evaluates_on_the_test_split_by_default_and_says_so(tmp_path: Path) -> None:
    run = _fake_run(tmp_path, **_small(eval_episodes=4))
    table = evaluate_run(run, validation_episodes=3)
    assert {(r["split"], r["first_seed"], r["episodes"]) for r in table} == {
        ("test", TEST.first_seed, 4)
    }
    eval_rows = EVAL_TABLE.read(run / "eval.csv")[0]
    assert {(r.split, r.first_seed) for r in eval_rows} == {("test", TEST.first_seed)}
    episodes = _csv(run / "episodes.csv")
    assert {e["split"] for e in episodes} == {"test"}
    assert sorted({int(e["seed"]) for e in episodes}) == TEST.seeds(4)
    text = (run / "eval.md").read_text(encoding="utf-8")
    assert f"Split: test, first seed {TEST.first_seed}." in text
    assert "median cycle ratio to CCD [95 % CI]" in text
    # CCD's own row is ratio 1 / share 0; PPO's is the one implementation's on its episodes.
    ccd = next(r for r in eval_rows if r.policy == "CCD")
    assert (ccd.median_ratio, ccd.share_won, ccd.share_tied) == (1.0, 0.0, 1.0)
    ppo = next(r for r in eval_rows if r.policy == "PPO")
    want = paired_from_rows([{**e, "success": e["success"] == "True"} for e in episodes])
    assert ppo.median_ratio == want["PPO"]["median_ratio"]
    assert ppo.share_won_ci_high == want["PPO"]["share_won_ci_high"]
    # validation.csv: the same columns on the validation split's first episodes.
    validation = EVAL_TABLE.read(run / VALIDATION_CSV)[0]
    assert {(r.split, r.first_seed, r.episodes) for r in validation} == {
        ("validation", VALIDATION.first_seed, 3)
    }
    assert [r.policy for r in validation] == ["PPO", "CCD", "iCCD"]


def test_the_default_count_is_the_splits(tmp_path: Path) -> None:
    assert Args().eval_episodes == TEST.default_episodes
    assert Args(eval_split="validation").eval_episodes == VALIDATION.default_episodes
    assert Args(eval_episodes=0).eval_episodes == 0  # 0 still skips the evaluation
    assert eval_range(Args()) == (TEST.name, TEST.default_episodes, TEST.first_seed)
    assert eval_range(Args(eval_seed=9, eval_episodes=2)) == ("custom", 2, 9)


def test_an_old_run_with_its_eval_seed_loads_and_re_evaluates(tmp_path: Path) -> None:
    # A run from before the splits: eval_seed 12345 and no eval_split in its config.json.
    old = dict(_shipped_args(), n_links=3, eval_n_links=[], eval_max_cycles=200)
    old.update(eval_episodes=3, eval_seed=VALIDATION.first_seed)
    old.pop("eval_split", None)
    run = _fake_run(tmp_path, **old)
    table = evaluate_run(run)
    # Its seeds are kept, and labelled by the split that holds them.
    assert {(r["split"], r["first_seed"]) for r in table} == {("validation", old["eval_seed"])}
    assert (run / VALIDATION_CSV).is_file()
    # Asked for the test split, it drops its own seed and count for the split's.
    again = evaluate_run(run, 5, split="test")
    assert {(r["split"], r["first_seed"], r["episodes"]) for r in again} == {
        ("test", TEST.first_seed, 5)
    }


def test_the_validation_evaluation_is_not_run_twice_or_kept_stale(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    run = _fake_run(tmp_path, **_small(eval_split="validation", eval_episodes=3))
    calls = []
    real = evaluate.evaluate_policies
    monkeypatch.setattr(
        evaluate, "evaluate_policies", lambda *a, **k: calls.append(a[2:4]) or real(*a, **k)
    )
    evaluate_run(run, validation_episodes=3)
    assert calls == [(3, VALIDATION.first_seed)]
    assert (run / VALIDATION_CSV).read_bytes() == (run / "eval.csv").read_bytes()
    # A run that evaluates no validation episodes keeps no validation.csv of an earlier one.
    evaluate_run(run, validation_episodes=0)
    assert not (run / VALIDATION_CSV).exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--split", "train"], "invalid choice"),
        (["--episodes", "0"], "episodes must be an integer in [1, 100000]"),
        (["--seed", "-2"], "seed must be an integer >= 0"),
        (["--split", "test", "--episodes", "100001"], "episodes must be an integer"),
    ],
)
def test_nlink_train_evaluate_refuses_bad_episodes_before_any_work(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
    argv: list[str], message: str,
) -> None:  # fmt: skip
    run = _fake_run(tmp_path, **_small(eval_episodes=2))
    monkeypatch.setattr(evaluate, "evaluate_run", _refuse)
    with contextlib.suppress(SystemExit):
        assert evaluate.main([*argv, str(run)]) == 2
    assert message in capsys.readouterr().err
    assert not (run / "eval.csv").exists()


def test_the_split_flag_names_the_splits() -> None:
    assert typing.get_args(SplitName) == SPLIT_NAMES
    args = parse_args(["--split", "validation", "--episodes", "none"])
    assert eval_range(args) == ("validation", VALIDATION.default_episodes, VALIDATION.first_seed)


def test_a_learned_policy_is_evaluated_by_its_solver_as_the_lockstep_runner_would() -> None:
    # A shared cyclic run's exported actor goes through solve_batch("learned"), not the env.
    from baselines.evaluation.episodes import run_episodes_lockstep
    from baselines.learned import load_learned

    policy = load_learned(10.0)
    args = Args(n_links=12, max_step_deg=10.0, action_mode="cyclic", features="shared")
    rows = evaluate_policies(policy, args, 6, TEST.first_seed, 3000, start="random")
    solved = [r for r in rows if r["policy"] == "PPO"]
    kwargs = {"n_links": 12, "max_step_deg": 10.0, "start": "random", "action_mode": "cyclic"}
    stepped = run_episodes_lockstep(policy, kwargs, 6, TEST.first_seed, 3000, name="PPO")
    drop = ("time_s", "episode_return", "final_error")
    assert [{k: v for k, v in r.items() if k not in drop} for r in solved] == [
        {k: v for k, v in r.items() if k not in drop} for r in stepped
    ]
    assert all(math.isnan(r["episode_return"]) for r in solved)
    assert {r["success"] for r in solved} == {True} or any(r["cycles"] == 3000 for r in solved)
