"""Steps per second of NLinkChain-v0 against CartPole-v1, measured in the same run.

Prints, for n = 10 links (``--n-links``) in both action modes, the step rate through
``gymnasium.make`` (OrderEnforcing + PassiveEnvChecker) and on the unwrapped env, each as a
ratio to CartPole-v1 measured the same way in the same process, plus the rate of the compiled
kernel alone (``chain_env._step.step_single``, what bounds the Python step). Actions are drawn
beforehand; an episode that ends is reset inside the timed loop, as a training loop would.
Every figure is the median of ``--repeats`` runs of ``--steps`` steps.

Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_env.py
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_env.py --n-links 100 --steps 50000
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

import chain_env
from chain_env import _step


def steps_per_second(env: Any, actions: Sequence[Any], repeats: int, seed: int = 0) -> float:
    """Median rate of ``env.step`` over ``repeats`` passes through ``actions``."""
    rates = []
    for r in range(repeats):
        env.reset(seed=seed + r)
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        rates.append(len(actions) / (time.perf_counter() - start))
    return statistics.median(rates)


def kernel_steps_per_second(env: Any, actions: Sequence[Any], repeats: int) -> float:
    """Median rate of the compiled step kernel alone (on a copy of the env's state)."""
    raw = env.unwrapped
    raw.reset(seed=0)
    state, counters = raw._state.copy(), raw._counters.copy()
    params, scratch, obs = raw._params, raw._scratch.copy(), raw._obs.copy()
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for action in actions:
            _step.step_single(state, counters, params, scratch, action, obs)
        rates.append(len(actions) / (time.perf_counter() - start))
    return statistics.median(rates)


def main(argv: Sequence[str] | None = None) -> dict[str, float]:
    """Run the benchmark, print the table and return the rates by name."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=100_000, help="steps per timed run")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs (median)")
    parser.add_argument("--n-links", type=int, default=10, help="links of NLinkChain-v0")
    args = parser.parse_args(argv)

    rng = np.random.default_rng(0)
    cart_actions = [int(a) for a in rng.integers(0, 2, args.steps)]
    cart = gym.make("CartPole-v1")
    rates = {
        "CartPole-v1 make": steps_per_second(cart, cart_actions, args.repeats),
        "CartPole-v1 unwrapped": steps_per_second(cart.unwrapped, cart_actions, args.repeats),
    }
    for mode in ("joints", "cyclic"):
        env = gym.make(chain_env.ENV_IDS[0], n_links=args.n_links, action_mode=mode)
        shape = env.action_space.shape
        actions = list(rng.uniform(-1, 1, (args.steps, *shape)).astype(np.float32))
        steps_per_second(env.unwrapped, actions[:1000], 1)  # load the compiled kernels
        rates[f"NLinkChain {mode} make"] = steps_per_second(env, actions, args.repeats)
        rates[f"NLinkChain {mode} unwrapped"] = steps_per_second(
            env.unwrapped, actions, args.repeats
        )
        rates[f"NLinkChain {mode} kernel only"] = kernel_steps_per_second(
            env, actions, args.repeats
        )

    print(
        f"n_links={args.n_links}, {args.steps} steps x {args.repeats} runs (median); "
        f"load average {os.getloadavg()[0]:.2f}"
    )
    print(f"{'':34s} {'steps/s':>10s} {'us/step':>8s} {'ratio to CartPole':>18s}")
    for name, rate in rates.items():
        kind = "make" if name.endswith("make") else "unwrapped"
        ratio = rate / rates[f"CartPole-v1 {kind}"]
        print(f"{name:34s} {rate:10.0f} {1e6 / rate:8.2f} {ratio:18.2f}")
    return rates


if __name__ == "__main__":
    main()
