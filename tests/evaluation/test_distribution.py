"""The distribution study: its rows on the quick grid, its seeds, its resume rules, its report."""

from __future__ import annotations

import csv
import dataclasses
import io
import re
from pathlib import Path

import numpy as np
import pytest

from baselines.batch import solve_batch
from baselines.evaluation.cli import main
from baselines.evaluation.distribution import (
    DISTRIBUTION_COLUMNS,
    DISTRIBUTION_NAME,
    DistributionRow,
    cell_targets,
    expected_keys,
    moved_points,
    percentile_of,
    read_distribution,
    run_unit,
    scan_distribution,
    write_distribution,
)
from baselines.evaluation.grid import QUICK_GRID, Grid
from baselines.evaluation.report import build_report, make_figures
from baselines.evaluation.results_csv import read_results
from baselines.evaluation.runner import RESULTS_NAME, run_paper
from chain_env.task import paper_point
from tests.evaluation.report_text import section

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
SMALL = Grid(
    n_values=(4, 6),
    steps=(10.0, 100.0),
    indices=(1, 3),
    comparators=(),
    shape_n=4,
    shape_steps=(90.0,),
    targets=20,
    sensitivity_directions=5,
)


def _rows(path: Path) -> list[DistributionRow]:
    rows, dropped = read_distribution(path)
    assert dropped == 0
    return rows


# --- the study on the quick grid ----------------------------------------------------------


def test_the_quick_run_writes_every_row_of_the_study_with_sane_statistics(quick_run):
    path = quick_run / DISTRIBUTION_NAME
    with path.open(newline="", encoding="utf-8") as handle:
        assert tuple(next(csv.reader(handle))) == DISTRIBUTION_COLUMNS
    rows = _rows(path)
    grid = QUICK_GRID
    # One targets row and one sensitivity row per paper point, per method, step and n.
    per_cell = 1 + len(grid.indices)
    assert len(rows) == len(grid.methods) * len(grid.steps) * len(grid.n_values) * per_cell
    assert [r.key for r in rows] == [key for n in grid.n_values for key in expected_keys(grid, n)]
    targets = [r for r in rows if r.study == "targets"]
    points = [r for r in rows if r.study == "sensitivity"]
    assert {r.samples for r in targets} == {grid.targets} == {100}
    assert {r.samples for r in points} == {grid.sensitivity_directions} == {100}
    assert {r.radius for r in points} == {1e-9} and {r.seed for r in rows} == {grid.seed}
    for row in rows:
        assert row.violations() == []
        assert row.max_cycles == grid.cap(row.n_links) and row.error_limit == grid.error_limit
        assert 0.0 <= row.success_rate <= 1.0
        assert row.cycles_min <= row.cycles_median <= row.cycles_max
    for row in points:
        assert row.point_percentile is not None and 0.0 <= row.point_percentile <= 100.0
        assert row.differ is not None and 0 <= row.differ <= row.samples
    # Paired: at each cell the two methods' wins and ties make up the targets.
    for step in grid.steps:
        for n in grid.n_values:
            ccd, iccd = (
                next(r for r in targets if r.key == (m, "targets", 0, step, n))
                for m in ("ccd", "iccd")
            )
            for field in ("wins_cycles", "wins_updates"):
                assert getattr(ccd, field) + getattr(iccd, field) <= grid.targets
    # The unmoved points are the paper's cells of results.csv, solved again in the batch.
    results = {r.key: r for r in read_results(quick_run / RESULTS_NAME)[0]}
    for row in points:
        paper = results[(row.method, "point", row.index, row.max_step_deg, row.n_links)]
        assert (row.point_cycles, row.point_reached) == (paper.cycles, paper.reached)


def test_a_targets_row_summarises_the_solves_of_its_cell(quick_run):
    n, step = 10, 10.0
    row = next(
        r for r in _rows(quick_run / DISTRIBUTION_NAME) if r.key == ("iccd", "targets", 0, step, n)
    )
    batch = solve_batch("iccd", n, cell_targets(QUICK_GRID, n), step, workers=1)
    cycles = batch.cycles.astype(float)
    assert row.reached == int(batch.reached.sum())
    assert (row.cycles_min, row.cycles_max) == (int(cycles.min()), int(cycles.max()))
    assert row.cycles_median == float(np.median(cycles))
    assert row.cycles_p90 == pytest.approx(float(np.percentile(cycles, 90)))
    assert row.cycles_iqr == pytest.approx(np.subtract(*np.percentile(cycles, [75, 25])))
    # The paper point's percentile is its mid-rank among these targets.
    point = next(
        r
        for r in _rows(quick_run / DISTRIBUTION_NAME)
        if r.key == ("iccd", "sensitivity", 1, step, n)
    )
    assert point.point_percentile == percentile_of(point.point_cycles, cycles)


# --- seeds, directions, percentiles --------------------------------------------------------


def test_targets_are_seeded_per_n_and_shared_by_every_method_and_step():
    a = cell_targets(QUICK_GRID, 20)
    assert np.array_equal(a, cell_targets(QUICK_GRID, 20))
    assert not np.array_equal(a[:10], cell_targets(QUICK_GRID, 10)[:10])
    assert not np.array_equal(a, cell_targets(dataclasses.replace(QUICK_GRID, seed=1), 20))
    assert (np.hypot(*a.T) <= 20).all()
    seen: list[tuple[str, float, np.ndarray]] = []

    def recording(method, n, targets, step, **settings):
        seen.append((method, step, np.array(targets)))
        assert settings["max_cycles"] == SMALL.cap(n) and settings["workers"] == 1
        return solve_batch(method, n, targets, step, **settings)

    rows = run_unit(SMALL, 4, workers=1, solver=recording)
    assert [(m, s) for m, s, _ in seen] == [(m, s) for s in SMALL.steps for m in SMALL.methods]
    first = seen[0][2]
    assert all(np.array_equal(t, first) for _, _, t in seen)  # one set of targets, paired
    k, d = SMALL.targets, SMALL.sensitivity_directions
    assert first.shape == (k + len(SMALL.indices) * (1 + d), 2)
    assert np.array_equal(first[:k], cell_targets(SMALL, 4))
    assert np.array_equal(first[k], paper_point(1, np.ones(4)))
    assert np.array_equal(first[k + 1 : k + 1 + d], moved_points(SMALL, 4, 1))
    assert [r.key for r in rows] == expected_keys(SMALL, 4)


def test_moved_points_lie_at_the_radius_in_seeded_directions():
    moved = moved_points(QUICK_GRID, 20, 3)
    assert moved.shape == (100, 2)
    distance = np.hypot(*(moved - paper_point(3, np.ones(20))).T)
    np.testing.assert_allclose(distance, 1e-9, rtol=1e-5)
    assert np.array_equal(moved, moved_points(QUICK_GRID, 20, 3))
    offsets = moved - paper_point(3, np.ones(20))
    assert not np.array_equal(
        offsets, moved_points(QUICK_GRID, 20, 1) - paper_point(1, np.ones(20))
    )
    assert len({tuple(p) for p in moved}) == 100


def test_percentile_of_is_the_mid_rank_between_0_and_100():
    sample = [10, 20, 20, 30]
    assert percentile_of(5, sample) == 0.0
    assert percentile_of(35, sample) == 100.0
    assert percentile_of(20, sample) == 50.0  # one below, two equal: (1 + 1) / 4
    assert percentile_of(10, sample) == 12.5
    assert percentile_of(7, [7, 7, 7]) == 50.0  # all tied: the middle
    with pytest.raises(ValueError, match="empty"):
        percentile_of(1, [])


@pytest.mark.parametrize(
    ("changes", "name"),
    [
        ({"targets": -1}, "targets"),
        ({"targets": 1.5}, "targets"),
        ({"seed": -3}, "seed"),
        ({"sensitivity_directions": 0}, "sensitivity_directions"),
        ({"sensitivity_radius": 0.0}, "sensitivity_radius"),
        ({"sensitivity_radius": float("nan")}, "sensitivity_radius"),
    ],
)
def test_the_grid_refuses_study_settings_out_of_range(changes, name):
    with pytest.raises(ValueError, match=name):
        dataclasses.replace(QUICK_GRID, **changes)


# --- the schema ------------------------------------------------------------------------------


def _record(row: DistributionRow, **changes: str) -> str:
    buffer = io.StringIO()
    csv.DictWriter(buffer, fieldnames=DISTRIBUTION_COLUMNS).writerow({**row.to_csv(), **changes})
    return buffer.getvalue()


def test_rows_round_trip_and_impossible_rows_are_dropped_with_their_reason(tmp_path):
    rows = run_unit(SMALL, 4, workers=1)
    path = tmp_path / DISTRIBUTION_NAME
    write_distribution(path, rows)
    assert _rows(path) == rows
    target, point = rows[0], rows[1]
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    lines[1] = _record(target, success_rate="0.5")
    lines[2] = _record(point, point_percentile="120.0")
    lines[3] = _record(point, point_cycles="")
    lines[4] = _record(target, cycles_median=str(target.cycles_max + 1))
    path.write_text("".join(lines) + "ccd,targets,0", encoding="utf-8")  # and one cut short
    kept, dropped = scan_distribution(path)
    assert [n for n, _ in kept] == list(range(6, len(rows) + 2))
    reasons = [d.reason for d in dropped]
    assert "success_rate must be reached / samples" in reasons[0]
    assert "'point_percentile': 120.0 is not in [0.0, 100.0]" in reasons[1]
    assert "point columns must be filled" in reasons[2]
    assert "<= cycles_max" in reasons[3]
    assert "cut short" in reasons[4]


# --- resume ---------------------------------------------------------------------------------


@pytest.fixture
def fast_figures(monkeypatch):
    """The paper's figures (tested elsewhere) are not drawn; the distribution's is."""
    from baselines.evaluation.report import figures as module

    for name in ("_series_figure", "_comparator_figure"):
        monkeypatch.setattr(module, name, lambda *args: None)
    monkeypatch.setattr(module, "_shape_figures", lambda *args: {})


def test_resume_keeps_current_units_and_reruns_missing_or_stale_ones(tmp_path, no_report):
    out = tmp_path / "study"
    first = run_paper(out, grid=SMALL, progress=False)
    path = out / DISTRIBUTION_NAME
    clean = _rows(path)
    assert (first.units_computed, first.units_resumed) == (2, 0)
    assert [r.key for r in first.distribution_rows] == [r.key for r in clean]
    # Complete: nothing to do, the file unchanged.
    before = path.read_bytes()
    again = run_paper(out, grid=SMALL, resume=True, progress=False)
    assert (again.units_computed, again.units_resumed, again.computed) == (0, 2, 0)
    assert path.read_bytes() == before
    # Interrupted mid-write in the second unit, and one row of the first run under another
    # seed: both units run again, each whole, and give the clean rows.
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    per_unit = len(expected_keys(SMALL, 4))
    lines[3] = _record(clean[2], seed="7")
    cut = lines[per_unit + 3]
    path.write_text("".join(lines[: per_unit + 3]) + cut[: len(cut) // 2], encoding="utf-8")
    resumed = run_paper(out, grid=SMALL, resume=True, progress=False)
    assert (resumed.units_computed, resumed.units_resumed) == (2, 0)
    notes = resumed.distribution_dropped_lines
    assert any("run under other settings (seed 7" in note for note in notes)
    assert any("cut short" in note for note in notes)
    assert any("its unit (n = 6) is run again" in note for note in notes)
    assert sorted(_rows(path), key=lambda r: r.key) == sorted(clean, key=lambda r: r.key)
    # Another K: every unit is stale.
    fewer = run_paper(out, grid=SMALL, resume=True, progress=False, targets=10)
    assert (fewer.units_computed, fewer.units_resumed) == (2, 0)
    assert {r.samples for r in _rows(path) if r.study == "targets"} == {10}
    # Without --resume the file is replaced.
    replaced = run_paper(out, grid=SMALL, progress=False)
    assert (replaced.units_computed, replaced.units_resumed) == (2, 0)
    assert _rows(path) == clean


def test_zero_targets_skip_the_study(tmp_path, fast_figures):
    out = tmp_path / "none"
    run = run_paper(out, grid=SMALL, progress=False)
    assert run.distribution_rows
    kept = run_paper(out, grid=SMALL, progress=False, resume=True, targets=0)
    assert (kept.units_computed, kept.distribution_rows) == (0, ())
    assert len(_rows(out / DISTRIBUTION_NAME)) == len(run.distribution_rows)  # left as it was
    text = (out / "report.md").read_text(encoding="utf-8")
    assert "Not run in this evaluation (0 random targets per cell, `--targets 0`)" in text
    assert not (out / "figures" / "distribution.png").exists()
    skipped = run_paper(out, grid=SMALL, progress=False, targets=0)
    assert _rows(out / DISTRIBUTION_NAME) == [] and skipped.study_workers == 0


def test_the_cli_validates_targets_and_passes_workers(tmp_path, capsys, monkeypatch, no_report):
    for bad in ("-1", "many", "2.5"):
        with pytest.raises(SystemExit) as exit_info:
            main(["paper", "--targets", bad])
        assert exit_info.value.code == 2
        assert "--targets" in capsys.readouterr().err
    from baselines import cores
    from baselines.evaluation import runner

    monkeypatch.setattr(runner, "QUICK_GRID", SMALL)
    monkeypatch.setattr(cores, "available_cores", lambda: 2)  # check_workers reads it there
    monkeypatch.setattr(runner, "available_cores", lambda: 2)  # the study's threads
    calls: list[object] = []
    real = runner.run_unit

    def recording(grid, n, workers=None):
        calls.append(workers)
        return real(grid, n, workers=1)

    monkeypatch.setattr(runner, "run_unit", recording)
    out = str(tmp_path / "cli")
    assert main(["paper", "--quick", "--no-progress", "--targets", "7", "--out", out]) == 0
    assert calls == [2, 2]  # every available core by default
    printed = capsys.readouterr().out
    assert "distribution: 2 of 2 sizes run, 0 resumed" in printed
    assert {r.samples for r in _rows(Path(out) / DISTRIBUTION_NAME) if r.study == "targets"} == {7}
    calls.clear()
    assert main(["paper", "--quick", "--no-progress", "--workers", "1", "--out", out]) == 0
    assert calls == [1, 1]


# --- the report --------------------------------------------------------------------------


def _fake(method, step, n, cycles, *, wins=0, grid=SMALL) -> list[DistributionRow]:
    """A unit's rows of one method and step where every sample takes ``cycles`` cycles."""
    common = {
        "method": method, "max_step_deg": step, "n_links": n, "seed": grid.seed,
        "error_limit": grid.error_limit, "max_cycles": grid.cap(n), "cycles_min": cycles,
        "cycles_p25": float(cycles), "cycles_median": float(cycles), "cycles_p75": float(cycles),
        "cycles_p90": float(cycles), "cycles_max": cycles, "updates_median": cycles * n / 2,
        "bend_median": 1.0 + step / 100 * (method == "ccd"),
    }  # fmt: skip
    small = step == min(grid.steps)
    rows = [
        DistributionRow(
            study="targets",
            index=0,
            samples=grid.targets,
            radius=0.0,
            reached=grid.targets,
            success_rate=1.0,
            shape_shift=None if small else (0.1 if method == "ccd" else 0.01),
            wins_cycles=wins,
            wins_updates=wins,
            **common,
        )
    ]
    rows += [
        DistributionRow(
            study="sensitivity",
            index=i,
            samples=5,
            radius=1e-9,
            reached=5,
            success_rate=1.0,
            point_cycles=cycles,
            point_reached=True,
            point_percentile=50.0,
            differ=0,
            **common,
        )
        for i in grid.indices
    ]
    return rows


def _study(winner: str) -> list[DistributionRow]:
    rows = []
    for step in SMALL.steps:
        for n in SMALL.n_values:
            for method in SMALL.methods:
                won = method == winner
                rows += _fake(
                    method, step, n, 100 if won else 300, wins=SMALL.targets if won else 0
                )
    return rows


@pytest.mark.parametrize("winner", ["ccd", "iccd"])
def test_the_claims_say_what_the_distribution_finds(winner):
    text = build_report([], SMALL, distribution=_study(winner))
    claim1 = section(text, "### Claim 1:")
    word = "confirms" if winner == "ccd" else "refutes"
    cells = len(SMALL.steps) * len(SMALL.n_values)
    total = cells * SMALL.targets
    paired = re.compile(
        r"paired (cycles|position updates): \*\*([a-z]+)\*\* \(CCD reached at the lower cost on "
        r"(\d+) of (\d+) targets, iCCD on (\d+)"
    )
    found = paired.findall(claim1)
    wins = (total, 0) if winner == "ccd" else (0, total)
    assert found == [
        (name, word, str(wins[0]), str(total), str(wins[1]))
        for name in ("cycles", "position updates")
    ]
    lower = (cells, 0) if winner == "ccd" else (0, cells)
    assert f"median cycles CCD lower in {lower[0]}, iCCD in {lower[1]}, tied in 0" in claim1
    # No rows of the paper's cells: the three points give no data.
    assert 'in our cycles the claim gets "no data" on the three points and "' in claim1
    assert "not tested (the study solves single targets, not paths)" in section(
        text, "### Claim 2:")  # fmt: skip
    # iCCD's shapes move less (0.01 against 0.1), CCD bends more at the large step.
    assert "smaller for iCCD at 2 of 2 sizes, for CCD at 0" in section(text, "### Claim 3:")
    assert "**confirms**" in section(text, "### Claim 4:")
    distribution = text[text.index("## Distribution over") : text.index("## The paper's claims")]
    assert "### CCD: cycles over random targets" in distribution
    assert "| 10° | success | 100 % | 100 % |" in distribution
    assert "| point 3 | 100 (50 %) | 100 (50 %) |" in distribution
    assert "All 16 counts are stable under such a move." in distribution


def test_the_three_points_and_the_distribution_are_set_side_by_side(tiny_grid, tiny_rows):
    grid = dataclasses.replace(tiny_grid, targets=20, sensitivity_directions=5)
    rows = [row for n in grid.n_values for row in run_unit(grid, n, workers=1)]
    text = build_report(tiny_rows, grid, distribution=rows)
    claim1 = section(text, "### Claim 1:")
    assert re.search(r"in our cycles the claim (holds|gets)", claim1)
    assert re.search(r"in our position updates the claim (holds|gets)", claim1)
    for claim in (3, 4):
        assert re.search(r"The claim (holds|gets) .*the shape study", section(
            text, f"### Claim {claim}:"))  # fmt: skip
    without = build_report(tiny_rows, grid)
    assert "On the distribution" not in without
    assert "No data: `distribution.csv` has no rows of this grid's study." in without


def test_the_figure_is_drawn_only_with_rows(tmp_path, tiny_grid, tiny_rows, fast_figures):
    grid = dataclasses.replace(tiny_grid, targets=20, sensitivity_directions=5)
    rows = [row for n in grid.n_values for row in run_unit(grid, n, workers=1)]
    figures = make_figures(tmp_path, tiny_rows, grid, distribution=rows)
    path = figures["Distribution: cycles over random targets"]
    assert path == tmp_path / "distribution.png"
    data = path.read_bytes()
    assert data.startswith(PNG_SIGNATURE) and len(data) > 5000
    # Without rows no figure, and an earlier one is removed (it would be out of date).
    assert "Distribution: cycles over random targets" not in make_figures(
        tmp_path, tiny_rows, grid)  # fmt: skip
    assert not path.exists()


def test_a_quick_report_links_the_distribution_figure(quick_run):
    text = (quick_run / "report.md").read_text(encoding="utf-8")
    assert "(figures/distribution.png)" in text
    assert "### Sensitivity: the paper's points moved by 1e-09" in text
    assert text.count("On the distribution") == 5  # one paragraph per claim


def test_bad_study_arguments_are_refused_before_any_solve(tmp_path, monkeypatch):
    from baselines.evaluation import runner

    def no_work(*args, **kwargs):
        raise AssertionError("work ran before the arguments were checked")

    monkeypatch.setattr(runner, "solve_key", no_work)
    monkeypatch.setattr(runner, "run_unit", no_work)
    with pytest.raises(ValueError, match="targets must be an integer >= 0, got -1"):
        run_paper(tmp_path / "a", grid=SMALL, targets=-1, progress=False)
    with pytest.raises(ValueError, match="workers must be an integer >= 1, got 0"):
        run_paper(tmp_path / "b", grid=SMALL, study_workers=0, progress=False)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / DISTRIBUTION_NAME).write_text("a,b\n1,2\n", encoding="utf-8")
    with pytest.raises(ValueError, match="is not a distribution file written by nlink-eval"):
        run_paper(foreign, grid=SMALL, resume=True, progress=False)
