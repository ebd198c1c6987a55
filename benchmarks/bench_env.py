"""Steps per second of NLinkChain-v0 against CartPole-v1, measured in the same run.

Prints, for n = 10 links (``--n-links``) in both action modes and three episode lengths, the
step rate through ``gymnasium.make`` (OrderEnforcing + PassiveEnvChecker) and on the unwrapped
env, each as a ratio to CartPole-v1 measured the same way in the same process, plus the rate
of the compiled kernel alone (``chain_env._step.step_single``, what bounds the Python step;
episodes that never end). The episode lengths:

* ``never``: the default cap (``10000 n`` cycles), so that (almost) no episode ends;
* ``20``: ``max_cycles=20``, an episode ends every 20 steps;
* ``50n``: ``max_cycles=50 n``, the training horizon of a joints-mode suite id.

Each figure is a training loop's ``step`` and, when an episode ends (``terminated or
truncated``), its ``reset()`` inside the timed loop, as a training loop would; CartPole's random
actions end its episodes after about 20 steps, so it resets all along too. ``ended`` counts the
episodes that ended over all the timed runs of a row. Actions are drawn beforehand; every
figure is the best of ``--repeats`` runs of ``--steps`` steps (``--statistic median`` for the
median): on a shared machine other work only ever slows a run down.

Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_env.py
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_env.py --n-links 100 --steps 50000
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

import chain_env
from chain_env import _step


def steps_per_second(
    env: Any, actions: Sequence[Any], repeats: int, pick: Callable[[list[float]], float]
) -> tuple[float, int]:
    """``(rate, episodes ended)`` of ``env.step`` over ``repeats`` passes through ``actions``."""
    rates = []
    ended = 0
    for r in range(repeats):
        env.reset(seed=r)
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
                ended += 1
        rates.append(len(actions) / (time.perf_counter() - start))
    return pick(rates), ended


def kernel_steps_per_second(
    env: Any, actions: Sequence[Any], repeats: int, pick: Callable[[list[float]], float]
) -> float:
    """Rate of the compiled step kernel alone (on a copy of the env's state)."""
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
    return pick(rates)


def main(argv: Sequence[str] | None = None) -> dict[str, float]:
    """Run the benchmark, print the table and return the rates by name."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=100_000, help="steps per timed run")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs")
    parser.add_argument("--n-links", type=int, default=10, help="links of NLinkChain-v0")
    parser.add_argument("--statistic", choices=["best", "median"], default="best")
    args = parser.parse_args(argv)
    pick: Callable[[list[float]], float] = max if args.statistic == "best" else statistics.median
    n = args.n_links

    rng = np.random.default_rng(0)
    cart_actions = [int(a) for a in rng.integers(0, 2, args.steps)]
    cart = gym.make("CartPole-v1")
    rates: dict[str, float] = {}
    ended: dict[str, int] = {}
    for kind, env in (("make", cart), ("unwrapped", cart.unwrapped)):
        name = f"CartPole-v1 {kind}"
        rates[name], ended[name] = steps_per_second(env, cart_actions, args.repeats, pick)
    for mode in ("joints", "cyclic"):
        for label, max_cycles in (("never", None), ("20", 20), ("50n", 50 * n)):
            env = gym.make(chain_env.ENV_IDS[0], n_links=n, action_mode=mode, max_cycles=max_cycles)
            shape = env.action_space.shape
            actions = list(rng.uniform(-1, 1, (args.steps, *shape)).astype(np.float32))
            steps_per_second(env.unwrapped, actions[:1000], 1, pick)  # load the compiled kernels
            for kind, target in (("make", env), ("unwrapped", env.unwrapped)):
                name = f"NLinkChain {mode} {label} {kind}"
                rates[name], ended[name] = steps_per_second(target, actions, args.repeats, pick)
            if label == "never":
                rates[f"NLinkChain {mode} kernel only"] = kernel_steps_per_second(
                    env, actions, args.repeats, pick
                )

    print(
        f"n_links={n}, {args.steps} steps x {args.repeats} runs ({args.statistic}); "
        f"load average {os.getloadavg()[0]:.2f}"
    )
    print(f"{'':36s} {'steps/s':>10s} {'us/step':>8s} {'ratio to CartPole':>18s} {'ended':>7s}")
    for name, rate in rates.items():
        kind = "make" if name.endswith("make") else "unwrapped"
        ratio = rate / rates[f"CartPole-v1 {kind}"]
        count = str(ended[name]) if name in ended else "-"
        print(f"{name:36s} {rate:10.0f} {1e6 / rate:8.2f} {ratio:18.2f} {count:>7s}")
    return rates


if __name__ == "__main__":
    main()
