"""Property-based fuzzing of the env's surfaces: every input works or is a ValueError naming it.

Constructor settings, reset options and actions are drawn from a mix of valid values and the
hostile ones of the reliability audit (NaN, inf, huge and tiny numbers, bools, strings, wrong
shapes, numpy scalars). Whatever is drawn, the env either works (finite observations inside
the observation space, an honest ``is_success``) or raises ``ValueError`` whose message names
the offending argument; nothing else (no ``TypeError``, ``OverflowError``, NaN, hang).
Derandomised by the project's hypothesis profile; the example counts bound the time.
"""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import chain_env  # noqa: F401  (registers the ids)
from chain_env.config import ChainConfig

HOSTILE = st.sampled_from(
    [
        float("nan"),
        float("inf"),
        -float("inf"),
        1e308,
        -1e308,
        1e-310,
        0.0,
        -0.0,
        -1.0,
        True,
        False,
        "3",
        "",
        None,
        [],
        [1.0, 2.0],
        10**400,
        2**63,
        np.float32(0.5),
        np.int64(3),
        np.array([1.0]),
        object(),
    ]
)

VALID = {
    "n_links": st.integers(1, 6),
    "link_lengths": st.one_of(
        st.none(), st.floats(1e-3, 1e3), st.lists(st.floats(0.1, 10.0), min_size=3, max_size=3)
    ),
    "max_step_deg": st.floats(1e-6, 360.0),
    "error_limit": st.floats(1e-6, 1.0),
    "max_cycles": st.one_of(st.none(), st.integers(1, 200)),
    "target": st.one_of(
        st.sampled_from(["random", "point1", "point2", "point3"]),
        st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)),
    ),
    "start": st.sampled_from(["straight", "random"]),
    "action_mode": st.sampled_from(["joints", "cyclic"]),
    "schedule": st.sampled_from(["ccd", "iccd"]),
    "reward_type": st.sampled_from(["log", "dense", "sparse"]),
}


@st.composite
def settings_dicts(draw: st.DrawFn) -> dict[str, Any]:
    keys = draw(st.lists(st.sampled_from(sorted(VALID)), unique=True, max_size=5))
    out: dict[str, Any] = {}
    for key in keys:
        out[key] = draw(st.one_of(VALID[key], HOSTILE)) if draw(st.booleans()) else draw(HOSTILE)
    return out


def _check_obs(env: gym.Env, obs: np.ndarray) -> None:
    assert np.isfinite(obs).all()
    assert env.observation_space.contains(obs)


@settings(max_examples=150, suppress_health_check=[HealthCheck.too_slow])
@given(settings_dicts(), st.integers(0, 2**32 - 1))
def test_constructor_settings(kwargs: dict[str, Any], seed: int) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # legal but suspicious settings warn
        try:
            env = gym.make("NLinkChain-v0", **kwargs)
        except ValueError as exc:
            assert any(key in str(exc) for key in kwargs), (kwargs, str(exc))
            return
        obs, info = env.reset(seed=seed)
        _check_obs(env, obs)
        rng = np.random.default_rng(seed)
        for _ in range(5):
            obs, reward, terminated, truncated, info = env.step(
                rng.uniform(-2, 2, env.action_space.shape)
            )
            _check_obs(env, obs)
            assert np.isfinite(reward) and type(reward) is float
            assert info["is_success"] == (info["error"] < env.unwrapped.error_limit)
            assert terminated == info["is_success"]
            if terminated or truncated:
                break


def _maybe_hostile(valid: st.SearchStrategy[Any]) -> st.SearchStrategy[Any]:
    return st.one_of(valid, HOSTILE)


@settings(max_examples=150)
@given(
    st.dictionaries(
        st.sampled_from(["target", "q", "bogus"]),
        st.one_of(
            st.tuples(st.floats(-4.0, 4.0), st.floats(-4.0, 4.0)),
            st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=3, max_size=3),
            st.lists(st.floats(-1e6, 1e6), min_size=0, max_size=4),
            HOSTILE,
        ),
        max_size=2,
    )
)
def test_reset_options(options: dict[str, Any]) -> None:
    env = gym.make("NLinkChain-v0", n_links=3, action_mode="cyclic")
    try:
        obs, _ = env.reset(seed=0, options=options)
    except ValueError as exc:
        assert any(key in str(exc) for key in options), (options, str(exc))
        # A refused reset harms nothing: the next one works.
        obs, _ = env.reset(seed=0)
    _check_obs(env, obs)
    obs, *_ = env.step(np.ones(1, np.float32))
    _check_obs(env, obs)


@settings(max_examples=200)
@given(
    st.sampled_from(["joints", "cyclic"]),
    st.one_of(
        st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=4),
        st.lists(st.integers(-(2**70), 2**70), min_size=1, max_size=4),
        HOSTILE,
    ),
)
def test_actions(mode: str, action: Any) -> None:
    env = gym.make("NLinkChain-v0", n_links=3, action_mode=mode)
    env.reset(seed=1)
    before = env.unwrapped.q
    try:
        obs, reward, *_ = env.step(action)
    except ValueError as exc:
        assert "action" in str(exc), str(exc)
        np.testing.assert_array_equal(env.unwrapped.q, before)  # nothing moved
        return
    _check_obs(env, obs)
    assert np.isfinite(reward)


@settings(max_examples=100)
@given(settings_dicts(), st.integers(1, 4))
def test_the_vector_env_agrees_with_the_config(kwargs: dict[str, Any], num_envs: int) -> None:
    # The vector env accepts exactly what ChainConfig accepts, with the same message.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        try:
            ChainConfig(**kwargs)
        except ValueError as exc:
            try:
                gym.make_vec("NLinkChain-v0", num_envs=num_envs, **kwargs)
            except ValueError as vec_exc:
                assert str(vec_exc) == str(exc)
                return
            raise AssertionError(f"the vector env accepted {kwargs}") from exc
        envs = gym.make_vec("NLinkChain-v0", num_envs=num_envs, **kwargs)
        obs, _ = envs.reset(seed=0)
        assert np.isfinite(obs).all() and envs.observation_space.contains(obs)


# --- The vector env: the kinds the action check refuses, and the memory bound (issue 18) -------


def test_vector_actions_and_options_take_real_numbers_only() -> None:
    from chain_env.envs.vector import NLinkChainVectorEnv

    envs = NLinkChainVectorEnv(2, n_links=2)
    envs.reset(seed=0)
    before = envs.q
    masked = np.ma.masked_array(np.zeros((2, 2)), mask=[[False, True], [False, False]])
    with pytest.raises(ValueError, match=r"actions must be .* masked array with 1 masked"):
        envs.step(masked)
    np.testing.assert_array_equal(envs.q, before)  # nothing moved
    envs.step(np.ma.masked_array(np.zeros((2, 2))))  # no masked entry: its data
    for bad, word in [(["1", "0.5"], "'1'"), (np.array([1 + 1j, 0.5]), "complex128")]:
        with pytest.raises(ValueError, match=r"reset option 'target'") as info:
            envs.reset(options={"target": bad})
        assert word in str(info.value)


@pytest.mark.parametrize(
    "lengths", [["1", "1"], np.array([1 + 1j, 1.0]), np.ones(2, dtype="timedelta64[s]")]
)
def test_link_lengths_take_real_numbers_only(lengths: Any) -> None:
    with pytest.raises(ValueError, match="link_lengths must be real numbers"):
        ChainConfig(n_links=2, link_lengths=lengths)


@pytest.mark.parametrize(("num_envs", "n_links"), [(65_536, 2_000), (2**24, 100_000)])
def test_a_vector_env_over_the_memory_bound_is_refused_from_its_sizes(
    num_envs: int, n_links: int
) -> None:
    from chain_env.constants import MAX_ARRAY_BYTES

    with pytest.raises(ValueError, match=f"num_envs={num_envs} .* n_links={n_links}") as info:
        gym.make_vec("NLinkChain-v0", num_envs=num_envs, n_links=n_links)
    assert "bytes" in str(info.value) and f"{MAX_ARRAY_BYTES:,}" in str(info.value)


# --- The single env and its reset options: the same rule, short messages (issue 18) ----------


def test_env_actions_take_real_numbers_only() -> None:
    env = gym.make("NLinkChain-v0", n_links=2).unwrapped
    env.reset(seed=0)
    before = env.q
    masked = np.ma.masked_array(np.zeros(2), mask=[False, True])
    with pytest.raises(ValueError, match=r"action must be .* masked array with 1 masked"):
        env.step(masked)
    for bad in (np.array([1 + 1j, 0.5]), np.zeros(2, dtype="datetime64[D]"), ["1", "0"]):
        with pytest.raises(ValueError, match="action must be real numbers"):
            env.step(bad)
    np.testing.assert_array_equal(env.q, before)  # nothing moved
    env.step(np.ma.masked_array(np.zeros(2)))  # no masked entry: its data


def test_a_long_start_with_one_bad_angle_is_named_briefly() -> None:
    n = 100_000
    env = gym.make("NLinkChain-v0", n_links=n).unwrapped
    q = np.zeros(n)
    q[77_777] = np.nan
    with pytest.raises(ValueError, match=r"options\['q'\] must be finite, got nan at index 77777"):
        env.reset(options={"q": q})
    masked = np.ma.masked_array(np.zeros(3), mask=[True, False, False])
    with pytest.raises(ValueError, match=r"options\['q'\] must be 3 real numbers, got a masked"):
        gym.make("NLinkChain-v0", n_links=3).unwrapped.reset(options={"q": masked})
    with pytest.raises(ValueError) as info:
        env.reset(options={"q": [0.0] * (n - 1) + ["x"]})
    assert len(str(info.value)) < 1000
