"""The cold start (chain_env._switch): interpreted kernels while a background process compiles.

The marker that says the cache is warm, the opt-out, one compiler per cache directory, the
fallback when the background compile fails, and, in fresh processes with an empty numba
cache, a first step that compiles nothing in the foreground (numba's compile events).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numba
import pytest
from filelock import FileLock

from chain_env import _step, _switch
from chain_env._switch import LOCK, KernelSet, Switch, compile_mode, is_warm, write_marker

ROOT = Path(__file__).resolve().parents[2]


def fresh(tmp_path: Path, command: list[str] | None = None) -> tuple[Switch, KernelSet]:
    """A switch of its own (marker, lock and log in ``tmp_path``) with the step's entries."""
    switch = Switch()
    switch.directory = tmp_path
    if command is not None:
        switch.command = command
    kernels = KernelSet(_step.step_single, _step.reset_rows, switch=switch)
    return switch, kernels


def test_compile_mode_refuses_an_unknown_value(monkeypatch, tmp_path):
    monkeypatch.setenv("NLINKCHAIN_COMPILE", "later")
    with pytest.raises(ValueError, match=r"NLINKCHAIN_COMPILE.*'later'"):
        compile_mode()
    switch, kernels = fresh(tmp_path)
    with pytest.raises(ValueError, match="'later'"):
        kernels.step_single  # noqa: B018 - the first use decides
    assert switch.mode is None and switch.compiler is None
    monkeypatch.setenv("NLINKCHAIN_COMPILE", "")  # empty: unset, the default
    assert compile_mode() == "background"


def test_the_marker_names_the_sources_numba_and_python(monkeypatch, tmp_path):
    package = tmp_path / "package"
    package.mkdir()
    (package / "kernel.py").write_text("x = 1\n")
    monkeypatch.setattr(_switch, "_PACKAGE", package)
    cache = tmp_path / "cache"
    assert not is_warm(cache)  # no directory, no marker
    write_marker(cache)
    assert is_warm(cache)
    (package / "kernel.py").write_text("x = 22\n")  # an edited source
    assert not is_warm(cache)
    write_marker(cache)
    monkeypatch.setattr(numba, "__version__", "0.0.1")  # another numba
    assert not is_warm(cache)
    monkeypatch.undo()
    (cache / _switch.MARKER).write_text("{not json")
    assert not is_warm(cache)


def test_foreground_binds_the_compiled_kernels_and_starts_nothing(monkeypatch, tmp_path):
    monkeypatch.setenv("NLINKCHAIN_COMPILE", "foreground")
    switch, kernels = fresh(tmp_path, [sys.executable, "-c", "raise SystemExit(9)"])
    assert kernels.step_single is _step.step_single
    assert switch.mode == "compiled" and switch.compiler is None
    assert not (tmp_path / LOCK).exists()


def test_a_warm_marker_binds_the_compiled_kernels(monkeypatch, tmp_path):
    monkeypatch.delenv("NLINKCHAIN_COMPILE", raising=False)
    write_marker(tmp_path)
    switch, kernels = fresh(tmp_path, [sys.executable, "-c", "raise SystemExit(9)"])
    assert kernels.reset_rows is _step.reset_rows
    assert switch.mode == "compiled" and switch.compiler is None


@pytest.mark.subprocess
def test_a_cold_cache_runs_interpreted_until_the_compiler_finishes(monkeypatch, tmp_path):
    monkeypatch.delenv("NLINKCHAIN_COMPILE", raising=False)
    writes = "import pathlib, sys; from chain_env import _switch as s; "
    writes += "s.write_marker(pathlib.Path(sys.argv[1]))"
    switch, kernels = fresh(tmp_path, [sys.executable, "-c", writes, str(tmp_path)])
    assert kernels.step_single is not _step.step_single  # the interpreted twin
    assert switch.mode == "interpreted" and switch.compiler is not None
    assert switch.wait(60)
    assert switch.failure is None
    assert switch.compiler.returncode == 0
    assert kernels.step_single is _step.step_single


@pytest.mark.subprocess
def test_a_failed_background_compile_falls_back_to_compiling_here(monkeypatch, tmp_path):
    monkeypatch.delenv("NLINKCHAIN_COMPILE", raising=False)
    command = [sys.executable, "-c", "import sys; print('boom'); sys.exit(3)"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        switch, kernels = fresh(tmp_path, command)
        assert switch.start() == "interpreted"
        assert switch.wait(60)
    assert switch.mode == "compiled"
    assert kernels.step_single is _step.step_single  # compiles (or loads) on its next call
    assert "exit status 3" in switch.failure
    assert any("exit status 3" in str(w.message) for w in caught)
    assert "boom" in (tmp_path / _switch.LOG).read_text()


def test_a_process_that_finds_the_lock_taken_waits_for_that_compiler(monkeypatch, tmp_path):
    monkeypatch.delenv("NLINKCHAIN_COMPILE", raising=False)
    other = FileLock(str(tmp_path / LOCK))  # another process's compiler (flock: per open file)
    other.acquire()
    try:
        switch, kernels = fresh(tmp_path, [sys.executable, "-c", "raise SystemExit(9)"])
        assert switch.start() == "interpreted"
        assert switch.compiler is None  # no second compiler
        assert not switch.wait(0.2)
        write_marker(tmp_path)  # the other compiler finishes
    finally:
        other.release()
    assert switch.wait(30)
    assert switch.failure is None
    assert kernels.step_single is _step.step_single


COLD_CHILD = textwrap.dedent(
    """
    import json, time
    from numba.core import event
    recorder = event.RecordingListener()
    event.register("numba:compile", recorder)
    start = time.perf_counter()
    import gymnasium as gym
    import chain_env
    from chain_env._switch import SWITCH
    env = gym.make("NLinkChain-v0", n_links=10)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    vec = gym.make_vec("NLinkChain-v0", num_envs=16, n_links=10)
    vec.reset(seed=0)
    vec.step(vec.action_space.sample())
    goal = gym.make("NLinkChainGoal-v0", n_links=5)
    goal.reset(seed=0)
    goal.step(goal.action_space.sample())
    first = time.perf_counter() - start
    compiles = [e.data["dispatcher"].py_func.__qualname__ for _, e in recorder.buffer]
    record = {"mode": SWITCH.mode, "compiles": compiles, "first": first}
    if WAIT:
        record["switched"] = SWITCH.wait(600)
        record["failure"] = SWITCH.failure
        env.step(env.action_space.sample())
        vec.step(vec.action_space.sample())
        record["compiles_after"] = len(recorder.buffer)
    else:
        record["compiler"] = SWITCH.compiler is not None
        SWITCH.compiler.kill()  # this test's own child: the slow test lets one finish
        SWITCH.compiler.wait()
    print(json.dumps(record))
    """
)


def run_cold(cache: Path, wait: bool) -> dict:
    environment = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "OPENBLAS_NUM_THREADS": "1"}
    environment.pop("NLINKCHAIN_COMPILE", None)
    code = f"WAIT = {wait}\n{COLD_CHILD}"
    done = subprocess.run(
        [sys.executable, "-c", code],
        env=environment,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.subprocess
def test_a_cold_process_steps_without_compiling_in_the_foreground(tmp_path):
    record = run_cold(tmp_path, wait=False)
    assert record["mode"] == "interpreted"
    assert record["compiles"] == []  # numba compiled nothing in this process
    assert record["compiler"]


@pytest.mark.slow
@pytest.mark.subprocess
def test_the_background_compile_fills_the_cache_for_every_env_kernel(tmp_path):
    """The whole path: interpreted, the switch, then a second process is warm at once."""
    record = run_cold(tmp_path, wait=True)
    assert record["mode"] == "interpreted" and record["compiles"] == []
    assert record["switched"] and record["failure"] is None
    assert record["compiles_after"] == 0  # the switched kernels loaded from the cache
    again = run_cold(tmp_path, wait=True)
    assert again["mode"] == "compiled"
    assert again["compiles"] == [] and again["compiles_after"] == 0


def test_a_forked_child_decides_again_at_its_first_call(monkeypatch, tmp_path):
    """A fork while interpreted (SubprocVecEnv on fork) must not stay interpreted for good."""
    monkeypatch.delenv("NLINKCHAIN_COMPILE", raising=False)
    switch, kernels = fresh(tmp_path)
    switch.use_interpreted()
    assert kernels.step_single is not _step.step_single
    switch.after_fork()  # what os.register_at_fork runs in the child
    assert switch.mode is None and "step_single" not in vars(kernels)
    write_marker(tmp_path)  # meanwhile the parent's compiler has finished
    assert kernels.step_single is _step.step_single


def test_a_stale_marker_makes_every_env_kernel_compile_again(monkeypatch):
    """numba keys a cache by the kernel's own file; the marker by all: an edited callee
    (``_libm``, ``_moves``) must not leave the ``step_single`` linked with the old one."""
    from chain_env import _libm, _moves, warmup
    from chain_env._switch import SWITCH
    from chain_env._twins import reachable

    flushed = []
    every = reachable(SWITCH.dispatchers())
    for dispatcher in every:
        monkeypatch.setattr(dispatcher._cache, "flush", lambda d=dispatcher: flushed.append(d))
    warmup._forget()
    for kernel in (_step.step_single, _step.step_batch, _moves.advance, _libm.sincos):
        assert any(d is kernel for d in flushed), kernel
    assert len(flushed) == len(every)


@pytest.mark.subprocess
def test_the_compiler_imports_this_chain_env_whatever_the_callers_directory(monkeypatch, tmp_path):
    # python -m puts the working directory first on sys.path: a directory holding another
    # chain_env (a clone beside the installed package) must not be the one compiled.
    decoy = tmp_path / "elsewhere"
    (decoy / "chain_env").mkdir(parents=True)
    (decoy / "chain_env" / "__init__.py").write_text("raise ImportError('the decoy')\n")
    monkeypatch.chdir(decoy)
    probe = [sys.executable, "-c", "import chain_env; print(chain_env.__file__)"]
    process = _switch._spawn(probe, tmp_path)
    assert process.wait(timeout=60) == 0
    log = (tmp_path / _switch.LOG).read_text()
    assert str(Path(_switch.__file__).resolve().parent / "__init__.py") in log
