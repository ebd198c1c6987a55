"""The native vector env's ``get_attr`` / ``call`` / ``set_attr``, against ``SyncVectorEnv``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import chain_env  # noqa: F401  (registers the ids)
from chain_env.envs.vector import PER_ENV_ATTRIBUTES

KWARGS = {"n_links": 4, "action_mode": "cyclic", "start": "random", "render_mode": "rgb_array"}


def _pair() -> tuple[gym.vector.VectorEnv, gym.vector.VectorEnv]:
    native = gym.make_vec("NLinkChain-v0", num_envs=3, **KWARGS)
    sync = gym.make_vec("NLinkChain-v0", num_envs=3, vectorization_mode="sync", **KWARGS)
    for envs in (native, sync):
        envs.reset(seed=5)
        envs.step(np.full((3, 1), 0.5, np.float32))
    return native, sync


SHARED = [
    "n_links",
    "link_lengths",
    "max_cycles",
    "max_step",
    "action_mode",
    "schedule",
    "reward_type",
]


@pytest.mark.parametrize(
    "name",
    [*PER_ENV_ATTRIBUTES, *SHARED, "config", "render_mode", "observation_space", "action_space"],
)
def test_get_attr_matches_sync_vector_env(name: str) -> None:
    native, sync = _pair()
    ours, theirs = native.get_attr(name), sync.get_attr(name)
    assert isinstance(ours, tuple) and len(ours) == 3
    for a, b in zip(ours, theirs, strict=True):
        if isinstance(b, np.ndarray):
            np.testing.assert_array_equal(a, b)
        else:
            assert a == b and type(a) is type(b)


def test_np_random_is_each_sub_envs_own_generator() -> None:
    native, sync = _pair()
    ours, theirs = native.get_attr("np_random"), sync.get_attr("np_random")
    for a, b in zip(ours, theirs, strict=True):
        assert a.bit_generator.state == b.bit_generator.state


def test_call_render_gives_one_frame_per_sub_env() -> None:
    native, sync = _pair()
    frames, expected = native.call("render"), sync.call("render")
    assert len(frames) == 3
    for a, b in zip(frames, expected, strict=True):
        np.testing.assert_array_equal(a, b)
    # An attribute that is not a method: its values, as SyncVectorEnv gives them.
    assert native.call("n_links") == sync.call("n_links") == (4, 4, 4)


def test_call_and_set_attr_refuse_what_a_batched_env_cannot_do() -> None:
    native, _ = _pair()
    with pytest.raises(AttributeError, match="cannot call 'step' per sub-env"):
        native.call("step", np.zeros(1))
    with pytest.raises(AttributeError, match="'bogus'"):
        native.get_attr("bogus")
    with pytest.raises(ValueError, match="got 2 values for 'max_cycles'"):
        native.set_attr("max_cycles", [1, 2])
    with pytest.raises(ValueError, match="cannot set 'max_cycles'"):
        native.set_attr("max_cycles", 5)
    assert native.get_attr("max_cycles") == (40_000,) * 3  # nothing changed
