"""The joint orders (``chain_env.schedules``, docs/semantics.md "Joint schedules")."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from chain_env import schedules


def _iccd_reference(n: int, n_cycles: int) -> list[int]:
    """The contract's words: pass k visits n-1 down to n-k; after pass n, pass 1 again."""
    order: list[int] = []
    while len(order) < n_cycles:
        for k in range(1, n + 1):
            order.extend(range(n - 1, n - k - 1, -1))
    return order[:n_cycles]


def test_ccd_order_small_n() -> None:
    assert schedules.joint_sequence("ccd", 1, 4).tolist() == [0, 0, 0, 0]
    assert schedules.joint_sequence("ccd", 2, 5).tolist() == [1, 0, 1, 0, 1]
    assert schedules.joint_sequence("ccd", 4, 9).tolist() == [3, 2, 1, 0, 3, 2, 1, 0, 3]


def test_iccd_order_small_n_with_window_restart() -> None:
    # n = 3: passes [2], [2, 1], [2, 1, 0], then the window restarts at pass 1.
    assert schedules.joint_sequence("iccd", 3, 12).tolist() == [2, 2, 1, 2, 1, 0, 2, 2, 1, 2, 1, 0]
    # n = 4: one round is 1 + 2 + 3 + 4 = 10 cycles; cycle 10 starts pass 1 again.
    seq = schedules.joint_sequence("iccd", 4, 11).tolist()
    assert seq == [3, 3, 2, 3, 2, 1, 3, 2, 1, 0, 3]
    assert schedules.joint_sequence("iccd", 1, 3).tolist() == [0, 0, 0]
    assert schedules.joint_sequence("iccd", 2, 7).tolist() == [1, 1, 0, 1, 1, 0, 1]


@pytest.mark.parametrize("n", [1, 2, 3, 5, 10, 17, 100])
def test_iccd_matches_the_spec_wording(n: int) -> None:
    n_cycles = 3 * n * (n + 1) // 2 + 7
    assert schedules.joint_sequence("iccd", n, n_cycles).tolist() == _iccd_reference(n, n_cycles)


@pytest.mark.parametrize("schedule", schedules.SCHEDULES)
@pytest.mark.parametrize("n", [1, 2, 3, 7, 10])
def test_scalar_and_array_paths_agree(schedule: schedules.Schedule, n: int) -> None:
    seq = schedules.joint_sequence(schedule, n, 4 * n * (n + 1))
    scalar = [schedules.joint_at(schedule, c, n) for c in range(seq.size)]
    assert scalar == seq.tolist()
    assert all(isinstance(j, int) for j in scalar)


@given(st.integers(1, 300), st.integers(0, 10**12))
def test_iccd_pass_is_exact_for_large_cycles(n: int, cycle: int) -> None:
    p, j = schedules.iccd_pass(cycle, n)
    r = cycle % (n * (n + 1) // 2)
    assert 0 <= j <= p < n
    assert p * (p + 1) // 2 + j == r
    arr_p, arr_j = schedules.iccd_pass(np.array([cycle], dtype=np.int64), n)
    assert (int(arr_p[0]), int(arr_j[0])) == (p, j)


def test_each_round_visits_joint_counts() -> None:
    n = 6
    counts = np.bincount(schedules.joint_sequence("iccd", n, n * (n + 1) // 2), minlength=n)
    # Joint n-1-k is in passes k+1..n: n - k visits per round; the base joint once.
    assert counts.tolist() == [1, 2, 3, 4, 5, 6]
    ccd = np.bincount(schedules.joint_sequence("ccd", n, 5 * n), minlength=n)
    assert ccd.tolist() == [5] * n


@pytest.mark.parametrize("bad", ["CCD", "fabrik", "", None, 1])
def test_unknown_schedule_raises(bad: object) -> None:
    with pytest.raises(ValueError, match="schedule"):
        schedules.validate_schedule(bad)
    with pytest.raises(ValueError, match="schedule"):
        schedules.joint_at(bad, 0, 3)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="schedule"):
        schedules.joint_sequence(bad, 3, 3)  # type: ignore[arg-type]
