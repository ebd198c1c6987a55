"""The SB3 model of a run: ``PPO``, ``A2C``, ``SAC`` or ``TD3``, built from its ``Args``.

:func:`build_model` maps the run's resolved fields onto the algorithm's constructor (the field
names are SB3's, so the mapping is the list of fields each algorithm reads), its policy
(``MlpPolicy``; ``MultiInputPolicy`` on a goal id; the shared policies of ``--features
shared``) and ``policy_kwargs`` (the networks, the activation, the initial log std, the
kinematic features). On a goal id SAC and TD3 store their transitions in SB3's
``HerReplayBuffer``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import stable_baselines3
import torch
from stable_baselines3.common.logger import configure as configure_logger
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import VecEnv

from train.algos import ALGO_KWARGS
from train.config import Args
from train.mixed import is_mixed
from train.policy import KinematicFeatures
from train.shared import SharedCyclicPolicy, SharedJointsPolicy

__all__ = ["build_model", "policy_kwargs"]


def policy_kwargs(args: Args) -> dict[str, Any]:
    """The ``policy_kwargs`` of the run's policy (networks, activation, features)."""
    arch = list(args.net_arch)
    critic = "vf" if args.algo in ("ppo", "a2c") else "qf"
    kwargs: dict[str, Any] = {
        "net_arch": {"pi": arch, critic: arch},
        "activation_fn": {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[args.activation],
    }
    if args.log_std_init is not None:
        kwargs["log_std_init"] = args.log_std_init
    if is_mixed(args):
        pass  # the plain MLP on the features: its trunk and head are the shipped ones
    elif args.features == "shared" and args.action_mode == "cyclic":
        kwargs["max_step"] = math.radians(args.max_step_deg)
    elif args.features == "kinematic":
        kwargs["features_extractor_class"] = KinematicFeatures
        kwargs["features_extractor_kwargs"] = {"n_links": args.n_links}
    return kwargs


def _policy_class(args: Args) -> Any:
    if args.is_goal:
        return "MultiInputPolicy"
    if args.features != "shared" or is_mixed(args):  # a mix observes the features themselves
        return "MlpPolicy"
    return SharedCyclicPolicy if args.action_mode == "cyclic" else SharedJointsPolicy


def _linear_schedule(initial: float) -> Callable[[float], float]:
    def schedule(progress_remaining: float) -> float:
        return initial * progress_remaining

    return schedule


def build_model(args: Args, venv: VecEnv, run_dir: Path) -> Any:
    """The untrained SB3 model of ``args.algo`` on ``venv``, seeded, on the CPU.

    Logging: TensorBoard in ``run_dir`` with ``args.tensorboard``; else a logger that writes no
    file (stdout when ``verbose``), since SB3's default makes an empty ``SB3-<date>`` folder in
    the temp directory on every ``learn()`` without a log directory.
    """
    lr: float | Callable[[float], float] = args.learning_rate
    if args.lr_schedule == "linear":
        lr = _linear_schedule(args.learning_rate)
    kwargs: dict[str, Any] = {name: getattr(args, name) for name in ALGO_KWARGS[args.algo]}
    if args.algo == "sac" and args.ent_coef is None:
        kwargs["ent_coef"] = "auto"
    if args.algo == "td3" and args.action_noise_std:
        size = venv.action_space.shape[-1]
        kwargs["action_noise"] = NormalActionNoise(
            np.zeros(size), np.full(size, args.action_noise_std)
        )
    if args.is_goal and args.algo in ("sac", "td3"):
        kwargs["replay_buffer_class"] = stable_baselines3.HerReplayBuffer
        kwargs["replay_buffer_kwargs"] = {
            "n_sampled_goal": args.n_sampled_goal,
            "goal_selection_strategy": args.goal_selection_strategy,
        }
    algorithm = getattr(stable_baselines3, args.algo.upper())
    model = algorithm(
        _policy_class(args),
        venv,
        learning_rate=lr,
        policy_kwargs=policy_kwargs(args),
        tensorboard_log=str(run_dir) if args.tensorboard else None,
        seed=args.seed,
        device="cpu",
        verbose=args.verbose,
        **kwargs,
    )
    if not args.tensorboard:
        model.set_logger(configure_logger(str(run_dir), ["stdout"] if args.verbose else []))
    return model
