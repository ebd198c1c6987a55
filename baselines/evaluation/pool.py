"""One pool of ``spawn`` worker processes, safe on Ctrl-C and on the death of its parent.

The one copy of this plumbing (``nlink-eval paper``'s solves, ``nlink-train sweep``'s trials).
:func:`run_pool` calls ``fn(*args_of(item))`` for every item in at most ``workers`` processes
started with the ``spawn`` method and hands each outcome back in this (the parent) process:

* ``on_result(item, value)`` as each task finishes (in the order they finish; tasks that finish
  together in submission order);
* ``on_error(item, exc)`` for a task that raised. Without ``on_error`` the pool stops at the
  first failure and re-raises it ("stop at the first failure": ``nlink-eval paper`` passes an
  ``on_error`` that raises its own error); an ``on_error`` that returns lets the pool go on with
  the other tasks ("report each failure and go on": the sweep).

Whatever ``on_result``, ``on_error`` or ``poll`` raise, and a ``KeyboardInterrupt`` (Ctrl-C),
stops the pool at once: pending tasks are cancelled and running workers terminated, then the
exception propagates. The workers ignore ``SIGINT`` (Ctrl-C reaches the whole process group;
the parent alone handles it), and ``SIGINT`` is ignored in the parent while they are spawned so
that none prints a traceback. A worker whose parent died (``SIGKILL``) exits by itself within
a second. ``OPENBLAS_NUM_THREADS`` defaults to 1 in the workers (their BLAS threads would
oversubscribe the cores the workers already fill).

A worker that dies (killed by a signal: the out-of-memory killer's ``SIGKILL``) fails only the
task it ran: ``on_error(item, WorkerDiedError(...))`` (raised without ``on_error``). A dead
worker breaks a :class:`~concurrent.futures.ProcessPoolExecutor` whole (every task not finished
gets ``BrokenProcessPool``, the other workers are terminated), so the pool is built again and
the tasks that had not finished, those cut short beside the dead one and those not started, are
submitted again. Each task notes the pid of its worker in shared memory as it starts, and the
dead worker is the one whose exit is not the pool's own ``SIGTERM``. Where none can be told so
(a worker dead of ``SIGTERM`` itself, or dead between two tasks), the tasks that were running
run again one at a time, so that one that kills its worker kills it alone. Workers that die
before any task (in ``initializer``) fail every task left after :data:`_BLAMELESS_BREAKS`
tries in a row.

Options: ``initializer(*initargs)`` runs in each worker after the pool's own set-up (the sweep
stores its progress queue there; a queue must come from :func:`spawn_context`);
``max_tasks_per_child`` (Python >= 3.11; ignored before) gives each task a fresh process;
``poll()`` is called every ``poll_interval`` seconds while waiting and after each batch of
finished tasks (the sweep drains its progress queue there).

``workers`` is used as given: cap it first with :func:`baselines.cores.check_workers` (the one
definition of the available cores, :func:`baselines.cores.available_cores`).

Example::

    run_pool(solve_key, keys, 4, sink, args_of=lambda key: (key, grid), on_error=fail)
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing.context import SpawnContext
from typing import Any, Generic, TypeVar

__all__ = ["WorkerDiedError", "run_pool", "sigint_ignored", "spawn_context"]

_Item = TypeVar("_Item")

_BLAMELESS_BREAKS = 3
"""Pool breaks in a row with no task to blame (workers dead before a task) before giving up."""


class WorkerDiedError(RuntimeError):
    """The worker process of a task died (killed by a signal, or exited) while it ran the task."""


def spawn_context() -> SpawnContext:
    """The ``spawn`` multiprocessing context of the pool (for queues shared with its workers)."""
    return multiprocessing.get_context("spawn")


def _exit_with_parent(parent: int) -> None:  # pragma: no cover - runs in the workers
    # A worker blocks on its task queue forever once its parent is gone (SIGKILL): leave.
    while True:
        time.sleep(0.5)
        if os.getppid() != parent:
            os._exit(1)


_STARTED: Any = None
"""In a worker: the pool's shared array of the pid that runs each task (by task number)."""


def _init_worker(
    parent: int,
    started: Any,
    initializer: Callable[..., None] | None,
    initargs: tuple[Any, ...],
) -> None:  # pragma: no cover - runs in the workers
    global _STARTED
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True).start()
    _STARTED = started
    if initializer is not None:
        initializer(*initargs)


def _tracked(number: int, fn: Callable[..., Any], *args: Any) -> Any:  # pragma: no cover
    # Noted before the task (one aligned store, no lock or pipe a death could leave dirty): if
    # this worker dies, the parent knows which task it ran.
    _STARTED[number] = os.getpid()
    return fn(*args)


@contextlib.contextmanager
def sigint_ignored() -> Iterator[None]:
    """Ignore ``SIGINT`` for the block (in the main thread; elsewhere it cannot be changed).

    Processes spawned in the block inherit it, so that a Ctrl-C while they start prints no
    traceback from them.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _single(item: Any) -> tuple[Any, ...]:
    return (item,)


# How often the wait loop looks for a deferred Ctrl-C [s].
_SIGINT_CHECK_S = 0.1


class _Interrupted:
    """A Ctrl-C that arrived while the pool waited, delivered at a safe point."""

    def __init__(self, handler: Callable[..., Any] | None) -> None:
        self.handler = handler
        self.arrived = threading.Event()

    def note(self, signum: int, frame: Any) -> None:
        self.arrived.set()

    def deliver(self) -> None:
        """Run the caller's own SIGINT handler now (Python's raises ``KeyboardInterrupt``)."""
        if self.handler is not None and self.arrived.is_set():
            self.arrived.clear()
            self.handler(signal.SIGINT, None)


@contextlib.contextmanager
def _deferred_sigint() -> Iterator[_Interrupted]:
    """Hold a Ctrl-C back while the pool waits, so that it lands between waits, not in one.

    :func:`concurrent.futures.wait` takes the lock of every pending future one by one before it
    waits; a ``KeyboardInterrupt`` raised while it takes them leaves those it took held for
    good, and the executor's shutdown then blocks for ever on a future's lock (a runner
    signalled just after a row, when it goes back into ``wait`` over many futures, hung so).
    The handler here only notes the signal; :meth:`_Interrupted.deliver` runs the caller's
    handler after ``wait`` has returned. Off the main thread, or where Ctrl-C is ignored or not
    a Python handler, nothing is changed.
    """
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.getsignal(signal.SIGINT)
    if not callable(previous):
        yield _Interrupted(None)
        return
    interrupted = _Interrupted(previous)
    signal.signal(signal.SIGINT, interrupted.note)
    try:
        yield interrupted
    finally:
        signal.signal(signal.SIGINT, previous)
        interrupted.deliver()


def run_pool(
    fn: Callable[..., Any],
    items: Iterable[_Item],
    workers: int,
    on_result: Callable[[_Item, Any], None],
    *,
    args_of: Callable[[_Item], tuple[Any, ...]] = _single,
    on_error: Callable[[_Item, BaseException], None] | None = None,
    initializer: Callable[..., None] | None = None,
    initargs: tuple[Any, ...] = (),
    max_tasks_per_child: int | None = None,
    poll: Callable[[], None] | None = None,
    poll_interval: float = 0.5,
) -> None:
    """Run ``fn(*args_of(item))`` for every item in a pool of ``workers`` spawned processes.

    Args:
        fn: A module-level function (pickled by reference into the workers).
        items: The tasks, submitted in order.
        workers: Processes, >= 1 (cap it with :func:`baselines.cores.check_workers`).
        on_result: Called in this process with each task's item and return value.
        args_of: The arguments of ``fn`` for an item (by default the item alone).
        on_error: Called with the item and the exception of a task that raised, or a
            :class:`WorkerDiedError` for a task whose worker died; ``None`` re-raises it (the
            pool stops at the first failure).
        initializer: Run in each worker with ``initargs`` after its SIGINT and parent-death
            set-up (must be picklable: a module-level function).
        initargs: Its arguments.
        max_tasks_per_child: Tasks a worker runs before it is replaced (Python >= 3.11).
        poll: Called every ``poll_interval`` seconds while tasks run.
        poll_interval: Seconds between polls.

    Raises:
        ValueError: If ``workers < 1``.
        Exception: The first task's exception (or :class:`WorkerDiedError`) without
            ``on_error``, or whatever the callbacks raise; running tasks are terminated first.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    extra: dict[str, Any] = {}
    if max_tasks_per_child is not None and sys.version_info >= (3, 11):
        extra["max_tasks_per_child"] = max_tasks_per_child
    tasks = list(items)
    pool = _Pool(
        fn,
        tasks,
        workers,
        on_result,
        args_of,
        on_error,
        (initializer, tuple(initargs)),
        extra,
        poll,
        poll_interval,
        # One pid per task, written by its worker as it starts (no lock: one writer a slot).
        spawn_context().Array("q", max(1, len(tasks)), lock=False),
    )
    with _deferred_sigint() as interrupted:
        pool.run(interrupted)


@dataclass(frozen=True)
class _Unfinished:
    """A task a broken pool left unfinished: whether it started, and its worker's exit code."""

    number: int
    started: bool
    exitcode: int | None

    @property
    def died(self) -> bool:
        """Its worker died of something else than the pool's terminate (``SIGTERM``)."""
        return self.started and self.exitcode is not None and self.exitcode != -signal.SIGTERM


def _death(exitcode: int | None) -> str:
    """Why a worker died, from its exit code: ``killed by signal 9, SIGKILL (...)``."""
    if exitcode is None:
        return "its worker process died"
    if exitcode >= 0:
        return f"its worker process died (exit status {exitcode})"
    try:
        name = signal.Signals(-exitcode).name
    except ValueError:
        name = "an unknown signal"
    oom = "; the out-of-memory killer sends it" if -exitcode == signal.SIGKILL else ""
    return f"its worker process died (killed by signal {-exitcode}, {name}{oom})"


@dataclass
class _Pool(Generic[_Item]):
    """:func:`run_pool`'s state: the tasks, the callbacks, and the rounds of executors."""

    fn: Callable[..., Any]
    items: Sequence[_Item]
    workers: int
    on_result: Callable[[_Item, Any], None]
    args_of: Callable[[_Item], tuple[Any, ...]]
    on_error: Callable[[_Item, BaseException], None] | None
    initializer: tuple[Callable[..., None] | None, tuple[Any, ...]]
    extra: dict[str, Any]
    poll: Callable[[], None] | None
    poll_interval: float
    started: Any

    def fail(self, number: int, exc: BaseException) -> None:
        """Hand a task's failure to ``on_error``, or raise it."""
        if self.on_error is None:
            raise exc
        self.on_error(self.items[number], exc)

    def _deliver(self, number: int, future: Future[Any]) -> None:
        exc = future.exception()
        if exc is None:
            self.on_result(self.items[number], future.result())
        else:
            self.fail(number, exc)

    def run(self, interrupted: _Interrupted) -> None:
        """Every task, in as many executors as dead workers make it take."""
        numbers = list(range(len(self.items)))
        alone: list[int] = []  # tasks to run one at a time: one of them killed its worker
        blameless = 0
        while numbers or alone:
            batch = [alone.pop(0)] if alone else numbers
            workers = 1 if len(batch) == 1 else self.workers
            left = self._round(batch, workers, interrupted)
            started = [task for task in left if task.started]
            blamed = [task for task in left if task.died]
            if not blamed and workers == 1:  # one worker: its task is the one to blame
                blamed = started
            blameless = 0 if started or not left else blameless + 1
            if blameless >= _BLAMELESS_BREAKS:
                waiting = [] if batch is numbers else numbers
                for number in [task.number for task in left] + alone + waiting:
                    self.fail(
                        number,
                        WorkerDiedError(
                            f"the pool's worker processes died {blameless} times in a row "
                            "before running a task"
                        ),
                    )
                return
            for task in blamed:
                self.fail(task.number, WorkerDiedError(_death(task.exitcode)))
            if not blamed and started:
                # Every worker ended as the pool ends them (SIGTERM): which of the tasks killed
                # its worker shows when each runs alone.
                alone += [task.number for task in started]
            again = [t.number for t in left if t not in blamed and t.number not in alone]
            if batch is numbers:
                numbers = again
            else:
                alone[:0] = again  # an unstarted task run alone: try it again

    def _round(
        self, numbers: Sequence[int], workers: int, interrupted: _Interrupted
    ) -> list[_Unfinished]:
        """Run ``numbers`` in one executor; the tasks it left unfinished when a worker died."""
        executor = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=spawn_context(),
            initializer=_init_worker,
            initargs=(os.getpid(), self.started, *self.initializer),
            **self.extra,
        )
        pending: dict[Future[Any], int] = {}
        processes: dict[int, Any] = {}
        unsubmitted: list[int] = []
        try:
            with sigint_ignored():  # the workers are spawned by the first submits
                for position, number in enumerate(numbers):
                    self.started[number] = 0
                    try:
                        future = executor.submit(
                            _tracked, number, self.fn, *self.args_of(self.items[number])
                        )
                    except BrokenProcessPool:  # a worker died already
                        unsubmitted = list(numbers[position:])
                        break
                    pending[future] = number
            broken = bool(unsubmitted)
            while pending and not broken:
                timeout = self.poll_interval if self.poll is not None else None
                if interrupted.handler is not None:
                    timeout = _SIGINT_CHECK_S if timeout is None else min(timeout, _SIGINT_CHECK_S)
                done, _ = wait(pending, timeout=timeout, return_when=FIRST_COMPLETED)
                processes.update(_workers_of(executor))
                interrupted.deliver()
                if self.poll is not None:
                    self.poll()
                for future in sorted(done, key=pending.__getitem__):
                    if isinstance(future.exception(), BrokenProcessPool):
                        broken = True
                    else:
                        self._deliver(pending.pop(future), future)
            if not broken:
                return []
            processes.update(_workers_of(executor))
            # The executor marks every task and joins its workers: their exit codes are known.
            executor.shutdown(wait=True)
            left = []
            for future in sorted(pending, key=pending.__getitem__):
                number = pending.pop(future)
                if future.done() and not isinstance(future.exception(), BrokenProcessPool):
                    self._deliver(number, future)
                    continue
                pid = self.started[number]
                process = processes.get(pid) if pid else None
                exitcode = None if process is None else process.exitcode
                left.append(_Unfinished(number, bool(pid), exitcode))
            return left + [_Unfinished(number, False, None) for number in unsubmitted]
        except BaseException:
            # Interrupted or failed: stop the running tasks now rather than wait for them.
            for future in pending:
                future.cancel()
            for process in _workers_of(executor).values():
                with contextlib.suppress(Exception):
                    process.terminate()
            raise
        finally:
            executor.shutdown(wait=True, cancel_futures=True)


def _workers_of(executor: ProcessPoolExecutor) -> dict[int, Any]:
    """The executor's worker processes by pid (it keeps no public list of them)."""
    return dict(getattr(executor, "_processes", None) or {})
