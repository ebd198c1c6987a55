"""PPO comparator for ``NLinkChain-v0``: one CleanRL-style script on top of stable-baselines3.

Run it as ``nlink-train ppo --n-links 5 ...`` or ``python -m train.ppo --n-links 5 ...``; every
flag is a field of :class:`Args` and its ``--help`` text is that field's docstring.

What a run does, top to bottom:

1. parse and validate the :class:`Args` (a bad value exits with status 2 and names it);
2. seed ``random``, numpy and torch in one place and pin ``torch_threads`` (1 by default: the
   shared 2-core machines collapse under torch's OpenMP spinning otherwise);
3. build the training vector env (the native batched env through ``train.sb3_vec`` or SB3's
   ``DummyVecEnv`` of single envs), with the short training horizon, the optional target
   curriculum (:class:`TargetCurriculum`) and, if asked, ``VecNormalize`` of the observations;
4. train SB3 ``PPO`` (by default on :class:`KinematicFeatures` of the observation, inside the
   policy) and write ``DIR/model.zip``, ``DIR/config.json`` and, with ``--normalize``,
   ``DIR/vecnormalize.pkl`` into the run directory ``DIR = out_dir/<env_id>__ppo__<seed>``;
5. evaluate the policy, CCD and iCCD on the same seeded random episodes (those of
   ``nlink-eval policies``) under the benchmark's cycle cap (``10000 n``) and write
   ``DIR/episodes.csv``, ``DIR/eval.csv`` and ``DIR/eval.md``.

The defaults are the configuration that learns (``docs/ppo.md``): gamma 0.8, kinematic
features, a training horizon of 50 n cycles (joints mode) or 100 n (cyclic mode).

Loading a trained model (:func:`load_policy`) only ever reads a path the caller gives.
**Warning:** SB3's ``model.zip`` and ``vecnormalize.pkl`` are unpickled on load (SB3 stores
the policy class and the normalisation statistics with ``cloudpickle``/``pickle``), so loading
one runs code chosen by whoever wrote the file: load only runs you trust.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import itertools
import json
import math
import random
import sys
import textwrap
import time
import typing
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import gymnasium
import numpy as np
import numpy.typing as npt
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from chain_env import task
from chain_env.kinematics import reach_limits

__all__ = [
    "ENV_IDS",
    "EVAL_COLUMNS",
    "Args",
    "KinematicFeatures",
    "PPOPolicy",
    "TargetCurriculum",
    "TrainedRun",
    "build_parser",
    "evaluate_batched",
    "evaluate_policies",
    "evaluate_run",
    "load_policy",
    "main",
    "make_train_env",
    "parse_args",
    "run_dir_for",
    "seed_everything",
    "train",
]

# The only environments this script trains on: an id from this tuple, never a free-form entry
# point (an entry point string would import and run arbitrary code).
ENV_IDS: tuple[str, ...] = ("NLinkChain-v0",)
ALGO = "ppo"
MODEL_FILE = "model.zip"
VECNORM_FILE = "vecnormalize.pkl"
CONFIG_FILE = "config.json"
EVAL_CSV = "eval.csv"
EVAL_MD = "eval.md"
EPISODES_CSV = "episodes.csv"
BENCHMARK_CYCLES_PER_LINK = 10_000  # SPEC, "A cycle": the cap per solve is 10000 n
# Training horizons per link (docs/ppo.md): 20 n left too little time for the final approach.
DEFAULT_TRAIN_CYCLES_PER_LINK = {"joints": 50, "cyclic": 100}

EnvId = Literal["NLinkChain-v0"]
ActionMode = Literal["joints", "cyclic"]
ScheduleName = Literal["ccd", "iccd"]
RewardName = Literal["log", "dense", "sparse"]
TargetName = Literal["random", "point1", "point2", "point3"]
StartName = Literal["straight", "random"]
CurriculumName = Literal["none", "distance"]
VecBackend = Literal["native", "dummy"]
Activation = Literal["tanh", "relu"]
LrSchedule = Literal["constant", "linear"]
FeatureName = Literal["raw", "kinematic"]


@dataclass
class Args:
    """Configuration of one PPO run; the command line is generated from these fields."""

    env_id: EnvId = "NLinkChain-v0"
    """Registered environment id (a fixed choice, never an entry point)."""
    n_links: int = 5
    """Number of links (and joints) of the chain."""
    max_step_deg: float = 10.0
    """Largest joint move per cycle [deg]; an action of +-1 moves a joint by this much."""
    action_mode: ActionMode = "joints"
    """'joints': every step moves all joints; 'cyclic': a step moves the schedule's joint."""
    schedule: ScheduleName = "ccd"
    """Joint order of the cyclic action mode (SPEC 'Joint schedules')."""
    reward_type: RewardName = "log"
    """Step reward of the environment (see chain_env.task.compute_reward)."""
    target: TargetName = "random"
    """Training target distribution: uniform over the reachable annulus, or one paper point."""
    start: StartName = "random"
    """Training start configuration: q = 0 ('straight') or uniform angles ('random')."""
    curriculum: CurriculumName = "none"
    """Target curriculum: 'distance' draws targets within a radius of the start end point."""
    curriculum_start: float = 0.1
    """Initial curriculum radius as a fraction of the total length L."""
    curriculum_fraction: float = 0.5
    """Fraction of total_timesteps over which the curriculum radius grows to 2 L (all targets)."""
    train_cycles_per_link: int | None = None
    """Training horizon in cycles per link, max_cycles = this * n (None: 50 joints, 100 cyclic)."""
    total_timesteps: int = 1_000_000
    """Environment steps to train for (summed over the parallel environments)."""
    num_envs: int = 16
    """Parallel training environments."""
    vec_backend: VecBackend = "native"
    """Training vector env: the batched native env ('native') or SB3's DummyVecEnv ('dummy')."""
    seed: int = 0
    """Seed of the run (python, numpy, torch, the environments and PPO)."""
    learning_rate: float = 3e-4
    """Adam learning rate (initial value when lr_schedule is 'linear')."""
    lr_schedule: LrSchedule = "constant"
    """Learning-rate schedule: 'constant' or 'linear' decay to 0 at the end of training."""
    n_steps: int = 256
    """Rollout length per environment between updates."""
    batch_size: int = 1024
    """Minibatch size of the PPO update."""
    n_epochs: int = 10
    """Passes over each rollout buffer per update."""
    gamma: float = 0.8
    """Discount factor (short: the greedy error decrease is near-optimal; see docs/ppo.md)."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    clip_range: float = 0.2
    """PPO clipping parameter."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient."""
    vf_coef: float = 0.5
    """Value-loss coefficient."""
    max_grad_norm: float = 0.5
    """Gradient-norm clip."""
    target_kl: float | None = None
    """Stop an update's epochs early beyond this approximate KL (None: never)."""
    features: FeatureName = "kinematic"
    """Policy input: the env observation ('raw') or it plus per-joint kinematic features."""
    net_arch: tuple[int, ...] = (128, 128)
    """Hidden layer sizes of the policy and value networks (separate networks)."""
    activation: Activation = "tanh"
    """Hidden activation of the networks."""
    log_std_init: float = -1.0
    """Initial log standard deviation of the Gaussian policy (in action units)."""
    normalize: bool = False
    """Normalise observations with VecNormalize (saved as vecnormalize.pkl; raw features only)."""
    normalize_reward: bool = False
    """Also scale rewards by VecNormalize's running return statistics (training only)."""
    torch_threads: int = 1
    """torch.set_num_threads for the run."""
    tensorboard: bool = False
    """Log to TensorBoard in the run directory."""
    progress_bar: bool = False
    """Show a tqdm progress bar while training."""
    out_dir: str = "runs"
    """Parent directory of the run directory <env_id>__ppo__<seed>."""
    overwrite: bool = False
    """Replace an existing run in the same run directory."""
    eval_episodes: int = 100
    """Seeded random episodes of the final evaluation (0 skips it)."""
    eval_seed: int = 12345
    """Seed of the evaluation episodes (targets, and starts when eval_start is 'random')."""
    eval_start: StartName = "straight"
    """Start configuration of the evaluation episodes."""
    eval_max_cycles: int | None = None
    """Cycle cap of an evaluation episode (None: the benchmark cap 10000 * n_links)."""
    verbose: int = 0
    """SB3 verbosity (0 silent, 1 training statistics)."""

    def __post_init__(self) -> None:
        self.net_arch = tuple(self.net_arch)
        self.validate()

    def validate(self) -> None:
        """Check every field.

        Raises:
            ValueError: Naming the first bad field and its value.
        """
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            choices = _literal_choices(hints[f.name])
            if choices is not None and value not in choices:
                raise ValueError(f"{f.name} must be one of {choices}, got {value!r}")
        positive_ints = (
            "n_links",
            "total_timesteps",
            "num_envs",
            "n_steps",
            "n_epochs",
            "torch_threads",
        )
        for name in positive_ints:
            _check_int(name, getattr(self, name), minimum=1)
        _check_int("batch_size", self.batch_size, minimum=2)
        _check_int("eval_episodes", self.eval_episodes, minimum=0)
        _check_int("seed", self.seed, minimum=0)
        _check_int("eval_seed", self.eval_seed, minimum=0)
        _check_int("verbose", self.verbose, minimum=0)
        if self.eval_max_cycles is not None:
            _check_int("eval_max_cycles", self.eval_max_cycles, minimum=1)
        if self.train_cycles_per_link is not None:
            _check_int("train_cycles_per_link", self.train_cycles_per_link, minimum=1)
        if not self.net_arch or any(
            isinstance(h, bool) or not isinstance(h, (int, np.integer)) or h < 1
            for h in self.net_arch
        ):
            raise ValueError(f"net_arch must be one or more integers >= 1, got {self.net_arch!r}")
        _check_float("max_step_deg", self.max_step_deg, low=0.0, high=180.0, low_open=True)
        _check_float("learning_rate", self.learning_rate, low=0.0, high=1.0, low_open=True)
        _check_float("gamma", self.gamma, low=0.0, high=1.0)
        _check_float("gae_lambda", self.gae_lambda, low=0.0, high=1.0)
        _check_float("clip_range", self.clip_range, low=0.0, high=math.inf, low_open=True)
        _check_float("ent_coef", self.ent_coef, low=0.0, high=math.inf)
        _check_float("vf_coef", self.vf_coef, low=0.0, high=math.inf)
        _check_float("max_grad_norm", self.max_grad_norm, low=0.0, high=math.inf, low_open=True)
        _check_float("log_std_init", self.log_std_init, low=-20.0, high=5.0)
        _check_float("curriculum_start", self.curriculum_start, low=0.0, high=2.0, low_open=True)
        _check_float("curriculum_fraction", self.curriculum_fraction, low=0.0, high=1.0)
        if self.target_kl is not None:
            _check_float("target_kl", self.target_kl, low=0.0, high=math.inf, low_open=True)
        if not isinstance(self.out_dir, str) or not self.out_dir:
            raise ValueError(f"out_dir must be a non-empty path, got {self.out_dir!r}")
        for name in ("normalize", "normalize_reward", "tensorboard", "progress_bar", "overwrite"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        if self.features == "kinematic" and self.normalize:
            raise ValueError(
                "features 'kinematic' recompute the chain from the raw observation inside the "
                "policy, so they need normalize off (pass --no-normalize), got normalize=True"
            )
        if self.curriculum != "none" and self.target != "random":
            raise ValueError(
                f"curriculum {self.curriculum!r} needs target 'random', got {self.target!r}"
            )
        rollout = self.n_steps * self.num_envs
        if self.batch_size > rollout:
            raise ValueError(
                f"batch_size {self.batch_size} exceeds the rollout size n_steps * num_envs = "
                f"{rollout}"
            )
        if rollout % self.batch_size:
            warnings.warn(
                f"n_steps * num_envs = {rollout} is not a multiple of batch_size "
                f"{self.batch_size}: the last minibatch of every epoch is truncated",
                stacklevel=3,
            )
        if self.total_timesteps < rollout:
            warnings.warn(
                f"total_timesteps {self.total_timesteps} is below one rollout "
                f"(n_steps * num_envs = {rollout}); PPO still collects one full rollout",
                stacklevel=3,
            )

    @property
    def train_max_cycles(self) -> int:
        """Training episode cap in cycles (short: the benchmark cap is for evaluation).

        The default horizon per link is 50 cycles in joints mode and 100 in cyclic mode, where
        CCD itself needs a few hundred cycles on the slowest targets (docs/ppo.md).
        """
        per_link = self.train_cycles_per_link
        if per_link is None:
            per_link = DEFAULT_TRAIN_CYCLES_PER_LINK[self.action_mode]
        return per_link * self.n_links

    @property
    def benchmark_max_cycles(self) -> int:
        """Evaluation cap: ``eval_max_cycles`` or the benchmark's ``10000 n``."""
        if self.eval_max_cycles is not None:
            return self.eval_max_cycles
        return BENCHMARK_CYCLES_PER_LINK * self.n_links

    def env_kwargs(self, max_cycles: int, target: Any, start: str) -> dict[str, Any]:
        """Constructor kwargs of ``NLinkChain-v0`` for this run."""
        return {
            "n_links": self.n_links,
            "max_step_deg": self.max_step_deg,
            "max_cycles": max_cycles,
            "target": target,
            "start": start,
            "action_mode": self.action_mode,
            "schedule": self.schedule,
            "reward_type": self.reward_type,
        }

    def to_json(self) -> dict[str, Any]:
        """The fields as JSON-friendly values (tuples become lists)."""
        out = dataclasses.asdict(self)
        out["net_arch"] = list(self.net_arch)
        return out


def _check_int(name: str, value: Any, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")


def _check_float(name: str, value: Any, low: float, high: float, low_open: bool = False) -> None:
    ok = (
        not isinstance(value, bool)
        and isinstance(value, (int, float, np.floating, np.integer))
        and math.isfinite(value)
        and (value > low if low_open else value >= low)
        and value <= high
    )
    if not ok:
        bracket = "(" if low_open else "["
        raise ValueError(
            f"{name} must be a finite number in {bracket}{low}, {high}], got {value!r}"
        )


def _literal_choices(hint: Any) -> tuple[Any, ...] | None:
    if typing.get_origin(hint) is Literal:
        return typing.get_args(hint)
    return None


# --- the command line, generated from Args -------------------------------------------------


def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings of a dataclass: the string literal under each annotated field.

    Python keeps no such docstrings at run time, so they are read from the class source.

    Raises:
        ValueError: If a field has no docstring (every flag needs help text).
    """
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for node, following in itertools.pairwise(body):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(following, ast.Expr)
            and isinstance(following.value, ast.Constant)
            and isinstance(following.value.value, str)
        ):
            docs[node.target.id] = inspect.cleandoc(following.value.value)
    missing = [f.name for f in dataclasses.fields(cls) if f.name not in docs]
    if missing:
        raise ValueError(f"fields without a docstring in {cls.__name__}: {missing}")
    return docs


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _parse_bool(text: str) -> bool:
    lowered = text.strip().lower()
    if lowered in ("1", "true", "yes", "on"):
        return True
    if lowered in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def _optional(parse: Callable[[str], Any]) -> Callable[[str], Any]:
    def convert(text: str) -> Any:
        return None if text.strip().lower() == "none" else parse(text)

    convert.__name__ = getattr(parse, "__name__", "value")
    return convert


def build_parser(prog: str = "nlink-train ppo") -> argparse.ArgumentParser:
    """An ``argparse`` parser with one flag per :class:`Args` field, help from its docstring.

    Booleans take ``--flag`` / ``--no-flag``; ``Literal`` fields list their choices; ``X | None``
    fields accept ``none``; ``net_arch`` takes several integers (``--net-arch 64 64``).
    """
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Train SB3 PPO on NLinkChain-v0 and evaluate it against CCD and iCCD.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    docs = field_docs(Args)
    hints = typing.get_type_hints(Args)
    for f in dataclasses.fields(Args):
        hint = hints[f.name]
        kwargs: dict[str, Any] = {"help": docs[f.name], "default": f.default, "dest": f.name}
        origin = typing.get_origin(hint)
        args = typing.get_args(hint)
        optional = type(None) in args and origin is not Literal
        base = next((a for a in args if a is not type(None)), hint) if optional else hint
        if base is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif typing.get_origin(base) is Literal:
            choices = typing.get_args(base)
            kwargs["choices"] = choices
            kwargs["type"] = type(choices[0])
        elif typing.get_origin(base) is tuple:
            kwargs["type"] = int
            kwargs["nargs"] = "+"
        elif base in (int, float, str):
            kwargs["type"] = _optional(base) if optional else base
            if optional:
                kwargs["metavar"] = f"{base.__name__.upper()}|none"
        else:  # pragma: no cover - guards future fields of an unsupported type
            raise TypeError(f"unsupported type {hint!r} for field {f.name}")
        parser.add_argument(_flag(f.name), **kwargs)
    return parser


def parse_args(argv: Sequence[str] | None = None, prog: str = "nlink-train ppo") -> Args:
    """Parse ``argv`` into :class:`Args`; exits with status 2 and a message on a bad value."""
    parser = build_parser(prog)
    namespace = parser.parse_args(argv)
    try:
        return Args(**vars(namespace))
    except ValueError as exc:
        parser.error(str(exc))
        raise  # unreachable: parser.error exits


def run_dir_for(args: Args) -> Path:
    """Run directory ``out_dir/<env_id>__ppo__<seed>`` (CleanRL's naming without a time stamp)."""
    return Path(args.out_dir) / f"{args.env_id}__{ALGO}__{args.seed}"


def seed_everything(seed: int, torch_threads: int = 1) -> None:
    """The run's one seeding block: ``random``, numpy's legacy global RNG, torch; torch threads."""
    import torch

    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    torch.set_num_threads(torch_threads)
    torch.backends.cudnn.deterministic = True


# --- training aids ----------------------------------------------------------------------------


def sample_target_near(
    rng: np.random.Generator,
    center: npt.ArrayLike,
    radius: float,
    link_lengths: npt.ArrayLike,
    max_tries: int = 1000,
) -> npt.NDArray[np.float64]:
    """A reachable target uniform over the disc of ``radius`` about ``center`` (rejection).

    ``center`` is a reachable point (the end point of a start configuration), so the disc always
    overlaps the reachable annulus; rejection keeps the draw uniform over the overlap.

    Raises:
        ValueError: If ``radius`` is not finite and > 0.
    """
    if not (math.isfinite(radius) and radius > 0.0):
        raise ValueError(f"curriculum radius must be finite and > 0, got {radius!r}")
    c = np.asarray(center, dtype=np.float64)
    r_min, r_max = reach_limits(link_lengths)
    for _ in range(max_tries):
        rho = radius * math.sqrt(rng.uniform())
        phi = rng.uniform(-math.pi, math.pi)
        t = c + rho * np.array([math.cos(phi), math.sin(phi)])
        if r_min <= math.hypot(t[0], t[1]) <= r_max:
            return t
    # The overlap always contains the center itself, so this is only reached for a disc far
    # smaller than rounding can resolve; the center is then the nearest reachable draw.
    return c.copy()


class TargetCurriculum(gymnasium.Wrapper):
    """Training aid: draw each episode's target within a radius of the start end point.

    The radius is a fraction of the total length ``L`` that a callback raises during training
    (:meth:`set_radius_fraction`). At ``2 L`` the disc about any reachable end point covers
    the whole reachable annulus, so the draw equals the env's own uniform target distribution:
    from there on the wrapper leaves the target to the env. Explicit ``options`` pass through.

    Randomness comes only from the wrapped env's ``np_random``, so a seeded reset stays
    reproducible.
    """

    def __init__(self, env: gymnasium.Env, radius_fraction: float = 0.1) -> None:
        super().__init__(env)
        self.radius_fraction = 0.0
        self.set_radius_fraction(radius_fraction)

    def set_radius_fraction(self, fraction: float) -> None:
        """Set the curriculum radius to ``fraction * L`` (clipped to ``2 L``).

        Raises:
            ValueError: If ``fraction`` is not finite and > 0.
        """
        if not (isinstance(fraction, (int, float)) and math.isfinite(fraction) and fraction > 0):
            raise ValueError(f"radius fraction must be finite and > 0, got {fraction!r}")
        self.radius_fraction = min(float(fraction), 2.0)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the env, then redraw the target near the start end point (see class doc)."""
        obs, info = self.env.reset(seed=seed, options=options)
        if (options and "target" in options) or self.radius_fraction >= 2.0:
            return obs, info
        base = self.env.unwrapped
        lengths = base.link_lengths
        t = sample_target_near(
            base.np_random, base.end_point, self.radius_fraction * base.total_length, lengths
        )
        # The second reset gets both keys, so it draws nothing from the env's RNG.
        return self.env.reset(options={"target": t, "q": base.q})


def _progress_callbacks(args: Args) -> list[Any]:
    from stable_baselines3.common.callbacks import BaseCallback

    class CurriculumCallback(BaseCallback):
        """Raise the curriculum radius linearly with the timesteps done."""

        def _update(self) -> None:
            horizon = max(1.0, args.curriculum_fraction * args.total_timesteps)
            progress = min(1.0, self.num_timesteps / horizon)
            fraction = args.curriculum_start + (2.0 - args.curriculum_start) * progress
            self.training_env.env_method("set_radius_fraction", fraction)
            self.logger.record("curriculum/radius_fraction", fraction)

        def _on_training_start(self) -> None:
            self._update()

        def _on_rollout_start(self) -> None:
            self._update()

        def _on_step(self) -> bool:
            return True

    class TqdmCallback(BaseCallback):
        """A tqdm bar over the timesteps (SB3's own bar needs ``rich``, not a dependency)."""

        def _on_training_start(self) -> None:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=args.total_timesteps, unit="step", dynamic_ncols=True)

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    callbacks: list[Any] = []
    if args.curriculum == "distance":
        callbacks.append(CurriculumCallback())
    if args.progress_bar:
        callbacks.append(TqdmCallback())
    return callbacks


def make_train_env(args: Args) -> Any:
    """The training ``VecEnv``: short horizon, optional curriculum, optional ``VecNormalize``.

    ``vec_backend="native"`` steps all sub-envs in one batched computation through the SB3
    adapter ``train.sb3_vec``; ``"dummy"`` is SB3's ``DummyVecEnv`` of ``Monitor``-wrapped
    single envs (the reference the adapter is checked against).
    """
    from stable_baselines3.common.vec_env import VecNormalize

    kwargs = args.env_kwargs(args.train_max_cycles, args.target, args.start)
    if args.vec_backend == "native":
        venv = _make_native_vec_env(args, kwargs)
    else:
        from stable_baselines3.common.env_util import make_vec_env

        curriculum = args.curriculum == "distance"
        venv = make_vec_env(
            f"chain_env:{args.env_id}",
            n_envs=args.num_envs,
            seed=args.seed,
            env_kwargs=kwargs,
            wrapper_class=TargetCurriculum if curriculum else None,
            wrapper_kwargs={"radius_fraction": args.curriculum_start} if curriculum else None,
        )
    if args.normalize or args.normalize_reward:
        venv = VecNormalize(
            venv,
            norm_obs=args.normalize,
            norm_reward=args.normalize_reward,
            gamma=args.gamma,
        )
    return venv


def _make_native_vec_env(args: Args, kwargs: dict[str, Any]) -> Any:
    from train import sb3_vec

    return sb3_vec.make_sb3_vec_env(
        args.env_id,
        num_envs=args.num_envs,
        seed=args.seed,
        curriculum=args.curriculum_start if args.curriculum == "distance" else None,
        **kwargs,
    )


# --- policy input ----------------------------------------------------------------------------


class KinematicFeatures(BaseFeaturesExtractor):
    """Policy input ``features="kinematic"``: the observation plus per-joint chain geometry.

    A plain MLP learns joints mode slowly because the direction in which each joint moves the
    end point depends on the joint positions ``p_i``, a product of the observed ``cos q`` and
    ``sin q`` over the joints below. This extractor recomputes them (forward kinematics of the
    observed angles, link lengths known to the agent as to CCD) inside the policy and appends,
    for every joint ``i``, with ``u = (p_n - p_i) / L``, ``w = (t - p_i) / L`` and the observed
    offsets ``d = (t - p_n) / L`` and fine offset ``f``:

    * ``u`` (2 values): the lever of joint ``i``;
    * ``cos, sin`` of the angle from ``u`` to ``w`` (the CCD direction of joint ``i``; ``(1, 0)``
      where ``u`` or ``w`` is zero);
    * ``cross(u, d)`` and ``cross(u, f)``: the Jacobian-transpose direction ``dq_i`` that
      reduces the error, coarse and fine.

    It lives inside the SB3 policy, so ``model.zip`` alone acts on raw env observations (any
    evaluator that calls ``model.predict(obs)`` gets it). It needs the raw observation, hence no
    ``VecNormalize`` of the observations.
    """

    def __init__(
        self,
        observation_space: gymnasium.spaces.Box,
        n_links: int,
        link_lengths: Sequence[float] | None = None,
    ) -> None:
        import torch

        obs_dim = int(observation_space.shape[0])
        n = int(n_links)
        if obs_dim not in (task.observation_size(n, False), task.observation_size(n, True)):
            raise ValueError(
                f"observation of size {obs_dim} does not match n_links={n} in either mode"
            )
        super().__init__(observation_space, features_dim=obs_dim + 6 * n)
        lengths = np.ones(n) if link_lengths is None else np.asarray(link_lengths, float)
        self.n_links = n
        self.register_buffer(
            "scaled_lengths", torch.as_tensor(lengths / lengths.sum(), dtype=torch.float32)
        )

    def forward(self, observations: Any) -> Any:
        """Features of a batch of raw observations, shape ``(batch, obs_dim + 6 n)``."""
        import torch

        n = self.n_links
        obs = observations
        theta = torch.cumsum(torch.atan2(obs[:, n : 2 * n], obs[:, :n]), dim=1)
        links = self.scaled_lengths[:, None] * torch.stack(
            (torch.cos(theta), torch.sin(theta)), dim=-1
        )
        tips = torch.cumsum(links, dim=1)  # p_1 .. p_n over L
        joints = tips - links  # p_0 .. p_{n-1} over L
        u = tips[:, -1:, :] - joints
        w = obs[:, None, 2 * n + 2 : 2 * n + 4] - joints
        coarse = obs[:, None, 2 * n + 4 : 2 * n + 6]
        fine = obs[:, None, 2 * n + 6 : 2 * n + 8]

        def cross(a: Any, b: Any) -> Any:
            return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]

        c = cross(u, w)
        d = (u * w).sum(dim=-1)
        norm = torch.sqrt(c * c + d * d)
        zero = norm <= 1e-12
        safe = torch.where(zero, torch.ones_like(norm), norm)
        ccd_cos = torch.where(zero, torch.ones_like(norm), d / safe)
        ccd_sin = torch.where(zero, torch.zeros_like(norm), c / safe)
        return torch.cat(
            (obs, u.flatten(1), ccd_cos, ccd_sin, cross(u, coarse), cross(u, fine)), dim=1
        )


# --- training -------------------------------------------------------------------------------


def _versions() -> dict[str, str]:
    import stable_baselines3
    import torch

    return {
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "gymnasium": gymnasium.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
    }


def _write_config(run_dir: Path, args: Args, extra: dict[str, Any]) -> None:
    config = {
        "args": args.to_json(),
        "run_dir": str(run_dir),
        "algo": ALGO,
        "train_max_cycles": args.train_max_cycles,
        "eval_max_cycles": args.benchmark_max_cycles,
        "versions": _versions(),
        **extra,
    }
    (run_dir / CONFIG_FILE).write_text(json.dumps(config, indent=2) + "\n")


@dataclass(frozen=True)
class TrainedRun:
    """What :func:`train` returns.

    Attributes:
        run_dir: The run directory (``model.zip``, ``config.json``, ...).
        model: The trained SB3 ``PPO`` model, still in memory.
        policy: ``model`` with its frozen observation statistics, as :func:`load_policy` gives.
    """

    run_dir: Path
    model: Any
    policy: PPOPolicy


def train(args: Args) -> TrainedRun:
    """Train PPO as configured and save the run.

    Writes ``model.zip``, ``vecnormalize.pkl`` (when ``normalize`` or ``normalize_reward``)
    and ``config.json`` (the arguments, derived caps, library versions, training time).

    Raises:
        ValueError: If the run directory holds a model and ``overwrite`` is off.
    """
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    run_dir = run_dir_for(args)
    if (run_dir / MODEL_FILE).exists() and not args.overwrite:
        raise ValueError(f"run directory {run_dir} already holds a model; pass --overwrite")
    run_dir.mkdir(parents=True, exist_ok=True)
    for stale in (MODEL_FILE, VECNORM_FILE, EVAL_CSV, EVAL_MD, EPISODES_CSV):
        (run_dir / stale).unlink(missing_ok=True)
    seed_everything(args.seed, args.torch_threads)
    _write_config(run_dir, args, {"status": "training"})

    venv = make_train_env(args)
    activation = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[args.activation]
    arch = list(args.net_arch)
    lr: float | Callable[[float], float] = args.learning_rate
    if args.lr_schedule == "linear":
        lr = _linear_schedule(args.learning_rate)
    model = PPO(
        "MlpPolicy",
        venv,
        learning_rate=lr,
        n_steps=args.n_steps,
        batch_size=args.batch_size,
        n_epochs=args.n_epochs,
        gamma=args.gamma,
        gae_lambda=args.gae_lambda,
        clip_range=args.clip_range,
        ent_coef=args.ent_coef,
        vf_coef=args.vf_coef,
        max_grad_norm=args.max_grad_norm,
        target_kl=args.target_kl,
        policy_kwargs=_policy_kwargs(args, arch, activation),
        tensorboard_log=str(run_dir) if args.tensorboard else None,
        seed=args.seed,
        device="cpu",
        verbose=args.verbose,
    )
    start = time.perf_counter()
    model.learn(
        total_timesteps=args.total_timesteps,
        callback=_progress_callbacks(args),
        tb_log_name="tensorboard",
    )
    wall = time.perf_counter() - start
    model.save(run_dir / MODEL_FILE)
    if args.normalize or args.normalize_reward:
        venv.save(str(run_dir / VECNORM_FILE))
    vecnormalize = venv if isinstance(venv, VecNormalize) else None
    venv.close()
    _write_config(
        run_dir,
        args,
        {
            "status": "trained",
            "timesteps": int(model.num_timesteps),
            "train_wall_s": round(wall, 3),
            "train_fps": round(model.num_timesteps / wall, 1) if wall > 0 else None,
        },
    )
    return TrainedRun(run_dir, model, PPOPolicy(model, vecnormalize))


def _policy_kwargs(args: Args, arch: list[int], activation: Any) -> dict[str, Any]:
    kwargs: dict[str, Any] = {
        "net_arch": {"pi": arch, "vf": arch},
        "activation_fn": activation,
        "log_std_init": args.log_std_init,
    }
    if args.features == "kinematic":
        kwargs["features_extractor_class"] = KinematicFeatures
        kwargs["features_extractor_kwargs"] = {"n_links": args.n_links}
    return kwargs


def _linear_schedule(initial: float) -> Callable[[float], float]:
    def schedule(progress_remaining: float) -> float:
        return initial * progress_remaining

    return schedule


# --- loading and acting -----------------------------------------------------------------------


class PPOPolicy:
    """A trained PPO model with its observation statistics, acting on raw env observations.

    ``predict`` follows SB3's signature (``(actions, state)``), so the evaluation treats it like
    any other policy. Observations are normalised with the statistics frozen at the end of
    training, exactly as ``VecNormalize`` did during training.
    """

    def __init__(self, model: Any, vecnormalize: Any | None = None) -> None:
        self.model = model
        self.vecnormalize = vecnormalize
        if vecnormalize is not None:
            vecnormalize.training = False
            vecnormalize.norm_reward = False

    @property
    def observation_space(self) -> gymnasium.spaces.Space:
        """The observation space the model was trained on."""
        return self.model.observation_space

    @property
    def action_space(self) -> gymnasium.spaces.Space:
        """The action space the model was trained on."""
        return self.model.action_space

    def normalize(self, observation: npt.ArrayLike) -> npt.NDArray[np.float32]:
        """Observations as the network saw them in training."""
        obs = np.asarray(observation, dtype=np.float32)
        if self.vecnormalize is None or not self.vecnormalize.norm_obs:
            return obs
        return self.vecnormalize.normalize_obs(obs)

    def predict(
        self,
        observation: npt.ArrayLike,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[npt.NDArray[np.float32], Any]:
        """Actions for one raw observation or a batch; deterministic by default.

        The same computation as SB3's ``model.predict`` (the policy's ``_predict``, then a clip
        to the action bounds) without its per-call conversions, which dominate the cost of an
        evaluation that calls it once per cycle. ``state`` and ``episode_start`` are accepted
        for SB3's signature and ignored (the policy has no memory).
        """
        import torch

        obs = self.normalize(observation)
        shape = self.observation_space.shape
        single = obs.shape == shape
        if not single and obs.shape[1:] != shape:
            raise ValueError(
                f"observation must have shape {shape} or (batch, *{shape}), got {obs.shape}"
            )
        with torch.no_grad():
            batch = torch.as_tensor(obs.reshape(-1, *shape))
            actions = self.model.policy._predict(batch, deterministic=deterministic).numpy()
        space = self.action_space
        actions = np.clip(actions.reshape(-1, *space.shape), space.low, space.high)
        return (actions[0] if single else actions), None


def load_policy(path: str | Path) -> PPOPolicy:
    """Load a trained PPO policy from a path the caller gives (``model.zip`` or its run dir).

    ``vecnormalize.pkl`` is read from the same directory when it exists.

    Warning:
        SB3 model zips and ``vecnormalize.pkl`` are unpickled (``cloudpickle`` / ``pickle``):
        loading a file runs code chosen by whoever wrote it. Load only files you trust. The
        network weights themselves are read by SB3 with ``torch.load(weights_only=True)``.

    Raises:
        ValueError: If no model file is found at ``path``.
    """
    from stable_baselines3 import PPO

    p = Path(path)
    model_path = p / MODEL_FILE if p.is_dir() else p
    if not model_path.is_file():
        raise ValueError(f"no PPO model at {str(path)!r} (expected a model.zip or its run dir)")
    # custom_objects replaces the pickled schedules: acting needs neither, and it keeps the
    # unpickling to the policy class SB3 itself stores.
    model = PPO.load(
        model_path,
        device="cpu",
        custom_objects={"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": 0.2},
    )
    vecnormalize = None
    stats = model_path.parent / VECNORM_FILE
    if stats.is_file():
        import pickle

        from stable_baselines3.common.vec_env import VecNormalize

        with stats.open("rb") as fh:
            vecnormalize = pickle.load(fh)  # trusted files only, see the warning above
        if not isinstance(vecnormalize, VecNormalize):
            raise ValueError(f"{stats} does not hold VecNormalize statistics")
    return PPOPolicy(model, vecnormalize)


# --- evaluation -------------------------------------------------------------------------------

EVAL_COLUMNS: tuple[str, ...] = (
    "policy",
    "action_mode",
    "schedule",
    "episodes",
    "successes",
    "success_rate",
    "cycles_median",
    "cycles_p90",
    "joint_updates_median",
    "final_error_median",
    "max_cycles",
)


def summarize(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """One table row (:data:`EVAL_COLUMNS`) from the episode rows of one policy.

    Follows ``nlink-eval policies``: cycle percentiles over the successful episodes only,
    joint updates and final error as medians over all episodes.

    Raises:
        ValueError: If ``rows`` is empty or mixes policies.
    """
    if not rows:
        raise ValueError("summarize needs at least one episode row")
    names = {r["policy"] for r in rows}
    if len(names) != 1:
        raise ValueError(f"summarize takes the rows of one policy, got {sorted(names)}")
    ok = [r for r in rows if r["success"]]
    cycles = np.array([r["cycles"] for r in ok], dtype=np.float64)
    first = rows[0]
    return {
        "policy": first["policy"],
        "action_mode": first["action_mode"],
        "schedule": first["schedule"],
        "episodes": len(rows),
        "successes": len(ok),
        "success_rate": len(ok) / len(rows),
        "cycles_median": float(np.median(cycles)) if ok else math.nan,
        "cycles_p90": float(np.percentile(cycles, 90)) if ok else math.nan,
        "joint_updates_median": float(np.median([r["joint_updates"] for r in rows])),
        "final_error_median": float(np.median([r["final_error"] for r in rows])),
        "max_cycles": int(first["max_cycles"]),
    }


def evaluate_batched(
    policy: Any,
    env_kwargs: dict[str, Any],
    episodes: int,
    seed: int,
    max_cycles: int | None,
    *,
    name: str = "PPO",
) -> list[dict[str, Any]]:
    """:func:`baselines.evaluate.evaluate_policy` with the episodes run in lockstep.

    Same episodes (``reset(seed=seed + e)`` of ``NLinkChain-v0`` with ``env_kwargs``), same stop
    rule and the same row keys, but one ``policy.predict`` on the batch of unfinished episodes
    per step instead of one per episode and step: a network's per-call cost dominates an
    evaluation whose failed episodes run to the ``10000 n`` cap. A batched forward pass may
    round differently from a one-row pass (``~1e-7`` in the action), so individual
    trajectories can differ from the sequential loop in the last digits; a row-wise policy gives
    identical rows. ``time_s`` is the episode's share of the lockstep wall time.

    Raises:
        ValueError: On ``episodes < 1`` or ``max_cycles`` in ``env_kwargs``.
    """
    _check_int("episodes", episodes, minimum=1)
    _check_int("seed", seed, minimum=0)
    if "max_cycles" in env_kwargs:
        raise ValueError("pass the cap as max_cycles, not in env_kwargs")
    kwargs = dict(env_kwargs)
    if max_cycles is not None:
        kwargs["max_cycles"] = max_cycles
    envs = [gymnasium.make("NLinkChain-v0", **kwargs) for _ in range(episodes)]
    try:
        first = [env.reset(seed=seed + e) for e, env in enumerate(envs)]
        obs = np.stack([o for o, _ in first])
        bases = [env.unwrapped for env in envs]
        targets = [b.target for b in bases]
        returns = np.zeros(episodes)
        elapsed = np.zeros(episodes)
        infos: list[dict[str, Any]] = [info for _, info in first]
        active = list(range(episodes))
        while active:
            tic = time.perf_counter()
            actions, _ = policy.predict(obs[active], deterministic=True)
            still = []
            for k, e in enumerate(active):
                o, reward, terminated, truncated, infos[e] = envs[e].step(actions[k])
                obs[e] = o
                returns[e] += float(reward)
                if not (terminated or truncated):
                    still.append(e)
            elapsed[active] += (time.perf_counter() - tic) / len(active)
            active = still
        return [
            {
                "policy": name,
                "episode": e,
                "seed": seed + e,
                "success": bool(infos[e]["is_success"]),
                "cycles": int(infos[e]["cycles"]),
                "joint_updates": int(infos[e]["joint_updates"]),
                "final_error": float(infos[e]["error"]),
                "episode_return": float(returns[e]),
                "time_s": float(elapsed[e]),
                "target_x": float(targets[e][0]),
                "target_y": float(targets[e][1]),
                "n_links": int(bases[e].n_links),
                "max_step_deg": math.degrees(bases[e].max_step),
                "action_mode": str(bases[e].action_mode),
                "schedule": str(bases[e].schedule),
                "max_cycles": int(bases[e].max_cycles),
            }
            for e in range(episodes)
        ]
    finally:
        for env in envs:
            env.close()


def evaluate_policies(
    policy: PPOPolicy,
    args: Args,
    episodes: int,
    seed: int,
    max_cycles: int,
    start: StartName = "straight",
) -> list[dict[str, Any]]:
    """PPO, CCD and iCCD on the same seeded episodes, those of ``nlink-eval policies``.

    Episode ``e`` is ``reset(seed=seed + e)`` of ``NLinkChain-v0`` with random targets and the
    given start. PPO acts in its training mode through :func:`evaluate_batched`; CCD and iCCD
    run in cyclic mode with their own schedule (``CCDPolicy``, ``ICCDPolicy``) through
    :func:`baselines.evaluate.evaluate_policy`.

    Returns:
        The episode rows of every policy (``baselines.evaluate.POLICY_COLUMNS``).
    """
    from baselines.policies import CCDPolicy, ICCDPolicy
    from baselines.policy_eval import evaluate_policy

    common = {"n_links": args.n_links, "max_step_deg": args.max_step_deg, "start": start}
    ppo_kwargs = dict(
        common, action_mode=args.action_mode, schedule=args.schedule, reward_type=args.reward_type
    )
    rows = evaluate_batched(policy, ppo_kwargs, episodes, seed, max_cycles, name="PPO")
    for name, factory, schedule in (("CCD", CCDPolicy, "ccd"), ("iCCD", ICCDPolicy, "iccd")):
        kwargs = dict(common, action_mode="cyclic", schedule=schedule)
        rows += evaluate_policy(factory, kwargs, episodes, seed, max_cycles, name=name)
    return rows


def evaluate_run(
    run_dir: str | Path,
    episodes: int | None = None,
    seed: int | None = None,
    start: StartName | None = None,
    max_cycles: int | None = None,
) -> list[dict[str, Any]]:
    """Evaluate a saved run against CCD and iCCD on the same seeded episodes.

    The run's ``config.json`` supplies the defaults of every argument (``eval_episodes``,
    ``eval_seed``, ``eval_start`` and the benchmark cap ``10000 n`` or ``eval_max_cycles``).
    Writes ``episodes.csv`` (one row per policy and episode), ``eval.csv`` (one row per
    policy, :data:`EVAL_COLUMNS`) and ``eval.md`` into ``run_dir``.

    Warning:
        The model is unpickled (see :func:`load_policy`): evaluate only runs you trust.

    Returns:
        The summary rows: PPO, CCD, iCCD.

    Raises:
        ValueError: If ``run_dir`` holds no run.
    """
    directory = Path(run_dir)
    config_path = directory / CONFIG_FILE
    if not config_path.is_file():
        raise ValueError(f"no {CONFIG_FILE} in {str(directory)!r}: not a run directory")
    saved = dict(json.loads(config_path.read_text())["args"])
    saved["net_arch"] = tuple(saved["net_arch"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the saved config was checked when it was written
        args = Args(**saved)
    n_episodes = args.eval_episodes if episodes is None else episodes
    eval_seed = args.eval_seed if seed is None else seed
    eval_start = args.eval_start if start is None else start
    cap = args.benchmark_max_cycles if max_cycles is None else max_cycles
    policy = load_policy(directory / MODEL_FILE)
    rows = evaluate_policies(policy, args, n_episodes, eval_seed, cap, eval_start)
    names = list(dict.fromkeys(r["policy"] for r in rows))
    table = [summarize([r for r in rows if r["policy"] == name]) for name in names]
    _write_tables(directory, rows, table, args, eval_seed, eval_start)
    return table


def _write_tables(
    directory: Path,
    rows: Sequence[dict[str, Any]],
    table: Sequence[dict[str, Any]],
    args: Args,
    seed: int,
    start: str,
) -> None:
    import csv

    from baselines.policy_eval import POLICY_COLUMNS

    with (directory / EPISODES_CSV).open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(POLICY_COLUMNS), extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    with (directory / EVAL_CSV).open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(EVAL_COLUMNS))
        writer.writeheader()
        writer.writerows(table)
    episodes = table[0]["episodes"]
    cap = table[0]["max_cycles"]
    header = (
        f"# PPO vs CCD and iCCD on NLinkChain-v0\n\n"
        f"n = {args.n_links}, max step {args.max_step_deg:g} deg, {episodes} episodes "
        f"(reset seeds {seed}..{seed + episodes - 1}, random reachable targets, start "
        f"{start}), success = error < 0.01 within {cap} cycles. PPO trained in "
        f"'{args.action_mode}' mode for {args.total_timesteps} timesteps (seed {args.seed}, "
        f"features '{args.features}'). Cycle percentiles are over the successful episodes.\n\n"
    )
    lines = [
        "| policy | mode | success | median cycles | p90 cycles | median joint updates "
        "| median final error |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for row in table:
        lines.append(
            f"| {row['policy']} | {row['action_mode']} | {row['successes']} / "
            f"{row['episodes']} ({100 * row['success_rate']:.0f} %) "
            f"| {row['cycles_median']:.0f} | {row['cycles_p90']:.0f} "
            f"| {row['joint_updates_median']:.0f} | {row['final_error_median']:.3g} |"
        )
    (directory / EVAL_MD).write_text(header + "\n".join(lines) + "\n")


def main(argv: Sequence[str] | None = None, prog: str = "nlink-train ppo") -> int:
    """Command-line entry: train, save, evaluate; prints the evaluation table.

    Returns:
        The exit status (0). Bad arguments exit with status 2 through ``argparse``.
    """
    args = parse_args(argv, prog)
    try:
        run_dir = train(args).run_dir
    except ValueError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    print(f"saved {run_dir / MODEL_FILE}")
    if args.eval_episodes > 0:
        evaluate_run(run_dir)
        print((run_dir / EVAL_MD).read_text(), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(prog="python -m train.ppo"))
