"""Cells and tables of the reports (the number formats are doctests of the module)."""

from __future__ import annotations

from baselines.evaluation.report import format_count, format_sig, markdown_table
from baselines.evaluation.report.markdown import MISSING, cycles_cell, method_label, row_label
from baselines.evaluation.report.paper_data import PaperTime
from baselines.evaluation.results_csv import ResultRow


def _row(reached: bool) -> ResultRow:
    return ResultRow(
        method="ccd", task="point", index=1, max_step_deg=10.0, n_links=10, reached=reached,
        cycles=812, final_error=0.005, time_s=1e-5, joint_updates=812, position_updates=4000,
        total_bend=1.0, max_bend=0.5, crossings=0,
    )  # fmt: skip


def test_cycles_cell_marks_not_reached_and_disagreement_with_the_paper():
    paper_yes = PaperTime("ccd", "point", 1, 10.0, 10, 0.5, True)
    paper_no = PaperTime("ccd", "point", 1, 10.0, 10, 0.0, False)
    assert cycles_cell(None) == MISSING
    assert cycles_cell(_row(True)) == "812"
    assert cycles_cell(_row(True), paper_yes) == "812"
    assert cycles_cell(_row(True), paper_no) == "812 †"
    assert cycles_cell(_row(False)) == "not reached (812)"
    assert cycles_cell(_row(False), paper_yes) == "not reached (812) †"


def test_labels_and_the_names_reexported_for_policies_md():
    assert row_label("path", 3, 1.0) == "Path 3 1°"
    assert row_label("shape", 2, 22.5) == "Point 2 22.5°"
    assert method_label("two_joint") == "two-joint plan" and method_label("new") == "new"
    assert format_sig(float("inf")) == MISSING and format_count(3.0) == "3"
    assert markdown_table(["x"], []) == ["| x |", "|---|"]
