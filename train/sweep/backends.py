"""The backends of a sweep: where its trials run, and the run files a remote worker sends.

* :func:`run_local`: the trials in a pool of spawned processes, one fresh process per trial
  (:func:`baselines.evaluation.pool.run_pool`: Ctrl-C and the death of the driver stop them);
* :func:`run_ray`: each trial a Ray task (``num_cpus=1``), at most ``workers`` in flight, on a
  local Ray instance or the cluster at ``--ray-address`` (:func:`ray_session`).

A worker reports its trial's timesteps through a queue (``(index, steps)``; ``0``: it started)
that the driver drains into the sweep's progress. A Ray worker that does not see the sweep
directory (another node, no shared file system: its token file is not there) trains in a
temporary directory and returns the run's files (:func:`pack`), which the driver writes into
the sweep directory (:func:`unpack`). A Ray trial's ``config.json`` names the node that ran it
(:data:`NODE_KEY`: Ray's node id and the host name). A node started with
:data:`SEND_FILES_ENV` set to ``1`` in its environment sends the files even where it sees the
sweep directory (a node whose file at that path is not the driver's; and the two-node test
cluster on one machine, whose second node so takes the path of a machine of its own).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from baselines.evaluation.pool import run_pool, spawn_context
from baselines.evaluation.table import write_atomic
from train.config import CONFIG_FILE, Args
from train.sweep.progress import SweepProgress
from train.sweep.settings import (
    SCALE_INSTALL,
    BackendUnavailableError,
    RayConnectError,
    Trial,
    run_name,
)

__all__ = [
    "NODE_KEY",
    "SEND_FILES_ENV",
    "TOKEN_FILE",
    "Sink",
    "execute_trial",
    "handshake",
    "import_ray",
    "pack",
    "ray_session",
    "ray_trial",
    "record_node",
    "run_local",
    "run_ray",
    "unpack",
]

TOKEN_FILE = ".nlink-train-sweep.token"
"""A file of the sweep directory whose content tells a Ray worker that it sees the directory."""
NODE_KEY = "node"
"""The key of a Ray trial's ``config.json`` that names its node: ``{"backend": "ray",
"node_id": ..., "hostname": ..., "files": "sent" or "written"}``."""
SEND_FILES_ENV = "NLINK_SWEEP_SEND_FILES"
"""A Ray worker whose environment sets this to ``1`` sends its run's files to the driver."""
_PROBE_TIMEOUT_S = 5.0

Sink = Callable[[Trial, "Mapping[str, bytes] | None", "str | None"], None]
"""``sink(trial, files, error)``: a trial ended (files from a remote worker, or None)."""

Report = Callable[[int], None]


def execute_trial(args_json: Mapping[str, Any], report: Report | None) -> None:
    """Train and evaluate one run in this process (``report(0)`` first, then its steps).

    Whatever the run directory holds is removed first: the driver discarded every unfinished
    run before the sweep's first trial, so what lies there is an earlier attempt of this trial
    in this sweep (its worker terminated when another worker of the pool died; the pool runs it
    again), perhaps with a model that would make the trainer refuse the directory.

    torch and stable-baselines3 are imported here, in the worker, not by the driver.
    """
    from train.evaluate import evaluate_run
    from train.run import run_dir_for, train

    args = Args.from_json(args_json)
    shutil.rmtree(run_dir_for(args), ignore_errors=True)
    if report is not None:
        report(0)
    run = train(args, progress=False, on_progress=report)
    evaluate_run(run.run_dir)


def pack(run_dir: Path) -> dict[str, bytes]:
    """Every file of a run directory, by its path relative to it (for a driver elsewhere)."""
    files = {}
    for path in sorted(run_dir.rglob("*")):
        if path.is_file() and not path.name.startswith(".nlink-eval-probe-"):
            files[path.relative_to(run_dir).as_posix()] = path.read_bytes()
    return files


def unpack(files: Mapping[str, bytes], run_dir: Path, args: Args) -> None:
    """Write a run's files sent by a worker into ``run_dir``; ``config.json`` names it.

    Raises:
        ValueError: On a file name that would land outside ``run_dir``.
    """
    for name in files:
        relative = Path(name)
        if relative.is_absolute() or ".." in relative.parts or not relative.parts:
            raise ValueError(f"a worker sent a file outside its run directory: {name!r}")
    if CONFIG_FILE not in files:
        raise ValueError(f"a worker sent no {CONFIG_FILE} for {str(run_dir)!r}")
    run_dir.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        if name == CONFIG_FILE:
            continue
        target = run_dir / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
    # config.json last (a run is finished only once it says so), naming where the run now lies.
    config = json.loads(files[CONFIG_FILE].decode("utf-8"))
    config["args"]["out_dir"] = args.out_dir
    config["run_dir"] = str(run_dir)
    write_atomic(run_dir / CONFIG_FILE, json.dumps(config, indent=2) + "\n")


def sees_sweep_dir(sweep_dir: str, token: str) -> bool:
    try:
        return (Path(sweep_dir) / TOKEN_FILE).read_text(encoding="utf-8") == token
    except (OSError, UnicodeDecodeError):
        return False


def ray_trial(
    index: int, args_json: dict[str, Any], queue: Any, sweep_dir: str, token: str
) -> dict[str, bytes] | None:
    """A Ray task: one trial; its files when this worker does not see the sweep directory."""

    def report(steps: int) -> None:
        with contextlib.suppress(Exception):  # progress is best effort
            queue.put_nowait((index, steps))

    args = Args.from_json(args_json)
    if os.environ.get(SEND_FILES_ENV) != "1" and sees_sweep_dir(sweep_dir, token):
        execute_trial(args_json, report)
        record_node(Path(args.out_dir) / run_name(args), sent=False)
        return None
    with tempfile.TemporaryDirectory(prefix="nlink-sweep-") as tmp:
        local = dataclasses.replace(args, out_dir=str(Path(tmp) / "run"))
        execute_trial(local.to_json(), report)
        record_node(Path(local.out_dir) / run_name(local), sent=True)
        return pack(Path(local.out_dir) / run_name(local))


def record_node(run_dir: Path, sent: bool) -> None:
    """Name the Ray node running this task in the run's ``config.json`` (:data:`NODE_KEY`).

    ``sent``: whether the worker sends the run's files to the driver (``"files": "sent"``) or
    wrote them into the sweep directory (``"written"``).
    """
    import ray

    path = run_dir / CONFIG_FILE
    config = json.loads(path.read_text(encoding="utf-8"))
    config[NODE_KEY] = {
        "backend": "ray",
        # Outside a Ray worker (a direct call) there is no node, and asking would start Ray.
        "node_id": ray.get_runtime_context().get_node_id() if ray.is_initialized() else None,
        "hostname": socket.gethostname(),
        "files": "sent" if sent else "written",
    }
    write_atomic(path, json.dumps(config, indent=2) + "\n")


_QUEUE: Any = None


def _init_local_worker(queue: Any) -> None:  # pragma: no cover - runs in the workers
    global _QUEUE
    _QUEUE = queue


def _local_trial(index: int, args_json: dict[str, Any]) -> None:  # pragma: no cover - workers
    queue = _QUEUE

    def report(steps: int) -> None:
        if queue is not None:
            with contextlib.suppress(Exception):  # progress is best effort
                queue.put_nowait((index, steps))

    execute_trial(args_json, report)


def _drain(progress: SweepProgress, get_all: Callable[[], list[Any]]) -> None:
    for index, steps in get_all():
        progress.update(index, steps)


def _error_text(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


def run_local(todo: Sequence[Trial], workers: int, progress: SweepProgress, sink: Sink) -> None:
    """The trials in a pool of ``workers`` spawned processes, one fresh process per trial."""
    queue = spawn_context().Queue()

    def get_all() -> list[Any]:
        items = []
        with contextlib.suppress(Exception):
            while True:
                items.append(queue.get_nowait())
        return items

    try:
        run_pool(
            _local_trial,
            todo,
            workers,
            lambda trial, _: sink(trial, None, None),
            args_of=lambda trial: (trial.index, trial.args.to_json()),
            on_error=lambda trial, exc: sink(trial, None, _error_text(exc)),
            initializer=_init_local_worker,
            initargs=(queue,),
            max_tasks_per_child=1,
            poll=lambda: _drain(progress, get_all),
        )
    finally:
        queue.close()
        queue.join_thread()


def import_ray() -> Any:
    """The ``ray`` module.

    Raises:
        BackendUnavailableError: Ray is not installed (naming the install command).
    """
    try:
        import ray
    except ImportError as exc:
        raise BackendUnavailableError(
            f"--backend ray needs Ray, which is not installed ({exc}): {SCALE_INSTALL} "
            '(in a checkout: pip install -e ".[scale]")'
        ) from exc
    return ray


def probe(address: str) -> None:
    """Refuse a ``host:port`` (or ``ray://host:port``) address that no server listens on.

    ``ray.init`` waits for an unreachable cluster without a bound; a TCP connection with a
    timeout tells first. Other forms (``auto``) are left to Ray.

    Raises:
        RayConnectError: Naming the address and why.
    """
    hostport = address.split("://", 1)[1] if "://" in address else address
    host, sep, port_text = hostport.rpartition(":")
    if not sep or not port_text.isdigit():
        return
    host = host.strip("[]") or "127.0.0.1"
    try:
        with socket.create_connection((host, int(port_text)), timeout=_PROBE_TIMEOUT_S):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise RayConnectError(
            f"--ray-address {address!r}: cannot reach a Ray cluster there ({reason}); start one "
            "with 'ray start --head' on that machine, or check the address and port"
        ) from None


_HANDSHAKE_TIMEOUT_S = 20.0
"""Seconds a Ray cluster has to accept a driver (one that is there answers in a few)."""

# Run by handshake() in a child process: one line on stdout says why the connection failed.
_HANDSHAKE = """\
import logging, sys
try:
    import ray
    ray.init(address=sys.argv[1], log_to_driver=False, logging_level=logging.ERROR)
    ray.shutdown()
except Exception as exc:
    print(f"{type(exc).__name__}: {exc}".splitlines()[0] or type(exc).__name__)
    sys.exit(1)
"""


def handshake(address: str, timeout: float | None = None) -> None:
    """Connect a driver to the cluster at ``address`` in a child process, killed after a while.

    ``ray.init`` retries for many minutes where something that is not a Ray cluster listens
    at the address, or where the cluster cannot be reached as Ray reaches it (Ray replaces
    127.0.0.1 by this machine's address: a port bound to 127.0.0.1 only); a call cannot be cut
    short, a child process can (``timeout``, default :data:`_HANDSHAKE_TIMEOUT_S` seconds).
    The child runs in its own session, killed whole, so that nothing it started is left.

    Raises:
        RayConnectError: Naming the address: nothing answered as a Ray cluster in time, or the
            connection failed (Ray's reason).
    """
    limit = _HANDSHAKE_TIMEOUT_S if timeout is None else timeout
    child = subprocess.Popen(
        [sys.executable, "-c", _HANDSHAKE, address],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        errors="replace",
        start_new_session=True,
    )
    try:
        out, _ = child.communicate(timeout=limit)
    except subprocess.TimeoutExpired:
        raise RayConnectError(
            f"--ray-address {address!r}: no Ray cluster answered there within {limit:g} s "
            "(something else listens on that port, or the cluster cannot be reached from this "
            "machine at that address); check the address and port ('ray status' on the head)"
        ) from None
    finally:
        if child.poll() is None:
            with contextlib.suppress(OSError):
                if hasattr(os, "killpg"):
                    os.killpg(child.pid, signal.SIGKILL)
                else:  # pragma: no cover - Windows
                    child.kill()
            child.wait()
    if child.returncode != 0:
        lines = out.strip().splitlines()
        reason = lines[-1] if lines else f"exit status {child.returncode}"
        raise RayConnectError(
            f"--ray-address {address!r}: cannot connect to the Ray cluster there ({reason})"
        )


@contextlib.contextmanager
def ray_session(address: str | None, workers: int | None) -> Iterator[Any]:
    """``ray``, connected: a new local instance (``address`` None), or the cluster's.

    An instance this process already started (``ray.init`` before the sweep) is used as is. A
    cluster's address is tried first, each try bounded: a TCP connection (:func:`probe`), then
    a driver's connection in a child process (:func:`handshake`).

    Raises:
        BackendUnavailableError: Ray is not installed.
        RayConnectError: The cluster cannot be reached or refuses the connection.
    """
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    quiet = {"log_to_driver": False, "logging_level": logging.WARNING}
    if address is None:
        # The local instance's workers inherit it: BLAS threads would oversubscribe the cores.
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
        ray.init(address="local", num_cpus=workers, include_dashboard=False, **quiet)
    else:
        probe(address)
        handshake(address)
        try:
            ray.init(address=address, **quiet)
        except (ConnectionError, RuntimeError, ValueError, TimeoutError) as exc:
            with contextlib.suppress(Exception):
                ray.shutdown()
            raise RayConnectError(
                f"--ray-address {address!r}: cannot connect to the Ray cluster there "
                f"({type(exc).__name__}: {exc})"
            ) from None
    try:
        yield ray
    finally:
        ray.shutdown()


def run_ray(
    ray: Any,
    todo: Sequence[Trial],
    workers: int,
    progress: SweepProgress,
    sink: Sink,
    sweep_dir: Path,
    token: str,
) -> None:
    """The trials as Ray tasks (one CPU each), at most ``workers`` in flight."""
    from ray.util.queue import Queue

    queue = Queue(actor_options={"num_cpus": 0})
    # One CPU a task: Ray sets OMP_NUM_THREADS=1 in its workers, torch gets one thread.
    task = ray.remote(ray_trial).options(num_cpus=1)

    def get_all() -> list[Any]:
        with contextlib.suppress(Exception):
            size = queue.qsize()
            if size:
                return list(queue.get_nowait_batch(size))
        return []

    waiting = list(todo)
    pending: dict[Any, Trial] = {}
    try:
        while waiting or pending:
            while waiting and len(pending) < workers:
                trial = waiting.pop(0)
                ref = task.remote(trial.index, trial.args.to_json(), queue, str(sweep_dir), token)
                pending[ref] = trial
            done, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            _drain(progress, get_all)
            for ref in done:
                trial = pending.pop(ref)
                try:
                    files = ray.get(ref)
                except Exception as exc:  # the task raised, or its worker died
                    cause = getattr(exc, "cause", None) or exc
                    sink(trial, None, f"{type(cause).__name__}: {cause}")
                else:
                    sink(trial, files, None)
    except BaseException:
        for ref in pending:
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
        raise
    finally:
        with contextlib.suppress(Exception):
            queue.shutdown()
