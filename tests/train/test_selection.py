"""``train.selection``, ``ship_run``: a run is chosen on ``validation.csv``, never ``eval.csv``."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from chain_env.splits import TEST, VALIDATION
from train.eval_table import EVAL_CSV, EVAL_TABLE, VALIDATION_CSV, EvalRow
from train.selection import (
    GOAL_RATIO,
    SelectionError,
    choose_run,
    read_validation,
    write_selection,
)

SHIPPED = Path(__file__).resolve().parents[2] / "baselines" / "data" / "learned"


def _row(n: int, split: str, policy: str, success: float, ratio: float, p90: float) -> EvalRow:
    seed = VALIDATION.first_seed if split == "validation" else TEST.first_seed
    return EvalRow(
        n, split, seed, policy, "cyclic", "ccd", 10, round(10 * success), success, 50.0, 90.0,
        50.0, 1e-3, 1000, ratio, ratio, ratio, 0.5, 0.4, 0.6, 0.0, p90,
    )  # fmt: skip


def _run(root: Path, name: str, test: float, valid: float, *, validation: bool = True) -> Path:
    """A finished run whose PPO has the median ratio ``test`` on eval.csv, ``valid`` on
    validation.csv (success and tail as CCD's)."""
    run = root / name
    run.mkdir(parents=True)
    for split, ratio, file in (("test", test, EVAL_CSV), ("validation", valid, VALIDATION_CSV)):
        if file == VALIDATION_CSV and not validation:
            continue
        rows = [
            _row(n, split, policy, 1.0, 1.0 if policy != "PPO" else ratio, 100.0)
            for n in (10, 20)
            for policy in ("PPO", "CCD", "iCCD")
        ]
        EVAL_TABLE.write(run / file, rows)
    (run / "eval.md").write_text("# eval\n")
    return run


def test_the_run_is_chosen_on_validation_not_on_the_reported_split(tmp_path: Path) -> None:
    # "a" is the best on the test split, "b" on the validation split: "b" is chosen.
    a = _run(tmp_path, "a", test=0.5, valid=0.9)
    b = _run(tmp_path, "b", test=0.95, valid=0.7)
    selection = choose_run([a, b])
    assert selection.chosen.run == b
    assert selection.chosen.all_met and not selection.candidates[0].all_met
    assert selection.chosen.mean_ratio == pytest.approx(0.7) and 0.7 <= GOAL_RATIO


def test_goals_then_mean_ratio_then_order_break_ties(tmp_path: Path) -> None:
    a = _run(tmp_path, "a", test=1.0, valid=0.75)
    b = _run(tmp_path, "b", test=1.0, valid=0.6)
    c = _run(tmp_path, "c", test=1.0, valid=0.6)
    assert choose_run([a, b, c]).chosen.run == b
    # a tail worse than CCD's misses a goal, whatever the ratio
    rows = [
        _row(n, "validation", p, 1.0, 0.1 if p == "PPO" else 1.0, 500.0 if p == "PPO" else 100.0)
        for n in (10, 20)
        for p in ("PPO", "CCD")
    ]
    EVAL_TABLE.write(b / VALIDATION_CSV, rows)
    assert choose_run([a, b, c]).chosen.run == c


@pytest.mark.parametrize(
    ("damage", "needle"),
    [
        (lambda run: (run / VALIDATION_CSV).unlink(), "validation.csv' is missing"),
        (lambda run: (run / "eval.md").unlink(), "has no eval.md beside it"),
        (
            lambda run: shutil.copyfile(run / EVAL_CSV, run / VALIDATION_CSV),
            f"holds episodes of the test split from seed {TEST.first_seed}",
        ),
        (lambda run: (run / VALIDATION_CSV).write_text("x\r\n"), "cannot be read"),
    ],
)
def test_a_run_without_validation_numbers_is_refused_by_name(
    tmp_path: Path, damage, needle: str
) -> None:
    good = _run(tmp_path, "good", 1.0, 0.5)
    bad = _run(tmp_path, "bad", 1.0, 0.5)
    damage(bad)
    with pytest.raises(SelectionError, match="nlink-train evaluate RUN_DIR") as caught:
        choose_run([good, bad])
    assert str(bad) in str(caught.value) and needle in str(caught.value)
    with pytest.raises(SelectionError):
        read_validation(bad)


def test_write_selection_names_the_choice_or_why_there_is_none(tmp_path: Path) -> None:
    a = _run(tmp_path, "a", 0.5, 0.9)
    b = _run(tmp_path, "b", 0.9, 0.7)
    lone = _run(tmp_path, "lone", 0.5, 0.5, validation=False)
    path = write_selection(tmp_path / "selection.md", [("cyclic 10", [a, b]), ("joints", [lone])])
    text = path.read_text()
    assert "Chosen: `b`" in text and "| b (chosen) | 10 |" in text
    assert "## joints\n\nNo choice:" in text and "validation.csv' is missing" in text


def _shared_run(tmp_path: Path) -> Path:
    run = tmp_path / "run"
    shutil.copytree(SHIPPED, run / "learned")
    saved = json.loads((SHIPPED / "cyclic_shared.json").read_text())
    config = {"status": "trained", "timesteps": 1, "args": saved["provenance"]["args"]}
    (run / "config.json").write_text(json.dumps(config))
    return run


def test_ship_run_records_its_validation_selection_and_refuses_a_run_without(
    tmp_path: Path,
) -> None:
    from train.shared import ship_run

    run = _shared_run(tmp_path)
    target = tmp_path / "shipped"
    with pytest.raises(SelectionError, match=r"validation\.csv' is missing"):
        ship_run(run, target)
    assert not target.exists()  # refused before anything is written
    rows = [_row(20, s, p, 1.0, 0.8, 90.0) for s in ("test",) for p in ("PPO", "CCD")]
    EVAL_TABLE.write(run / EVAL_CSV, rows)
    EVAL_TABLE.write(run / VALIDATION_CSV, [_row(20, "validation", p, 1.0, 0.7, 90.0)
                                            for p in ("PPO", "CCD")])  # fmt: skip
    (run / "eval.md").write_text("# eval\n")
    ship_run(run, target)
    provenance = json.loads((target / "cyclic_shared.json").read_text())["provenance"]
    selection = provenance["selection"]
    assert selection["file"] == VALIDATION_CSV and selection["split"] == "validation"
    assert {r["split"] for r in selection["rows"]} == {"validation"}
    assert {r["split"] for r in provenance["evaluation"]} == {"test"}
