"""Per-solve time of our solvers against ikpy on the paper's three points, n = 10, 50, 100.

ikpy (the optional extra ``bench``: ``pip install -e ".[bench]"``) is imported lazily. Its chain
is the paper's: ``n`` unit links in the plane, revolute about z, the end effector one link past
the last joint, started straight. ikpy solves a different problem: it runs scipy's
least-squares optimiser over all joints at once, with no max step per cycle, to its own
tolerance (about 1e-7 here, far under the 0.01 limit). It is the "off-the-shelf IK library"
reference; the ratios say how many of our solves fit in one of its, all measured in this run.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_ikpy.py
"""

from __future__ import annotations

import argparse
import importlib
import math
import time
import warnings
from typing import Any

import numpy as np

from baselines import solve
from chain_env.task import paper_point

METHODS = ("ccd", "iccd", "fabrik", "dls")


def ikpy_chain(n: int) -> Any:
    """The paper's planar chain as an ikpy ``Chain`` (origin, ``n`` revolute joints, a tip)."""
    chain_mod = importlib.import_module("ikpy.chain")
    link_mod = importlib.import_module("ikpy.link")
    links = [link_mod.OriginLink()]
    for i in range(n):
        links.append(
            link_mod.URDFLink(
                name=f"joint{i}",
                origin_translation=np.array([0.0 if i == 0 else 1.0, 0.0, 0.0]),
                origin_orientation=np.zeros(3),
                rotation=np.array([0.0, 0.0, 1.0]),
            )
        )
    links.append(
        link_mod.URDFLink(
            name="tip",
            origin_translation=np.array([1.0, 0.0, 0.0]),
            origin_orientation=np.zeros(3),
            joint_type="fixed",
        )
    )
    mask = [False] + [True] * n + [False]
    return chain_mod.Chain(links, active_links_mask=mask, jax_precompile=False)


def time_ikpy(chain: Any, n: int, target: np.ndarray, repeat: int) -> tuple[float, float]:
    """Best wall time of ``repeat`` ikpy solves from the straight chain, and its final error."""
    goal = [float(target[0]), float(target[1]), 0.0]
    start = np.zeros(n + 2)
    best = math.inf
    q = start
    for _ in range(repeat):
        clock = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # ikpy warns about the fixed links' bounds
            q = chain.inverse_kinematics(target_position=goal, initial_position=start)
        best = min(best, time.perf_counter() - clock)
    error = float(np.linalg.norm(chain.forward_kinematics(q)[:3, 3] - goal))
    return best, error


def main(argv: list[str] | None = None) -> None:
    """Print per-solve times and ratios (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=float, default=10.0, help="our max step [deg]")
    parser.add_argument("--repeat", type=int, default=3, help="best of this many timings")
    args = parser.parse_args(argv)
    if args.repeat < 1 or not args.step > 0:
        parser.error("--repeat must be >= 1 and --step > 0")
    try:
        importlib.import_module("ikpy")
    except ImportError:
        parser.exit(1, "ikpy is not installed: pip install -e '.[bench]'\n")

    solve("ccd", 3, 1, 10.0)  # compile the kernels (or load them from numba's cache)
    print(f"our max step {args.step:g} deg, error limit 0.01; times are the best of {args.repeat}")
    header = f"{'n':>4} {'point':>5} {'ikpy s':>9} {'ikpy err':>9}"
    header += "".join(f" {m + ' s':>11} {'ikpy/' + m:>11}" for m in METHODS)
    print(header)
    for n in (10, 50, 100):
        chain = ikpy_chain(n)
        for point in (1, 2, 3):
            target = paper_point(point, np.ones(n))
            ikpy_s, ikpy_err = time_ikpy(chain, n, target, args.repeat)
            line = f"{n:4d} {point:5d} {ikpy_s:9.4f} {ikpy_err:9.1e}"
            for method in METHODS:
                ours = min(solve(method, n, point, args.step).time_s for _ in range(args.repeat))
                reached = solve(method, n, point, args.step).reached
                line += f" {ours:11.2e} {ikpy_s / ours:11.0f}" + ("" if reached else "!")
            print(line)
    print("('!' after a ratio: that method did not reach the point)")


if __name__ == "__main__":
    main()
