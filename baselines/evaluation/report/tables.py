"""The report's tables: the paper's Tables 1-4 with our numbers, the agreement, the comparators.

The paper's Tables 1-4 (``baselines/data/paper_times.csv``) give one MATLAB time per cell; ours
give, per cell, our cycles, position updates and wall time beside the paper's time, with † where
reached / not reached differs from the paper.
"""

from __future__ import annotations

import statistics

from baselines.evaluation.report.data import ReportData, Tally, cost
from baselines.evaluation.report.learned import LearnedReport, learned_table_rows
from baselines.evaluation.report.markdown import (
    MISSING,
    NOT_REACHED,
    cycles_cell,
    format_count,
    format_sig,
    format_step,
    markdown_table,
    method_label,
    row_label,
)
from baselines.evaluation.report.paper_data import PAPER_TABLES

__all__ = ["agreement_section", "comparators_section", "paper_table"]


def paper_table(
    data: ReportData,
    number: int,
    method: str,
    task: str,
    title: str,
    learned: LearnedReport | None = None,
) -> list[str]:
    """Table ``number`` of the paper, laid out as the paper does, with our numbers in it.

    With ``learned`` (``--learned``), each block of a step the policy was run at gains its
    cycles and time (:func:`~baselines.evaluation.report.learned.learned_table_rows`).
    """
    grid = data.grid
    header = [f"Table {number}", "", *(str(n) for n in grid.n_values)]
    body: list[list[str]] = []
    for index in grid.indices:
        for step in grid.steps:
            rows = [data.row(method, task, index, step, n) for n in grid.n_values]
            cells = [data.cell(method, task, index, step, n) for n in grid.n_values]
            body.append(
                [
                    row_label(task, index, step),
                    "cycles",
                    *(cycles_cell(r, c) for r, c in zip(rows, cells, strict=True)),
                ]
            )
            body.append(
                [
                    "",
                    "position updates",
                    *(MISSING if r is None else str(r.position_updates) for r in rows),
                ]
            )
            body.append(
                [
                    "",
                    "time ours [µs]",
                    *(MISSING if r is None else format_sig(1e6 * r.time_s) for r in rows),
                ]
            )
            body.append(
                [
                    "",
                    "time paper [s]",
                    *(
                        MISSING if c is None else (f"{c.time_s:.3f}" if c.reached else NOT_REACHED)
                        for c in cells
                    ),
                ]
            )
            body += learned_table_rows(data, learned, task, index, step)
    lines = [f"### Table {number}: {method_label(method)}, {task}s", "", f'Paper: "{title}."', ""]
    lines += markdown_table(header, body)
    return lines


def agreement_section(data: ReportData) -> tuple[list[str], dict[str, tuple[int, int]]]:
    """The agreement with the paper on reached / not reached, per table and cell by cell.

    Returns:
        The section's lines and ``"Table k" -> (cells that agree, cells compared)``.
    """
    lines: list[str] = []
    summary: dict[str, tuple[int, int]] = {}
    disagreements: list[str] = []
    body: list[list[str]] = []
    for number, method, task, _ in PAPER_TABLES:
        agree = total = 0
        both_reached = both_not = 0
        for index, step, n in data.grid_cells(task):
            row = data.row(method, task, index, step, n)
            cell = data.cell(method, task, index, step, n)
            if row is None or cell is None:
                continue
            total += 1
            if row.reached == cell.reached:
                agree += 1
                both_reached += row.reached
                both_not += not row.reached
                continue
            paper_text = f"reached in {cell.time_s:.3f} s" if cell.reached else NOT_REACHED
            ours_text = (
                f"reached in {row.cycles} cycles"
                if row.reached
                else f"not reached after {row.cycles} cycles"
            )
            disagreements.append(
                f"- Table {number}, {row_label(task, index, step)}, n = {n}: paper {paper_text}, "
                f"ours {ours_text}."
            )
        summary[f"Table {number}"] = (agree, total)
        body.append(
            [
                f"Table {number} ({method_label(method)} {task}s)",
                f"{agree} / {total}",
                str(both_reached),
                str(both_not),
                str(total - agree),
            ]
        )
    lines += markdown_table(
        ["table", "agree", "both reached", "both not reached", "disagree (†)"], body
    )
    lines.append("")
    if disagreements:
        lines.append("Cells where reached / not reached differs from the paper:")
        lines.append("")
        lines += disagreements
    else:
        lines.append("Every cell agrees with the paper on reached / not reached.")
    return lines, summary


def comparators_section(data: ReportData) -> list[str]:
    """The comparators on the points: a summary against CCD, then one table per comparator."""
    grid = data.grid
    lines: list[str] = []
    if not grid.comparators:
        return ["No comparators in this grid.", ""]
    lines += [
        "Summary over the points (cycles are single-joint updates for CCD / iCCD / FABRIK / "
        "two-joint, steps moving every joint for JT / DLS; medians over reached cells):",
        "",
    ]
    body = []
    for method in (*grid.methods, *grid.comparators):
        for step in grid.steps:
            cells = [(i, n) for i in grid.indices for n in grid.n_values]
            present = [r for i, n in cells if (r := data.row(method, "point", i, step, n))]
            reached = [r for r in present if r.reached]
            fewer = Tally()
            for i, n in cells:
                if method != "ccd":
                    # Joint updates, not cycles: a JT / DLS step moves every joint.
                    fewer.add(
                        cost(data.row(method, "point", i, step, n), "joint_updates"),
                        cost(data.row("ccd", "point", i, step, n), "joint_updates"),
                    )
            body.append(
                [
                    method_label(method),
                    f"{format_step(step)}°",
                    f"{len(reached)} / {len(present)}",
                    format_count(statistics.median(r.cycles for r in reached))
                    if reached
                    else MISSING,
                    format_count(statistics.median(r.joint_updates for r in reached))
                    if reached
                    else MISSING,
                    format_sig(1e6 * statistics.median(r.time_s for r in reached))
                    if reached
                    else MISSING,
                    fewer.cell() if method != "ccd" else MISSING,
                ]
            )
    lines += markdown_table(
        [
            "method",
            "max step",
            "reached",
            "median cycles",
            "median joint updates",
            "median time [µs]",
            "joint updates vs CCD: fewer / more / tie",
        ],
        body,
    )
    lines.append("")
    for method in grid.comparators:
        lines += [f"### {method_label(method)} (`{method}`), points", ""]
        header = ["row", "", *(str(n) for n in grid.n_values)]
        rows_out = []
        for index in grid.indices:
            for step in grid.steps:
                rows = [data.row(method, "point", index, step, n) for n in grid.n_values]
                rows_out.append(
                    [row_label("point", index, step), "cycles", *(cycles_cell(r) for r in rows)]
                )
                rows_out.append(
                    [
                        "",
                        "time [µs]",
                        *(MISSING if r is None else format_sig(1e6 * r.time_s) for r in rows),
                    ]
                )
        lines += markdown_table(header, rows_out)
        lines.append("")
    return lines
