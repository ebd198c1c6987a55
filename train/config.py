"""Configuration of one ``nlink-train ppo`` run: :class:`Args` and its command line.

:class:`Args` is a dataclass whose fields are the flags (``--n-links`` for ``n_links``), each
documented by the string literal under it; constructing one validates every field (a bad value
raises ``ValueError`` naming it) and its properties give the derived settings (training and
evaluation cycle caps, the env's constructor arguments). :func:`parse_args` builds the command
line from it with ``tyro`` (the field docstrings are the ``--help`` text; without the sources,
as in a zip import, the flags still work, only the help text is missing).

Flag spellings: booleans ``--normalize`` / ``--no-normalize``; choices by value
(``--action-mode cyclic``); ``--net-arch 64 64``; optional numbers take a number or ``none``
(any case, ``--target-kl none``).

The run's ``config.json`` holds :meth:`Args.to_json`; :func:`read_run_args` reads it back.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import typing
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import numpy as np
import tyro
from tyro.constructors import PrimitiveConstructorSpec

from chain_env.constants import MAX_CYCLES_PER_LINK

__all__ = [
    "CONFIG_FILE",
    "DEFAULT_TRAIN_CYCLES_PER_LINK",
    "DESCRIPTION",
    "ENV_IDS",
    "Args",
    "parse_args",
    "read_run_args",
]

# The only environments this script trains on: an id from this tuple, never a free-form entry
# point (an entry point string would import and run arbitrary code).
ENV_IDS: tuple[str, ...] = ("NLinkChain-v0",)
CONFIG_FILE = "config.json"
"""The run directory's record of the arguments (:meth:`Args.to_json`) and of the run."""
# Training horizons per link (docs/ppo.md): 20 n left too little time for the final approach.
DEFAULT_TRAIN_CYCLES_PER_LINK = {"joints": 50, "cyclic": 100}
DESCRIPTION = "Train SB3 PPO on NLinkChain-v0 and evaluate it against CCD and iCCD."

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

_T = TypeVar("_T", int, float)


def _number_or_none(kind: Callable[[str], _T], metavar: str) -> PrimitiveConstructorSpec:
    """How the command line reads an optional number: the number, or ``none`` in any case.

    tyro's own spelling of ``None`` is the exact word ``None``; the earlier argparse command
    line took ``none`` (any case), which this keeps.
    """

    def from_text(args: list[str]) -> _T | None:
        text = args[0].strip()
        return None if text.lower() == "none" else kind(text)

    def is_instance(value: Any) -> bool:
        return value is None or (isinstance(value, (int, float)) and not isinstance(value, bool))

    return PrimitiveConstructorSpec(
        nargs=1,
        metavar=metavar,
        instance_from_str=from_text,
        is_instance=is_instance,
        str_from_instance=lambda value: ["none" if value is None else str(value)],
    )


IntOrNone = Annotated[int | None, _number_or_none(int, "INT|none")]
FloatOrNone = Annotated[float | None, _number_or_none(float, "FLOAT|none")]


@dataclass
class Args:
    """Configuration of one PPO run; the command line is these fields (see :func:`parse_args`).

    Every field is documented by the string literal under it: ``tyro`` reads these as the help
    text of the flags. Construction validates every field (:meth:`validate`).
    """

    env_id: EnvId = "NLinkChain-v0"
    """Registered environment id (a fixed choice, never an entry point)."""
    n_links: int = 5
    """Number of links (and joints) of the chain."""
    max_step_deg: float = 10.0
    """Largest joint move per cycle [deg]; an action of +-1 moves a joint by this much."""
    action_mode: ActionMode = "joints"
    """'joints': every step moves all joints; 'cyclic': a step moves the schedule's joint."""
    schedule: ScheduleName = "ccd"
    """Joint order of the cyclic action mode (docs/semantics.md, 'Joint schedules')."""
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
    train_cycles_per_link: IntOrNone = None
    """Training horizon in cycles per link, max_cycles = this * n (none: 50 joints, 100 cyclic)."""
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
    target_kl: FloatOrNone = None
    """Stop an update's epochs early beyond this approximate KL (none: never)."""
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
    eval_max_cycles: IntOrNone = None
    """Cycle cap of an evaluation episode (none: the benchmark cap 10000 * n_links)."""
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
        """Evaluation cap: ``eval_max_cycles`` or the benchmark's ``10000 n``.

        The benchmark's cap per link (``docs/semantics.md``, "A cycle") is
        :data:`chain_env.constants.MAX_CYCLES_PER_LINK`.
        """
        if self.eval_max_cycles is not None:
            return self.eval_max_cycles
        return MAX_CYCLES_PER_LINK * self.n_links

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

    @classmethod
    def from_json(cls, saved: Mapping[str, Any]) -> Args:
        """The arguments :meth:`to_json` wrote (checked again, without the warnings).

        Raises:
            ValueError: On a missing, unknown or bad field.
        """
        fields = dict(saved)
        if "net_arch" in fields:
            fields["net_arch"] = tuple(fields["net_arch"])
        unknown = sorted(set(fields) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ValueError(f"unknown Args fields {unknown}")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # they warned when the run was configured
            return cls(**fields)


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


def parse_args(argv: Sequence[str] | None = None, prog: str = "nlink-train ppo") -> Args:
    """Parse ``argv`` (default ``sys.argv[1:]``) into :class:`Args` with ``tyro``.

    ``--help`` lists every field with its docstring and default. A bad value, whether tyro
    cannot parse it or :class:`Args` rejects it, prints a message naming it to stderr and
    exits with status 2.
    """
    try:
        return tyro.cli(Args, args=argv, prog=prog, description=DESCRIPTION)
    except ValueError as exc:
        # Recent tyro reports a constructor's ValueError itself (exit 2); older 1.0.x let it
        # through: the same message and status here.
        print(f"{prog}: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from exc


def read_run_args(run_dir: str | Path) -> Args:
    """The :class:`Args` of a saved run, from its ``config.json``.

    Raises:
        ValueError: If ``run_dir`` holds no ``config.json`` or it does not hold valid args.
    """
    path = Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        raise ValueError(f"no {CONFIG_FILE} in {str(run_dir)!r}: not a run directory")
    return Args.from_json(json.loads(path.read_text())["args"])
