"""SB3 PPO frames per second on the native adapter against SB3's DummyVecEnv, in one run.

Both envs are built the standard way and monitored: ``train.sb3_vec.make_sb3_vec_env``
(``VecMonitor`` over the adapter of the batched vector env) and SB3's ``make_vec_env`` (a
``DummyVecEnv`` of ``Monitor``-wrapped single envs), with the same ``--num-envs``, seed and
PPO hyperparameters, and ``torch.set_num_threads(1)``. Two figures per backend:

* ``collect``: rollout collection alone (PPO with its gradient update skipped): the env, the
  policy's forward pass and the rollout buffer, where the env's speed shows;
* ``train``: full PPO training, where the gradient updates, not the env, take most of the
  time unless the configuration is built for throughput.

Two presets (``--preset``), each flag can still be overridden:

* ``defaults``: the hyperparameters of ``train.ppo.Args`` (``num_envs``, ``n_steps``,
  ``batch_size``, ``n_epochs``, ``net_arch``), read from the dataclass at run time;
* ``throughput``: a configuration chosen for frames per second, not validated for learning:
  512 envs, ``n_steps=16`` (the same 8192 samples per update), one batch of 8192, 2 epochs, a
  64x64 MLP. Many envs amortise SB3's per-step Python and torch overhead over more
  sub-envs, and few epochs keep the update from hiding the env.

fps = timesteps / wall time of ``learn`` (SB3's own ``time/fps``); every figure is the median
of ``--repeats`` runs, the backends timed in turns. The chain has ``--n-links`` links (10 by
default, the issue's figure; ``train.ppo``'s own default is 5).

Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_ppo_fps.py
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_ppo_fps.py --preset throughput
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_ppo_fps.py --num-envs 64 --n-steps 64
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Sequence
from typing import Any

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

from train.ppo import Args
from train.sb3_vec import make_sb3_vec_env

_DEFAULTS = Args()
PRESETS: dict[str, dict[str, Any]] = {
    "defaults": {
        "num_envs": _DEFAULTS.num_envs,
        "n_steps": _DEFAULTS.n_steps,
        "batch_size": _DEFAULTS.batch_size,
        "n_epochs": _DEFAULTS.n_epochs,
        "net_arch": list(_DEFAULTS.net_arch),
    },
    "throughput": {
        "num_envs": 512,
        "n_steps": 16,
        "batch_size": 8192,
        "n_epochs": 2,
        "net_arch": [64, 64],
    },
}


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


def main(argv: Sequence[str] | None = None) -> dict[str, float]:
    """Print the table (see the module docstring) and return the medians by name."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", choices=sorted(PRESETS), default="defaults")
    parser.add_argument("--num-envs", type=int)
    parser.add_argument("--n-links", type=int, default=10)
    parser.add_argument("--action-mode", choices=["joints", "cyclic"], default="joints")
    parser.add_argument("--max-cycles", type=int, default=200, help="training episode cap")
    parser.add_argument("--n-steps", type=int)
    parser.add_argument("--batch-size", type=int)
    parser.add_argument("--n-epochs", type=int)
    parser.add_argument("--net-arch", type=int, nargs="+")
    parser.add_argument("--rollouts", type=int, default=4, help="rollouts per timed run")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    for key, value in PRESETS[args.preset].items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    torch.set_num_threads(1)
    for backend in ("native", "dummy"):  # load the compiled kernels outside the timing
        warm = make_env(backend, args)
        warm.reset()
        warm.step([warm.action_space.sample() for _ in range(args.num_envs)])
        warm.close()

    print(
        f"PPO fps ({args.preset}), n_links={args.n_links} {args.action_mode}, "
        f"num_envs={args.num_envs}, n_steps={args.n_steps}, batch_size={args.batch_size}, "
        f"n_epochs={args.n_epochs}, net_arch={list(args.net_arch)}, median of {args.repeats}; "
        f"load average {os.getloadavg()[0]:.2f}"
    )
    print(f"{'phase':<8} {'native':>10} {'dummy':>10} {'ratio':>7}")
    result: dict[str, float] = {}
    for phase in ("collect", "train"):
        runs: dict[str, list[float]] = {"native": [], "dummy": []}
        for _ in range(args.repeats):
            for backend in runs:
                runs[backend].append(fps(backend, phase, args))
        native = statistics.median(runs["native"])
        dummy = statistics.median(runs["dummy"])
        result[f"{phase} native"], result[f"{phase} dummy"] = native, dummy
        print(f"{phase:<8} {native:>10.0f} {dummy:>10.0f} {native / dummy:>7.2f}")
    return result


if __name__ == "__main__":
    main()
