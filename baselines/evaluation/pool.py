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
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from multiprocessing.context import SpawnContext
from typing import Any, TypeVar

__all__ = ["run_pool", "sigint_ignored", "spawn_context"]

_Item = TypeVar("_Item")


def spawn_context() -> SpawnContext:
    """The ``spawn`` multiprocessing context of the pool (for queues shared with its workers)."""
    return multiprocessing.get_context("spawn")


def _exit_with_parent(parent: int) -> None:  # pragma: no cover - runs in the workers
    # A worker blocks on its task queue forever once its parent is gone (SIGKILL): leave.
    while True:
        time.sleep(0.5)
        if os.getppid() != parent:
            os._exit(1)


def _init_worker(
    parent: int, initializer: Callable[..., None] | None, initargs: tuple[Any, ...]
) -> None:  # pragma: no cover - runs in the workers
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True).start()
    if initializer is not None:
        initializer(*initargs)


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
        on_error: Called with the item and the exception of a task that raised; ``None``
            re-raises it (the pool stops at the first failure).
        initializer: Run in each worker with ``initargs`` after its SIGINT and parent-death
            set-up (must be picklable: a module-level function).
        initargs: Its arguments.
        max_tasks_per_child: Tasks a worker runs before it is replaced (Python >= 3.11).
        poll: Called every ``poll_interval`` seconds while tasks run.
        poll_interval: Seconds between polls.

    Raises:
        ValueError: If ``workers < 1``.
        Exception: The first task's exception without ``on_error``, or whatever the callbacks
            raise; running tasks are terminated first.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    extra: dict[str, Any] = {}
    if max_tasks_per_child is not None and sys.version_info >= (3, 11):
        extra["max_tasks_per_child"] = max_tasks_per_child
    executor = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=spawn_context(),
        initializer=_init_worker,
        initargs=(os.getpid(), initializer, tuple(initargs)),
        **extra,
    )
    pending: dict[Future[Any], tuple[int, _Item]] = {}
    try:
        with sigint_ignored():  # the workers are spawned by the first submits
            for number, item in enumerate(items):
                pending[executor.submit(fn, *args_of(item))] = (number, item)
        with _deferred_sigint() as interrupted:
            while pending:
                timeout = poll_interval if poll is not None else None
                if interrupted.handler is not None:
                    timeout = _SIGINT_CHECK_S if timeout is None else min(timeout, _SIGINT_CHECK_S)
                done, _ = wait(pending, timeout=timeout, return_when=FIRST_COMPLETED)
                interrupted.deliver()
                if poll is not None:
                    poll()
                for future in sorted(done, key=lambda f: pending[f][0]):
                    _, item = pending.pop(future)
                    exc = future.exception()
                    if exc is None:
                        on_result(item, future.result())
                    elif on_error is None:
                        raise exc
                    else:
                        on_error(item, exc)
    except BaseException:
        # Interrupted or failed: stop the running tasks now rather than wait for them.
        for future in pending:
            future.cancel()
        for process in list((getattr(executor, "_processes", None) or {}).values()):
            with contextlib.suppress(Exception):
                process.terminate()
        raise
    finally:
        executor.shutdown(wait=True, cancel_futures=True)
