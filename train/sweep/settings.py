"""The settings of a sweep: its grid (:class:`SweepConfig`), its trials, its errors.

:class:`SweepConfig` is one of two grids and the trainer settings of every trial
(:class:`train.config.Args`); it checks every value when built (:class:`SweepError`, a
``ValueError`` naming the field):

* ``n_links x max_step_deg x action_mode x algo x seed`` on ``NLinkChain-v0``, each trial in
  ``runs/n<N>__<mode>__<step>deg/NLinkChain-v0__<algo>__<seed>``;
* ``env_id x algo x seed`` on suite ids (``chain_env.registration``: an id fixes ``n_links``,
  ``max_step_deg``, ``action_mode``, start, target and horizon), each trial in
  ``runs/<env_id>/<env_id>__<algo>__<seed>``.

Every trial's ``Args`` is ``Args(algo=..., env_id=..., seed=..., **overrides)``: the
overrides are the trainer settings given (:attr:`SweepConfig.overrides`, or those of
:attr:`SweepConfig.base` that differ from its algorithm's defaults), a field of only some
algorithms (``buffer_size``, ``n_epochs``: :func:`train.algos.unused_fields`) going to those
that read it. :meth:`SweepConfig.trials` gives the trials in grid order, each with its
validated ``Args`` and its run directory.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from baselines.evaluation.lock import OutputBusyError
from chain_env.registration import GOAL_SUITE_IDS, SUITE_IDS
from train.algos import ALGOS, unused_fields
from train.config import Args

__all__ = [
    "ACTION_MODES",
    "BACKENDS",
    "ENV_IDS",
    "PROG",
    "RUNS_DIR",
    "SCALE_INSTALL",
    "SWEEP_FIELDS",
    "BackendUnavailableError",
    "RayConnectError",
    "SweepBusyError",
    "SweepConfig",
    "SweepError",
    "SweepInterruptedError",
    "Trial",
    "check_trial_workers",
    "is_count",
    "overrides",
    "run_name",
    "step_text",
]

BACKENDS: tuple[str, ...] = ("local", "ray")
ACTION_MODES: tuple[str, ...] = ("joints", "cyclic")
RUNS_DIR = "runs"
"""The sweep directory's folder of run directories."""
SCALE_INSTALL = 'pip install "nlink-chain[scale]"'
"""How to install Ray (in a checkout: ``pip install -e ".[scale]"``)."""
PROG = "nlink-train sweep"
ENV_IDS: tuple[str, ...] = (*SUITE_IDS, *GOAL_SUITE_IDS)
"""The ids of the ``env_id`` grid: the suite's (each fixes the chain, its moves and horizon)."""
LEGACY_ENV_ID = "NLinkChain-v0"
"""The env of the ``n_links x max_step_deg x action_mode`` grid."""

SWEEP_FIELDS: tuple[str, ...] = (
    "algo",
    "env_id",
    "n_links",
    "max_step_deg",
    "action_mode",
    "seed",
    "total_timesteps",
    "eval_episodes",
    "out_dir",
    "overwrite",
    "progress_bar",
)
"""The :class:`~train.config.Args` fields the sweep sets itself for every trial."""


class SweepError(ValueError):
    """Bad sweep settings, or a sweep directory that refuses the sweep.

    Attributes:
        field: The :class:`SweepConfig` field or :func:`run_sweep` argument at fault
            (``"seeds"``), or ``None``.
    """

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


class BackendUnavailableError(ImportError):
    """The backend (Ray) or the leaderboard's rliable is not installed; names the install."""


class RayConnectError(ConnectionError):
    """The Ray cluster at ``--ray-address`` cannot be reached (or refuses the connection)."""


class SweepBusyError(OutputBusyError):
    """Another sweep holds the directory's lock (:func:`baselines.evaluation.lock.output_lock`)."""


class SweepInterruptedError(KeyboardInterrupt):
    """Ctrl-C stopped the sweep; the finished runs are kept (run it again to resume).

    Attributes:
        finished: Runs finished (kept and new).
        total: Trials of the grid.
    """

    def __init__(self, finished: int, total: int) -> None:
        super().__init__(f"interrupted with {finished} of {total} runs finished")
        self.finished = finished
        self.total = total


def step_text(step: float) -> str:
    """``max_step_deg`` in a directory name: ``10``, ``0.5``, exact (``repr``) when needed."""
    short = f"{step:g}"
    return short if float(short) == step else repr(step)


_ARGS_FIELDS = frozenset(f.name for f in dataclasses.fields(Args))


@dataclass(frozen=True)
class Trial:
    """One run of the grid.

    Attributes:
        index: Position in the grid order.
        args: The run's settings (validated).
        run: The run directory relative to the sweep's (``runs/n3__joints__10deg/...``).
    """

    index: int
    args: Args
    run: str

    @property
    def label(self) -> str:
        """How progress lines name it: ``n=3 joints 10deg seed=0``.

        Another algorithm than PPO is named before the seed (``n=3 joints 10deg sac seed=0``);
        a suite id's trial is ``NLinkChain-n10-joints-v0 sac seed=0``.
        """
        a = self.args
        algo = a.algo
        if a.env_id != LEGACY_ENV_ID:
            return f"{a.env_id} {algo} seed={a.seed}"
        shown = "" if algo == "ppo" else f" {algo}"
        return f"n={a.n_links} {a.action_mode} {step_text(a.max_step_deg)}deg{shown} seed={a.seed}"

    @property
    def task(self) -> str:
        """The folder of ``runs`` it lies in: the env id, or ``n3__joints__10deg``."""
        return self.run.split("/")[1]


def _check_values(
    name: str, values: Any, check: Callable[[Any], bool], what: str, empty: bool = False
) -> tuple[Any, ...]:
    if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
        raise SweepError(f"{name} must be a list of {what}, got {values!r}", name)
    items = tuple(values)
    if not items and not empty:
        raise SweepError(f"{name} must hold at least one value", name)
    for value in items:
        if not check(value):
            raise SweepError(f"{name} must be {what}, got {value!r}", name)
    seen: set[Any] = set()
    for value in items:
        if value in seen:
            raise SweepError(f"{name} lists {value!r} twice", name)
        seen.add(value)
    return items


def _is_step(value: Any) -> bool:
    return (
        isinstance(value, (int, float))
        and not isinstance(value, bool)
        and math.isfinite(value)
        and value > 0
    )


_SUITE_GRID = ("n_links", "max_step_degs", "action_modes")
"""The grid fields a suite id fixes (refused beside ``env_ids``)."""


@dataclass(frozen=True, kw_only=True)
class SweepConfig:
    """The grid of a sweep and the trainer settings of every trial.

    Either ``env_ids`` (the grid ``env_id x algo x seed``) or ``n_links`` and
    ``action_modes`` (``n_links x max_step_deg x action_mode x algo x seed`` on
    ``NLinkChain-v0``), never both.

    Attributes:
        seeds: Seeds, non-negative integers without duplicates.
        total_timesteps: Training timesteps of every run, >= 1.
        n_links: Chain lengths, each >= 1 (and within ``Args``' bound).
        action_modes: ``"joints"`` and / or ``"cyclic"``.
        max_step_degs: Largest joint moves [deg], each > 0 (default ``(10.0,)``; none with
            ``env_ids``).
        env_ids: Suite ids (:data:`ENV_IDS`).
        algos: Algorithms (:data:`train.algos.ALGOS`), default PPO.
        eval_episodes: Evaluation episodes of every run, >= 1; ``None``: the split's default
            (``eval_split``'s, :mod:`chain_env.splits`).
        base: Trainer settings as an :class:`~train.config.Args`: those that differ from its
            algorithm's defaults are overrides of every trial (its :data:`SWEEP_FIELDS` are
            the grid's).
        trainer: Trainer settings by :class:`~train.config.Args` field, over ``base``'s: a
            field only some algorithms read (``buffer_size``) goes to those.

    Raises:
        SweepError: A ``ValueError`` naming the field and the bad value.
        TypeError: A ``trainer`` key that is no :class:`~train.config.Args` field.
    """

    seeds: tuple[int, ...]
    total_timesteps: int
    n_links: tuple[int, ...] = ()
    action_modes: tuple[str, ...] = ()
    max_step_degs: tuple[float, ...] = ()
    env_ids: tuple[str, ...] = ()
    algos: tuple[str, ...] = ("ppo",)
    eval_episodes: int | None = None
    base: Args = field(default_factory=Args)
    trainer: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen
        suite = self._check_grid()
        set_(
            self,
            "seeds",
            _check_values("seeds", self.seeds, lambda v: is_count(v, 0), "non-negative integers"),
        )
        set_(
            self,
            "algos",
            _check_values("algos", self.algos, lambda v: v in ALGOS, f"one of {ALGOS}"),
        )
        if not suite and not self.max_step_degs:
            set_(self, "max_step_degs", (10.0,))
        for name in ("total_timesteps", "eval_episodes"):
            if name == "eval_episodes" and self.eval_episodes is None:
                continue
            if not is_count(getattr(self, name), 1):
                raise SweepError(
                    f"{name} must be an integer >= 1, got {getattr(self, name)!r}", name
                )
        if not isinstance(self.base, Args):
            raise SweepError(f"base must be train.config.Args, got {self.base!r}", "base")
        if not isinstance(self.trainer, Mapping):
            raise SweepError(f"trainer must be a mapping of Args fields, got {self.trainer!r}")
        set_(self, "trainer", MappingProxyType(dict(self.trainer)))
        for name in self.trainer:
            if name not in _ARGS_FIELDS:
                raise TypeError(f"trainer setting {name!r} is no train.config.Args field")
            if name in SWEEP_FIELDS:
                raise SweepError(f"trainer setting {name!r} is the sweep's own", "trainer")
        for name in self._overrides():
            if all(name in unused_fields(algo) for algo in self.algos):
                readers = [a for a in ALGOS if name not in unused_fields(a)]
                raise SweepError(
                    f"{name} is a setting of none of the algorithms {list(self.algos)} (only "
                    f"of {', '.join(readers)})",
                    name,
                )

    def _check_grid(self) -> bool:
        """Check the grid's axes; whether it is the ``env_id`` grid."""
        set_ = object.__setattr__
        env_ids = _check_values(
            "env_ids", self.env_ids, lambda v: v in ENV_IDS, f"one of {ENV_IDS}", empty=True
        )
        set_(self, "env_ids", env_ids)
        if env_ids:
            for name in _SUITE_GRID:
                value = getattr(self, name)
                if isinstance(value, (str, bytes)) or not isinstance(value, Iterable) or value:
                    raise SweepError(
                        f"{name} {value!r} cannot be given with env_ids: a suite id fixes the "
                        "chain length, the max step and the action mode",
                        name,
                    )
                set_(self, name, ())
            return True
        set_(
            self,
            "n_links",
            _check_values("n_links", self.n_links, lambda v: is_count(v, 1), "integers >= 1"),
        )
        set_(
            self,
            "action_modes",
            _check_values(
                "action_modes",
                self.action_modes,
                lambda v: v in ACTION_MODES,
                f"one of {ACTION_MODES}",
            ),
        )
        steps = _check_values(
            "max_step_degs", self.max_step_degs, _is_step, "finite numbers > 0", empty=True
        )
        set_(self, "max_step_degs", tuple(float(s) for s in steps))
        return False

    def _overrides(self) -> dict[str, Any]:
        """``base``'s settings that differ from its algorithm's defaults, then ``trainer``."""
        reference = Args(algo=self.base.algo, env_id=self.base.env_id).to_json()
        mine = self.base.to_json()
        changed = {
            name: getattr(self.base, name)
            for name, value in mine.items()
            if name not in SWEEP_FIELDS and reference.get(name) != value
        }
        return {**changed, **self.trainer}

    def settings_of(self, algo: str) -> dict[str, Any]:
        """The trainer settings of ``algo``'s trials: the overrides that ``algo`` reads."""
        unused = set(unused_fields(algo))
        return {k: v for k, v in self._overrides().items() if k not in unused}

    def _tasks(self) -> list[tuple[str, dict[str, Any]]]:
        """The grid's tasks in order: the folder of ``runs`` and the fields it fixes."""
        if self.env_ids:
            return [(env_id, {"env_id": env_id}) for env_id in self.env_ids]
        return [
            (
                f"n{n_links}__{mode}__{step_text(step)}deg",
                {
                    "env_id": LEGACY_ENV_ID,
                    "n_links": n_links,
                    "max_step_deg": step,
                    "action_mode": mode,
                },
            )
            for n_links in self.n_links
            for step in self.max_step_degs
            for mode in self.action_modes
        ]

    def trials(self, out: str | Path) -> list[Trial]:
        """Every trial's :class:`Trial`, in grid order (task, algorithm, seed).

        The tasks: env ids in order, or n, max step, action mode. Each trial's ``Args`` is
        built (and so validated) here, before any trial runs; the run directories lie under
        ``out/runs`` (absolute: Ray workers do not share the cwd).

        Raises:
            ArgsError: A ``ValueError`` naming the first bad field of a trial's settings.
        """
        root = Path(out).absolute() / RUNS_DIR
        trials: list[Trial] = []
        for task, fixed in self._tasks():
            for algo in self.algos:
                settings = self.settings_of(algo)
                for seed in self.seeds:
                    args = Args(
                        **settings,
                        **fixed,
                        algo=algo,
                        seed=seed,
                        total_timesteps=self.total_timesteps,
                        eval_episodes=self.eval_episodes,
                        out_dir=str(root / task),
                        overwrite=False,
                        progress_bar=False,
                    )
                    run = f"{RUNS_DIR}/{task}/{run_name(args)}"
                    trials.append(Trial(len(trials), args, run))
        return trials


def run_name(args: Args) -> str:
    """The run directory's name, as :func:`train.run.run_dir_for` names it (no torch import)."""
    return f"{args.env_id}__{args.algo}__{args.seed}"


def overrides(args: Args) -> str:
    """The trainer settings of ``args`` that differ from its algorithm's defaults, as JSON."""
    defaults = Args(algo=args.algo, env_id=args.env_id).to_json()
    mine = args.to_json()
    changed = {k: v for k, v in mine.items() if k not in SWEEP_FIELDS and defaults.get(k) != v}
    return json.dumps(changed, sort_keys=True, separators=(",", ":"))


def is_count(value: Any, minimum: int) -> bool:
    """Whether ``value`` is an integer (not a bool) of at least ``minimum``."""
    return isinstance(value, int) and not isinstance(value, bool) and value >= minimum


def check_trial_workers(workers: Any) -> int | None:
    """``workers`` (trials at once) checked: ``None`` or an integer >= 1.

    Not capped at the local cores (:func:`baselines.cores.check_workers` does that for
    ``nlink-eval``): a Ray cluster has other machines' CPUs.

    Raises:
        SweepError: Naming ``workers``.
    """
    if workers is None:
        return None
    if not is_count(workers, 1):
        raise SweepError(f"workers must be an integer >= 1, got {workers!r}", "workers")
    return int(workers)
