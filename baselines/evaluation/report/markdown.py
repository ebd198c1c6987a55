"""Markdown helpers of the reports: numbers in table cells, labels, and tables.

Used by ``report.md`` (:mod:`baselines.evaluation.report`) and by ``policies.md``
(:mod:`baselines.evaluation.policy_eval`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from baselines.evaluation.report.paper_data import PaperTime
    from baselines.evaluation.results_csv import ResultRow

__all__ = [
    "METHOD_LABELS",
    "MISSING",
    "NOT_REACHED",
    "cycles_cell",
    "format_count",
    "format_sig",
    "format_step",
    "markdown_table",
    "method_label",
    "row_label",
]

NOT_REACHED = "not reached"
MISSING = "–"
METHOD_LABELS: dict[str, str] = {
    "ccd": "CCD",
    "iccd": "iCCD",
    "jt": "Jacobian transpose",
    "dls": "damped least squares",
    "fabrik": "FABRIK",
    "two_joint": "two-joint plan",
}


def format_sig(value: float) -> str:
    """Three significant digits without exponents (table cells).

    >>> format_sig(1234.5), format_sig(12.345), format_sig(1.2345), format_sig(0.012345)
    ('1234', '12.3', '1.23', '0.0123')
    >>> format_sig(float("nan"))
    '–'
    """
    if not math.isfinite(value):
        return MISSING
    magnitude = abs(value)
    if magnitude >= 100:
        return f"{value:.0f}"
    if magnitude >= 10:
        return f"{value:.1f}"
    if magnitude >= 1:
        return f"{value:.2f}"
    return f"{value:.3g}"


def format_count(value: float) -> str:
    """A count or a median of counts: an integer where it is one.

    >>> format_count(12.0), format_count(12.5)
    ('12', '12.5')
    """
    if not math.isfinite(value):
        return MISSING
    return str(int(value)) if float(value).is_integer() else f"{value:.1f}"


def format_step(step: float) -> str:
    """A max step [deg] without a needless fraction (``1``, ``22.5``)."""
    return f"{float(step):g}"


def row_label(task: str, index: int, step: float) -> str:
    """The label of a table row: ``"Point 1 10°"``, ``"Path 3 1°"``."""
    return f"{'Path' if task == 'path' else 'Point'} {index} {format_step(step)}°"


def method_label(method: str) -> str:
    """The display name of a method (``"iccd"`` -> ``"iCCD"``)."""
    return METHOD_LABELS.get(method, method)


def markdown_table(header: Sequence[str], body: Iterable[Sequence[str]]) -> list[str]:
    """Lines of a Markdown table.

    >>> markdown_table(["a", "b"], [["1", "2"]])
    ['| a | b |', '|---|---|', '| 1 | 2 |']
    """
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(cells) + " |" for cells in body]
    return lines


def cycles_cell(row: ResultRow | None, paper: PaperTime | None = None) -> str:
    """A solve's cycles: ``"812"``, ``"not reached (100000)"``; ``†`` where the paper differs."""
    if row is None:
        return MISSING
    text = str(row.cycles) if row.reached else f"{NOT_REACHED} ({row.cycles})"
    if paper is not None and paper.reached != row.reached:
        text += " †"
    return text
