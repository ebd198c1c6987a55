"""Cycles per second of ``baselines.solve_batch`` against a plain per-cycle-trig numba loop.

The same seeded random reachable targets (``chain_env.task.sample_targets``, 4000 at n = 20
and 10 degrees by default) are solved from the straight chain, for CCD and iCCD, by

* ``trig loop``: ``_trig_solve`` of ``benchmarks/bench_kernel.py`` (the O(1) end-point update
  with ``atan2`` and ``cos``/``sin`` every cycle) in a compiled loop over the targets, one
  thread: the plain implementation the batch is measured against;
* ``solve_batch``: :func:`baselines.solve_batch` on every available core (``--workers``), timed
  as a user pays it: validation, the compiled call and the :class:`~baselines.BatchResult`
  (not its lazy shape metrics);
* ``solve_batch w=1``: the same on one thread (the lane kernel's own gain per thread);
* ``solve loop``: :func:`baselines.solve` called in a Python loop over the targets
  (``--loop-targets`` of them, since it is slow).

Every figure is the best of ``--repeat`` timings, taken in turns so that a busy machine slows
all of them alike; the ratios are ``solve_batch`` (all cores), ``solve_batch w=1`` (per
thread) over ``trig loop``, and ``cores`` the CPU time
per wall second that the best ``solve_batch`` timing got (the workers on an idle machine; less
where other processes had the cores, and the ratio then understates the batch). The cycle
totals of the two agree up to rounding on a rare cycle (the same algorithm). Compilation is
done before timing.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_batch.py
"""

from __future__ import annotations

import argparse
import math
import time
import warnings
from collections.abc import Callable

import numpy as np
from bench_kernel import _drive, _trig_solve

from baselines import solve, solve_batch
from baselines.cores import available_cores
from chain_env.task import sample_targets


def timed(run: Callable[[], int]) -> tuple[float, float, int]:
    """``(wall seconds, CPU seconds of this process, cycles)`` of one call of ``run``."""
    cpu = time.process_time()
    start = time.perf_counter()
    cycles = run()
    return time.perf_counter() - start, time.process_time() - cpu, cycles


def main(argv: list[str] | None = None) -> None:
    """Print cycles per second of each implementation and the ratio (module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=4000, help="random reachable targets")
    parser.add_argument("--n-links", type=int, default=20)
    parser.add_argument("--step", type=float, default=10.0, help="max step [deg]")
    parser.add_argument("--repeat", type=int, default=5, help="best of this many timings")
    parser.add_argument("--loop-targets", type=int, default=500, help="targets of solve loop")
    parser.add_argument("--workers", type=int, default=None, help="default: every core")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--methods", nargs="+", choices=("ccd", "iccd"), default=["ccd", "iccd"])
    args = parser.parse_args(argv)
    if min(args.targets, args.n_links, args.repeat, args.loop_targets) < 1 or args.step <= 0:
        parser.error("--targets, --n-links, --repeat, --loop-targets and --step must be > 0")

    n = args.n_links
    lengths = np.ones(n)
    targets = sample_targets(np.random.default_rng(args.seed), lengths, args.targets)
    step = math.radians(args.step)
    loop_targets = targets[: args.loop_targets]
    workers = args.workers or available_cores()

    # Compile (or load numba's cache) before timing.
    _drive(_trig_solve, np.ones(3), np.ones((1, 2)), 0.1, False)
    solve_batch("ccd", 3, [[1.0, 1.0]], 10.0)
    solve("ccd", 3, (1.0, 1.0), 10.0)

    print(
        f"{args.targets} targets, n = {n}, {args.step:g} deg, {workers} worker(s) "
        f"({available_cores()} core(s)); best of {args.repeat}; Mc/s = million cycles/s"
    )
    header = (
        "trig loop",
        "solve_batch",
        "solve_batch w=1",
        f"solve loop ({len(loop_targets)})",
    )
    print(
        f"{'method':6} {'cycles':>10}  "
        + "  ".join(f"{h:>18}" for h in header)
        + "   all/trig  w=1/trig  cores"
    )
    for method in args.methods:
        iccd = method == "iccd"
        best = dict.fromkeys(header, math.inf)
        cores_used = dict.fromkeys(header, 0.0)
        cycles: dict[str, int] = {}

        def batch(threads: int | None, m: str = method) -> int:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # workers above the cores: capped
                result = solve_batch(m, n, targets, args.step, workers=threads)
            return int(result.cycles.sum())

        def loop(m: str = method) -> int:
            return sum(solve(m, n, t, args.step).cycles for t in loop_targets)

        runs: dict[str, Callable[[], int]] = {
            header[0]: lambda i=iccd: int(_drive(_trig_solve, lengths, targets, step, i)),
            header[1]: lambda: batch(workers),
            header[2]: lambda: batch(1),
            header[3]: loop,
        }
        for i in range(args.repeat):  # in turns, so that load on the machine hits all alike
            for name, run in runs.items():
                if name == header[3] and i >= max(1, args.repeat // 2):
                    continue  # the slow Python loop: fewer timings
                wall, cpu, cycles[name] = timed(run)
                if wall < best[name]:
                    best[name], cores_used[name] = wall, cpu / wall
        rates = {name: cycles[name] / best[name] / 1e6 for name in header}
        spread = abs(cycles[header[0]] - cycles[header[1]])

        def ratio(a: int, b: int, r: dict[str, float] = rates) -> float:
            return r[header[a]] / r[header[b]]

        print(
            f"{method:6} {cycles[header[1]]:10d}  "
            + "  ".join(f"{rates[h]:13.2f} Mc/s" for h in header)
            + f"   {ratio(1, 0):8.2f}  {ratio(2, 0):8.2f}"
            + f"  {cores_used[header[1]]:5.2f}"
            + (f"  (cycle totals differ by {spread})" if spread else "")
        )


if __name__ == "__main__":
    main()
