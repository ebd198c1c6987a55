"""A learned policy against CCD on the validation split, paired episode by episode.

For each ``n`` and max step: the validation episodes (``chain_env.splits``, straight start,
random reachable targets) run by the learned policy and by CCD on the same targets, then one
table row: each one's success, the median of the per-episode cycle ratio learned / CCD
(unreached episodes counted at the cap), the share of episodes the learned policy needs fewer
cycles on, and both 90th percentiles of cycles (unreached counted at the cap). The targets of
issue 20 (item 3): success >= CCD's, median ratio <= 0.8, p90 <= CCD's, in every row.

The learned episodes run through ``solve_batch("learned", ...)`` on the env's targets (row for
row the env's episodes), or with ``--engine env`` through the env in lockstep
(``run_episodes_lockstep``, one batched ``predict`` a step); CCD's through
``train.evaluate.solver_episodes`` (``solve_batch`` on the env's targets).
CCD's rows are cached per cell (``--cache``), as every candidate meets the same episodes.

    .venv/bin/python benchmarks/eval_learned_validation.py --policy baselines/data/learned \\
        --n-links 10 20 50 100 --max-step-deg 1 10 100 --cap-per-link 2000

``--policy`` is a directory of the shipped files or a run directory holding ``learned/``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines import solve_batch
from baselines.evaluation.episodes import run_episodes_lockstep
from baselines.learned import SETTINGS_FILE, load_learned
from chain_env.splits import split_seeds
from train.evaluate import solver_episodes

COLUMNS = (
    "n", "max_step_deg", "episodes", "cap", "learned_success", "ccd_success", "median_ratio",
    "won", "learned_p90", "ccd_p90", "learned_median", "ccd_median", "meets", "learned_s",
)  # fmt: skip


def _env_kwargs(n: int, step: float) -> dict[str, Any]:
    return {
        "n_links": n,
        "max_step_deg": step,
        "action_mode": "cyclic",
        "start": "straight",
        "target": "random",
    }


def _policy_dir(path: Path) -> Path:
    return path if (path / SETTINGS_FILE).is_file() else path / "learned"


def _learned_rows(
    directory: Path, n: int, step: float, ccd: Sequence[dict[str, Any]], cap: int, engine: str
) -> list[dict[str, Any]]:
    policy = load_learned(step, directory)
    if engine == "env":
        kwargs = _env_kwargs(n, step)
        return run_episodes_lockstep(policy, kwargs, len(ccd), ccd[0]["seed"], cap, name="learned")
    targets = np.array([(r["target_x"], r["target_y"]) for r in ccd])
    result = solve_batch("learned", n, targets, step, policy=policy, max_cycles=cap, workers=1)
    return [
        {
            **{k: r[k] for k in ("seed", "target_x", "target_y")},
            "success": bool(ok),
            "cycles": int(c),
        }
        for r, ok, c in zip(ccd, result.reached, result.cycles, strict=True)
    ]


def _ccd_rows(
    n: int, step: float, episodes: int, seed: int, cap: int, cache: Path | None
) -> list[dict[str, Any]]:
    path = (
        None if cache is None else cache / f"ccd_n{n}_s{step:g}_e{episodes}_seed{seed}_c{cap}.json"
    )
    if path is not None and path.is_file():
        return json.loads(path.read_text())
    kwargs = _env_kwargs(n, step)
    del kwargs["action_mode"]
    rows = solver_episodes("CCD", "ccd", kwargs, episodes, seed, cap)
    keep = [{k: r[k] for k in ("seed", "success", "cycles", "target_x", "target_y")} for r in rows]
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(keep))
    return keep


def paired_row(
    learned: Sequence[dict[str, Any]], ccd: Sequence[dict[str, Any]], cap: int
) -> dict[str, Any]:
    """The paired statistics of one cell (rows of the same episodes, in the same order).

    Raises:
        ValueError: If the two runs did not meet the same targets.
    """
    for a, b in zip(learned, ccd, strict=True):
        if a["seed"] != b["seed"] or (a["target_x"], a["target_y"]) != (
            b["target_x"],
            b["target_y"],
        ):
            raise ValueError(f"episode of seed {a['seed']}: the two runs met different targets")
    ours = np.array([r["cycles"] if r["success"] else cap for r in learned], dtype=float)
    theirs = np.array([r["cycles"] if r["success"] else cap for r in ccd], dtype=float)
    ratio = ours / np.maximum(theirs, 1.0)
    row = {
        "learned_success": float(np.mean([r["success"] for r in learned])),
        "ccd_success": float(np.mean([r["success"] for r in ccd])),
        "median_ratio": float(np.median(ratio)),
        "won": float(np.mean(ours < theirs)),
        "learned_p90": float(np.percentile(ours, 90)),
        "ccd_p90": float(np.percentile(theirs, 90)),
        "learned_median": float(np.median(ours)),
        "ccd_median": float(np.median(theirs)),
    }
    row["meets"] = (
        row["learned_success"] >= row["ccd_success"]
        and row["median_ratio"] <= 0.8
        and row["learned_p90"] <= row["ccd_p90"]
    )
    return row


def main(argv: Sequence[str] | None = None) -> int:
    """Evaluate, print one row per (n, max step), optionally write them to ``--csv``."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", type=Path, required=True)
    parser.add_argument("--n-links", type=int, nargs="+", default=[10, 20, 50, 100])
    parser.add_argument("--max-step-deg", type=float, nargs="+", default=[1.0, 10.0, 100.0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--cap-per-link", type=int, default=10000)
    parser.add_argument("--cache", type=Path, default=None, help="folder of CCD's cached rows")
    parser.add_argument("--csv", type=Path, default=None)
    parser.add_argument("--engine", choices=("solver", "env"), default="solver")
    args = parser.parse_args(argv)
    directory = _policy_dir(args.policy)
    seeds = split_seeds("validation", args.episodes)
    if seeds != list(range(seeds[0], seeds[0] + len(seeds))):
        raise SystemExit("eval_learned_validation: the validation seeds are not one range")
    print("| " + " | ".join(COLUMNS) + " |", flush=True)
    print("|" + "---:|" * len(COLUMNS), flush=True)
    rows = []
    for n in args.n_links:
        for step in args.max_step_deg:
            cap = args.cap_per_link * n
            ccd = _ccd_rows(n, step, args.episodes, seeds[0], cap, args.cache)
            start = time.perf_counter()
            learned = _learned_rows(directory, n, step, ccd, cap, args.engine)
            took = time.perf_counter() - start
            row = {"n": n, "max_step_deg": step, "episodes": args.episodes, "cap": cap}
            row.update(paired_row(learned, ccd, cap), learned_s=round(took, 1))
            rows.append(row)
            shown = [
                f"{v:.3g}" if isinstance(v, float) and not math.isnan(v) else str(v)
                for v in (row[c] for c in COLUMNS)
            ]
            print("| " + " | ".join(shown) + " |", flush=True)
    if args.csv is not None:
        with args.csv.open("w", newline="", encoding="utf-8") as handle:
            writer = csv.DictWriter(handle, fieldnames=COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
