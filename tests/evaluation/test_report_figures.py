"""The figures: PNG files of the paper's Fig. 2-8 and the comparators, from real solves."""

from __future__ import annotations

import math

import pytest

from baselines.evaluation.report import make_figures
from baselines.evaluation.report.data import chain

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_figures_are_png_files_and_shapes_need_q(tmp_path, tiny_grid, tiny_rows):
    figures = make_figures(tmp_path, tiny_rows, tiny_grid)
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
    assert shape.q is not None and len(shape.q) == tiny_grid.shape_n
    assert all(math.isfinite(v) for v in shape.q)
    assert chain(shape).shape == (tiny_grid.shape_n + 1, 2)
    point = next(r for r in tiny_rows if r.task == "point")
    with pytest.raises(ValueError, match="no joint angles"):
        chain(point)
