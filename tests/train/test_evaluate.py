"""``train.evaluate``: CCD and iCCD solved by ``solve_batch`` give the env episodes' rows."""

from __future__ import annotations

import math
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
from train import evaluate
from train.config import Args
from train.evaluate import SOLVERS, evaluate_policies, solver_episodes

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
