"""Generic API tests, parametrised over every registered id in ``chain_env.ENV_IDS``.

A new id picks these up by being added to ``ENV_IDS``; ``CONFIGS`` lists the keyword sets each
id is tried with (ids without an entry run on their defaults).
"""

from __future__ import annotations

import copy
import pickle
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env

import chain_env

CONFIGS: dict[str, list[dict[str, Any]]] = {
    "NLinkChain-v0": [
        {"n_links": 1},
        {"n_links": 3},
        {"n_links": 10},
        {"n_links": 10, "action_mode": "cyclic"},
        {"n_links": 7, "action_mode": "cyclic", "schedule": "iccd", "start": "random"},
        {"n_links": 25, "reward_type": "sparse", "link_lengths": 0.3},
        {"n_links": 4, "reward_type": "dense", "target": "point3", "max_step_deg": 100.0},
    ],
}
CASES = [
    pytest.param(env_id, kwargs, id=f"{env_id}-{i}")
    for env_id in chain_env.ENV_IDS
    for i, kwargs in enumerate(CONFIGS.get(env_id, [{}]))
]
# Episodes that end often (big error limit, small cap), so that rollouts cross resets.
SHORT_EPISODES: dict[str, dict[str, Any]] = {
    "NLinkChain-v0": {"n_links": 2, "error_limit": 0.3, "max_cycles": 40, "max_step_deg": 45.0},
}
SHORT_CASES = [
    pytest.param(env_id, {**kwargs, **SHORT_EPISODES.get(env_id, {})}, id=f"{env_id}-short-{i}")
    for env_id in chain_env.ENV_IDS
    for i, kwargs in enumerate([*CONFIGS.get(env_id, [{}])[:1], {"action_mode": "cyclic"}])
]

# check_env warnings that do not point at a defect of the environment.
GYM_WARNING_WHITELIST: tuple[str, ...] = ()
SB3_WARNING_WHITELIST: tuple[str, ...] = ()


def _unexpected(caught: list[warnings.WarningMessage], whitelist: tuple[str, ...]) -> list[str]:
    messages = [str(w.message) for w in caught]
    return [m for m in messages if not any(allowed in m for allowed in whitelist)]


def _same(a: Any, b: Any) -> bool:
    """Exact equality of nested observations/infos (arrays bit for bit, dtypes included)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return (
            type(a) is type(b) and len(a) == len(b) and all(map(_same, a, b))  # type: ignore[arg-type]
        )
    if isinstance(a, np.ndarray):
        return (
            isinstance(b, np.ndarray)
            and a.dtype == b.dtype
            and a.shape == b.shape
            and a.tobytes() == b.tobytes()
        )
    return type(a) is type(b) and a == b


def _rollout(env: gym.Env, seed: int, n_steps: int) -> list[tuple[Any, ...]]:
    env.action_space.seed(seed)
    out: list[tuple[Any, ...]] = [env.reset(seed=seed)]
    for _ in range(n_steps):
        step = env.step(env.action_space.sample())
        out.append(step)
        if step[2] or step[3]:
            out.append(env.reset())
    return out


@pytest.mark.parametrize(("env_id", "kwargs"), CASES)
def test_gymnasium_check_env(env_id: str, kwargs: dict[str, Any]) -> None:
    env = gym.make(env_id, **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert _unexpected(caught, GYM_WARNING_WHITELIST) == []
    env.close()


@pytest.mark.parametrize(("env_id", "kwargs"), CASES)
def test_sb3_check_env(env_id: str, kwargs: dict[str, Any]) -> None:
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make(env_id, **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_checker.check_env(env.unwrapped, warn=True)
    assert _unexpected(caught, SB3_WARNING_WHITELIST) == []
    env.close()


@pytest.mark.parametrize(("env_id", "kwargs"), CASES + SHORT_CASES)
def test_seeded_determinism_bit_for_bit(env_id: str, kwargs: dict[str, Any]) -> None:
    first = _rollout(gym.make(env_id, **kwargs), seed=123, n_steps=300)
    second = _rollout(gym.make(env_id, **kwargs), seed=123, n_steps=300)
    assert len(first) == len(second)
    for a, b in zip(first, second, strict=True):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            assert _same(x, y), (x, y)


@pytest.mark.parametrize(("env_id", "kwargs"), CASES)
def test_different_seeds_differ_and_unseeded_reset_continues(
    env_id: str, kwargs: dict[str, Any]
) -> None:
    env = gym.make(env_id, **kwargs)
    obs_a, _ = env.reset(seed=1)
    obs_b, _ = env.reset(seed=2)
    obs_c, _ = env.reset()
    obs_a2, _ = env.reset(seed=1)
    assert _same(obs_a, obs_a2)
    random_episode = kwargs.get("target", "random") == "random" or kwargs.get("start") == "random"
    if random_episode:
        assert not _same(obs_a, obs_b)
        assert not _same(obs_b, obs_c)


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
@pytest.mark.parametrize(("env_id", "kwargs"), CASES + SHORT_CASES)
def test_copy_mid_episode_continues_identically(
    env_id: str, kwargs: dict[str, Any], how: str
) -> None:
    env = gym.make(env_id, **kwargs).unwrapped
    env.reset(seed=5)
    env.action_space.seed(5)
    for _ in range(37):
        if any(env.step(env.action_space.sample())[2:4]):
            env.reset()
    twin = pickle.loads(pickle.dumps(env)) if how == "pickle" else copy.deepcopy(env)
    actions = [env.action_space.sample() for _ in range(150)]
    for action in actions:
        a = env.step(action)
        b = twin.step(action.copy())
        for x, y in zip(a, b, strict=True):
            assert _same(x, y)
        if a[2] or a[3]:
            assert _same(env.reset(), twin.reset())  # the RNG was copied too
    # The copy is independent: stepping one leaves the other alone.
    before = pickle.dumps(twin.np_random.bit_generator.state)
    env.step(actions[0])
    assert pickle.dumps(twin.np_random.bit_generator.state) == before


@pytest.mark.parametrize(("env_id", "kwargs"), CASES + SHORT_CASES)
def test_long_random_rollouts_stay_in_space_and_finite(env_id: str, kwargs: dict[str, Any]) -> None:
    env = gym.make(env_id, **kwargs)
    space = env.observation_space
    env.action_space.seed(0)
    obs, info = env.reset(seed=0)
    assert obs in space
    episodes = 0
    rng = np.random.default_rng(0)
    for _ in range(3000):
        # Twice the action bounds, to exercise clipping as well.
        action = (2.0 * env.action_space.sample()).astype(np.float32)
        if rng.random() < 0.05:
            action = np.zeros_like(action)
        obs, reward, terminated, truncated, info = env.step(action)
        assert obs in space, obs
        parts = obs.values() if isinstance(obs, dict) else [obs]
        assert all(np.isfinite(part).all() for part in parts)
        assert type(reward) is float and np.isfinite(reward)
        assert type(terminated) is bool and type(truncated) is bool
        assert not (terminated and truncated)
        assert info["is_success"] is terminated
        if terminated or truncated:
            episodes += 1
            obs, info = env.reset()
            assert obs in space
    if env_id in SHORT_EPISODES and kwargs.get("max_cycles") == 40:
        assert episodes >= 3000 // 40


@pytest.mark.parametrize("env_id", chain_env.ENV_IDS)
def test_step_before_reset_raises(env_id: str) -> None:
    with pytest.raises(ResetNeeded):
        gym.make(env_id).step(gym.make(env_id).action_space.sample())
    raw = gym.make(env_id).unwrapped
    with pytest.raises(ResetNeeded):
        raw.step(raw.action_space.sample())


@pytest.mark.parametrize("env_id", chain_env.ENV_IDS)
def test_both_make_forms_and_close_twice(env_id: str) -> None:
    a = gym.make(env_id)
    b = gym.make(f"chain_env:{env_id}")
    assert type(a.unwrapped) is type(b.unwrapped)
    assert a.spec is not None and a.spec.id == env_id
    assert _same(a.reset(seed=3), b.reset(seed=3))
    a.close()
    a.close()


@pytest.mark.parametrize("env_id", chain_env.ENV_IDS)
def test_rgb_array_frame(env_id: str) -> None:
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert isinstance(frame, np.ndarray)
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.min() < frame.max()
    env.close()


def _torchrl_make(env_id: str, frame_skip: int = 4, **kwargs: Any) -> tuple[Any, int]:
    """TorchRL's ``GymEnv._build_env`` rule (torchrl/envs/libs/gym.py), without torchrl.

    It passes ``frameskip=`` and drops it only on a TypeError whose message holds
    ``"unexpected keyword argument 'frameskip'"`` (``ACCEPTED_TYPE_ERRORS``); any other error
    goes up. Returns ``(env, the frame skip its wrapper applies)``.
    """
    kwargs["frameskip"] = frame_skip
    try:
        return gym.make(env_id, disable_env_checker=True, **kwargs), 1
    except TypeError as err:
        if "unexpected keyword argument 'frameskip'" not in str(err):
            raise
        skip = kwargs.pop("frameskip")
        return gym.make(env_id, disable_env_checker=True, **kwargs), skip


@pytest.mark.parametrize(
    "env_id",
    ["NLinkChain-v0", "NLinkChainGoal-v0", *chain_env.SUITE_IDS[:2], chain_env.GOAL_SUITE_IDS[0]],
)
def test_torchrl_frameskip_rule_builds_every_env(env_id: str) -> None:
    env, skip = _torchrl_make(env_id, render_mode="rgb_array")
    assert skip == 4  # the wrapper repeats actions, the env never saw frameskip
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()


@pytest.mark.parametrize(
    "build",
    [
        lambda: gym.make("NLinkChain-v0", frameskip=4),
        lambda: gym.make("NLinkChain-n10-joints-v0", frameskip=4),
        lambda: gym.make("NLinkChainGoal-n10-joints-v0", frameskip=4),
        lambda: gym.make_vec(
            "NLinkChain-n10-joints-v0", 2, vectorization_mode="vector_entry_point", frameskip=4
        ),
        lambda: chain_env.NLinkChainEnv(frameskip=4),
        lambda: chain_env.NLinkChainGoalEnv(frameskip=4),
        lambda: chain_env.NLinkChainVectorEnv(2, frameskip=4),
    ],
    ids=["make", "make-suite", "make-goal-suite", "make_vec", "env", "goal-env", "vector-env"],
)
def test_unknown_keyword_is_a_type_error_in_pythons_words(build: Any) -> None:
    with pytest.raises(
        TypeError, match=r"__init__\(\) got an unexpected keyword argument 'frameskip'"
    ):
        build()


def test_bad_values_stay_value_errors() -> None:
    with pytest.raises(ValueError, match="n_links") as info:
        gym.make("NLinkChain-v0", n_links=0)
    assert not isinstance(info.value, TypeError)
    with pytest.raises(ValueError, match="action_mode"):
        chain_env.NLinkChainVectorEnv(2, action_mode="both")
