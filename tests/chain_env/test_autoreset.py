"""The vector env's compiled resets: NumPy's draws bit for bit, short episodes against single envs.

The vector env draws each reset's target and start angles inside the compiled step, from each
sub-env's own ``np.random.Generator`` (through its bit generator's C ``next_double``). These
tests pin that the draws are NumPy's (``task.sample_targets`` / ``task.sample_angles``), that
the generators are left where NumPy's own draws leave them, and that sub-env ``k`` equals a
single env seeded ``seed + k`` over many episode boundaries in every autoreset mode, on the
compiled path and on the Python one it falls back to (a target sampler, an unknown generator).
"""

from __future__ import annotations

import copy
import pickle
import subprocess
import sys
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from chain_env import _state, _step, task
from chain_env.envs.nlink_chain import NLinkChainEnv
from chain_env.envs.vector import NLinkChainVectorEnv
from chain_env.kinematics import forward_kinematics, reach_limits
from tests.chain_env.test_vector import assert_same, mixed_actions

# Short episodes (max_cycles 3-7) that also terminate (large error limits, a policy that mostly
# solves the task), over random and fixed targets, random and straight starts, both modes.
SHORT_CONFIGS: list[dict[str, Any]] = [
    {"n_links": 4, "max_cycles": 5, "error_limit": 0.6, "max_step_deg": 30.0},
    {"n_links": 5, "max_cycles": 7, "start": "random", "error_limit": 0.8, "max_step_deg": 30.0},
    {
        "n_links": 3,
        "link_lengths": [0.7, 2.3, 0.4],  # r_min = 0.8: the annulus has a hole
        "action_mode": "cyclic",
        "max_cycles": 6,
        "error_limit": 0.5,
        "max_step_deg": 40.0,
        "start": "random",
    },
    {
        "n_links": 6,
        "action_mode": "cyclic",
        "schedule": "iccd",
        "max_cycles": 7,
        "error_limit": 1.0,
        "max_step_deg": 35.0,
        "reward_type": "dense",
    },
    {
        "n_links": 4,
        "target": (1.5, 2.0),
        "max_cycles": 4,
        "error_limit": 1.0,
        "max_step_deg": 45.0,
        "start": "random",
    },
    {
        "n_links": 2,
        "action_mode": "cyclic",
        "target": "point2",
        "max_cycles": 3,
        "error_limit": 0.6,
        "max_step_deg": 60.0,
    },
    {"n_links": 1, "max_cycles": 3, "error_limit": 0.4, "max_step_deg": 60.0, "start": "random"},
]
MODES = [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP]


def curriculum(rng: np.random.Generator, end: np.ndarray, lengths: np.ndarray) -> Any:
    """A target sampler that draws from the env's generator: near the start, or keep the env's."""
    if rng.random() < 0.3:
        return None
    point = end + rng.uniform(-0.3, 0.3, 2)
    r_min, r_max = reach_limits(lengths)
    radius = float(np.hypot(*point))
    return point * (np.clip(radius, 1.01 * r_min, 0.99 * r_max) / radius)


class SamplerReset(gym.Wrapper):
    """The single-env meaning of ``set_target_sampler``: reset, redraw the target, reset again.

    The sampler is given the start's end point as the vector env computes it,
    ``forward_kinematics(q)`` (which may differ from the env's ``end_point`` in the last bits).
    """

    def __init__(self, env: NLinkChainEnv, sampler: Callable[..., Any]) -> None:
        super().__init__(env)
        self.sampler = sampler

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        raw = self.env.unwrapped
        end = forward_kinematics(raw.q, raw.link_lengths)[-1]
        target = self.sampler(raw.np_random, end, raw.link_lengths)
        if target is None:
            return obs, info
        return self.env.reset(options={"target": target, "q": raw.q})


def pair(
    kwargs: dict[str, Any], mode: AutoresetMode, num_envs: int, sampler: Any = None
) -> tuple[NLinkChainVectorEnv, SyncVectorEnv]:
    venv = NLinkChainVectorEnv(num_envs, autoreset_mode=mode, **kwargs)

    def make() -> gym.Env:
        env = NLinkChainEnv(**kwargs)
        return env if sampler is None else SamplerReset(env, sampler)

    if sampler is not None:
        venv.set_target_sampler(sampler)
    return venv, SyncVectorEnv([make for _ in range(num_envs)], autoreset_mode=mode)


def run_against_sync(
    venv: NLinkChainVectorEnv, sync: SyncVectorEnv, steps: int, seed: int
) -> tuple[int, int]:
    """Step both with the same actions; every output equal bit for bit. Returns the ends."""
    assert_same(venv.reset(seed=seed), sync.reset(seed=seed))
    rng = np.random.default_rng(seed)
    terminations = truncations = 0
    for _ in range(steps):
        actions = mixed_actions(rng, venv, p_random=0.4)
        ours = venv.step(actions)
        assert_same(ours, sync.step(actions))
        terminations += int(ours[2].sum())
        truncations += int(ours[3].sum())
    for ours, theirs in zip(
        venv.get_attr("np_random"), sync.get_attr("np_random"), strict=True
    ):  # the generators are where the single envs' are
        assert ours.random() == theirs.random()
    return terminations, truncations


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("kwargs", SHORT_CONFIGS)
def test_short_episodes_equal_single_envs(kwargs: dict[str, Any], mode: AutoresetMode) -> None:
    venv, sync = pair(kwargs, mode, num_envs=6)
    terminations, truncations = run_against_sync(venv, sync, steps=250, seed=21)
    # Many episode boundaries of both kinds (about 250 / max_cycles per sub-env).
    assert terminations >= 20 and truncations >= 20, (terminations, truncations)
    sync.close()


@pytest.mark.parametrize("kwargs", [SHORT_CONFIGS[0], SHORT_CONFIGS[5]])
def test_same_step_many_ends_equal_sync_and_outputs_stay_valid(kwargs: dict[str, Any]) -> None:
    """40 sub-envs: scattered ends, few and many at a time (the two final_obs paths), or all
    of them together (rows that are one run: the starts' vectorised stores); and every output
    is still what it was later on (the env reuses buffers only until it hands them out)."""
    venv, sync = pair(kwargs, AutoresetMode.SAME_STEP, num_envs=40)
    assert_same(venv.reset(seed=3), sync.reset(seed=3))
    rng = np.random.default_rng(3)
    kept = []
    counts = set()
    for _ in range(120):
        actions = mixed_actions(rng, venv, p_random=0.9)
        ours = venv.step(actions)
        assert_same(ours, sync.step(actions))
        kept.append((ours, copy.deepcopy(ours)))
        counts.add(int((ours[2] | ours[3]).sum()))
    if kwargs is SHORT_CONFIGS[5]:
        assert counts == {0, 40}
    else:
        assert any(0 < c <= 16 for c in counts) and any(16 < c < 40 for c in counts), counts
    for returned, snapshot in kept:
        assert_same(returned, snapshot)
    sync.close()


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("kwargs", [SHORT_CONFIGS[0], SHORT_CONFIGS[2], SHORT_CONFIGS[3]])
def test_target_sampler_falls_back_to_python(kwargs: dict[str, Any], mode: AutoresetMode) -> None:
    venv, sync = pair(kwargs, mode, num_envs=4, sampler=curriculum)
    terminations, truncations = run_against_sync(venv, sync, steps=150, seed=5)
    assert terminations + truncations >= 40
    sync.close()


@pytest.mark.parametrize("kwargs", SHORT_CONFIGS[:5])
def test_disabled_mode_with_masked_resets_equals_single_envs(kwargs: dict[str, Any]) -> None:
    mode = AutoresetMode.DISABLED
    venv, sync = pair(kwargs, mode, num_envs=5)
    assert_same(venv.reset(seed=8), sync.reset(seed=8))
    rng = np.random.default_rng(8)
    resets = 0
    for t in range(200):
        actions = mixed_actions(rng, venv, p_random=0.4)
        ours = venv.step(actions)
        assert_same(ours, sync.step(actions))
        done = ours[2] | ours[3]
        if done.any():
            # Some resets continue the generators (compiled draws), some seed them again.
            seeds = [None] * 5 if t % 3 else [int(s) for s in rng.integers(0, 1000, 5)]
            options = {"reset_mask": done}
            obs_a, info_a = venv.reset(seed=seeds, options=options)
            obs_b, info_b = sync.reset(seed=seeds, options=options)
            assert obs_a[done].tobytes() == obs_b[done].tobytes()
            for key, value in info_b.items():
                assert_same(info_a[key][done], value[done], key)
            resets += int(done.sum())
    assert resets >= 60
    # Between resets the sub-envs that were not masked kept stepping: all states equal.
    assert venv.q.tobytes() == np.stack(sync.get_attr("q")).tobytes()
    sync.close()


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_links": 10},
        {"n_links": 7, "start": "random"},
        {"n_links": 3, "link_lengths": [0.7, 2.3, 0.4], "start": "random"},
        {"n_links": 1, "start": "random"},
        {"n_links": 5, "target": (1.0, 2.0), "start": "random"},
    ],
)
def test_compiled_draws_are_numpys(kwargs: dict[str, Any]) -> None:
    """task.sample_targets / sample_angles from generators seeded seed + k, bit for bit."""
    num_envs, seed = 300, 1234
    venv = NLinkChainVectorEnv(num_envs, **kwargs)
    venv.reset(seed=seed)
    assert (venv._rng_addresses != 0).all()  # every sub-env is drawn by the compiled path
    lengths = venv.link_lengths
    generators = [np.random.default_rng(seed + k) for k in range(num_envs)]
    fixed = kwargs.get("target")
    for _ in range(4):  # the seeded reset, then three that continue the generators
        expected_targets = np.array(
            [
                task.sample_targets(rng, lengths) if fixed is None else np.asarray(fixed)
                for rng in generators
            ]
        )
        expected_q = np.array(
            [
                task.sample_angles(rng, venv.n_links)
                if kwargs.get("start") == "random"
                else np.zeros(venv.n_links)
                for rng in generators
            ]
        )
        assert venv.target.tobytes() == expected_targets.tobytes()
        assert venv.q.tobytes() == expected_q.tobytes()
        for ours, theirs in zip(venv.get_attr("np_random"), generators, strict=True):
            assert ours.bit_generator.state == theirs.bit_generator.state
        venv.reset()


def test_seeded_targets_are_unchanged() -> None:
    """The targets of seeded random episodes (the published tables' episodes) stay as they were."""
    expected = {
        (10, 12345): (1.941819448117007, -4.354645735031902),
        (10, 12346): (-6.680005123968552, -1.650688866040593),
        (10, 0): (0.9896710120365919, -7.9193888665780205),
        (3, 12345): (0.582545834435102, -1.3063937205095704),
    }
    for (n, seed), target in expected.items():
        single = NLinkChainEnv(n_links=n)
        single.reset(seed=seed)
        assert tuple(single.target.tolist()) == target
        venv = NLinkChainVectorEnv(2, n_links=n)
        venv.reset(seed=seed)
        assert tuple(venv.target[0].tolist()) == target
        drawn = task.sample_targets(np.random.default_rng(seed), np.ones(n))
        assert tuple(drawn.tolist()) == target


def test_compiled_draws_take_each_generators_own_next_double() -> None:
    """Any NumPy bit generator works: the kernel calls the generator's own C function."""
    kwargs = {"n_links": 4, "start": "random", "max_cycles": 4, "error_limit": 0.5}
    venv = NLinkChainVectorEnv(4, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
    venv.reset(seed=0)
    kinds = [np.random.MT19937, np.random.Philox, np.random.SFC64, np.random.PCG64DXSM]
    singles = []
    for k, kind in enumerate(kinds):
        venv._set_rng(k, np.random.Generator(kind(100 + k)))
        single = NLinkChainEnv(**kwargs)
        single.reset(seed=0)
        single.np_random = np.random.Generator(kind(100 + k))
        singles.append(single)
    obs, _ = venv.reset()
    for k, single in enumerate(singles):
        assert obs[k].tobytes() == single.reset()[0].tobytes()
    rng = np.random.default_rng(1)
    for _ in range(40):
        actions = rng.uniform(-1, 1, (4, 4))
        obs, _, terminated, truncated, _ = venv.step(actions)
        for k, single in enumerate(singles):
            o, _, te, tr, _ = single.step(actions[k])
            if te or tr:
                o, _ = single.reset()
            assert terminated[k] == te and truncated[k] == tr
            assert obs[k].tobytes() == o.tobytes()


@pytest.mark.parametrize("mode", MODES)
def test_sub_envs_without_a_known_generator_reset_in_python(mode: AutoresetMode) -> None:
    """A sub-env whose generator has no addresses takes the Python path; the others do not."""
    kwargs = SHORT_CONFIGS[2]
    venv, sync = pair(kwargs, mode, num_envs=5)
    assert_same(venv.reset(seed=3), sync.reset(seed=3))
    venv._rng_addresses[:, [1, 3]] = 0  # as _state.generator_addresses gives for an unknown one
    rng = np.random.default_rng(3)
    for _ in range(120):
        actions = mixed_actions(rng, venv, p_random=0.4)
        assert_same(venv.step(actions), sync.step(actions))
    sync.close()


@pytest.mark.parametrize("mode", [*MODES, AutoresetMode.DISABLED])
def test_copies_draw_from_their_own_generators(mode: AutoresetMode) -> None:
    """Pickled and deep-copied envs point the compiled resets at their own generators."""
    kwargs = {"n_links": 3, "action_mode": "cyclic", "max_cycles": 4, "start": "random"}
    venv = NLinkChainVectorEnv(3, autoreset_mode=mode, **kwargs)
    venv.reset(seed=11)
    twins = [pickle.loads(pickle.dumps(venv)), copy.deepcopy(venv)]
    for twin in twins:
        assert not np.array_equal(twin._rng_addresses, venv._rng_addresses)
    rng = np.random.default_rng(12)
    for t in range(30):
        actions = rng.uniform(-1, 1, (3, 1))
        ours = venv.step(actions)
        for twin in twins:
            assert_same(ours, twin.step(actions))
        if mode == AutoresetMode.DISABLED and t % 5 == 4:
            for env in (venv, *twins):
                env.reset()


def test_generator_addresses() -> None:
    rng = np.random.default_rng(0)
    function, state = _state.generator_addresses(rng)
    assert function and state == rng.bit_generator.ctypes.state_address
    assert _state.generator_addresses(object()) == (0, 0)  # type: ignore[arg-type]


def test_next_step_resets_inside_the_step() -> None:
    """The compiled NEXT_STEP reset leaves no work to Python and marks nothing to skip."""
    venv = NLinkChainVectorEnv(4, n_links=3, max_cycles=2)
    venv.reset(seed=0)
    for _ in range(2):
        *_, truncated, _ = venv.step(np.zeros((4, 3)))
    assert truncated.all()
    assert (venv._counters[_state.SKIP, :4] == _state.SKIPPED).all()
    _, rewards, terminated, truncated, info = venv.step(np.ones((4, 3)))
    assert (venv._counters[_state.SKIP, :4] == 0).all()
    assert info["cycles"].tolist() == [0] * 4 and rewards.tolist() == [0.0] * 4
    assert not (terminated | truncated).any()


# The same steps in this process and in a fresh interpreter.
_CACHED_STEPS = (
    "import numpy as np\n"
    "from chain_env import _step\n"
    "from chain_env._switch import SWITCH\n"
    "from chain_env.envs.vector import NLinkChainVectorEnv\n"
    "SWITCH.use_compiled()  # even if the cache's marker is stale: chain_env._switch\n"
    "env = NLinkChainVectorEnv(3, n_links=3, max_cycles=2, autoreset_mode='SameStep')\n"
    "env.reset(seed=0)\n"
    "for _ in range(3):\n"
    "    env.step(np.zeros((3, 3)))\n"
    "stats = _step.step_batch.stats\n"
    "print(sum(stats.cache_hits.values()), sum(stats.cache_misses.values()))\n"
)


@pytest.mark.subprocess
def test_compiled_step_is_cached_across_processes() -> None:
    """The generators' addresses are arguments, not constants: the kernels stay cacheable.

    This process compiles the step (or loads it) and so leaves it in numba's cache; a fresh
    interpreter then loads it from there and compiles nothing (a constant address would make
    its cached code unusable in another process). One fresh interpreter, on the project's own
    cache: a fresh cache directory would cost a cold compile of the step in the child.
    """
    exec(compile(_CACHED_STEPS, "<cached steps>", "exec"), {})  # prints this process's stats
    child = subprocess.run(
        [sys.executable, "-c", _CACHED_STEPS], capture_output=True, text=True, check=True
    )
    hits, misses = (int(v) for v in child.stdout.split())
    assert (hits, misses) == (1, 0), child.stderr  # loaded: no address was compiled in


def test_kernel_lists_rows_it_cannot_draw() -> None:
    """``draw=False`` (a sampler): every ended sub-env is left to the caller, none reset."""
    venv = NLinkChainVectorEnv(3, n_links=2, max_cycles=1, autoreset_mode="SameStep")
    venv.reset(seed=0)
    m = 3
    flags = np.empty((3 + 5, m), dtype=np.bool_)
    values = np.empty(4 * m)
    counts = np.empty((3, m), dtype=np.int64)
    q = venv.q
    bad, ended, left = _step.step_batch(
        venv._state,
        venv._counters,
        venv._params,
        venv._scratch,
        np.zeros((3, 2)),
        venv._obs,
        flags,
        values,
        counts,
        venv._rng_addresses,
        venv._rows_out,
        venv._final_obs,
        np.empty(3 * m),
        np.empty((3, m), dtype=np.int64),
        np.empty((1 + 5 + 2, m), dtype=np.bool_),
        1,
        2**62,
        _step.SAME_STEP,
        False,
    )
    assert (bad, ended, left) == (-1, 3, 3)
    assert venv._rows_out[1].tolist() == [0, 1, 2]
    assert venv.cycles.tolist() == [1, 1, 1] and np.array_equal(venv.q, q)


def test_state_columns_are_padded_and_the_padding_untouched() -> None:
    assert [_state.columns(m) for m in (1, 8, 16, 1000, 1024, 4096)] == [8, 8, 24, 1000, 1032, 4104]
    venv = NLinkChainVectorEnv(16, n_links=3, max_cycles=3, autoreset_mode="SameStep")
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(10):
        venv.step(rng.uniform(-1, 1, (16, 3)))
    assert not venv._state[:, 16:].any() and not venv._scratch[:, 16:].any()
    assert (venv._counters[:, 16:] == venv._counters[:, 16:][:, :1]).all()


@pytest.mark.parametrize("mode", ["joints", "cyclic"])
def test_straight_start_shortcut_equals_the_general_start(mode: str) -> None:
    """The straight start's constants are what the general start computes from q = +0.0."""
    kwargs = {"n_links": 7, "link_lengths": np.linspace(0.3, 1.9, 7), "action_mode": mode}
    drawn = NLinkChainVectorEnv(5, **kwargs)
    drawn.reset(seed=4)  # compiled draws, straight start
    given = NLinkChainVectorEnv(5, **kwargs)
    given.reset(seed=4, options={"target": drawn.target, "q": np.zeros((5, 7))})
    for a, b in ((drawn._state, given._state), (drawn._counters, given._counters)):
        assert a[:, :5].tobytes() == b[:, :5].tobytes()
    assert drawn._obs.tobytes() == given._obs.tobytes()
