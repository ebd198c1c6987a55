"""The env's kernels as Python calls them: compiled when numba's cache holds them, else interpreted.

A :class:`KernelSet` holds the entry kernels that Python code calls, one per module that has
them (``chain_env._step.KERNELS``: the step and the resets; ``chain_env.reward``'s batched
reward); a caller writes ``_step.KERNELS.step_single(...)``. On the first such call of a
process, :data:`SWITCH` binds every set, once:

* **compiled** (the numba dispatchers, which load their machine code from the cache) if the
  cache is warm: the marker :func:`chain_env.warmup.main` writes after compiling every env
  kernel is there and names this numba, this Python, this CPU and the modification time and
  size of every source file of ``chain_env`` (as numba's own index does, so an edited source
  or another numba is never taken as warm); or if ``NLINKCHAIN_COMPILE=foreground``: then a
  kernel compiles on its first call, in the calling process, as numba does on its own;
* **interpreted** otherwise (a fresh installation, a new container, a user's CI): the same
  kernels' Python bodies (:mod:`chain_env._twins`, the same bits), while a background process,
  ``python -m chain_env.warmup --background``, compiles every env kernel into the same cache
  (one per cache directory at a time, under a file lock: a process that finds it taken waits
  for the compiler that holds it instead of starting one). When it has finished, a thread of
  this process rebinds the sets to the compiled kernels, which load from the cache on
  their next call. If it fails, they are rebound all the same (they compile in this process
  on their next call, as in foreground mode) and a ``RuntimeWarning`` names the compiler's
  log.

The rebinding is one attribute per kernel, so a call in flight finishes where it started and
the next one takes the compiled kernel; every kernel keeps its state in the caller's arrays,
so the switch, mid-episode or not, changes no result.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import threading
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numba
from filelock import FileLock, Timeout
from numba.core.dispatcher import Dispatcher
from numba.core.registry import cpu_target

from chain_env._twins import entry

__all__ = [
    "COMPILE_MODES",
    "SWITCH",
    "KernelSet",
    "Switch",
    "bound",
    "compile_mode",
    "is_warm",
    "marker_key",
    "write_marker",
]

COMPILE_MODES = ("background", "foreground")
"""Values of ``NLINKCHAIN_COMPILE`` (default ``background``)."""

MARKER = "nlinkchain-warm.json"
LOCK = "nlinkchain-compile.lock"
LOG = "nlinkchain-compile.log"
_PACKAGE = Path(__file__).resolve().parent


def compile_mode() -> str:
    """``NLINKCHAIN_COMPILE``: ``"background"`` (the default, also when empty) or ``"foreground"``.

    Raises:
        ValueError: On another value.
    """
    mode = os.environ.get("NLINKCHAIN_COMPILE") or "background"
    if mode not in COMPILE_MODES:
        raise ValueError(f"NLINKCHAIN_COMPILE must be one of {COMPILE_MODES}, got {mode!r}")
    return mode


def marker_key() -> dict[str, Any]:
    """What the cache's machine code depends on: numba, Python, the CPU, the sources (now)."""
    sources = {}
    for path in sorted(_PACKAGE.rglob("*.py")):
        stat = path.stat()
        sources[str(path.relative_to(_PACKAGE))] = [stat.st_mtime, stat.st_size]
    return {
        "numba": numba.__version__,
        "python": sys.version,
        "cpu": [str(part) for part in cpu_target.target_context.codegen().magic_tuple()],
        "sources": sources,
    }


def is_warm(directory: Path) -> bool:
    """Whether ``directory`` has the marker of a finished compile of these sources (no compile)."""
    try:
        marker = json.loads((directory / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return marker == marker_key()


def write_marker(directory: Path, key: dict[str, Any] | None = None) -> None:
    """Say that every env kernel of these sources is in ``directory``'s cache (atomically).

    Args:
        directory: The cache directory.
        key: :func:`marker_key` as it was when the compile started (default: now), so that a
            source edited during the compile leaves a marker that no longer matches.
    """
    directory.mkdir(parents=True, exist_ok=True)
    temporary = directory / f"{MARKER}.{os.getpid()}.tmp"
    temporary.write_text(json.dumps(marker_key() if key is None else key), encoding="utf-8")
    os.replace(temporary, directory / MARKER)


def compile_lock(directory: Path) -> FileLock:
    """The lock that one compiler of ``directory``'s kernels holds."""
    directory.mkdir(parents=True, exist_ok=True)
    return FileLock(str(directory / LOCK))


class KernelSet:
    """Entry kernels of one module, bound as :data:`SWITCH` says (module docstring).

    ``KernelSet(step_single, ...)`` then ``kernels.step_single(...)``: before the process's
    first call nothing is bound, and the first one makes :data:`SWITCH` decide.
    """

    def __init__(self, *dispatchers: Dispatcher, switch: Switch | None = None) -> None:
        self._entries = {dispatcher.__name__: dispatcher for dispatcher in dispatchers}
        self._switch = SWITCH if switch is None else switch
        self._switch.register(self)

    def __getattr__(self, name: str) -> Callable[..., Any]:
        # Only for an attribute not set yet: an entry before the first binding.
        entries = self.__dict__.get("_entries")
        if entries is None or name not in entries:
            raise AttributeError(name)
        self.__dict__["_switch"].start()
        return self.__dict__[name]

    def bind(self, compiled: bool | None) -> None:
        """Bind every entry to its dispatcher (``compiled``), its twin, or nothing (``None``)."""
        for name, dispatcher in self._entries.items():
            if compiled is None:
                self.__dict__.pop(name, None)
            else:
                setattr(self, name, dispatcher if compiled else entry(dispatcher))

    def dispatchers(self) -> list[Dispatcher]:
        """The numba dispatchers of the entries."""
        return list(self._entries.values())


class Switch:
    """Which kernels every :class:`KernelSet` of the process runs, and the background compile.

    Attributes:
        mode: ``None`` before the first call, then ``"interpreted"`` or ``"compiled"``.
        failure: Why the background compile failed, or ``None``.
        command: The background compiler's command line.
        directory: Where the marker, the lock and the log are (``None``: the kernels' numba
            cache directory).
    """

    def __init__(self) -> None:
        self._sets: list[KernelSet] = []
        self._lock = threading.RLock()
        self._switched = threading.Event()
        self.compiler: subprocess.Popen[bytes] | None = None
        self.mode: str | None = None
        self.failure: str | None = None
        self.command = [sys.executable, "-m", "chain_env.warmup", "--background"]
        self.directory: Path | None = None

    def after_fork(self) -> None:
        """In a forked child: decide again at its first call (the watcher did not fork).

        A child forked while the kernels run interpreted (``SubprocVecEnv`` workers on
        ``fork``) would otherwise stay interpreted: its first call checks the marker again
        and, if the cache is still cold, waits for the compiler that holds the lock.
        """
        self._lock = threading.RLock()  # one held by another thread at the fork stays held
        if self.mode == "interpreted":
            self._switched = threading.Event()
            self.compiler = None
            self._bind(None)

    def register(self, kernels: KernelSet) -> None:
        """Add a set (bound at once if the others already are)."""
        with self._lock:
            self._sets.append(kernels)
            if self.mode is not None:
                kernels.bind(self.mode == "compiled")

    def dispatchers(self) -> list[Dispatcher]:
        """The entries of every set."""
        with self._lock:
            return [d for kernels in self._sets for d in kernels.dispatchers()]

    def cache_directory(self) -> Path:
        """The directory of the marker: :attr:`directory`, or numba's cache of the kernels."""
        if self.directory is not None:
            return self.directory
        with self._lock:
            first = self._sets[0].dispatchers()[0]
        return Path(first._cache.cache_path)

    def start(self) -> str:
        """Bind the kernels if not yet done (and start the background compile): the mode.

        Raises:
            ValueError: On an invalid ``NLINKCHAIN_COMPILE``.
        """
        with self._lock:
            if self.mode is None:
                try:
                    directory: Path | None = self.cache_directory()
                except (AttributeError, TypeError):  # no on-disk cache: nothing to wait for
                    directory = None
                if compile_mode() == "foreground" or directory is None or is_warm(directory):
                    self.use_compiled()
                else:
                    self._bind("interpreted")
                    self._launch()
            return self.mode  # type: ignore[return-value]

    def use_compiled(self) -> None:
        """Bind the compiled kernels now (they compile or load on their next call)."""
        self._bind("compiled")
        self._switched.set()

    def use_interpreted(self) -> None:
        """Bind the interpreted kernels now, with no background compile (tests, debugging)."""
        self._bind("interpreted")

    def wait(self, timeout: float | None = None) -> bool:
        """Wait until the compiled kernels are bound; ``False`` if ``timeout`` passed first."""
        return self._switched.wait(timeout)

    def _bind(self, mode: str | None) -> None:
        with self._lock:
            self.mode = mode
            for kernels in self._sets:
                kernels.bind(None if mode is None else mode == "compiled")

    def _launch(self) -> None:
        """Start the background compiler, or wait for the one that holds the lock."""
        directory = self.cache_directory()
        try:
            lock = compile_lock(directory)
            try:
                lock.acquire(timeout=0)
            except Timeout:  # another process compiles into this cache: wait for it
                waiter = threading.Thread(target=self._watch_lock, args=(lock,), daemon=True)
            else:
                lock.release()
                self.compiler = _spawn(self.command, directory)
                waiter = threading.Thread(target=self._watch_process, daemon=True)
        except OSError as error:  # no process, no lock: compile here instead
            self._fail(f"it could not start ({error})")
            return
        waiter.start()

    def _watch_process(self) -> None:
        assert self.compiler is not None  # set before this thread starts
        code = self.compiler.wait()
        # It leaves at once if it finds another compiler (started at the same moment) at work.
        with compile_lock(self.cache_directory()):
            pass
        self._finish(
            f"exit status {code}"
            if code
            else "it left no marker of these sources (one changed while it compiled?)"
        )

    def _watch_lock(self, lock: FileLock) -> None:
        with lock:  # the other compiler has finished (or died) when it is ours
            pass
        self._finish("the other process's compile left no marker")

    def _finish(self, reason: str) -> None:
        if is_warm(self.cache_directory()):
            self._preload()
            self.use_compiled()
        else:
            self._fail(reason)

    def _preload(self) -> None:
        """Load the cached machine code here, in the watcher thread, before the switch.

        numba's CPU target (its first use in the process: about 0.8 s) and each cached
        signature of every entry (a few ms each): done here, the switch costs the caller's
        thread nothing. Only the signatures whose index entries match this source and CPU
        are loaded, so this never compiles; if numba's private cache API differs, the
        kernels load on their first call instead.
        """
        try:
            cpu_target.target_context.refresh()
            codegen = cpu_target.target_context.codegen()
            for dispatcher in self.dispatchers():
                cache = dispatcher._cache
                for key in list(cache._cache_file._load_index()):
                    signature = key[0]
                    if cache._index_key(signature, codegen) == key:
                        dispatcher.compile(signature)
        except Exception:  # an optimisation only: the first call loads instead
            return

    def _fail(self, reason: str) -> None:
        log = self.cache_directory() / LOG
        self.failure = f"the background compile of chain_env's kernels failed: {reason}"
        warnings.warn(
            f"{self.failure} (its output: {log}); they compile in this process instead",
            RuntimeWarning,
            stacklevel=1,
        )
        self.use_compiled()


def _spawn(command: list[str], directory: Path) -> subprocess.Popen[bytes]:
    """Start ``command`` detached, its output into the log, this ``chain_env`` importable.

    It runs in the package's parent directory: ``python -m`` puts its working directory first
    on ``sys.path``, so a caller's directory that holds another ``chain_env`` (a clone of the
    project beside an installed one) would have it compile that one and mark another cache.
    """
    environment = dict(os.environ)
    path = environment.get("PYTHONPATH")
    root = str(_PACKAGE.parent)
    environment["PYTHONPATH"] = root if not path else f"{root}{os.pathsep}{path}"
    with open(directory / LOG, "ab") as log:  # appended: compilers started together share it
        return subprocess.Popen(
            command,
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            env=environment,
            cwd=root,
            # Its own session: a Ctrl-C of this program does not stop it halfway; it finishes
            # filling the cache for the next process.
            start_new_session=True,
        )


SWITCH = Switch()
"""The one switch of the process."""

if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=SWITCH.after_fork)


@contextlib.contextmanager
def bound(mode: str) -> Iterator[Switch]:
    """Every kernel set bound to ``mode`` (``"interpreted"`` or ``"compiled"``) for a block.

    Raises:
        ValueError: On another ``mode``.
    """
    if mode not in ("interpreted", "compiled"):
        raise ValueError(f"mode must be 'interpreted' or 'compiled', got {mode!r}")
    before = SWITCH.mode
    SWITCH._bind(mode)
    try:
        yield SWITCH
    finally:
        SWITCH._bind(before)  # None: unbound again, the next call decides
