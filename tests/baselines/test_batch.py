"""baselines.solve_batch: row k is solve of target k, bit for bit; validation; BatchResult."""

from __future__ import annotations

import math
import warnings

import numba
import numpy as np
import pytest

from baselines import BatchResult, SolveResult, solve, solve_batch
from baselines.batch import COMPILED_METHODS
from baselines.cores import available_cores
from baselines.result import shape_metrics
from chain_env.kinematics import end_point
from chain_env.task import reach_limits, sample_angles, sample_targets

SCALARS = (
    "method",
    "reached",
    "cycles",
    "final_error",
    "joint_updates",
    "position_updates",
    "total_bend",
    "max_bend",
    "crossings",
    "error_limit",
    "max_cycles",
    "waypoints",
    "waypoints_reached",
    "extra",
)


def assert_row_is(row: SolveResult, single: SolveResult) -> None:
    """Every field of ``row`` equals ``single``'s exactly (``q`` bit for bit), but ``time_s``."""
    for name in SCALARS:
        assert getattr(row, name) == getattr(single, name), name
        assert type(getattr(row, name)) is type(getattr(single, name)), name
    assert row.q.shape == single.q.shape
    assert np.array_equal(row.q, single.q)  # bit-identical, stronger than the 1e-9 asked for


def assert_batch_is_solve(batch: BatchResult, method: str, n: int, targets, step, **kwargs):
    q0 = kwargs.pop("q0", None)
    per_row = q0 is not None and np.ndim(q0) == 2
    for k in range(len(batch)):
        start = q0[k] if per_row else q0
        single = solve(method, n, targets[k], step, q0=start, **kwargs)
        assert_row_is(batch[k], single)
        # The arrays themselves, not only the rebuilt row.
        assert batch.cycles[k] == single.cycles
        assert batch.reached[k] == single.reached
        assert batch.final_error[k] == single.final_error
        assert batch.position_updates[k] == single.position_updates
        assert np.array_equal(batch.q[k], single.q)


@pytest.mark.parametrize("method", COMPILED_METHODS)
@pytest.mark.parametrize(
    ("n", "step", "random_start"),
    [(1, 10.0, False), (2, 10.0, True), (5, 1.0, False), (12, 10.0, True), (20, 100.0, False),
     (7, 180.0, True), (30, 10.0, False)],
)  # fmt: skip
def test_compiled_rows_are_solve_bit_for_bit(method, n, step, random_start):
    rng = np.random.default_rng(100 + n)
    lengths = np.ones(n)
    targets = sample_targets(rng, lengths, 40)
    q0 = sample_angles(rng, n, 40) if random_start else None
    batch = solve_batch(method, n, targets, step, q0=q0)
    assert len(batch) == 40 and batch.n_links == n
    assert batch.method == method and batch.max_cycles == 10000 * n
    assert batch.reached.any()
    assert np.array_equal(batch.joint_updates, batch.cycles)
    assert_batch_is_solve(batch, method, n, targets, step, q0=q0)


@pytest.mark.parametrize("method", COMPILED_METHODS)
def test_a_shared_start_is_every_rows_start(method):
    rng = np.random.default_rng(1)
    targets = sample_targets(rng, np.ones(8), 12)
    q0 = sample_angles(rng, 8)
    shared = solve_batch(method, 8, targets, 10.0, q0=q0)
    repeated = solve_batch(method, 8, targets, 10.0, q0=np.tile(q0, (12, 1)))
    assert np.array_equal(shared.q, repeated.q)
    assert np.array_equal(shared.cycles, repeated.cycles)
    assert_batch_is_solve(shared, method, 8, targets, 10.0, q0=q0)


@pytest.mark.parametrize("method", COMPILED_METHODS)
def test_custom_link_lengths_error_limit_and_cap(method):
    lengths = np.array([2.0, 0.5, 1.5, 1.0, 0.75, 1.25])
    rng = np.random.default_rng(2)
    targets = sample_targets(rng, lengths, 25)
    kwargs = {"link_lengths": lengths, "error_limit": 0.001, "max_cycles": 300}
    batch = solve_batch(method, 6, targets, 5.0, **kwargs)
    assert np.array_equal(batch.link_lengths, lengths)
    assert batch.error_limit == 0.001 and batch.max_cycles == 300
    assert batch.cycles.max() <= 300
    assert_batch_is_solve(batch, method, 6, targets, 5.0, **kwargs)


@pytest.mark.parametrize("method", COMPILED_METHODS)
def test_unreachable_rows_are_solved_and_warned_once(method):
    n = 6
    rng = np.random.default_rng(3)
    targets = sample_targets(rng, np.ones(n), 10)
    targets[[2, 7]] = [[10.0, 0.0], [0.0, -6.5]]  # beyond L = 6
    with pytest.warns(UserWarning) as record:
        batch = solve_batch(method, n, targets, 10.0, max_cycles=500)
    assert len(record) == 1
    message = str(record[0].message)
    assert "2 of 10 targets" in message and "2, 7" in message
    assert not batch.reached[2] and not batch.reached[7]
    assert batch.cycles[2] == batch.cycles[7] == 500
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert_batch_is_solve(batch, method, n, targets, 10.0, max_cycles=500)


def test_reachable_batches_do_not_warn():
    targets = sample_targets(np.random.default_rng(4), np.ones(5), 30)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        solve_batch("ccd", 5, targets, 10.0)


@pytest.mark.parametrize("method", COMPILED_METHODS)
def test_a_start_within_the_limit_takes_no_cycle(method):
    q0 = np.array([0.3, -0.2, 0.5, 0.1])
    at_start = end_point(q0, np.ones(4)) + np.array([0.001, 0.0])
    batch = solve_batch(method, 4, [at_start, [1.0, 2.0]], 10.0, q0=q0)
    assert batch.cycles[0] == 0 and batch.reached[0] and batch.position_updates[0] == 0
    assert batch.cycles[1] > 0
    assert_batch_is_solve(batch, method, 4, np.array([at_start, [1.0, 2.0]]), 10.0, q0=q0)


@pytest.mark.parametrize("method", COMPILED_METHODS)
@pytest.mark.parametrize("rows", [1, 2, 3, 9])
@pytest.mark.parametrize("workers", [1, 2])
def test_rows_of_every_length_side_by_side(method, rows, workers):
    # One thread solves its rows two at a time and a finished row's place takes the next: rows
    # that end at once (reached at the start), early, late and at the cap, in mixed orders.
    n = 5
    q0 = np.array([0.3, -0.2, 0.5, 0.1, -0.4])
    rng = np.random.default_rng(20 + rows)
    kinds = [
        end_point(q0, np.ones(n)) + np.array([0.0, 0.004]),  # within the limit at the start
        np.array([5.5, 0.0]),  # unreachable: runs to the cap
        *sample_targets(rng, np.ones(n), 3),
    ]
    targets = np.array([kinds[k] for k in rng.integers(0, len(kinds), rows)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the unreachable rows' warning
        for cap in (1, 2, 7, 400):
            batch = solve_batch(method, n, targets, 10.0, q0=q0, max_cycles=cap, workers=workers)
            assert batch.cycles.max() <= cap
            # Every field of every row, ``extra`` (the joint moves) included.
            assert_batch_is_solve(batch, method, n, targets, 10.0, q0=q0, max_cycles=cap)


@pytest.mark.parametrize("method", ["jt", "dls", "fabrik"])
def test_other_methods_loop_over_solve(method):
    rng = np.random.default_rng(5)
    targets = sample_targets(rng, np.ones(6), 5)
    q0 = sample_angles(rng, 6, 5)
    batch = solve_batch(method, 6, targets, 10.0, q0=q0, max_cycles=2000)
    assert_batch_is_solve(batch, method, 6, targets, 10.0, q0=q0, max_cycles=2000)


def test_two_joint_loops_over_solve_with_its_extra_counters():
    targets = sample_targets(np.random.default_rng(6), np.ones(2), 6)
    batch = solve_batch("two_joint", 2, targets, 10.0)
    assert set(batch.extra) == {"second_joint", "elbow"}
    assert_batch_is_solve(batch, "two_joint", 2, targets, 10.0)
    one_link = solve_batch("two_joint", 1, [[1.0, 0.0], [0.0, 1.0]], 10.0)
    assert_batch_is_solve(one_link, "two_joint", 1, np.array([[1.0, 0.0], [0.0, 1.0]]), 10.0)


@pytest.mark.parametrize("method", COMPILED_METHODS)
def test_one_worker_equals_several(method):
    targets = sample_targets(np.random.default_rng(7), np.ones(15), 64)
    one = solve_batch(method, 15, targets, 10.0, workers=1)
    every = solve_batch(method, 15, targets, 10.0, workers=available_cores())
    default = solve_batch(method, 15, targets, 10.0)
    for other in (every, default):
        assert np.array_equal(one.q, other.q)
        assert np.array_equal(one.cycles, other.cycles)
        assert np.array_equal(one.final_error, other.final_error)
        assert np.array_equal(one.extra["joint_moves"], other.extra["joint_moves"])


def test_workers_above_the_cores_warn_and_are_capped():
    cores = available_cores()
    with pytest.warns(UserWarning, match=f"workers={cores + 3} exceeds"):
        batch = solve_batch("ccd", 5, [[1.0, 2.0]], 10.0, workers=cores + 3)
    assert batch.reached[0]


def test_joint_moves_count_the_cycles_that_moved():
    targets = sample_targets(np.random.default_rng(8), np.ones(10), 20)
    batch = solve_batch("iccd", 10, targets, 10.0)
    moves = batch.extra["joint_moves"]
    assert moves.dtype == np.int64
    assert (moves <= batch.cycles).all() and (moves > 0).all()


@pytest.mark.parametrize(
    ("targets", "match"),
    [
        ([1.0, 2.0], r"shape \(N, 2\) with N >= 1, got shape \(2,\)"),
        (np.zeros((0, 2)), r"got shape \(0, 2\)"),
        (np.zeros((3, 3)), r"got shape \(3, 3\)"),
        (np.zeros((3, 2, 1)), r"got shape \(3, 2, 1\)"),
        ([[1.0, 2.0], [np.nan, 1.0], [1.0, np.inf]], r"row\(s\) 1, 2 are not \(row 1 is \[nan"),
        ("point1", "targets must be an"),
        ([[1.0, "x"]], "targets must be an"),
        (None, "targets must be an"),
    ],
)
def test_bad_targets_are_named(targets, match):
    with pytest.raises(ValueError, match=match):
        solve_batch("ccd", 5, targets, 10.0)


@pytest.mark.parametrize(
    ("q0", "match"),
    [
        (np.zeros(4), r"q0 must have shape \(5,\) .* or \(3, 5\) .* got shape \(4,\)"),
        (np.zeros((2, 5)), r"got shape \(2, 5\)"),
        ([0.0, 0.0, np.nan, 0.0, 0.0], "q0 must be finite"),
        ([[0.0] * 5, [np.nan] * 5, [0.0] * 5], r"q0 must be finite: row\(s\) 1 are not"),
        ("straight", "q0 must be"),
    ],
)
def test_bad_starts_are_named(q0, match):
    with pytest.raises(ValueError, match=match):
        solve_batch("ccd", 5, np.ones((3, 2)), 10.0, q0=q0)


@pytest.mark.parametrize("workers", [0, -1, 1.5, True, "2"])
def test_bad_workers_are_named(workers):
    with pytest.raises(
        ValueError, match=f"workers must be None or an integer >= 1, got {workers!r}"
    ):
        solve_batch("ccd", 5, np.ones((3, 2)), 10.0, workers=workers)


@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        (("cdd", 5), {}, "method must be one of"),
        (("ccd", 0), {}, "n_links"),
        (("ccd", None), {}, "n_links and max_step_deg are required"),
        (("ccd", 5), {"error_limit": -1.0}, "error_limit"),
        (("ccd", 5), {"max_cycles": 0}, "max_cycles"),
        (("ccd", 5), {"link_lengths": [1.0, 2.0]}, "link_lengths"),
    ],
)
def test_bad_settings_are_named(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        solve_batch(args[0], args[1], np.ones((3, 2)), 10.0, **kwargs)
    with pytest.raises(ValueError, match="max_step_deg"):
        solve_batch("ccd", 5, np.ones((3, 2)), 0.0)


def test_indexing_length_and_rows():
    targets = sample_targets(np.random.default_rng(9), np.ones(5), 4)
    batch = solve_batch("ccd", 5, targets, 10.0)
    assert len(batch) == 4
    assert batch[-1].cycles == batch[3].cycles
    assert batch[np.int64(2)].final_error == batch.final_error[2]
    assert math.isclose(batch[0].time_s * 4, batch.time_s)
    assert batch.time_s > 0.0
    with pytest.raises(IndexError, match="row 4 out of range"):
        batch[4]
    with pytest.raises(IndexError):
        batch[-5]
    with pytest.raises(TypeError):
        batch[1:3]  # type: ignore[index]
    rows = batch.as_rows()
    assert len(rows) == 4
    assert rows[1]["target_x"] == targets[1, 0] and rows[1]["target_y"] == targets[1, 1]
    assert rows[1]["cycles"] == batch.cycles[1] and rows[1]["n_links"] == 5


def test_arrays_are_read_only_and_owned():
    targets = sample_targets(np.random.default_rng(10), np.ones(5), 3)
    q0 = np.zeros((3, 5))
    batch = solve_batch("iccd", 5, targets, 10.0, q0=q0)
    targets[0] = 99.0  # the caller's arrays are not kept
    q0[:] = 1.0
    assert batch.targets[0, 0] != 99.0
    names = ["reached", "cycles", "final_error", "q", "joint_updates", "position_updates",
             "targets", "link_lengths", "total_bend", "max_bend", "crossings"]  # fmt: skip
    arrays = [getattr(batch, name) for name in names] + list(batch.extra.values())
    for array in arrays:
        assert not array.flags.writeable
        with pytest.raises(ValueError):
            array[0] = 0
    with pytest.raises(AttributeError):
        batch.cycles = np.zeros(3)  # type: ignore[misc]
    with pytest.raises(TypeError):
        batch.extra["joint_moves"] = np.zeros(3)  # type: ignore[index]


def test_the_thread_count_is_restored():
    before = numba.get_num_threads()
    solve_batch("ccd", 5, np.ones((4, 2)), 10.0, workers=1)
    assert numba.get_num_threads() == before
    with pytest.raises(ValueError):
        solve_batch("ccd", 5, np.ones((4, 2)), 10.0, workers=0)
    assert numba.get_num_threads() == before


@pytest.mark.parametrize("method", ["ccd", "jt"])
def test_shape_metrics_are_lazy_and_per_row(method):
    rng = np.random.default_rng(11)
    targets = sample_targets(rng, np.ones(12), 10)
    batch = solve_batch(method, 12, targets, 90.0, q0=sample_angles(rng, 12, 10), max_cycles=5000)
    assert "_shape" not in batch.__dict__
    row = batch[3]  # one row computes its own metrics only, when asked
    assert "_shape" not in batch.__dict__ and "shape" not in row.__dict__
    assert row.crossings == shape_metrics(batch.q[3], batch.link_lengths).crossings
    expected = [shape_metrics(q, batch.link_lengths) for q in batch.q]
    assert batch.total_bend.tolist() == [m.total_bend for m in expected]
    assert batch.max_bend.tolist() == [m.max_bend for m in expected]
    assert batch.crossings.tolist() == [m.crossings for m in expected]
    assert batch.crossings.dtype == np.int64
    assert "_shape" in batch.__dict__
    assert "shape" in batch[3].__dict__  # a row after the batch's metrics gets them
    assert row.total_bend == batch[3].total_bend == expected[3].total_bend
    assert batch.crossings.any()  # random starts at 90 degrees leave crossing chains


def test_reach_limits_of_a_mixed_chain_are_used_for_the_warning():
    lengths = [3.0, 1.0, 1.0]  # r_min = 1
    r_min, _ = reach_limits(lengths)
    with pytest.warns(UserWarning, match="1 of 2 targets"):
        batch = solve_batch("ccd", 3, [[0.5 * r_min, 0.0], [3.0, 1.0]], 10.0, link_lengths=lengths)
    assert not batch.reached[0] and batch.reached[1]


def test_a_batch_result_checks_its_shapes():
    good = {
        "method": "ccd",
        "reached": [True, False],
        "cycles": [1, 2],
        "final_error": [0.0, 1.0],
        "q": np.zeros((2, 3)),
        "joint_updates": [1, 2],
        "position_updates": [1, 2],
        "time_s": 0.0,
        "targets": np.ones((2, 2)),
        "link_lengths": np.ones(3),
    }
    assert len(BatchResult(**good)) == 2
    with pytest.raises(ValueError, match=r"q \(2, 2\) must have shapes"):
        BatchResult(**{**good, "q": np.zeros((2, 2))})
    with pytest.raises(ValueError, match=r"cycles must have shape \(2,\)"):
        BatchResult(**{**good, "cycles": [1, 2, 3]})
    with pytest.raises(ValueError, match=r"extra\['joint_moves'\] must have shape"):
        BatchResult(**good, extra={"joint_moves": [1]})
