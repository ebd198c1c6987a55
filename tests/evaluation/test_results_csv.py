"""``results.csv``: the schema derived from :class:`ResultRow`, exact round trips, cut lines."""

from __future__ import annotations

import csv
import dataclasses
import io
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from baselines.evaluation.results_csv import (
    CSV_COLUMNS,
    KEY_COLUMNS,
    RESULTS,
    ResultRow,
    read_results,
    scan_results,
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
                                final_error=0.005, waypoints_reached=1, extra={},
                                q=None)  # fmt: skip
    path = tmp_path / "results.csv"
    write_results(path, [_shape_row(), point])
    assert path.read_bytes().decode("utf-8") == (
        HEADER + "ccd,shape,2,90,3,False,30000,0.1,1.5e-05,30000,60000,2.0,1.25,1,1,0,0.01,30000,"
        '"{""a"": [1, 2], ""joint_moves"": 7}",0.1 -0.2 3.0\r\n'
        + "ccd,point,2,1,3,True,30000,0.005,1.5e-05,30000,60000,2.0,1.25,1,1,1,0.01,30000,{},"
        "\r\n"
    )
    assert [p.name for p in tmp_path.iterdir()] == ["results.csv"]  # no temporary file left
    with RESULTS.appender(path) as appender:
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
    # The codecs alone (validate=False): any finite float comes back bit for bit.
    row = ResultRow(
        method="ccd", task="shape", index=2, max_step_deg=90.0, n_links=len(q), reached=False,
        cycles=3, final_error=error, time_s=time_s, joint_updates=3, position_updates=6,
        total_bend=abs(error), max_bend=0.5, crossings=0, extra={"k": [1, 2]}, q=tuple(q),
    )  # fmt: skip
    assert ResultRow.from_csv(row.to_csv(), validate=False) == row


@given(
    st.floats(min_value=0.0, max_value=1e300),
    st.floats(min_value=0.0, max_value=1e9),
    st.lists(st.floats(-3.14159, 3.14159), min_size=3, max_size=6),
)
def test_possible_rows_round_trip_exactly_and_validate(error, time_s, q):
    reached = error < 0.01
    row = ResultRow(
        method="jt", task="shape", index=2, max_step_deg=90.0, n_links=len(q), reached=reached,
        cycles=3, final_error=error, time_s=time_s, joint_updates=3, position_updates=6,
        total_bend=1.0, max_bend=0.5, crossings=0, waypoints_reached=int(reached),
        max_cycles=100, extra={"k": [1, 2]}, q=tuple(q),
    )  # fmt: skip
    assert row.violations() == []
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


# --- the schema's value rules (resume must not keep an impossible row) ---------------------


def _point_row(**changes) -> dict[str, str]:
    row = ResultRow.from_result("point", 1, 10.0, solve("ccd", 4, 1, 10.0))
    assert row.violations() == []
    return {**row.to_csv(), **changes}


@pytest.mark.parametrize(
    ("changes", "words"),
    [
        ({"cycles": "-5"}, "cycles"),
        ({"time_s": "nan"}, "time_s"),
        ({"time_s": "-1.0"}, "time_s"),
        ({"final_error": "inf"}, "final_error"),
        ({"final_error": "-0.001"}, "final_error"),
        ({"final_error": "0.5"}, "reached must be final_error < error_limit"),
        ({"final_error": "0.01"}, "reached must be final_error < error_limit"),  # strict
        ({"reached": "False"}, "reached must be final_error < error_limit"),
        ({"error_limit": "0.0"}, "error_limit"),
        ({"error_limit": "nan"}, "error_limit"),
        ({"max_step_deg": "0"}, "max_step_deg"),
        ({"max_step_deg": "inf"}, "max_step_deg"),
        ({"index": "0"}, "index"),
        ({"index": "4"}, "index"),
        ({"n_links": "0"}, "n_links"),
        ({"waypoints": "0"}, "waypoints"),
        ({"waypoints_reached": "2"}, "waypoints_reached must be <= waypoints"),
        ({"waypoints_reached": "0"}, "reached must be waypoints_reached == waypoints"),
        ({"waypoints": "3", "waypoints_reached": "3"}, "1 waypoint"),
        ({"max_bend": "3.5"}, "max_bend"),
        ({"max_bend": "100.0"}, "max_bend"),
        ({"total_bend": "0.0", "max_bend": "0.5"}, "max_bend must be <= total_bend"),
        ({"total_bend": "1e9"}, "total_bend <= (n_links - 1) pi"),
        ({"crossings": "-1"}, "crossings"),
        ({"crossings": "4"}, "crossings must be <="),
        ({"q": "0.1 0.2 0.3 0.4"}, "q must hold n_links angles"),
        ({"joint_updates": "1"}, "joint_updates must equal cycles"),
        ({"position_updates": "0"}, "position_updates must lie in"),
        ({"max_cycles": "1"}, "cycles must be <= max_cycles"),
        ({"method": "fabrik", "max_cycles": "1"}, "cycles must be <= max_cycles"),  # any method
        ({"cycles": "9" * 30}, "cycles"),  # beyond int64
        ({"position_updates": str(2**63)}, "position_updates"),
    ],
)  # fmt: skip
def test_an_impossible_row_is_refused_naming_the_rule(changes, words):
    with pytest.raises(ValueError, match=re.escape(words)):
        ResultRow.from_csv(_point_row(**changes))
    ResultRow.from_csv(_point_row(**changes), validate=False)  # it parses: only the rules fail


def test_shape_rows_need_their_angles_and_wrapped_ones():
    shape = ResultRow.from_result("shape", 2, 90.0, solve("iccd", 4, 2, 90.0), keep_q=True)
    assert shape.violations() == []
    for q, words in (("", "q must hold"), ("0.1 0.2 0.3 4.0", "'q'"), ("0 0 0 nan", "'q'")):
        with pytest.raises(ValueError, match=re.escape(words)):
            ResultRow.from_csv({**shape.to_csv(), "q": q})
    unreached = {**_point_row(), "reached": "False", "final_error": "0.5", "waypoints_reached": "0"}
    with pytest.raises(ValueError, match="must have run its cap"):
        ResultRow.from_csv(unreached)


@pytest.mark.parametrize("method", ["ccd", "iccd", "jt", "dls", "fabrik", "two_joint"])
def test_every_row_a_solve_gives_is_possible(method):
    # Reached and not (small caps, an unreachable target), points and paths, shape rows.
    rows = [ResultRow.from_result("shape", 2, 90.0, solve(method, 6, 2, 90.0), keep_q=True)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the unreachable target warns
        for step, cap in ((1.0, 3), (10.0, 50), (100.0, None)):
            for index in (1, 2, 3):
                rows.append(
                    ResultRow.from_result(
                        "point", index, step, solve(method, 5, index, step, max_cycles=cap)
                    )
                )
                rows.append(
                    ResultRow.from_result(
                        "path", index, step, solve_path(method, 5, index, step, max_cycles=cap)
                    )
                )
        far = solve(method, 3, (10.0, 0.0), 10.0, max_cycles=40)
        rows.append(ResultRow.from_result("point", 1, 10.0, far))  # fmt: skip
    assert any(not row.reached for row in rows[:-1]) or method in ("fabrik", "two_joint")
    assert not rows[-1].reached
    for row in rows:
        assert row.violations() == [], (row.key, row.violations())


# --- reading line by line ------------------------------------------------------------------


def test_scan_drops_each_bad_line_exactly_and_keeps_every_good_row_after_it(tmp_path):
    good = [ResultRow.from_result("point", i, s, solve("ccd", 5, i, s))
            for i in (1, 2, 3) for s in (1.0, 10.0)]  # fmt: skip
    lines = [",".join(CSV_COLUMNS) + "\r\n"]
    record = good[0].to_csv()

    def line(**changes) -> str:
        buffer = io.StringIO()
        csv.DictWriter(buffer, fieldnames=CSV_COLUMNS).writerow({**record, **changes})
        return buffer.getvalue()

    bad = [
        line(extra='{"pad": "' + "x" * 200_000 + '"', q="0 0 0 0 0"),  # over 128 KiB, no q
        line(q="0.1 " * 70_000),  # over 128 KiB too, and 70000 angles for n_links=5
        line(cycles="-5"),
        line(time_s="nan"),
        line(final_error="inf"),
        line(final_error="0.5"),  # reached with an error over the limit
        'ccd,point,1,1,5,True,"unterminated\r\n',
        "ccd,point,1\r\n",  # too few fields
        line()[:-2] + ",surplus\r\n",  # too many
        "ccd,point,\x00,1\r\n",  # NUL
    ]
    for i, row in enumerate(good[:3]):
        lines.append(line(**row.to_csv()))
        lines.append(bad[i])
    lines.append("\r\n")  # a blank line is no row
    lines += bad[3:]
    for row in good[3:]:
        lines.append(line(**row.to_csv()))
    path = tmp_path / "results.csv"
    data = "".join(lines).encode("utf-8")
    data += b"ccd,point,1,\xff\xfe,5\r\n"  # not UTF-8
    data += line(**good[0].to_csv()).encode()[:40]  # cut short
    path.write_bytes(data)
    limit = csv.field_size_limit()
    kept, dropped = scan_results(path)
    assert [row for _, row in kept] == good
    assert len(dropped) == len(bad) + 2
    assert read_results(path) == (good, len(bad) + 2)
    assert csv.field_size_limit() == limit  # restored
    reasons = [d.reason for d in dropped]
    assert "cut short" in reasons[-1] and "UTF-8" in reasons[-2]
    assert any("cycles" in r for r in reasons) and any("time_s" in r for r in reasons)
    numbers = [d.line for d in dropped]
    assert numbers == sorted(set(numbers)) and numbers[0] == 3


def test_scan_survives_random_damage_to_the_rows(tmp_path):
    # Byte flips, stray quotes, commas, line breaks, NULs and cuts anywhere after the header:
    # scanning never raises, every row it keeps is possible, and every line is either kept,
    # dropped with a reason, or blank.
    rows = [ResultRow.from_result("point", i, s, solve(m, 6, i, s))
            for m in ("ccd", "fabrik") for i in (1, 3) for s in (1.0, 100.0)]  # fmt: skip
    rows.append(ResultRow.from_result("shape", 2, 90.0, solve("iccd", 6, 2, 90.0), keep_q=True))
    path = tmp_path / "results.csv"
    write_results(path, rows)
    clean = path.read_bytes()
    start = clean.index(b"\n") + 1
    rng = np.random.default_rng(7)
    junk = [b'"', b",", b"\n", b"\r", b"\x00", b"\xff", b"-", b"nan", b"9" * 200]
    for _ in range(300):
        data = bytearray(clean)
        for _ in range(int(rng.integers(1, 4))):
            at = int(rng.integers(start, len(data)))
            kind = int(rng.integers(0, 3))
            if kind == 0:
                data[at : at + 1] = junk[int(rng.integers(0, len(junk)))]
            elif kind == 1:
                del data[at : at + int(rng.integers(1, 30))]
            else:
                data[at] = int(rng.integers(0, 256))
        if rng.random() < 0.3:
            del data[int(rng.integers(start, len(data))) :]
        path.write_bytes(bytes(data))
        kept, dropped = scan_results(path)
        assert all(row.violations() == [] for _, row in kept)
        lines = bytes(data).split(b"\n")
        blank = sum(1 for line in lines[1:-1] if not line.removesuffix(b"\r"))
        assert len(kept) + len(dropped) + blank == len(lines) - 1 - (lines[-1] in (b"", b"\r"))
