"""``nlink-train learned-table``: a learned policy against CCD per n and step, paired."""

from __future__ import annotations

import csv

import numpy as np
import pytest

pytest.importorskip("torch")

from baselines import solve_batch
from baselines.learned import LEARNED_DIR
from chain_env.splits import VALIDATION, split_seeds
from train import cli, learned_table


def _targets(n: int, seeds: list[int]) -> np.ndarray:
    import gymnasium

    import chain_env  # noqa: F401

    env = gymnasium.make("NLinkChain-v0", n_links=n, action_mode="cyclic").unwrapped
    out = []
    for seed in seeds:
        env.reset(seed=seed)
        out.append(env.target)
    return np.array(out)


def test_a_row_is_the_policy_and_ccd_on_the_splits_targets() -> None:
    rows = learned_table.learned_table(LEARNED_DIR, [8], [10.0], "validation", 12)
    (row,) = rows
    assert list(row) == list(learned_table.COLUMNS)
    assert (row["n_links"], row["max_step_deg"], row["split"]) == (8, 10.0, "validation")
    assert (row["first_seed"], row["episodes"], row["max_cycles"]) == (
        VALIDATION.first_seed,
        12,
        80000,
    )
    # The same numbers straight from the solvers on the env's targets.
    targets = _targets(8, split_seeds("validation", 12))
    mine = solve_batch("learned", 8, targets, 10.0).cycles
    ccd = solve_batch("ccd", 8, targets, 10.0).cycles
    assert row["median_ratio"] == pytest.approx(np.median(mine / ccd))
    assert row["share_won"] == pytest.approx(np.mean(mine < ccd))
    assert row["learned_median"] == np.median(mine) and row["ccd_median"] == np.median(ccd)
    assert row["median_ratio_ci_low"] <= row["median_ratio"] <= row["median_ratio_ci_high"]
    assert row["meets"] == (
        row["learned_success"] >= row["ccd_success"]
        and row["median_ratio"] <= 0.8
        and row["learned_p90_capped"] <= row["ccd_p90_capped"]
    )


def test_the_command_writes_the_csv_and_refuses_an_unsupported_step(tmp_path, capsys) -> None:
    out = tmp_path / "table.csv"
    assert cli.main(["learned-table", "--n-links", "6", "--episodes", "4", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert (
        "| 6 | 1° | 4 |" in printed
        and "| 6 | 100° | 4 |" in printed
        and "cells meet the goals (test split)" in printed
    )
    with out.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [row["max_step_deg"] for row in rows] == ["1", "10", "100"]  # every step it supports
    assert all(row["split"] == "test" and row["episodes"] == "4" for row in rows)
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["learned-table", "--n-links", "6", "--max-step-deg", "5", "--episodes", "4"])
    assert exit_info.value.code == 2
    assert "supports max_step_deg 1, 10, 100, got 5.0" in capsys.readouterr().err


def test_several_policies_give_each_table_then_their_iqm(tmp_path, capsys) -> None:
    out = tmp_path / "t.csv"
    argv = ["learned-table", "--policy", str(LEARNED_DIR), str(LEARNED_DIR), "--n-links", "3",
            "--max-step-deg", "10", "--episodes", "4", "--out", str(out)]  # fmt: skip
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    assert "IQM over the 2 policies" in printed and "| 3 | 10° | 2 |" in printed
    with out.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 2 and rows[0]["policy"] == str(LEARNED_DIR)
    tables = [learned_table.learned_table(LEARNED_DIR, [3], [10.0], "test", 4)] * 3
    (row,) = learned_table.seeds_table(tables)
    one = tables[0][0]["median_ratio"]
    assert row["median_ratio"] == pytest.approx((one, one, one))  # equal seeds: a point
    assert row["seeds_meeting"] == 3 * tables[0][0]["meets"]
