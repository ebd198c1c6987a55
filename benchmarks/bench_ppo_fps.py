"""SB3 PPO frames per second on the native adapter against SB3's DummyVecEnv, in one run.

Both envs are built the standard way and monitored: ``train.sb3_vec.make_sb3_vec_env``
(``VecMonitor`` over the adapter of the batched vector env) and SB3's ``make_vec_env`` (a
``DummyVecEnv`` of ``Monitor``-wrapped single envs), with the same ``--num-envs``, seed and
PPO hyperparameters, and ``torch.set_num_threads(1)``. Two figures per backend:

* ``collect``: rollout collection alone (PPO with its gradient update skipped): the env, the
  policy's forward pass and the rollout buffer, where the env's speed shows;
* ``train``: full PPO training (``--n-steps``, ``--batch-size``, ``--n-epochs``, a
  ``--net-arch`` MLP; the defaults are ``train.ppo.Args``'s), where the gradient updates, not
  the env, take most of the time.

fps = timesteps / wall time of ``learn`` (SB3's own ``time/fps``); every figure is the median
of ``--repeats`` runs, the backends timed in turns.

Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_ppo_fps.py
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_ppo_fps.py --num-envs 64 --n-steps 64
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Sequence
from typing import Any

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

from train.sb3_vec import make_sb3_vec_env


class CollectOnlyPPO(PPO):
    """PPO without its gradient update: ``learn`` then times rollout collection alone."""

    def train(self) -> None:
        """Skip the update (the rollout buffer is filled and discarded)."""


def make_env(backend: str, args: argparse.Namespace) -> Any:
    kwargs = {
        "n_links": args.n_links,
        "action_mode": args.action_mode,
        "max_cycles": args.max_cycles,
        "start": "random",
    }
    if backend == "native":
        return make_sb3_vec_env(num_envs=args.num_envs, seed=0, **kwargs)
    return make_vec_env("chain_env:NLinkChain-v0", n_envs=args.num_envs, seed=0, env_kwargs=kwargs)


def fps(backend: str, phase: str, args: argparse.Namespace) -> float:
    env = make_env(backend, args)
    cls = CollectOnlyPPO if phase == "collect" else PPO
    model = cls(
        "MlpPolicy",
        env,
        n_steps=args.n_steps,
        batch_size=args.batch_size,
        n_epochs=args.n_epochs,
        policy_kwargs={"net_arch": list(args.net_arch)},
        seed=0,
        device="cpu",
    )
    steps = args.rollouts * args.n_steps * args.num_envs
    start = time.perf_counter()
    model.learn(total_timesteps=steps)
    elapsed = time.perf_counter() - start
    env.close()
    return model.num_timesteps / elapsed


def main(argv: Sequence[str] | None = None) -> None:
    """Print the table (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--n-links", type=int, default=10)
    parser.add_argument("--action-mode", choices=["joints", "cyclic"], default="joints")
    parser.add_argument("--max-cycles", type=int, default=200, help="training episode cap")
    parser.add_argument("--n-steps", type=int, default=256)
    parser.add_argument("--batch-size", type=int, default=1024)
    parser.add_argument("--n-epochs", type=int, default=10)
    parser.add_argument("--net-arch", type=int, nargs="+", default=[128, 128])
    parser.add_argument("--rollouts", type=int, default=4, help="rollouts per timed run")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    for backend in ("native", "dummy"):  # load the compiled kernels outside the timing
        warm = make_env(backend, args)
        warm.reset()
        warm.step([warm.action_space.sample() for _ in range(args.num_envs)])
        warm.close()

    print(
        f"PPO fps, n_links={args.n_links} {args.action_mode}, num_envs={args.num_envs}, "
        f"n_steps={args.n_steps}, median of {args.repeats}"
    )
    print(f"{'phase':<8} {'native':>10} {'dummy':>10} {'ratio':>7}")
    for phase in ("collect", "train"):
        runs: dict[str, list[float]] = {"native": [], "dummy": []}
        for _ in range(args.repeats):
            for backend in runs:
                runs[backend].append(fps(backend, phase, args))
        native = statistics.median(runs["native"])
        dummy = statistics.median(runs["dummy"])
        print(f"{phase:<8} {native:>10.0f} {dummy:>10.0f} {native / dummy:>7.2f}")


if __name__ == "__main__":
    main()
