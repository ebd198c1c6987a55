"""The reference table of docs/benchmark.md: several sweeps' runs in one leaderboard.

The reference runs are two sweeps, one per algorithm family (their budgets differ), evaluated
on the same test episodes under the same cap, so that CCD's and iCCD's rows are the same in
both. ``python -m train.reference SWEEP_DIR [SWEEP_DIR ...] --out DIR`` reads their
``runs.csv``, writes the leaderboard of all of them (:func:`train.leaderboard.write_leaderboard`:
``leaderboard.csv``, ``leaderboard.md``, ``performance_profile.png``), ``wall_times.md`` (per
env id and algorithm: the runs, the mean training and evaluation wall time of a run and the
training throughput) and the curves of every run (:func:`train.curves.write_curves`:
``curves.csv`` and ``figures/curve__<env_id>.png``, all algorithms in one figure).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.evaluation.table import write_atomic
from train.algos import policy_label
from train.config import CONFIG_FILE
from train.curves import write_curves
from train.leaderboard import write_leaderboard
from train.sweep.runs import read_runs_csv

__all__ = ["WALL_TIMES_MD", "main", "wall_times_markdown", "write_reference"]

WALL_TIMES_MD = "wall_times.md"


def wall_times_markdown(runs: Sequence[Mapping[str, Any]]) -> str:
    """Per env id and algorithm: runs, mean train and evaluation wall time, training steps/s."""
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for run in runs:
        groups.setdefault((str(run["env_id"]), str(run["algo"])), []).append(run)

    def mean(rows: Sequence[Mapping[str, Any]], column: str) -> float:
        values = [float(r[column]) for r in rows if math.isfinite(float(r[column]))]
        return float(np.mean(values)) if values else math.nan

    lines = [
        "| env | algorithm | runs | timesteps | train wall per run [s] | train steps/s "
        "| evaluation wall per run [s] |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for (env_id, algo), rows in groups.items():
        lines.append(
            f"| {env_id} | {policy_label(algo)} | {len(rows)} | {int(rows[0]['total_timesteps'])} "
            f"| {mean(rows, 'train_wall_s'):.0f} | {mean(rows, 'train_fps'):.0f} "
            f"| {mean(rows, 'eval_wall_s'):.0f} |"
        )
    return "\n".join(lines) + "\n"


def write_reference(sweep_dirs: Sequence[str | Path], out_dir: str | Path) -> list[Path]:
    """Write the reference table of the sweeps into ``out_dir`` (module docstring).

    Returns:
        The files written.

    Raises:
        ValueError: If a sweep has no readable ``runs.csv``, or the sweeps' CCD results differ
            (other episodes or caps: :func:`train.leaderboard.leaderboard_rows`).
        ImportError: If rliable is not installed.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs: list[dict[str, Any]] = []
    for sweep_dir in sweep_dirs:
        runs += read_runs_csv(Path(sweep_dir) / "runs.csv")
    if not runs:
        raise ValueError(f"no finished runs in {[str(d) for d in sweep_dirs]}")
    board = write_leaderboard(runs, out)
    wall = out / WALL_TIMES_MD
    write_atomic(wall, wall_times_markdown(runs))
    run_dirs = sorted(
        p.parent for d in sweep_dirs for p in (Path(d) / "runs").glob(f"*/*/{CONFIG_FILE}")
    )
    curves = write_curves(out, run_dirs)
    return [board.csv_path, board.md_path, wall, curves.csv_path, *curves.figures]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.reference SWEEP_DIR [SWEEP_DIR ...] --out DIR``.

    Returns:
        0; 2 (one line on stderr) if a sweep directory is missing or its runs cannot be read.
    """
    parser = argparse.ArgumentParser(
        prog="python -m train.reference",
        description="The reference table of several sweeps (docs/benchmark.md): one leaderboard "
        "of all their runs, their wall times and their curves, written into DIR.",
    )
    parser.add_argument("sweep_dirs", type=Path, nargs="+", metavar="SWEEP_DIR")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR")
    options = parser.parse_args(argv)
    for sweep_dir in options.sweep_dirs:
        if not (sweep_dir / "runs.csv").is_file():
            parser.error(f"argument SWEEP_DIR: {str(sweep_dir)!r} holds no runs.csv")
    try:
        written = write_reference(options.sweep_dirs, options.out)
    except (ImportError, ValueError) as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    for path in written:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
