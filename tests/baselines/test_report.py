"""The report: results schema, the paper's times, tables and claims from real solves."""

from __future__ import annotations

import csv
import io
import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from baselines.report import (
    CSV_COLUMNS,
    PAPER_SECTION4,
    Grid,
    ResultRow,
    build_report,
    load_paper_times,
    make_figures,
    read_results,
)
from baselines.solve import solve, solve_path

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _write(path: Path, rows: list[ResultRow]) -> None:
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow(row.to_csv())


# --- the paper's times ---------------------------------------------------------------------


def test_paper_times_load_360_cells_of_tables_1_to_4():
    cells = load_paper_times()
    assert len(cells) == 360
    assert len({c.key for c in cells}) == 360
    for method in ("ccd", "iccd"):
        for task in ("point", "path"):
            mine = [c for c in cells if c.method == method and c.task == task]
            assert len(mine) == 90
            assert {c.n_links for c in mine} == set(range(10, 101, 10))
            assert {c.max_step_deg for c in mine} == {1.0, 10.0, 100.0}
            assert {c.index for c in mine} == {1, 2, 3}
    # time 0 means not reached: the paper's 19 zero cells.
    not_reached = [c for c in cells if not c.reached]
    assert len(not_reached) == 19
    assert all(c.time_s == 0.0 for c in not_reached)
    assert all(c.time_s > 0.0 for c in cells if c.reached)
    by_key = {c.key: c for c in cells}
    # Spot checks against the paper's printed tables.
    assert by_key[("ccd", "point", 1, 1.0, 10)].time_s == pytest.approx(0.053)
    assert by_key[("iccd", "path", 3, 100.0, 100)].time_s == pytest.approx(444.241)
    assert not by_key[("ccd", "point", 3, 100.0, 40)].reached
    assert by_key[("ccd", "point", 3, 100.0, 30)].reached


# --- the results schema --------------------------------------------------------------------


@pytest.mark.parametrize("task", ["point", "path", "shape"])
def test_result_row_round_trips_through_csv(tmp_path, task):
    if task == "path":
        result = solve_path("iccd", 6, 2, 10.0)
    else:
        result = solve("ccd", 7, 3, 10.0)
    row = ResultRow.from_result(task, 2, 10.0, result, keep_q=task == "shape")
    assert row.cycles == result.cycles and row.reached == result.reached
    assert row.n_links == result.n_links
    path = tmp_path / "results.csv"
    _write(path, [row])
    back, dropped = read_results(path)
    assert dropped == 0
    assert back == [row]
    if task == "shape":
        np.testing.assert_array_equal(np.asarray(back[0].q), result.q)  # exact round trip
    else:
        assert back[0].q is None


@given(
    st.floats(allow_nan=False, allow_infinity=False),
    st.floats(min_value=0.0, max_value=1e9),
    st.lists(st.floats(-10.0, 10.0), min_size=1, max_size=5),
)
def test_result_row_floats_round_trip_exactly(error, time_s, q):
    row = ResultRow(
        method="ccd", task="shape", index=2, max_step_deg=90.0, n_links=len(q), reached=False,
        cycles=3, final_error=error, time_s=time_s, joint_updates=3, position_updates=6,
        total_bend=abs(error), max_bend=0.5, crossings=0, extra={"k": [1, 2]}, q=tuple(q),
    )  # fmt: skip
    assert ResultRow.from_csv(row.to_csv()) == row


def test_from_csv_names_the_bad_column():
    row = ResultRow.from_result("point", 1, 10.0, solve("ccd", 4, 1, 10.0)).to_csv()
    for column, value, words in [
        ("cycles", "12x", "cycles"),
        ("reached", "yes", "reached"),
        ("task", "circle", "task"),
        ("extra", "{", "extra"),
        ("q", "0.1 0.2", "q"),
    ]:
        bad = dict(row, **{column: value})
        with pytest.raises(ValueError, match=words):
            ResultRow.from_csv(bad)
    missing = {k: v for k, v in row.items() if k != "max_cycles"}
    with pytest.raises(ValueError, match="max_cycles"):
        ResultRow.from_csv(missing)


def test_read_results_drops_a_line_cut_short_and_keeps_the_rest(tmp_path):
    rows = [ResultRow.from_result("point", 1, s, solve("ccd", 5, 1, s)) for s in (1.0, 10.0, 100.0)]
    shape = ResultRow.from_result("shape", 2, 90.0, solve("iccd", 8, 2, 90.0), keep_q=True)
    path = tmp_path / "results.csv"
    _write(path, [*rows, shape])
    text = path.read_text(encoding="utf-8")
    # Every cut inside the last line (a shape row: its q column is long) leaves 3 good rows.
    last_start = text.rindex("\n", 0, len(text) - 1) + 1
    for cut in range(last_start + 1, len(text) - 1, 7):
        path.write_text(text[:cut], encoding="utf-8")
        back, dropped = read_results(path)
        assert back == rows, cut
        assert dropped == 1, cut


def test_read_results_rejects_a_foreign_file(tmp_path):
    path = tmp_path / "results.csv"
    path.write_text("a,b,c\n1,2,3\n", encoding="utf-8")
    with pytest.raises(ValueError, match="not a results file"):
        read_results(path)


# --- the report and the figures from real solves --------------------------------------------


TINY = Grid(
    n_values=(10, 20),
    steps=(1.0, 100.0),
    indices=(1, 3),
    comparators=("dls",),
    shape_n=12,
    shape_steps=(1.0, 90.0, 180.0),
)


@pytest.fixture(scope="module")
def tiny_rows() -> list[ResultRow]:
    from baselines.evaluate import solve_key

    return [solve_key(key) for key in TINY.keys()]


def _cells(report: str, heading: str) -> dict[tuple[str, str], list[str]]:
    """(row label, sub-row) -> cells of the table under the first heading containing ``heading``."""
    start = report.index(heading)
    lines = report[start:].splitlines()
    table = []
    for line in lines[1:]:
        if line.startswith("### ") or line.startswith("## "):
            break
        if line.startswith("|") and not line.startswith("|---"):
            table.append([c.strip() for c in line.strip("|").split("|")])
    cells: dict[tuple[str, str], list[str]] = {}
    label = ""
    for row in table[1:]:
        label = row[0] or label
        cells[(label, row[1])] = row[2:]
    return cells


def test_report_tables_hold_every_row_in_the_paper_layout(tiny_rows):
    text = build_report(tiny_rows, TINY)
    for number, method, task in ((1, "ccd", "point"), (2, "ccd", "path"), (3, "iccd", "point"),
                                 (4, "iccd", "path")):  # fmt: skip
        cells = _cells(text, f"### Table {number}:")
        for row in (r for r in tiny_rows if r.method == method and r.task == task):
            label = f"{'Path' if task == 'path' else 'Point'} {row.index} {row.max_step_deg:g}°"
            column = TINY.n_values.index(row.n_links)
            cycles = cells[(label, "cycles")][column]
            expected = str(row.cycles) if row.reached else f"not reached ({row.cycles})"
            assert cycles.removesuffix(" †") == expected
            assert cells[(label, "position updates")][column] == str(row.position_updates)
    cells = _cells(text, "### damped least squares")
    for row in (r for r in tiny_rows if r.method == "dls"):
        label = f"Point {row.index} {row.max_step_deg:g}°"
        assert cells[(label, "cycles")][TINY.n_values.index(row.n_links)].startswith(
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


def test_report_agreement_counts_match_the_rows(tiny_rows):
    text = build_report(tiny_rows, TINY)
    paper = {c.key: c for c in load_paper_times()}
    for number, method, task in ((1, "ccd", "point"), (2, "ccd", "path"), (3, "iccd", "point"),
                                 (4, "iccd", "path")):  # fmt: skip
        mine = [r for r in tiny_rows if r.method == method and r.task == task]
        agree = sum(r.reached == paper[r.key].reached for r in mine)
        assert re.search(rf"\| Table {number} \([^)]*\) \| {agree} / {len(mine)} \|", text)


def test_report_states_every_claim_with_a_verdict(tiny_rows):
    text = build_report(tiny_rows, TINY)
    for claim in range(1, 6):
        assert f"### Claim {claim}:" in text
    claims = text[text.index("## The paper's claims") : text.index("## Comparators")]
    assert len(re.findall(r"\*\*(confirms|refutes|undecided)\*\*", claims)) >= 10
    assert "position updates" in claims and "wall time" in claims
    assert "The paper's times follow our **" in claims
    # Section 4's counts: the paper's numbers beside ours, one row per method and step.
    section4 = _cells(text, "### Claim 5:")
    assert len(section4) == len(PAPER_SECTION4)
    assert section4[("CCD", "1°")][0] == "8207"
    assert section4[("CCD", "90°")][0] == "not reached"
    assert section4[("iCCD", "180°")][0] == "32500"


def test_figures_are_png_files_and_shapes_need_q(tmp_path, tiny_rows):
    figures = make_figures(tmp_path, tiny_rows, TINY)
    names = sorted(p.name for p in figures.values())
    assert names == sorted(
        [
            "fig2_ccd_points.png", "fig3_ccd_paths.png", "fig4_iccd_points.png",
            "fig5_iccd_paths.png", "comparators_points.png", "fig6_ccd_shapes.png",
            "fig7_iccd_shapes.png", "fig8_ccd_vs_iccd.png",
        ]
    )  # fmt: skip
    for path in figures.values():
        data = path.read_bytes()
        assert data.startswith(PNG_SIGNATURE) and len(data) > 5000
    shape = next(r for r in tiny_rows if r.task == "shape")
    assert shape.q is not None and len(shape.q) == TINY.shape_n
    assert all(math.isfinite(v) for v in shape.q)


def test_csv_columns_hold_at_least_the_required_fields():
    required = (
        "method task index max_step_deg n_links reached cycles final_error time_s "
        "joint_updates position_updates total_bend max_bend crossings"
    ).split()
    assert set(required) <= set(CSV_COLUMNS)
    # The free-form columns last, after the fixed ones.
    assert CSV_COLUMNS[-2:] == ("extra", "q")
    assert next(csv.reader(io.StringIO(",".join(CSV_COLUMNS)))) == list(CSV_COLUMNS)
