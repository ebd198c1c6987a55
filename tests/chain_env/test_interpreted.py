"""The interpreted kernels (chain_env._twins) give the compiled ones' results bit for bit.

Every env kind, both action modes, both schedules, every reward type, fixed and random
targets and starts, resets with seeds and options, the vector env in every autoreset mode
(with a target sampler, reset masks and a time limit), and a switch from interpreted to
compiled in the middle of an episode.
"""

from __future__ import annotations

import itertools
import math
import struct
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from numba import njit

from chain_env import _libm, _twins
from chain_env._libm import log1p
from chain_env._switch import bound
from chain_env.envs.goal import NLinkChainGoalEnv
from chain_env.envs.nlink_chain import NLinkChainEnv
from chain_env.envs.vector import NLinkChainVectorEnv
from chain_env.reward import REWARD_TYPES, _log_scale, compute_reward, log_scale

MODES = (("joints", "ccd"), ("cyclic", "ccd"), ("cyclic", "iccd"))


def bits(value: Any) -> Any:
    """A value's exact bits (floats by their IEEE bits, arrays by bytes, dicts by entry)."""
    if isinstance(value, dict):
        return {key: bits(item) for key, item in value.items()}
    if isinstance(value, (tuple, list)):
        return [bits(item) for item in value]
    if isinstance(value, np.ndarray) and value.dtype == object:  # final_obs, final_info
        return ("object", value.shape, [bits(item) for item in value.ravel()])
    if isinstance(value, np.ndarray):
        return (value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, float):
        return ("float", struct.pack("<d", value))
    return (type(value).__name__, value)


def single_run(make: Callable[[], gym.Env], steps: int, switch_at: int | None = None) -> list:
    """Records of an env's resets and steps (seeded actions), compiled or interpreted."""
    env = make()
    rng = np.random.default_rng(7)
    records = [bits(env.reset(seed=3))]
    for k in range(steps):
        if switch_at is not None and k == switch_at:
            records.append("switch")
            return records + _continue(env, rng, steps - k, k)
        records += _steps(env, rng, 1, k)
    return records


def _continue(env: gym.Env, rng: np.random.Generator, steps: int, first: int) -> list:
    with bound("compiled"):
        return _steps(env, rng, steps, first)


def _steps(env: gym.Env, rng: np.random.Generator, steps: int, first: int) -> list:
    records = []
    for k in range(first, first + steps):
        dtype = np.float32 if k % 2 else np.float64
        action = rng.uniform(-1.2, 1.2, env.action_space.shape).astype(dtype)
        out = env.step(action)
        records.append(bits(out))
        if out[2] or out[3]:
            options = {"q": rng.uniform(-3, 3, env.unwrapped._n)} if k % 3 == 0 else None
            records.append(bits(env.reset(seed=k if k % 2 else None, options=options)))
    return records


def both(run: Callable[[], list]) -> tuple[list, list]:
    with bound("compiled"):
        compiled = run()
    with bound("interpreted"):
        interpreted = run()
    return compiled, interpreted


@pytest.mark.parametrize(("mode", "schedule"), MODES)
@pytest.mark.parametrize("reward_type", REWARD_TYPES)
@pytest.mark.parametrize(("target", "start"), [("random", "straight"), ("point2", "random")])
def test_single_env_interpreted_equals_compiled(mode, schedule, reward_type, target, start):
    kwargs = {"n_links": 6, "action_mode": mode, "schedule": schedule, "max_cycles": 25}
    kwargs |= {"reward_type": reward_type, "target": target, "start": start}
    compiled, interpreted = both(lambda: single_run(lambda: NLinkChainEnv(**kwargs), 120))
    assert interpreted == compiled


@pytest.mark.parametrize(("mode", "schedule"), MODES)
def test_goal_env_and_compute_reward_interpreted_equal_compiled(mode, schedule):
    kwargs = {"n_links": 5, "action_mode": mode, "schedule": schedule, "max_cycles": 20}

    def run() -> list:
        records = single_run(lambda: NLinkChainGoalEnv(**kwargs), 60)
        errors = np.random.default_rng(0).uniform(0.0, 12.0, (7, 9))
        errors[0, :3] = (0.0, 0.01, 10.0)
        for reward_type in REWARD_TYPES:
            records.append(bits(compute_reward(errors, 5.0, 0.01, reward_type)))
        return records

    compiled, interpreted = both(run)
    assert interpreted == compiled


def test_hard_cases_interpreted_equal_compiled():
    """Angles beyond the 3-part reduction (the C library's sin/cos), an error of exactly 0
    (the hypot path of the norm), a zero pivot lever (the CCD rows' ``size == 0`` branch)."""
    n = 4

    def run() -> list:
        records = []
        for mode, schedule in MODES:
            env = NLinkChainEnv(n_links=n, action_mode=mode, schedule=schedule, max_cycles=9)
            records.append(bits(env.reset(seed=0, options={"q": [3.0e6, -2.5e7, 1e6, 0.5]})))
            records += _steps(env, np.random.default_rng(1), 8, 0)
            records.append(bits(env.reset(options={"q": np.zeros(n), "target": (4.0, 0.0)})))
            records += _steps(env, np.random.default_rng(2), 3, 0)
        return records

    compiled, interpreted = both(run)
    assert interpreted == compiled


def vector_run(kwargs: dict[str, Any], steps: int, switch_at: int | None = None) -> list:
    envs = NLinkChainVectorEnv(5, **kwargs)
    rng = np.random.default_rng(11)
    records = [bits(envs.reset(seed=[1, 2, 3, 4, 5]))]
    for k in range(steps):
        if switch_at is not None and k == switch_at:
            with bound("compiled"):
                return [*records, "switch", *_vector_steps(envs, rng, steps - k, k)]
        records += _vector_steps(envs, rng, 1, k)
    return records


def _vector_steps(envs: NLinkChainVectorEnv, rng: np.random.Generator, steps: int, first=0):
    records = []
    for k in range(first, first + steps):
        dtype = np.float32 if k % 2 else np.float64
        records.append(
            bits(envs.step(rng.uniform(-1.2, 1.2, envs.action_space.shape).astype(dtype)))
        )
        if k % 17 == 5:  # resets with options and a mask, mid-run
            mask = np.array([True, False, True, False, True])
            q = rng.uniform(-3, 3, (5, envs.unwrapped._n))
            records.append(bits(envs.reset(options={"reset_mask": mask, "q": q})))
        if k % 23 == 11:
            records.append(bits(envs.reset(seed=k, options={"target": (0.5, -0.5)})))
    return records


AUTORESETS = tuple(gym.vector.AutoresetMode)


@pytest.mark.parametrize(("mode", "schedule"), MODES)
@pytest.mark.parametrize("autoreset", AUTORESETS, ids=lambda a: a.name)
@pytest.mark.parametrize("reward_type", REWARD_TYPES)
def test_vector_env_interpreted_equals_compiled(mode, schedule, autoreset, reward_type):
    kwargs = {"n_links": 6, "action_mode": mode, "schedule": schedule, "max_cycles": 13}
    kwargs |= {"autoreset_mode": autoreset, "reward_type": reward_type, "start": "random"}
    kwargs |= {"max_episode_steps": 29}
    compiled, interpreted = both(lambda: vector_run(kwargs, 80))
    assert interpreted == compiled


@pytest.mark.parametrize("autoreset", AUTORESETS, ids=lambda a: a.name)
def test_vector_env_with_a_target_sampler_interpreted_equals_compiled(autoreset):
    def sampler(rng, end, lengths):
        return None if rng.random() < 0.3 else end * 0.5

    def run() -> list:
        envs = NLinkChainVectorEnv(
            5, n_links=5, action_mode="cyclic", max_cycles=6, autoreset_mode=autoreset
        )
        envs.set_target_sampler(sampler)
        rng = np.random.default_rng(5)
        records = [bits(envs.reset(seed=0))]
        return records + _vector_steps(envs, rng, 40)

    compiled, interpreted = both(run)
    assert interpreted == compiled


@pytest.mark.parametrize(("mode", "schedule"), MODES)
def test_a_switch_mid_episode_changes_nothing(mode, schedule):
    kwargs = {"n_links": 6, "action_mode": mode, "schedule": schedule, "max_cycles": 40}
    with bound("compiled"):
        reference = single_run(lambda: NLinkChainEnv(**kwargs), 60)
    with bound("interpreted"):
        switched = single_run(lambda: NLinkChainEnv(**kwargs), 60, switch_at=17)
    assert "switch" in switched
    assert [r for r in switched if r != "switch"] == reference
    vector_kwargs = {**kwargs, "max_cycles": 9, "autoreset_mode": AUTORESETS[1]}
    with bound("compiled"):
        reference = vector_run(vector_kwargs, 40)
    with bound("interpreted"):
        switched = vector_run(vector_kwargs, 40, switch_at=21)
    assert [r for r in switched if r != "switch"] == reference


SPECIAL = [0.0, -0.0, 1e-300, -1e-300, 5e-324, 0.5, -0.5, 0.625, 1.0, -1.0, 2.0, 1e6, -1e6]
SPECIAL += [1e6 + 1, 3e9, 1e300, -1e300, math.inf, -math.inf, math.nan, math.pi / 4, 19.99]
SPECIAL += [0.4142136573791504, 0.292893648147583, -0.292893648147583, -0.9999999, 1e16]


def scalar_inputs() -> list[float]:
    rng = np.random.default_rng(0)
    spread = np.concatenate(
        [rng.uniform(-10, 10, 400), 10.0 ** rng.uniform(-20, 20, 300), rng.normal(0, 1e7, 100)]
    )
    return SPECIAL + spread.tolist() + (-spread).tolist()


@njit(cache=False, error_model="numpy")  # as every kernel: log1p(-1) divides by 0
def compiled_log1p(x: float) -> float:
    """A compiled caller of ``log1p``, which compiles only inlined into one."""
    return log1p(x)


@pytest.mark.parametrize("name", ["sincos", "sincos_checked", "tanh", "log1p", "clip", "norm"])
def test_each_elementary_function_interpreted_equals_compiled(name):
    function = getattr(_libm, name)
    compiled = compiled_log1p if name == "log1p" else function
    xs = scalar_inputs()
    arity = {"clip": 3, "norm": 2}.get(name, 1)
    if arity == 1:
        cases = [(x,) for x in xs]
    elif arity == 2:
        cases = [*list(zip(xs, reversed(xs), strict=True)), (1e-200, 1e-200), (1e200, 3e200)]
    else:
        cases = [(x, -1.0, 1.0) for x in xs] + [(x, -2.0, 2.0) for x in xs[:50]]
    twin = _twins.entry(function)
    assert bits([twin(*case) for case in cases]) == bits([compiled(*case) for case in cases])


def test_log_scale_is_the_compiled_kernel_bit_for_bit():
    cases = itertools.product([1e-9, 0.3, 1.0, 10.0, 1e5, 1e9], [1e-12, 1e-3, 0.01, 1.0, 1e9])
    for total, eps in cases:
        assert bits(log_scale(total, eps)) == bits(_log_scale(total, eps))


@pytest.mark.parametrize(("mode", "schedule"), MODES)
def test_other_lengths_steps_and_limits_interpreted_equal_compiled(mode, schedule):
    """Uneven links, a large step and a wide success radius: many ends and resets."""
    kwargs = {"n_links": 6, "action_mode": mode, "schedule": schedule, "max_cycles": 30}
    kwargs |= {"link_lengths": (0.5, 2.0, 1.0, 3.0, 0.25, 1.5), "max_step_deg": 90.0}
    kwargs |= {"error_limit": 0.8, "start": "random"}
    compiled, interpreted = both(lambda: single_run(lambda: NLinkChainEnv(**kwargs), 150))
    assert interpreted == compiled
    vector = {**kwargs, "autoreset_mode": AUTORESETS[2]}
    compiled, interpreted = both(lambda: vector_run(vector, 60))
    assert interpreted == compiled
