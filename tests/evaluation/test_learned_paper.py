"""``nlink-eval paper --learned``: learned.csv, the report's rows and claims, resume, refusals."""

from __future__ import annotations

import csv
import io
import math
import re
import shutil
from pathlib import Path

import pytest

from baselines.evaluation.cli import main
from baselines.evaluation.distribution import read_distribution
from baselines.evaluation.grid import QUICK_GRID, Grid
from baselines.evaluation.learned_paper import (
    LEARNED_COLUMNS,
    LEARNED_NAME,
    LearnedRow,
    evaluate_unit,
    load_suite,
    policy_identity,
    read_learned,
)
from baselines.evaluation.report import build_report
from baselines.evaluation.report.learned import LearnedReport
from baselines.evaluation.results_csv import read_results
from baselines.evaluation.runner import RESULTS_NAME

torch = pytest.importorskip("torch")

PROVENANCE = {"note": "zero head: CCD's own rule", "seed": 0}


def _policy(folder: Path, gain: float = 0.0, steps: tuple[float, ...] = (10.0,)) -> Path:
    """A policy whose head is zero but for the gain bias: ``a = c (1 + gain)``."""
    from baselines.learned import CyclicActor, LearnedSettings, save_learned

    actor = CyclicActor([16, 16], "tanh", math.radians(10.0))
    with torch.no_grad():
        actor.head.weight.zero_()
        actor.head.bias.zero_()
        actor.head.bias[0] = gain
    settings = LearnedSettings(net_arch=(16, 16), max_step_deg=steps, provenance=PROVENANCE)
    return save_learned(actor, settings, folder)


@pytest.fixture(scope="module")
def zero_policy(tmp_path_factory) -> Path:
    return _policy(tmp_path_factory.mktemp("policy") / "zero")


@pytest.fixture(scope="module")
def learned_run(tmp_path_factory, zero_policy) -> Path:
    """``nlink-eval paper --quick --learned --learned-dir <zero head>`` (copy it to modify)."""
    out = tmp_path_factory.mktemp("paper") / "learned"
    argv = ["paper", "--quick", "--no-progress", "--learned", "--learned-dir", str(zero_policy)]
    assert main([*argv, "--out", str(out)]) == 0
    return out


def _learned_rows(path: Path) -> list[LearnedRow]:
    rows, dropped = read_learned(path)
    assert dropped == 0
    return rows


def test_learned_csv_has_one_row_per_supported_cell(learned_run, zero_policy):
    path = learned_run / LEARNED_NAME
    with path.open(newline="", encoding="utf-8") as handle:
        assert tuple(next(csv.reader(handle))) == LEARNED_COLUMNS
    rows = _learned_rows(path)
    identity = policy_identity(zero_policy)
    # Only 10° of the quick grid's 1°, 10°, 100° is supported: 2 sizes x 3 points.
    expected = {(identity, n, 10.0, p) for n in QUICK_GRID.n_values for p in QUICK_GRID.indices}
    assert [r.key for r in rows if r.key in expected] == [r.key for r in rows]
    assert {r.key for r in rows} == expected and len(rows) == len(expected)
    for row in rows:
        assert (row.method, row.schedule, row.error_limit) == ("learned", "ccd", 0.01)
        assert row.max_cycles == 10000 * row.n_links
        assert row.provenance == PROVENANCE
        assert row.joint_updates <= row.cycles and row.time_s >= 0.0
        assert row.violations() == []


def test_a_zero_head_policy_reaches_what_ccd_reaches(learned_run):
    results, _ = read_results(learned_run / RESULTS_NAME)
    ccd = {(r.n_links, r.index): r for r in results
           if (r.method, r.task, r.max_step_deg) == ("ccd", "point", 10.0)}  # fmt: skip
    for row in _learned_rows(learned_run / LEARNED_NAME):
        solved = ccd[(row.n_links, row.point)]
        assert row.reached == solved.reached
        assert row.final_error < 0.01
        if row.n_links == 10:  # CCD's own rule through the env: the same count at small n
            assert row.cycles == solved.cycles


def test_the_report_has_the_learned_rows_and_where_it_stands(learned_run, zero_policy):
    text = (learned_run / "report.md").read_text(encoding="utf-8")
    identity = policy_identity(zero_policy)
    assert "## The learned policy on the paper's points" in text
    assert "### The learned policy at 10°, points" in text
    assert "### The learned policy at 1°" not in text
    assert text.count("| learned cycles |") == len(QUICK_GRID.indices)
    assert identity in text and "zero head" in text
    assert "max step 1°, 100° (the policy supports 10°)" in text
    assert "paths are not evaluated for the learned policy" in text
    claims = text.split("## The paper's claims against our numbers", 1)[1]
    standing = claims.split("### Where the learned policy stands", 1)[1]
    standing = standing.split("### Where the times come from", 1)[0]
    sentence = re.search(r"- At 10°, on 6 point cells .*\.", standing)
    assert sentence is not None, standing
    assert "reached 6 of 6" in sentence.group(0)
    assert "against CCD it needs fewer cycles in **" in sentence.group(0)
    assert "Not evaluated, as the policy does not support them: max step 1°, 100°" in standing
    assert "- learned policy: policy " + identity in text


def test_without_learned_the_report_is_the_same_less_the_learned_parts(learned_run, zero_policy):
    rows, _ = read_results(learned_run / RESULTS_NAME)
    study, _ = read_distribution(learned_run / "distribution.csv")
    suite = load_suite(QUICK_GRID, zero_policy)
    learned = LearnedReport.from_suite(suite, _learned_rows(learned_run / LEARNED_NAME))
    plain = build_report(rows, QUICK_GRID, distribution=study)
    full = build_report(rows, QUICK_GRID, distribution=study, learned=learned)
    assert "learned" not in plain.lower()
    head, rest = full.split("## The learned policy on the paper's points\n", 1)
    _, rest = rest.split("## The paper's claims against our numbers\n", 1)
    before, rest = rest.split("### Where the learned policy stands\n", 1)
    _, after = rest.split("### Where the times come from\n", 1)
    stripped = (
        head + "## The paper's claims against our numbers\n" + before
        + "### Where the times come from\n" + after
    )  # fmt: skip
    assert stripped == plain


def _parse(line: str) -> LearnedRow:
    return LearnedRow.from_csv(dict(zip(LEARNED_COLUMNS, next(csv.reader([line])), strict=True)))


def _line(row: LearnedRow, **changes: str) -> str:
    buffer = io.StringIO()
    csv.DictWriter(buffer, fieldnames=LEARNED_COLUMNS).writerow({**row.to_csv(), **changes})
    return buffer.getvalue()


def test_resume_keeps_finished_rows_and_reruns_missing_and_stale_ones(
    learned_run, zero_policy, tmp_path, capsys, no_report
):
    out = tmp_path / "resumed"
    shutil.copytree(learned_run, out)
    path = out / LEARNED_NAME
    original = {r.key: r for r in _learned_rows(path)}
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    # Line 2 ran under another cap (stale), line 3 has a provenance edited by hand (not the
    # policy's), the last line was cut short by an interruption.
    stale, edited, cut = _parse(lines[1]), _parse(lines[2]), _parse(lines[-1])
    lines[1] = _line(stale, max_cycles=str(stale.max_cycles + 1))
    lines[2] = _line(edited, provenance='{"note": "edited by hand", "seed": 0}')
    lines[-1] = lines[-1][: len(lines[-1]) // 2]
    path.write_text("".join(lines), encoding="utf-8")
    argv = ["paper", "--quick", "--no-progress", "--resume", "--learned-dir", str(zero_policy)]
    capsys.readouterr()
    assert main([*argv, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "0 solves run" in printed
    assert "learned: 3 episodes run, 3 resumed (6 rows" in printed
    assert "dropped 3 line(s) of the old learned.csv" in printed
    assert "line 2: run under other settings (max_cycles" in printed
    assert "line 3: run under other settings (provenance that is not the policy's)" in printed
    rows = _learned_rows(path)
    assert {r.key for r in rows} == set(original) and len(rows) == len(original)
    assert all(row.provenance == PROVENANCE for row in rows)
    for row in rows:
        old = original[row.key]
        if row.key in (stale.key, edited.key, cut.key):  # run again: the same episode
            assert (row.cycles, row.reached, row.final_error) == (
                old.cycles, old.reached, old.final_error,
            )  # fmt: skip
        else:
            assert row == old  # kept as it was, its time included


@pytest.mark.parametrize("case", ["missing", "no_weights", "unsupported", "shipped", "foreign"])
def test_a_missing_or_unsupported_policy_exits_2_before_any_work(
    case, tmp_path, capsys, monkeypatch, zero_policy
):
    from baselines import learned
    from baselines.evaluation import runner

    def no_work(*args, **kwargs):
        raise AssertionError("work ran before the policy was checked")

    monkeypatch.setattr(runner, "solve_key", no_work)
    out = tmp_path / "out"
    argv = ["paper", "--quick", "--no-progress", "--out", str(out)]
    if case == "missing":
        argv += ["--learned-dir", str(tmp_path / "nowhere")]
        message = "does not exist"
    elif case == "no_weights":
        folder = tmp_path / "half"
        folder.mkdir()
        shutil.copy(zero_policy / learned.SETTINGS_FILE, folder)
        argv += ["--learned-dir", str(folder)]
        message = "no learned policy file"
    elif case == "unsupported":
        folder = _policy(tmp_path / "five", steps=(5.0,))
        argv += ["--learned-dir", str(folder)]
        message = "supports none of the grid's max steps (1, 10, 100 deg)"
    elif case == "shipped":
        monkeypatch.setattr(learned, "LEARNED_DIR", tmp_path)
        argv += ["--learned"]
        message = "no learned policy file"
    else:
        out.mkdir()
        (out / LEARNED_NAME).write_text("a,b\n1,2\n", encoding="utf-8")
        argv += ["--resume", "--learned-dir", str(zero_policy)]
        message = "is not a learned-policy file written by nlink-eval"
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    if case == "foreign":  # refused while the outputs were prepared, before any solve
        assert read_results(out / RESULTS_NAME) == ([], 0)
    else:  # refused before the output directory was touched
        assert not out.exists()


def test_a_policy_that_never_moves_runs_to_the_cap(tmp_path):
    frozen = _policy(tmp_path / "frozen", gain=-1.0)  # a = c (1 - 1) = 0: no joint moves
    grid = Grid(n_values=(6,), steps=(10.0,), cycles_per_link=40)
    suite = load_suite(grid, frozen)
    rows: list[LearnedRow] = []
    evaluate_unit(suite, grid, 6, {10.0: [1, 2, 3]}, rows.append)
    assert sorted(r.point for r in rows) == [1, 2, 3]
    for row in rows:
        assert (row.reached, row.cycles, row.max_cycles, row.joint_updates) == (False, 240, 240, 0)
        assert row.final_error == pytest.approx(math.dist((6.0, 0.0), _point(row.point, 6)))
        assert row.violations() == []


def _point(index: int, n: int) -> tuple[float, float]:
    return ({1: n / 2, 2: 0.0, 3: -n / 2}[index], n / 2)


def test_an_impossible_row_is_refused_naming_the_rule():
    row = LearnedRow(
        method="learned", policy="sha256:0", n_links=10, max_step_deg=10.0, point=1,
        reached=False, cycles=5, final_error=1.0, time_s=0.0, joint_updates=5,
        schedule="ccd", error_limit=0.01, max_cycles=100000,
    )  # fmt: skip
    assert row.violations() == ["a row not reached must have run its cap"]
    with pytest.raises(ValueError, match="must have run its cap"):
        LearnedRow.from_csv(row.to_csv())


def test_a_learned_directory_in_a_symlink_loop_is_named_as_one(tmp_path: Path) -> None:
    loop_a, loop_b = tmp_path / "loop_a", tmp_path / "loop_b"
    loop_a.symlink_to(loop_b)
    loop_b.symlink_to(loop_a)
    with pytest.raises(ValueError, match=r"learned policy directory '.*loop_a' is a symlink loop"):
        load_suite(QUICK_GRID, loop_a)
