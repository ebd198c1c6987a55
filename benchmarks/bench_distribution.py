"""Wall time of the distribution study of ``nlink-eval paper``, unit by unit (one size n each).

Runs :func:`baselines.evaluation.distribution.run_unit` for every size of the paper's grid (or
``--n``) with ``--targets`` random targets per cell (the paper grid's 1000 by default) on
``--workers`` threads (every available core by default), and prints per unit its wall time, the
cycles solved (targets, paper points and their moved copies, both methods, every step) and the
cycles per second; then the totals. Nothing is written. The kernels are compiled (or loaded from
numba's cache) before the clock starts.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_distribution.py [--targets 1000]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from baselines import solve_batch
from baselines.cores import available_cores
from baselines.evaluation.distribution import run_unit
from baselines.evaluation.grid import PAPER_GRID


def main(argv: list[str] | None = None) -> None:
    """Time the study; see the module docstring."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=PAPER_GRID.targets)
    parser.add_argument("--n", type=int, nargs="*", default=list(PAPER_GRID.n_values))
    parser.add_argument("--workers", type=int, default=None, help="default: every core")
    args = parser.parse_args(argv)
    grid = dataclasses.replace(PAPER_GRID, targets=args.targets)
    threads = available_cores() if args.workers is None else args.workers
    for method in grid.methods:  # compile or load outside the clock
        solve_batch(method, 2, np.array([[1.0, 1.0]]), 10.0, workers=threads)
    cycles_total = 0

    def counting(*call_args: object, **kwargs: object) -> object:
        nonlocal cycles_total
        batch = solve_batch(*call_args, **kwargs)  # type: ignore[arg-type]
        cycles_total += int(batch.cycles.sum())
        return batch

    print(f"{grid.targets} targets per cell, {threads} thread(s)")
    print(f"{'n':>4} {'wall [s]':>9} {'cycles':>14} {'M cycles/s':>11}")
    start_all = time.perf_counter()
    grand = 0
    for n in args.n:
        cycles_total = 0
        start = time.perf_counter()
        run_unit(grid, n, workers=threads, solver=counting)
        wall = time.perf_counter() - start
        grand += cycles_total
        print(f"{n:>4} {wall:>9.2f} {cycles_total:>14} {cycles_total / wall / 1e6:>11.1f}")
    wall = time.perf_counter() - start_all
    print(f"{'all':>4} {wall:>9.2f} {grand:>14} {grand / wall / 1e6:>11.1f}")


if __name__ == "__main__":
    main()
