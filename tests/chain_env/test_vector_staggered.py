"""The vector env with staggered episode ends, against Gymnasium's ``SyncVectorEnv``.

Sub-envs that start out of step end a few at a time at every step, scattered over the batch
(the case ``benchmarks/bench_vector.py`` calls ``20s``), so that the compiled resets take
their column-by-column paths; the seeded first reset, and the sub-envs that truncate
together, take the vectorised ones (runs of consecutive columns). Every output is compared
bit for bit: observations, rewards, flags and the info dict with its masks, ``final_obs`` and
``final_info`` included in ``SAME_STEP`` mode, and the generators are left where the single
envs leave theirs.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from tests.chain_env.test_autoreset import pair
from tests.chain_env.test_vector import assert_same, mixed_actions

PERIOD = 12  # the episode cap; sub-env k is reset at step k mod PERIOD before the run
NUM_ENVS = 52  # not a multiple of 8 or of PERIOD: partial blocks and uneven phases

CONFIGS: list[dict[str, Any]] = [
    {"n_links": 5, "max_step_deg": 25.0, "error_limit": 0.3},
    {"n_links": 4, "start": "random", "max_step_deg": 30.0, "error_limit": 0.5},
    {"n_links": 6, "action_mode": "cyclic", "max_step_deg": 30.0, "error_limit": 0.3},
    {
        "n_links": 5,
        "action_mode": "cyclic",
        "schedule": "iccd",
        "start": "random",
        "max_step_deg": 35.0,
        "error_limit": 0.6,
        "reward_type": "dense",
    },
]


@pytest.mark.parametrize("seed", [0, 7, 123])
@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize("kwargs", CONFIGS)
def test_staggered_ends_equal_sync_vector_env(
    kwargs: dict[str, Any], mode: AutoresetMode, seed: int
) -> None:
    venv, sync = pair({**kwargs, "max_cycles": PERIOD}, mode, num_envs=NUM_ENVS)
    assert_same(venv.reset(seed=seed), sync.reset(seed=seed))
    rng = np.random.default_rng(seed)
    phase = np.arange(NUM_ENVS) % PERIOD
    for step in range(PERIOD):  # out of step: a masked reset of every PERIOD-th sub-env
        actions = mixed_actions(rng, venv, p_random=0.5)
        assert_same(venv.step(actions), sync.step(actions))
        mask = phase == step
        ours = venv.reset(options={"reset_mask": mask})
        theirs = sync.reset(options={"reset_mask": mask})
        assert ours[0][mask].tobytes() == theirs[0][mask].tobytes()
        for key, value in theirs[1].items():
            assert_same(ours[1][key][mask], value[mask], key)
    ended = []
    for _ in range(4 * PERIOD):
        actions = mixed_actions(rng, venv, p_random=0.5)
        ours = venv.step(actions)
        assert_same(ours, sync.step(actions))
        if mode == AutoresetMode.SAME_STEP and (ours[2] | ours[3]).any():
            assert {"final_obs", "_final_obs", "final_info", "_final_info"} <= ours[4].keys()
        ended.append(int((ours[2] | ours[3]).sum()))
    for a, b in zip(venv.get_attr("np_random"), sync.get_attr("np_random"), strict=True):
        assert a.random() == b.random()
    # Scattered: a few sub-envs end at most steps, never all of them at once.
    assert sum(0 < e <= NUM_ENVS // 4 for e in ended) >= 2 * PERIOD, ended
    assert max(ended) < NUM_ENVS, ended
    sync.close()
