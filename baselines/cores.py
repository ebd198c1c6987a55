"""The CPU cores this process may use, and a ``workers`` argument checked against them.

One definition for every parallel part of the project: ``solve_batch``'s threads
(:func:`run_threads`), the worker pool of ``nlink-eval paper`` and ``nlink-train sweep``.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import os
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

__all__ = ["available_cores", "check_workers", "run_threads"]


def available_cores() -> int:
    """The CPU cores this process may run on (at least 1).

    :func:`os.process_cpu_count` where there is one (Python 3.13), else the affinity mask
    (:func:`os.sched_getaffinity`), else :func:`os.cpu_count`.
    """
    count: int | None = None
    counter = getattr(os, "process_cpu_count", None)
    if counter is not None:
        count = counter()
    elif hasattr(os, "sched_getaffinity"):
        with contextlib.suppress(OSError):
            count = len(os.sched_getaffinity(0))
    if not count:
        count = os.cpu_count()
    return max(1, count or 1)


def check_workers(workers: object, *, name: str = "workers", stacklevel: int = 3) -> int:
    """``workers`` as a count of at most :func:`available_cores` (``None``: every core).

    Args:
        workers: ``None`` or an integer >= 1 (a numpy integer too; not a bool).
        name: The argument's name in the error message.
        stacklevel: Passed to :func:`warnings.warn` (the caller's caller by default).

    Returns:
        The count to use: ``workers`` capped at the available cores, with a warning when capped.

    Raises:
        ValueError: ``workers`` is not ``None`` nor an integer >= 1.
    """
    cores = available_cores()
    if workers is None:
        return cores
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"{name} must be None or an integer >= 1, got {workers!r}")
    if workers > cores:
        warnings.warn(
            f"{name}={workers} exceeds the {cores} CPU core(s) available: using {cores}",
            stacklevel=stacklevel,
        )
        return cores
    return int(workers)


def run_threads(kernel: Callable[..., Any], calls: Sequence[tuple[Any, ...]]) -> None:
    """``kernel(*args)`` for every ``args`` of ``calls``, each on its own Python thread.

    For compiled kernels that release the GIL (``nogil``): the threads then run side by side;
    one call runs in this thread. An exception of a call is raised here once all have ended.
    """
    if len(calls) == 1:
        kernel(*calls[0])
        return
    with concurrent.futures.ThreadPoolExecutor(len(calls)) as pool:
        for done in [pool.submit(kernel, *args) for args in calls]:
            done.result()
