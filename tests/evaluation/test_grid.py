"""The grids: the paper's grid then its shape study, and the quick grid inside it."""

from __future__ import annotations

from baselines.evaluation.grid import PAPER_GRID, QUICK_GRID, Grid


def test_paper_grid_is_the_papers_grid_then_the_shape_study():
    keys = PAPER_GRID.keys()
    assert len(keys) == len(set(keys))
    cyclic = [k for k in keys if k[0] in ("ccd", "iccd") and k[1] in ("point", "path")]
    assert len(cyclic) == 2 * 2 * 3 * 3 * 10
    assert {k[4] for k in cyclic} == set(range(10, 101, 10))
    assert {k[3] for k in cyclic} == {1.0, 10.0, 100.0}
    comparators = [k for k in keys if k[0] not in ("ccd", "iccd")]
    assert {k[0] for k in comparators} == {"jt", "dls", "fabrik", "two_joint"}
    assert {k[1] for k in comparators} == {"point"}  # the comparators run on the points only
    assert len(comparators) == 4 * 3 * 3 * 10
    shape = [k for k in keys if k[1] == "shape"]
    assert shape == [(m, "shape", 2, s, 100) for m in ("ccd", "iccd") for s in (1.0, 90.0, 180.0)]
    assert keys[-len(shape) :] == shape  # "then the shape study"


def test_quick_grid_is_the_paper_grid_at_n_10_and_20():
    quick = QUICK_GRID.keys()
    assert len(quick) == len(set(quick))
    assert {k[4] for k in quick} == {10, 20}
    # Outside the shape study, the quick grid is exactly the paper grid's keys at n = 10, 20.
    table_keys = [k for k in quick if k[1] != "shape"]
    assert table_keys == [k for k in PAPER_GRID.keys() if k[1] != "shape" and k[4] in (10, 20)]
    # The shape study is the paper's, at n = 20 instead of 100.
    assert [k for k in quick if k[1] == "shape"] == [
        (m, "shape", 2, s, 20) for m in ("ccd", "iccd") for s in (1.0, 90.0, 180.0)
    ]


def test_keys_are_normalised_and_in_run_order():
    grid = Grid(n_values=(5,), steps=(10,), indices=(1,), comparators=("dls",), shape_n=3,
                shape_steps=(90,))  # fmt: skip
    assert grid.keys() == [
        ("ccd", "point", 1, 10.0, 5),
        ("ccd", "path", 1, 10.0, 5),
        ("iccd", "point", 1, 10.0, 5),
        ("iccd", "path", 1, 10.0, 5),
        ("dls", "point", 1, 10.0, 5),
        ("ccd", "shape", 2, 90.0, 3),
        ("iccd", "shape", 2, 90.0, 3),
    ]
    assert all(isinstance(k[3], float) for k in grid.keys())
