"""Sub-env steps per second of the native vector env against CartPoleVectorEnv, in one run.

For ``--num-envs`` (default 64 and 1024) and n = 10 links (``--n-links``), prints the rate of
``NLinkChainVectorEnv.step`` in joints mode and in cyclic mode (CCD and iCCD schedules) in
sub-env steps per second, next to Gymnasium's native ``CartPoleVectorEnv`` at the same count,
and their ratio, for three episode lengths:

* ``never``: the default cap (``10000 n`` cycles), so that (almost) no episode ends;
* ``20``: ``max_cycles=20``, the sub-envs truncate every 20 steps and reset: they start
  together, so most end together (one step in 20 resets nearly all of them), and the few that
  terminate early fall out of step and end in the steps between;
* ``20s``: the same, with the sub-envs' episodes staggered beforehand (sub-env ``k`` reset at
  step ``k mod 20``), so that about ``num_envs / 20`` end at every step, as CartPole's do;
* ``50n``: ``max_cycles=50 n``, the training horizon of a joints-mode suite id.

Every figure is one ``step`` of the whole batch as a training loop calls it: the action
checks, the compiled step, the resets of the sub-envs that end (``--autoreset-mode``:
``NextStep``, the default and CartPole's, or ``SameStep`` with its ``final_obs`` and
``final_info``), the rewards, flags and info dict, and counting the episodes that ended (two
``np.count_nonzero`` per step, for CartPole alike). CartPole's random actions end its
episodes after about 20 steps, so it resets all along too. ``vs never`` is the rate over
the same mode's ``never`` rate; ``ended`` counts the episodes that ended over all the timed
runs of the case and, in brackets, per 1000 sub-env steps (the chain's, then CartPole's in
the same turns).

Actions are drawn beforehand (a cycle of 64 batches with zero mean per sub-env, so the
unwrapped angles do not drift away over a long run). All cases of one mode and CartPole are
timed in turns, ``--repeats`` runs of ``--seconds`` each, so that they see the same machine
load; the figures are the best run of each (``--statistic median`` for the median): on a
shared machine other work only ever slows a run down.

Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_vector.py
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_vector.py --num-envs 1024 \\
        --autoreset-mode SameStep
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


def rate(env: Any, actions: Sequence[Any], seconds: float) -> tuple[float, int, int]:
    """``(sub-env steps per second, sub-env steps, episodes ended)`` of ``env.step``.

    Runs whole passes through ``actions`` for at least ``seconds``; the env resets itself.
    """
    count = ended = 0
    start = time.perf_counter()
    while True:
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            ended += np.count_nonzero(terminated) + np.count_nonzero(truncated)
        count += len(actions)
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return count * env.num_envs / elapsed, count * env.num_envs, int(ended)


def chain_actions(rng: np.random.Generator, shape: tuple[int, ...]) -> list[np.ndarray]:
    batches = rng.uniform(-0.5, 0.5, (64, *shape))
    batches -= batches.mean(axis=0)  # zero drift of q over one cycle of the batches
    return list(batches)


def stagger(env: NLinkChainVectorEnv, actions: Sequence[Any], period: int) -> None:
    """Reset sub-env ``k`` at step ``k mod period``: episodes out of step with each other."""
    phase = np.arange(env.num_envs) % period
    for step in range(period):
        env.step(actions[step % len(actions)])
        env.reset(options={"reset_mask": phase == step})


class Case:
    """One env timed in turns with the others: its rates and its episode count."""

    def __init__(self, env: Any, actions: Sequence[Any]) -> None:
        self.env, self.actions = env, actions
        self.rates: list[float] = []
        self.steps = self.ended = 0

    def run(self, seconds: float) -> None:
        steps_per_second, steps, ended = rate(self.env, self.actions, seconds)
        self.rates.append(steps_per_second)
        self.steps += steps
        self.ended += ended

    def figure(self, statistic: str) -> float:
        return max(self.rates) if statistic == "best" else statistics.median(self.rates)

    def ended_per_1000(self) -> float:
        return 1000.0 * self.ended / self.steps


def main(argv: Sequence[str] | None = None) -> None:
    """Print the table (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--num-envs", type=int, nargs="+", default=[64, 1024])
    parser.add_argument("--n-links", type=int, default=10)
    parser.add_argument("--seconds", type=float, default=1.0, help="per timed run")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--autoreset-mode", choices=["NextStep", "SameStep"], default="NextStep")
    parser.add_argument("--statistic", choices=["best", "median"], default="best")
    args = parser.parse_args(argv)

    rng = np.random.default_rng(0)
    n = args.n_links
    modes = [("joints", "ccd"), ("cyclic", "ccd"), ("cyclic", "iccd")]
    lengths: list[tuple[str, int | None]] = [
        ("never", None),
        ("20", 20),
        ("20s", 20),
        ("50n", 50 * n),
    ]
    print(
        f"n_links={n}, autoreset {args.autoreset_mode}; sub-env steps/s, {args.statistic} of "
        f"{args.repeats} x {args.seconds} s; load average {os.getloadavg()[0]:.2f}"
    )
    print(
        f"{'num_envs':>8}  {'mode':<12} {'episode':>7} {'NLinkChain':>12} {'CartPole':>12} "
        f"{'ratio':>6} {'vs never':>8}  ended (per 1000 steps): chain / CartPole"
    )
    for num_envs in args.num_envs:
        cartpole_env = CartPoleVectorEnv(num_envs)
        cartpole_env.reset(seed=0)
        cart_actions = list(rng.integers(0, 2, (64, num_envs)))
        for mode, schedule in modes:
            cartpole = Case(cartpole_env, cart_actions)
            cases = {}
            for label, max_cycles in lengths:
                env = NLinkChainVectorEnv(
                    num_envs,
                    n_links=n,
                    action_mode=mode,
                    schedule=schedule,
                    max_cycles=max_cycles,
                    autoreset_mode=args.autoreset_mode,
                )
                env.reset(seed=0)
                actions = chain_actions(rng, env.action_space.shape)
                env.step(actions[0])  # compile (or load the cached kernels) outside the timing
                if label == "20s":
                    stagger(env, actions, 20)
                cases[label] = Case(env, actions)
            for _ in range(args.repeats):  # in turns, so all see the same machine load
                cartpole.run(args.seconds)
                for case in cases.values():
                    case.run(args.seconds)
            theirs = cartpole.figure(args.statistic)
            never = cases["never"].figure(args.statistic)
            name = f"{mode}/{schedule}" if mode == "cyclic" else mode
            for label, case in cases.items():
                ours = case.figure(args.statistic)
                print(
                    f"{num_envs:>8}  {name:<12} {label:>7} {ours / 1e6:>10.2f} M "
                    f"{theirs / 1e6:>10.2f} M {ours / theirs:>6.2f} {ours / never:>8.2f} "
                    f"  {case.ended:>9} ({case.ended_per_1000():5.1f}) / "
                    f"{cartpole.ended:>9} ({cartpole.ended_per_1000():5.1f})"
                )


if __name__ == "__main__":
    main()
