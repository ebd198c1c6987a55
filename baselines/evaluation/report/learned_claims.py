"""The paper's claims judged with the learned policy: where it stands against CCD and iCCD.

The claims section's last subsection with ``--learned`` (:func:`learned_claim_lines`): per max
step and per n, on the paper's points, on its paths and on the distribution study's random
targets, the learned policy beside CCD and iCCD, every number from the rows
(:class:`~baselines.evaluation.report.learned.LearnedReport`, ``results.csv``,
``distribution.csv``):

* points and paths: the cells (3 per n) in which it needs fewer cycles / more / as many, a
  solve not reached costing infinity, as in the claims (:class:`~baselines.evaluation.report.
  data.Tally`), and the median of its cycle ratio over the cells both reached;
* random targets: its success rate, median and p90 of the cycles on the first K targets of a
  cell against theirs on the same targets (their ``"ccd@learned"`` rows), and the share of the
  targets on which it needed the fewest cycles of all.

Per step a verdict follows the claims' rule: **ahead of** a method when it wins more cells than
it loses, **behind** when it loses more, **level with** on a tie.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence

from baselines.evaluation.report.data import ReportData, Tally
from baselines.evaluation.report.learned import LearnedReport, cost
from baselines.evaluation.report.markdown import (
    MISSING,
    format_count,
    format_sig,
    format_step,
    markdown_table,
    method_label,
)

__all__ = ["learned_claim_lines"]

_TASKS = ("point", "path")


def _versus(
    data: ReportData, learned: LearnedReport, method: str, task: str, step: float, ns: Sequence[int]
) -> tuple[Tally, list[float]]:
    """Cells won by the learned policy against ``method``, and its cycle ratios."""
    tally = Tally()
    ratios: list[float] = []
    for index in data.grid.indices:
        for n in ns:
            mine = cost(learned.row(task, index, step, n))
            theirs = cost(data.row(method, task, index, step, n))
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


def _rate(rate: float) -> str:
    return f"{100.0 * rate:.0f} %"


def _study_cells(data: ReportData, learned: LearnedReport, step: float, n: int) -> list[str]:
    mine = learned.targets_row(step, n)
    if mine is None:
        return [MISSING, MISSING, MISSING]
    methods = [m for m in ("ccd", "iccd") if m in data.grid.methods]
    theirs = [(m, learned.targets_row(step, n, m)) for m in methods]
    success = _rate(mine.success_rate) + "".join(
        f" / {_rate(r.success_rate)}" for _, r in theirs if r is not None
    )
    median = format_count(mine.cycles_median) + "".join(
        f" / {format_count(r.cycles_median)}" for _, r in theirs if r is not None
    )
    wins = MISSING if mine.wins_cycles is None else _rate(mine.wins_cycles / mine.samples)
    return [success, median, wins]


def _table(data: ReportData, learned: LearnedReport) -> list[str]:
    methods = [m for m in ("ccd", "iccd") if m in data.grid.methods]
    header = ["max step", "n"]
    for task in _TASKS:
        header += [f"{task}s vs {method_label(m)}" for m in methods]
    others = " / ".join(method_label(m) for m in methods)
    header += [
        f"targets: success (learned / {others})",
        f"median cycles (learned / {others})",
        "fewest of all",
    ]
    body = []
    for step in learned.steps:
        for n in learned.n_values:
            cells = [f"{format_step(step)}°", str(n)]
            for task in _TASKS:
                cells += [_versus(data, learned, m, task, step, [n])[0].cell() for m in methods]
            body.append(cells + _study_cells(data, learned, step, n))
    return markdown_table(header, body)


def _task_sentence(data: ReportData, learned: LearnedReport, task: str, step: float) -> str:
    parts = []
    for method in ("ccd", "iccd"):
        if method not in data.grid.methods:
            continue
        tally, ratios = _versus(data, learned, method, task, step, learned.n_values)
        if tally.total == 0:
            continue
        ratio = format_sig(statistics.median(ratios)) if ratios else MISSING
        parts.append(
            f"fewer cycles than {method_label(method)} in **{tally.first}** of {tally.total} "
            f"cells, more in {tally.second}, as many in {tally.tie} (median ratio {ratio}): "
            f"**{_standing(tally)} {method_label(method)}**"
        )
    missed = [
        f"{task} {i} n = {n}"
        for i in data.grid.indices
        for n in learned.n_values
        if (r := learned.row(task, i, step, n)) is not None and not r.reached
    ]
    text = f"on the {task}s " + ("; ".join(parts) if parts else "no data")
    if missed:
        text += f"; not reached: {', '.join(missed)}"
    return text


def _study_sentence(data: ReportData, learned: LearnedReport, step: float) -> str:
    parts = []
    for method in ("ccd", "iccd"):
        pairs = [
            (mine, theirs)
            for n in learned.n_values
            if (mine := learned.targets_row(step, n)) is not None
            and (theirs := learned.targets_row(step, n, method)) is not None
        ]
        if not pairs:
            continue
        lower = sum(a.cycles_median < b.cycles_median for a, b in pairs)
        at_least = sum(a.success_rate >= b.success_rate for a, b in pairs)
        tail = sum(a.cycles_p90 <= b.cycles_p90 for a, b in pairs)
        parts.append(
            f"against {method_label(method)} a lower median in **{lower}** of {len(pairs)} "
            f"sizes, a success rate at least as high in {at_least}, a p90 at most as high in "
            f"{tail}"
        )
    if not parts:
        return "on the random targets no data"
    return "on the random targets " + "; ".join(parts)


def _every_n(data: ReportData, learned: LearnedReport, step: float) -> str:
    """Whether it beats CCD at every n: at least as many cells won as lost, and the median."""
    short = []
    for n in learned.n_values:
        won = lost = 0
        for task in _TASKS:
            tally, _ = _versus(data, learned, "ccd", task, step, [n])
            won, lost = won + tally.first, lost + tally.second
        mine, theirs = learned.targets_row(step, n), learned.targets_row(step, n, "ccd")
        median = mine is None or theirs is None or mine.cycles_median < theirs.cycles_median
        if lost > won or not median:
            short.append(str(n))
    if "ccd" not in data.grid.methods:
        return ""
    if not short:
        return (
            f"At {format_step(step)}° it beats CCD at every n evaluated (no fewer point and path "
            "cells won than lost, and a lower median over the random targets)."
        )
    return (
        f"At {format_step(step)}° it does not beat CCD at every n: not at n = {', '.join(short)} "
        "(more point and path cells lost than won, or a median over the random targets not "
        "lower)."
    )


def learned_claim_lines(data: ReportData, learned: LearnedReport) -> list[str]:
    """The claims section's subsection on the learned policy (a table, then per max step).

    Args:
        data: The report's rows (CCD's and iCCD's points, paths and study rows).
        learned: The policy's evaluation.
    """
    lines = [
        "### Where the learned policy stands",
        "",
        "Claims 1 and 2 compare CCD and iCCD on the points and the paths; the learned policy "
        f"(`--learned`, `{learned.identity}`) is set beside them on the same cells, in cycles "
        "(a cell goes to the one that reached in fewer; a not-reached solve costs infinity), "
        "and on the random targets of the distribution study. Per max step and n: the point "
        'and path cells won / lost / tied against each method ("fewer / more / tie"), then on '
        "the random targets the success rates and medians, and the share of targets on which "
        "it needed the fewest cycles of all.",
        "",
    ]
    lines += _table(data, learned)
    lines.append("")
    for step in learned.steps:
        parts = [_task_sentence(data, learned, task, step) for task in _TASKS]
        parts.append(_study_sentence(data, learned, step))
        lines.append(f"- At {format_step(step)}°: " + "; ".join(parts) + ".")
        verdict = _every_n(data, learned, step)
        if verdict:
            lines.append(f"  {verdict}")
    if learned.not_evaluated:
        lines.append(
            "- Not evaluated, as the policy does not support them: "
            + "; ".join(learned.not_evaluated)
            + "."
        )
    lines.append("")
    return lines
