"""The paper's claims against our numbers, the shape study, and where the times come from.

The paper's claims (how they are judged, and what our runs found: ``docs/semantics.md``, sections
7 and 10; the paper's Tables 1-4 are ``baselines/data/paper_times.csv``):

1. CCD is the better method for reaching a single point;
2. iCCD is the better method for moving the end point along a path;
3. iCCD gives about the same final shape whatever the max step;
4. CCD twists the chain at large max steps;
5. the counts of section 4 (n = 100, point 2).

Claims 1 and 2 are judged cell by cell in every cost measure (the paper's time, our cycles,
position updates and wall time): a cell goes to the method that reached at the lower cost, and
a measure **confirms** the claim when the claimed method wins more cells, **refutes** it when
the other does, and is **undecided** on a tie. Claims 3 and 4 are judged on the shape study.

Where the report has the distribution study's rows, each claim also says what the distribution
over random targets finds, and whether the claim holds on it as well as on the three points (or
the shape study): :func:`baselines.evaluation.report.distribution.claim_lines`. With ``--learned`` a
last subsection says where the learned policy stands against CCD and iCCD per step and n, on
the points, the paths and the random targets
(:func:`baselines.evaluation.report.learned_claims.learned_claim_lines`).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from baselines.evaluation.report.claim_reasons import (
    bend_ratio,
    reason,
    section4_statement,
    verdict,
    why_shapes,
)
from baselines.evaluation.report.data import ReportData, Tally, chain, cost, paper_cost
from baselines.evaluation.report.distribution import claim_lines
from baselines.evaluation.report.learned import LearnedReport
from baselines.evaluation.report.learned_claims import learned_claim_lines
from baselines.evaluation.report.markdown import (
    MISSING,
    NOT_REACHED,
    cycles_cell,
    format_sig,
    format_step,
    markdown_table,
    method_label,
)
from baselines.evaluation.report.paper_data import (
    PAPER_SECTION4,
    PAPER_TABLES,
    SECTION4_CCD_CYCLES,
    SECTION4_ICCD_CYCLES,
    SECTION4_INDEX,
    SECTION4_N,
)
from baselines.evaluation.results_csv import ResultRow

__all__ = ["claims_section", "shape_section"]


def _log_spread(times: Sequence[float], costs: Sequence[float]) -> tuple[float, float]:
    """Pearson r of ``log10`` time against ``log10`` cost, and the spread of their ratio.

    The spread is the standard deviation of ``log10(time / cost)``: 0 when the time is exactly
    proportional to the cost.
    """
    t = np.log10(np.asarray(times, dtype=np.float64))
    c = np.log10(np.asarray(costs, dtype=np.float64))
    if t.size < 3 or np.std(t) == 0.0 or np.std(c) == 0.0:
        return math.nan, math.nan
    return float(np.corrcoef(t, c)[0, 1]), float(np.std(t - c))


def _method_versus(
    data: ReportData, task: str, first: str, second: str
) -> tuple[list[str], dict[str, Tally], dict[str, float]]:
    """Cell-by-cell comparison of two methods on ``task`` in every cost measure.

    Returns:
        The table, the tally per measure and the median ``second / first`` cost ratio per
        measure over the cells both reached.
    """
    measures: list[tuple[str, Callable[[str, int, float, int], float | None]]] = [
        ("paper time (MATLAB)", lambda m, i, s, n: paper_cost(data.cell(m, task, i, s, n))),
        ("our cycles", lambda m, i, s, n: cost(data.row(m, task, i, s, n), "cycles")),
        (
            "our position updates",
            lambda m, i, s, n: cost(data.row(m, task, i, s, n), "position_updates"),
        ),
        ("our wall time", lambda m, i, s, n: cost(data.row(m, task, i, s, n), "time_s")),
    ]
    totals: dict[str, Tally] = {}
    ratios: dict[str, float] = {}
    body: list[list[str]] = []
    for name, measure in measures:
        per_step = {step: Tally() for step in data.grid.steps}
        total = Tally()
        quotients: list[float] = []
        for index, step, n in data.grid_cells(task):
            a, b = measure(first, index, step, n), measure(second, index, step, n)
            per_step[step].add(a, b)
            total.add(a, b)
            if a is not None and b is not None and 0.0 < a < math.inf and b < math.inf:
                quotients.append(b / a)
        totals[name] = total
        ratios[name] = statistics.median(quotients) if quotients else math.nan
        body.append([name, *(per_step[s].cell() for s in data.grid.steps), total.cell()])
    header = [
        f"measure: {method_label(first)} better / {method_label(second)} better / tie",
        *(f"{format_step(s)}°" for s in data.grid.steps),
        "all",
    ]
    return markdown_table(header, body), totals, ratios


def _per_cycle(data: ReportData, method: str, task: str) -> float:
    """Mean position updates per cycle of ``method`` on ``task`` (reached and not)."""
    rows = [
        data.row(method, task, i, s, n)
        for i, s, n in data.grid_cells(task)
        if data.row(method, task, i, s, n) is not None
    ]
    cycles = sum(r.cycles for r in rows if r is not None)
    updates = sum(r.position_updates for r in rows if r is not None)
    return updates / cycles if cycles else math.nan


def _time_model(data: ReportData) -> list[str]:
    """Which count the paper's times (and ours) follow: cycles or position updates."""
    paper_t: list[float] = []
    ours_t: list[float] = []
    cyc: list[float] = []
    pos: list[float] = []
    for _, method, task, _ in PAPER_TABLES:
        for index, step, n in data.grid_cells(task):
            row = data.row(method, task, index, step, n)
            cell = data.cell(method, task, index, step, n)
            if row is None or cell is None or not (row.reached and cell.reached):
                continue
            if row.cycles <= 0 or row.time_s <= 0.0:
                continue
            paper_t.append(cell.time_s)
            ours_t.append(row.time_s)
            cyc.append(row.cycles)
            pos.append(row.position_updates)
    lines = [
        f"Over the {len(paper_t)} CCD / iCCD cells that both the paper and we reached, how well "
        "each count predicts each time (log-log Pearson r; the spread is the standard deviation "
        "of log10(time / count): 0 means the time is exactly proportional to the count, 0.3 a "
        "factor of two either way):",
        "",
    ]
    body = []
    for name, times in (("paper time (MATLAB)", paper_t), ("our wall time", ours_t)):
        r_c, s_c = _log_spread(times, cyc)
        r_p, s_p = _log_spread(times, pos)
        body.append([name, f"{r_c:.3f}", f"{s_c:.3f}", f"{r_p:.3f}", f"{s_p:.3f}"])
    lines += markdown_table(
        [
            "time",
            "r vs cycles",
            "spread vs cycles",
            "r vs position updates",
            "spread vs position updates",
        ],
        body,
    )
    lines.append("")
    _, s_c = _log_spread(paper_t, cyc)
    _, s_p = _log_spread(paper_t, pos)
    _, o_c = _log_spread(ours_t, cyc)
    _, o_p = _log_spread(ours_t, pos)
    if all(math.isfinite(v) for v in (s_c, s_p, o_c, o_p)):
        better = "position updates" if s_p < s_c else "cycles"
        ours = "cycles" if o_c < o_p else "position updates"
        kernel = (
            "the compiled kernel with an amortised O(1) update per cycle (positions rebuilt "
            "once per pass), where a cycle costs the same whatever joint it moves"
        )
        lines.append(
            f"The paper's times follow our **{better}** more closely (spread {min(s_c, s_p):.3f} "
            f"against {max(s_c, s_p):.3f}), though neither count predicts them to better than "
            f"a factor of {10 ** min(s_c, s_p):.1f} either way (MATLAB overheads, its own "
            "counter). The position updates are the paper's cost model (it recomputes joints "
            "i+1..n after updating joint i). Our wall times follow our **"
            f"{ours}** (spread {min(o_c, o_p):.3f} against {max(o_c, o_p):.3f})"
            + (
                f": they come from {kernel}."
                if ours == "cycles"
                else f", although they come from {kernel}, which would make them follow the cycles."
            )
        )
    else:
        lines.append("Too few cells to fit a time model.")
    return lines


def _shape_spread(rows: Sequence[ResultRow]) -> float:
    """Largest mean distance between corresponding joints of two final chains, over ``L``."""
    chains = [chain(r) for r in rows if r.q is not None]
    worst = 0.0
    for a in range(len(chains)):
        for b in range(a + 1, len(chains)):
            distance = np.hypot(*(chains[a] - chains[b]).T).mean()
            worst = max(worst, float(distance))
    total = rows[0].n_links if rows else 1
    return worst / total


def shape_section(data: ReportData) -> tuple[list[str], dict[str, Any]]:
    """The shape study's table (paper section 4).

    Returns:
        The section's lines and the facts the claims read: ``"shapes"`` (the shape rows by
        ``(method, step)``) and ``"spread_<method>"`` (see :func:`_shape_spread`).
    """
    grid = data.grid
    shapes = data.shape_rows()
    facts: dict[str, Any] = {"shapes": shapes}
    lines = [
        f"n = {grid.shape_n}, point {grid.shape_index}, max steps "
        f"{', '.join(format_step(s) + '°' for s in grid.shape_steps)} (rows with task `shape` in "
        "`results.csv`; their final q is in its `q` column).",
        "",
    ]
    body = []
    for method in grid.shape_methods:
        for step in grid.shape_steps:
            row = shapes.get((method, float(step)))
            paper = PAPER_SECTION4.get((method, float(step)))
            paper_text = MISSING
            if (method, float(step)) in PAPER_SECTION4:
                paper_text = (
                    NOT_REACHED
                    if paper is None
                    else f"about {paper}"
                    if method == "iccd"
                    else str(paper)
                )
            if row is None:
                body.append(
                    [method_label(method), f"{format_step(step)}°", paper_text, *[MISSING] * 7]
                )
                continue
            body.append(
                [
                    method_label(method),
                    f"{format_step(step)}°",
                    paper_text,
                    cycles_cell(row),
                    str(row.position_updates),
                    format_sig(1e6 * row.time_s),
                    f"{math.degrees(row.total_bend):.0f}",
                    f"{math.degrees(row.max_bend):.1f}",
                    str(row.crossings),
                    f"{row.final_error:.4f}",
                ]
            )
    lines += markdown_table(
        [
            "method",
            "max step",
            "paper cycles",
            "our cycles",
            "position updates",
            "time [µs]",
            "total bend [°]",
            "max bend [°]",
            "crossings",
            "final error",
        ],
        body,
    )
    for method in grid.shape_methods:
        rows = [
            shapes[(method, float(s))] for s in grid.shape_steps if (method, float(s)) in shapes
        ]
        facts[f"spread_{method}"] = _shape_spread(rows) if len(rows) >= 2 else math.nan
    return lines, facts


def claims_section(
    data: ReportData, shape_facts: Mapping[str, Any], learned: LearnedReport | None = None
) -> list[str]:
    """The paper's claims 1-5, each with our verdict, then where the times come from.

    Args:
        data: The rows and the paper's cells.
        shape_facts: What :func:`shape_section` found.
        learned: The learned policy's evaluation (``--learned``): where it stands against CCD
            and iCCD, after claim 5; ``None`` leaves that out.
    """
    grid = data.grid
    lines: list[str] = []
    has_pair = {"ccd", "iccd"} <= set(grid.methods)

    # Claims 1 and 2: CCD for single points, iCCD for paths.
    if has_pair:
        for number, task, expected_first, statement in (
            (1, "point", True, "CCD is the better method for reaching a single point."),
            (2, "path", False, "iCCD is the better method for moving the end point along a path."),
        ):
            table, totals, ratios = _method_versus(data, task, "ccd", "iccd")
            lines += [f"### Claim {number}: {statement}", ""]
            lines += table
            lines.append("")
            verdicts = [
                f"{name}: **{verdict(tally, expected_first)}** ({tally.first} CCD, "
                f"{tally.second} iCCD, {tally.tie} ties of {tally.total} cells; median iCCD / "
                f"CCD {format_sig(ratios[name])})"
                for name, tally in totals.items()
            ]
            lines.append(
                "Verdict by measure (a cell goes to the method that reached at the lower cost; "
                "a not-reached solve costs infinity; the median ratio is over cells both "
                "reached): " + "; ".join(verdicts) + "."
            )
            lines.append("")
            ccd_pc = _per_cycle(data, "ccd", task)
            iccd_pc = _per_cycle(data, "iccd", task)
            lines.append(reason(task, totals, ratios, expected_first, ccd_pc, iccd_pc))
            lines.append("")
            three_points = {name: verdict(tally, expected_first) for name, tally in totals.items()}
            lines += claim_lines(data, number, three_points=three_points)

    # Claim 3: iCCD shapes independent of the step; claim 4: CCD twists at large steps.
    shapes: Mapping[tuple[str, float], ResultRow] = shape_facts.get("shapes", {})
    spread_ccd = shape_facts.get("spread_ccd", math.nan)
    spread_iccd = shape_facts.get("spread_iccd", math.nan)
    lines += ["### Claim 3: iCCD gives about the same final shape whatever the max step.", ""]
    if math.isfinite(spread_ccd) and math.isfinite(spread_iccd):
        iccd_rows = [shapes[key] for key in shapes if key[0] == "iccd"]
        all_reached = all(row.reached for row in iccd_rows)
        closer = spread_iccd < spread_ccd
        lines.append(
            "Largest mean distance between corresponding joints of two final chains of the "
            f"shape study, over L: iCCD {spread_iccd:.4f}, CCD {spread_ccd:.4f}. Our data "
            f"**{'confirms' if closer else 'refutes'}** the claim: iCCD's final shapes differ "
            f"{'less' if closer else 'no less'} from step to step than CCD's (Fig. 7 against "
            f"Fig. 6); iCCD reached at every step: {'yes' if all_reached else 'no'}."
        )
        lines.append("")
        lines.append(why_shapes(closer, shapes, grid.shape_steps))
    else:
        lines.append("No data: the shape study is incomplete.")
    lines.append("")
    shape_verdict = (
        ("confirms" if spread_iccd < spread_ccd else "refutes")
        if math.isfinite(spread_ccd) and math.isfinite(spread_iccd)
        else None
    )
    lines += claim_lines(data, 3, shape_verdict=shape_verdict)

    lines += ["### Claim 4: CCD twists the chain at large max steps.", ""]
    ccd_shapes = [shapes.get(("ccd", float(s))) for s in grid.shape_steps]
    present = [row for row in ccd_shapes if row is not None]
    twist_verdict: str | None = None
    if len(present) == len(ccd_shapes) >= 2:
        small, large = present[0], present[1:]
        parts = [
            f"{format_step(step)}°: total bend {math.degrees(row.total_bend):.0f}°, largest bend "
            f"{math.degrees(row.max_bend):.0f}°, {row.crossings} crossings"
            for step, row in zip(grid.shape_steps, present, strict=True)
        ]
        twisted = all(
            row.total_bend > small.total_bend or row.crossings > small.crossings for row in large
        )
        twist_verdict = "confirms" if twisted else "refutes"
        lines.append(
            f"Shape study, CCD: {'; '.join(parts)}. Our data "
            f"**{'confirms' if twisted else 'refutes'}** the claim (more bend or more crossings "
            "at each large step than at the smallest; Fig. 6)."
        )
    else:
        lines.append("No data for the CCD shape study.")
    grid_ratio = bend_ratio(data, "ccd")
    iccd_ratio = bend_ratio(data, "iccd")
    if math.isfinite(grid_ratio):
        lines.append("")
        lines.append(
            f"Over the paper grid's points (cells reached at both steps), the median ratio of "
            f"total bend at {format_step(max(grid.steps))}° to {format_step(min(grid.steps))}° is "
            f"{grid_ratio:.2f} for CCD and {iccd_ratio:.2f} for iCCD."
        )
    lines.append("")
    lines += claim_lines(data, 4, shape_verdict=twist_verdict)

    # Claim 5: the counts of section 4.
    ccd_cycles, iccd_cycles = SECTION4_CCD_CYCLES, SECTION4_ICCD_CYCLES
    lines += [
        f"### Claim 5: the counts of section 4 (n = {SECTION4_N}, point {SECTION4_INDEX}).",
        "",
        f"The paper: {section4_statement()}.",
        "",
    ]
    body = []
    for (method, step), paper in PAPER_SECTION4.items():
        row = shapes.get((method, step))
        if row is None:
            continue
        if paper is None:
            agreement = "agrees (not reached)" if not row.reached else "disagrees: we reached"
            ratio = MISSING
        elif row.reached:
            agreement = "agrees (reached)"
            ratio = f"{row.cycles / paper:.2f}"
        else:
            agreement = "disagrees: we did not reach"
            ratio = MISSING
        body.append(
            [
                method_label(method),
                f"{format_step(step)}°",
                NOT_REACHED if paper is None else str(paper),
                cycles_cell(row),
                ratio,
                str(row.position_updates),
                format_sig(1e6 * row.time_s),
                agreement,
            ]
        )
    if body:
        lines += markdown_table(
            [
                "method",
                "max step",
                "paper cycles",
                "our cycles",
                "ours / paper",
                "position updates",
                "our time [µs]",
                "reached vs paper",
            ],
            body,
        )
        lines.append("")
        paper_ccd = data.cell("ccd", "point", SECTION4_INDEX, 1.0, SECTION4_N)
        paper_iccd = data.cell("iccd", "point", SECTION4_INDEX, 1.0, SECTION4_N)
        if paper_ccd is not None and paper_iccd is not None:
            lines.append(
                f"The paper's Tables 1 and 3 give {paper_ccd.time_s:.3f} s (CCD) and "
                f"{paper_iccd.time_s:.3f} s (iCCD) for this solve at 1°: "
                f"{1e6 * paper_ccd.time_s / ccd_cycles:.0f} µs and "
                f"{1e6 * paper_iccd.time_s / iccd_cycles:.0f} µs per cycle of section 4."
            )
            ccd_row, iccd_row = shapes.get(("ccd", 1.0)), shapes.get(("iccd", 1.0))
            if ccd_row is not None and iccd_row is not None and ccd_row.cycles and iccd_row.cycles:
                ccd_pc = ccd_row.position_updates / ccd_row.cycles
                iccd_pc = iccd_row.position_updates / iccd_row.cycles
                paper_ratio = (paper_iccd.time_s / iccd_cycles) / (paper_ccd.time_s / ccd_cycles)
                lines.append(
                    f"Ours: {ccd_pc:.1f} (CCD) and {iccd_pc:.1f} (iCCD) position updates per "
                    f"cycle, and {1e9 * ccd_row.time_s / ccd_row.cycles:.0f} ns and "
                    f"{1e9 * iccd_row.time_s / iccd_row.cycles:.0f} ns of wall time per cycle. "
                    f"The paper's time per cycle of iCCD is {paper_ratio:.1f} times CCD's, where "
                    f"the position-update model predicts {iccd_pc / ccd_pc:.2f}: "
                    + (
                        "the section-4 counts do not fit the paper's own table times under that "
                        "model."
                        if (paper_ratio > 1.0) != (iccd_pc / ccd_pc > 1.0)
                        else "the section-4 counts fit the model's direction."
                    )
                )
        lines.append("")
    else:
        lines.append("No data: the shape study is incomplete.")
        lines.append("")
    lines += claim_lines(data, 5)
    if learned is not None:
        lines += learned_claim_lines(data, learned)
    lines += ["### Where the times come from", ""]
    lines += _time_model(data)
    lines.append("")
    return lines
