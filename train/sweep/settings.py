"""The settings of a sweep: its grid (:class:`SweepConfig`), its trials, its errors.

:class:`SweepConfig` is the grid ``n_links x max_step_deg x action_mode x seed`` and the
trainer settings of every trial (:class:`train.config.Args`); it checks every value when built
(:class:`SweepError`, a ``ValueError`` naming the field). :meth:`SweepConfig.trials` gives the
trials in grid order, each with its validated ``Args`` and its run directory
``runs/n<N>__<mode>__<step>deg/NLinkChain-v0__ppo__<seed>``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from baselines.evaluation.lock import OutputBusyError
from train.config import Args

__all__ = [
    "ACTION_MODES",
    "BACKENDS",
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
_ALGO = "ppo"

SWEEP_FIELDS: tuple[str, ...] = (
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
        """How progress lines name it: ``n=3 joints 10deg seed=0``."""
        a = self.args
        return f"n={a.n_links} {a.action_mode} {step_text(a.max_step_deg)}deg seed={a.seed}"


def _check_values(
    name: str, values: Any, check: Callable[[Any], bool], what: str
) -> tuple[Any, ...]:
    if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
        raise SweepError(f"{name} must be a list of {what}, got {values!r}", name)
    items = tuple(values)
    if not items:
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


@dataclass(frozen=True)
class SweepConfig:
    """The grid of a sweep and the trainer settings of every trial.

    Attributes:
        n_links: Chain lengths, each >= 1 (and within ``Args``' bound).
        seeds: Seeds, non-negative integers without duplicates.
        action_modes: ``"joints"`` and / or ``"cyclic"``.
        total_timesteps: Training timesteps of every run, >= 1.
        eval_episodes: Evaluation episodes of every run, >= 1; ``None``: the split's default
            (``base.eval_split``'s, :mod:`chain_env.splits`).
        max_step_degs: Largest joint moves [deg], each > 0.
        base: The trainer's other settings (:class:`~train.config.Args`); its
            :data:`SWEEP_FIELDS` are replaced per trial.

    Raises:
        SweepError: A ``ValueError`` naming the field and the bad value.
    """

    n_links: tuple[int, ...]
    seeds: tuple[int, ...]
    action_modes: tuple[str, ...]
    total_timesteps: int
    eval_episodes: int | None = None
    max_step_degs: tuple[float, ...] = (10.0,)
    base: Args = field(default_factory=Args)

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen
        set_(
            self,
            "n_links",
            _check_values("n_links", self.n_links, lambda v: is_count(v, 1), "integers >= 1"),
        )
        set_(
            self,
            "seeds",
            _check_values("seeds", self.seeds, lambda v: is_count(v, 0), "non-negative integers"),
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
        steps = _check_values("max_step_degs", self.max_step_degs, _is_step, "finite numbers > 0")
        set_(self, "max_step_degs", tuple(float(s) for s in steps))
        for name in ("total_timesteps", "eval_episodes"):
            if name == "eval_episodes" and self.eval_episodes is None:
                continue
            if not is_count(getattr(self, name), 1):
                raise SweepError(
                    f"{name} must be an integer >= 1, got {getattr(self, name)!r}", name
                )
        if not isinstance(self.base, Args):
            raise SweepError(f"base must be train.config.Args, got {self.base!r}", "base")

    def trials(self, out: str | Path) -> list[Trial]:
        """Every trial's :class:`Trial`, in grid order (n, max step, action mode, seed).

        Each trial's ``Args`` is built (and so validated) here, before any trial runs; the
        run directories lie under ``out/runs`` (absolute: Ray workers do not share the cwd).

        Raises:
            ArgsError: A ``ValueError`` naming the first bad field of a trial's settings.
        """
        root = Path(out).absolute() / RUNS_DIR
        trials: list[Trial] = []
        for n_links in self.n_links:
            for step in self.max_step_degs:
                for mode in self.action_modes:
                    group = f"n{n_links}__{mode}__{step_text(step)}deg"
                    for seed in self.seeds:
                        args = dataclasses.replace(
                            self.base,
                            n_links=n_links,
                            max_step_deg=step,
                            action_mode=mode,
                            seed=seed,
                            total_timesteps=self.total_timesteps,
                            eval_episodes=self.eval_episodes,
                            out_dir=str(root / group),
                            overwrite=False,
                            progress_bar=False,
                        )
                        run = f"{RUNS_DIR}/{group}/{run_name(args)}"
                        trials.append(Trial(len(trials), args, run))
        return trials


def run_name(args: Args) -> str:
    """The run directory's name, as :func:`train.ppo.run_dir_for` names it (no torch import)."""
    return f"{args.env_id}__{_ALGO}__{args.seed}"


def overrides(args: Args) -> str:
    """The trainer settings of ``args`` that differ from the defaults, as compact JSON."""
    defaults = Args().to_json()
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
