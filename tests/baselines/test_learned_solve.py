"""``solve("learned")``: the learned policy's env episodes, compiled, row for row the env's."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import pytest

import chain_env  # noqa: F401  (registers NLinkChain-v0)
from chain_env.kinematics import wrap_angle

torch = pytest.importorskip("torch")

from baselines import (  # noqa: E402  (after the torch skip)
    learned_solve,
    solve,
    solve_batch,
    solve_path,
)
from baselines.learned import (  # noqa: E402
    CyclicActor,
    LearnedSettings,
    UnsupportedSettingsError,
    load_learned,
    save_learned,
)


def _policy_dir(folder: Path, schedule: str = "ccd", seed: int = 0, steps=(10.0,)) -> Path:
    """A random-head policy (its actions depart from CCD's) saved in ``folder``."""
    torch.manual_seed(seed)
    actor = CyclicActor([16, 16], "tanh", math.radians(steps[0]))
    torch.nn.init.normal_(actor.head.weight, std=0.3)
    torch.nn.init.normal_(actor.head.bias, std=0.3)
    settings = LearnedSettings(net_arch=(16, 16), schedule=schedule, max_step_deg=tuple(steps))
    return save_learned(actor, settings, folder)


def _env_episodes(policy: Any, n: int, step: float, seeds: list[int], start: str, cap: int):
    """The policy's episodes in NLinkChain-v0: (starts, targets, cycles, moves, q, ended)."""
    env = gymnasium.make(
        "NLinkChain-v0", n_links=n, max_step_deg=step, action_mode="cyclic",
        schedule=policy.settings.schedule, start=start, max_cycles=cap,
    ).unwrapped  # fmt: skip
    starts, targets, cycles, moves, qs, terminated = [], [], [], [], [], []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        starts.append(env.q.copy())
        targets.append(np.array(env.target, dtype=np.float64))
        count = 0
        while True:
            action, _ = policy.predict(obs)
            obs, _, term, trunc, info = env.step(action)
            count += 1
            if term or trunc:
                break
        cycles.append(count)
        moves.append(info["joint_updates"])
        qs.append(wrap_angle(env.q.copy()))
        terminated.append(term)
    env.close()
    return np.array(starts), np.array(targets), cycles, moves, np.array(qs), terminated


@pytest.mark.parametrize(
    ("n", "schedule", "start"),
    [(3, "ccd", "random"), (10, "ccd", "straight"), (10, "iccd", "random"), (37, "ccd", "random")],
)
def test_a_learned_solve_is_the_env_episode_of_the_policy_bit_for_bit(
    tmp_path, n: int, schedule: str, start: str
) -> None:
    policy = load_learned(10.0, _policy_dir(tmp_path / "p", schedule, seed=n))
    cap = 300 * n  # some episodes hit it: the truncation is compared too
    seeds = list(range(1000 * n, 1000 * n + 12))
    starts, targets, cycles, moves, q, terminated = _env_episodes(
        policy, n, 10.0, seeds, start, cap
    )
    batch = solve_batch("learned", n, targets, 10.0, q0=starts, max_cycles=cap, policy=policy)
    assert batch.cycles.tolist() == cycles
    assert batch.extra["joint_moves"].tolist() == moves
    np.testing.assert_array_equal(batch.q, q)
    assert batch.reached.tolist() == terminated
    assert batch.joint_updates.tolist() == cycles
    # The comparison means something: the policy is not CCD, episodes end both ways.
    assert any(terminated) and (not all(terminated) or max(cycles) > 20)


def test_the_shipped_policy_is_its_env_episodes_on_test_split_targets() -> None:
    from chain_env.splits import split_seeds

    policy = load_learned(10.0)
    _, targets, cycles, moves, q, terminated = _env_episodes(
        policy, 20, 10.0, split_seeds("test", 8), "straight", 4000
    )
    batch = solve_batch("learned", 20, targets, 10.0, max_cycles=4000)
    assert any(terminated) and not all(terminated)  # both ends of an episode are compared
    assert batch.cycles.tolist() == cycles and batch.extra["joint_moves"].tolist() == moves
    np.testing.assert_array_equal(batch.q, q)
    assert batch.reached.tolist() == terminated


def test_solve_path_and_solve_batch_are_solve_row_for_row(tmp_path) -> None:
    folder = _policy_dir(tmp_path / "p")
    targets = np.array([[0.0, 5.0], [3.0, 4.0], [-7.0, 2.0], [9.5, 0.5]])
    batch = solve_batch("learned", 10, targets, 10.0, policy=folder, workers=2)
    for k, target in enumerate(targets):
        one = solve("learned", 10, tuple(target), 10.0, policy=folder)
        row = batch[k]
        assert (one.cycles, one.reached, one.final_error) == (
            row.cycles,
            row.reached,
            row.final_error,
        )
        assert one.position_updates == row.position_updates and one.extra == row.extra
        np.testing.assert_array_equal(one.q, row.q)
    path = solve_path("learned", 10, targets[:2], 10.0, policy=folder)
    first = solve("learned", 10, tuple(targets[0]), 10.0, policy=folder)
    second = solve("learned", 10, tuple(targets[1]), 10.0, q0=first.q, policy=folder)
    assert path.reached == (first.reached and second.reached)
    assert path.cycles == first.cycles + second.cycles
    np.testing.assert_array_equal(path.q, second.q)


def test_the_shipped_policy_known_answers() -> None:
    # Pinned: a change of the policy, its forward pass or the env's step shows here.
    point = solve("learned", 10, 1, 10.0)
    assert (point.reached, point.cycles, point.joint_updates) == (True, 42, 42)
    assert point.extra == {"joint_moves": 42} and point.position_updates == 223
    assert point.final_error < 0.01 and point.time_s > 0.0
    path = solve_path("learned", 10, 1, 10.0)
    assert (path.reached, path.waypoints_reached, path.cycles) == (True, 15, 486)
    # One set of weights at each of its max steps.
    assert [solve("learned", 10, 1, step).cycles for step in (1.0, 100.0)] == [212, 32]


def test_a_start_within_the_limit_takes_no_cycle_and_the_cap_is_honest() -> None:
    from chain_env.kinematics import end_point

    start = np.full(10, 0.1)
    near = tuple(end_point(start, np.ones(10)) + 0.001)
    done = solve("learned", 10, near, 10.0, q0=start)
    assert (done.cycles, done.reached) == (0, True)
    capped = solve("learned", 10, (0.0, 9.0), 10.0, max_cycles=3)
    assert (capped.cycles, capped.reached, capped.max_cycles) == (3, False, 3)


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"max_step_deg": 5.0}, "supports max_step_deg 1, 10, 100, got 5.0"),
        ({"link_lengths": 2.0}, "unit links"),
        ({"error_limit": 0.05}, "error_limit 0.01"),
        ({"n_links": 1001}, "n_links"),
    ],
)
def test_what_the_policy_was_not_made_for_is_refused_naming_it(kwargs, words) -> None:
    settings = {"n_links": 10, "max_step_deg": 10.0, **kwargs}
    for call in (
        lambda: solve("learned", target=1, **settings),
        lambda: solve_batch("learned", targets=[[3.0, 4.0]], **settings),
    ):
        with pytest.raises(ValueError, match=words):
            call()


def test_a_policy_for_another_method_or_of_another_kind_is_refused(tmp_path) -> None:
    with pytest.raises(ValueError, match="only used by method 'learned', got method 'ccd'"):
        solve("ccd", 10, 1, 10.0, policy=tmp_path)
    with pytest.raises(TypeError, match="got int"):
        solve("learned", 10, 1, 10.0, policy=3)
    with pytest.raises(ValueError, match="no learned policy file"):
        solve_batch("learned", 10, [[3.0, 4.0]], 10.0, policy=tmp_path / "missing")
    with pytest.raises(UnsupportedSettingsError, match="acts at max_step_deg 10"):
        solve("learned", 10, 1, 100.0, policy=_loaded_multi_step(tmp_path))


def _loaded_multi_step(tmp_path: Path) -> Any:
    return load_learned(10.0, _policy_dir(tmp_path / "multi", steps=(10.0, 100.0)))


def test_an_edited_policy_file_is_read_again(tmp_path) -> None:
    folder = _policy_dir(tmp_path / "p", seed=1)
    before = solve_batch("learned", 10, [[3.0, 4.0], [-6.0, 1.0]], 10.0, policy=folder)
    _policy_dir(folder, seed=2)
    after = solve_batch("learned", 10, [[3.0, 4.0], [-6.0, 1.0]], 10.0, policy=folder)
    fresh = load_learned(10.0, folder)
    again = solve_batch("learned", 10, [[3.0, 4.0], [-6.0, 1.0]], 10.0, policy=fresh)
    assert after.cycles.tolist() == again.cycles.tolist() != before.cycles.tolist()


def test_the_kernels_cache_key_follows_the_code_it_compiles_in() -> None:
    # numba keys solve_learned_rows' cached machine code by learned_solve.py's text alone: an
    # edit of the env's stages or of the forward pass must come with the new digest there.
    assert learned_solve.DEPENDENCIES_SHA256 == learned_solve.dependencies_digest(), (
        "update baselines/learned_solve.py's DEPENDENCIES_SHA256"
    )
