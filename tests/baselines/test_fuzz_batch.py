"""Hostile input to ``solve_batch``: threads, sizes and huge malformed lists (issue 18).

Whatever is given, ``solve_batch`` returns the rows of ``solve`` or raises ``ValueError``
naming the argument, in a message of bounded length; it never aborts the process (numba's
workqueue threading layer from several threads) or asks for more memory than
``chain_env.constants.MAX_ARRAY_BYTES`` (refused from the sizes, before allocating).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from baselines import solve_batch, solve_path
from chain_env.constants import MAX_ARRAY_BYTES, MAX_LINKS

ROOT = Path(__file__).resolve().parents[2]

# Two threads call solve_batch at once, each many times, and compare with the results of one
# thread (two batches at once share nothing but the input).
_THREADS_SCRIPT = textwrap.dedent(
    """
    import threading
    import numpy as np
    from baselines import solve_batch

    targets = np.random.default_rng(0).uniform(-6.0, 6.0, (96, 2))
    expected = {m: solve_batch(m, 8, targets, 10.0, workers=2) for m in ("ccd", "iccd")}
    barrier = threading.Barrier(2)
    failures = []

    def work(method):
        barrier.wait()
        for _ in range(40):
            got = solve_batch(method, 8, targets, 10.0, workers=2)
            ref = expected[method]
            same = all(
                np.array_equal(getattr(got, f), getattr(ref, f))
                for f in ("q", "cycles", "final_error", "reached", "position_updates")
            )
            if not same:
                failures.append(method)

    threads = [threading.Thread(target=work, args=(m,)) for m in ("ccd", "iccd")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    print("failures", len(failures))
    """
)


@pytest.mark.subprocess
def test_two_threads_at_once_get_the_single_thread_results() -> None:
    # The workqueue layer aborted the process on concurrent parallel calls when the batch was a
    # numba parfor; the batch's threads are Python threads now, under any layer set.
    env = {**os.environ, "NUMBA_THREADING_LAYER": "workqueue", "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run(
        [sys.executable, "-W", "ignore", "-c", _THREADS_SCRIPT],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, (done.returncode, done.stderr[-2000:])
    assert done.stdout.split() == ["failures", "0"], done.stdout


@pytest.mark.parametrize("method", ["ccd", "jt"])
def test_a_batch_over_the_memory_bound_is_refused_from_its_sizes(method: str) -> None:
    rows = 30_000  # x 100,000 links: about 120 GB of (N, n) arrays
    with pytest.raises(ValueError, match=r"N=30000 targets with n_links=100000") as info:
        solve_batch(method, MAX_LINKS, np.ones((rows, 2)), 10.0, max_cycles=1)
    message = str(info.value)
    assert "bytes" in message and f"{MAX_ARRAY_BYTES:,}" in message
    assert "MAX_ARRAY_BYTES" in message


def test_a_batch_under_the_memory_bound_runs() -> None:
    batch = solve_batch("ccd", 1000, np.ones((4, 2)), 10.0, max_cycles=1)
    assert len(batch) == 4


def _million_rows(bad: object, at: int = 999_999) -> list[list[float]]:
    rows = [[1.0, 2.0]] * 1_000_000  # one list object, a million references: built cheaply
    rows[at] = bad  # type: ignore[call-overload]
    return rows


@pytest.mark.slow  # a million rows read by numpy; the 70 000-row case below stays fast
@pytest.mark.parametrize("bad", [[0.0, None], [0.0, 1.0, 2.0], [0.0, 1j], None])
def test_a_million_row_list_with_one_bad_row_names_that_row_briefly(bad: object) -> None:
    with pytest.raises(ValueError, match=r"targets\[999999\] is ") as info:
        solve_batch("ccd", 3, _million_rows(bad), 10.0)
    assert len(str(info.value)) < 1000


def test_a_string_row_in_a_long_list_is_named_briefly() -> None:
    rows = [[1.0, 2.0]] * 100_000
    rows[70_000] = ["1", "2"]
    with pytest.raises(ValueError, match=r"targets\[70000\] is \['1', '2'\]") as info:
        solve_batch("ccd", 3, rows, 10.0)
    assert len(str(info.value)) < 1000


@pytest.mark.slow  # a million-row path
def test_a_long_path_or_start_list_with_one_bad_row_is_named_briefly() -> None:
    with pytest.raises(ValueError, match=r"path\[999999\] is \[0.0, None\]") as info:
        solve_path("ccd", 3, _million_rows([0.0, None]), 10.0)
    assert len(str(info.value)) < 1000
    starts = [[0.0, 0.0, 0.0]] * 50_000
    starts[23_456] = [0.0, "x", 0.0]
    with pytest.raises(ValueError, match=r"q0\[23456\] is \[0.0, 'x', 0.0\]") as info:
        solve_batch("ccd", 3, np.ones((50_000, 2)), 10.0, q0=starts)
    assert len(str(info.value)) < 1000


def test_a_long_list_of_non_finite_rows_is_named_briefly() -> None:
    rows = np.ones((1_000_000, 2))
    rows[::2] = np.nan
    with pytest.raises(ValueError, match=r"path waypoints must be finite: row\(s\) 0, 2,") as info:
        solve_path("ccd", 3, rows, 10.0)
    assert len(str(info.value)) < 1000
