"""Seconds to a user's first step and first solve, with an empty numba cache and with a filled one.

Each measurement runs in a fresh Python process whose numba cache is a directory of its own
(``NUMBA_CACHE_DIR``, which numba's cache locator puts before the in-tree ``__pycache__`` one;
the project sets no other location: every kernel is ``cache=True``, ``chain_env``'s through
``chain_env._libm.JIT``). The **cold** figure is that process with the directory empty, as
after a fresh installation, in a new container or on a user's CI; the **warm** figure is a
second fresh process on the directory the cold one filled, as every later run. The calls:

* ``import chain_env``: the package, its Gymnasium ids and the modules of its kernels
  (nothing is compiled at import);
* ``gym.make reset+step``: ``gym.make("NLinkChain-v0", n_links=10)``, ``reset(seed=0)`` and one
  ``step`` of a sampled action;
* ``gym.make_vec reset+step``: the same for ``gym.make_vec("NLinkChain-v0", num_envs=...,
  n_links=10)`` (the native vector env);
* ``solve``: ``baselines.solve("ccd", 10, 1, 10.0)`` (its import included);
* ``solve_batch``: ``baselines.solve_batch("ccd", 10, targets, 10.0)`` on ``--targets`` seeded
  random reachable targets (its import included).

Every call but the import is timed after ``import chain_env``, so it holds compiling (cold:
numba's typing, lowering and LLVM for every compiled function the call reaches, then the
cache write) or loading the machine code from the cache (warm), and the call itself. Each
measurement is the median of ``--repeat`` pairs of processes. With ``--breakdown``, the cold
processes also record numba's ``numba:compile`` events and the script lists, per call, every
function compiled, its signature count and its seconds (its own, without the functions it
compiled inside; and inclusive).

The env cases run as a user's process does (``NLINKCHAIN_COMPILE`` unset, so ``background``):
cold, their first step runs the kernels interpreted while ``python -m chain_env.warmup``
compiles them in the background (``chain_env._switch``); the table says which kernels the
first step ran and the seconds from ``import chain_env`` until the compiled ones took over
(the cold child waits for it, so that the warm child finds the cache filled). ``--takeover``
adds steps/s interpreted and compiled (one process, about 2 s each) and the first compiled
step (the switch's hiccup); ``--foreground`` adds a cold run with
``NLINKCHAIN_COMPILE=foreground`` (compiling before the first step, as before the switch).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_cold_start.py [--breakdown]
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_cold_start.py --cases env vector \
        --takeover --foreground

After ``make install`` (or ``python -m baselines.evaluation.precompile``), every process meets
the warm figure on the installation's own cache; ``--installed`` measures that (one process per
call on the default cache location, or on ``NUMBA_CACHE_DIR`` if set, with the number of
functions each had to compile: 0 where the cache holds everything the call uses).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any

CASES = ("import", "env", "vector", "solve", "solve_batch")
LABELS = {
    "import": "import chain_env",
    "env": "gym.make reset+step",
    "vector": "gym.make_vec reset+step",
    "solve": "solve ccd",
    "solve_batch": "solve_batch ccd",
}


def _steps_per_second(env: Any, seconds: float) -> float:
    """Steps of ``env`` (auto-resetting) per second, over about ``seconds``."""
    action = env.action_space.sample()
    count = 0
    start = time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        _, _, terminated, truncated, _ = env.step(action)
        count += 1
        if type(terminated) is bool and (terminated or truncated):
            env.reset()
    return count / elapsed


def _takeover(env: Any, imported: float, takeover: bool) -> dict[str, Any]:
    """The kernels the first step ran and, if interpreted, when the compiled ones took over.

    ``mode``: ``interpreted`` (the cache was cold: a background process compiles) or
    ``compiled``. If interpreted: the seconds from the end of ``import chain_env`` until the
    compiled kernels are bound (``takeover``: the background compile) and, with ``takeover``,
    steps/s interpreted, the first compiled step (the hiccup: loading the machine code from
    the cache) and steps/s compiled.
    """
    from chain_env._switch import SWITCH

    record: dict[str, Any] = {"mode": SWITCH.mode}
    if SWITCH.mode != "interpreted":
        return record
    if takeover:
        record["interpreted_rate"] = _steps_per_second(env, 2.0)
    SWITCH.wait()  # always: the next process of this cache directory must find it warm
    record["takeover"] = time.perf_counter() - imported
    record["failure"] = SWITCH.failure
    if not takeover:
        return record
    action = env.action_space.sample()
    start = time.perf_counter()
    env.step(action)
    record["hiccup"] = time.perf_counter() - start
    record["compiled_rate"] = _steps_per_second(env, 2.0)
    return record


def _child(case: str, num_envs: int, targets: int, breakdown: bool, takeover: bool) -> None:
    """Run one case in this (fresh) process and print its timings as one JSON line."""
    recorder = None
    if breakdown:
        from numba.core import event

        recorder = event.RecordingListener()
        event.register("numba:compile", recorder)
    start = time.perf_counter()
    import gymnasium as gym
    import numpy as np

    import chain_env  # noqa: F401

    imported = time.perf_counter()
    stepped: Any = None
    if case == "env":
        stepped = gym.make("NLinkChain-v0", n_links=10)
        stepped.reset(seed=0)
        stepped.step(stepped.action_space.sample())
    elif case == "vector":
        stepped = gym.make_vec("NLinkChain-v0", num_envs=num_envs, n_links=10)
        stepped.reset(seed=0)
        stepped.step(stepped.action_space.sample())
    elif case == "solve":
        from baselines import solve

        solve("ccd", 10, 1, 10.0)
    elif case == "solve_batch":
        from baselines import solve_batch
        from chain_env.task import sample_targets

        points = sample_targets(np.random.default_rng(0), np.ones(10), targets)
        solve_batch("ccd", 10, points, 10.0)
    done = time.perf_counter()
    record: dict[str, Any] = {"import": imported - start, "call": done - imported}
    if stepped is not None:
        record.update(_takeover(stepped, imported, takeover))
    if recorder is not None:
        record["compiles"] = _compiles(recorder.buffer)
    print(json.dumps(record))


def _compiles(buffer: list[tuple[float, Any]]) -> list[list[Any]]:
    """``[name, inclusive s, own s]`` of every compile in ``buffer`` (nested ones subtracted)."""
    stack: list[list[Any]] = []
    out: list[list[Any]] = []
    for stamp, ev in buffer:
        if ev.is_start:
            stack.append([ev.data["dispatcher"].py_func.__qualname__, stamp, 0.0, ev.data])
        else:
            name, begin, inner, _ = stack.pop()
            total = stamp - begin
            if stack:
                stack[-1][2] += total
            module = ev.data["dispatcher"].py_func.__module__
            out.append([f"{module}.{name}", total, total - inner])
    return out


def _run(
    case: str, cache: str, args: argparse.Namespace, breakdown: bool, mode: str = "background"
) -> dict[str, Any]:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "NLINKCHAIN_COMPILE": mode}
    if cache:
        env["NUMBA_CACHE_DIR"] = cache
    command = [sys.executable, __file__, "--child", case]
    command += ["--num-envs", str(args.num_envs), "--targets", str(args.targets)]
    if breakdown:
        command.append("--breakdown")
    if args.takeover:
        command.append("--takeover")
    done = subprocess.run(command, env=env, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"{case}: the child failed:\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _seconds(record: dict[str, Any], case: str) -> float:
    return record["import"] if case == "import" else record["call"]


def main() -> None:
    """Measure every case cold and warm and print the table (and the compile breakdown)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--child", choices=CASES, help=argparse.SUPPRESS)
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--targets", type=int, default=64)
    parser.add_argument("--repeat", type=int, default=1, help="process pairs per case (median)")
    parser.add_argument("--cases", nargs="+", choices=CASES, default=list(CASES))
    parser.add_argument("--breakdown", action="store_true", help="list what the cold runs compile")
    parser.add_argument(
        "--installed", action="store_true", help="one process per call on the default cache"
    )
    parser.add_argument(
        "--takeover",
        action="store_true",
        help="env cases: steps/s interpreted and compiled, and the switch's first step",
    )
    parser.add_argument(
        "--foreground",
        action="store_true",
        help="also measure cold with NLINKCHAIN_COMPILE=foreground (compiling first, as before)",
    )
    args = parser.parse_args()
    if args.child:
        _child(args.child, args.num_envs, args.targets, args.breakdown, args.takeover)
        return
    if args.installed:
        print(f"{'call':<26} {'installed s':>11} {'compiles':>8}")
        for case in args.cases:
            record = _run(case, "", args, case != "import")
            compiles = len(record.get("compiles", []))
            print(f"{LABELS[case]:<26} {_seconds(record, case):>11.2f} {compiles:>8}")
        return
    rows: dict[str, tuple[float, float]] = {}
    breakdowns: dict[str, list[list[Any]]] = {}
    firsts: dict[str, dict[str, Any]] = {}
    foreground: dict[str, float] = {}
    for case in args.cases:
        cold: list[float] = []
        warm: list[float] = []
        forced: list[float] = []
        for _ in range(args.repeat):
            cache = tempfile.mkdtemp(prefix="nlink-cold-")
            try:
                first = _run(case, cache, args, args.breakdown)
                cold.append(_seconds(first, case))
                warm.append(_seconds(_run(case, cache, args, False), case))
            finally:
                shutil.rmtree(cache, ignore_errors=True)
            if args.foreground and case in ("env", "vector"):
                cache = tempfile.mkdtemp(prefix="nlink-cold-")
                try:
                    forced.append(_seconds(_run(case, cache, args, False, "foreground"), case))
                finally:
                    shutil.rmtree(cache, ignore_errors=True)
            breakdowns[case] = first.get("compiles", [])
            firsts[case] = first
        rows[case] = (statistics.median(cold), statistics.median(warm))
        if forced:
            foreground[case] = statistics.median(forced)
        print(f"  {LABELS[case]}: cold {rows[case][0]:.2f} s, warm {rows[case][1]:.2f} s")
    print(f"\nnum_envs={args.num_envs}, targets={args.targets}, repeat={args.repeat}")
    print(f"{'call':<26} {'cold s':>8} {'warm s':>8} {'cold kernels':>13} {'compiled after s':>17}")
    for case, (cold_s, warm_s) in rows.items():
        first = firsts[case]
        kernels = first.get("mode", "")
        after = f"{first['takeover']:.1f}" if "takeover" in first else ""
        print(f"{LABELS[case]:<26} {cold_s:>8.2f} {warm_s:>8.2f} {kernels:>13} {after:>17}")
    for case, seconds in foreground.items():
        print(f"{LABELS[case] + ' fg':<26} {seconds:>8.2f}  (NLINKCHAIN_COMPILE=foreground, cold)")
    for case, first in firsts.items():
        if "compiled_rate" in first:
            print(
                f"{LABELS[case]}: interpreted {first['interpreted_rate']:.0f} steps/s, "
                f"compiled {first['compiled_rate']:.0f} steps/s "
                f"({first['compiled_rate'] / first['interpreted_rate']:.1f}x), first compiled "
                f"step {first['hiccup'] * 1e3:.0f} ms"
            )
        if first.get("failure"):
            print(f"{LABELS[case]}: {first['failure']}")
    if args.breakdown:
        for case, compiles in breakdowns.items():
            if not compiles:
                continue
            own = sum(c[2] for c in compiles)
            print(f"\n{LABELS[case]}: {len(compiles)} compiles, {own:.2f} s")
            merged: dict[str, list[float]] = {}
            for name, total, self_s in compiles:
                entry = merged.setdefault(name, [0, 0.0, 0.0])
                entry[0] += 1
                entry[1] += total
                entry[2] += self_s
            for name, (count, total, self_s) in sorted(merged.items(), key=lambda i: -i[1][2]):
                print(f"  {self_s:6.2f} own {total:6.2f} incl  x{int(count)}  {name}")


if __name__ == "__main__":
    main()
