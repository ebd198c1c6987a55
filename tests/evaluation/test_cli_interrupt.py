"""``nlink-eval paper`` killed mid-run (SIGKILL, Ctrl-C), then ``--resume``: every solve once.

One output directory goes through four interrupted runs of ``nlink-eval paper --quick`` in
subprocesses (each in its own session, so that Ctrl-C can reach its whole process group as a
terminal's would): SIGKILL with 1 worker, Ctrl-C with 1 and with 2 workers, SIGKILL of the
runner alone with 2 workers (its workers must leave by themselves). Each run is signalled as
soon as it has appended a row; before each run but the first, the file is cut back to 30 rows
and half a line, and the distribution study's file to its header, so that a signalled run has at
least 120 solves and the study left (it cannot end before its signal lands). While the first run
runs, a second writer is refused. A last ``--resume`` completes the grid, and ``results.csv``
then holds every solve exactly once, with the values of a clean run in every column but
``time_s``.

Why this test failed in full runs (three of five): a Ctrl-C that lands while the runner's main
thread is inside ``concurrent.futures.wait`` (which takes the lock of every pending future, one
by one) can leave a future's lock held; the pool's manager thread then blocks forever on that
lock in ``executor.shutdown(cancel_futures=True)``, and the runner never exits. The test signals
right after a row is written, which is when the runner goes back into ``wait`` over its 120
pending futures, so a loaded machine hit it often. That is the runner's to fix (a Ctrl-C
must not raise inside ``wait``); this test fails on it, naming the hang, rather than rerunning.
"""

from __future__ import annotations

import dataclasses
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest

from baselines.evaluation.cli import main
from baselines.evaluation.grid import QUICK_GRID
from baselines.evaluation.results_csv import read_results, scan_results
from baselines.evaluation.runner import RESULTS_NAME
from tests.evaluation.cli_child import start_cli

WAIT_S = 120  # generous bounds on a loaded machine; nothing asserts on time

pytestmark = [
    pytest.mark.skipif(not hasattr(os, "killpg"), reason="POSIX process groups"),
    pytest.mark.subprocess,
    pytest.mark.pool,
    pytest.mark.slow,
]


def _lines(path: Path) -> int:
    try:
        return path.read_bytes().count(b"\n")
    except FileNotFoundError:
        return 0


def _start(out: Path, workers: int, resume: bool) -> subprocess.Popen[str]:
    argv = ["paper", "--quick", "--no-progress", "--workers", str(workers), "--out", str(out)]
    return start_cli([*argv, *(["--resume"] if resume else [])])


def _wait_for_a_new_row(process: subprocess.Popen[str], results: Path, lines: int) -> None:
    deadline = time.monotonic() + WAIT_S
    while _lines(results) <= lines:
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "no row appeared"
        time.sleep(0.01)


def _wait_for_the_group_to_end(group: int) -> None:
    deadline = time.monotonic() + WAIT_S
    try:
        while time.monotonic() < deadline:
            os.killpg(group, 0)  # raises once no process of the group is left
            time.sleep(0.1)
        pytest.fail("the run's workers outlived it")
    except ProcessLookupError:
        pass


def _leave_work(results: Path, rows: int = 30) -> None:
    """Keep the first ``rows`` rows and half of the next line, so the next run has work left;
    empty the distribution study's file (its header kept).

    A run signalled late (writing its report) may have finished every solve; this puts the
    file back to an earlier state of an interrupted run.
    """
    lines = results.read_bytes().splitlines(keepends=True)
    if len(lines) > rows + 2:
        cut = lines[rows + 1]
        results.write_bytes(b"".join(lines[: rows + 1]) + cut[: len(cut) // 2])
    # The distribution study is work left too (its rows are only resumed, not compared here):
    # without it a resumed run may end before a signal sent from a loaded machine lands.
    study = results.parent / "distribution.csv"
    if study.exists():
        header = study.read_bytes().splitlines(keepends=True)[:1]
        study.write_bytes(b"".join(header))


def _no_time(row):
    return dataclasses.replace(row, time_s=0.0)


def test_killed_and_interrupted_runs_resume_to_every_solve_once(quick_run, tmp_path, capsys):
    out = tmp_path / "killed"
    results = out / RESULTS_NAME
    first = True
    for sig, workers, whole_group in (
        (signal.SIGKILL, 1, True),
        (signal.SIGINT, 1, True),
        (signal.SIGINT, 2, True),
        (signal.SIGKILL, 2, False),
    ):
        if not first:
            _leave_work(results)
        before = len({row.key for _, row in scan_results(results)[0]}) if not first else 0
        process = _start(out, workers, resume=not first)
        try:
            _wait_for_a_new_row(process, results, _lines(results))
            if first:  # a second writer on the same directory is refused, naming it
                assert main(["paper", "--quick", "--resume", "--out", str(out)]) == 2
                assert str(out) in capsys.readouterr().err
                first = False
            if whole_group:
                os.killpg(process.pid, sig)  # Ctrl-C reaches the workers too
            else:
                process.send_signal(sig)
            try:
                _, err = process.communicate(timeout=WAIT_S)
            except subprocess.TimeoutExpired:
                pytest.fail(
                    f"{sig.name} with {workers} worker(s): the run did not end within {WAIT_S} s "
                    "of the signal (a runner stuck in its pool's shutdown; see the docstring)"
                )
            _wait_for_the_group_to_end(process.pid)
        finally:
            if process.poll() is None or sig == signal.SIGKILL:
                try:
                    os.killpg(process.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                process.wait()
        if sig == signal.SIGKILL:
            assert process.returncode == -signal.SIGKILL
            continue
        assert process.returncode == 130, err
        assert "Traceback" not in err and "Error" not in err, err
        message = [line for line in err.splitlines() if line.strip()]
        assert len(message) == 1, err
        found = re.fullmatch(
            rf"nlink-eval paper: interrupted: (\d+) solve\(s\) of this run written to "
            rf"{re.escape(str(results))} \((\d+) rows in all\); rerun with --resume to continue",
            message[0],
        )
        assert found, message[0]
        rows = {row.key for row in read_results(results)[0]}
        assert (int(found[1]), int(found[2])) == (len(rows) - before, len(rows))
    # The last --resume completes the grid: every solve exactly once, as a clean run has it.
    assert main(["paper", "--quick", "--resume", "--no-progress", "--out", str(out)]) == 0
    rows, dropped = read_results(results)
    assert dropped == 0
    assert sorted(row.key for row in rows) == sorted(QUICK_GRID.keys())
    clean = {row.key: row for row in read_results(quick_run / RESULTS_NAME)[0]}
    for row in rows:
        assert _no_time(row) == _no_time(clean[row.key]), row.key
