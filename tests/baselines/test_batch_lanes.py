"""solve_batch's lane kernel (baselines/lanes.py) against solve, row for row, bit for bit."""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
import pytest

from baselines import lane_ir, lanes, solve, solve_batch
from baselines.kernels import cyclic_work, solve_cyclic
from baselines.lanes import LANES, lane_work, solve_cyclic_lanes
from chain_env.task import sample_targets


def _assert_rows_are_solves(method: str, n: int, targets: np.ndarray, step: float, **kw) -> None:
    batch = solve_batch(method, n, targets, step, workers=2, **kw)
    q0 = kw.pop("q0", None)
    for k in range(len(targets)):
        start = None if q0 is None else (q0[k] if np.ndim(q0) == 2 else q0)
        one = solve(method, n, tuple(targets[k]), step, q0=start, **kw)
        row = batch[k]
        assert (row.cycles, row.reached, row.position_updates) == (
            one.cycles,
            one.reached,
            one.position_updates,
        ), (method, n, k)
        assert row.extra == one.extra, (method, n, k)
        assert row.final_error == one.final_error, (method, n, k)
        assert np.array_equal(row.q, one.q), (method, n, k)


@pytest.mark.parametrize("method", ["ccd", "iccd"])
@pytest.mark.parametrize(("n", "rows"), [(10, 60), (20, 40), (50, 20), (100, 12)])
@pytest.mark.parametrize("step", [1.0, 10.0, 100.0])
def test_random_targets_are_solve_bit_for_bit(method: str, n: int, rows: int, step: float) -> None:
    rng = np.random.default_rng(n * 1000 + int(step))
    targets = sample_targets(rng, np.ones(n), rows)
    # Caps that cut mid-pass (not a multiple of n), so rows end at different joints.
    _assert_rows_are_solves(method, n, targets, step, max_cycles=37 * n + 5)


@pytest.mark.parametrize("method", ["ccd", "iccd"])
def test_mixed_rows_custom_starts_and_lengths(method: str) -> None:
    n = 13
    rng = np.random.default_rng(5)
    lengths = rng.uniform(0.3, 2.0, n)
    total = lengths.sum()
    targets = rng.uniform(-1.0, 1.0, (3 * LANES + 5, 2)) * total * 0.8
    targets[0] = (total * 3.0, 0.0)  # unreachable: runs to the cap
    targets[1] = (total, 0.0)  # the straight chain's end point: within the limit at the start
    targets[2] = (0.0, 0.0)  # at the base
    q0 = rng.uniform(-math.pi, math.pi, (len(targets), n))
    q0[1] = 0.0
    with pytest.warns(UserWarning, match="outside the reachable region"):
        _assert_rows_are_solves(
            method, n, targets, 7.5, q0=q0, link_lengths=lengths, max_cycles=2000
        )


@pytest.mark.parametrize("method", ["ccd", "iccd"])
@pytest.mark.parametrize("cap", [1, 5, 21])
def test_small_caps_and_fewer_rows_than_lanes(method: str, cap: int) -> None:
    n = 6
    targets = sample_targets(np.random.default_rng(cap), np.ones(n), LANES - 3)
    _assert_rows_are_solves(method, n, targets, 30.0, max_cycles=cap)


@pytest.mark.parametrize("iccd", [False, True])
def test_lanes_on_every_stride_equal_the_one_row_kernel(iccd: bool) -> None:
    n, rows = 9, 5 * LANES + 3
    rng = np.random.default_rng(3)
    lengths = np.ones(n)
    lengths.flags.writeable = False
    q0 = rng.uniform(-3.0, 3.0, (rows, n))
    targets = rng.uniform(-8.0, 8.0, (rows, 2))
    step = math.radians(12.0)
    settings = (math.cos(step), math.sin(step), True, 1e-6, 700, iccd)
    zc, zs = np.zeros((rows, n)), np.zeros((rows, n))
    counts = [np.zeros(rows, np.int64) for _ in range(3)]
    for first in range(3):  # three threads' calls: rows first, first + 3, ...
        solve_cyclic_lanes(
            lengths, q0, targets, *settings, zc, zs, *counts, np.int64(first), np.int64(3),
            lane_work(n),
        )  # fmt: skip
    for k in range(rows):
        one_c, one_s = np.empty(n), np.empty(n)
        expected = solve_cyclic(
            lengths, q0[k], targets[k, 0], targets[k, 1], *settings, one_c, one_s,
            np.empty(0, dtype=np.int64), np.empty(2), cyclic_work(n),
        )  # fmt: skip
        assert tuple(int(c[k]) for c in counts) == expected, k
        assert np.array_equal(zc[k], one_c) and np.array_equal(zs[k], one_s), k


def test_lanes_cache_key_follows_the_emitted_ir() -> None:
    # numba keys solve_cyclic_lanes' cached machine code by lanes.py's text alone: an edit of
    # lane_ir.py (the IR inlined into it) must come with the new digest in lanes.py, or a
    # warm cache keeps running the old IR (with a new LANES, out of bounds).
    digest = hashlib.sha256(Path(lane_ir.__file__).read_bytes()).hexdigest()[:16]
    assert lanes.LANE_IR_SHA256 == digest, "update baselines/lanes.py's LANE_IR_SHA256"
