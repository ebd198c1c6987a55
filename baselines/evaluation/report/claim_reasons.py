"""The reasons the claims section gives (:mod:`baselines.evaluation.report.claims`).

Every sentence is built from the numbers it states: why a cost measure confirms or refutes
claims 1 and 2, why the shapes differ (claims 3 and 4), and what section 4 of the paper counts.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping, Sequence

from baselines.evaluation.report.data import ReportData, Tally
from baselines.evaluation.report.markdown import (
    format_sig,
    format_step,
    method_label,
)
from baselines.evaluation.report.paper_data import (
    PAPER_SECTION4,
)
from baselines.evaluation.results_csv import ResultRow

__all__ = [
    "KERNEL",
    "NUMBER_WORDS",
    "PAPER_MEASURE",
    "bend_ratio",
    "join_and",
    "reason",
    "section4_statement",
    "verdict",
    "why_shapes",
]


PAPER_MEASURE = "paper time (MATLAB)"
KERNEL = "our kernel's update costs the same whatever joint it moves (amortised O(1))"


def verdict(tally: Tally, expected_first: bool) -> str:
    """What a measure's tally says of a claim: confirms, refutes, undecided or no data."""
    if tally.total == 0:
        return "no data"
    if tally.first == tally.second:
        return "undecided"
    return "confirms" if (tally.first > tally.second) == expected_first else "refutes"


def join_and(items: Sequence[str]) -> str:
    """``"a"``, ``"a and b"``, ``"a, b and c"``."""
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def reason(
    task: str,
    totals: Mapping[str, Tally],
    ratios: Mapping[str, float],
    expected_first: bool,
    ccd_pc: float,
    iccd_pc: float,
) -> str:
    """The "Reason:" paragraph of claims 1 and 2, every sentence from the numbers it states.

    How the paper's cost model prices a cycle of each method (position updates per cycle),
    whether that price turns our verdict from cycles to position updates, whether our wall
    time gives the verdict of our cycles, and where the paper's times disagree with our
    measures (with the median ratios).
    """
    verdicts = {name: verdict(tally, expected_first) for name, tally in totals.items()}
    ours = [name for name in totals if name != PAPER_MEASURE]
    if all(verdicts[name] == "no data" for name in ours):
        return f"Reason: none of our rows are {task}s of this grid; only the paper's times judge."
    sentences: list[str] = []
    if math.isfinite(ccd_pc) and math.isfinite(iccd_pc) and ccd_pc > 0:
        factor = iccd_pc / ccd_pc
        prices = (
            f"on {task}s a CCD cycle costs {format_sig(ccd_pc)} position updates on average and "
            f"an iCCD cycle {format_sig(iccd_pc)}"
        )
        if factor < 1.0:
            sentences.append(
                f"the measures price a cycle differently. {prices[0].upper()}{prices[1:]}: "
                "iCCD's passes visit mostly the end joints (pass k visits only the last k), so "
                "the paper's cost model, which recomputes joints i+1..n after updating joint i, "
                f"discounts iCCD's cycles by a factor of {factor:.2f}."
            )
        elif factor > 1.0:
            sentences.append(
                f"the measures price a cycle differently. {prices[0].upper()}{prices[1:]}: the "
                "paper's cost model, which recomputes joints i+1..n after updating joint i, "
                f"prices iCCD's cycles {factor:.2f} times as high as CCD's."
            )
        else:
            sentences.append(f"{prices}: the paper's cost model prices their cycles alike.")
    cycles, updates = verdicts["our cycles"], verdicts["our position updates"]
    wall = verdicts["our wall time"]
    if cycles == updates:
        sentences.append(f'Our position updates give the verdict of our cycles ("{cycles}").')
    else:
        sentences.append(
            f'Priced so, the verdict turns from "{cycles}" by our cycles to "{updates}" by our '
            "position updates."
        )
    if wall == cycles:
        sentences.append(
            f'Our wall time gives the verdict of our cycles too ("{wall}"), as expected: {KERNEL}.'
        )
    else:
        sentences.append(
            f'Our wall time gives "{wall}" where our cycles give "{cycles}", although {KERNEL}.'
        )
    paper = verdicts[PAPER_MEASURE]
    differ = [name for name in ours if verdicts[name] != paper]
    if paper == "no data":
        sentences.append("The paper has no times for these cells.")
    elif not differ:
        sentences.append(f'The paper\'s times give the same verdict ("{paper}") as all of ours.')
    else:
        groups = {verdicts[name]: [n for n in differ if verdicts[n] == verdicts[name]]
                  for name in differ}  # fmt: skip
        parts = [f'{join_and(names)} give "{word}"' for word, names in groups.items()]
        theirs = format_sig(ratios[PAPER_MEASURE])
        mine = [f"{format_sig(ratios[name])} ({name})" for name in differ]
        sentences.append(
            f'The paper\'s times give "{paper}" where {join_and(parts)}: the median iCCD / CCD '
            f"ratio is {theirs} in the paper's time against {join_and(mine)}."
        )
    return "Reason: " + " ".join(sentences)


def why_shapes(
    closer: bool, shapes: Mapping[tuple[str, float], ResultRow], steps: Sequence[float]
) -> str:
    """The "Why:" paragraph of claim 3, as the verdict and the shape rows' bends have it."""
    mechanism = (
        "iCCD's first passes move only the last links, so the tip turns toward the target "
        "before the base joints move, while CCD's first sweep turns every joint by up to a "
        "full step"
    )
    if closer:
        text = f"Why: {mechanism}."
    else:
        text = (
            "The paper explains the claim by the schedules (" + mechanism + "), but here "
            "iCCD's final shapes differ from step to step no less than CCD's."
        )
    bends = []
    for method in ("ccd", "iccd"):
        found = [
            f"{math.degrees(shapes[(method, float(s))].total_bend):.0f}° at {format_step(s)}°"
            for s in steps
            if (method, float(s)) in shapes
        ]
        if found:
            bends.append(f"{method_label(method)} {join_and(found)}")
    if bends:
        text += " Total bend of the final chains: " + "; ".join(bends) + "."
    return text


NUMBER_WORDS = {2: "two", 3: "three", 4: "four"}


def section4_statement() -> str:
    """What the paper's section 4 states, from :data:`PAPER_SECTION4`."""
    parts = []
    for method in ("ccd", "iccd"):
        entries = [(s, c) for (m, s), c in PAPER_SECTION4.items() if m == method]
        if not entries:
            continue
        reached = [(s, c) for s, c in entries if c is not None]
        failed = [f"{format_step(s)}°" for s, c in entries if c is None]
        about = "about " if method == "iccd" else ""  # the paper's own word for iCCD
        counts = {c for _, c in reached}
        text = method_label(method)
        if reached and len(counts) == 1 and not failed and len(reached) > 1:
            count = f"{next(iter(counts)):,}".replace(",", " ")  # "32 500", as the paper has it
            steps = NUMBER_WORDS.get(len(reached), str(len(reached)))
            text += f" reached at all {steps} steps in {about}{count} cycles"
        elif reached:
            text += " reached " + join_and(
                [f"in {about}{c} cycles at {format_step(s)}°" for s, c in reached]
            )
        if failed:
            text += (" and" if reached else "") + f" did not reach at {join_and(failed)}"
        parts.append(text)
    return "; ".join(parts)


def bend_ratio(data: ReportData, method: str) -> float:
    """How much more ``method`` bends the chain at the largest step than at the smallest."""
    grid = data.grid
    if len(grid.steps) < 2 or method not in grid.methods:
        return math.nan
    lo, hi = min(grid.steps), max(grid.steps)
    ratios = []
    for index in grid.indices:
        for n in grid.n_values:
            a = data.row(method, "point", index, lo, n)
            b = data.row(method, "point", index, hi, n)
            if a is None or b is None or not (a.reached and b.reached) or a.total_bend <= 0:
                continue
            ratios.append(b.total_bend / a.total_bend)
    return statistics.median(ratios) if ratios else math.nan
