"""Cycles per second of ``solve_batch("learned")`` against the policy's env episodes in Python.

The same episodes (the test split's first ``--episodes`` seeded targets of ``NLinkChain-v0``,
straight start, cap ``--cap-per-link`` ``n``) are run by

* ``env loop``: ``policy.predict(obs)`` then ``env.step(action)`` in a Python loop, one
  episode after another (what a user writes with SB3's conventions; the env's compiled step,
  the compiled forward pass, their Python calls): the reference;
* ``solve_batch w=1``: :func:`baselines.solve_batch` ``("learned", ...)`` on one thread, timed
  as a user pays it (validation, the policy's checks, the compiled call, the result; the
  policy loaded and the kernel compiled before the clock starts);
* ``solve_batch``: the same on every available core (``--workers``).

The cycle totals of the three are equal (the solver is the env episode bit for bit); the ratios
are cycles per second over the env loop's, each the best of ``--repeat`` timings taken in turns.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_learned_solve.py
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import chain_env  # noqa: F401  (registers the ids)
from baselines import solve_batch
from baselines.cores import available_cores
from baselines.learned import load_learned
from chain_env.splits import split_seeds


def _env_loop(policy: object, env: gym.Env, seeds: list[int]) -> tuple[int, np.ndarray]:
    total = 0
    targets = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        targets.append(env.unwrapped.target)
        while True:
            action, _ = policy.predict(obs)  # type: ignore[attr-defined]
            obs, _, terminated, truncated, _ = env.step(action)
            total += 1
            if terminated or truncated:
                break
    return total, np.array(targets)


def main() -> None:
    """Time the three and print cycles per second and the ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-links", type=int, default=20)
    parser.add_argument("--max-step-deg", type=float, default=10.0)
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--cap-per-link", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--workers", type=int, default=available_cores())
    args = parser.parse_args()
    n, step = args.n_links, args.max_step_deg
    cap = args.cap_per_link * n
    policy = load_learned(step)
    env = gym.make(
        "NLinkChain-v0", n_links=n, max_step_deg=step, action_mode="cyclic", max_cycles=cap
    )
    seeds = split_seeds("test", args.episodes)
    _, targets = _env_loop(policy, env, seeds[:1])  # compiled and loaded before the clocks
    solve_batch("learned", n, targets, step, max_cycles=cap, policy=policy)
    best = {"env loop": float("inf"), "solve_batch w=1": float("inf"), "solve_batch": float("inf")}
    cycles: dict[str, int] = {}
    for _ in range(args.repeat):
        clock = time.perf_counter()
        cycles["env loop"], targets = _env_loop(policy, env, seeds)
        best["env loop"] = min(best["env loop"], time.perf_counter() - clock)
        for name, workers in (("solve_batch w=1", 1), ("solve_batch", args.workers)):
            clock = time.perf_counter()
            batch = solve_batch(
                "learned", n, targets, step, max_cycles=cap, policy=policy, workers=workers
            )
            best[name] = min(best[name], time.perf_counter() - clock)
            cycles[name] = int(batch.cycles.sum())
    reference = cycles["env loop"] / best["env loop"]
    print(f"n = {n}, {step:g} deg, {args.episodes} test-split episodes, cap {cap}")
    for name, seconds in best.items():
        rate = cycles[name] / seconds
        print(
            f"{name:16s} {cycles[name]:>10d} cycles  {seconds:8.3f} s  "
            f"{rate / 1e6:7.3f} M cycles/s  {rate / reference:7.1f}x"
        )


if __name__ == "__main__":
    main()
