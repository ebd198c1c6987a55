"""``results.csv``: the schema derived from :class:`ResultRow`, exact round trips, cut lines."""

from __future__ import annotations

import csv
import dataclasses
import io
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from baselines.results_csv import (
    CSV_COLUMNS,
    KEY_COLUMNS,
    ResultAppender,
    ResultRow,
    read_results,
    write_results,
)
from baselines.solve import solve, solve_path
from chain_env.constants import DEFAULT_ERROR_LIMIT

HEADER = (
    "method,task,index,max_step_deg,n_links,reached,cycles,final_error,time_s,joint_updates,"
    "position_updates,total_bend,max_bend,crossings,waypoints,waypoints_reached,error_limit,"
    "max_cycles,extra,q\r\n"
)


def _write(path: Path, rows: list[ResultRow]) -> None:
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow(row.to_csv())


def _shape_row() -> ResultRow:
    return ResultRow(
        method="ccd", task="shape", index=2, max_step_deg=90.0, n_links=3, reached=False,
        cycles=30000, final_error=0.1, time_s=1.5e-05, joint_updates=30000,
        position_updates=60000, total_bend=2.0, max_bend=1.25, crossings=1, waypoints=1,
        waypoints_reached=0, error_limit=0.01, max_cycles=30000,
        extra={"joint_moves": 7, "a": [1, 2]}, q=(0.1, -0.2, 3.0),
    )  # fmt: skip


# --- the schema ----------------------------------------------------------------------------


def test_columns_are_the_fields_of_result_row_in_order():
    assert CSV_COLUMNS == tuple(f.name for f in dataclasses.fields(ResultRow))
    assert CSV_COLUMNS[: len(KEY_COLUMNS)] == KEY_COLUMNS
    assert HEADER == ",".join(CSV_COLUMNS) + "\r\n"


def test_csv_columns_hold_at_least_the_required_fields():
    required = (
        "method task index max_step_deg n_links reached cycles final_error time_s "
        "joint_updates position_updates total_bend max_bend crossings"
    ).split()
    assert set(required) <= set(CSV_COLUMNS)
    # The free-form columns last, after the fixed ones.
    assert CSV_COLUMNS[-2:] == ("extra", "q")
    assert next(csv.reader(io.StringIO(",".join(CSV_COLUMNS)))) == list(CSV_COLUMNS)


def test_the_bytes_written_are_pinned(tmp_path):
    # The format of every column type: str, int, the max step (:g), bool, float (repr), the
    # JSON object (sorted keys) and the joint angles (space-separated repr); CRLF rows.
    point = dataclasses.replace(_shape_row(), task="point", max_step_deg=1.0, reached=True,
                                extra={}, q=None)  # fmt: skip
    path = tmp_path / "results.csv"
    write_results(path, [_shape_row(), point])
    assert path.read_bytes().decode("utf-8") == (
        HEADER + "ccd,shape,2,90,3,False,30000,0.1,1.5e-05,30000,60000,2.0,1.25,1,1,0,0.01,30000,"
        '"{""a"": [1, 2], ""joint_moves"": 7}",0.1 -0.2 3.0\r\n'
        + "ccd,point,2,1,3,True,30000,0.1,1.5e-05,30000,60000,2.0,1.25,1,1,0,0.01,30000,{},\r\n"
    )
    assert not path.with_name("results.csv.tmp").exists()
    with ResultAppender(path) as appender:
        appender.write(point)
    assert read_results(path) == ([_shape_row(), point, point], 0)


def test_from_result_copies_the_solves_fields_as_python_values():
    result = solve("fabrik", 5, 2, 90.0)
    row = ResultRow.from_result("shape", 2, 90, result, keep_q=True)
    for name in CSV_COLUMNS:
        if name not in ("task", "index", "max_step_deg", "q", "extra"):
            assert getattr(row, name) == getattr(result, name), name
            assert type(getattr(row, name)) in (str, int, float, bool), name
    assert row.max_step_deg == 90.0 and isinstance(row.max_step_deg, float)
    assert row.extra == result.extra and type(row.extra) is dict
    assert row.q == tuple(result.q) and all(type(v) is float for v in row.q)
    assert ResultRow.from_result("point", 2, 90.0, result).q is None
    assert dataclasses.fields(ResultRow)[CSV_COLUMNS.index("error_limit")].default == (
        DEFAULT_ERROR_LIMIT
    )


# --- round trips ---------------------------------------------------------------------------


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
        ("extra", "[1]", "extra"),
        ("q", "0.1 0.2", "q"),
        ("q", "0.1 x 0.3 0.4", "q"),
        ("max_step_deg", "ten", "max_step_deg"),
    ]:
        bad = dict(row, **{column: value})
        with pytest.raises(ValueError, match=words):
            ResultRow.from_csv(bad)
    missing = {k: v for k, v in row.items() if k != "max_cycles"}
    with pytest.raises(ValueError, match="max_cycles"):
        ResultRow.from_csv(missing)
    with pytest.raises(ValueError, match="more fields"):
        ResultRow.from_csv({**row, None: ["surplus"]})  # type: ignore[dict-item]


# --- reading -------------------------------------------------------------------------------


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
