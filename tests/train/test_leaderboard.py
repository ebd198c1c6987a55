"""``train.leaderboard``: rliable's IQM and stratified-bootstrap CIs, checked by hand."""

from __future__ import annotations

import csv
import math
import sys
from importlib.util import find_spec
from pathlib import Path

import numpy as np
import pytest
import scipy.stats

pytestmark = pytest.mark.skipif(
    find_spec("rliable") is None,
    reason='rliable is not installed: pip install -e ".[stats]" (make install installs it)',
)

from train import leaderboard  # noqa: E402  (after the skip mark: it imports rliable lazily)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
REPS = 300

# A fixed table: n = 3 and 5 at 10 deg, both modes, seeds 0..4 (n = 5 cyclic lacks seed 4).
SUCCESS = {
    (3, "joints"): [0.9, 0.8, 1.0, 0.55, 0.95],
    (3, "cyclic"): [1.0, 0.97, 0.99, 0.9, 0.6],
    (5, "joints"): [0.91, 0.92, 0.8, 0.3, 0.85],
    (5, "cyclic"): [0.96, 0.93, 0.98, 0.7],
}
CYCLES = {
    (3, "joints"): [12.0, 14.0, 11.0, math.nan, 13.0],
    (3, "cyclic"): [26.0, 30.0, 24.0, 40.0, 22.0],
    (5, "joints"): [16.0, 15.0, 20.0, 60.0, 18.0],
    (5, "cyclic"): [95.0, 100.0, 90.0, 120.0],
}
BASELINES = {3: (1.0, 31.0, 1.0, 36.0), 5: (1.0, 40.0, 0.98, 78.0)}


def _table() -> list[dict[str, object]]:
    rows = []
    for (n, mode), values in SUCCESS.items():
        ccd_s, ccd_c, iccd_s, iccd_c = BASELINES[n]
        for seed, (success, cycles) in enumerate(zip(values, CYCLES[(n, mode)], strict=True)):
            rows.append(
                {
                    "n_links": n,
                    "max_step_deg": 10.0,
                    "action_mode": mode,
                    "seed": seed,
                    "success_rate": success,
                    "cycles_median": cycles,
                    "ccd_success_rate": ccd_s,
                    "ccd_cycles_median": ccd_c,
                    "iccd_success_rate": iccd_s,
                    "iccd_cycles_median": iccd_c,
                }
            )
    return rows


def _direct(scores: np.ndarray, reps: int, seed: int) -> tuple[float, float, float]:
    """IQM and the 95 % percentile interval of a stratified bootstrap, written out by hand.

    Runs are resampled with replacement within each task (column), from numpy's global RNG
    seeded with ``seed``: the bootstrap of rliable's ``StratifiedBootstrap``.
    """
    matrix = np.asarray(scores, dtype=float)
    if matrix.ndim == 1:
        matrix = matrix[:, None]
    runs, tasks = matrix.shape
    point = scipy.stats.trim_mean(matrix, 0.25, axis=None)
    np.random.seed(seed)
    values = []
    for _ in range(reps):
        rows = np.random.choice(runs, (runs, tasks), replace=True)
        values.append(scipy.stats.trim_mean(matrix[rows, np.arange(tasks)], 0.25, axis=None))
    low, high = np.percentile(values, [2.5, 97.5])
    return float(point), float(low), float(high)


def test_iqm_is_the_mean_of_the_middle_half() -> None:
    scores = [0.1, 0.9, 0.5, 0.7, 0.2, 1.0, 0.6, 0.4]
    iqm, low, high = leaderboard.iqm_interval(scores, reps=REPS)
    assert iqm == pytest.approx(np.mean(sorted(scores)[2:6]), abs=1e-12)
    assert low <= iqm <= high


def test_intervals_agree_with_a_direct_stratified_bootstrap() -> None:
    one_task = np.array(SUCCESS[(3, "joints")])
    two_tasks = np.array([SUCCESS[(3, "joints")], SUCCESS[(5, "joints")]]).T
    for scores in (one_task, two_tasks):
        ours = leaderboard.iqm_interval(scores, reps=REPS, seed=7)
        assert ours == pytest.approx(_direct(scores, REPS, 7), abs=1e-12)


def test_the_bootstrap_is_reproducible_and_leaves_the_global_rng_alone() -> None:
    np.random.seed(123)
    expected = np.random.random()
    np.random.seed(123)
    first = leaderboard.iqm_interval(SUCCESS[(3, "cyclic")], reps=REPS)
    second = leaderboard.iqm_interval(SUCCESS[(3, "cyclic")], reps=REPS)
    assert first == second
    assert np.random.random() == expected


def test_leaderboard_rows_agree_with_a_direct_computation() -> None:
    rows = leaderboard.leaderboard_rows(_table(), reps=REPS, seed=0)
    keys = [(r["n_links"], r["policy"], r["action_mode"]) for r in rows]
    assert keys == [
        (3, "PPO", "joints"),
        (3, "PPO", "cyclic"),
        (3, "CCD", "cyclic"),
        (3, "iCCD", "cyclic"),
        (5, "PPO", "joints"),
        (5, "PPO", "cyclic"),
        (5, "CCD", "cyclic"),
        (5, "iCCD", "cyclic"),
        ("all", "PPO", "joints"),
        ("all", "PPO", "cyclic"),
    ]
    by_key = dict(zip(keys, rows, strict=True))
    for (n, mode), success in SUCCESS.items():
        row = by_key[(n, "PPO", mode)]
        assert row["runs"] == len(success)
        assert (row["success_iqm"], row["success_ci_low"], row["success_ci_high"]) == (
            pytest.approx(_direct(np.array(success), REPS, 0), abs=1e-12)
        )
        # A run without a successful episode has no median cycles: left out of the cycles.
        cycles = np.array([c for c in CYCLES[(n, mode)] if not math.isnan(c)])
        assert row["cycles_runs"] == len(cycles)
        assert (row["cycles_iqm"], row["cycles_ci_low"], row["cycles_ci_high"]) == (
            pytest.approx(_direct(cycles, REPS, 0), abs=1e-12)
        )
    for n, (ccd_s, ccd_c, iccd_s, iccd_c) in BASELINES.items():
        ccd, iccd = by_key[(n, "CCD", "cyclic")], by_key[(n, "iCCD", "cyclic")]
        assert (ccd["success_iqm"], ccd["cycles_iqm"]) == (ccd_s, ccd_c)
        assert (iccd["success_iqm"], iccd["cycles_iqm"]) == (iccd_s, iccd_c)
        assert ccd["success_ci_low"] == ccd["runs"] == ""  # exact: no seeds, no interval
    # "all": stratified by task, over the seeds every task has (n = 5 cyclic lacks seed 4).
    joints = np.array([SUCCESS[(3, "joints")], SUCCESS[(5, "joints")]]).T
    cyclic = np.array([SUCCESS[(3, "cyclic")][:4], SUCCESS[(5, "cyclic")]]).T
    for mode, matrix in (("joints", joints), ("cyclic", cyclic)):
        row = by_key[("all", "PPO", mode)]
        assert row["runs"] == matrix.size
        assert (row["success_iqm"], row["success_ci_low"], row["success_ci_high"]) == (
            pytest.approx(_direct(matrix, REPS, 0), abs=1e-12)
        )


def test_rows_given_as_text_give_the_same_leaderboard() -> None:
    as_text = [
        {k: repr(v) if isinstance(v, float) else str(v) for k, v in r.items()} for r in _table()
    ]
    assert leaderboard.leaderboard_rows(as_text, reps=50) == leaderboard.leaderboard_rows(
        _table(), reps=50
    )


def test_baselines_that_differ_between_runs_are_refused() -> None:
    table = _table()
    table[1]["ccd_success_rate"] = 0.5
    with pytest.raises(ValueError, match="CCD results of the runs of n_links=3") as refused:
        leaderboard.leaderboard_rows(table, reps=10)
    # Runs evaluated before CCD went through solve_batch are one cause: the message says how
    # to evaluate them again.
    assert "nlink-train evaluate RUN_DIR" in str(refused.value)


@pytest.mark.parametrize(
    ("scores", "reps", "needle"),
    [([], 10, "non-empty"), ([0.5, math.nan], 10, "finite"), ([0.5], 0, "reps")],
)
def test_bad_input_is_refused(scores: list[float], reps: int, needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        leaderboard.iqm_interval(scores, reps=reps)
    if not scores:
        with pytest.raises(ValueError, match="at least one run"):
            leaderboard.leaderboard_rows([])


def test_write_leaderboard_writes_csv_markdown_and_the_profile(tmp_path: Path) -> None:
    board = leaderboard.write_leaderboard(_table(), tmp_path, reps=REPS)
    with board.csv_path.open(newline="") as handle:
        reader = csv.DictReader(handle)
        written = list(reader)
    assert tuple(reader.fieldnames or ()) == leaderboard.LEADERBOARD_COLUMNS
    assert len(written) == len(board.rows) == 10
    first = written[0]
    assert float(first["success_iqm"]) == board.rows[0]["success_iqm"]  # floats round-trip
    md = board.md_path.read_text()
    assert "| 3 | 10° | PPO | joints | 5 |" in md
    row = board.rows[0]
    low, high = round(100 * row["success_ci_low"]), round(100 * row["success_ci_high"])
    assert f"{100 * row['success_iqm']:.0f} % [{low} %, {high} %]" in md
    assert "| 3 | 10° | CCD | cyclic | - | 100 % (exact) | - | 31 (exact) |" in md
    assert f"{REPS} resamples" in md
    assert board.figure.read_bytes().startswith(PNG_SIGNATURE)
    assert not list(tmp_path.glob(".*partial*"))


def test_without_rliable_the_install_command_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("rliable", "rliable.library", "rliable.metrics"):
        monkeypatch.setitem(sys.modules, name, None)
    with pytest.raises(ImportError, match=r'pip install "nlink-chain\[stats\]"'):
        leaderboard.require_rliable()


def test_paired_statistics_get_the_iqm_and_ccd_is_exact(tmp_path: Path) -> None:
    ratios = [0.7, 0.9, 0.8, 1.2, 0.75]
    runs = [
        dict(
            row,
            median_ratio=ratios[row["seed"]],
            share_won=0.5,
            cycles_p90_capped=100.0 + row["seed"],
            ccd_cycles_p90_capped=120.0,
            split="test",
            eval_seed=500000,
            eval_episodes=300,
        )
        for row in _table()
        if row["action_mode"] == "cyclic" and row["n_links"] == 3
    ]
    rows = leaderboard.leaderboard_rows(runs, reps=REPS, seed=0)
    ppo = next(r for r in rows if r["policy"] == "PPO")
    want = leaderboard.iqm_interval(ratios, reps=REPS, seed=0)
    assert (ppo["ratio_iqm"], ppo["ratio_ci_low"], ppo["ratio_ci_high"]) == want
    assert ppo["won_iqm"] == 0.5 and ppo["p90_iqm"] == pytest.approx(102.0)
    ccd = next(r for r in rows if r["policy"] == "CCD")
    assert (ccd["ratio_iqm"], ccd["won_iqm"], ccd["p90_iqm"], ccd["ratio_ci_low"]) == (
        1.0, 0.0, 120.0, "",
    )  # fmt: skip
    board = leaderboard.write_leaderboard(runs, tmp_path, reps=REPS)
    md = board.md_path.read_text()
    assert "Episodes of every number: 300 episodes of the test split from seed 500000" in md
    assert "| ratio to CCD IQM [95 % CI] |" in md and "| 1 (exact) |" in md


def test_each_algorithm_gets_its_rows_per_task_beside_ccd_and_iccd(tmp_path: Path) -> None:
    # Two suite ids x PPO and SAC: one group per env id, each algorithm's IQM, CCD once.
    runs = []
    for env_id, n in (("NLinkChain-n10-cyclic-v0", 10), ("NLinkChain-n20-cyclic-v0", 20)):
        for algo, success in (("ppo", [0.2, 0.4, 0.6, 0.8]), ("sac", [0.0, 0.1, 0.1, 0.3])):
            for seed, value in enumerate(success):
                row = dict(_table()[0], env_id=env_id, algo=algo, n_links=n, seed=seed)
                row.update(action_mode="cyclic", success_rate=value, cycles_median=50.0 + seed)
                runs.append(row)
    rows = leaderboard.leaderboard_rows(runs, reps=REPS)
    assert [(r["env_id"], r["n_links"], r["policy"]) for r in rows] == [
        ("NLinkChain-n10-cyclic-v0", 10, "PPO"),
        ("NLinkChain-n10-cyclic-v0", 10, "SAC"),
        ("NLinkChain-n10-cyclic-v0", 10, "CCD"),
        ("NLinkChain-n10-cyclic-v0", 10, "iCCD"),
        ("NLinkChain-n20-cyclic-v0", 20, "PPO"),
        ("NLinkChain-n20-cyclic-v0", 20, "SAC"),
        ("NLinkChain-n20-cyclic-v0", 20, "CCD"),
        ("NLinkChain-n20-cyclic-v0", 20, "iCCD"),
        ("all", "all", "PPO"),
        ("all", "all", "SAC"),
    ]
    assert rows[0]["success_iqm"] == pytest.approx(0.5)  # the middle two of four seeds
    assert rows[1]["success_iqm"] == pytest.approx(0.1)
    assert rows[8]["runs"] == 8
    board = leaderboard.write_leaderboard(runs, tmp_path, reps=REPS)
    md = board.md_path.read_text()
    assert "| NLinkChain-n20-cyclic-v0 | 20 | 10° | SAC | cyclic | 4 |" in md
    assert board.figure.read_bytes().startswith(PNG_SIGNATURE)
