"""A learned policy against CCD at every n and max step: the table of the benchmark's goals.

``nlink-train learned-table --policy DIR`` (also ``python -m train.learned_table``) runs, for
each ``n`` of ``--n-links`` and each max step of ``--max-step-deg`` the policy supports, the
episodes of a split (:mod:`chain_env.splits`; ``test`` by default, ``--split validation`` to
choose; straight start, cap ``10000 n``) by the policy and by CCD on the same targets, both
through :func:`train.evaluate.solver_episodes` (``solve_batch``: the learned policy's env
episodes bit for bit, CCD's solve), and writes one row per cell: each one's success and
median, the paired statistics of :mod:`baselines.evaluation.paired` (the median of the
per-episode cycle ratio and the share of episodes won, with their 95 % bootstrap CIs, and the
90th percentile of cycles with unreached episodes at the cap, for both) and whether the cell
meets the benchmark's three goals (success at least CCD's, median ratio at most 0.8, capped
p90 at most CCD's: :func:`train.selection.goals_met`).

``--policy`` is a directory of the shipped files (``baselines/data/learned`` by default) or a
run directory holding ``learned/``; several (the training seeds of one setting) give a table
each and then :func:`seeds_table`: per cell, the IQM over the seeds of the median ratio, the
share won, the success and the capped p90 with their 95 % stratified-bootstrap CIs
(:func:`train.iqm.iqm_interval`, rliable), CCD's values beside (the same episodes for
every seed). The rows go to ``--out`` (CSV) and, as Markdown, to the standard output.

    nlink-train learned-table --policy baselines/data/learned --out learned_test.csv
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.evaluation.episode_split import resolve_episodes
from baselines.evaluation.episodes import summarize_by_policy
from baselines.evaluation.paired import paired_cells, paired_from_rows
from baselines.learned import LEARNED_DIR, SETTINGS_FILE, load_learned
from baselines.learned_settings import UnsupportedSettingsError, read_settings
from chain_env.splits import SPLIT_NAMES
from train.evaluate import solver_episodes
from train.selection import goals_met

__all__ = ["COLUMNS", "SEED_METRICS", "learned_table", "main", "meets_goals", "seeds_table"]

COLUMNS = (
    "policy", "n_links", "max_step_deg", "split", "first_seed", "episodes", "max_cycles",
    "learned_success", "ccd_success", "learned_median", "ccd_median",
    "median_ratio", "median_ratio_ci_low", "median_ratio_ci_high",
    "share_won", "share_won_ci_low", "share_won_ci_high", "share_tied",
    "learned_p90_capped", "ccd_p90_capped", "meets", "learned_s",
)  # fmt: skip
"""The columns of a row of :func:`learned_table`."""


def meets_goals(row: dict[str, Any]) -> bool:
    """All of :func:`train.selection.goals_met` for one row (success, ratio, tail)."""
    return all(
        goals_met(
            row["learned_success"], row["ccd_success"], row["median_ratio"],
            row["learned_p90_capped"], row["ccd_p90_capped"],
        )
    )  # fmt: skip


def _policy_dir(path: str | Path) -> Path:
    folder = Path(path)
    return folder / "learned" if (folder / "learned" / SETTINGS_FILE).is_file() else folder


def learned_table(
    policy: str | Path,
    n_values: Sequence[int],
    steps: Sequence[float] | None = None,
    split: str = "test",
    episodes: int | None = None,
    seed: int | None = None,
) -> list[dict[str, Any]]:
    """One row (:data:`COLUMNS`) per ``(n, step)``: the policy and CCD on the same episodes.

    Args:
        policy: The policy's directory (or a run directory holding ``learned/``).
        n_values: The chain lengths.
        steps: The max steps [deg]; ``None``: every step the policy supports.
        split: The split (:mod:`chain_env.splits`).
        episodes: Episodes per cell; ``None``: the split's default.
        seed: A first seed overriding the split's (labelled by its range).

    Raises:
        UnsupportedSettingsError: If the policy does not support a step or ``n`` asked for.
        ValueError: On a bad split, episode count or seed, or malformed policy files.
    """
    folder = _policy_dir(policy)
    settings = read_settings(folder / SETTINGS_FILE)
    chosen = resolve_episodes(split, episodes, seed)
    steps = tuple(settings.max_step_deg) if steps is None else tuple(steps)
    policies = {step: load_learned(step, folder) for step in steps}  # refuses before any work
    for step, acting in policies.items():
        for n in n_values:
            acting.check(n, step)
    rows = []
    for step, acting in policies.items():
        for n in n_values:
            common = {"n_links": n, "max_step_deg": step, "start": "straight"}
            clock = time.perf_counter()
            block = solver_episodes("Learned", "learned", common, chosen.episodes,
                                    chosen.seed, None, acting)  # fmt: skip
            learned_s = time.perf_counter() - clock
            block += solver_episodes("CCD", "ccd", common, chosen.episodes, chosen.seed, None)
            summary = {r["policy"]: r for r in summarize_by_policy(block)}
            paired = paired_from_rows(block)
            mine, ccd = paired["Learned"], paired["CCD"]
            row = {
                "policy": str(policy), "n_links": n, "max_step_deg": step, "split": chosen.split,
                "first_seed": chosen.seed, "episodes": chosen.episodes,
                "max_cycles": block[0]["max_cycles"],
                "learned_success": summary["Learned"]["success_rate"],
                "ccd_success": summary["CCD"]["success_rate"],
                "learned_median": summary["Learned"]["cycles_median"],
                "ccd_median": summary["CCD"]["cycles_median"],
                **{k: mine[k] for k in COLUMNS if k in mine},
                "learned_p90_capped": mine["cycles_p90_capped"],
                "ccd_p90_capped": ccd["cycles_p90_capped"],
                "learned_s": round(learned_s, 1),
            }  # fmt: skip
            row["meets"] = meets_goals(row)
            rows.append({k: row[k] for k in COLUMNS})
    return rows


SEED_METRICS = ("median_ratio", "share_won", "learned_success", "learned_p90_capped")
"""The per-seed statistics :func:`seeds_table` aggregates."""


def seeds_table(tables: Sequence[Sequence[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Per cell, the IQM [95 % CI] over the seeds' rows of :data:`SEED_METRICS`, and CCD's.

    Raises:
        ValueError: If the tables are not of the same cells and episodes.
    """
    from train.iqm import iqm_interval

    cells = [(r["n_links"], r["max_step_deg"], r["first_seed"], r["episodes"]) for r in tables[0]]
    for table in tables[1:]:
        if [
            (r["n_links"], r["max_step_deg"], r["first_seed"], r["episodes"]) for r in table
        ] != cells:
            raise ValueError("the seeds' tables are not of the same cells and episodes")
    out = []
    for k, (n, step, _, episodes) in enumerate(cells):
        row: dict[str, Any] = {"n_links": n, "max_step_deg": step, "seeds": len(tables),
                               "episodes": episodes}  # fmt: skip
        for metric in SEED_METRICS:
            row[metric] = iqm_interval(np.array([[table[k][metric]] for table in tables]))
        row["ccd_success"] = tables[0][k]["ccd_success"]
        row["ccd_p90_capped"] = tables[0][k]["ccd_p90_capped"]
        row["seeds_meeting"] = sum(bool(table[k]["meets"]) for table in tables)
        out.append(row)
    return out


def seeds_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """:func:`seeds_table` as a Markdown table."""

    def cell(value: tuple[float, float, float], percent: bool = False) -> str:
        shown = [f"{100 * v:.0f} %" if percent else f"{v:.3g}" for v in value]
        return f"{shown[0]} [{shown[1]}, {shown[2]}]"

    lines = [
        "| n | max step | seeds | median ratio IQM [95 % CI] | won IQM | success IQM | CCD success"
        " | p90 IQM | CCD p90 | seeds meeting the goals |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        lines.append(
            f"| {row['n_links']} | {row['max_step_deg']:g}° | {row['seeds']} "
            f"| {cell(row['median_ratio'])} | {cell(row['share_won'], True)} "
            f"| {cell(row['learned_success'], True)} | {100 * row['ccd_success']:.0f} % "
            f"| {cell(row['learned_p90_capped'])} | {row['ccd_p90_capped']:.0f} "
            f"| {row['seeds_meeting']} of {row['seeds']} |"
        )
    return "\n".join(lines) + "\n"


def markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The rows as a Markdown table (the paired cells as ``nlink-eval policies`` shows them)."""
    lines = [
        "| n | max step | episodes | Learned success | CCD success | Learned median | CCD median"
        " | median ratio [95 % CI] | won [95 % CI] | tied | Learned p90 | CCD p90 | goals met |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|:---:|",
    ]
    for row in rows:
        ratio, won, tied, p90 = paired_cells(
            {**row, "cycles_p90_capped": row["learned_p90_capped"]}
        )
        lines.append(
            f"| {row['n_links']} | {row['max_step_deg']:g}° | {row['episodes']} "
            f"| {100 * row['learned_success']:.0f} % | {100 * row['ccd_success']:.0f} % "
            f"| {row['learned_median']:g} | {row['ccd_median']:g} | {ratio} | {won} | {tied} "
            f"| {p90} | {row['ccd_p90_capped']:.0f} | {'yes' if row['meets'] else 'no'} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None, prog: str = "nlink-train learned-table") -> int:
    """Parse the command line, run the table, write it; exit 2 on a bad argument."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument(
        "--policy", nargs="+", default=[str(LEARNED_DIR)],
        help="policy or run directories (several: the seeds of one setting, then their IQM)",
    )  # fmt: skip
    parser.add_argument("--n-links", type=int, nargs="+", default=[10, 20, 50, 100])
    parser.add_argument(
        "--max-step-deg", type=float, nargs="+", default=None,
        help="max steps [deg] (default: every step the policy supports)",
    )  # fmt: skip
    parser.add_argument("--split", choices=SPLIT_NAMES, default="test")
    parser.add_argument("--episodes", type=int, default=None, help="default: the split's")
    parser.add_argument("--seed", type=int, default=None, help="first seed (overrides the split)")
    parser.add_argument("--out", type=Path, default=None, help="CSV file to write the rows to")
    args = parser.parse_args(argv)
    try:
        for policy in args.policy:  # every policy's files checked before any episode
            folder = _policy_dir(policy)
            for step in args.max_step_deg or read_settings(folder / SETTINGS_FILE).max_step_deg:
                policy_at_step = load_learned(step, folder)
                for n in args.n_links:
                    policy_at_step.check(n, step)
        tables = [
            learned_table(policy, args.n_links, args.max_step_deg, args.split, args.episodes,
                          args.seed)
            for policy in args.policy
        ]  # fmt: skip
    except (UnsupportedSettingsError, ValueError) as exc:
        parser.exit(2, f"{prog}: error: {exc}\n")
    rows = [row for table in tables for row in table]
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with args.out.open("w", newline="", encoding="utf-8") as handle:
            writer = csv.DictWriter(handle, fieldnames=COLUMNS)
            writer.writeheader()
            writer.writerows(
                {k: (f"{v:.6g}" if isinstance(v, float) and math.isfinite(v) else v)
                 for k, v in row.items()}
                for row in rows
            )  # fmt: skip
    for policy, table in zip(args.policy, tables, strict=True):
        met = sum(row["meets"] for row in table)
        sys.stdout.write(f"{policy}\n\n{markdown(table)}\n")
        sys.stdout.write(
            f"{met} of {len(table)} cells meet the goals ({table[0]['split']} split)\n\n"
        )
    if len(tables) > 1:
        sys.stdout.write(
            f"IQM over the {len(tables)} policies\n\n{seeds_markdown(seeds_table(tables))}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
