"""``report.md``: the sections in order (:func:`build_report`), written with the figures.

The sections: the run, Tables 1-4 and the agreement (:mod:`baselines.evaluation.report.tables`), the
shape study (:mod:`baselines.evaluation.report.claims`), the distribution over random targets
(:mod:`baselines.evaluation.report.distribution`), with ``--learned`` the learned policy on the
points, paths and random targets (:mod:`baselines.evaluation.report.learned`; its rows are also in
Tables 1-4), the claims
(:mod:`baselines.evaluation.report.claims`), the comparators, the figures
(:mod:`baselines.evaluation.report.figures`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from baselines.evaluation.distribution import DistributionRow
from baselines.evaluation.grid import Grid
from baselines.evaluation.report.claims import claims_section, shape_section
from baselines.evaluation.report.data import ReportData
from baselines.evaluation.report.distribution import distribution_section
from baselines.evaluation.report.figures import make_figures, study_figure
from baselines.evaluation.report.learned import (
    LearnedReport,
    learned_section,
    learned_study_section,
)
from baselines.evaluation.report.markdown import format_step, method_label
from baselines.evaluation.report.paper_data import PAPER_TABLES, PaperTime, load_paper_times
from baselines.evaluation.report.tables import agreement_section, comparators_section, paper_table
from baselines.evaluation.results_csv import ResultRow

__all__ = ["build_report", "write_report"]


def _numbers(values: Iterable[float]) -> str:
    return ", ".join(f"{v:g}" for v in sorted(set(values)))


def _settings_text(data: ReportData) -> str:
    """The settings the rows ran under, as the report's first paragraph states them.

    The error limit and the cap come from the rows of the grid (``error_limit``,
    ``max_cycles``), the waypoint spacing from the grid (the rows do not store it); with no
    rows, everything is the grid's. Rows that disagree are stated as they are.
    """
    grid = data.grid
    rows = [data.rows[key] for key in grid.keys() if key in data.rows]
    limits = {row.error_limit for row in rows} or {grid.error_limit}
    limit = (
        f"error limit {_numbers(limits)}"
        if len(limits) == 1
        else (f"error limits {_numbers(limits)} (the rows differ)")
    )
    per_link = {row.max_cycles / row.n_links for row in rows} or {grid.cycles_per_link}
    if len(per_link) == 1 and float(next(iter(per_link))).is_integer():
        cap = f"a cap of {int(next(iter(per_link)))} n cycles per solve (per waypoint on a path)"
    else:
        caps = _numbers(row.max_cycles for row in rows)
        cap = f"caps of {caps} cycles per solve (per waypoint on a path; the rows differ)"
    return f"{limit}, {cap}, path waypoints every {grid.path_spacing:g} link lengths"


def _study_settings(grid: Grid) -> str:
    """The distribution study's settings, as the report's grid paragraph states them."""
    if not grid.distribution_cells():
        return "no distribution study (0 random targets per cell)"
    return (
        f"distribution study: {grid.targets} random targets per cell (seed {grid.seed}) and "
        f"each paper point moved by {grid.sensitivity_radius:g} in "
        f"{grid.sensitivity_directions} directions"
    )


def build_report(
    rows: Iterable[ResultRow],
    grid: Grid,
    paper: Iterable[PaperTime] | None = None,
    figures: Mapping[str, str] | None = None,
    run_info: Mapping[str, Any] | None = None,
    distribution: Iterable[DistributionRow] | None = None,
    learned: LearnedReport | None = None,
) -> str:
    """The Markdown text of ``report.md``.

    Args:
        rows: The solves (rows outside ``grid`` are ignored).
        grid: What the report lays out.
        paper: The paper's times (default :func:`load_paper_times`).
        figures: Figure title -> path relative to the report, listed in the figures section.
        run_info: ``name -> value`` facts about the run, listed at the top.
        distribution: The distribution study's rows (``distribution.csv``); rows outside the
            grid's study are ignored.
        learned: The learned policy's evaluation (``nlink-eval paper --learned``): its rows in
            Tables 1-4, its section after the distribution's and its word in the claims;
            ``None`` leaves them out.

    Returns:
        The report.
    """
    data = ReportData(
        rows, load_paper_times() if paper is None else paper, grid, distribution or ()
    )
    lines = [
        "# NLinkChain: the paper's evaluation",
        "",
        'Trebuna and Bobovsky (2011), "Cyclic Calculation of Inverse Kinematics for n-link '
        'Serial Mechanism", reproduced under `docs/semantics.md`: unit links, start straight '
        f"along +x, {_settings_text(data)}.",
        "",
        f"Grid: n = {', '.join(str(n) for n in grid.n_values)}; max step "
        f"{', '.join(format_step(s) + '°' for s in grid.steps)}; methods "
        f"{', '.join(method_label(m) for m in grid.methods)} on points and paths 1-3; "
        f"comparators {', '.join(method_label(m) for m in grid.comparators) or 'none'} on "
        f"the points; shape study n = {grid.shape_n}, point {grid.shape_index}, "
        f"{', '.join(format_step(s) + '°' for s in grid.shape_steps)}; "
        + _study_settings(grid)
        + ".",
        "",
    ]
    expected = grid.keys()
    present = sum(key in data.rows for key in expected)
    lines.append(f"- solves in the grid: {len(expected)}, with results: {present}")
    for name, value in (run_info or {}).items():
        lines.append(f"- {name}: {value}")
    lines += [
        "",
        'Legend: "not reached (N)" = the solve hit the cap after N cycles; † = reached / not '
        "reached differs from the paper; – = no data. Our times are wall times of one solve on "
        "this machine (compiled kernel); the paper's are MATLAB times on its computer. Position "
        "updates are the paper's cost model, the sum of (n - i) over updated joints i.",
        "",
        "## Tables 1-4 (the paper's layout)",
        "",
    ]
    for number, method, task, title in PAPER_TABLES:
        if method in grid.methods:
            lines += paper_table(data, number, method, task, title, learned)
            lines.append("")
    lines += ["## Agreement with the paper on reached / not reached", ""]
    agreement_lines, _ = agreement_section(data)
    lines += agreement_lines
    lines.append("")
    lines += ["## Shape study (paper section 4)", ""]
    shape_lines, shape_facts = shape_section(data)
    lines += shape_lines
    lines.append("")
    lines += ["## Distribution over random targets", ""]
    lines += distribution_section(data)
    if learned is not None:
        lines += learned_study_section(data, learned)
    if learned is not None:
        lines += ["## The learned policy on the paper's points and paths", ""]
        lines += learned_section(data, learned)
    lines += ["## The paper's claims against our numbers", ""]
    lines += claims_section(data, shape_facts, learned=learned)
    lines += ["## Comparators", ""]
    lines += comparators_section(data)
    if figures:
        lines += ["## Figures", ""]
        for title, path in figures.items():
            lines += [f"### {title}", "", f"![{title}]({path})", ""]
    return "\n".join(lines).rstrip() + "\n"


def write_report(
    out_dir: str | Path,
    rows: Iterable[ResultRow],
    grid: Grid,
    run_info: Mapping[str, Any] | None = None,
    distribution: Iterable[DistributionRow] | None = None,
    drawn: Mapping[str, Path] | None = None,
    learned: LearnedReport | None = None,
) -> tuple[Path, dict[str, Path]]:
    """Write ``out_dir/report.md`` and the figures (under ``out_dir/figures``).

    Args:
        out_dir: The output directory.
        rows: The solves.
        grid: What the report lays out.
        run_info: ``name -> value`` facts about the run, listed at the top.
        distribution: The distribution study's rows, for its section, figure and claims.
        drawn: The figures of :func:`~baselines.evaluation.report.figures.paper_figures`, already
            drawn from these ``rows`` into ``out_dir/figures``; ``None`` draws them here.
        learned: The learned policy's evaluation, for its section and claims (``None``: none).

    Returns:
        The report's path and the figures (title -> path).
    """
    out = Path(out_dir)
    rows = list(rows)
    study = list(distribution or ())
    paper = load_paper_times()
    if drawn is None:
        figures = make_figures(out / "figures", rows, grid, paper, distribution=study)
    else:
        figures = dict(drawn)
        figures.update(study_figure(out / "figures", rows, grid, paper, distribution=study))
    relative = {title: path.relative_to(out).as_posix() for title, path in figures.items()}
    text = build_report(rows, grid, paper, relative, run_info, distribution=study, learned=learned)
    report = out / "report.md"
    report.write_text(text, encoding="utf-8")
    return report, figures
