"""The distribution study in ``report.md``: its tables, its figure and its word on the claims.

The study (:mod:`baselines.evaluation.distribution`) puts each of the paper's single points in the
distribution of the cycles over random targets of the same cell (method, max step, n), and
moves each point by a tiny distance to show how chaotic its count is. This module lays out
its rows (:class:`baselines.evaluation.distribution.DistributionRow`, indexed by
:class:`baselines.evaluation.report.data.ReportData`):

* :func:`distribution_section`: per method, the success rate, median, IQR and p90 of the
  cycles per cell, and where each paper point falls (its percentile); then the sensitivity
  table and what it says;
* :func:`distribution_figure`: median and IQR band against n, one panel per step, every method,
  with the paper's points as markers;
* :func:`claim_lines`: for each of the paper's claims, whether it holds on the distribution as
  well as on the three points (or the shape study).

Every verdict here follows the rule of :mod:`baselines.evaluation.report.claims`: **confirms** when
the claimed side wins more (cells, targets or sizes), **refutes** when the other side does,
**undecided** on a tie, and "no data" without rows.
"""

from __future__ import annotations

import statistics
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from baselines.evaluation.distribution import DistributionRow
from baselines.evaluation.report.data import ReportData, Tally
from baselines.evaluation.report.markdown import (
    MISSING,
    NOT_REACHED,
    format_count,
    format_step,
    markdown_table,
    method_label,
    row_label,
)
from baselines.evaluation.report.paper_data import PAPER_SECTION4, SECTION4_INDEX, SECTION4_N

__all__ = [
    "DISTRIBUTION_FIGURE",
    "claim_lines",
    "distribution_figure",
    "distribution_section",
    "has_distribution",
]

DISTRIBUTION_FIGURE = "Distribution: cycles over random targets"
"""The title of the study's figure (``figures/distribution.png``)."""


def has_distribution(data: ReportData) -> bool:
    """Whether the report has any row of the grid's distribution study."""
    grid = data.grid
    return any(
        data.targets_row(method, step, n) is not None
        for method in grid.methods
        for step, n in grid.distribution_cells()
    )


def _verdict(first: int, second: int, total: int, expected_first: bool) -> str:
    if total == 0:
        return "no data"
    if first == second:
        return "undecided"
    return "confirms" if (first > second) == expected_first else "refutes"


def _holds(fixed: str, spread: str, fixed_name: str = "the three points") -> str:
    """Whether a claim holds on ``fixed_name`` (its verdict ``fixed``) and on the distribution."""
    if fixed == spread == "confirms":
        return f"holds on {fixed_name} and on the distribution"
    if fixed == spread == "refutes":
        return f"holds neither on {fixed_name} nor on the distribution"
    if fixed == "confirms" and spread == "refutes":
        return f"holds on {fixed_name} but not on the distribution"
    if fixed == "refutes" and spread == "confirms":
        return f"holds on the distribution but not on {fixed_name}"
    return f'gets "{fixed}" on {fixed_name} and "{spread}" on the distribution'


def _rate(rate: float) -> str:
    percent = 100.0 * rate
    return f"{percent:.0f} %" if float(percent).is_integer() else f"{percent:.1f} %"


def _study_text(data: ReportData) -> str:
    grid = data.grid
    return (
        f"{grid.targets} random targets per cell, uniform over the reachable disc, drawn from "
        f"`numpy.random.default_rng([{grid.seed}, n])`: every method and every step sees the "
        "same targets at a given n. Each is solved from the straight chain under the paper's "
        "error limit and cap. A target not reached counts at its cycles (the cap): the "
        "statistics are those of this censored distribution, with the success rate beside "
        "them; percentiles interpolate linearly. A paper point's percentile is its mid-rank "
        "among the cell's targets, 100 (#fewer + #equal / 2) / K: 0 below every target, 100 "
        "above every one."
    )


def _point_cell(row: DistributionRow | None) -> str:
    if row is None or row.point_cycles is None or row.point_percentile is None:
        return MISSING
    cycles = str(row.point_cycles) if row.point_reached else f"{NOT_REACHED} ({row.point_cycles})"
    return f"{cycles} ({row.point_percentile:.0f} %)"


def _method_table(data: ReportData, method: str) -> list[str]:
    grid = data.grid
    header = [method_label(method), "", *(str(n) for n in grid.n_values)]
    body: list[list[str]] = []
    for step in grid.steps:
        rows = [data.targets_row(method, step, n) for n in grid.n_values]

        def cells(text: Any, rows: Sequence[DistributionRow | None] = rows) -> list[str]:
            return [MISSING if r is None else text(r) for r in rows]

        label = f"{format_step(step)}°"
        body += [
            [label, "success", *cells(lambda r: _rate(r.success_rate))],
            ["", "median", *cells(lambda r: format_count(r.cycles_median))],
            [
                "",
                "IQR",
                *cells(lambda r: f"{r.cycles_p25:.0f}–{r.cycles_p75:.0f}"),
            ],
            ["", "p90", *cells(lambda r: f"{r.cycles_p90:.0f}")],
        ]
        for index in grid.indices:
            body.append(
                [
                    "",
                    f"point {index}",
                    *(_point_cell(data.point_row(method, index, step, n)) for n in grid.n_values),
                ]
            )
    return markdown_table(header, body)


def _sensitivity_table(data: ReportData, method: str) -> list[str]:
    grid = data.grid
    header = [method_label(method), "", *(str(n) for n in grid.n_values)]
    body: list[list[str]] = []
    for index in grid.indices:
        for step in grid.steps:
            rows = [data.point_row(method, index, step, n) for n in grid.n_values]
            body.append(
                [
                    row_label("point", index, step),
                    "unmoved",
                    *(MISSING if r is None else str(r.point_cycles) for r in rows),
                ]
            )
            body.append(
                [
                    "",
                    "moved: min–max (differ)",
                    *(
                        MISSING if r is None else f"{r.cycles_min}–{r.cycles_max} ({r.differ})"
                        for r in rows
                    ),
                ]
            )
    return markdown_table(header, body)


def _point_rows(data: ReportData) -> list[DistributionRow]:
    grid = data.grid
    return [
        row
        for method in grid.methods
        for index in grid.indices
        for step, n in grid.distribution_cells()
        if (row := data.point_row(method, index, step, n)) is not None
    ]


def _where_points_fall(rows: Sequence[DistributionRow]) -> str:
    percentiles = [r.point_percentile for r in rows if r.point_percentile is not None]
    if not percentiles:
        return ""
    low = sum(p < 25.0 for p in percentiles)
    high = sum(p > 75.0 for p in percentiles)
    top = sum(p > 90.0 for p in percentiles)
    return (
        f"Where the paper's points fall: of the {len(percentiles)} paper cells, {low} lie "
        f"below the 25th percentile of their cell's random targets, "
        f"{len(percentiles) - low - high} between the 25th and the 75th, {high} above the 75th "
        f"({top} above the 90th); their median percentile is "
        f"{statistics.median(percentiles):.0f}."
    )


def _sensitivity_text(data: ReportData, rows: Sequence[DistributionRow]) -> str:
    if not rows:
        return ""
    grid = data.grid
    changed = [r for r in rows if r.differ]
    most = [r for r in rows if r.differ is not None and 2 * r.differ >= r.samples]
    widest = max(rows, key=lambda r: (r.cycles_max - r.cycles_min, r.n_links))
    text = (
        f"Of the {len(rows)} paper cells, {len(changed)} change their count when the point "
        f"moves by {grid.sensitivity_radius:g} in at least one of the "
        f"{grid.sensitivity_directions} directions, {len(most)} in at least half of them. "
    )
    if widest.cycles_max > widest.cycles_min:
        text += (
            f"The widest spread: {method_label(widest.method)} "
            f"{row_label('point', widest.index, widest.max_step_deg)}, n = {widest.n_links}: "
            f"{widest.cycles_min} to {widest.cycles_max} cycles (unmoved {widest.point_cycles}, "
            f"{widest.differ} of {widest.samples} directions differ). "
        )
    stable = len(rows) - len(changed)
    text += (
        f"The other {stable} counts are stable under such a move; where a count does move, it "
        "is one draw among several, and the random targets' distribution above is the better "
        "summary of its cell."
        if changed
        else f"All {stable} counts are stable under such a move."
    )
    return text


def distribution_section(data: ReportData) -> list[str]:
    """The lines of the section "Distribution over random targets" (ends with a blank line)."""
    grid = data.grid
    if not grid.distribution_cells():
        return ["Not run in this evaluation (0 random targets per cell, `--targets 0`).", ""]
    if not has_distribution(data):
        return ["No data: `distribution.csv` has no rows of this grid's study.", ""]
    lines = [
        _study_text(data),
        "",
        f'The figure "{DISTRIBUTION_FIGURE}" draws the median and the IQR against n. Per cell '
        "below: the success rate, the median, the IQR (25th-75th percentile) and the 90th "
        "percentile of the cycles (the quartiles and p90 rounded to whole cycles), then each paper "
        'point as "its cycles (its percentile)".',
        "",
    ]
    for method in grid.methods:
        lines += [f"### {method_label(method)}: cycles over random targets", ""]
        lines += _method_table(data, method)
        lines.append("")
    points = _point_rows(data)
    fall = _where_points_fall(points)
    if fall:
        lines += [fall, ""]
    lines += [
        f"### Sensitivity: the paper's points moved by {grid.sensitivity_radius:g}",
        "",
        f"Each paper point moved by {grid.sensitivity_radius:g} link lengths in "
        f"{grid.sensitivity_directions} random directions (uniform in angle, drawn from "
        f"`default_rng([{grid.seed}, n, point])`): the unmoved point's cycles, then the fewest "
        "and the most cycles of the moved points and, in brackets, how many directions give a "
        "count other than the unmoved one.",
        "",
    ]
    for method in grid.methods:
        lines += _sensitivity_table(data, method)
        lines.append("")
    text = _sensitivity_text(data, points)
    if text:
        lines += [text, ""]
    return lines


# ---------------------------------------------------------------------------------------------
# The figure
# ---------------------------------------------------------------------------------------------

_POINT_MARKERS = ("o", "s", "^", "D")


def distribution_figure(data: ReportData, path: Path) -> bool:
    """Draw the study's figure into ``path``: median and IQR band against n, a panel per step.

    Returns:
        Whether there was anything to draw (no file is written otherwise).
    """
    if not has_distribution(data):
        return False
    from matplotlib.figure import Figure

    grid = data.grid
    fig = Figure(figsize=(4.8 * len(grid.steps), 4.4), layout="constrained")
    axes = fig.subplots(1, len(grid.steps), squeeze=False)[0]
    for ax, step in zip(axes, grid.steps, strict=True):
        for k, method in enumerate(grid.methods):
            colour = f"C{k % 10}"
            found = [(n, data.targets_row(method, step, n)) for n in grid.n_values]
            rows = [(n, r) for n, r in found if r is not None]
            if not rows:
                continue
            ns = [n for n, _ in rows]
            ax.fill_between(
                ns,
                [max(r.cycles_p25, 1.0) for _, r in rows],
                [max(r.cycles_p75, 1.0) for _, r in rows],
                color=colour,
                alpha=0.2,
                linewidth=0,
            )
            ax.plot(
                ns,
                [max(r.cycles_median, 1.0) for _, r in rows],
                "-",
                color=colour,
                label=f"{method_label(method)} median, IQR",
            )
            for j, index in enumerate(grid.indices):
                marks = [
                    (n, r.point_cycles)
                    for n in grid.n_values
                    if (r := data.point_row(method, index, step, n)) is not None and r.point_cycles
                ]
                if marks:
                    ax.plot(
                        *zip(*marks, strict=True),
                        _POINT_MARKERS[j % len(_POINT_MARKERS)],
                        ms=4,
                        mfc="none",
                        color=colour,
                        label=f"{method_label(method)} point {index}",
                    )
        ax.set_yscale("log")
        ax.set_title(f"max step {format_step(step)}°", fontsize=10)
        ax.set_xlabel("n (links)")
        ax.set_ylabel("cycles")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(
        f"Cycles over {grid.targets} random targets per n (a target not reached counts at the "
        "cap): median, IQR band, and the paper's points"
    )
    fig.savefig(path, dpi=90)
    return True


# ---------------------------------------------------------------------------------------------
# The claims on the distribution
# ---------------------------------------------------------------------------------------------


def _pairs(data: ReportData) -> list[tuple[DistributionRow, DistributionRow]]:
    """The (CCD, iCCD) targets rows of every cell that has both."""
    pairs = []
    for step, n in data.grid.distribution_cells():
        ccd, iccd = data.targets_row("ccd", step, n), data.targets_row("iccd", step, n)
        if ccd is not None and iccd is not None:
            pairs.append((ccd, iccd))
    return pairs


def _claim1(data: ReportData, three_points: Mapping[str, str]) -> list[str]:
    pairs = _pairs(data)
    if not pairs:
        return ["On the distribution: no data."]
    total = sum(ccd.samples for ccd, _ in pairs)
    parts: list[str] = []
    spread: dict[str, str] = {}
    for name, field in (("cycles", "wins_cycles"), ("position updates", "wins_updates")):
        ccd_w = sum(getattr(ccd, field) or 0 for ccd, _ in pairs)
        iccd_w = sum(getattr(iccd, field) or 0 for _, iccd in pairs)
        spread[name] = _verdict(ccd_w, iccd_w, total, True)
        parts.append(
            f"paired {name}: **{spread[name]}** (CCD reached at the lower cost on {ccd_w} of "
            f"{total} targets, iCCD on {iccd_w}, tied on {total - ccd_w - iccd_w})"
        )
    medians = []
    for name, field in (("cycles", "cycles_median"), ("position updates", "updates_median")):
        tally = Tally()
        for ccd, iccd in pairs:
            tally.add(getattr(ccd, field), getattr(iccd, field))
        medians.append(
            f"median {name} CCD lower in {tally.first}, iCCD in {tally.second}, tied in {tally.tie}"
        )
    success = {
        method: sum(r.reached for r in rows) / sum(r.samples for r in rows)
        for method, rows in (
            ("ccd", [ccd for ccd, _ in pairs]),
            ("iccd", [iccd for _, iccd in pairs]),
        )
    }
    lines = [
        f"On the distribution ({data.grid.targets} random targets per cell, the same for both "
        f"methods; {len(pairs)} cells; a target not reached costs infinity): "
        + "; ".join(parts)
        + f". Per cell: {medians[0]}; {medians[1]} (of {len(pairs)} cells). Success rate: "
        f"CCD {_rate(success['ccd'])}, iCCD {_rate(success['iccd'])}.",
        "",
    ]
    holds = [
        f"in our {name} the claim {_holds(three_points.get(f'our {name}', 'no data'), word)}"
        for name, word in spread.items()
    ]
    lines.append("On both: " + "; ".join(holds) + ".")
    return lines


def _by_size(data: ReportData, method: str, field: str, step: float) -> dict[int, float]:
    found = {}
    for n in data.grid.n_values:
        row = data.targets_row(method, step, n)
        value = None if row is None else getattr(row, field)
        if value is not None:
            found[n] = float(value)
    return found


def _claim3(data: ReportData, shape_verdict: str | None) -> list[str]:
    grid = data.grid
    if len(grid.steps) < 2:
        return ["On the distribution: one max step only, nothing to compare."]
    lo, hi = min(grid.steps), max(grid.steps)
    ccd = _by_size(data, "ccd", "shape_shift", hi)
    iccd = _by_size(data, "iccd", "shape_shift", hi)
    sizes = [n for n in grid.n_values if n in ccd and n in iccd]
    if not sizes:
        return ["On the distribution: no data."]
    closer = sum(iccd[n] < ccd[n] for n in sizes)
    farther = sum(iccd[n] > ccd[n] for n in sizes)
    word = _verdict(closer, farther, len(sizes), True)
    line = (
        "On the distribution: the median over the random targets of the mean distance between "
        f"corresponding joints of a target's final chains at {format_step(hi)}° and at "
        f"{format_step(lo)}°, over L, is smaller for iCCD at {closer} of {len(sizes)} sizes, "
        f"for CCD at {farther} (medians over n: iCCD "
        f"{statistics.median(iccd[n] for n in sizes):.4f}, CCD "
        f"{statistics.median(ccd[n] for n in sizes):.4f}): **{word}**."
    )
    if shape_verdict is not None:
        line += f" The claim {_holds(shape_verdict, word, 'the shape study')}."
    return [line]


def _claim4(data: ReportData, shape_verdict: str | None) -> list[str]:
    grid = data.grid
    if len(grid.steps) < 2:
        return ["On the distribution: one max step only, nothing to compare."]
    lo, hi = min(grid.steps), max(grid.steps)
    ratios: dict[str, list[float]] = {}
    more = fewer = 0
    for method in ("ccd", "iccd"):
        small = _by_size(data, method, "bend_median", lo)
        large = _by_size(data, method, "bend_median", hi)
        sizes = [n for n in grid.n_values if n in small and n in large]
        ratios[method] = [large[n] / small[n] for n in sizes if small[n] > 0]
        if method == "ccd":
            more = sum(large[n] > small[n] for n in sizes)
            fewer = sum(large[n] < small[n] for n in sizes)
    if not ratios["ccd"] and more + fewer == 0:
        return ["On the distribution: no data."]
    word = _verdict(more, fewer, more + fewer, True)
    ratio_text = ", ".join(
        f"{method_label(m)} {statistics.median(values):.2f}"
        for m, values in ratios.items()
        if values
    )
    line = (
        f"On the distribution: CCD's median total bend over the random targets is larger at "
        f"{format_step(hi)}° than at {format_step(lo)}° at {more} sizes, smaller at {fewer} "
        f"(median ratio over n: {ratio_text}): **{word}**."
    )
    if shape_verdict is not None:
        line += f" The claim {_holds(shape_verdict, word, 'the shape study')}."
    return [line]


def _bracket(value: float, row: DistributionRow) -> str:
    """Where ``value`` lies among the quantiles of a targets row, in words."""
    if value < row.cycles_p25:
        return f"below our 25th percentile ({row.cycles_p25:.0f})"
    if value <= row.cycles_p75:
        return f"within our IQR ({row.cycles_p25:.0f}–{row.cycles_p75:.0f})"
    if value <= row.cycles_p90:
        return f"between our 75th and 90th percentiles ({row.cycles_p75:.0f}–{row.cycles_p90:.0f})"
    return f"above our 90th percentile ({row.cycles_p90:.0f})"


def _claim5(data: ReportData) -> list[str]:
    grid = data.grid
    parts = []
    for method in ("ccd", "iccd"):
        step = 1.0
        targets = data.targets_row(method, step, SECTION4_N)
        point = data.point_row(method, SECTION4_INDEX, step, SECTION4_N)
        if targets is None:
            continue
        paper = PAPER_SECTION4.get((method, step))
        text = f"{method_label(method)}: "
        if paper is not None:
            text += f"the paper's {paper} cycles lie {_bracket(paper, targets)}"
        else:
            text += "the paper did not reach"
        if point is not None and point.point_cycles is not None:
            text += (
                f"; our count, {point.point_cycles}, is at percentile "
                f"{point.point_percentile:.0f} (moved by {point.radius:g}: {point.cycles_min} to "
                f"{point.cycles_max})"
            )
        parts.append(text)
    if not parts:
        return [
            f"On the distribution: no random targets at n = {SECTION4_N}, "
            f"{format_step(1.0)}° in this grid."
        ]
    return [
        f"On the distribution (n = {SECTION4_N}, 1°, {grid.targets} random targets): "
        + "; ".join(parts)
        + "."
    ]


def claim_lines(
    data: ReportData,
    claim: int,
    three_points: Mapping[str, str] | None = None,
    shape_verdict: str | None = None,
) -> list[str]:
    """What the distribution says of claim ``claim`` (1-5), as lines (none without the study).

    Args:
        data: The report's rows.
        claim: The claim's number.
        three_points: Claim 1: the three points' verdict by measure (``"our cycles"``, ...).
        shape_verdict: Claims 3 and 4: the shape study's verdict.

    Returns:
        The paragraph(s), each followed by a blank line; nothing if the report has no rows of
        the study.
    """
    if not has_distribution(data):
        return []
    if claim == 1:
        body = _claim1(data, three_points or {})
    elif claim == 2:
        body = ["On the distribution: not tested (the study solves single targets, not paths)."]
    elif claim == 3:
        body = _claim3(data, shape_verdict)
    elif claim == 4:
        body = _claim4(data, shape_verdict)
    elif claim == 5:
        body = _claim5(data)
    else:
        raise ValueError(f"claim must be 1-5, got {claim!r}")
    return [*body, ""]
