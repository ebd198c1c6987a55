"""``ChainConfig``: one validated settings object for every environment and ``solve``."""

from __future__ import annotations

import dataclasses
import pickle
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import chain_env  # noqa: F401  (registers the ids)
from chain_env.config import ChainConfig, settings_names
from chain_env.constants import DEFAULT_ERROR_LIMIT, MAX_CYCLES_PER_LINK
from chain_env.envs.goal import NLinkChainGoalEnv
from chain_env.envs.nlink_chain import NLinkChainEnv
from chain_env.envs.vector import NLinkChainVectorEnv

BAD_SETTINGS: list[tuple[dict[str, Any], str]] = [
    ({"n_links": 0}, "n_links"),
    ({"n_links": True}, "n_links"),
    ({"n_links": 2.0}, "n_links"),
    ({"link_lengths": [1.0, -1.0]}, "link_lengths"),
    ({"link_lengths": [1.0, 2.0, 3.0]}, "link_lengths"),
    ({"max_step_deg": 0.0}, "max_step_deg"),
    ({"max_step_deg": float("nan")}, "max_step_deg"),
    ({"max_step_deg": True}, "max_step_deg"),
    ({"error_limit": -0.01}, "error_limit"),
    ({"max_cycles": 0}, "max_cycles"),
    ({"max_cycles": 5.0}, "max_cycles"),
    ({"max_cycles": False}, "max_cycles"),
    ({"target": "point4"}, "target"),
    ({"target": (9.0, 0.0)}, "target"),
    ({"start": "bent"}, "start"),
    ({"action_mode": "torque"}, "action_mode"),
    ({"schedule": "fabrik"}, "schedule"),
    ({"reward_type": "shaped"}, "reward_type"),
    # What float64 / int64 cannot carry (the audit's cases).
    ({"error_limit": 1e-310}, "error_limit"),
    ({"link_lengths": 1e154}, "link_lengths"),
    ({"max_cycles": 2**63}, "max_cycles"),
    ({"max_cycles": 10**12 + 1}, "max_cycles"),
    ({"max_step_deg": 1e-17}, "max_step_deg"),
    ({"max_step_deg": 361.0}, "max_step_deg"),
    ({"max_step_deg": 10**400}, "max_step_deg"),
    ({"n_links": 10**6}, "n_links"),
]


def test_defaults_and_derived_values() -> None:
    config = ChainConfig()
    assert config.n_links == 10 and config.error_limit == DEFAULT_ERROR_LIMIT
    assert config.max_cycles is None
    assert config.cycle_cap == MAX_CYCLES_PER_LINK * 10
    assert config.total_length == 10.0
    np.testing.assert_array_equal(config.lengths, np.ones(10))
    assert not config.lengths.flags.writeable
    assert config.fixed_target is None and not config.random_start and not config.cyclic
    point = ChainConfig(n_links=4, target="point3", start="random", action_mode="cyclic")
    np.testing.assert_array_equal(point.fixed_target, [-2.0, 2.0])
    assert point.random_start and point.cyclic


def test_fields_are_normalised_and_hashable() -> None:
    a = ChainConfig(n_links=np.int64(3), link_lengths=[1, 2, 3], target=np.array([1.0, 1.0]))
    assert a.n_links == 3 and type(a.n_links) is int
    assert a.link_lengths == (1.0, 2.0, 3.0)
    assert a.target == (1.0, 1.0)
    b = ChainConfig(n_links=3, link_lengths=(1.0, 2.0, 3.0), target=(1.0, 1.0))
    assert a == b and hash(a) == hash(b)
    assert ChainConfig(n_links=3, link_lengths=2).link_lengths == 2.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.n_links = 4  # type: ignore[misc]


def test_replace_derives_again() -> None:
    config = ChainConfig(n_links=5, link_lengths=0.5)
    longer = config.replace(n_links=20)
    # One length for all stays one length; the default cap follows n.
    assert longer.total_length == 10.0 and longer.cycle_cap == 200_000
    with pytest.raises(ValueError, match="link_lengths"):
        ChainConfig(n_links=3, link_lengths=(1.0, 1.0, 1.0)).replace(n_links=4)


@pytest.mark.parametrize(("settings", "name"), BAD_SETTINGS)
def test_every_env_and_solve_reject_the_same_settings(settings: dict[str, Any], name: str) -> None:
    # One validator: the config, the single env, the goal env and the vector env all refuse
    # a bad setting with the same ValueError (naming it); solve refuses the chain settings.
    full = {"n_links": 2, **settings}
    makers = [
        lambda: ChainConfig(**full),
        lambda: NLinkChainEnv(**full),
        lambda: NLinkChainGoalEnv(**full),
        lambda: NLinkChainVectorEnv(2, **full),
        lambda: gym.make("NLinkChain-v0", **full),
    ]
    messages = set()
    for make in makers:
        with pytest.raises(ValueError, match=name) as info:
            make()
        messages.add(str(info.value))
    assert len(messages) == 1, messages
    if name in ("n_links", "link_lengths", "max_step_deg", "error_limit", "max_cycles"):
        from baselines import solve

        chain = {"n_links": 2, "max_step_deg": 10.0, **settings}
        with pytest.raises(ValueError, match=name) as info:
            solve("ccd", target=(1.0, 1.0), **chain)
        assert str(info.value) in messages


def test_unknown_setting_is_named() -> None:
    # A TypeError in Python's words (issue 18, item 14), still a ValueError for the refusals.
    with pytest.raises(TypeError, match="unexpected keyword argument 'n_link'") as info:
        gym.make("NLinkChain-v0", n_link=3)
    assert isinstance(info.value, ValueError)
    with pytest.raises(TypeError, match=r"argument 'a' \(and 'n_link'\); the settings are"):
        ChainConfig.from_settings(None, n_link=3, a=1)
    with pytest.raises(ValueError, match="config must be a ChainConfig"):
        NLinkChainEnv(5)  # type: ignore[arg-type]


def test_suspicious_settings_warn_at_the_callers_line() -> None:
    for settings, words in [
        ({"max_step_deg": 200.0}, "exceeds 180"),
        ({"error_limit": 5.0}, "not below the total length"),
        ({"schedule": "iccd"}, "no effect"),
    ]:
        with pytest.warns(UserWarning, match=words) as record:
            NLinkChainEnv(n_links=3, **settings)
        assert record[0].filename == __file__


def test_config_and_settings_build_the_same_env() -> None:
    config = ChainConfig(n_links=4, max_step_deg=5.0, action_mode="cyclic", schedule="iccd")
    by_config = gym.make("NLinkChain-v0", config=config).unwrapped
    by_kwargs = gym.make("NLinkChain-v0", **config.as_kwargs()).unwrapped
    assert by_config.config == by_kwargs.config == config
    mixed = gym.make("NLinkChain-v0", config=config, n_links=6).unwrapped
    assert mixed.config == config.replace(n_links=6)
    assert mixed.max_cycles == 60_000
    obs_a, _ = by_config.reset(seed=3)
    obs_b, _ = by_kwargs.reset(seed=3)
    np.testing.assert_array_equal(obs_a, obs_b)
    vec = gym.make_vec("NLinkChain-v0", num_envs=2, config=config)
    assert vec.unwrapped.config == config


def test_goal_env_defaults_to_the_sparse_reward_unless_chosen() -> None:
    assert NLinkChainGoalEnv(n_links=3).reward_type == "sparse"
    assert NLinkChainGoalEnv(n_links=3, reward_type="log").reward_type == "log"
    # A config is taken as given: its reward type is the caller's choice.
    assert NLinkChainGoalEnv(ChainConfig(n_links=3)).reward_type == "log"


def test_pickle_and_settings_names() -> None:
    config = ChainConfig(n_links=3, target=(1.0, 2.0), link_lengths=[1.0, 2.0, 1.5])
    copy = pickle.loads(pickle.dumps(config))
    assert copy == config
    np.testing.assert_array_equal(copy.lengths, config.lengths)
    assert settings_names()[0] == "n_links" and "reward_type" in settings_names()
    assert list(config.as_kwargs()) == list(settings_names())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert ChainConfig(**config.as_kwargs()) == config
