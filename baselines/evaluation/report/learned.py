"""The learned policy in ``report.md``: its point tables beside CCD and iCCD, and where it stands.

``nlink-eval paper --learned`` evaluates a learned cyclic policy on the paper's points
(:mod:`baselines.evaluation.learned_paper`, ``learned.csv``). This module lays out its rows
(:class:`LearnedReport`, built by :meth:`LearnedReport.from_suite`):

* :func:`learned_section`: the policy (identity, provenance, what is not evaluated), then per
  evaluated max step one table in the layout of the paper's Tables 1 and 3: per point and n,
  the learned policy's cycles beside CCD's and iCCD's (from ``results.csv``);
* :func:`learned_claim_lines`: the claims section's word on it, per max step: in how many of
  the point cells it needs fewer cycles than CCD (and than iCCD), whether it reaches every cell
  and, for the steps it does not support, that they were not evaluated.

A cell goes to the policy that reached at the lower cost, a not-reached solve costing infinity,
as in the claims (:mod:`baselines.evaluation.report.claims`).
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from baselines.evaluation.report.data import ReportData, Tally
from baselines.evaluation.report.markdown import (
    MISSING,
    NOT_REACHED,
    cycles_cell,
    format_sig,
    format_step,
    markdown_table,
    method_label,
    row_label,
)

if TYPE_CHECKING:
    from baselines.evaluation.learned_paper import LearnedRow, LearnedSuite

__all__ = ["LEARNED_LABEL", "LearnedReport", "learned_claim_lines", "learned_section"]

LEARNED_LABEL = "learned"
"""The policy's label in the report's tables."""
_PROVENANCE_CHARS = 2000


@dataclass(frozen=True)
class LearnedReport:
    """What the report shows of one learned policy's evaluation.

    Attributes:
        identity: The policy's identity (``learned.csv``'s ``policy`` column).
        source: Where its files lie, as the run was given them.
        schedule: The cyclic schedule it acts in.
        supported_steps: The max steps [deg] its settings support.
        min_links: The shortest chain it supports.
        max_links: The longest chain it supports.
        steps: The grid's max steps evaluated.
        n_values: The grid's sizes evaluated.
        not_evaluated: What of the grid is not evaluated, one phrase each.
        provenance: Its JSON ``provenance``.
        rows: Its rows of the evaluated cells (``learned.csv``).
        paths_note: Why the paths are not evaluated (empty: nothing said).
    """

    identity: str
    source: str
    schedule: str
    supported_steps: tuple[float, ...]
    min_links: int
    max_links: int
    steps: tuple[float, ...]
    n_values: tuple[int, ...]
    not_evaluated: tuple[str, ...] = ()
    provenance: Mapping[str, Any] = field(default_factory=dict)
    rows: tuple[LearnedRow, ...] = ()
    paths_note: str = ""

    @classmethod
    def from_suite(cls, suite: LearnedSuite, rows: Iterable[LearnedRow]) -> LearnedReport:
        """The report of ``suite``'s evaluation from ``rows`` (those of other policies ignored)."""
        from baselines.evaluation.learned_paper import PATHS_NOTE

        settings = suite.settings
        wanted = set(suite.keys())
        return cls(
            identity=suite.identity,
            source=str(suite.directory),
            schedule=str(settings.schedule),
            supported_steps=tuple(float(s) for s in settings.max_step_deg),
            min_links=int(settings.min_links),
            max_links=int(settings.max_links),
            steps=suite.steps,
            n_values=suite.n_values,
            not_evaluated=tuple(suite.not_evaluated()),
            provenance=suite.provenance,
            rows=tuple(row for row in rows if row.key in wanted),
            paths_note=PATHS_NOTE,
        )

    def row(self, index: int, step: float, n: int) -> LearnedRow | None:
        """The episode of point ``index`` at ``step`` and ``n``, if there is one."""
        for row in self.rows:
            if (row.point, row.max_step_deg, row.n_links) == (int(index), float(step), int(n)):
                return row
        return None


def _learned_cell(row: LearnedRow | None) -> str:
    if row is None:
        return MISSING
    return str(row.cycles) if row.reached else f"{NOT_REACHED} ({row.cycles})"


def _cost(row: Any) -> float | None:
    """Cycles when reached, infinity when not, ``None`` when missing."""
    if row is None:
        return None
    return float(row.cycles) if row.reached else math.inf


def _provenance_text(provenance: Mapping[str, Any]) -> list[str]:
    if not provenance:
        return ["Provenance: none recorded in the policy's settings file.", ""]
    text = json.dumps(dict(provenance), sort_keys=True, default=str)
    if len(text) > _PROVENANCE_CHARS:
        text = text[:_PROVENANCE_CHARS] + " ... (cut; the whole of it is in learned.csv)"
    return ["Provenance (the policy's settings file):", "", "```json", text, "```", ""]


def _step_table(data: ReportData, learned: LearnedReport, step: float) -> list[str]:
    header = [f"{format_step(step)}°", "", *(str(n) for n in learned.n_values)]
    body: list[list[str]] = []
    baselines = [m for m in ("ccd", "iccd") if m in data.grid.methods]
    for index in data.grid.indices:
        rows = [learned.row(index, step, n) for n in learned.n_values]
        body.append(
            [
                row_label("point", index, step),
                f"{LEARNED_LABEL} cycles",
                *(_learned_cell(r) for r in rows),
            ]
        )
        for method in baselines:
            body.append(
                [
                    "",
                    f"{method_label(method)} cycles",
                    *(
                        cycles_cell(data.row(method, "point", index, step, n))
                        for n in learned.n_values
                    ),
                ]
            )
        body.append(
            [
                "",
                f"{LEARNED_LABEL} time [ms]",
                *(MISSING if r is None else format_sig(1e3 * r.time_s) for r in rows),
            ]
        )
    return markdown_table(header, body)


def learned_section(data: ReportData, learned: LearnedReport) -> list[str]:
    """The section on the learned policy: what it is, then its point tables per max step.

    Args:
        data: The report's rows (CCD's and iCCD's points come from it).
        learned: The policy's evaluation.
    """
    supported = ", ".join(f"{format_step(s)}°" for s in learned.supported_steps)
    lines = [
        f"Policy `{learned.identity}` (a digest of its two files) from `{learned.source}`: "
        f"cyclic mode, schedule {method_label(learned.schedule)}, made for max step "
        f"{supported} and n = {learned.min_links}..{learned.max_links}. It was run through "
        "`NLinkChain-v0` in cyclic mode on the paper's points from the straight chain, one "
        "env step per cycle as for CCD, under the grid's error limit and cap, the episodes "
        "of one n in lockstep (one batched forward pass per step); rows in `learned.csv`. Its "
        "time is the episode's share of the lockstep's wall time (Python env steps and the "
        "forward pass), not comparable with the compiled solvers' times.",
        "",
    ]
    lines += _provenance_text(learned.provenance)
    if learned.not_evaluated:
        lines += [
            "Not evaluated (the policy does not support them): "
            + "; ".join(learned.not_evaluated)
            + ".",
            "",
        ]
    if learned.paths_note:
        lines += [learned.paths_note, ""]
    for step in learned.steps:
        lines += [f"### The learned policy at {format_step(step)}°, points", ""]
        lines += _step_table(data, learned, step)
        lines.append("")
    return lines


def _versus(
    data: ReportData, learned: LearnedReport, method: str, step: float
) -> tuple[Tally, list[float]]:
    """Cells won by the learned policy against ``method`` at ``step``, and its cycle ratios."""
    tally = Tally()
    ratios: list[float] = []
    for index in data.grid.indices:
        for n in learned.n_values:
            mine = _cost(learned.row(index, step, n))
            theirs = _cost(data.row(method, "point", index, step, n))
            tally.add(mine, theirs)
            if mine is not None and theirs is not None and math.isfinite(mine + theirs):
                if theirs > 0:
                    ratios.append(mine / theirs)
    return tally, ratios


def _standing(tally: Tally) -> str:
    if tally.total == 0:
        return "no data"
    if tally.first > tally.second:
        return "ahead of"
    if tally.second > tally.first:
        return "behind"
    return "level with"


def _step_sentence(data: ReportData, learned: LearnedReport, step: float) -> str:
    cells = [(i, n) for i in data.grid.indices for n in learned.n_values]
    rows = [learned.row(i, step, n) for i, n in cells]
    present = [r for r in rows if r is not None]
    reached = [r for r in present if r.reached]
    missed = [
        f"{row_label('point', i, step)} n = {n}"
        for (i, n), r in zip(cells, rows, strict=True)
        if r is not None and not r.reached
    ]
    text = (
        f"At {format_step(step)}°, on {len(cells)} point cells (points "
        f"{', '.join(str(i) for i in data.grid.indices)}, n = "
        f"{', '.join(str(n) for n in learned.n_values)}): the learned policy reached "
        f"{len(reached)} of {len(present)}"
    )
    others = []
    for method in ("ccd", "iccd"):
        found = [data.row(method, "point", i, step, n) for i, n in cells]
        if method in data.grid.methods and any(r is not None for r in found):
            done = sum(r is not None and r.reached for r in found)
            others.append(f"{method_label(method)} {done}")
    if others:
        text += f" ({', '.join(others)})"
    if not present:
        text += "; no rows"
    elif missed:
        text += f"; not reached: {', '.join(missed)}"
    else:
        text += "; it reaches every cell"
    parts = []
    for method in ("ccd", "iccd"):
        if method not in data.grid.methods:
            continue
        tally, ratios = _versus(data, learned, method, step)
        if tally.total == 0:
            continue
        ratio = format_sig(statistics.median(ratios)) if ratios else MISSING
        parts.append(
            f"against {method_label(method)} it needs fewer cycles in **{tally.first}** of "
            f"{tally.total} cells, more in {tally.second}, as many in {tally.tie} (median "
            f"learned / {method_label(method)} cycles {ratio} over the cells both reached): "
            f"**{_standing(tally)} {method_label(method)}**"
        )
    if parts:
        text += "; " + "; ".join(parts)
    return text + "."


def learned_claim_lines(data: ReportData, learned: LearnedReport) -> list[str]:
    """The claims section's subsection on the learned policy (per max step, then the rest).

    Args:
        data: The report's rows (CCD's and iCCD's points).
        learned: The policy's evaluation.
    """
    lines = [
        "### Where the learned policy stands",
        "",
        "Claim 1 compares CCD and iCCD on the points; the learned policy (`--learned`, "
        f"`{learned.identity}`) is set beside them on the same cells, in cycles (a cell goes "
        "to the one that reached in fewer; a not-reached solve costs infinity).",
        "",
    ]
    lines += [f"- {_step_sentence(data, learned, step)}" for step in learned.steps]
    if learned.not_evaluated:
        lines.append(
            "- Not evaluated, as the policy does not support them: "
            + "; ".join(learned.not_evaluated)
            + "."
        )
    lines.append("- Paths: not evaluated (see the learned policy's section).")
    lines.append("")
    return lines
