"""The leaderboard of a sweep: each algorithm over seeds with rliable's IQM and bootstrap CIs.

:func:`leaderboard_rows` turns the rows of a sweep's ``runs.csv`` (one per run,
:data:`train.sweep.RUN_COLUMNS`) into one row per task ``(env_id, n_links, max_step_deg)``,
policy and action mode:

* **each algorithm** (``PPO``, ``A2C``, ``SAC``, ``TD3``: :func:`policy_name` of the runs'
  ``algo``; one row per action mode): the runs' ``success_rate`` (fraction of the evaluation
  episodes reached) and ``cycles_median`` (each run's median cycles over its successful
  episodes), aggregated over the seeds with the interquartile mean and its 95 %
  stratified-bootstrap confidence interval (:func:`train.iqm.iqm_interval`, rliable). A run
  without a successful episode has no median cycles: it counts in the success, not in the
  cycles (``cycles_runs``). The runs' paired statistics against CCD on the same episodes
  (``runs.csv``'s ``median_ratio``, ``share_won``, from :mod:`baselines.evaluation.paired`)
  and their 90th percentile of the cycles with unreached episodes at the cap get the same IQM
  and interval (``ratio_*``, ``won_*``, ``p90_*``; empty where the runs have none, as joints
  mode pairs with no CCD).
* **CCD** and **iCCD** (cyclic mode): exact, from the same evaluation episodes (each run's
  evaluation runs them, :mod:`train.evaluate`; every run of one task, whatever its
  algorithm, gives the same numbers), so without seeds or interval; CCD's ratio is 1 and its
  share won 0.
* **all** (``env_id``, ``n_links`` ``"all"``): an algorithm's success over every task of one
  action mode, the bootstrap stratified by task (runs resampled within each task), when the
  mode has two tasks or more. Cycles are not pooled across chain lengths.

A sweep over ``NLinkChain-v0`` has one task per ``(n_links, max_step_deg)``; a sweep over suite
ids one per id. :func:`write_leaderboard` writes ``leaderboard.csv``
(:data:`LEADERBOARD_COLUMNS`), ``leaderboard.md`` and ``performance_profile.png``: rliable's
performance profile of the runs' success rates (the fraction of runs whose success exceeds
each threshold, with 95 % bootstrap bands), drawn on a bare matplotlib ``Figure`` (the Agg
canvas, no display). rliable is the optional ``stats`` extra (:mod:`train.iqm`).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from baselines.evaluation.table import write_atomic
from train.algos import policy_label
from train.iqm import (
    BOOTSTRAP_REPS,
    BOOTSTRAP_SEED,
    CONFIDENCE,
    global_rng,
    iqm_interval,
    require_rliable,
)

__all__ = [
    "LEADERBOARD_COLUMNS",
    "LEADERBOARD_CSV",
    "LEADERBOARD_MD",
    "PROFILE_PNG",
    "Leaderboard",
    "leaderboard_markdown",
    "leaderboard_rows",
    "runs_episodes",
    "write_leaderboard",
    "write_profile",
]

LEADERBOARD_CSV = "leaderboard.csv"
LEADERBOARD_MD = "leaderboard.md"
PROFILE_PNG = "performance_profile.png"

LEADERBOARD_COLUMNS: tuple[str, ...] = (
    "env_id",
    "n_links",
    "max_step_deg",
    "policy",
    "action_mode",
    "runs",
    "success_iqm",
    "success_ci_low",
    "success_ci_high",
    "cycles_runs",
    "cycles_iqm",
    "cycles_ci_low",
    "cycles_ci_high",
    "updates_iqm",
    "updates_ci_low",
    "updates_ci_high",
    "ratio_iqm",
    "ratio_ci_low",
    "ratio_ci_high",
    "won_iqm",
    "won_ci_low",
    "won_ci_high",
    "p90_iqm",
    "p90_ci_low",
    "p90_ci_high",
)
"""The columns of ``leaderboard.csv``; the interval and run counts are empty for CCD / iCCD."""
_PAIRED = (
    ("updates", "joint_updates_median"),
    ("ratio", "median_ratio"),
    ("won", "share_won"),
    ("p90", "cycles_p90_capped"),
)
"""The leaderboard's other metrics (the joint updates, then the paired ones) and the
``runs.csv`` column each aggregates."""

_BASELINES = (("CCD", "ccd"), ("iCCD", "iccd"))
_PALETTE = ("#0072B2", "#E69F00", "#56B4E9", "#D55E00", "#F0E442", "#000000", "#999999")
"""Okabe-Ito, distinct for colour-blind readers: the learned curves' colours in turn."""
_BASELINE_COLORS = {"CCD": "#009E73", "iCCD": "#CC79A7"}
_MODES = ("joints", "cyclic")
_DEFAULT_ENV_ID = "NLinkChain-v0"

Task = tuple[str, int, float]
"""``(env_id, n_links, max_step_deg)``: the runs of one task share their episodes."""


def _finite(value: Any) -> float | None:
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def _empty_row(task: Task | tuple[str, str, str], policy: str, mode: str) -> dict[str, Any]:
    row: dict[str, Any] = dict.fromkeys(LEADERBOARD_COLUMNS, "")
    env_id, n_links, step = task
    row.update(env_id=env_id, n_links=n_links, max_step_deg=step, policy=policy, action_mode=mode)
    return row


def _learned_row(
    task: Task, algo: str, mode: str, runs: Sequence[Mapping[str, Any]], reps: int, seed: int
) -> dict[str, Any]:
    row = _empty_row(task, policy_label(algo), mode)
    success = [float(r["success_rate"]) for r in runs]
    row["runs"] = len(success)
    row["success_iqm"], row["success_ci_low"], row["success_ci_high"] = iqm_interval(
        success, reps=reps, seed=seed
    )
    cycles = [c for c in (_finite(r["cycles_median"]) for r in runs) if c is not None]
    row["cycles_runs"] = len(cycles)
    if cycles:
        row["cycles_iqm"], row["cycles_ci_low"], row["cycles_ci_high"] = iqm_interval(
            cycles, reps=reps, seed=seed
        )
    else:
        row["cycles_iqm"] = row["cycles_ci_low"] = row["cycles_ci_high"] = math.nan
    for metric, column in _PAIRED:
        values = [v for v in (_finite(r.get(column)) for r in runs) if v is not None]
        if values:
            row[f"{metric}_iqm"], row[f"{metric}_ci_low"], row[f"{metric}_ci_high"] = iqm_interval(
                values, reps=reps, seed=seed
            )
    return row


def _baseline_rows(task: Task, runs: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    env_id, n_links, step = task
    for policy, prefix in _BASELINES:
        values = {
            (float(r[f"{prefix}_success_rate"]), repr(float(r[f"{prefix}_cycles_median"])))
            for r in runs
        }
        if len(values) != 1:
            raise ValueError(
                f"the {policy} results of the runs of n_links={n_links}, max_step_deg={step} "
                f"({env_id}) differ ({sorted(values)}): their evaluation settings "
                "differ, or some were evaluated by an nlink-train that ran CCD and iCCD "
                "through env episodes (`nlink-train evaluate RUN_DIR ...` evaluates them again)"
            )
        success, cycles = next(iter(values))
        row = _empty_row(task, policy, "cyclic")
        row["success_iqm"] = success
        row["cycles_iqm"] = float(cycles)
        if policy == "CCD":  # paired with itself; its tail from the same episodes
            p90 = _finite(runs[0].get("ccd_cycles_p90_capped"))
            row.update(ratio_iqm=1.0, won_iqm=0.0, p90_iqm="" if p90 is None else p90)
        rows.append(row)
    return rows


def _task_of(run: Mapping[str, Any]) -> Task:
    return (run["env_id"], run["n_links"], run["max_step_deg"])


def _task_matrix(
    runs: Sequence[Mapping[str, Any]], tasks: Sequence[Task], column: str
) -> np.ndarray:
    """``(seeds, tasks)`` of ``column``, over the seeds that every task has."""
    by_task: dict[Task, dict[Any, float]] = {task: {} for task in tasks}
    for r in runs:
        by_task[_task_of(r)][r["seed"]] = float(r[column])
    seeds = sorted(set.intersection(*(set(v) for v in by_task.values())))
    return np.array([[by_task[task][s] for task in tasks] for s in seeds], dtype=float)


def _typed(runs: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The runs with numbers as numbers, each with its ``env_id`` and ``algo``.

    A run that lacks them (a ``runs.csv`` from before) is of ``NLinkChain-v0`` and PPO.
    """
    typed = [
        dict(
            r,
            env_id=str(r.get("env_id") or _DEFAULT_ENV_ID),
            algo=str(r.get("algo") or "ppo"),
            n_links=int(r["n_links"]),
            max_step_deg=float(r["max_step_deg"]),
            seed=int(r["seed"]),
        )
        for r in runs
    ]
    for r in typed:
        if r["action_mode"] not in _MODES:
            raise ValueError(f"action_mode must be one of {_MODES}, got {r['action_mode']!r}")
    return typed


def _tasks(runs: Sequence[Mapping[str, Any]]) -> list[Task]:
    """The runs' tasks by chain length, max step, then env id."""
    return sorted({_task_of(r) for r in runs}, key=lambda t: (t[1], t[2], t[0]))


def leaderboard_rows(
    runs: Sequence[Mapping[str, Any]],
    *,
    reps: int = BOOTSTRAP_REPS,
    seed: int = BOOTSTRAP_SEED,
) -> list[dict[str, Any]]:
    """The leaderboard of the runs of a sweep (module docstring), in a fixed order.

    Args:
        runs: Rows of ``runs.csv`` with at least ``n_links``, ``max_step_deg``,
            ``action_mode``, ``seed``, ``success_rate``, ``cycles_median`` and
            ``ccd_success_rate``, ``ccd_cycles_median``, ``iccd_success_rate``,
            ``iccd_cycles_median`` (numbers or their text); ``env_id`` and ``algo`` where
            given (else ``NLinkChain-v0`` and PPO).
        reps: Bootstrap resamples of every interval.
        seed: Seed of each bootstrap.

    Returns:
        One group per task ``(env_id, n_links, max_step_deg)`` (by chain length, max step,
        env id): each algorithm (in the runs' order) per action mode (joints, then cyclic),
        CCD, iCCD; then the ``"all"`` rows. Columns :data:`LEADERBOARD_COLUMNS`.

    Raises:
        ValueError: On no runs, an unknown action mode, or CCD / iCCD numbers that differ
            between the runs of one task.
    """
    if not runs:
        raise ValueError("the leaderboard needs at least one run")
    typed = _typed(runs)
    algos = list(dict.fromkeys(r["algo"] for r in typed))
    rows: list[dict[str, Any]] = []
    for task in _tasks(typed):
        here = [r for r in typed if _task_of(r) == task]
        for algo in algos:
            for mode in _MODES:
                of_mode = [r for r in here if (r["algo"], r["action_mode"]) == (algo, mode)]
                if of_mode:
                    rows.append(_learned_row(task, algo, mode, of_mode, reps, seed))
        rows += _baseline_rows(task, here)
    for algo in algos:
        for mode in _MODES:
            of_mode = [r for r in typed if (r["algo"], r["action_mode"]) == (algo, mode)]
            mode_tasks = _tasks(of_mode)
            if len(mode_tasks) < 2:
                continue
            matrix = _task_matrix(of_mode, mode_tasks, "success_rate")
            if matrix.size == 0:
                continue
            row = _empty_row(("all", "all", "all"), policy_label(algo), mode)
            row["runs"] = matrix.size
            row["success_iqm"], row["success_ci_low"], row["success_ci_high"] = iqm_interval(
                matrix, reps=reps, seed=seed
            )
            rows.append(row)
    return rows


@dataclass(frozen=True)
class Leaderboard:
    """What :func:`write_leaderboard` wrote.

    Attributes:
        rows: The rows (:func:`leaderboard_rows`).
        csv_path: ``leaderboard.csv``.
        md_path: ``leaderboard.md``.
        figure: ``performance_profile.png``.
    """

    rows: list[dict[str, Any]]
    csv_path: Path
    md_path: Path
    figure: Path


def _csv_value(value: Any) -> str:
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _percent(value: Any) -> str:
    return f"{100 * value:.0f} %" if _finite(value) is not None else "-"


def _count(value: Any) -> str:
    number = _finite(value)
    if number is None:
        return "-"
    return f"{number:.0f}" if abs(number) >= 10 else f"{number:.3g}"


def _interval(row: Mapping[str, Any], metric: str, show: Any) -> str:
    point = row[f"{metric}_iqm"]
    if _finite(point) is None:
        return "-"
    low, high = row[f"{metric}_ci_low"], row[f"{metric}_ci_high"]
    if low == "" or _finite(low) is None:
        return f"{show(point)} (exact)"
    return f"{show(point)} [{show(low)}, {show(high)}]"


def _ratio(value: Any) -> str:
    return f"{float(value):.3g}"


def _episodes_line(episodes: Sequence[tuple[Any, Any, Any]]) -> str:
    """Which episodes the runs were evaluated on (``runs.csv``'s split, first seed, count)."""
    if not episodes:
        return "Episodes: not recorded in these runs."
    listed = "; ".join(
        f"{count} episodes of the {split} split from seed {first}"
        for split, first, count in episodes
    )
    return f"Episodes of every number: {listed} (docs/semantics.md, 'Evaluation protocol')."


def runs_episodes(runs: Sequence[Mapping[str, Any]]) -> list[tuple[Any, Any, Any]]:
    """The distinct ``(split, eval_seed, eval_episodes)`` of the runs, in order of appearance."""
    found = [
        (r["split"], r["eval_seed"], r["eval_episodes"])
        for r in runs
        if all(k in r for k in ("split", "eval_seed", "eval_episodes"))
    ]
    return list(dict.fromkeys(found))


def leaderboard_markdown(
    rows: Sequence[Mapping[str, Any]],
    *,
    reps: int = BOOTSTRAP_REPS,
    seed: int = BOOTSTRAP_SEED,
    rows_episodes: Sequence[tuple[Any, Any, Any]] = (),
) -> str:
    """``leaderboard.md``: the rows as a Markdown table with what they mean.

    ``rows_episodes``: the runs' episodes (:func:`runs_episodes`), named in a line.
    """
    lines = [
        "# NLinkChain sweep: leaderboard",
        "",
        "Each algorithm (PPO, A2C, SAC, TD3: the runs' own): interquartile mean (IQM) over "
        f"the runs (seeds) with its {100 * CONFIDENCE:.0f} % stratified-bootstrap confidence "
        f"interval (rliable, {reps} resamples, bootstrap seed {seed}). Success: the fraction of "
        "a run's evaluation episodes reached (error < 0.01 within the cap); cycles: a run's "
        "median cycles over its successful episodes (runs without one are left out of the "
        "cycles: 'cycle runs'). CCD and iCCD: exact, in cyclic mode on the same evaluation "
        "episodes. Rows 'all': an algorithm's success over every task of the mode, the "
        "bootstrap stratified by task. A joints-mode step moves every joint: compare its joint "
        "updates (a run's median over all its episodes, unreached ones at the cap; a CCD or "
        "iCCD cycle is one joint update), not its cycles, with the cyclic methods. Ratio: a run's "
        "median over the episodes of its cycles / CCD's on the same episode; won: its share of "
        "episodes needing strictly fewer cycles than CCD; p90 (all): its 90th percentile of "
        "the cycles with unreached episodes at the cap (baselines.evaluation.paired).",
        "",
        _episodes_line(rows_episodes),
        "",
        "| env | n | max step | policy | mode | runs | success IQM [95 % CI] | cycle runs "
        "| median cycles IQM [95 % CI] | median joint updates (all) IQM [95 % CI] "
        "| ratio to CCD IQM [95 % CI] | won vs CCD IQM [95 % CI] "
        "| p90 cycles (all) IQM [95 % CI] |",
        "|---|---:|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        step = row["max_step_deg"]
        step_text = f"{step:g}°" if isinstance(step, float) else str(step)
        cycles = "-" if row["n_links"] == "all" else _interval(row, "cycles", _count)
        lines.append(
            f"| {row['env_id']} | {row['n_links']} | {step_text} | {row['policy']} "
            f"| {row['action_mode']} | {row['runs'] if row['runs'] != '' else '-'} "
            f"| {_interval(row, 'success', _percent)} "
            f"| {row['cycles_runs'] if row['cycles_runs'] != '' else '-'} | {cycles} "
            f"| {_interval(row, 'updates', _count)} "
            f"| {_interval(row, 'ratio', _ratio)} | {_interval(row, 'won', _percent)} "
            f"| {_interval(row, 'p90', _count)} |"
        )
    return "\n".join(lines) + "\n"


def _profile_scores(runs: Sequence[Mapping[str, Any]]) -> dict[str, np.ndarray]:
    """The profile's score dict for rliable: ``(runs, tasks)`` success rates per policy.

    A learned policy is an algorithm in one action mode (``"PPO (joints)"``).
    """
    typed = _typed(runs)
    scores: dict[str, np.ndarray] = {}
    for algo in dict.fromkeys(r["algo"] for r in typed):
        for mode in _MODES:
            of_mode = [r for r in typed if (r["algo"], r["action_mode"]) == (algo, mode)]
            if of_mode:
                matrix = _task_matrix(of_mode, _tasks(of_mode), "success_rate")
                if matrix.size:
                    scores[f"{policy_label(algo)} ({mode})"] = matrix
    tasks = _tasks(typed)
    for policy, prefix in _BASELINES:
        first: dict[Task, float] = {}
        for r in typed:
            first.setdefault(_task_of(r), float(r[f"{prefix}_success_rate"]))
        scores[policy] = np.array([[first[task] for task in tasks]], dtype=float)
    return scores


def _score_distribution(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """The run-score distribution of rliable, vectorised: the fraction of scores above each tau."""
    flat = np.asarray(scores, dtype=float).reshape(-1)
    return np.mean(flat[None, :] > np.asarray(taus, dtype=float)[:, None], axis=1)


def _profile_colors(keys: Sequence[str]) -> dict[str, str]:
    """A colour per policy: CCD's and iCCD's fixed, the learned ones in turn."""
    learned = [key for key in keys if key not in _BASELINE_COLORS]
    colors = {key: _PALETTE[i % len(_PALETTE)] for i, key in enumerate(learned)}
    return {**colors, **{k: v for k, v in _BASELINE_COLORS.items() if k in keys}}


def write_profile(
    runs: Sequence[Mapping[str, Any]],
    path: str | Path | IO[bytes],
    *,
    reps: int = BOOTSTRAP_REPS,
    seed: int = BOOTSTRAP_SEED,
) -> str | Path | IO[bytes]:
    """Draw rliable's performance profile of the runs' success rates into ``path`` (PNG).

    Returns:
        ``path`` (a path as a :class:`~pathlib.Path`; a binary handle as given).
    """
    from matplotlib.figure import Figure
    from rliable import library, plot_utils

    scores = _profile_scores(runs)
    taus = np.linspace(0.0, 1.0, 101)
    with global_rng(seed):
        profiles, intervals = library.create_performance_profile(
            scores, taus, custom_profile_func=_score_distribution, reps=reps
        )
    figure = Figure(figsize=(7.0, 4.2), layout="constrained")
    ax = figure.subplots()
    plot_utils.plot_performance_profiles(
        profiles,
        taus,
        performance_profile_cis=intervals,
        ax=ax,
        colors=_profile_colors(profiles),
        linestyles={key: "dashed" if key in _BASELINE_COLORS else "solid" for key in profiles},
        xlabel=r"success rate $\tau$",
        ylabel=r"fraction of runs with success $> \tau$",
        labelsize="medium",
        ticklabelsize="medium",
    )
    ax.legend(fontsize="small", loc="lower left")
    ax.set_title(
        "Performance profile of the sweep's runs (95 % bootstrap bands)", fontsize="medium"
    )
    out = path if hasattr(path, "write") else Path(path)
    figure.savefig(out, dpi=120, format="png")
    return out


def write_leaderboard(
    runs: Sequence[Mapping[str, Any]],
    out_dir: str | Path,
    *,
    reps: int = BOOTSTRAP_REPS,
    seed: int = BOOTSTRAP_SEED,
) -> Leaderboard:
    """Write ``leaderboard.csv``, ``leaderboard.md`` and ``performance_profile.png``.

    Each file is written whole under a temporary name, then renamed
    (:func:`baselines.evaluation.table.write_atomic`).

    Raises:
        ImportError: If rliable is not installed (:func:`require_rliable`).
        ValueError: As :func:`leaderboard_rows`.
    """
    require_rliable()
    directory = Path(out_dir)
    rows = leaderboard_rows(runs, reps=reps, seed=seed)
    csv_path = directory / LEADERBOARD_CSV

    def table(handle: IO[str]) -> None:
        writer = csv.writer(handle)
        writer.writerow(LEADERBOARD_COLUMNS)
        for row in rows:
            writer.writerow([_csv_value(row[c]) for c in LEADERBOARD_COLUMNS])

    write_atomic(csv_path, table)
    md_path = directory / LEADERBOARD_MD
    markdown = leaderboard_markdown(rows, reps=reps, seed=seed, rows_episodes=runs_episodes(runs))
    write_atomic(md_path, markdown)
    figure = directory / PROFILE_PNG
    png = io.BytesIO()
    write_profile(runs, png, reps=reps, seed=seed)
    write_atomic(figure, png.getvalue())
    return Leaderboard(rows, csv_path, md_path, figure)
