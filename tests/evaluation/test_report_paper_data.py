"""The paper's own numbers: Tables 1-4 from the package data, the section-4 counts."""

from __future__ import annotations

import pytest

from baselines.evaluation.report.paper_data import (
    PAPER_SECTION4,
    PAPER_TABLES,
    SECTION4_INDEX,
    SECTION4_N,
    load_paper_times,
)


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


def test_the_tables_and_section_4_name_cells_of_the_data():
    assert [(m, t) for _, m, t, _ in PAPER_TABLES] == [
        ("ccd", "point"), ("ccd", "path"), ("iccd", "point"), ("iccd", "path"),
    ]  # fmt: skip
    assert [number for number, *_ in PAPER_TABLES] == [1, 2, 3, 4]
    assert (SECTION4_N, SECTION4_INDEX) == (100, 2)
    assert PAPER_SECTION4[("ccd", 1.0)] == 8207
    assert [PAPER_SECTION4[("ccd", s)] for s in (90.0, 180.0)] == [None, None]
    assert {PAPER_SECTION4[("iccd", s)] for s in (1.0, 90.0, 180.0)} == {32500}
    # Section 4's 1° solve is a cell of Tables 1 and 3, which both reached.
    by_key = {c.key: c for c in load_paper_times()}
    for method in ("ccd", "iccd"):
        assert by_key[(method, "point", SECTION4_INDEX, 1.0, SECTION4_N)].reached
