"""``nlink-eval policies``: baseline policies (and network policies) on the same seeded episodes.

The episodes, their rows and the summary are those of :mod:`baselines.evaluation.episodes`; this
module picks the policies, writes ``policies.csv`` and formats ``policies.md`` (and, with
``animate``, the GIFs of :mod:`baselines.evaluation.animate`). The baseline policies run one episode
at a time (:func:`~baselines.evaluation.episodes.run_episodes`: they read the env's exact state);
the network policies (a PPO model, the learned policy) run the episodes in lockstep
(:func:`~baselines.evaluation.episodes.run_episodes_lockstep`: one batched ``predict`` per step).

The learned policy (:mod:`baselines.learned`, ``learned=True``; ``learned_dir`` for another
exported policy directory) acts in cyclic mode with its own schedule, at any ``n_links`` and
``max_step_deg`` it supports; other settings are refused (:class:`UnsupportedSettingsError`)
before any episode. It may run beside a PPO model: both then run under the same settings
(the PPO run's, when its ``config.json`` gives them).

A PPO model is given as a run directory of ``nlink-train ppo`` or its ``model.zip``
(:func:`read_ppo_run`). The run's ``config.json`` beside the model fixes the settings it is
evaluated under (:data:`RUN_SETTINGS`: ``n_links``, ``max_step_deg``, ``action_mode``,
``schedule``); a setting also given that differs is refused (:class:`SettingsError`) before
any episode. Without a ``config.json`` they must all be given. The file is read here as JSON,
without importing :mod:`train` (``baselines`` does not depend on it).
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from baselines.evaluation.episodes import (
    EPISODE_COLUMNS,
    run_episodes,
    run_episodes_lockstep,
    summarize_by_policy,
)
from baselines.learned import UnsupportedSettingsError
from chain_env import task
from chain_env.constants import DEFAULT_ERROR_LIMIT

if TYPE_CHECKING:
    from baselines.learned import LearnedPolicy

__all__ = [
    "ANIMATION_DIR",
    "DEFAULT_POLICIES_OUT",
    "LEARNED_NAME",
    "PPO_WARNING",
    "RUN_CONFIG_FILE",
    "RUN_SETTINGS",
    "PPORun",
    "PoliciesRun",
    "SettingsError",
    "UnsupportedSettingsError",
    "load_learned_for",
    "read_ppo_run",
    "resolve_settings",
    "run_policies",
]

DEFAULT_POLICIES_OUT = Path("results/policies")
LEARNED_NAME = "Learned"
"""The ``policy`` column of the learned policy's rows."""
ANIMATION_DIR = "animations"
"""Subdirectory of the output that ``animate`` writes its GIFs into."""

# The files of an ``nlink-train ppo`` run directory (train.config.CONFIG_FILE,
# train.policy.MODEL_FILE and VECNORM_FILE), named here so that baselines never imports train.
RUN_CONFIG_FILE = "config.json"
"""The run's record of its arguments, beside its ``model.zip``."""
_MODEL_FILE = "model.zip"
_VECNORM_FILE = "vecnormalize.pkl"

RUN_SETTINGS: tuple[str, ...] = ("n_links", "max_step_deg", "action_mode", "schedule")
"""The env settings a PPO run fixes (``config.json``'s ``args``), in the order they are named."""

_ACTION_MODES = ("joints", "cyclic")
_SCHEDULES = ("ccd", "iccd")
# How run_policies' messages name a setting (its parameter); the CLI passes its flags.
_PARAMETER_NAMES = {"schedule": "ppo_schedule"}

PPO_WARNING = (
    "loading an SB3 model unpickles code from its zip file: load only models you trained "
    "yourself (SB3 #1831)"
)


def _baseline_policies(action_mode: str) -> list[tuple[str, Any, str]]:
    """``(name, class, schedule)`` of every baseline policy that drives ``action_mode``.

    CCD and iCCD first, then the comparator policies of :mod:`baselines.policies` whose
    ``modes`` include ``action_mode`` (JT and DLS move every joint: joints mode only).
    """
    from baselines import policies

    names = ["CCDPolicy", "ICCDPolicy"]
    names += [name for name in policies.__all__ if name not in names]
    found: list[tuple[str, Any, str]] = []
    for name in names:
        cls = getattr(policies, name)
        if action_mode in getattr(cls, "modes", ()):
            found.append((name, cls, str(getattr(cls, "schedule", "ccd"))))
    return found


def _policies_markdown(rows: Sequence[Mapping[str, Any]], settings: Mapping[str, Any]) -> str:
    from baselines.evaluation.report import format_count, format_sig, markdown_table

    lines = [
        "# NLinkChain: policies on seeded episodes",
        "",
        ", ".join(f"{k} = {v}" for k, v in settings.items()),
        "",
        f"Success = error under {DEFAULT_ERROR_LIMIT:g} within the cap. Cycles are env steps "
        "(one joint moved in cyclic mode; every joint may move in joints mode); their median "
        "and 90th percentile are over the successful episodes only. Joint updates and final "
        "error are medians over all episodes.",
        "",
    ]
    body = [
        [
            str(row["policy"]),
            f"{row['successes']} / {row['episodes']} "
            f"({100.0 * row['successes'] / row['episodes']:.0f} %)",
            format_count(row["cycles_median"]),
            format_sig(row["cycles_p90"]),
            format_count(row["joint_updates_median"]),
            f"{row['final_error_median']:.4g}",
        ]
        for row in summarize_by_policy(rows)
    ]
    lines += markdown_table(
        [
            "policy",
            "success",
            "median cycles (successes)",
            "p90 cycles (successes)",
            "median joint updates",
            "median final error",
        ],
        body,
    )
    return "\n".join(lines) + "\n"


def _check_sb3_zip(path: Path) -> None:
    """Refuse a file that is not an SB3 model zip before any episode runs.

    An SB3 zip holds ``data`` (the model's settings, a JSON object) and ``policy.pth`` (the
    network's weights); without them ``PPO.load`` fails with an ``AssertionError``.

    Raises:
        ValueError: Naming the path and what is missing.
    """
    import zipfile

    what = f"PPO model {str(path)!r} is not a stable-baselines3 model zip"
    try:
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
            missing = [name for name in ("data", "policy.pth") if name not in names]
            if missing:
                raise ValueError(f"{what}: it has no {' and no '.join(missing)}")
            try:
                data = json.loads(archive.read("data").decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError):
                data = None
            if not isinstance(data, dict):
                raise ValueError(f"{what}: its 'data' is not a JSON object")
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError) as exc:
        raise ValueError(f"{what}: {exc}") from None


@dataclass(frozen=True)
class PPORun:
    """A PPO model to evaluate, and the settings its run's ``config.json`` records.

    Attributes:
        model: The ``model.zip``.
        config: The ``config.json`` beside it, or ``None`` if there is none.
        settings: The run's :data:`RUN_SETTINGS` (empty without a ``config.json``).
        features: The run's policy input (``"kinematic"`` or ``"raw"``), or ``None``.
    """

    model: Path
    config: Path | None = None
    settings: Mapping[str, Any] = field(default_factory=dict)
    features: str | None = None


class SettingsError(ValueError):
    """Settings that conflict with the PPO run, are missing, or do not apply.

    The message names each setting as :func:`run_policies` calls it (``n_links``,
    ``ppo_schedule``); :meth:`describe` names them otherwise (the CLI's flags).

    Attributes:
        kind: ``"conflict"``, ``"missing"`` or ``"unused"``.
        fields: The settings (:data:`RUN_SETTINGS` names), each with the value given and the
            run's value (``None`` where there is none).
        source: The ``config.json`` (conflicts) or the model (missing settings), or ``None``.
    """

    def __init__(
        self,
        kind: str,
        fields: Sequence[tuple[str, Any, Any]],
        source: Path | None = None,
    ) -> None:
        self.kind = kind
        self.fields = tuple(fields)
        self.source = source
        super().__init__(self.describe(_PARAMETER_NAMES))

    def describe(self, names: Mapping[str, str] | None = None) -> str:
        """The message, naming a setting ``names.get(setting, setting)``."""
        names = names or {}
        source = str(self.source) if self.source is not None else ""
        if self.kind == "conflict":
            parts = [
                f"{names.get(f, f)} {_show(given)} conflicts with the run's {f} {_show(run)}"
                for f, given, run in self.fields
            ]
            what = "it" if len(parts) == 1 else "them"
            return (
                f"{'; '.join(parts)} (in {source!r}): the model is evaluated under the "
                f"settings it was trained with; leave {what} out"
            )
        listed = ", ".join(names.get(f, f) for f, _, _ in self.fields)
        if self.kind == "missing":
            where = (
                f"the PPO model {source!r} has no {RUN_CONFIG_FILE} beside it to take them from"
                if self.source is not None
                else "they set the chain the policies run on"
            )
            verb = "is" if len(self.fields) == 1 else "are"
            return f"{listed} {verb} required: {where}"
        return (
            f"{listed} sets the PPO model's env only (the baselines use their own schedules): "
            "give a PPO model, or leave it out"
        )


def _show(value: Any) -> str:
    """A setting's value in a message: ``3``, ``10``, ``12.5``, ``'iccd'``."""
    if isinstance(value, float) and math.isfinite(value) and float(f"{value:g}") == value:
        return f"{value:g}"
    return repr(value)


def _run_config_error(config: Path, message: str) -> ValueError:
    return ValueError(f"{str(config)!r} is not the config.json of a trained run: {message}")


def _read_run_settings(config: Path) -> tuple[dict[str, Any], str | None]:
    """The :data:`RUN_SETTINGS` and ``features`` of a run's ``config.json``, checked."""
    try:
        saved = json.loads(config.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _run_config_error(config, f"it cannot be read as JSON ({exc})") from None
    if not isinstance(saved, dict) or not isinstance(saved.get("args"), dict):
        raise _run_config_error(config, "it holds no 'args' object")
    status = saved.get("status", "trained")
    if status != "trained":
        raise _run_config_error(config, f"its status is {status!r}, not 'trained'")
    args = saved["args"]
    if args.get("normalize") is True:
        raise _run_config_error(
            config,
            "the run normalised its observations (normalize true), and the model acts wrongly "
            "without its VecNormalize statistics; evaluate it with "
            "train.evaluate.evaluate_run(run_dir), which restores them",
        )
    if args.get("features") == "shared" and args.get("action_mode") == "cyclic":
        raise _run_config_error(
            config,
            "its model acts with a gain on CCD's step, not with the env's action (features "
            "'shared', cyclic mode); evaluate its exported policy with --learned-dir "
            f"{str(config.parent / 'learned')!r}",
        )
    n_links = args.get("n_links")
    if isinstance(n_links, bool) or not isinstance(n_links, int) or n_links < 1:
        raise _run_config_error(config, f"args.n_links must be an integer >= 1, got {n_links!r}")
    step = args.get("max_step_deg")
    if (
        isinstance(step, bool)
        or not isinstance(step, (int, float))
        or not math.isfinite(step)
        or step <= 0
    ):
        raise _run_config_error(config, f"args.max_step_deg must be a number > 0, got {step!r}")
    for name, choices in (("action_mode", _ACTION_MODES), ("schedule", _SCHEDULES)):
        if args.get(name) not in choices:
            raise _run_config_error(
                config, f"args.{name} must be one of {choices}, got {args.get(name)!r}"
            )
    features = args.get("features")
    settings = {
        "n_links": n_links,
        "max_step_deg": float(step),
        "action_mode": args["action_mode"],
        "schedule": args["schedule"],
    }
    return settings, features if isinstance(features, str) else None


def read_ppo_run(path: str | Path) -> PPORun:
    """The PPO model at ``path`` (a run directory or a ``model.zip``) and its run's settings.

    The settings are those of the ``config.json`` beside the model, when there is one. Nothing
    is unpickled.

    Raises:
        ValueError: If there is no model file; if a ``vecnormalize.pkl`` lies beside it (the
            zip alone would see unnormalised observations); if the file is not an SB3 model
            zip; or if the ``config.json`` beside it is not that of a trained run (unreadable,
            without valid settings, a status other than ``"trained"``, or ``normalize``).
    """
    given = Path(path)
    model = given / _MODEL_FILE if given.is_dir() else given
    if not model.is_file():
        if given.is_dir():
            raise ValueError(f"PPO run directory {str(given)!r} holds no {_MODEL_FILE}")
        raise ValueError(f"PPO model {str(given)!r} is not a file")
    if (model.parent / _VECNORM_FILE).is_file():
        # The zip alone would see unnormalised observations and be evaluated wrongly.
        raise ValueError(
            f"PPO model {str(model)!r} was trained with VecNormalize (vecnormalize.pkl beside "
            "it); evaluate it with train.evaluate.evaluate_run(run_dir), which restores the "
            "statistics"
        )
    _check_sb3_zip(model)
    config = model.parent / RUN_CONFIG_FILE
    if not config.is_file():
        return PPORun(model)
    settings, features = _read_run_settings(config)
    return PPORun(model, config, settings, features)


def resolve_settings(
    given: Mapping[str, Any],
    run: PPORun | None,
    *,
    check_missing: bool = True,
) -> dict[str, Any]:
    """The settings to evaluate under: the run's, else those ``given``, checked against each other.

    Args:
        given: :data:`RUN_SETTINGS` names to the values given, ``None`` where not given
            (``schedule`` is the PPO model's env's schedule).
        run: The PPO model (:func:`read_ppo_run`), or ``None`` for the baselines alone.
        check_missing: Whether settings that are not given and cannot be taken from the run
            raise (off for a first check before the model is loaded).

    Returns:
        Every one of :data:`RUN_SETTINGS`; without a PPO model ``action_mode`` defaults to
        ``"cyclic"`` and ``schedule`` is ``None``; in joints mode it defaults to ``"ccd"``
        (it has no effect there).

    Raises:
        SettingsError: A given setting that differs from the run's ``config.json`` (every one
            of them), settings missing, or a ``schedule`` without a PPO model.
    """
    values = {name: given.get(name) for name in RUN_SETTINGS}
    if run is not None and run.config is not None:
        conflicts = [
            (name, values[name], run.settings[name])
            for name in RUN_SETTINGS
            if values[name] is not None and values[name] != run.settings[name]
        ]
        if conflicts:
            raise SettingsError("conflict", conflicts, run.config)
        return dict(run.settings)
    if run is None:
        if values["schedule"] is not None:
            raise SettingsError("unused", [("schedule", values["schedule"], None)])
        required = ("n_links", "max_step_deg")
        values["action_mode"] = values["action_mode"] or "cyclic"
    else:
        required = ("n_links", "max_step_deg", "action_mode")
        if values["action_mode"] != "joints":
            required += ("schedule",)
        elif values["schedule"] is None:
            values["schedule"] = "ccd"
    missing = [(name, None, None) for name in required if values[name] is None]
    if missing and check_missing:
        raise SettingsError("missing", missing, None if run is None else run.model)
    return values


def check_model_spaces(model: Any, path: str | Path, n_links: int, action_mode: str) -> None:
    """Refuse a model that cannot act in the env of ``n_links`` and ``action_mode``.

    Raises:
        ValueError: If the model's observation or action shape is not that env's, naming both.
    """
    cyclic = action_mode == "cyclic"
    expected = ((task.observation_size(n_links, cyclic),), (1,) if cyclic else (n_links,))
    found = (
        getattr(model.observation_space, "shape", None),
        getattr(model.action_space, "shape", None),
    )
    if found != expected:
        raise ValueError(
            f"PPO model {str(path)!r} acts on observations of shape {found[0]} with actions of "
            f"shape {found[1]}, but n_links {n_links} in action mode {action_mode!r} gives "
            f"{expected[0]} and {expected[1]}: give the settings it was trained with"
        )


def load_learned_for(
    settings: Mapping[str, Any], directory: str | Path | None = None
) -> LearnedPolicy:
    """The learned policy of ``directory`` (the shipped one for ``None``), checked for ``settings``.

    Args:
        settings: ``n_links``, ``max_step_deg`` and ``action_mode`` of the evaluation.
        directory: An exported policy directory (:func:`baselines.learned.save_learned`), or
            ``None`` for the package's shipped policy.

    Returns:
        The policy, bound to ``settings["max_step_deg"]``.

    Raises:
        UnsupportedSettingsError: A ``ValueError`` naming the setting the policy does not
            support, what it supports and the policy's directory (the action mode first, then
            the max step, then ``n_links``).
        ValueError: If the policy's files are missing or malformed, naming the file.
    """
    from baselines.learned import LEARNED_DIR, load_learned

    folder = LEARNED_DIR if directory is None else Path(directory)
    where = f"learned policy {str(folder)!r}"
    n_links, max_step_deg = settings["n_links"], settings["max_step_deg"]
    action_mode = settings["action_mode"]
    try:
        if action_mode != "cyclic":
            # Every learned policy acts in cyclic mode (its settings file can say nothing else).
            raise UnsupportedSettingsError(
                f"the learned policy acts in 'cyclic' mode, not {action_mode!r}"
            )
        policy = load_learned(max_step_deg, folder)
        policy.check(n_links, max_step_deg, action_mode)
    except UnsupportedSettingsError as exc:
        raise UnsupportedSettingsError(f"{exc} ({where})") from None
    return policy


def _learned_note(policy: LearnedPolicy, directory: str | Path | None) -> str:
    """How ``policies.md`` describes the learned policy: its directory, schedule and network."""
    from baselines.learned import LEARNED_DIR

    settings = policy.settings
    where = f"the shipped policy {LEARNED_DIR}" if directory is None else str(directory)
    net = "x".join(str(width) for width in settings.net_arch) or "linear"
    return f"{where} (schedule {settings.schedule}, network {net} {settings.activation})"


class PoliciesRun(NamedTuple):
    """What :func:`run_policies` returns."""

    csv_path: Path
    """``policies.csv``."""
    md_path: Path
    """``policies.md``."""
    rows: list[dict[str, Any]]
    """The episode rows, policy after policy."""
    gifs: dict[str, Path]
    """The GIFs by policy name and ``"side_by_side"`` (empty without ``animate``)."""


def run_policies(
    n_links: int | None,
    max_step_deg: float | None,
    episodes: int,
    seed: int,
    *,
    action_mode: str | None = None,
    ppo: str | Path | None = None,
    ppo_schedule: str | None = None,
    out: str | Path = DEFAULT_POLICIES_OUT,
    max_cycles: int | None = None,
    animate: bool = False,
    progress: bool = False,
    learned: bool = False,
    learned_dir: str | Path | None = None,
) -> PoliciesRun:
    """Evaluate the baseline policies (and a PPO model, the learned policy) on the same episodes.

    In cyclic mode each cyclic policy runs in an env with its own schedule (CCD in a ``ccd``
    env, iCCD in an ``iccd`` env, the learned policy in its settings' schedule); the episodes
    (targets) are the same since the schedule draws nothing from the RNG. A PPO model runs in
    an env with its run's settings (in cyclic mode with the schedule it was trained with), the
    settings of every policy. The baselines run one episode at a time, the PPO model and the
    learned policy in lockstep (:func:`~baselines.evaluation.episodes.run_episodes_lockstep`).

    Every check runs before the first episode, in this order: the output path is not a file;
    the PPO model (:func:`read_ppo_run`); the settings given against its run's ``config.json``
    (:func:`resolve_settings`); the learned policy against the settings
    (:func:`load_learned_for`), when they are known before the PPO model is loaded; the model
    is loaded; settings still missing (no ``config.json``); the model's observation and action
    shapes against the settings; the learned policy, if not checked yet; the output directory
    is created and its files writable.

    Args:
        n_links: Links of the chain; ``None`` takes the PPO run's.
        max_step_deg: Max step [deg]; ``None`` takes the PPO run's.
        episodes: Episodes per policy.
        seed: Episode ``e`` resets with ``seed + e``.
        action_mode: ``"cyclic"`` or ``"joints"``; ``None`` takes the PPO run's, or
            ``"cyclic"`` without a PPO model.
        ppo: An ``nlink-train ppo`` run directory or its SB3 PPO ``.zip`` (unpickled: only a
            model you trained), or ``None``.
        ppo_schedule: Schedule of the PPO model's env in cyclic mode; ``None`` takes the run's.
        out: Output directory.
        max_cycles: Cap in env steps; ``None`` for ``10000 * n_links``.
        animate: Also write a GIF of each policy's first episode and one of them side by side
            into ``out/animations/`` (:func:`baselines.evaluation.animate.animate_policies`).
        progress: Show progress on stderr: a tqdm bar over the episodes when stderr is a
            terminal, else one line per policy's block of episodes.
        learned: Also evaluate the shipped learned policy (:mod:`baselines.learned`), named
            :data:`LEARNED_NAME`; it needs cyclic mode and an ``n_links`` and ``max_step_deg``
            it supports.
        learned_dir: Evaluate the learned policy exported into this directory instead of the
            shipped one (``cyclic_shared.json`` and ``cyclic_shared.pt``); implies ``learned``.

    Returns:
        The paths of ``policies.csv``, ``policies.md`` and the GIFs, and the rows.

    Raises:
        SettingsError: A ``ValueError``: settings that conflict with the PPO run's
            ``config.json``, are missing, or do not apply (nothing ran, nothing was written).
        UnsupportedSettingsError: A ``ValueError``: settings the learned policy does not
            support (joints mode, its ``n_links`` range, its max steps), named with the
            policy's directory (nothing ran, nothing was written).
        ValueError: On bad arguments, a PPO path that holds no model or not an SB3 model zip,
            a model that cannot act in the env of these settings, learned policy files that
            are missing or malformed, or an output directory that cannot be written (all
            before any episode).
    """
    out_dir = Path(out)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"out {str(out_dir)!r} exists and is not a directory")
    if action_mode is not None and action_mode not in _ACTION_MODES:
        raise ValueError(f"action_mode must be 'joints' or 'cyclic', got {action_mode!r}")
    if ppo_schedule is not None and ppo_schedule not in _SCHEDULES:
        raise ValueError(f"ppo_schedule must be 'ccd' or 'iccd', got {ppo_schedule!r}")
    given = {
        "n_links": n_links,
        "max_step_deg": max_step_deg,
        "action_mode": action_mode,
        "schedule": ppo_schedule,
    }
    learned = learned or learned_dir is not None
    run = None if ppo is None else read_ppo_run(ppo)
    # Conflicts with the run are refused before the model is unpickled.
    settings = resolve_settings(given, run, check_missing=run is None)
    learned_policy = None
    if learned and all(settings[k] is not None for k in ("n_links", "max_step_deg", "action_mode")):
        # Known already (no PPO model, or its config.json): checked before any unpickling.
        learned_policy = load_learned_for(settings, learned_dir)
    model = None
    if run is not None:
        warnings.warn(PPO_WARNING, stacklevel=2)
        from stable_baselines3 import PPO

        try:
            model = PPO.load(str(run.model), device="cpu")
        except Exception as exc:  # SB3 asserts on a zip it cannot use
            raise ValueError(f"PPO model {str(run.model)!r} could not be loaded: {exc!r}") from None
        settings = resolve_settings(given, run)
        check_model_spaces(model, run.model, settings["n_links"], settings["action_mode"])
    if learned and learned_policy is None:
        learned_policy = load_learned_for(settings, learned_dir)
    n_links, max_step_deg = settings["n_links"], settings["max_step_deg"]
    action_mode = settings["action_mode"]
    names = [name for name, _, _ in _baseline_policies(action_mode)]
    names += [LEARNED_NAME] if learned_policy is not None else []
    names += ["PPO"] if model is not None else []
    gif_files: list[str] = []
    if animate:
        from baselines.evaluation.animate import SIDE_BY_SIDE, gif_name

        gif_files = [f"{ANIMATION_DIR}/{gif_name(name)}" for name in [*names, SIDE_BY_SIDE]]
    # The output is checked (created and written to) before the episodes, not after them.
    from baselines.evaluation.runner import prepare_output_dir

    prepare_output_dir(
        out_dir,
        files=("policies.csv", "policies.md", *gif_files),
        directories=(ANIMATION_DIR,) if animate else (),
    )
    base_kwargs = {"n_links": n_links, "max_step_deg": max_step_deg, "action_mode": action_mode}
    cyclic = action_mode == "cyclic"
    rows: list[dict[str, Any]] = []
    runs: list[tuple[str, Any, dict[str, Any]]] = []
    # (name, policy, env kwargs, lockstep): the baselines read the env's exact state, one
    # episode at a time; the network policies act on batches of observations.
    blocks: list[tuple[str, Any, dict[str, Any], bool]] = []
    for name, factory, schedule in _baseline_policies(action_mode):
        # The schedule only means something in cyclic mode (the env warns otherwise).
        kwargs = dict(base_kwargs, schedule=schedule) if cyclic else base_kwargs
        blocks.append((name, factory, kwargs, False))
    if learned_policy is not None:  # cyclic mode only (load_learned_for)
        kwargs = dict(base_kwargs, schedule=learned_policy.settings.schedule)
        blocks.append((LEARNED_NAME, learned_policy, kwargs, True))
    if model is not None:
        kwargs = dict(base_kwargs, schedule=settings["schedule"]) if cyclic else base_kwargs
        blocks.append(("PPO", model, kwargs, True))
    shown = _Progress(progress, len(blocks), episodes)
    try:
        for name, policy, kwargs, lockstep in blocks:
            start = time.perf_counter()
            runner = run_episodes_lockstep if lockstep else run_episodes
            block = runner(
                policy, kwargs, episodes, seed, max_cycles, name=name, observer=shown.observer
            )
            shown.block_done(name, block, time.perf_counter() - start)
            rows += block
            runs.append((name, policy, kwargs))
    finally:
        shown.close()
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "policies.csv"
    with csv_path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=EPISODE_COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row[k] for k in EPISODE_COLUMNS})
    report_settings = {
        "n_links": n_links,
        "max step": f"{max_step_deg:g}°",
        "action mode": action_mode,
        "episodes": episodes,
        "seeds": f"{seed}..{seed + episodes - 1}",
        "cap": rows[0]["max_cycles"] if rows else max_cycles,
    }
    if learned_policy is not None:
        report_settings[LEARNED_NAME] = _learned_note(learned_policy, learned_dir)
    if run is not None:
        report_settings["PPO"] = _ppo_note(run, settings)
    md_path = out_dir / "policies.md"
    md_path.write_text(_policies_markdown(rows, report_settings), encoding="utf-8")
    gifs: dict[str, Path] = {}
    if animate:
        from baselines.evaluation.animate import animate_policies

        # The first episode of each policy: the same reset seed, hence the same target.
        first = {row["policy"]: int(row["cycles"]) for row in rows if row["episode"] == 0}
        gifs = animate_policies(
            runs,
            seed,
            max_cycles,
            out_dir / ANIMATION_DIR,
            lengths=[first[name] for name, _, _ in runs],
        )
    return PoliciesRun(csv_path, md_path, rows, gifs)


class _Progress:
    """The progress of :func:`run_policies` on stderr: a bar on a terminal, else a line a block.

    The bar counts episodes (through the observer of ``run_episodes`` and
    ``run_episodes_lockstep``); the lines name each policy as its block of episodes finishes.
    """

    def __init__(self, enabled: bool, blocks: int, episodes: int) -> None:
        self.enabled = enabled
        self.blocks = blocks
        self.done = 0
        self.bar: Any = None
        if enabled and _stderr_is_terminal():
            from tqdm import tqdm

            self.bar = tqdm(
                total=blocks * episodes,
                desc="nlink-eval policies",
                unit="episode",
                mininterval=0.5,
                file=sys.stderr,
            )

    @property
    def observer(self) -> Any:
        """The episode runners' observer that counts finished episodes; ``None`` without a bar."""
        if self.bar is None:
            return None
        bar = self.bar

        def observe(episode: int, step: int, env: Any, info: Any, done: bool) -> None:
            if done:
                bar.update(1)

        return observe

    def block_done(self, name: str, rows: Sequence[Mapping[str, Any]], seconds: float) -> None:
        """Report one policy's finished block of episodes."""
        self.done += 1
        if self.bar is not None:
            self.bar.set_postfix_str(f"{name} done", refresh=False)
        elif self.enabled:
            reached = sum(1 for row in rows if row["success"])
            print(
                f"nlink-eval policies: [{self.done}/{self.blocks}] {name}: {reached} / "
                f"{len(rows)} episodes reached in {seconds:.1f} s",
                file=sys.stderr,
                flush=True,
            )

    def close(self) -> None:
        """Close the bar, if any."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _stderr_is_terminal() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # replaced or closed stderr
        return False


def _ppo_note(run: PPORun, settings: Mapping[str, Any]) -> str:
    """How ``policies.md`` describes the PPO model: its path and where its settings came from."""
    source = f"settings from {run.config}" if run.config is not None else "settings as given"
    extra = [f"schedule {settings['schedule']}"] if settings["action_mode"] == "cyclic" else []
    if run.features is not None:
        extra.append(f"features {run.features}")
    return f"{run.model} ({', '.join([source, *extra])})"
