"""The report's tables: the paper's Tables 1-4 with our rows, the agreement, the comparators."""

from __future__ import annotations

import re

from baselines.evaluation.grid import Grid
from baselines.evaluation.report import build_report, load_paper_times
from baselines.evaluation.results_csv import ResultRow
from baselines.solve import solve
from tests.evaluation.report_text import cells as _cells

TABLES = ((1, "ccd", "point"), (2, "ccd", "path"), (3, "iccd", "point"), (4, "iccd", "path"))


def test_report_tables_hold_every_row_in_the_paper_layout(tiny_grid, tiny_rows):
    text = build_report(tiny_rows, tiny_grid)
    for number, method, task in TABLES:
        cells = _cells(text, f"### Table {number}:")
        for row in (r for r in tiny_rows if r.method == method and r.task == task):
            label = f"{'Path' if task == 'path' else 'Point'} {row.index} {row.max_step_deg:g}°"
            column = tiny_grid.n_values.index(row.n_links)
            cycles = cells[(label, "cycles")][column]
            expected = str(row.cycles) if row.reached else f"not reached ({row.cycles})"
            assert cycles.removesuffix(" †") == expected
            assert cells[(label, "position updates")][column] == str(row.position_updates)
    cells = _cells(text, "### damped least squares")
    for row in (r for r in tiny_rows if r.method == "dls"):
        label = f"Point {row.index} {row.max_step_deg:g}°"
        assert cells[(label, "cycles")][tiny_grid.n_values.index(row.n_links)].startswith(
            str(row.cycles) if row.reached else "not reached"
        )


def test_report_marks_not_reached_and_disagreement_with_the_paper():
    # The paper reached CCD point 3 at 100° with n = 10 (17.587 s); a cap of 5 cycles cannot.
    capped = solve("ccd", 10, 3, 100.0, max_cycles=5)
    assert not capped.reached
    row = ResultRow.from_result("point", 3, 100.0, capped)
    grid = Grid(n_values=(10,), steps=(100.0,), indices=(3,), comparators=(), shape_steps=())
    text = build_report([row], grid)
    cells = _cells(text, "### Table 1:")
    assert cells[("Point 3 100°", "cycles")] == ["not reached (5) †"]
    assert cells[("Point 3 100°", "time paper [s]")] == ["17.587"]
    assert (
        "Table 1, Point 3 100°, n = 10: paper reached in 17.587 s, ours not reached after 5" in text
    )
    # The paper's own "not reached" cells (time 0) are written out too.
    grid40 = Grid(n_values=(40,), steps=(100.0,), indices=(3,), comparators=(), shape_steps=())
    text40 = build_report([], grid40)
    assert _cells(text40, "### Table 1:")[("Point 3 100°", "time paper [s]")] == ["not reached"]
    assert _cells(text40, "### Table 1:")[("Point 3 100°", "cycles")] == ["–"]


def test_report_agreement_counts_match_the_rows(tiny_grid, tiny_rows):
    text = build_report(tiny_rows, tiny_grid)
    paper = {c.key: c for c in load_paper_times()}
    for number, method, task in TABLES:
        mine = [r for r in tiny_rows if r.method == method and r.task == task]
        agree = sum(r.reached == paper[r.key].reached for r in mine)
        assert re.search(rf"\| Table {number} \([^)]*\) \| {agree} / {len(mine)} \|", text)


def test_comparator_summary_counts_reached_cells(tiny_grid, tiny_rows):
    text = build_report(tiny_rows, tiny_grid)
    summary = [ln for ln in text.splitlines() if ln.startswith("| damped least squares |")]
    assert len(summary) == len(tiny_grid.steps)
    for line, step in zip(summary, tiny_grid.steps, strict=True):
        mine = [r for r in tiny_rows if r.method == "dls" and r.max_step_deg == step]
        assert f"| {sum(r.reached for r in mine)} / {len(mine)} |" in line
    no_comparators = Grid(n_values=(10,), steps=(1.0,), comparators=(), shape_steps=())
    assert "No comparators in this grid." in build_report([], no_comparators)
