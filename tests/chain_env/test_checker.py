"""``EnvChecker``: Gymnasium's passive checker stays on, and a refused first reset harms nothing."""

from __future__ import annotations

import pickle
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import chain_env
from chain_env.envs.checker import EnvChecker
from chain_env.envs.nlink_chain import NLinkChainEnv


def _checker(env: gym.Env) -> EnvChecker:
    while not isinstance(env, EnvChecker):
        env = env.env  # type: ignore[attr-defined]
    return env


@pytest.mark.parametrize("env_id", chain_env.ENV_IDS)
def test_a_refused_first_reset_leaves_the_env_usable(env_id: str) -> None:
    # The audit's case: the first reset is refused (target out of reach); then reset and step
    # work as usual, and the chain moves once per step.
    env = gym.make(env_id, n_links=3, max_cycles=50)
    with pytest.raises(ValueError, match="outside the reachable region"):
        env.reset(options={"target": (9.0, 0.0)})
    assert not _checker(env).checked_reset  # the refused reset was not the checked one
    env.reset(seed=0)
    assert _checker(env).checked_reset
    for cycles in (1, 2):
        *_, info = env.step(np.full(3, 0.5, np.float32))
        assert info["cycles"] == cycles
    # Same result as an env whose first reset was not refused.
    fresh = gym.make(env_id, n_links=3, max_cycles=50)
    fresh.reset(seed=0)
    fresh.step(np.full(3, 0.5, np.float32))
    *_, fresh_info = fresh.step(np.full(3, 0.5, np.float32))
    np.testing.assert_array_equal(info["end_point"], fresh_info["end_point"])


def test_a_refused_first_step_leaves_the_env_usable() -> None:
    env = gym.make("NLinkChain-v0", n_links=3)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0, 0.0], np.float32))
    assert env.step(np.zeros(3, np.float32))[4]["cycles"] == 1


class _BadObservationEnv(NLinkChainEnv):
    """Returns an observation outside its space: the checker must still say so."""

    def reset(self, **kwargs: Any) -> Any:
        obs, info = super().reset(**kwargs)
        return obs * 10.0, info


def test_the_checks_still_run() -> None:
    # Gymnasium's own checks run on the first reset that returns (a warning for this env).
    env = EnvChecker(_BadObservationEnv(n_links=2))
    with pytest.warns(UserWarning, match="not within the observation space"):
        env.reset(seed=0)


def test_make_from_the_spec_and_pickle_rebuild_the_same_stack() -> None:
    env = gym.make("NLinkChain-v0", n_links=4, action_mode="cyclic")
    assert str(env) == "<OrderEnforcing<EnvChecker<NLinkChainEnv<NLinkChain-v0>>>>"
    again = gym.make(env.spec)
    assert str(again) == str(env) and again.spec == env.spec
    assert again.unwrapped.config == env.unwrapped.config
    copy = pickle.loads(pickle.dumps(env))
    assert str(copy) == str(env)
