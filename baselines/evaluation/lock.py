"""An output directory: checked writable before any work, then locked to one writer.

The one copy of this plumbing for every command that writes a directory of results
(``nlink-eval paper``, ``nlink-eval policies``, ``nlink-train sweep``):

* :func:`prepare_output_dir(out, files, directories) <prepare_output_dir>` creates ``out`` and
  checks, before any solve or episode, that it and the named outputs in it can be written
  (``ValueError`` naming the path otherwise);
* :func:`refuse_symlink_loop(path, what) <refuse_symlink_loop>` refuses a path that is a symlink
  loop (which ``Path.exists`` reports as missing), for the commands' input paths too;
* :func:`output_lock(out, name=LOCK_NAME, owner="nlink-eval run") <output_lock>` is a context
  manager holding a non-blocking :mod:`filelock` lock on ``out/name`` for the block. A second
  writer is refused at once with :class:`OutputBusyError` (a ``RuntimeError``) whose message
  names the directory and the lock file. The operating system releases the lock when its
  process ends, however it ends (``SIGKILL`` included), so a stale lock file never blocks a later
  run; the file itself stays. A command with its own error types passes ``busy`` (a subclass of
  :class:`OutputBusyError`, built as ``busy(directory, lock_file, owner)``) and ``error`` (built
  from the message, ``ValueError`` by default) for a lock file that cannot be created.

Example (the sweep's lock)::

    with output_lock(out, ".nlink-train-sweep.lock", owner="nlink-train sweep",
                     busy=SweepBusyError, error=lambda text: SweepError(text, "out")):
        ...
"""

from __future__ import annotations

import contextlib
import errno
import os
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

__all__ = [
    "LOCK_NAME",
    "OutputBusyError",
    "output_lock",
    "prepare_output_dir",
    "refuse_symlink_loop",
]

LOCK_NAME = ".nlink-eval.lock"
"""The lock file of an ``nlink-eval`` output directory (:func:`output_lock`); it stays."""


class OutputBusyError(RuntimeError):
    """Another process holds the output directory's lock (:func:`output_lock`).

    Attributes:
        directory: The output directory.
        lock_file: The lock file in it.
    """

    def __init__(
        self, directory: Path, lock_file: Path | None = None, owner: str = "nlink-eval run"
    ) -> None:
        lock_file = lock_file if lock_file is not None else Path(directory) / LOCK_NAME
        super().__init__(
            f"{str(directory)!r} is in use by another {owner} (it holds "
            f"{str(lock_file)!r}); wait for it to finish or choose another --out"
        )
        self.directory = Path(directory)
        self.lock_file = lock_file


def _describe(exc: OSError) -> str:
    return exc.strerror or str(exc)


def refuse_symlink_loop(path: str | Path, what: str) -> None:
    """Refuse a path that is (or lies under) a symlink loop, which ``exists()`` calls missing.

    Raises:
        ValueError: ``"<what> '<path>' is a symlink loop"``.
    """
    try:
        os.stat(path)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise ValueError(f"{what} {str(path)!r} is a symlink loop") from None


def prepare_output_dir(
    out: str | Path, files: Iterable[str] = (), directories: Iterable[str] = ()
) -> Path:
    """Create the output directory ``out`` and check that its outputs can be written.

    The directory is created (with its parents) and a probe file is created in it and removed;
    each of ``files`` that exists must be a file that opens for appending (nothing is
    written), and each of ``directories`` that exists a directory that takes a probe file too.
    This runs before any solve or episode, so that a bad path costs nothing.

    Returns:
        ``out`` as a :class:`~pathlib.Path`.

    Raises:
        ValueError: Naming the path, if ``out`` (or one of the outputs in it) is not a
            directory (a file) that this process can write, or ``out`` is a symlink loop.
    """
    out_dir = Path(out)
    refuse_symlink_loop(out_dir, "output directory")
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"output directory {str(out_dir)!r} exists and is not a directory")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(
            f"cannot create the output directory {str(out_dir)!r}: {_describe(exc)}"
        ) from None
    for directory in (out_dir, *(out_dir / name for name in directories)):
        if not directory.exists():
            continue
        if not directory.is_dir():
            raise ValueError(f"{str(directory)!r} exists and is not a directory")
        probe = directory / f".nlink-eval-probe-{os.getpid()}"
        try:
            probe.touch()
            probe.unlink()
        except OSError as exc:
            raise ValueError(f"cannot write to {str(directory)!r}: {_describe(exc)}") from None
    for name in files:
        path = out_dir / name
        if path.is_dir():
            raise ValueError(f"{str(path)!r} is a directory, not a file")
        if path.exists():
            try:
                with path.open("ab"):
                    pass
            except OSError as exc:
                raise ValueError(f"cannot write to {str(path)!r}: {_describe(exc)}") from None
    return out_dir


@contextlib.contextmanager
def output_lock(
    out_dir: str | Path,
    name: str = LOCK_NAME,
    *,
    owner: str = "nlink-eval run",
    busy: type[OutputBusyError] = OutputBusyError,
    error: Callable[[str], Exception] = ValueError,
) -> Iterator[Path]:
    """Hold the lock of an output directory for the block (one writer per directory).

    Args:
        out_dir: The directory (it must exist).
        name: The lock file's name in it.
        owner: What holds such a lock, for the message (``"nlink-eval run"``).
        busy: The error raised when another process holds it (``busy(dir, file, owner)``).
        error: Builds the error raised when the lock file cannot be created.

    Yields:
        The lock file's path.

    Raises:
        OutputBusyError: (``busy``) If another process (or another lock in this one) holds it.
        ValueError: (``error``) If the lock file cannot be created.
    """
    from filelock import FileLock, Timeout

    directory = Path(out_dir)
    path = directory / name
    lock = FileLock(str(path), timeout=0)
    try:
        lock.acquire()
    except Timeout:  # a TimeoutError, so an OSError: caught first
        raise busy(directory, path, owner) from None
    except OSError as exc:
        raise error(f"cannot create the lock file {str(path)!r}: {_describe(exc)}") from None
    try:
        yield path
    finally:
        lock.release()
