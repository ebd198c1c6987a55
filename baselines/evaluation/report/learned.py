"""The learned policy in ``report.md``: its points and paths beside CCD and iCCD, its study rows.

``nlink-eval paper --learned`` runs a learned cyclic policy's compiled solver on the paper's
points and paths (:mod:`baselines.evaluation.learned_paper`, ``learned.csv``) and in the
distribution study (:mod:`baselines.evaluation.learned_study`, the ``"learned"`` rows of
``distribution.csv``). This module lays out its rows (:class:`LearnedReport`, built by
:meth:`LearnedReport.from_suite`):

* :func:`learned_section`: the policy (identity, provenance, what is not evaluated), then per
  evaluated max step one table in the layout of the paper's Tables 1-4: per point or path and
  n, the learned policy's cycles and times beside CCD's and iCCD's (from ``results.csv``);
* :func:`learned_study_section`: in the distribution section, its rows of the study per step
  and n beside CCD's and iCCD's on the same targets;
* :func:`learned_table_rows`: the learned rows the paper's Tables 1-4 gain
  (:func:`baselines.evaluation.report.tables.paper_table`).

Where it stands against CCD and iCCD (the paper's claims judged with it) is
:mod:`baselines.evaluation.report.learned_claims`. A cell goes to the one that reached at the
lower cost, a not-reached solve costing infinity, as in the claims
(:mod:`baselines.evaluation.report.claims`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from baselines.evaluation.report.data import ReportData
from baselines.evaluation.report.markdown import (
    MISSING,
    cycles_cell,
    format_count,
    format_sig,
    format_step,
    markdown_table,
    method_label,
    row_label,
)

if TYPE_CHECKING:
    from baselines.evaluation.distribution import DistributionRow
    from baselines.evaluation.learned_paper import LearnedRow, LearnedSuite

__all__ = [
    "LEARNED_LABEL",
    "LearnedReport",
    "cost",
    "learned_section",
    "learned_study_section",
    "learned_table_rows",
]

LEARNED_LABEL = "learned"
"""The policy's label in the report's tables."""
_PROVENANCE_CHARS = 2000
_TASKS = ("point", "path")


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
        study: Its rows of the distribution study (``distribution.csv``, method
            ``"learned"``).
        learned_targets: ``K``: the first of each cell's random targets it solved there.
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
    study: tuple[DistributionRow, ...] = ()
    learned_targets: int = 0

    @classmethod
    def from_suite(
        cls,
        suite: LearnedSuite,
        rows: Iterable[LearnedRow],
        study: Iterable[DistributionRow] = (),
        learned_targets: int = 0,
    ) -> LearnedReport:
        """The report of ``suite``'s evaluation from ``rows`` and ``study`` (its rows only)."""
        from baselines.evaluation.learned_paper import LEARNED_METHOD
        from baselines.evaluation.learned_study import PAIRED_SUFFIX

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
            study=tuple(
                row
                for row in study
                if row.method == LEARNED_METHOD or row.method.endswith(PAIRED_SUFFIX)
            ),
            learned_targets=int(learned_targets),
        )

    def row(self, task: str, index: int, step: float, n: int) -> LearnedRow | None:
        """The solve of point or path ``index`` at ``step`` and ``n``, if there is one."""
        for row in self.rows:
            if (row.task, row.index, row.max_step_deg, row.n_links) == (
                task, int(index), float(step), int(n),
            ):  # fmt: skip
                return row
        return None

    def targets_row(self, step: float, n: int, method: str = "learned") -> DistributionRow | None:
        """Its random-targets row of ``(step, n)``, or ``method``'s on the same targets."""
        name = "learned" if method == "learned" else f"{method}@learned"
        for row in self.study:
            if (row.method, row.study, row.max_step_deg, row.n_links) == (
                name, "targets", float(step), int(n),
            ):  # fmt: skip
                return row
        return None

    def has(self, task: str, step: float) -> bool:
        """Whether it has any row of ``task`` at ``step``."""
        return any(r.task == task and r.max_step_deg == float(step) for r in self.rows)


def cost(row: Any) -> float | None:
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


def _time_cell(row: Any) -> str:
    return MISSING if row is None else format_sig(1e6 * row.time_s)


def learned_table_rows(
    data: ReportData, learned: LearnedReport | None, task: str, index: int, step: float
) -> list[list[str]]:
    """The rows a block of the paper's Tables 1-4 gains: the learned policy's cycles and time.

    None where the policy has no row of ``task`` at ``step`` (or without ``learned``).
    """
    if learned is None or not learned.has(task, step):
        return []
    rows = [learned.row(task, index, step, n) for n in data.grid.n_values]
    return [
        ["", f"{LEARNED_LABEL} cycles", *(cycles_cell(r) for r in rows)],  # type: ignore[arg-type]
        ["", f"{LEARNED_LABEL} time [µs]", *(_time_cell(r) for r in rows)],
    ]


def _step_table(data: ReportData, learned: LearnedReport, step: float) -> list[str]:
    header = [f"{format_step(step)}°", "", *(str(n) for n in learned.n_values)]
    body: list[list[str]] = []
    baselines = [m for m in ("ccd", "iccd") if m in data.grid.methods]
    for task in _TASKS:
        for index in data.grid.indices:
            rows = [learned.row(task, index, step, n) for n in learned.n_values]
            body.append(
                [
                    row_label(task, index, step),
                    f"{LEARNED_LABEL} cycles",
                    *(cycles_cell(r) for r in rows),  # type: ignore[arg-type]
                ]
            )
            for method in baselines:
                found = [data.row(method, task, index, step, n) for n in learned.n_values]
                body.append(["", f"{method_label(method)} cycles", *map(cycles_cell, found)])
            body.append(["", f"{LEARNED_LABEL} time [µs]", *map(_time_cell, rows)])
            for method in baselines:
                found = [data.row(method, task, index, step, n) for n in learned.n_values]
                body.append(["", f"{method_label(method)} time [µs]", *map(_time_cell, found)])
    return markdown_table(header, body)


def _rate(rate: float) -> str:
    percent = 100.0 * rate
    return f"{percent:.0f} %" if float(percent).is_integer() else f"{percent:.1f} %"


def _study_table(data: ReportData, learned: LearnedReport, step: float) -> list[str]:
    header = ["", *(str(n) for n in learned.n_values)]
    mine = [learned.targets_row(step, n) for n in learned.n_values]
    body: list[list[str]] = []
    methods = [m for m in ("ccd", "iccd") if m in data.grid.methods]
    for label, text in (
        ("success", lambda r: _rate(r.success_rate)),
        ("median", lambda r: format_count(r.cycles_median)),
        ("p90", lambda r: f"{r.cycles_p90:.0f}"),
    ):
        cells = [(LEARNED_LABEL, mine)] + [
            (method_label(m), [learned.targets_row(step, n, m) for n in learned.n_values])
            for m in methods
        ]
        for name, found in cells:
            body.append([f"{name} {label}", *(MISSING if r is None else text(r) for r in found)])
    body.append(
        [
            f"{LEARNED_LABEL} fewest cycles of all",
            *(
                MISSING if r is None or r.wins_cycles is None else _rate(r.wins_cycles / r.samples)
                for r in mine
            ),
        ]
    )
    return markdown_table(header, body)


def _study_text(data: ReportData, learned: LearnedReport) -> str:
    samples = {r.samples for r in learned.study if r.study == "targets"}
    shown = ", ".join(str(k) for k in sorted(samples)) or str(learned.learned_targets)
    return (
        f"Its distribution rows (method `learned` in `distribution.csv`): the first {shown} of "
        f"the {data.grid.targets} random targets of each cell, the ones CCD and iCCD solve "
        "there; CCD's and iCCD's rows below are theirs on the same targets (methods "
        "`ccd@learned`, `iccd@learned` in `distribution.csv`), so the rows pair target by "
        'target. "Fewest cycles of all" is the share of those targets on which it reached in '
        "fewer cycles than every method of the grid (a target not reached costing infinity). "
        "Its sensitivity rows (each paper point moved in the first directions) are in "
        "`distribution.csv`."
    )


def learned_section(data: ReportData, learned: LearnedReport) -> list[str]:
    """The section on the learned policy: what it is, then its tables per max step.

    Args:
        data: The report's rows (CCD's and iCCD's points, paths and study rows come from it).
        learned: The policy's evaluation.
    """
    supported = ", ".join(f"{format_step(s)}°" for s in learned.supported_steps)
    lines = [
        f"Policy `{learned.identity}` (a digest of its two files) from `{learned.source}`: "
        f"cyclic mode, schedule {method_label(learned.schedule)}, made for max step "
        f"{supported} and n = {learned.min_links}..{learned.max_links}. It was run by its "
        'compiled solver (`solve("learned")`, `solve_path("learned")`: the policy\'s '
        "`NLinkChain-v0` episodes, bit for bit, one env step per cycle as for CCD) on the "
        "paper's points and paths from the straight chain, under the grid's error limit, cap "
        "and waypoint spacing; rows in `learned.csv`. Its time is the compiled solve's wall "
        "time, measured as CCD's is, so the two compare (the policy's forward pass makes a "
        "cycle dearer than CCD's).",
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
    for step in learned.steps:
        lines += [f"### The learned policy at {format_step(step)}°, points and paths", ""]
        lines += _step_table(data, learned, step)
        lines.append("")
    return lines


def learned_study_section(data: ReportData, learned: LearnedReport) -> list[str]:
    """The learned rows of the distribution study, per step a table per n (ends blank)."""
    if not learned.study:
        return []
    lines = [_study_text(data, learned), ""]
    for step in learned.steps:
        if any(learned.targets_row(step, n) for n in learned.n_values):
            lines += [
                f"### The learned policy at {format_step(step)}°: cycles over random targets",
                "",
            ]
            lines += _study_table(data, learned, step)
            lines.append("")
    return lines
