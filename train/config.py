"""Configuration of one ``nlink-train run``: :class:`Args`, a dataclass of documented fields.

:class:`Args` holds the run's every setting (``--n-links`` for ``n_links``), each documented by
the string literal under it; constructing one resolves the fields left at ``None`` (the env
id's settings, :func:`train.algos.suite_settings`; the algorithm's hyperparameters,
:data:`train.algos.ALGO_DEFAULTS`) and validates every field (a bad value raises
``ValueError`` naming it, within the bounds of :mod:`train.bounds`); its properties give the
derived settings (training and evaluation cycle caps, the env's constructor arguments). Its
command line is :mod:`train.config_cli`.

The run's ``config.json`` holds :meth:`Args.to_json` (resolved values), which
:func:`train.config_cli.read_run_args` reads back.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import typing
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from baselines.evaluation.episode_split import SplitName, split_count
from chain_env.arrays import short_repr
from chain_env.constants import GOAL_EPISODE_STEPS, MAX_CYCLES_PER_LINK, TRAINING_CYCLES_PER_LINK
from chain_env.task import observation_size
from train.algo_checks import check_algo_fields, resolve_fields
from train.algos import (
    OFF_POLICY,
    TRAIN_ENV_IDS,
    AlgoName,
    is_goal_id,
    nullable_fields,
    suite_settings,
)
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
from train.mix_args import check_mix, plain_tuple

__all__ = [
    "CONFIG_FILE",
    "DEFAULT_TRAIN_CYCLES_PER_LINK",
    "ENV_IDS",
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
    "Args",
    "ArgsError",
]

ENV_IDS: tuple[str, ...] = TRAIN_ENV_IDS
"""The only environments a run trains on: an id from this tuple, never a free-form entry point
(an entry point string would import and run arbitrary code)."""
CONFIG_FILE = "config.json"
"""The run directory's record of the arguments (:meth:`Args.to_json`) and of the run."""
DEFAULT_TRAIN_CYCLES_PER_LINK = TRAINING_CYCLES_PER_LINK
"""Training horizons per link by action mode (the suite's, ``chain_env.constants``)."""

# The fields whose None means "the default", or "none", after construction too.
_OPTIONAL = frozenset(
    {"train_cycles_per_link", "eval_max_cycles", "target_kl", "eval_seed", "curve_every"}
    | {"eval_cycles_per_link"}
    | {"curve_max_cycles"}
)

EnvId = Literal[TRAIN_ENV_IDS]  # type: ignore[valid-type]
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
GoalStrategy = Literal["future", "final", "episode"]


@dataclass
class Args:
    """Configuration of one run; the command line is these fields (:mod:`train.config_cli`).

    Every field is documented by the string literal under it: the command line reads these as
    the help text of the flags. A field left at ``None`` (``()`` for ``net_arch``) is resolved on
    construction: to the env id's setting, or the algorithm's default
    (:data:`train.algos.ALGO_DEFAULTS`); a field the algorithm does not have stays ``None``.
    Construction then validates every field (:meth:`validate`).
    """

    algo: AlgoName = "ppo"
    """The SB3 algorithm: 'ppo', 'a2c' (on-policy), 'sac', 'td3' (off-policy; HER on goal ids)."""
    env_id: EnvId = "NLinkChain-v0"
    """Env id: NLinkChain(Goal)-v0 (settings below) or a suite id (its settings; others refused)."""
    n_links: int | None = None
    """Number of links (and joints) of the chain, 1 to 1000 (none: 5, or the suite id's)."""
    max_step_deg: float | None = None
    """Largest joint move per cycle [deg], 1e-6 to 180; an action of +-1 moves it (none: 10)."""
    action_mode: ActionMode | None = None
    """'joints': a step moves all joints; 'cyclic': the schedule's (none: joints, or the id's)."""
    schedule: ScheduleName = "ccd"
    """Joint order of the cyclic action mode (docs/semantics.md, 'Joint schedules')."""
    reward_type: RewardName | None = None
    """Step reward (chain_env.task.compute_reward; none: 'log', 'sparse' on a goal id)."""
    target: TargetName = "random"
    """Training target distribution: uniform over the reachable annulus, or one paper point."""
    start: StartName | None = None
    """Training start: q = 0 ('straight') or uniform angles (none: random; a suite id: straight)."""
    curriculum: CurriculumName = "none"
    """Target curriculum: 'distance' draws targets within a radius of the start end point."""
    curriculum_start: float = 0.1
    """Initial curriculum radius as a fraction of the total length L, in (0, 2]."""
    curriculum_fraction: float = 0.5
    """Fraction of total_timesteps, in [0, 1], over which the curriculum radius grows to 2 L."""
    train_cycles_per_link: int | None = None
    """Training horizon, this * n <= 2**31 - 1 cycles (none: 50 n joints, 100 n cyclic; an id's)."""
    train_n_links: tuple[int, ...] = ()
    """Train on a mix of these n, up to 16 of 1 to 1000 (shared cyclic only; none: n_links)."""
    train_max_step_deg: tuple[float, ...] = ()
    """Train on a mix of these max steps [deg], up to 16 (shared cyclic; none: max_step_deg)."""
    total_timesteps: int = 1_000_000
    """Environment steps to train for (summed over the parallel environments), 1 to 10**12."""
    num_envs: int | None = None
    """Parallel training environments, 1 to 65536 (none: 16 on-policy, 1 off-policy)."""
    vec_backend: VecBackend | None = None
    """Training vector env: the batched 'native' env or SB3's 'dummy' (none: native; goal: dummy)"""
    seed: int = 0
    """Seed of the run (python, numpy, torch, the environments, the algorithm), 0 to 2**32 - 1."""
    learning_rate: float | None = None
    """Adam learning rate in (0, 1], initial with lr_schedule linear (none: the algorithm's)."""
    lr_schedule: LrSchedule = "constant"
    """Learning-rate schedule: 'constant' or 'linear' decay to 0 at the end of training."""
    n_steps: int | None = None
    """On-policy rollout per env, 1 to 2**20 (a rollout: <= 2**30 float32s; none: 256, A2C 5)."""
    batch_size: int | None = None
    """Minibatch size, PPO: 2 to n_steps * num_envs (none: 1024); SAC, TD3: 2 up (none: 256)."""
    n_epochs: int | None = None
    """PPO: passes over each rollout buffer per update, 1 to 1000 (none: 10)."""
    gamma: float | None = None
    """Discount factor in [0, 1] (none: 0.8, short: the greedy error decrease is near-optimal)."""
    gae_lambda: float | None = None
    """PPO, A2C: GAE lambda in [0, 1] (none: 0.95 PPO, 1.0 A2C)."""
    clip_range: float | None = None
    """PPO clipping parameter in (0, 1000] (none: 0.2)."""
    ent_coef: float | None = None
    """Entropy coefficient in [0, 1000] (none: 0 PPO, A2C; SAC: learned, 'auto')."""
    vf_coef: float | None = None
    """PPO, A2C: value-loss coefficient in [0, 1000] (none: 0.5)."""
    max_grad_norm: float | None = None
    """PPO, A2C: gradient-norm clip in (0, 1000] (none: 0.5)."""
    target_kl: float | None = None
    """PPO: stop an update's epochs early beyond this approximate KL, in (0, 1000] (none: never)."""
    buffer_size: int | None = None
    """SAC, TD3: replay buffer transitions, 1 to 10**8 (none: 10**6)."""
    learning_starts: int | None = None
    """SAC, TD3: env steps before the first update, 0 to 10**12 (none: 100; HER: an episode)."""
    tau: float | None = None
    """SAC, TD3: soft target update coefficient in (0, 1] (none: 0.005)."""
    train_freq: int | None = None
    """SAC, TD3: env steps (per env) between updates, 1 to 2**20 (none: 1)."""
    gradient_steps: int | None = None
    """SAC, TD3: gradient steps per update, 1 to 2**20 (none: 1)."""
    action_noise_std: float | None = None
    """TD3: std of the Gaussian exploration noise in action units, 0 to 10 (none: 0.1)."""
    policy_delay: int | None = None
    """TD3: critic updates per actor update, 1 to 1000 (none: 2)."""
    target_policy_noise: float | None = None
    """TD3: std of the target policy smoothing noise, 0 to 10 (none: 0.2)."""
    target_noise_clip: float | None = None
    """TD3: clip of the target policy smoothing noise, 0 to 10 (none: 0.5)."""
    n_sampled_goal: int | None = None
    """SAC, TD3 on a goal id: HER goals relabelled per transition, 1 to 1000 (none: 4)."""
    goal_selection_strategy: GoalStrategy | None = None
    """SAC, TD3 on a goal id: HER's goal selection strategy (none: 'future')."""
    features: FeatureName | None = None
    """Policy input: observation ('raw'), + joint geometry ('kinematic'; none), any n ('shared')."""
    net_arch: tuple[int, ...] = ()
    """Hidden layer sizes of the policy and value networks: 1 to 16 of 1 to 4096 (none: 128 128)."""
    activation: Activation | None = None
    """Hidden activation of the networks (none: tanh PPO, A2C; relu SAC, TD3)."""
    log_std_init: float | None = None
    """Initial log std of the Gaussian policy, -20 to 5 (none: -1 PPO, A2C; -3 SAC; TD3: none)."""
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
    """Parent directory of the run directory <env_id>__<algo>__<seed> (checked writable first)."""
    overwrite: bool = False
    """Replace an existing run in the same run directory."""
    curve_every: int | None = None
    """Timesteps between curve.csv's points, 0 to 10**12 (0: no curve; none: a tenth of training)"""
    curve_episodes: int = 20
    """Validation episodes of each curve point, 1 to 100000 (the validation split's first)."""
    curve_max_cycles: int | None = None
    """Cycle cap of the curve's episodes, 1 to 2**31 - 1 (none: the training horizon)."""
    eval_split: SplitName = "test"
    """Episodes of the evaluation (eval.csv): the held-out 'test' split, or 'validation'."""
    eval_episodes: int | None = None
    """Episodes of the final evaluation, 0 to 100000 (0 skips it; none: the split's default)."""
    eval_seed: int | None = None
    """First seed of the evaluation episodes, 0 to 2**32 - 1 (none: the split's; K: K + e)."""
    eval_start: StartName = "straight"
    """Start configuration of the evaluation episodes."""
    eval_max_cycles: int | None = None
    """Evaluation episode cycle cap, 1 to 2**31 - 1 (none: eval_cycles_per_link * n, or 10000 n)."""
    eval_cycles_per_link: int | None = None
    """Evaluation cap per link, 1 to 2**31 - 1: this * n cycles (none: the benchmark's 10000)."""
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
        resolve_fields(self)
        self.validate()

    def validate(self) -> None:
        """Check every field against its type and bounds (the field docstrings state them).

        Raises:
            ArgsError: A ``ValueError`` naming the first bad field (``.field``) and its value;
                a cross-field error names every field involved.
        """
        hints = typing.get_type_hints(type(self))
        for name in ("algo", "env_id"):  # what every other check depends on
            _check_choice(name, getattr(self, name), hints[name], may_be_none=False)
        may_be_none = _OPTIONAL | set(nullable_fields(self.algo))
        for f in dataclasses.fields(self):
            _check_choice(f.name, getattr(self, f.name), hints[f.name], f.name in may_be_none)
        for name, (low, high) in INT_BOUNDS.items():
            value = getattr(self, name)
            if value is not None or name not in may_be_none:
                check_int(name, value, low, high)
        if self.net_arch != () or "net_arch" not in may_be_none:
            self._validate_net_arch()
        self._validate_eval_n_links()
        for name, (low, high, low_open) in FLOAT_BOUNDS.items():
            value = getattr(self, name)
            if value is not None or name not in may_be_none:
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
        """Evaluation cap at ``n_links``: ``eval_max_cycles``, or per link times ``n_links``.

        The cap per link is ``eval_cycles_per_link``, by default the benchmark's 10000.
        """
        if self.eval_max_cycles is not None:
            return self.eval_max_cycles
        per_link = self.eval_cycles_per_link
        return (MAX_CYCLES_PER_LINK if per_link is None else per_link) * n_links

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
        if self.eval_cycles_per_link is not None and self.eval_max_cycles is not None:
            raise ArgsError(
                "eval_cycles_per_link",
                f"eval_cycles_per_link={self.eval_cycles_per_link} and eval_max_cycles="
                f"{self.eval_max_cycles} both set the evaluation cap: give one",
            )
        longest = max(self.eval_sizes)
        if self.eval_cap(longest) > MAX_EPISODE_CYCLES:
            raise ArgsError(
                "eval_cycles_per_link",
                f"eval_cycles_per_link * n_links = {self.eval_cap(longest)} (n = {longest}) "
                f"exceeds {MAX_EPISODE_CYCLES} cycles",
            )
        if self.train_max_cycles > MAX_EPISODE_CYCLES:
            raise ArgsError(
                "train_cycles_per_link",
                f"train_cycles_per_link * n_links = {self.train_max_cycles} exceeds "
                f"{MAX_EPISODE_CYCLES} cycles",
            )
        check_algo_fields(self)
        if self.algo in OFF_POLICY:
            return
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
        if self.algo == "a2c":
            return  # A2C updates on the whole rollout: no minibatches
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
                f"(n_steps * num_envs = {rollout}); {self.algo.upper()} still collects one rollout",
                stacklevel=_caller_level(),
            )

    @property
    def rollout_values_per_step(self) -> int:
        """float32 values SB3's rollout buffer stores per env step.

        The observation, the action and six scalars (reward, return, value, log-probability,
        advantage, episode start).
        """
        return self.transition_values + 6

    @property
    def transition_values(self) -> int:
        """float32 values of one observation and one action (a replay buffer holds both)."""
        cyclic = self.action_mode == "cyclic"
        return observation_size(self.n_links, cyclic) + (1 if cyclic else self.n_links)

    @property
    def train_max_cycles(self) -> int:
        """Training episode cap in cycles (short: the benchmark cap is for evaluation).

        The default horizon per link is 50 cycles in joints mode and 100 in cyclic mode, where
        CCD itself needs a few hundred cycles on the slowest targets (docs/ppo.md); a suite id's
        is its ``max_episode_steps`` (the same, and 50 steps for a goal id), and
        ``NLinkChainGoal-v0``'s is 50 steps (``chain_env.constants.GOAL_EPISODE_STEPS``).
        """
        per_link = self.train_cycles_per_link
        if per_link is not None:
            return per_link * self.n_links
        suite = suite_settings(self.env_id)
        if suite is not None:
            return suite["train_max_cycles"]
        if self.is_goal:
            return GOAL_EPISODE_STEPS
        return DEFAULT_TRAIN_CYCLES_PER_LINK[self.action_mode] * self.n_links

    @property
    def is_goal(self) -> bool:
        """Whether the env id has dict observations (``NLinkChainGoal``; HER for SAC and TD3)."""
        return is_goal_id(self.env_id)

    @property
    def benchmark_max_cycles(self) -> int:
        """Evaluation cap at ``n_links``: :meth:`eval_cap` (by default the benchmark's ``10000 n``).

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
    """The choices of a ``Literal`` hint, or of the ``Literal`` in ``Literal[...] | None``."""
    if typing.get_origin(hint) is Literal:
        return typing.get_args(hint)
    for part in typing.get_args(hint) if typing.get_origin(hint) is not None else ():
        if typing.get_origin(part) is Literal:
            return typing.get_args(part)
    return None


def _check_choice(name: str, value: Any, hint: Any, may_be_none: bool) -> None:
    """Refuse a value of a ``Literal`` field outside its choices (``None`` where allowed)."""
    choices = _literal_choices(hint)
    if choices is None or (value is None and may_be_none):
        return
    if not (isinstance(value, str) and value in choices):
        raise ArgsError(name, f"{name} must be one of {choices}, got {short_repr(value)}")
