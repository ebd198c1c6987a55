"""``nlink-eval policies``: baseline policies (and network policies) on the same seeded episodes.

The episodes, their rows and the summary are those of :mod:`baselines.evaluation.episodes`; this
module checks the inputs and picks the policies; :mod:`baselines.evaluation.policy_output` streams
the rows to ``policies.csv`` as the episodes end and formats ``policies.md`` (and, with
``animate``, :mod:`baselines.evaluation.animate` writes the GIFs). The baseline policies run one
episode at a time (:func:`~baselines.evaluation.episodes.run_episodes`: they read the env's exact
state); the network policies (a PPO model, the learned policy) run the episodes in lockstep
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

import math
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from baselines.evaluation.episode_split import resolve_episodes
from baselines.evaluation.episodes import (
    EPISODES,
    check_env_settings,
    run_episodes,
    run_episodes_lockstep,
)
from baselines.evaluation.lock import output_lock, prepare_output_dir, refuse_symlink_loop
from baselines.evaluation.paired import paired_by_policy
from baselines.evaluation.paper_outcome import PaperInterrupted
from baselines.evaluation.policy_output import RowStream, policies_markdown
from baselines.evaluation.ppo_run import (
    RUN_CONFIG_FILE,
    RUN_SETTINGS,
    PPOPolicy,
    PPORun,
    check_model_spaces,
    load_model,
    read_ppo_run,
)
from baselines.evaluation.table import write_atomic
from baselines.learned import UnsupportedSettingsError
from chain_env.constants import DEFAULT_ERROR_LIMIT

if TYPE_CHECKING:
    from baselines.learned import LearnedPolicy

__all__ = [
    "ANIMATION_DIR",
    "DEFAULT_POLICIES_OUT",
    "LEARNED_NAME",
    "MAX_EPISODES",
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
CCD_NAME = "CCDPolicy"
"""The ``policy`` column of CCD's rows: every policy's paired statistics are against them."""
LEARNED_NAME = "Learned"
"""The ``policy`` column of the learned policy's rows."""
ANIMATION_DIR = "animations"
"""Subdirectory of the output that ``animate`` writes its GIFs into."""
MAX_EPISODES = 1_000_000
"""Most episodes per policy (``episodes``): the rows are streamed to ``policies.csv`` and the
summary keeps three numbers an episode, so memory is bounded; this bounds the time and the file
(about 150 bytes a row)."""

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
            the max step, then ``n_links``, then an ``error_limit`` that is not the env's).
        ValueError: If the policy's files are missing or malformed, naming the file, or the
            directory is a symlink loop.
    """
    from baselines.learned import LEARNED_DIR, load_learned

    folder = LEARNED_DIR if directory is None else Path(directory)
    refuse_symlink_loop(folder, "learned policy directory")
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
        _check_error_limit(policy.settings.error_limit)
    except UnsupportedSettingsError as exc:
        raise UnsupportedSettingsError(f"{exc} ({where})") from None
    return policy


def _check_error_limit(limit: object) -> None:
    """Refuse a policy whose features are scaled by another error limit than the env's.

    The env of ``nlink-eval policies`` ends an episode at :data:`DEFAULT_ERROR_LIMIT`; a policy
    scaled for another one (a typo, ``-1``, ``0``, NaN) would act on wrongly scaled features.
    """
    number = isinstance(limit, (int, float)) and not isinstance(limit, bool)
    if not number or not math.isclose(float(limit), DEFAULT_ERROR_LIMIT):  # type: ignore[arg-type]
        raise UnsupportedSettingsError(
            f"the learned policy is scaled for error_limit {limit!r}, the env's is "
            f"{DEFAULT_ERROR_LIMIT!r}"
        )


def _learned_note(policy: LearnedPolicy, directory: str | Path | None) -> str:
    """How ``policies.md`` describes the learned policy: its directory, schedule and network."""
    from baselines.learned import LEARNED_DIR

    settings = policy.settings
    where = f"the shipped policy {LEARNED_DIR}" if directory is None else str(directory)
    net = "x".join(str(width) for width in settings.net_arch) or "linear"
    return f"{where} (schedule {settings.schedule}, network {net} {settings.activation})"


class PoliciesRun(NamedTuple):
    """What :func:`run_policies` returns (the rows are in ``policies.csv``, not kept)."""

    csv_path: Path
    """``policies.csv``."""
    md_path: Path
    """``policies.md``."""
    episodes: int
    """The episode rows written to ``policies.csv``, every policy's."""
    summaries: list[dict[str, Any]]
    """One summary row per policy, in run order
    (:data:`~baselines.evaluation.episodes.SUMMARY_COLUMNS`, ``split``, ``first_seed``, then
    :data:`~baselines.evaluation.paired.PAIRED_COLUMNS`)."""
    gifs: dict[str, Path]
    """The GIFs by policy name and ``"side_by_side"`` (empty without ``animate``)."""


def run_policies(
    n_links: int | None,
    max_step_deg: float | None,
    episodes: int | None = None,
    seed: int | None = None,
    *,
    split: str | None = None,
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

    The episodes are those of the ``test`` split by default (:mod:`chain_env.splits`;
    :func:`~baselines.evaluation.episode_split.resolve_episodes`): ``split`` names the split,
    ``episodes`` their number (default the split's: 300 test, 100 validation episodes), and a
    ``seed`` overrides the split's first seed (its range is then labelled by the split that
    holds it, else ``custom``). Every summary, row and ``policies.md`` names the split and the
    first seed. Each policy's summary also holds its paired statistics against CCD on the same
    episodes (:mod:`baselines.evaluation.paired`; ``nan`` in joints mode, which has no CCD).

    Every check runs before the first episode, in this order: the output path is not a file
    (nor a symlink loop); ``split``, ``episodes`` (at most :data:`MAX_EPISODES`) and ``seed``;
    the PPO model (:func:`read_ppo_run`); the settings given against its run's ``config.json``
    (:func:`resolve_settings`); the learned policy against the settings
    (:func:`load_learned_for`), when they are known before the PPO model is loaded; the model
    is loaded; settings still missing (no ``config.json``); the model's observation and action
    shapes against the settings; the learned policy, if not checked yet; each policy's env
    settings (the env's own checks, ``max_cycles`` among them); the output directory is created
    and its files writable.

    Under the output directory's lock, ``policies.csv`` is started (its header), and each row
    is appended whole as its episode ends, policy after policy in episode order (as a run that
    kept them would write them); no row is kept in memory. Ctrl-C, or a write that fails (a full
    disk), leaves the file with the whole rows of the finished episodes. ``policies.md`` and the
    GIFs are then written atomically (each whole, or the old file left).

    Args:
        n_links: Links of the chain; ``None`` takes the PPO run's.
        max_step_deg: Max step [deg]; ``None`` takes the PPO run's.
        episodes: Episodes per policy, 1..:data:`MAX_EPISODES`; ``None``: the split's default.
        seed: Episode ``e`` resets with ``seed + e``, >= 0; ``None``: the split's first seed.
        split: ``"validation"`` or ``"test"``; ``None``: ``"test"``.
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
            terminal, else a line per tenth of the episodes and one per policy's block.
        learned: Also evaluate the shipped learned policy (:mod:`baselines.learned`), named
            :data:`LEARNED_NAME`; it needs cyclic mode and an ``n_links`` and ``max_step_deg``
            it supports.
        learned_dir: Evaluate the learned policy exported into this directory instead of the
            shipped one (``cyclic_shared.json`` and ``cyclic_shared.pt``); implies ``learned``.

    Returns:
        The paths of ``policies.csv``, ``policies.md`` and the GIFs, the rows written and each
        policy's summary.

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
        OutputBusyError: If another run holds the output directory's lock.
        PaperInterrupted: A ``KeyboardInterrupt`` on Ctrl-C once ``policies.csv`` is started,
            counting the rows written (``unit`` episode).
        OSError: A write that failed (a full disk); ``policies.csv`` holds whole rows.
    """
    out_dir = Path(out)
    refuse_symlink_loop(out_dir, "out")
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"out {str(out_dir)!r} exists and is not a directory")
    chosen = resolve_episodes(split, episodes, seed, maximum=MAX_EPISODES)
    episodes, seed = chosen.episodes, chosen.seed
    if action_mode is not None and action_mode not in ("joints", "cyclic"):
        raise ValueError(f"action_mode must be 'joints' or 'cyclic', got {action_mode!r}")
    if ppo_schedule is not None and ppo_schedule not in ("ccd", "iccd"):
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
        model = load_model(run.model, run.algo)
        settings = resolve_settings(given, run)
        if run.goal:  # dict observations, cut from the single env's by PPOPolicy
            model = PPOPolicy(model, env_kwargs=settings)
        else:
            check_model_spaces(model, run.model, settings["n_links"], settings["action_mode"])
    if learned and learned_policy is None:
        learned_policy = load_learned_for(settings, learned_dir)
    n_links, max_step_deg = settings["n_links"], settings["max_step_deg"]
    action_mode = settings["action_mode"]
    base_kwargs = {"n_links": n_links, "max_step_deg": max_step_deg, "action_mode": action_mode}
    cyclic = action_mode == "cyclic"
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
        blocks.append((run.algo.upper(), model, kwargs, True))
    for _, _, kwargs, _ in blocks:  # the env's own checks (max_cycles), before any file
        check_env_settings(kwargs, max_cycles)
    gif_files: list[str] = []
    if animate:
        from baselines.evaluation.animate import SIDE_BY_SIDE, gif_name

        names = [name for name, _, _, _ in blocks]
        gif_files = [f"{ANIMATION_DIR}/{gif_name(name)}" for name in [*names, SIDE_BY_SIDE]]
    # The output is checked (created and written to) before the episodes, not after them.
    prepare_output_dir(
        out_dir,
        files=("policies.csv", "policies.md", *gif_files),
        directories=(ANIMATION_DIR,) if animate else (),
    )
    csv_path, md_path = out_dir / "policies.csv", out_dir / "policies.md"
    # One writer per directory: a second run on the same out would overwrite this one's files.
    with output_lock(out_dir):
        EPISODES.write(csv_path)  # the header; each row is appended as its episode ends
        stream = RowStream(csv_path, len(blocks), episodes, progress)
        try:
            with stream:
                for name, policy, kwargs, lockstep in blocks:
                    runner = run_episodes_lockstep if lockstep else run_episodes
                    stream.run(name, runner, policy, kwargs, episodes, seed, max_cycles)
            capped = {name: tally.capped for name, tally in stream.tallies.items()}
            paired = paired_by_policy(capped, reference=CCD_NAME)
            summaries = [
                {**tally.summary(), "split": chosen.split, "first_seed": seed, **paired[name]}
                for name, tally in stream.tallies.items()
            ]
            report_settings = {
                "n_links": n_links,
                "max step": f"{max_step_deg:g}°",
                "action mode": action_mode,
                "split": chosen.split,
                "episodes": episodes,
                "seeds": f"{seed}..{seed + episodes - 1}",
                "cap": summaries[0]["max_cycles"] if summaries else max_cycles,
            }
            if learned_policy is not None:
                report_settings[LEARNED_NAME] = _learned_note(learned_policy, learned_dir)
            if run is not None:
                report_settings[run.algo.upper()] = _ppo_note(run, settings)
            write_atomic(md_path, policies_markdown(summaries, report_settings))
            gifs: dict[str, Path] = {}
            if animate:
                from baselines.evaluation.animate import animate_policies

                # The first episode of each policy: the same reset seed, hence the same target.
                runs = [(name, policy, kwargs) for name, policy, kwargs, _ in blocks]
                gifs = animate_policies(
                    runs,
                    seed,
                    max_cycles,
                    out_dir / ANIMATION_DIR,
                    lengths=[stream.first_cycles[name] for name, _, _ in runs],
                )
        except KeyboardInterrupt:
            raise PaperInterrupted(csv_path, stream.written, stream.written, "episode") from None
    return PoliciesRun(csv_path, md_path, stream.written, summaries, gifs)


def _ppo_note(run: PPORun, settings: Mapping[str, Any]) -> str:
    """How ``policies.md`` describes the PPO model: its path and where its settings came from."""
    source = f"settings from {run.config}" if run.config is not None else "settings as given"
    extra = [f"schedule {settings['schedule']}"] if settings["action_mode"] == "cyclic" else []
    if run.features is not None:
        extra.append(f"features {run.features}")
    return f"{run.model} ({', '.join([source, *extra])})"
