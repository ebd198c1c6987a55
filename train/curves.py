"""Learning curves over seeds: a sweep's ``curves.csv`` and one figure per task.

Every run writes ``curve.csv`` (:mod:`train.curve`: its success rate and median cycles on the
validation split's first episodes at regular timesteps). :func:`write_curves` aggregates the
runs of a sweep directory per task and algorithm over their seeds:

* ``curves.csv`` (:data:`CURVES_COLUMNS`): per task (the env id; on ``NLinkChain-v0`` its
  chain, mode and step, ``n3__joints__10deg``), algorithm and timesteps, the interquartile
  mean over the seeds of ``success_rate`` and ``median_cycles`` with 95 % stratified-bootstrap
  confidence intervals (:func:`train.iqm.iqm_interval`, rliable; values equal over the seeds
  are their own interval, without a bootstrap), the number of seeds at that point, and CCD's
  success rate and median cycles on the same episodes under the same cap (``solve_batch``
  through :func:`train.evaluate.solver_episodes`, summarised by
  :func:`baselines.evaluation.episodes.summarize`, unreached episodes counted at the cap as
  the curves count them, :func:`baselines.evaluation.paired.capped_cycles`);
* ``figures/curve__<task>.png``: success rate and median cycles against timesteps, one line
  and CI band per algorithm, CCD's success and median as horizontal lines.

A run directory without ``curve.csv`` (trained with ``--curve-every 0``, or by an older
nlink-train), or whose ``config.json`` does not say it finished, is skipped with a note.
``nlink-train sweep`` writes them at the end of a sweep; ``python -m train.curves SWEEP_DIR``
draws them again from the run directories under ``SWEEP_DIR/runs``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from baselines.evaluation.episodes import summarize
from baselines.evaluation.paired import capped_cycles
from baselines.evaluation.table import write_atomic
from train.algos import CONFIGURABLE_IDS, policy_label
from train.config import CONFIG_FILE, Args
from train.config_cli import read_run_args
from train.iqm import BOOTSTRAP_SEED, CONFIDENCE, iqm_interval, require_rliable

__all__ = [
    "CURVES_COLUMNS",
    "CURVES_CSV",
    "CURVE_BOOTSTRAP_REPS",
    "FIGURES_DIR",
    "Curves",
    "aggregate",
    "ccd_reference",
    "main",
    "task_of",
    "write_curves",
]

CURVES_CSV = "curves.csv"
FIGURES_DIR = "figures"
CURVE_BOOTSTRAP_REPS = 500
"""Bootstrap resamples of a curve point's intervals: a curve has many points, and rliable's
bootstrap takes about half a millisecond a resample."""
CURVES_COLUMNS: tuple[str, ...] = (
    "task",
    "env_id",
    "algo",
    "timesteps",
    "seeds",
    "success_iqm",
    "success_ci_low",
    "success_ci_high",
    "cycles_iqm",
    "cycles_ci_low",
    "cycles_ci_high",
    "ccd_success_rate",
    "ccd_median_cycles",
    "split",
    "first_seed",
    "episodes",
    "max_cycles",
)
"""The columns of ``curves.csv``: one row per task, algorithm and timesteps."""
_METRICS = (("success", "success_rate"), ("cycles", "median_cycles"))
"""The aggregated metric and the ``curve.csv`` column it aggregates."""
_EPISODES = ("split", "first_seed", "episodes", "max_cycles")
_PALETTE = ("#0072B2", "#E69F00", "#56B4E9", "#D55E00", "#CC79A7", "#000000")
_CCD_COLOR = "#009E73"


def task_of(args: Args) -> str:
    """The task of a run: its suite id, or ``n<N>__<mode>__<step>deg`` on a configurable id."""
    if args.env_id not in CONFIGURABLE_IDS:
        return args.env_id
    prefix = "" if args.env_id == "NLinkChain-v0" else f"{args.env_id}__"
    return f"{prefix}n{args.n_links}__{args.action_mode}__{args.max_step_deg:g}deg"


def _interval(values: Sequence[float], reps: int, seed: int) -> tuple[float, float, float]:
    if len(set(values)) == 1:  # a constant: its IQM and every resample's are itself
        return (values[0], values[0], values[0])
    return iqm_interval(values, reps=reps, seed=seed)


def aggregate(
    curves: Sequence[Sequence[Mapping[str, Any]]],
    *,
    reps: int = CURVE_BOOTSTRAP_REPS,
    seed: int = BOOTSTRAP_SEED,
) -> list[dict[str, Any]]:
    """The seeds' curves of one task and algorithm, aggregated per timesteps.

    Args:
        curves: Per seed, its ``curve.csv`` rows (``timesteps``, ``success_rate``,
            ``median_cycles``, and the episodes: ``split``, ``first_seed``, ``episodes``,
            ``max_cycles``).
        reps: Bootstrap resamples of each interval.
        seed: Seed of each bootstrap.

    Returns:
        One row per timesteps any seed has (increasing): ``timesteps``, ``seeds`` (the seeds
        with a point there), ``success_*`` and ``cycles_*`` (``iqm``, ``ci_low``, ``ci_high``)
        over those seeds, and the episodes.

    Raises:
        ValueError: On no curve, or curves evaluated on other episodes than each other.
    """
    if not curves or not any(curves):
        raise ValueError("aggregate needs at least one curve with a point")
    episodes = {tuple(row[k] for k in _EPISODES) for curve in curves for row in curve}
    if len(episodes) != 1:
        raise ValueError(f"the curves were evaluated on different episodes: {sorted(episodes)}")
    by_step: dict[int, list[Mapping[str, Any]]] = {}
    for curve in curves:
        for row in curve:
            by_step.setdefault(int(row["timesteps"]), []).append(row)
    out = []
    for steps in sorted(by_step):
        rows = by_step[steps]
        point: dict[str, Any] = {"timesteps": steps, "seeds": len(rows)}
        for metric, column in _METRICS:
            values = [float(r[column]) for r in rows]
            names = (f"{metric}_iqm", f"{metric}_ci_low", f"{metric}_ci_high")
            point.update(zip(names, _interval(values, reps, seed), strict=True))
        point.update(zip(_EPISODES, next(iter(episodes)), strict=True))
        out.append(point)
    return out


def ccd_reference(args: Args, episodes: Mapping[str, Any]) -> dict[str, float]:
    """CCD's success rate and median cycles on a curve's episodes under its cap.

    Args:
        args: A run of the task (its chain, step and evaluation start, the curve's).
        episodes: The curve's ``first_seed``, ``episodes`` and ``max_cycles``.

    Returns:
        ``success_rate`` and ``median_cycles`` (unreached episodes at the cap).
    """
    from train.evaluate import solver_episodes  # torch and SB3: only when a figure is due

    cap = int(episodes["max_cycles"])
    common = {"n_links": args.n_links, "max_step_deg": args.max_step_deg, "start": args.eval_start}
    rows = solver_episodes(
        "CCD", "ccd", common, int(episodes["episodes"]), int(episodes["first_seed"]), cap
    )
    capped = capped_cycles([r["cycles"] for r in rows], [r["success"] for r in rows], cap)
    return {
        "success_rate": float(summarize(rows)["success_rate"]),
        "median_cycles": float(np.median(capped)),
    }


@dataclass(frozen=True)
class Curves:
    """What :func:`write_curves` wrote.

    Attributes:
        rows: ``curves.csv``'s rows.
        csv_path: ``curves.csv``.
        figures: ``figures/curve__<task>.png``, one per task.
        notes: One line per run directory skipped (and why).
    """

    rows: list[dict[str, Any]]
    csv_path: Path
    figures: list[Path]
    notes: list[str]


def _finished(run_dir: Path) -> str | None:
    """Why ``run_dir`` gives no curve, or ``None`` when it does."""
    from train.curve import CURVE_CSV  # SB3 and torch: not before the sweep's trials ran

    try:
        status = json.loads((run_dir / CONFIG_FILE).read_text(encoding="utf-8")).get("status")
    except (OSError, UnicodeDecodeError, ValueError, AttributeError):
        return f"no readable {CONFIG_FILE}"
    if status != "trained":
        return f"not finished (status {status!r})"
    if not (run_dir / CURVE_CSV).is_file():
        return f"no {CURVE_CSV} (trained with --curve-every 0, or by an older nlink-train)"
    return None


def _collect(
    sweep_dir: Path, run_dirs: Sequence[Path] | None
) -> tuple[dict[tuple[str, str], list[tuple[Args, list[dict[str, Any]]]]], list[str]]:
    """The runs' curves by ``(task, algo)``, and a note per run skipped."""
    from train.curve import CURVE_CSV, read_curve

    if run_dirs is None:
        run_dirs = sorted(p.parent for p in (sweep_dir / "runs").glob(f"*/*/{CONFIG_FILE}"))
    groups: dict[tuple[str, str], list[tuple[Args, list[dict[str, Any]]]]] = {}
    notes = []
    for run_dir in run_dirs:
        why = _finished(run_dir)
        if why is None:
            try:
                args = read_run_args(run_dir)
                rows = [dataclasses.asdict(row) for row in read_curve(run_dir)]
            except (OSError, ValueError) as exc:
                why = f"unreadable ({exc})"
            else:
                if not rows:
                    why = f"an empty {CURVE_CSV}"
        if why is not None:
            notes.append(f"{run_dir}: skipped: {why}")
            continue
        groups.setdefault((task_of(args), args.algo), []).append((args, rows))
    return groups, notes


def write_curves(
    sweep_dir: str | Path,
    run_dirs: Sequence[str | Path] | None = None,
    *,
    reps: int = CURVE_BOOTSTRAP_REPS,
    seed: int = BOOTSTRAP_SEED,
) -> Curves:
    """Write ``curves.csv`` and ``figures/curve__<task>.png`` of a sweep directory.

    Args:
        sweep_dir: The sweep directory.
        run_dirs: Its runs to aggregate (default: every run directory under
            ``sweep_dir/runs``).
        reps: Bootstrap resamples of each interval.
        seed: Seed of each bootstrap.

    Raises:
        ImportError: If rliable is not installed.
        ValueError: If the runs of a task and algorithm were evaluated on other episodes.
    """
    require_rliable()
    directory = Path(sweep_dir)
    groups, notes = _collect(directory, None if run_dirs is None else [Path(p) for p in run_dirs])
    rows: list[dict[str, Any]] = []
    references: dict[tuple[str, tuple[Any, ...]], dict[str, float]] = {}
    for (task, algo), runs in sorted(groups.items()):
        points = aggregate([curve for _, curve in runs], reps=reps, seed=seed)
        args = runs[0][0]
        for point in points:
            key = (task, tuple(point[k] for k in _EPISODES))
            if key not in references:
                references[key] = ccd_reference(args, point)
            ccd = references[key]
            rows.append(
                {
                    "task": task,
                    "env_id": args.env_id,
                    "algo": algo,
                    **point,
                    "ccd_success_rate": ccd["success_rate"],
                    "ccd_median_cycles": ccd["median_cycles"],
                }
            )
    csv_path = directory / CURVES_CSV

    def table(handle: IO[str]) -> None:
        writer = csv.writer(handle)
        writer.writerow(CURVES_COLUMNS)
        for row in rows:
            writer.writerow(
                [repr(v) if isinstance(v, float) else v for v in map(row.get, CURVES_COLUMNS)]
            )

    write_atomic(csv_path, table)
    figures = []
    for task in dict.fromkeys(row["task"] for row in rows):
        path = directory / FIGURES_DIR / f"curve__{task}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        png = io.BytesIO()
        draw_curve([row for row in rows if row["task"] == task], png, reps=reps)
        write_atomic(path, png.getvalue())
        figures.append(path)
    return Curves(rows, csv_path, figures, notes)


def draw_curve(rows: Sequence[Mapping[str, Any]], path: str | Path | IO[bytes], reps: int) -> None:
    """Draw one task's curves (``curves.csv`` rows) into ``path`` (PNG)."""
    from matplotlib.figure import Figure

    figure = Figure(figsize=(10.0, 4.0), layout="constrained")
    axes = figure.subplots(1, 2)
    algos = list(dict.fromkeys(row["algo"] for row in rows))
    for i, algo in enumerate(algos):
        color = _PALETTE[i % len(_PALETTE)]
        mine = [row for row in rows if row["algo"] == algo]
        steps = [row["timesteps"] for row in mine]
        seeds = max(row["seeds"] for row in mine)
        label = f"{policy_label(algo)} (IQM, {seeds} seed{'s' if seeds != 1 else ''})"
        for ax, (metric, _) in zip(axes, _METRICS, strict=True):
            ax.plot(steps, [r[f"{metric}_iqm"] for r in mine], color=color, label=label)
            low = [r[f"{metric}_ci_low"] for r in mine]
            high = [r[f"{metric}_ci_high"] for r in mine]
            ax.fill_between(steps, low, high, color=color, alpha=0.2)
    first = rows[0]
    for ax, column in zip(axes, ("ccd_success_rate", "ccd_median_cycles"), strict=True):
        ax.axhline(first[column], color=_CCD_COLOR, linestyle="dashed", label="CCD")
        ax.set_xlabel("timesteps")
    axes[0].set_ylabel("success rate")
    axes[0].set_ylim(-0.02, 1.02)
    axes[1].set_ylabel(f"median cycles (unreached at the cap, {first['max_cycles']})")
    axes[0].legend(fontsize="small", loc="best")
    figure.suptitle(
        f"{first['task']}: {first['episodes']} {first['split']} episodes from seed "
        f"{first['first_seed']}; bands: {100 * CONFIDENCE:.0f} % stratified-bootstrap CIs "
        f"(rliable, {reps} resamples)",
        fontsize="medium",
    )
    figure.savefig(path if hasattr(path, "write") else Path(path), dpi=110, format="png")


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.curves SWEEP_DIR [SWEEP_DIR ...] [--out DIR]``: draw curves again.

    Several sweep directories (the reference table's sweeps, one per algorithm family, their
    budgets apart) are drawn together: every run under each ``SWEEP_DIR/runs``, one figure per
    task with every algorithm, into ``--out`` (default: the one ``SWEEP_DIR``).

    Returns:
        0; 2 (one line on stderr) when a ``SWEEP_DIR`` is not a directory, several are given
        without ``--out``, rliable is missing, or the runs' curves cannot be aggregated.
    """
    parser = argparse.ArgumentParser(
        prog="python -m train.curves",
        description="Aggregate the curve.csv of every run under SWEEP_DIR/runs over the seeds "
        "(IQM and 95 % CIs, rliable) into SWEEP_DIR/curves.csv and draw "
        "SWEEP_DIR/figures/curve__<task>.png, CCD's success and median beside.",
    )
    parser.add_argument("sweep_dirs", type=Path, nargs="+", metavar="SWEEP_DIR")
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="Where curves.csv and figures/ go. (default: the SWEEP_DIR)",
    )
    parser.add_argument("--bootstrap-reps", type=int, default=CURVE_BOOTSTRAP_REPS, metavar="R",
                        help=f"Bootstrap resamples of each interval. (default: "
                        f"{CURVE_BOOTSTRAP_REPS})")  # fmt: skip
    options = parser.parse_args(argv)
    for sweep_dir in options.sweep_dirs:
        if not sweep_dir.is_dir():
            parser.error(f"argument SWEEP_DIR: {str(sweep_dir)!r} is not a directory")
    if options.out is None and len(options.sweep_dirs) > 1:
        parser.error("argument --out: several SWEEP_DIRs need an --out directory")
    out = options.sweep_dirs[0] if options.out is None else options.out
    run_dirs = None
    if options.out is not None:
        out.mkdir(parents=True, exist_ok=True)
        run_dirs = sorted(
            p.parent
            for sweep_dir in options.sweep_dirs
            for p in (sweep_dir / "runs").glob(f"*/*/{CONFIG_FILE}")
        )
    if options.bootstrap_reps < 1:
        parser.error(f"argument --bootstrap-reps: must be >= 1, got {options.bootstrap_reps}")
    try:
        result = write_curves(out, run_dirs, reps=options.bootstrap_reps)
    except (ImportError, ValueError) as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    for note in result.notes:
        print(f"note: {note}")
    print(f"curves:  {result.csv_path} ({len(result.rows)} points)")
    for figure in result.figures:
        print(f"figure:  {figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
