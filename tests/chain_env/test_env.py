"""``NLinkChainEnv`` semantics: the environment contract, bad input, fast path vs reference."""

from __future__ import annotations

import ast
import dataclasses
import doctest
import inspect
import math
import pickle
import re
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding

import chain_env
from chain_env import kinematics, schedules, task
from chain_env.config import ChainConfig
from chain_env.envs import nlink_chain
from chain_env.envs.nlink_chain import NLinkChainEnv
from chain_env.observation import ObservationLayout


def make(**kwargs: Any) -> NLinkChainEnv:
    env = gym.make("NLinkChain-v0", **kwargs).unwrapped
    assert isinstance(env, NLinkChainEnv)
    return env


def snapshot(env: NLinkChainEnv) -> tuple[Any, ...]:
    """Everything an action could change, for "state untouched" checks."""
    return (
        env.q.tobytes(),
        env.target.tobytes(),
        env.end_point.tobytes(),
        env.error,
        env.cycles,
        env.joint_updates,
        env.next_joint,
        pickle.dumps(env.np_random.bit_generator.state),
        env._state.tobytes(),  # the kernels' state (chain_env._state): floats, counters, obs
        env._counters.tobytes(),
        env._obs.tobytes(),
    )


def ulp_distance(a: np.ndarray, b: np.ndarray) -> int:
    """Largest distance in float32 units in the last place (same-sign values)."""
    ia = a.view(np.int32).astype(np.int64)
    ib = b.view(np.int32).astype(np.int64)
    # Map the sign-magnitude float order onto integers.
    ia = np.where(ia < 0, -(ia & 0x7FFFFFFF), ia)
    ib = np.where(ib < 0, -(ib & 0x7FFFFFFF), ib)
    return int(np.abs(ia - ib).max())


# ---------------------------------------------------------------- registration and docstring


def test_registration_entry_point_and_no_time_limit() -> None:
    spec = gym.spec("NLinkChain-v0")
    assert spec.entry_point == "chain_env.envs.checker:make_nlink_chain"
    assert spec.max_episode_steps is None
    env = gym.make("NLinkChain-v0")
    wrappers = []
    while isinstance(env, gym.Wrapper):
        wrappers.append(type(env).__name__)
        env = env.env
    assert "TimeLimit" not in wrappers
    # Gymnasium's checker is applied (as EnvChecker, once), where make puts the stock one.
    assert wrappers == ["OrderEnforcing", "EnvChecker"]
    assert isinstance(env, NLinkChainEnv)
    assert chain_env.NLinkChainEnv is NLinkChainEnv


def test_docstring_example_runs_as_doctest() -> None:
    result = doctest.testmod(nlink_chain, verbose=False, raise_on_error=False)
    assert result.attempted >= 8
    assert result.failed == 0


def _table(section: str) -> list[list[str]]:
    """Rows (cells stripped) of the Markdown table under ``## section`` in the class docstring."""
    doc = inspect.getdoc(NLinkChainEnv) or ""
    body = doc.split(f"## {section}\n", 1)[1].split("\n## ", 1)[0]
    rows = [line.strip() for line in body.splitlines() if line.strip().startswith("|")]
    cells = [[c.strip() for c in row.strip("|").split("|")] for row in rows]
    return [row for row in cells[1:] if not set("".join(row)) <= set("-")]


def _index(expr: str, n: int) -> int:
    """Evaluate an index such as ``0``, ``n``, ``2n+4`` or ``3n-1``."""
    match = re.fullmatch(r"(?:(\d*)n)?([+-]?\d+)?", expr.replace(" ", ""))
    assert match is not None and expr, expr
    coef, const = match.groups()
    value = int(const or 0)
    if "n" in expr:
        value += n * int(coef or 1)
    return value


def _index_range(cell: str, n: int) -> range:
    first, last = (part.strip() for part in cell.split(".."))
    return range(_index(first, n), _index(last, n) + 1)


@pytest.mark.parametrize("n", [1, 2, 3, 10, 100])
@pytest.mark.parametrize("cyclic", [False, True])
def test_observation_table_matches_code(n: int, cyclic: bool) -> None:
    rows = _table("Observation Space")
    assert [r[5] for r in rows].count("both") == 6
    low, high = task.observation_bounds(n, cyclic)
    layout = ObservationLayout(n, cyclic)
    names = ("cos", "sin", "end", "target", "offset", "fine", "next_joint", "ccd_angle")
    assert len(rows) == len(names)
    covered: list[int] = []
    for name, (index, _meaning, lo, hi, _unit, modes) in zip(names, rows, strict=True):
        assert modes in {"both", "cyclic"}
        if modes == "cyclic" and not cyclic:
            part = getattr(layout, name)
            assert part.start == part.stop == layout.size, name  # empty, at the end
            continue
        span = _index_range(index, n)
        assert getattr(layout, name) == slice(span.start, span.stop), (name, index)
        covered.extend(span)
        np.testing.assert_array_equal(low[span.start : span.stop], float(lo), err_msg=index)
        np.testing.assert_array_equal(high[span.start : span.stop], float(hi), err_msg=index)
    assert sorted(covered) == list(range(task.observation_size(n, cyclic)))
    env = NLinkChainEnv(n_links=n, action_mode="cyclic" if cyclic else "joints")
    assert env.observation_space.shape == (len(covered),)
    np.testing.assert_array_equal(env.observation_space.low, low)
    np.testing.assert_array_equal(env.observation_space.high, high)


@pytest.mark.parametrize("n", [1, 4, 10])
def test_action_table_matches_code(n: int) -> None:
    rows = {row[0]: row for row in _table("Action Space")}
    assert set(rows) == set(chain_env.config.ACTION_MODES)
    for mode, (_, num, _meaning, lo, hi, unit) in rows.items():
        space = NLinkChainEnv(n_links=n, action_mode=mode).action_space
        assert space.shape == (len(_index_range(num, n)),)
        assert space.dtype == np.float32
        np.testing.assert_array_equal(space.low, float(lo))
        np.testing.assert_array_equal(space.high, float(hi))
        assert "max_step" in unit


def test_arguments_table_matches_signature() -> None:
    rows = _table("Arguments")
    params = inspect.signature(NLinkChainEnv.__init__).parameters
    settings = {f.name: f.default for f in dataclasses.fields(ChainConfig)}
    documented = {row[0].strip("`"): row[2].strip("`") for row in rows}
    # config, then the ChainConfig fields (the **settings), then render_mode.
    assert list(documented) == ["config", *settings, "render_mode"]
    assert [p for p in params if p != "self"] == ["config", "render_mode", "settings"]
    defaults = {**settings, "config": params["config"].default}
    defaults["render_mode"] = params["render_mode"].default
    for name, default in documented.items():
        assert ast.literal_eval(default) == defaults[name], name


def test_render_modes_and_version_are_documented() -> None:
    doc = inspect.getdoc(NLinkChainEnv) or ""
    for mode in NLinkChainEnv.metadata["render_modes"]:
        assert f'"{mode}"' in doc
    assert "## Version History" in doc and "v0" in doc.split("## Version History", 1)[1]


# ---------------------------------------------------------------- constructor


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_links": 0}, "n_links .* got 0"),
        ({"n_links": -2}, "n_links"),
        ({"n_links": 2.5}, "n_links .* got 2.5"),
        ({"n_links": True}, "n_links"),
        ({"link_lengths": [1.0] * 9}, r"shape \(10,\)"),
        ({"n_links": 2, "link_lengths": [1.0, -1.0]}, "-1.0"),
        ({"n_links": 2, "link_lengths": [1.0, float("nan")]}, "nan"),
        ({"n_links": 2, "link_lengths": [float("inf"), 1.0]}, "inf"),
        ({"n_links": 2, "link_lengths": 0.0}, "link_lengths"),
        ({"max_step_deg": 0.0}, "max_step_deg .* got 0.0"),
        ({"max_step_deg": -5}, "max_step_deg"),
        ({"max_step_deg": float("nan")}, "max_step_deg .* nan"),
        ({"max_step_deg": float("inf")}, "max_step_deg .* inf"),
        ({"max_step_deg": "10"}, "max_step_deg .* '10'"),
        ({"max_step_deg": True}, "max_step_deg"),
        ({"error_limit": 0.0}, "error_limit .* 0.0"),
        ({"error_limit": -0.01}, "error_limit"),
        ({"error_limit": float("nan")}, "error_limit"),
        ({"error_limit": None}, "error_limit .* None"),
        ({"max_cycles": 0}, "max_cycles .* got 0"),
        ({"max_cycles": 10.0}, "max_cycles .* 10.0"),
        ({"max_cycles": False}, "max_cycles"),
        ({"target": "point4"}, "target .* 'point4'"),
        ({"target": "Random"}, "target"),
        ({"target": (10.5, 0.0)}, r"\[10\.5, 0\.0\] is outside"),
        ({"target": (float("nan"), 0.0)}, "target must be finite"),
        ({"target": (1.0, 2.0, 3.0)}, r"target .* shape \(2,\)"),
        ({"n_links": 2, "link_lengths": [3.0, 1.0], "target": (1.0, 0.0)}, "outside"),
        ({"start": "bent"}, "start .* 'bent'"),
        ({"start": None}, "start"),
        ({"action_mode": "joint"}, "action_mode .* 'joint'"),
        ({"schedule": "ccd2"}, "schedule .* 'ccd2'"),
        ({"reward_type": "shaped"}, "reward_type .* 'shaped'"),
        ({"render_mode": "ansi"}, "render_mode .* 'ansi'"),
    ],
)
def test_bad_constructor_arguments_raise(kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        NLinkChainEnv(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"max_step_deg": 270.0}, "exceeds 180"),
        ({"n_links": 2, "error_limit": 2.0}, "not below the total length"),
        ({"schedule": "iccd"}, "no effect"),
    ],
)
def test_suspicious_arguments_warn(kwargs: dict[str, Any], match: str) -> None:
    with pytest.warns(UserWarning, match=match):
        NLinkChainEnv(**kwargs)


def test_paper_step_sizes_do_not_warn() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for step in (1.0, 10.0, 90.0, 100.0, 180.0):
            NLinkChainEnv(max_step_deg=step, action_mode="cyclic", schedule="iccd")


def test_constructor_defaults_and_properties() -> None:
    env = NLinkChainEnv()
    assert env.n_links == 10
    np.testing.assert_array_equal(env.link_lengths, np.ones(10))
    assert env.total_length == 10.0
    assert env.max_step == math.radians(10.0)
    assert env.error_limit == 0.01
    assert env.max_cycles == 100_000
    assert (env.action_mode, env.schedule, env.reward_type) == ("joints", "ccd", "log")
    assert env.render_mode is None
    assert NLinkChainEnv(n_links=3).max_cycles == 30_000
    assert NLinkChainEnv(max_cycles=np.int64(7)).max_cycles == 7
    lengths = env.link_lengths
    lengths[0] = 5.0
    assert env.link_lengths[0] == 1.0
    with pytest.raises(AttributeError):
        env.n_links = 3  # type: ignore[misc]


@pytest.mark.parametrize("name", ["q", "target", "end_point", "error", "cycles", "next_joint"])
def test_episode_properties_need_a_reset(name: str) -> None:
    with pytest.raises(ResetNeeded):
        getattr(NLinkChainEnv(), name)


# ---------------------------------------------------------------- reset


@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("lengths", [None, [0.5, 1.0, 2.0, 0.5]])
def test_paper_targets(k: int, lengths: list[float] | None) -> None:
    env = NLinkChainEnv(n_links=4, link_lengths=lengths, target=f"point{k}")
    _, info = env.reset(seed=0)
    expected = task.paper_point(k, env.link_lengths)
    np.testing.assert_array_equal(env.target, expected)
    np.testing.assert_array_equal(env.q, np.zeros(4))
    np.testing.assert_array_equal(info["end_point"], [env.total_length, 0.0])
    assert info["error"] == np.hypot(*(expected - [env.total_length, 0.0]))


def test_fixed_target_pair_and_straight_start() -> None:
    env = NLinkChainEnv(n_links=3, target=np.array([1.0, -2.0]))
    _, info = env.reset(seed=0)
    np.testing.assert_array_equal(env.target, [1.0, -2.0])
    assert info == {
        "error": info["error"],
        "is_success": False,
        "cycles": 0,
        "joint_updates": 0,
        "end_point": info["end_point"],
    }
    assert info["error"] == pytest.approx(math.hypot(2.0, 2.0))


def test_rng_order_target_then_q() -> None:
    env = NLinkChainEnv(n_links=5, start="random")
    env.reset(seed=9)
    rng = seeding.np_random(9)[0]
    np.testing.assert_array_equal(env.target, task.sample_targets(rng, np.ones(5)))
    np.testing.assert_array_equal(env.q, task.sample_angles(rng, 5))
    # A given target draws nothing: q is the generator's first draw.
    env.reset(seed=9, options={"target": (1.0, 1.0)})
    np.testing.assert_array_equal(env.q, task.sample_angles(seeding.np_random(9)[0], 5))
    # A given q draws nothing after the target.
    env.reset(seed=9, options={"q": np.full(5, 0.25)})
    after = seeding.np_random(9)[0]
    np.testing.assert_array_equal(env.target, task.sample_targets(after, np.ones(5)))
    assert env.np_random.bit_generator.state == after.bit_generator.state
    # Fixed target and straight start: nothing is drawn at all.
    fixed = NLinkChainEnv(n_links=5, target="point1")
    fixed.reset(seed=9)
    assert fixed.np_random.bit_generator.state == seeding.np_random(9)[0].bit_generator.state


def test_reset_options_set_the_episode() -> None:
    env = NLinkChainEnv(n_links=4, action_mode="cyclic", target="point2")
    q0 = np.array([0.1, -0.2, 0.3, 7.0])
    _, info = env.reset(seed=1, options={"target": [-1.0, 2.0], "q": q0})
    np.testing.assert_array_equal(env.target, [-1.0, 2.0])
    np.testing.assert_array_equal(env.q, q0)
    np.testing.assert_allclose(info["end_point"], kinematics.end_point(q0), atol=1e-12)
    assert info["next_joint"] == 3
    # The option applies to that episode only.
    env.reset()
    np.testing.assert_array_equal(env.target, task.paper_point(2, np.ones(4)))
    np.testing.assert_array_equal(env.q, np.zeros(4))


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"goal": (1.0, 1.0)}, "unknown reset option.*'goal'"),
        ({"q0": np.zeros(3)}, "'q0'"),
        ({"target": (5.0, 0.0)}, r"options\['target'\] \[5\.0, 0\.0\] is outside"),
        ({"target": (np.nan, 0.0)}, r"options\['target'\] must be finite"),
        ({"target": "point1"}, r"options\['target'\]"),
        ({"target": (1.0,)}, r"options\['target'\]"),
        ({"q": np.zeros(2)}, r"options\['q'\] must have shape \(3,\)"),
        ({"q": [0.0, np.inf, 0.0]}, r"options\['q'\] must be finite"),
        ({"q": ["a", "b", "c"]}, r"options\['q'\]"),
        ([("target", (1.0, 1.0))], "options must be a dict"),
    ],
)
def test_bad_reset_options_raise_and_change_nothing(options: Any, match: str) -> None:
    env = NLinkChainEnv(n_links=3, start="random")
    env.reset(seed=4)
    env.step(np.full(3, 0.5, dtype=np.float32))
    before = snapshot(env)
    with pytest.raises(ValueError, match=match):
        env.reset(seed=99, options=options)
    assert snapshot(env) == before


def test_each_episode_restarts_the_schedule() -> None:
    env = NLinkChainEnv(n_links=4, action_mode="cyclic", schedule="iccd")
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.array([0.3]))
    assert env.cycles == 5 and env.next_joint == schedules.joint_at("iccd", 5, 4)
    _, info = env.reset()
    assert info["cycles"] == 0 and info["joint_updates"] == 0 and info["next_joint"] == 3
    assert env.next_joint == 3


# ---------------------------------------------------------------- actions and dynamics


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.int64, np.int8, np.float16])
def test_joints_step_adds_clipped_scaled_action(dtype: type) -> None:
    env = NLinkChainEnv(n_links=5, start="random", max_step_deg=7.0)
    env.reset(seed=3)
    q0 = env.q
    raw = np.array([0.5, -1.0, 0.0, 3.0, -2.0]).astype(dtype)
    original = raw.copy()
    _, _, _, _, info = env.step(raw)
    expected = q0 + np.clip(raw.astype(np.float64), -1.0, 1.0) * math.radians(7.0)
    np.testing.assert_array_equal(env.q, expected)
    np.testing.assert_array_equal(raw, original)  # the input is never mutated
    moved = int(np.count_nonzero(np.clip(raw.astype(np.float64), -1, 1)))
    assert info["joint_updates"] == moved == env.joint_updates
    assert info["cycles"] == 1


def test_float64_actions_keep_their_precision() -> None:
    env = NLinkChainEnv(n_links=3)
    env.reset(seed=0)
    action = np.array([1 / 3, -0.1, 0.7])  # not representable in float32
    env.step(action)
    np.testing.assert_array_equal(env.q, action * env.max_step)
    assert not np.array_equal(env.q, action.astype(np.float32).astype(np.float64) * env.max_step)


def test_list_actions_are_accepted() -> None:
    a, b = NLinkChainEnv(n_links=3), NLinkChainEnv(n_links=3)
    a.reset(seed=0)
    b.reset(seed=0)
    ra = a.step([0.25, -0.5, 1])
    rb = b.step(np.array([0.25, -0.5, 1.0]))
    assert ra[0].tobytes() == rb[0].tobytes() and ra[1:4] == rb[1:4]
    c = NLinkChainEnv(n_links=3, action_mode="cyclic")
    c.reset(seed=0)
    c.step([0.5])
    assert c.joint_updates == 1


@pytest.mark.parametrize("mode", ["joints", "cyclic"])
def test_out_of_range_components_act_as_the_bound(mode: str) -> None:
    n = 6
    big, clipped = (
        NLinkChainEnv(n_links=n, action_mode=mode),
        NLinkChainEnv(n_links=n, action_mode=mode),
    )
    big.reset(seed=2)
    clipped.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(50):
        action = rng.uniform(-5, 5, big.action_space.shape).astype(np.float32)
        a = big.step(action)
        b = clipped.step(np.clip(action, -1, 1))
        assert a[0].tobytes() == b[0].tobytes()
        assert a[1:4] == b[1:4]
        assert a[4]["error"] == b[4]["error"]
    np.testing.assert_array_equal(big.q, clipped.q)


@pytest.mark.parametrize("mode", ["joints", "cyclic"])
def test_zero_action_moves_nothing(mode: str) -> None:
    env = NLinkChainEnv(n_links=4, action_mode=mode, start="random")
    obs0, info0 = env.reset(seed=8)
    q0 = env.q
    obs, _, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    np.testing.assert_array_equal(env.q, q0)
    assert info["joint_updates"] == 0 and info["cycles"] == 1
    assert info["error"] == info0["error"]
    np.testing.assert_array_equal(info["end_point"], info0["end_point"])
    if mode == "joints":
        assert obs.tobytes() == obs0.tobytes()
    # A -0.0 component is no move either.
    env.step(np.full(env.action_space.shape, -0.0))
    assert env.joint_updates == 0


@pytest.mark.parametrize("schedule", schedules.SCHEDULES)
@pytest.mark.parametrize("n", [1, 3, 6])
def test_cyclic_mode_moves_the_scheduled_joint_only(schedule: str, n: int) -> None:
    env = NLinkChainEnv(n_links=n, action_mode="cyclic", schedule=schedule, max_step_deg=3.0)
    _, info = env.reset(seed=0)
    n_steps = 3 * n * (n + 1) // 2 + 2
    expected_joints = schedules.joint_sequence(schedule, n, n_steps + 1)
    rng = np.random.default_rng(1)
    assert info["next_joint"] == expected_joints[0]
    for k in range(n_steps):
        q_before = env.q
        a = float(rng.uniform(-1.5, 1.5))
        _, _, _, _, info = env.step(np.array([a], dtype=np.float64))
        j = expected_joints[k]
        expected = q_before.copy()
        expected[j] += np.clip(a, -1, 1) * math.radians(3.0)
        np.testing.assert_array_equal(env.q, expected)
        assert info["next_joint"] == env.next_joint == expected_joints[k + 1]
        assert info["cycles"] == k + 1 == info["joint_updates"]


def test_q_is_accumulated_unwrapped() -> None:
    env = NLinkChainEnv(n_links=1, max_step_deg=100.0, target=(0.0, 1.0))
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.ones(1, dtype=np.float32))
    assert env.q[0] == pytest.approx(10 * math.radians(100.0), rel=1e-12)
    obs, *_ = env.step(np.zeros(1))
    assert obs[0] == np.float32(math.cos(env.q[0])) and obs[1] == np.float32(math.sin(env.q[0]))


# ---------------------------------------------------------------- bad actions


def _bad_actions(shape: tuple[int, ...]) -> list[tuple[Any, str]]:
    n = shape[0]
    good = np.zeros(shape, dtype=np.float32)
    nan, inf = good.copy(), good.copy()
    nan[-1] = np.nan
    inf[0] = np.inf
    neg_inf = good.astype(np.float64)
    neg_inf[0] = -np.inf
    return [
        (nan, "finite.*nan"),
        (inf, "finite.*inf"),
        (neg_inf, "finite.*-inf"),
        ([float("nan")] * n, "finite"),
        (np.zeros(n + 1, dtype=np.float32), rf"shape \({n},\).*\({n + 1},\)"),
        (np.zeros((1, n), dtype=np.float32), rf"shape \(1, {n}\)"),
        (np.zeros((), dtype=np.float32), r"shape \(\)"),
        (np.zeros(0, dtype=np.float32), r"shape \(0,\)"),
        (0.5, "float"),
        (np.float32(0.5), "float32"),
        (None, "NoneType"),
        ("0.5", "str"),
        ({"a": 1}, "dict"),
        (np.zeros(n, dtype=bool), "dtype bool"),
        (np.zeros(n, dtype=np.complex128), "dtype complex128"),
        (np.array([None] * n, dtype=object), "dtype object"),
        (np.array(["a"] * n), "dtype <U1"),
        ([True] * n, r"action\[0\] is True"),
        ([[0.0], [1.0, 2.0]], "real numbers"),
        ([0.0] * (n + 2), r"got shape"),
    ]


@pytest.mark.parametrize("mode", ["joints", "cyclic"])
def test_bad_actions_raise_and_leave_the_state_untouched(mode: str) -> None:
    env = NLinkChainEnv(n_links=4, action_mode=mode, start="random")
    env.reset(seed=0)
    env.step(np.full(env.action_space.shape, 0.3, dtype=np.float32))
    for action, match in _bad_actions(env.action_space.shape):
        before = snapshot(env)
        with pytest.raises(ValueError, match=match):
            env.step(action)
        assert snapshot(env) == before, action
    # ... and the env still works.
    _, _, _, _, info = env.step(np.zeros(env.action_space.shape))
    assert info["cycles"] == 2


def test_rejected_action_is_not_mutated() -> None:
    env = NLinkChainEnv(n_links=3)
    env.reset(seed=0)
    action = np.array([0.1, np.nan, 5.0])
    with pytest.raises(ValueError):
        env.step(action)
    assert action[0] == 0.1 and np.isnan(action[1]) and action[2] == 5.0


def test_step_before_reset_raises_and_does_nothing() -> None:
    env = NLinkChainEnv(n_links=3, render_mode="rgb_array")
    with pytest.raises(ResetNeeded):
        env.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(ResetNeeded):
        env.render()
    # Rejected: the first reset is still a normal one.
    _, info = env.reset(seed=0)
    assert info["cycles"] == 0


def test_step_after_the_end_warns_once_per_episode() -> None:
    env = NLinkChainEnv(n_links=2, max_cycles=2, target=(0.0, 1.0))
    env.reset(seed=0)
    zero = np.zeros(2)
    env.step(zero)
    assert env.step(zero)[3] is True
    with pytest.warns(UserWarning, match="after the episode ended"):
        env.step(zero)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.step(zero)  # once is enough
        env.reset()
        env.step(zero)


# ---------------------------------------------------------------- termination, truncation, reward


def _ccd_action(env: NLinkChainEnv) -> np.ndarray:
    """The CCD update of the next joint, as a cyclic action (docs/semantics.md, "A cycle")."""
    p = kinematics.forward_kinematics(env.q, env.link_lengths)
    j = env.next_joint
    assert j is not None
    delta = float(kinematics.signed_angle(p[-1] - p[j], env.target - p[j]))
    return np.array([np.clip(delta / env.max_step, -1.0, 1.0)])


@pytest.mark.parametrize("schedule", schedules.SCHEDULES)
@pytest.mark.parametrize("k", [1, 2, 3])
def test_terminated_exactly_when_error_below_limit(schedule: str, k: int) -> None:
    env = NLinkChainEnv(n_links=5, action_mode="cyclic", schedule=schedule, target=f"point{k}")
    _, info = env.reset(seed=0)
    errors = [info["error"]]
    for _ in range(env.max_cycles):
        _, reward, terminated, truncated, info = env.step(_ccd_action(env))
        errors.append(info["error"])
        assert terminated == (info["error"] < env.error_limit) == info["is_success"]
        assert info["error"] == env.error
        assert not truncated
        if terminated:
            assert reward == task.SUCCESS_BONUS
            break
    assert terminated, "CCD should reach the paper's point on a 5-link chain"
    # The CCD update (docs/semantics.md) never increases the error.
    assert (np.diff(errors) <= 1e-12).all()


def test_termination_is_strict_at_the_limit() -> None:
    probe = NLinkChainEnv(n_links=2, target=(1.0, 1.0))
    _, info = probe.reset(seed=0, options={"q": [0.0, 0.5]})
    e0 = info["error"]
    at_limit = NLinkChainEnv(n_links=2, target=(1.0, 1.0), error_limit=e0)
    _, info = at_limit.reset(seed=0, options={"q": [0.0, 0.5]})
    assert info["error"] == e0 and info["is_success"] is False
    assert at_limit.step(np.zeros(2))[2] is False
    above = NLinkChainEnv(n_links=2, target=(1.0, 1.0), error_limit=np.nextafter(e0, np.inf))
    above.reset(seed=0, options={"q": [0.0, 0.5]})
    _, reward, terminated, _, info = above.step(np.zeros(2))
    assert terminated is True and info["is_success"] is True and reward == 1.0


@pytest.mark.parametrize("mode", ["joints", "cyclic"])
def test_truncation_exactly_at_max_cycles(mode: str) -> None:
    env = NLinkChainEnv(n_links=3, action_mode=mode, max_cycles=7, target="point2")
    for _ in range(2):
        env.reset()
        for cycle in range(1, 8):
            _, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
            assert terminated is False
            assert truncated is (cycle == 7)
            assert info["cycles"] == cycle


def test_termination_wins_over_truncation_on_the_last_cycle() -> None:
    env = NLinkChainEnv(n_links=2, target=(1.0, 1.0), max_cycles=1, error_limit=0.5)
    env.reset(seed=0, options={"q": [0.0, math.pi / 2]})
    _, _, terminated, truncated, _ = env.step(np.zeros(2))
    assert terminated is True and truncated is False


@pytest.mark.parametrize("reward_type", task.REWARD_TYPES)
def test_reward_equals_compute_reward_bit_for_bit(reward_type: str) -> None:
    env = NLinkChainEnv(
        n_links=2, reward_type=reward_type, error_limit=0.3, max_step_deg=45.0, max_cycles=50
    )
    env.reset(seed=0)
    env.action_space.seed(0)
    seen = set()
    for _ in range(2000):
        _, reward, terminated, truncated, info = env.step(env.action_space.sample())
        expected = float(
            task.compute_reward(info["error"], env.total_length, env.error_limit, reward_type)
        )
        assert type(reward) is float and reward == expected
        seen.add(terminated)
        if terminated or truncated:
            env.reset()
    assert seen == {True, False}


# ---------------------------------------------------------------- fast path vs reference


@pytest.mark.parametrize(
    ("mode", "schedule"), [("joints", "ccd"), ("cyclic", "ccd"), ("cyclic", "iccd")]
)
@pytest.mark.parametrize("n", [1, 2, 10, 33])
def test_fast_path_matches_the_reference(n: int, mode: str, schedule: str) -> None:
    lengths = np.random.default_rng(n).uniform(0.3, 2.0, n)
    env = NLinkChainEnv(
        n_links=n,
        link_lengths=lengths,
        action_mode=mode,
        schedule=schedule,
        start="random",
        max_step_deg=40.0,
        error_limit=0.05,
    )
    env.reset(seed=n)
    env.action_space.seed(n)
    worst_ulp = 0
    identical = 0
    n_steps = 1500
    for _ in range(n_steps):
        obs, _, terminated, truncated, info = env.step(2.0 * env.action_space.sample())
        p = kinematics.forward_kinematics(env.q, lengths)
        j = info.get("next_joint")
        reference = task.build_observation(
            env.q,
            env.end_point,
            env.target,
            env.total_length,
            env.error_limit,
            j,
            None if j is None else p[j],
        )
        assert obs.dtype == reference.dtype and obs.shape == reference.shape
        worst_ulp = max(worst_ulp, ulp_distance(obs, reference))
        identical += obs.tobytes() == reference.tobytes()
        # Forward kinematics: the same running sums as kinematics.forward_kinematics.
        np.testing.assert_allclose(info["end_point"], p[-1], rtol=0, atol=1e-12 * n)
        assert info["error"] == pytest.approx(np.hypot(*(p[-1] - env.target)), abs=1e-12 * n)
        if terminated or truncated:
            env.reset()
    # Documented in chain_env/_step.py: within one float32 ulp always, bit for bit normally
    # (the kernels' sin/cos/tanh and end point are within a few float64 ulp of the reference).
    assert worst_ulp <= 1
    assert identical >= 0.99 * n_steps


def test_reset_observation_matches_the_reference() -> None:
    env = NLinkChainEnv(n_links=7, action_mode="cyclic", schedule="iccd", start="random")
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        p = kinematics.forward_kinematics(env.q)
        reference = task.build_observation(
            env.q, env.end_point, env.target, 7.0, 0.01, info["next_joint"], p[6]
        )
        assert ulp_distance(obs, reference) <= 1


# ---------------------------------------------------------------- returned objects


@pytest.mark.parametrize("mode", ["joints", "cyclic"])
def test_info_keys_and_fresh_objects(mode: str) -> None:
    env = NLinkChainEnv(n_links=3, action_mode=mode)
    obs0, info0 = env.reset(seed=0)
    keys = {"error", "is_success", "cycles", "joint_updates", "end_point"}
    if mode == "cyclic":
        keys.add("next_joint")
    assert set(info0) == keys
    assert type(info0["error"]) is float and type(info0["is_success"]) is bool
    assert type(info0["cycles"]) is int and type(info0["joint_updates"]) is int
    assert info0["end_point"].dtype == np.float64 and info0["end_point"].shape == (2,)
    obs1, _, _, _, info1 = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    assert set(info1) == keys
    assert obs1 is not obs0 and info1["end_point"] is not info0["end_point"]
    assert not np.shares_memory(obs1, obs0)
    assert not np.shares_memory(info1["end_point"], info0["end_point"])
    if mode == "cyclic":
        assert type(info1["next_joint"]) is int
    # Writing into what was returned changes nothing inside.
    end = env.end_point
    info1["end_point"][:] = 99.0
    obs1[:] = 99.0
    env.q[:] = 99.0
    env.target[:] = 99.0
    np.testing.assert_array_equal(env.end_point, end)
    assert env.q.max() < 99.0 and env.target.max() < 99.0
    assert env.step(np.zeros(env.action_space.shape))[0].max() < 99.0
