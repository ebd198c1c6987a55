"""``baselines.evaluation.episodes``: seeded episodes (one at a time and lockstep), rows and
summaries."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from baselines import policies
from baselines.evaluation.episodes import (
    EPISODE_COLUMNS,
    SUMMARY_COLUMNS,
    median,
    percentile,
    run_episodes,
    run_episodes_lockstep,
    summarize,
    summarize_by_policy,
)
from baselines.policies import ICCDPolicy
from baselines.solve import solve

# --- running episodes --------------------------------------------------------------------------


@pytest.mark.parametrize("action_mode", ["cyclic", "joints"])
@pytest.mark.parametrize(("policy", "method"), [("CCDPolicy", "ccd"), ("ICCDPolicy", "iccd")])
def test_run_episodes_replays_the_solver_on_seeded_episodes(action_mode, policy, method):
    kwargs = {"n_links": 6, "max_step_deg": 30.0, "action_mode": action_mode}
    if action_mode == "cyclic":
        kwargs["schedule"] = method
    rows = run_episodes(getattr(policies, policy), kwargs, 4, 11, None)
    assert [r["episode"] for r in rows] == [0, 1, 2, 3]
    assert [r["seed"] for r in rows] == [11, 12, 13, 14]
    assert len({(r["target_x"], r["target_y"]) for r in rows}) == 4  # random targets
    for row in rows:
        assert list(row) == list(EPISODE_COLUMNS)
        assert row["policy"] == policy and row["max_cycles"] == 60_000
        again = solve(method, 6, (row["target_x"], row["target_y"]), 30.0)
        assert (row["success"], row["cycles"]) == (again.reached, again.cycles)
        assert row["success"] == (row["final_error"] < 0.01)
    # The same seeds give the same episodes to every policy.
    other = run_episodes(policies.CCDPolicy, dict(kwargs, schedule="ccd")
                         if action_mode == "cyclic" else kwargs, 4, 11, None)  # fmt: skip
    assert [(r["target_x"], r["target_y"]) for r in other] == [
        (r["target_x"], r["target_y"]) for r in rows
    ]


def test_run_episodes_stops_at_the_cap_and_validates():
    kwargs = {"n_links": 30, "max_step_deg": 1.0, "action_mode": "cyclic", "schedule": "iccd"}
    rows = run_episodes(ICCDPolicy, kwargs, 2, 0, 7)
    assert [(r["success"], r["cycles"], r["max_cycles"]) for r in rows] == [(False, 7, 7)] * 2
    assert run_episodes(ICCDPolicy, kwargs, np.int64(1), np.int64(0), 7)[0]["seed"] == 0
    with pytest.raises(ValueError, match="episodes"):
        run_episodes(ICCDPolicy, kwargs, 0, 0, 7)
    with pytest.raises(ValueError, match="episodes"):
        run_episodes(ICCDPolicy, kwargs, True, 0, 7)
    with pytest.raises(ValueError, match="seed"):
        run_episodes(ICCDPolicy, kwargs, 1, -1, 7)
    with pytest.raises(ValueError, match="max_cycles"):
        run_episodes(ICCDPolicy, dict(kwargs, max_cycles=5), 1, 0, 7)
    with pytest.raises(ValueError, match="predict"):
        run_episodes(42, kwargs, 1, 0, 7)


class _RowwiseCCD:
    """CCD from the cyclic observation alone (cos, sin of the CCD angle): row-wise, batchable."""

    def __init__(self, max_step: float) -> None:
        self.max_step = max_step

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:  # fmt: skip
        obs = np.asarray(observation, dtype=np.float64)
        delta = np.arctan2(obs[..., -1], obs[..., -2])
        return np.clip(delta / self.max_step, -1.0, 1.0)[..., None], None


def test_lockstep_episodes_equal_the_sequential_loop_for_a_rowwise_policy() -> None:
    kwargs = {"n_links": 4, "max_step_deg": 10.0, "action_mode": "cyclic", "start": "random"}
    policy = _RowwiseCCD(math.radians(10.0))
    batched = run_episodes_lockstep(policy, kwargs, 6, 11, 300, name="rowwise")
    sequential = run_episodes(policy, kwargs, 6, 11, 300, name="rowwise")
    assert any(r["success"] for r in batched)
    assert len({r["cycles"] for r in batched}) > 1  # episodes end at different steps
    for a, b in zip(batched, sequential, strict=True):
        assert list(a) == list(EPISODE_COLUMNS)
        a.pop("time_s")
        b.pop("time_s")
        assert a == b
    with pytest.raises(ValueError, match="max_cycles"):
        run_episodes_lockstep(policy, dict(kwargs, max_cycles=3), 2, 0, 10)
    with pytest.raises(ValueError, match="episodes"):
        run_episodes_lockstep(policy, kwargs, 0, 0, 10)


def test_lockstep_stops_at_the_cap_like_the_sequential_loop() -> None:
    # The bare env is stepped: it truncates itself at the cap, with the wrapped env's rows.
    kwargs = {"n_links": 30, "max_step_deg": 1.0, "action_mode": "cyclic", "schedule": "iccd"}
    policy = _RowwiseCCD(math.radians(1.0))
    rows = run_episodes_lockstep(policy, kwargs, 3, 0, 7, name="rowwise")
    assert [(r["success"], r["cycles"], r["max_cycles"]) for r in rows] == [(False, 7, 7)] * 3
    for a, b in zip(rows, run_episodes(policy, kwargs, 3, 0, 7, name="rowwise"), strict=True):
        assert {k: v for k, v in a.items() if k != "time_s"} == {
            k: v for k, v in b.items() if k != "time_s"
        }
        assert a["time_s"] > 0.0


def test_lockstep_calls_the_observer_as_the_sequential_loop_does() -> None:
    kwargs = {"n_links": 4, "max_step_deg": 10.0, "action_mode": "cyclic", "start": "random"}
    policy = _RowwiseCCD(math.radians(10.0))
    calls: dict[str, list[tuple[int, int, int, bool]]] = {"lockstep": [], "sequential": []}

    def observer(key: str) -> Any:
        def observe(episode: int, step: int, env: Any, info: Any, done: bool) -> None:
            assert env.unwrapped.n_links == 4 and info["cycles"] == step
            calls[key].append((episode, step, int(info["cycles"]), done))

        return observe

    rows = run_episodes_lockstep(policy, kwargs, 5, 11, 60, observer=observer("lockstep"))
    run_episodes(policy, kwargs, 5, 11, 60, observer=observer("sequential"))
    assert len({r["cycles"] for r in rows}) > 1  # the episodes end at different steps
    # The same calls, interleaved by step instead of episode after episode.
    assert sorted(calls["lockstep"]) == sorted(calls["sequential"])
    steps = [step for _, step, _, _ in calls["lockstep"]]
    assert steps == sorted(steps)
    # One done per episode, at its last step.
    done = [(e, step) for e, step, _, d in calls["lockstep"] if d]
    assert sorted(done) == [(r["episode"], r["cycles"]) for r in rows]


# --- summaries ---------------------------------------------------------------------------------


def _rows(policy: str, table: list[tuple[bool, int, int, float]]) -> list[dict[str, Any]]:
    return [
        {"policy": policy, "action_mode": "cyclic", "schedule": "iccd", "success": ok,
         "cycles": c, "joint_updates": u, "final_error": e, "max_cycles": 100}
        for ok, c, u, e in table
    ]  # fmt: skip


def test_summary_of_a_known_table() -> None:
    # Three successes at 10, 20 and 40 cycles, one failure at the cap.
    rows = _rows(
        "p",
        [
            (True, 10, 10, 0.005),
            (True, 40, 40, 0.008),
            (False, 100, 100, 0.5),
            (True, 20, 20, 0.009),
        ],
    )
    row = summarize(rows)
    assert list(row) == list(SUMMARY_COLUMNS)
    assert row == {
        "policy": "p",
        "action_mode": "cyclic",
        "schedule": "iccd",
        "episodes": 4,
        "successes": 3,
        "success_rate": 0.75,
        "cycles_median": 20.0,  # over the successes 10, 20, 40 only
        "cycles_p90": 36.0,  # 20 + 0.8 * (40 - 20): linear interpolation at rank 1.8
        "joint_updates_median": 30.0,  # over all four: (20 + 40) / 2
        "final_error_median": pytest.approx(0.0085),  # (0.008 + 0.009) / 2
        "max_cycles": 100,
    }


def test_summarize_follows_nlink_eval() -> None:
    rows = [
        {"policy": "p", "action_mode": "joints", "schedule": "ccd", "success": ok,
         "cycles": c, "joint_updates": 3 * c, "final_error": e, "max_cycles": 100}
        for ok, c, e in [(True, 10, 0.005), (True, 30, 0.009), (False, 100, 0.5)]
    ]  # fmt: skip
    row = summarize(rows)
    assert row["successes"] == 2
    assert row["success_rate"] == pytest.approx(2 / 3)
    assert row["cycles_median"] == 20.0  # over the successes only
    assert row["joint_updates_median"] == 90.0  # over all episodes
    assert row["final_error_median"] == 0.009
    with pytest.raises(ValueError, match="one policy"):
        summarize([*rows, dict(rows[0], policy="q")])
    with pytest.raises(ValueError, match="at least one"):
        summarize([])


def test_summary_without_a_success_has_nan_cycles() -> None:
    row = summarize(_rows("p", [(False, 100, 300, 0.2), (False, 100, 300, 0.4)]))
    assert (row["successes"], row["success_rate"]) == (0, 0.0)
    assert math.isnan(row["cycles_median"]) and math.isnan(row["cycles_p90"])
    assert row["joint_updates_median"] == 300.0
    assert row["final_error_median"] == pytest.approx(0.3)


def test_summaries_by_policy_keep_the_order_of_appearance() -> None:
    rows = [
        *_rows("b", [(True, 5, 5, 0.001)]),
        *_rows("a", [(True, 7, 7, 0.002), (False, 100, 100, 0.3)]),
        *_rows("b", [(True, 9, 9, 0.003)]),
    ]
    table = summarize_by_policy(rows)
    assert [(r["policy"], r["episodes"], r["successes"]) for r in table] == [
        ("b", 2, 2),
        ("a", 2, 1),
    ]
    assert table[0]["cycles_median"] == 7.0
    assert summarize_by_policy([]) == []


def test_median_and_percentile_of_nothing_are_nan() -> None:
    assert math.isnan(median([])) and math.isnan(percentile([], 90))
    assert median([3, 1, 2]) == 2.0
    assert percentile([0.0, 10.0], 90) == 9.0


def test_a_start_on_the_target_takes_zero_cycles_as_in_solve() -> None:
    # The straight chain's end is (L, 0): a target there is reached before any cycle.
    from baselines import CCDPolicy, solve
    from baselines.evaluation.episodes import run_episodes, run_episodes_lockstep

    kwargs = {"n_links": 4, "target": (4.0, 0.0), "action_mode": "cyclic"}
    rows = run_episodes(CCDPolicy, kwargs, episodes=2, seed=0, max_cycles=None)
    assert [(r["success"], r["cycles"]) for r in rows] == [(True, 0), (True, 0)]
    assert solve("ccd", 4, (4.0, 0.0), 10.0).cycles == 0

    class Zero:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.zeros((len(obs), 1), dtype=np.float32), state

    lockstep = run_episodes_lockstep(Zero(), kwargs, episodes=2, seed=0, max_cycles=None)
    assert [(r["success"], r["cycles"]) for r in lockstep] == [(True, 0), (True, 0)]


# --- the one episode loop ----------------------------------------------------------------------


class _Countdown:
    """A fake group: episode ``k`` ends after ``lengths[k]`` steps (0: at its reset)."""

    def __init__(self, lengths: list[int], log: list[str], name: str) -> None:
        self.lengths, self.log, self.name = lengths, log, name
        self.size = len(lengths)
        self.steps = np.zeros(self.size, dtype=int)
        self.batches: list[list[int]] = []

    def start(self) -> list[dict[str, Any]]:
        self.log.append(f"{self.name} reset")
        return [{"is_success": n == 0, "cycles": 0} for n in self.lengths]

    def advance(self, live: Any) -> tuple[list[float], Any, list[dict[str, Any]]]:
        self.batches.append([int(k) for k in live])
        self.steps[live] += 1
        ended = self.steps[live] >= np.asarray(self.lengths)[live]
        infos = [
            {"is_success": bool(e), "cycles": int(self.steps[k])}
            for k, e in zip(live, ended, strict=True)
        ]
        return [1.0] * len(live), ended, infos

    def retire(self, keep: Any) -> None:
        self.log.append(f"{self.name} keeps {len(keep)}")


def test_the_episode_loop_steps_groups_in_turn_and_ends_each_episode_once() -> None:
    from baselines.evaluation.episode_loop import Group, run_groups

    log: list[str] = []
    ends: list[tuple[str, int, int, float]] = []

    def on_end(name: str) -> Any:
        def end(k: int, info: Any, total: float, time_s: float) -> None:
            assert time_s >= 0.0
            ends.append((name, k, int(info["cycles"]), total))

        return end

    a, b = _Countdown([2, 0, 1], log, "a"), _Countdown([1, 3], log, "b")
    run_groups([Group(a, on_end("a")), Group(b, on_end("b"))], cap=5)
    # Resets in order (a start on the target ends there), then turn by turn, group by group.
    assert ends == [
        ("a", 1, 0, 0.0),
        ("a", 2, 1, 1.0),
        ("b", 0, 1, 1.0),
        ("a", 0, 2, 2.0),
        ("b", 1, 3, 3.0),
    ]
    assert a.batches == [[0, 2], [0]] and b.batches == [[0, 1], [1], [1]]
    assert log == [
        "a reset",
        "a keeps 2",
        "b reset",
        "a keeps 1",
        "b keeps 1",
        "a keeps 0",
        "b keeps 0",
    ]
    with pytest.raises(RuntimeError, match="episodes of x did not end within the cap 2"):
        run_groups([Group(_Countdown([3], [], "x"), on_end("x"), label="of x")], cap=2)
