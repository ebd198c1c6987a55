"""Sub-env steps per second of the native vector env against CartPoleVectorEnv, in one run.

For ``--num-envs`` (default 64 and 1024) and n = 10 links (``--n-links``), prints the rate of
``NLinkChainVectorEnv.step`` in joints mode and in cyclic mode (CCD and iCCD schedules) in
sub-env steps per second, next to Gymnasium's native ``CartPoleVectorEnv`` at the same count,
and their ratio. Actions are drawn beforehand (a cycle of 64 batches with zero mean per sub-env,
so the unwrapped angles do not drift away over a long run); the two envs are timed in turns
and every figure is the median of ``--repeats`` runs of ``--seconds`` each, so that the
ratio holds on a shared machine even where the absolute rates do not.

Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_vector.py
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_vector.py --num-envs 256 --n-links 100
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

from chain_env.envs.vector import NLinkChainVectorEnv


def rate(env: Any, actions: Sequence[Any], seconds: float) -> float:
    """Sub-env steps per second of ``env.step`` over ``seconds`` (the env resets itself)."""
    count = 0
    start = time.perf_counter()
    while True:
        for action in actions:
            env.step(action)
        count += len(actions)
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return count * env.num_envs / elapsed


def chain_actions(rng: np.random.Generator, shape: tuple[int, ...]) -> list[np.ndarray]:
    batches = rng.uniform(-0.5, 0.5, (64, *shape))
    batches -= batches.mean(axis=0)  # zero drift of q over one cycle of the batches
    return list(batches)


def main(argv: Sequence[str] | None = None) -> None:
    """Print the table (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--num-envs", type=int, nargs="+", default=[64, 1024])
    parser.add_argument("--n-links", type=int, default=10)
    parser.add_argument("--seconds", type=float, default=1.0, help="per timed run")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)

    rng = np.random.default_rng(0)
    modes = [("joints", "ccd"), ("cyclic", "ccd"), ("cyclic", "iccd")]
    print(
        f"n_links={args.n_links}; sub-env steps/s, median of {args.repeats} x {args.seconds} s; "
        f"load average {os.getloadavg()[0]:.2f}"
    )
    print(f"{'num_envs':>8}  {'mode':<13} {'NLinkChain':>12} {'CartPole':>12} {'ratio':>7}")
    for num_envs in args.num_envs:
        cartpole = CartPoleVectorEnv(num_envs)
        cartpole.reset(seed=0)
        cart_actions = list(rng.integers(0, 2, (64, num_envs)))
        for mode, schedule in modes:
            env = NLinkChainVectorEnv(
                num_envs, n_links=args.n_links, action_mode=mode, schedule=schedule
            )
            env.reset(seed=0)
            actions = chain_actions(rng, env.action_space.shape)
            env.step(actions[0])  # compile (or load the cached kernels) outside the timing
            ours_runs, theirs_runs = [], []
            for _ in range(args.repeats):  # in turns, so both see the same machine load
                ours_runs.append(rate(env, actions, args.seconds))
                theirs_runs.append(rate(cartpole, cart_actions, args.seconds))
            ours = statistics.median(ours_runs)
            theirs = statistics.median(theirs_runs)
            label = f"{mode}/{schedule}" if mode == "cyclic" else mode
            print(
                f"{num_envs:>8}  {label:<13} {ours / 1e6:>10.2f} M {theirs / 1e6:>10.2f} M "
                f"{ours / theirs:>7.2f}"
            )


if __name__ == "__main__":
    main()
