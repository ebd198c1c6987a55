"""Cycles per second of the CCD / iCCD kernel against two straightforward implementations.

Three compiled (numba) implementations of the same cycle (docs/semantics.md) solve the same
targets:

* ``kernel``: :func:`baselines.kernels.cyclic_kernel`, the amortised O(1) update (unit-complex
  joints, only the end point moves during a pass, no transcendental function per cycle);
* ``reference``: the contract written out, as the paper does it: ``delta = atan2(cross, dot)``,
  clip, ``q_i += delta``, then recompute the positions of joints ``i+1..n`` with ``cos``/``sin``
  (O(n - i) per cycle, the paper's cost model);
* ``trig``: the O(1) end-point update of the kernel but with ``atan2`` and ``cos``/``sin`` every
  cycle (positions rebuilt once per pass from the angles), to separate the two savings.

Each solves a fixed seeded batch of random reachable targets from the straight chain, for
n = 10 and 100 and max steps 1, 10 and 100 degrees, and the script prints the cycles per
second of each and the ratios, all measured in this run (best of ``--repeat``). The total
cycles must agree (up to rounding on a rare cycle): it is the same algorithm. Cost per cycle
that does not grow with n shows as a kernel rate that is the same for n = 10 and n = 100.

A second table is what a user pays per call, on the paper's points (short and long solves):
``baselines.solve`` (validation, the compiled solve, the result; the shape metrics are computed
on first access, so not here), the same with the shape metrics read (what ``nlink-eval paper``
pays), the kernel called directly from Python (its arrays allocated, its constants given: the
floor), and the per-cycle-trig loop called the same way; then the overhead of ``solve`` above
the kernel. (``benchmarks/bench_batch.py`` measures ``solve_batch``.)

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_kernel.py
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable

import numba
import numpy as np

from baselines import solve
from baselines.kernels import cyclic_kernel, cyclic_work
from chain_env.task import paper_point, sample_targets


@numba.njit(cache=True)
def _reference_solve(
    lengths: np.ndarray, tx: float, ty: float, step: float, limit: float, cap: int, iccd: bool
) -> int:
    n = lengths.shape[0]
    q = np.zeros(n)
    px = np.zeros(n + 1)
    py = np.zeros(n + 1)
    for j in range(n):
        px[j + 1] = px[j] + lengths[j]
    if math.hypot(px[n] - tx, py[n] - ty) < limit:
        return 0
    cycles = 0
    window = n if not iccd else 1
    while True:
        for i in range(n - 1, n - 1 - window, -1):
            ux = px[n] - px[i]
            uy = py[n] - py[i]
            wx = tx - px[i]
            wy = ty - py[i]
            delta = math.atan2(ux * wy - uy * wx, ux * wx + uy * wy)
            delta = min(max(delta, -step), step)
            q[i] += delta
            # Recompute joints i+1..n from the absolute angles (the paper's update).
            theta = 0.0
            for j in range(i):
                theta += q[j]
            for j in range(i, n):
                theta += q[j]
                px[j + 1] = px[j] + lengths[j] * math.cos(theta)
                py[j + 1] = py[j] + lengths[j] * math.sin(theta)
            cycles += 1
            if math.hypot(px[n] - tx, py[n] - ty) < limit or cycles >= cap:
                return cycles
        if iccd:
            window = window + 1 if window < n else 1


@numba.njit(cache=True)
def _trig_solve(
    lengths: np.ndarray, tx: float, ty: float, step: float, limit: float, cap: int, iccd: bool
) -> int:
    n = lengths.shape[0]
    q = np.zeros(n)
    px = np.zeros(n + 1)
    py = np.zeros(n + 1)
    for j in range(n):
        px[j + 1] = px[j] + lengths[j]
    ex = px[n]
    ey = py[n]
    if math.hypot(ex - tx, ey - ty) < limit:
        return 0
    cycles = 0
    window = n if not iccd else 1
    while True:
        # Positions once per pass, from the angles.
        theta = 0.0
        for j in range(n):
            theta += q[j]
            px[j + 1] = px[j] + lengths[j] * math.cos(theta)
            py[j + 1] = py[j] + lengths[j] * math.sin(theta)
        ex = px[n]
        ey = py[n]
        for i in range(n - 1, n - 1 - window, -1):
            ux = ex - px[i]
            uy = ey - py[i]
            wx = tx - px[i]
            wy = ty - py[i]
            delta = math.atan2(ux * wy - uy * wx, ux * wx + uy * wy)
            delta = min(max(delta, -step), step)
            q[i] += delta
            c = math.cos(delta)
            s = math.sin(delta)
            ex = px[i] + c * ux - s * uy
            ey = py[i] + s * ux + c * uy
            cycles += 1
            if math.hypot(ex - tx, ey - ty) < limit or cycles >= cap:
                return cycles
        if iccd:
            window = window + 1 if window < n else 1


@numba.njit(cache=True)
def _kernel_solve(
    lengths: np.ndarray, tx: float, ty: float, step: float, limit: float, cap: int, iccd: bool
) -> int:
    n = lengths.shape[0]
    zc = np.ones(n)
    zs = np.zeros(n)
    trace = np.empty(0, dtype=np.int64)
    end = np.empty(2)
    clamp = step < math.pi
    cycles, _, _, _ = cyclic_kernel(
        lengths, zc, zs, tx, ty, math.cos(step), math.sin(step), clamp, limit * limit, cap, iccd,
        trace, end, cyclic_work(n),
    )  # fmt: skip
    return cycles


Solver = Callable[[np.ndarray, float, float, float, float, int, bool], int]
SOLVERS: dict[str, Solver] = {
    "kernel": _kernel_solve,
    "trig": _trig_solve,
    "reference": _reference_solve,
}


@numba.njit
def _drive(
    solver: Solver, lengths: np.ndarray, targets: np.ndarray, step: float, iccd: bool
) -> int:
    # The loop over targets is compiled too, so that no per-solve call overhead is timed.
    cap = 10000 * lengths.shape[0]
    total = 0
    for k in range(targets.shape[0]):
        total += solver(lengths, targets[k, 0], targets[k, 1], step, 0.01, cap, iccd)
    return total


def main(argv: list[str] | None = None) -> None:
    """Print cycles per second and ratios (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=20, help="random targets per case")
    parser.add_argument("--repeat", type=int, default=3, help="best of this many timings")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.targets < 1 or args.repeat < 1:
        parser.error("--targets and --repeat must be >= 1")

    warm = np.ones(3)
    for solver in SOLVERS.values():  # compile (or load the cache) before timing
        _drive(solver, warm, np.ones((1, 2)), 0.1, False)

    print(f"{'schedule':8} {'n':>4} {'step':>5} {'cycles':>10}  " + "  ".join(
        f"{name + ' Mc/s':>15}" for name in SOLVERS
    ) + f"  {'kernel/trig':>11} {'kernel/ref':>10}")  # fmt: skip
    for schedule in ("ccd", "iccd"):
        for n in (10, 100):
            lengths = np.ones(n)
            targets = sample_targets(np.random.default_rng(args.seed), lengths, args.targets)
            for step_deg in (1.0, 10.0, 100.0):
                step = math.radians(step_deg)
                rates: dict[str, float] = {}
                counts: dict[str, int] = {}
                for name, solver in SOLVERS.items():
                    best = math.inf
                    for _ in range(args.repeat):
                        start = time.perf_counter()
                        counts[name] = _drive(solver, lengths, targets, step, schedule == "iccd")
                        best = min(best, time.perf_counter() - start)
                    rates[name] = counts[name] / best / 1e6
                spread = max(counts.values()) - min(counts.values())
                print(
                    f"{schedule:8} {n:4d} {step_deg:5g} {counts['kernel']:10d}  "
                    + "  ".join(f"{rates[name]:15.1f}" for name in SOLVERS)
                    + f"  {rates['kernel'] / rates['trig']:11.2f}"
                    f" {rates['kernel'] / rates['reference']:10.1f}"
                    + (f"  (cycle counts differ by {spread})" if spread else "")
                )
    per_call_table(args.repeat)


PER_CALL_CASES = (  # (n, paper point, max step [deg]): 41, 822, 448 and 901 CCD cycles
    (10, 1, 10.0),
    (100, 1, 10.0),
    (10, 3, 1.0),
    (100, 1, 1.0),
)


def _per_call(call: Callable[[], object], repeat: int, budget_s: float = 0.05) -> float:
    """Best time of one ``call()`` [s], each timing a loop of calls lasting about ``budget_s``."""
    call()
    start = time.perf_counter()
    call()
    calls = max(1, int(budget_s / max(time.perf_counter() - start, 1e-7)))
    best = math.inf
    for _ in range(repeat):
        start = time.perf_counter()
        for _ in range(calls):
            call()
        best = min(best, (time.perf_counter() - start) / calls)
    return best


def _per_call_row(n: int, point: int, step_deg: float, repeat: int) -> str:
    lengths = np.ones(n)
    tx, ty = (float(v) for v in paper_point(point, lengths))
    step = math.radians(step_deg)
    cos_step, sin_step, cap = math.cos(step), math.sin(step), 10000 * n
    trace = np.empty(0, dtype=np.int64)
    work = cyclic_work(n)

    def kernel() -> int:
        zc = np.ones(n)
        zs = np.zeros(n)
        cycles, _, _, _ = cyclic_kernel(
            lengths, zc, zs, tx, ty, cos_step, sin_step, True, 1e-4, cap, False, trace,
            np.empty(2), work,
        )  # fmt: skip
        return cycles

    cycles = solve("ccd", n, point, step_deg).cycles
    if kernel() != cycles:
        raise RuntimeError(f"kernel and solve disagree at n={n}, point {point}, {step_deg} deg")
    times = {
        "solve": _per_call(lambda: solve("ccd", n, point, step_deg), repeat),
        "shape": _per_call(lambda: solve("ccd", n, point, step_deg).crossings, repeat),
        "kernel": _per_call(kernel, repeat),
        "trig": _per_call(lambda: _trig_solve(lengths, tx, ty, step, 0.01, cap, False), repeat),
    }
    us = {name: value * 1e6 for name, value in times.items()}
    return (
        f"{n:4d} {point:5d} {step_deg:5g} {cycles:6d}  {us['solve']:8.1f} {us['shape']:8.1f} "
        f"{us['kernel']:8.1f} {us['trig']:8.1f}  {us['solve'] - us['kernel']:12.1f}"
    )


def per_call_table(repeat: int) -> None:
    """Print what one call of ``solve`` costs against the kernel (see the module docstring)."""
    print(f"\nper call [us], CCD on the paper's points (best of {repeat} loops)")
    print(
        f"{'n':>4} {'point':>5} {'step':>5} {'cycles':>6}  {'solve':>8} {'+shape':>8} "
        f"{'kernel':>8} {'trig':>8}  {'solve-kernel':>12}"
    )
    for n, point, step_deg in PER_CALL_CASES:
        print(_per_call_row(n, point, step_deg, repeat))


if __name__ == "__main__":
    main()
