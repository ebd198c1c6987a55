"""The step's own ``sin``/``cos``, ``tanh`` and ``log1p`` (``chain_env._libm``) against ``math``'s.

The compiled step keeps its own branch-free elementary functions for one reason: speed. The C
library's ``sin``, ``cos``, ``tanh`` and ``log1p`` are opaque calls, so a loop over the chains
that uses them cannot be vectorised. This script times both in the loop shapes of the step
(``chain_env._step``), over a ``(rows, chains)`` block laid out as the step's state:

* ``sincos``: ``cos q`` and ``sin q`` of every joint of every chain (joints mode, ``n`` rows);
* ``tanh``: the fine offset ``tanh(d / (10 eps))`` of every chain (two rows);
* ``log1p``: the ``"log"`` reward's ``log1p(e / eps)`` of every chain (one row).

Each is timed with ``chain_env._libm``'s function and with ``math``'s, in the same compiled
loop, best of ``--repeat``; the script prints millions of values per second and the ratio, and
the largest difference between the two in ulp (the accuracy bought with the speed).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_libm.py
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable

import numba
import numpy as np

from chain_env._libm import log1p, sincos, tanh


@numba.njit(cache=True)
def _sincos_own(q: np.ndarray, c: np.ndarray, s: np.ndarray) -> None:
    for i in range(q.shape[0]):
        for r in range(q.shape[1]):
            s[i, r], c[i, r] = sincos(q[i, r])


@numba.njit(cache=True)
def _sincos_math(q: np.ndarray, c: np.ndarray, s: np.ndarray) -> None:
    for i in range(q.shape[0]):
        for r in range(q.shape[1]):
            x = q[i, r]
            s[i, r] = math.sin(x)
            c[i, r] = math.cos(x)


@numba.njit(cache=True)
def _tanh_own(x: np.ndarray, out: np.ndarray, unused: np.ndarray) -> None:
    for i in range(x.shape[0]):
        for r in range(x.shape[1]):
            out[i, r] = tanh(x[i, r])


@numba.njit(cache=True)
def _tanh_math(x: np.ndarray, out: np.ndarray, unused: np.ndarray) -> None:
    for i in range(x.shape[0]):
        for r in range(x.shape[1]):
            out[i, r] = math.tanh(x[i, r])


@numba.njit(cache=True, error_model="numpy")  # log1p is inlined: the caller's error model
def _log1p_own(x: np.ndarray, out: np.ndarray, unused: np.ndarray) -> None:
    for i in range(x.shape[0]):
        for r in range(x.shape[1]):
            out[i, r] = log1p(x[i, r])


@numba.njit(cache=True)
def _log1p_math(x: np.ndarray, out: np.ndarray, unused: np.ndarray) -> None:
    for i in range(x.shape[0]):
        for r in range(x.shape[1]):
            out[i, r] = math.log1p(x[i, r])


Loop = Callable[[np.ndarray, np.ndarray, np.ndarray], None]


def _best(
    loop: Loop, x: np.ndarray, repeat: int, calls: int
) -> tuple[float, np.ndarray, np.ndarray]:
    a = np.empty_like(x)
    b = np.empty_like(x)
    loop(x, a, b)  # compile (or load the cache)
    best = math.inf
    for _ in range(repeat):
        start = time.perf_counter()
        for _ in range(calls):
            loop(x, a, b)
        best = min(best, (time.perf_counter() - start) / calls)
    return best, a, b


def _ulp(a: np.ndarray, b: np.ndarray) -> float:
    return float((np.abs(a - b) / np.spacing(np.maximum(np.abs(a), np.abs(b)))).max())


def main(argv: list[str] | None = None) -> None:
    """Print values per second of each function, the ratios and the differences in ulp."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--chains", type=int, default=1024, help="chains (columns)")
    parser.add_argument("--n-links", type=int, default=10, help="joints (rows of sincos)")
    parser.add_argument("--repeat", type=int, default=7, help="best of this many timings")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if min(args.chains, args.n_links, args.repeat) < 1:
        parser.error("--chains, --n-links and --repeat must be >= 1")
    rng = np.random.default_rng(args.seed)
    angles = rng.uniform(-20.0, 20.0, (args.n_links, args.chains))
    cases = {
        # Joint angles as an episode accumulates them: a few turns either way.
        "sincos": (_sincos_own, _sincos_math, angles),
        # Offsets over 10 eps: mostly far (saturated), some near the target.
        "tanh": (_tanh_own, _tanh_math, rng.normal(0.0, 30.0, (2, args.chains))),
        # Errors over eps: from the limit (1) to 2 L / eps (2000 for L = 10, eps = 0.01).
        "log1p": (_log1p_own, _log1p_math, rng.uniform(1.0, 2000.0, (1, args.chains))),
    }  # fmt: skip
    print(f"{args.chains} chains; Mvalues/s (best of {args.repeat}), same compiled loop")
    print(f"{'function':8} {'values':>7} {'project':>9} {'math':>9} {'ratio':>6} {'max ulp':>8}")
    for name, (own, libm, x) in cases.items():
        calls = max(1, 2_000_000 // x.size)
        t_own, own_a, own_b = _best(own, x, args.repeat, calls)
        t_libm, libm_a, libm_b = _best(libm, x, args.repeat, calls)
        ulp = _ulp(own_a, libm_a)
        if name == "sincos":  # both outputs (the others' second array is unused)
            ulp = max(ulp, _ulp(own_b, libm_b))
        print(
            f"{name:8} {x.size:7d} {x.size / t_own / 1e6:9.0f} {x.size / t_libm / 1e6:9.0f} "
            f"{t_libm / t_own:6.2f} {ulp:8.1f}"
        )


if __name__ == "__main__":
    main()
