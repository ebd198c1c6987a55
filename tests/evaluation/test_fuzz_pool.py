"""The shared worker pool (:func:`baselines.evaluation.pool.run_pool`) when a worker dies.

A worker killed by a signal (the out-of-memory killer's SIGKILL) fails only the task it ran;
the other tasks, those running beside it and those not started, run and finish in a new pool.
"""

from __future__ import annotations

import os
import signal
import time

import pytest

from baselines.evaluation.pool import WorkerDiedError, run_pool

pytestmark = [
    pytest.mark.pool,
    pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="POSIX signals"),
]


def _task(value: int, doomed: tuple[int, ...], signum: int) -> int:  # runs in the workers
    if value in doomed:
        os.kill(os.getpid(), signum)
        time.sleep(60)  # the signal lands first
    time.sleep(0.2)  # the other worker is still busy when the doomed one dies
    return value * 10


def _die() -> None:  # an initializer: every worker dies before its first task
    os.kill(os.getpid(), signal.SIGKILL)


def _run(
    doomed: tuple[int, ...], signum: int = signal.SIGKILL, tasks: int = 4, **options: object
) -> tuple[dict[int, int], dict[int, BaseException]]:
    results: dict[int, int] = {}
    errors: dict[int, BaseException] = {}
    run_pool(
        _task,
        range(tasks),
        2,
        results.__setitem__,
        args_of=lambda value: (value, doomed, signum),
        on_error=errors.__setitem__,
        **options,  # type: ignore[arg-type]
    )
    return results, errors


@pytest.mark.parametrize("max_tasks_per_child", [None, 1])
def test_a_killed_worker_fails_only_its_own_task(max_tasks_per_child: int | None) -> None:
    results, errors = _run((1,), max_tasks_per_child=max_tasks_per_child)
    assert results == {0: 0, 2: 20, 3: 30}
    assert list(errors) == [1]
    assert isinstance(errors[1], WorkerDiedError)
    assert "its worker process died (killed by signal 9, SIGKILL" in str(errors[1])


def test_two_killed_workers_fail_their_two_tasks_and_no_other() -> None:
    results, errors = _run((0, 3), tasks=6)
    assert results == {1: 10, 2: 20, 4: 40, 5: 50}
    assert sorted(errors) == [0, 3]
    assert all(isinstance(e, WorkerDiedError) for e in errors.values())


def test_a_worker_dead_of_the_pools_own_signal_is_found_by_running_the_suspects_alone() -> None:
    # SIGTERM is what the pool sends the other workers when one dies: a task whose worker dies
    # of it cannot be told from the task beside it, so each of them runs again alone.
    results, errors = _run((2,), signum=signal.SIGTERM)
    assert results == {0: 0, 1: 10, 3: 30}
    assert list(errors) == [2]
    assert "killed by signal 15, SIGTERM)" in str(errors[2])


def test_without_on_error_the_dead_workers_task_is_raised() -> None:
    results: dict[int, int] = {}
    with pytest.raises(WorkerDiedError, match="killed by signal 9"):
        run_pool(_task, range(3), 2, results.__setitem__, args_of=lambda v: (v, (0,), 9))


def test_workers_that_die_before_any_task_fail_every_task_and_do_not_loop() -> None:
    results, errors = _run((), initializer=_die)
    assert results == {}
    assert sorted(errors) == [0, 1, 2, 3]
    assert "before running a task" in str(errors[0])
