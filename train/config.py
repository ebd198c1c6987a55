"""Configuration of one ``nlink-train ppo`` run: :class:`Args` and its command line.

:class:`Args` is a dataclass whose fields are the flags (``--n-links`` for ``n_links``), each
documented by the string literal under it; constructing one validates every field (a bad value
raises ``ValueError`` naming it, within the bounds of :mod:`train.bounds`) and its properties
give the derived settings (training and evaluation cycle caps, the env's constructor
arguments). :func:`build_parser` builds the argparse command line from it
(:mod:`train.dataclass_flags`: the field docstrings are the ``--help`` text; without the
sources, as in a zip import, the flags still work, only the help text is missing).

Flag spellings: booleans ``--normalize`` / ``--no-normalize``; choices by value
(``--action-mode cyclic``); ``--net-arch 64 64``; optional numbers take a number or ``none``
(any case, ``--target-kl none``); ``--out`` (or ``--out-dir``) for ``out_dir`` and
``--episodes`` (or ``--eval-episodes``) for ``eval_episodes``, the spellings ``nlink-eval``
and ``nlink-train sweep`` use; ``--no-progress`` hides the progress (no setting of the run).

The run's ``config.json`` holds :meth:`Args.to_json`; :func:`read_run_args` reads it back.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import typing
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from baselines.evaluation.episode_split import SplitName, split_count
from chain_env.arrays import short_repr
from chain_env.constants import MAX_CYCLES_PER_LINK, TRAINING_CYCLES_PER_LINK
from chain_env.task import observation_size
from train.bounds import (
    FLOAT_BOUNDS,
    INT_BOUNDS,
    MAX_COEFFICIENT,
    MAX_EPISODE_CYCLES,
    MAX_EVAL_EPISODES,
    MAX_EVAL_N_LINKS,
    MAX_EVAL_SIZES,
    MAX_HIDDEN_LAYERS,
    MAX_HIDDEN_SIZE,
    MAX_N_EPOCHS,
    MAX_N_LINKS,
    MAX_N_STEPS,
    MAX_NUM_ENVS,
    MAX_ROLLOUT_VALUES,
    MAX_SEED,
    MAX_TORCH_THREADS,
    MAX_TOTAL_TIMESTEPS,
    MIN_STEP_DEG,
    ArgsError,
    check_float,
    check_int,
    plain_number,
)
from train.dataclass_flags import (
    FlagParser,
    add_field_flags,
    field_values,
    flag_names,
)
from train.dataclass_flags import flag_of as field_flag
from train.mix_args import check_mix, plain_tuple

__all__ = [
    "CONFIG_FILE",
    "DEFAULT_TRAIN_CYCLES_PER_LINK",
    "DESCRIPTION",
    "ENV_IDS",
    "FLAG_ALIASES",
    "FLOAT_BOUNDS",
    "INT_BOUNDS",
    "MAX_COEFFICIENT",
    "MAX_EPISODE_CYCLES",
    "MAX_EVAL_EPISODES",
    "MAX_HIDDEN_LAYERS",
    "MAX_HIDDEN_SIZE",
    "MAX_NUM_ENVS",
    "MAX_N_EPOCHS",
    "MAX_N_LINKS",
    "MAX_N_STEPS",
    "MAX_ROLLOUT_VALUES",
    "MAX_SEED",
    "MAX_TORCH_THREADS",
    "MAX_TOTAL_TIMESTEPS",
    "MIN_STEP_DEG",
    "NO_PROGRESS",
    "Args",
    "ArgsError",
    "add_args_flags",
    "args_from",
    "build_parser",
    "flag_of",
    "parse_args",
    "read_run_args",
    "split_progress",
]

# The only environments this script trains on: an id from this tuple, never a free-form entry
# point (an entry point string would import and run arbitrary code).
ENV_IDS: tuple[str, ...] = ("NLinkChain-v0",)
CONFIG_FILE = "config.json"
"""The run directory's record of the arguments (:meth:`Args.to_json`) and of the run."""
DEFAULT_TRAIN_CYCLES_PER_LINK = TRAINING_CYCLES_PER_LINK
"""Training horizons per link by action mode (the suite's, ``chain_env.constants``)."""
DESCRIPTION = (
    "Train SB3 PPO on NLinkChain-v0 and evaluate it against CCD and iCCD. Progress shows on "
    "stderr: a bar when stderr is a terminal, else a line per tenth of the training and one "
    "per evaluation; --no-progress hides it."
)
NO_PROGRESS = "--no-progress"
"""The flag that hides a command's progress (not an :class:`Args` field: how a command shows
its work is no setting of the run, so ``config.json`` does not record it)."""

# The fields whose None means "the default" (none on the command line).
_OPTIONAL = frozenset({"train_cycles_per_link", "eval_max_cycles", "target_kl", "eval_seed"})

FLAG_ALIASES: dict[str, tuple[str, ...]] = {
    "out_dir": ("--out", "--out-dir"),
    "eval_episodes": ("--episodes", "--eval-episodes"),
    "eval_split": ("--split", "--eval-split"),
}
"""Fields whose flags are not (only) their names: ``--out``, ``--episodes`` and ``--split`` as in
the other commands, the field's own spelling kept as an alias."""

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
FeatureName = Literal["raw", "kinematic", "shared"]


@dataclass
class Args:
    """Configuration of one PPO run; the command line is these fields (see :func:`parse_args`).

    Every field is documented by the string literal under it: :func:`build_parser` reads these
    as the help text of the flags. Construction validates every field (:meth:`validate`).
    """

    env_id: EnvId = "NLinkChain-v0"
    """Registered environment id (a fixed choice, never an entry point)."""
    n_links: int = 5
    """Number of links (and joints) of the chain, 1 to 1000."""
    max_step_deg: float = 10.0
    """Largest joint move per cycle [deg], 1e-6 to 180; an action of +-1 moves a joint by this."""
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
    """Initial curriculum radius as a fraction of the total length L, in (0, 2]."""
    curriculum_fraction: float = 0.5
    """Fraction of total_timesteps, in [0, 1], over which the curriculum radius grows to 2 L."""
    train_cycles_per_link: int | None = None
    """Training horizon, max_cycles = this * n <= 2**31 - 1 cycles (none: 50 joints, 100 cyclic)."""
    train_n_links: tuple[int, ...] = ()
    """Train on a mix of these n, up to 16 of 1 to 1000 (shared cyclic only; none: n_links)."""
    train_max_step_deg: tuple[float, ...] = ()
    """Train on a mix of these max steps [deg], up to 16 (shared cyclic; none: max_step_deg)."""
    total_timesteps: int = 1_000_000
    """Environment steps to train for (summed over the parallel environments), 1 to 10**12."""
    num_envs: int = 16
    """Parallel training environments, 1 to 65536 (2**16)."""
    vec_backend: VecBackend = "native"
    """Training vector env: the batched native env ('native') or SB3's DummyVecEnv ('dummy')."""
    seed: int = 0
    """Seed of the run (python, numpy, torch, the environments and PPO), 0 to 2**32 - 1."""
    learning_rate: float = 3e-4
    """Adam learning rate in (0, 1] (initial value when lr_schedule is 'linear')."""
    lr_schedule: LrSchedule = "constant"
    """Learning-rate schedule: 'constant' or 'linear' decay to 0 at the end of training."""
    n_steps: int = 256
    """Rollout length per env between updates, 1 to 2**20 (a rollout: at most 2**30 float32s)."""
    batch_size: int = 1024
    """Minibatch size of the PPO update, 2 to n_steps * num_envs."""
    n_epochs: int = 10
    """Passes over each rollout buffer per update, 1 to 1000."""
    gamma: float = 0.8
    """Discount factor in [0, 1] (short: the greedy error decrease is near-optimal; docs/ppo.md)."""
    gae_lambda: float = 0.95
    """GAE lambda in [0, 1]."""
    clip_range: float = 0.2
    """PPO clipping parameter in (0, 1000]."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient in [0, 1000]."""
    vf_coef: float = 0.5
    """Value-loss coefficient in [0, 1000]."""
    max_grad_norm: float = 0.5
    """Gradient-norm clip in (0, 1000]."""
    target_kl: float | None = None
    """Stop an update's epochs early beyond this approximate KL, in (0, 1000] (none: never)."""
    features: FeatureName = "kinematic"
    """Policy: MLP on the observation ('raw'), + joint geometry ('kinematic'), any n ('shared')."""
    net_arch: tuple[int, ...] = (128, 128)
    """Hidden layer sizes of the (separate) policy and value networks: 1 to 16, each 1 to 4096."""
    activation: Activation = "tanh"
    """Hidden activation of the networks."""
    log_std_init: float = -1.0
    """Initial log standard deviation of the Gaussian policy (in action units), -20 to 5."""
    normalize: bool = False
    """Normalise observations with VecNormalize (saved as vecnormalize.pkl; raw features only)."""
    normalize_reward: bool = False
    """Also scale rewards by VecNormalize's running return statistics (training only)."""
    torch_threads: int = 1
    """torch.set_num_threads for the run, 1 to 1024."""
    tensorboard: bool = False
    """Log to TensorBoard in the run directory."""
    progress_bar: bool = False
    """Draw the progress bar even when stderr is not a terminal (--no-progress still hides it)."""
    out_dir: str = "runs"
    """Parent directory of the run directory <env_id>__ppo__<seed> (checked writable first)."""
    overwrite: bool = False
    """Replace an existing run in the same run directory."""
    eval_split: SplitName = "test"
    """Episodes of the evaluation (eval.csv): the held-out 'test' split, or 'validation'."""
    eval_episodes: int | None = None
    """Episodes of the final evaluation, 0 to 100000 (0 skips it; none: the split's default)."""
    eval_seed: int | None = None
    """First seed of the evaluation episodes, 0 to 2**32 - 1 (none: the split's; K: K + e)."""
    eval_start: StartName = "straight"
    """Start configuration of the evaluation episodes."""
    eval_max_cycles: int | None = None
    """Evaluation episode cycle cap, 1 to 2**31 - 1 (none: the benchmark cap 10000 * n_links)."""
    eval_n_links: tuple[int, ...] = ()
    """Also evaluate zero-shot at these n, up to 16 of 1 to 1000 (features 'shared' only)."""
    verbose: int = 0
    """SB3 verbosity: 0 silent, 1 training statistics, 2 debug."""

    def __post_init__(self) -> None:
        if isinstance(self.net_arch, list):
            self.net_arch = tuple(self.net_arch)
        if isinstance(self.eval_n_links, list):
            self.eval_n_links = tuple(self.eval_n_links)
        # numpy scalars become Python numbers, so that to_json() is plain JSON.
        for f in dataclasses.fields(self):
            setattr(self, f.name, plain_number(getattr(self, f.name)))
        if isinstance(self.net_arch, tuple):
            self.net_arch = tuple(plain_number(h) for h in self.net_arch)
        if isinstance(self.eval_n_links, tuple):
            self.eval_n_links = tuple(plain_number(h) for h in self.eval_n_links)
        self.train_n_links = plain_tuple(self.train_n_links)
        self.train_max_step_deg = plain_tuple(self.train_max_step_deg)
        self.eval_episodes = split_count(self.eval_split, self.eval_episodes)
        self.validate()

    def validate(self) -> None:
        """Check every field against its type and bounds (the field docstrings state them).

        Raises:
            ArgsError: A ``ValueError`` naming the first bad field (``.field``) and its value;
                a cross-field error names every field involved.
        """
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            choices = _literal_choices(hints[f.name])
            if choices is not None and not (isinstance(value, str) and value in choices):
                raise ArgsError(f.name, f"{f.name} must be one of {choices}, got {value!r}")
        for name, (low, high) in INT_BOUNDS.items():
            value = getattr(self, name)
            if value is not None or name not in _OPTIONAL:
                check_int(name, value, low, high)
        self._validate_net_arch()
        self._validate_eval_n_links()
        for name, (low, high, low_open) in FLOAT_BOUNDS.items():
            value = getattr(self, name)
            if value is not None or name not in _OPTIONAL:
                check_float(name, value, low, high, low_open)
        self._validate_out_dir()
        for name in ("normalize", "normalize_reward", "tensorboard", "progress_bar", "overwrite"):
            if not isinstance(getattr(self, name), bool):
                raise ArgsError(name, f"{name} must be a bool, got {getattr(self, name)!r}")
        self._validate_combinations()

    def _validate_net_arch(self) -> None:
        arch = self.net_arch
        if (
            not isinstance(arch, tuple)
            or not 1 <= len(arch) <= MAX_HIDDEN_LAYERS
            or any(
                isinstance(h, bool)
                or not isinstance(h, (int, np.integer))
                or not 1 <= h <= MAX_HIDDEN_SIZE
                for h in arch
            )
        ):
            raise ArgsError(
                "net_arch",
                f"net_arch must be 1 to {MAX_HIDDEN_LAYERS} integers in [1, {MAX_HIDDEN_SIZE}], "
                f"got {short_repr(arch)}",
            )

    def _validate_eval_n_links(self) -> None:
        sizes = self.eval_n_links
        if (
            not isinstance(sizes, tuple)
            or len(sizes) > MAX_EVAL_SIZES
            or any(
                isinstance(n, bool)
                or not isinstance(n, (int, np.integer))
                or not 1 <= n <= MAX_EVAL_N_LINKS
                for n in sizes
            )
        ):
            raise ArgsError(
                "eval_n_links",
                f"eval_n_links must be up to {MAX_EVAL_SIZES} integers in "
                f"[1, {MAX_EVAL_N_LINKS}], got {short_repr(sizes)}",
            )

    @property
    def eval_sizes(self) -> tuple[int, ...]:
        """The chain lengths the evaluation runs at: ``n_links``, then ``eval_n_links``."""
        return tuple(dict.fromkeys((self.n_links, *self.eval_n_links)))

    def eval_cap(self, n_links: int) -> int:
        """Evaluation cap at ``n_links``: ``eval_max_cycles`` or the benchmark's ``10000 n``."""
        if self.eval_max_cycles is not None:
            return self.eval_max_cycles
        return MAX_CYCLES_PER_LINK * n_links

    def _validate_out_dir(self) -> None:
        out = self.out_dir
        ok = isinstance(out, str) and out and "\0" not in out
        if ok:
            try:
                os.fsencode(out)
            except UnicodeError:
                ok = False
        if not ok:
            raise ArgsError(
                "out_dir",
                f"out_dir must be a non-empty path without NUL characters, got {short_repr(out)}",
            )

    def _validate_combinations(self) -> None:
        check_mix(self)
        if self.features in ("kinematic", "shared") and self.normalize:
            raise ArgsError(
                "normalize",
                f"features {self.features!r} recompute the chain from the raw observation "
                "inside the policy, so they need normalize off (pass --no-normalize), got "
                "normalize=True",
            )
        if self.eval_n_links and self.features != "shared":
            raise ArgsError(
                "eval_n_links",
                "eval_n_links evaluates one set of weights at other chain lengths, which only "
                f"features 'shared' has: got features {self.features!r}",
            )

        if self.curriculum != "none" and self.target != "random":
            raise ArgsError(
                "curriculum",
                f"curriculum {self.curriculum!r} needs target 'random', got {self.target!r}",
            )
        if self.train_max_cycles > MAX_EPISODE_CYCLES:
            raise ArgsError(
                "train_cycles_per_link",
                f"train_cycles_per_link * n_links = {self.train_max_cycles} exceeds "
                f"{MAX_EPISODE_CYCLES} cycles",
            )
        rollout = self.n_steps * self.num_envs
        values = rollout * self.rollout_values_per_step
        if values > MAX_ROLLOUT_VALUES:
            raise ArgsError(
                "n_steps",
                f"the rollout buffer of n_steps * num_envs = {rollout} steps, "
                f"{self.rollout_values_per_step} float32 values each (n_links={self.n_links}, "
                f"action_mode={self.action_mode!r}), would hold {values} values, over "
                f"{MAX_ROLLOUT_VALUES} (4 GiB): lower n_steps or num_envs",
            )
        if self.batch_size > rollout:
            raise ArgsError(
                "batch_size",
                f"batch_size {self.batch_size} exceeds the rollout size n_steps * num_envs = "
                f"{rollout}",
            )
        if rollout % self.batch_size:
            warnings.warn(
                f"n_steps * num_envs = {rollout} is not a multiple of batch_size "
                f"{self.batch_size}: the last minibatch of every epoch is truncated",
                stacklevel=_caller_level(),
            )
        if self.total_timesteps < rollout:
            warnings.warn(
                f"total_timesteps {self.total_timesteps} is below one rollout "
                f"(n_steps * num_envs = {rollout}); PPO still collects one full rollout",
                stacklevel=_caller_level(),
            )

    @property
    def rollout_values_per_step(self) -> int:
        """float32 values SB3's rollout buffer stores per env step.

        The observation, the action and six scalars (reward, return, value, log-probability,
        advantage, episode start).
        """
        cyclic = self.action_mode == "cyclic"
        return observation_size(self.n_links, cyclic) + (1 if cyclic else self.n_links) + 6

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
        return self.eval_cap(self.n_links)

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
        out["eval_n_links"] = list(self.eval_n_links)
        out["train_n_links"] = list(self.train_n_links)
        out["train_max_step_deg"] = list(self.train_max_step_deg)
        return out

    @classmethod
    def from_json(cls, saved: Mapping[str, Any]) -> Args:
        """The arguments :meth:`to_json` wrote (checked again, without the warnings).

        Raises:
            ValueError: On an unknown or bad field (a missing one takes its default).
        """
        if not isinstance(saved, Mapping):
            raise ValueError(f"saved args must be a mapping of fields, got {short_repr(saved)}")
        fields = dict(saved)  # a JSON list net_arch becomes a tuple in __post_init__
        unknown = sorted(set(fields) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ValueError(f"unknown Args fields {unknown}")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # they warned when the run was configured
            return cls(**fields)


def _caller_level() -> int:
    """``stacklevel`` of a warning from :meth:`Args.validate`: the first frame outside it."""
    frame = sys._getframe(1)
    level = 1
    while frame is not None and (
        frame.f_code.co_filename == __file__
        # the dataclass's generated __init__, which calls __post_init__
        or (frame.f_code.co_name == "__init__" and frame.f_code.co_filename.startswith("<"))
    ):
        frame = frame.f_back
        level += 1
    return level


def _literal_choices(hint: Any) -> tuple[Any, ...] | None:
    if typing.get_origin(hint) is Literal:
        return typing.get_args(hint)
    return None


def flag_of(field: str) -> str:
    """The command-line flag of an :class:`Args` field: ``n_links`` -> ``--n-links``.

    A field of :data:`FLAG_ALIASES` has the first of its flags (``out_dir`` -> ``--out``).
    """
    return FLAG_ALIASES.get(field, (field_flag(field),))[0]


def split_progress(argv: Sequence[str] | None = None) -> tuple[list[str], bool]:
    """``argv`` (default ``sys.argv[1:]``) without :data:`NO_PROGRESS`, and whether it was absent.

    Returns:
        The other arguments, for :func:`parse_args`, and ``True`` unless ``--no-progress``
        was given (progress shown).
    """
    tokens = list(sys.argv[1:] if argv is None else argv)
    rest = [token for token in tokens if token != NO_PROGRESS]
    return rest, len(rest) == len(tokens)


def add_args_flags(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup, exclude: Sequence[str] = ()
) -> None:
    """Add the flags of the :class:`Args` fields but ``exclude`` to ``parser`` (or a group)."""
    add_field_flags(
        parser, Args, aliases=FLAG_ALIASES, metavars={"out_dir": "DIR"}, exclude=exclude
    )


def build_parser(prog: str = "nlink-train ppo") -> argparse.ArgumentParser:
    """The command line of ``nlink-train ppo``: a flag per :class:`Args` field, ``--no-progress``.

    ``--help`` lists every flag with its field's docstring and its default.
    """
    parser = FlagParser(prog=prog, description=DESCRIPTION)
    add_args_flags(parser)
    parser.add_argument(
        NO_PROGRESS,
        action="store_true",
        help="Hide the progress on stderr. (default: shown: a bar on a terminal, else lines)",
    )
    return parser


def args_from(
    parser: argparse.ArgumentParser,
    namespace: argparse.Namespace,
    exclude: Sequence[str] = (),
    **fixed: Any,
) -> Args:
    """The :class:`Args` of parsed flags (``fixed`` sets the ``exclude`` fields), validated.

    A value :meth:`Args.validate` refuses exits with status 2 and one line on stderr,
    ``prog: error: argument --flag: ...``, naming the flag of the field at fault.
    """
    values = {**field_values(namespace, Args, exclude), **fixed}
    try:
        return Args(**values)
    except ArgsError as exc:
        flag = flag_names(parser, exc.field) or flag_of(exc.field)
        parser.error(f"argument {flag}: {exc}")


def parse_args(argv: Sequence[str] | None = None, prog: str = "nlink-train ppo") -> Args:
    """Parse ``argv`` (default ``sys.argv[1:]``) into :class:`Args` (:func:`build_parser`).

    ``--no-progress`` is accepted and left out (:func:`split_progress` tells whether it was
    given). A bad flag or value exits with status 2 and one line on stderr naming its flag:
    ``prog: error: argument --n-links: expected an integer, got 'two'``, or, where
    :meth:`Args.validate` refuses the parsed value, ``prog: error: argument --num-envs:
    num_envs must be an integer in [1, 65536], got 0``.
    """
    parser = build_parser(prog)
    namespace = parser.parse_args(None if argv is None else list(argv))
    return args_from(parser, namespace)


def read_run_args(run_dir: str | Path) -> Args:
    """The :class:`Args` of a saved run, from its ``config.json``.

    Raises:
        ValueError: If ``run_dir`` holds no ``config.json`` or it does not hold valid args.
    """
    path = Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        raise ValueError(f"no {CONFIG_FILE} in {str(run_dir)!r}: not a run directory")
    try:
        saved = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read {str(path)!r}: {exc}") from exc
    if not isinstance(saved, dict) or not isinstance(saved.get("args"), dict):
        raise ValueError(f"{str(path)!r} holds no 'args' object: not a run's config")
    return Args.from_json(saved["args"])
