"""The report's figures: the paper's Fig. 2-8 from our rows, and a comparator figure.

Drawn with matplotlib on bare :class:`matplotlib.figure.Figure` objects (the Agg canvas): no
``pyplot`` state, no display and no global backend switch. The final chains of Fig. 6-8 are
drawn from the ``q`` column of the shape rows, so the figures need nothing but ``results.csv``.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from baselines.evaluation.distribution import DistributionRow
from baselines.evaluation.grid import Grid
from baselines.evaluation.report.data import ReportData, chain
from baselines.evaluation.report.distribution import DISTRIBUTION_FIGURE, distribution_figure
from baselines.evaluation.report.markdown import format_step, method_label, row_label
from baselines.evaluation.report.paper_data import PaperTime, load_paper_times
from baselines.evaluation.results_csv import ResultRow
from chain_env.task import paper_point

__all__ = ["FIGURE_NUMBERS", "make_figures"]


STEP_STYLES = ("-", "--", ":", "-.")


INDEX_COLOURS = ("C0", "C1", "C2", "C3")


FIGURE_NUMBERS: dict[tuple[str, str], int] = {
    ("ccd", "point"): 2,
    ("ccd", "path"): 3,
    ("iccd", "point"): 4,
    ("iccd", "path"): 5,
}


def _new_figure(width: float, height: float) -> Any:
    # A bare Figure draws on the Agg canvas: no pyplot, no display, no global backend switch.
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def _series_figure(data: ReportData, method: str, task: str, path: Path) -> None:
    grid = data.grid
    fig = _new_figure(15, 4.6)
    axes = fig.subplots(1, 3)
    panels = (
        (
            "our cycles",
            lambda r, c: None if r is None else float(r.cycles),
            lambda r, c: r is not None and r.reached,
        ),
        (
            "our time [s]",
            lambda r, c: None if r is None else float(r.time_s),
            lambda r, c: r is not None and r.reached,
        ),
        (
            "paper time [s]",
            lambda r, c: None if c is None or not c.reached else c.time_s,
            lambda r, c: True,
        ),
    )
    for ax, (ylabel, value, reached) in zip(axes, panels, strict=True):
        for i, index in enumerate(grid.indices):
            for j, step in enumerate(grid.steps):
                ns_ok, ys_ok, ns_bad, ys_bad = [], [], [], []
                for n in grid.n_values:
                    r = data.row(method, task, index, step, n)
                    c = data.cell(method, task, index, step, n)
                    y = value(r, c)
                    if y is None or y <= 0:
                        continue
                    (ns_ok if reached(r, c) else ns_bad).append(n)
                    (ys_ok if reached(r, c) else ys_bad).append(y)
                colour = INDEX_COLOURS[i % len(INDEX_COLOURS)]
                ax.plot(
                    ns_ok,
                    ys_ok,
                    STEP_STYLES[j % len(STEP_STYLES)],
                    marker="o",
                    ms=3,
                    color=colour,
                    label=row_label(task, index, step),
                )
                if ns_bad:
                    ax.plot(ns_bad, ys_bad, "x", color=colour, ms=7)
        ax.set_yscale("log")
        ax.set_xlabel("n (links)")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7, ncol=1)
    number = FIGURE_NUMBERS.get((method, task))
    fig.suptitle(
        f"Fig. {number}: {method_label(method)}, {task}s (x = not reached, at the cap; the "
        "paper's not-reached cells are left out)"
    )
    fig.savefig(path, dpi=90)


def _comparator_figure(data: ReportData, path: Path) -> None:
    grid = data.grid
    methods = (*grid.methods, *grid.comparators)
    fig = _new_figure(4.2 * len(grid.steps), 3.4 * len(grid.indices))
    axes = np.atleast_2d(fig.subplots(len(grid.indices), len(grid.steps), squeeze=False))
    for a, index in enumerate(grid.indices):
        for b, step in enumerate(grid.steps):
            ax = axes[a, b]
            for k, method in enumerate(methods):
                rows = [(n, data.row(method, "point", index, step, n)) for n in grid.n_values]
                ok = [
                    (n, r.cycles) for n, r in rows if r is not None and r.reached and r.cycles > 0
                ]
                bad = [
                    (n, r.cycles)
                    for n, r in rows
                    if r is not None and not r.reached and r.cycles > 0
                ]
                colour = f"C{k % 10}"
                if ok:
                    ax.plot(
                        *zip(*ok, strict=True),
                        "-o",
                        ms=3,
                        color=colour,
                        label=method_label(method),
                    )
                if bad:
                    ax.plot(*zip(*bad, strict=True), "x", ms=7, color=colour)
            ax.set_yscale("log")
            ax.set_title(row_label("point", index, step), fontsize=9)
            ax.set_xlabel("n (links)")
            ax.set_ylabel("cycles")
            ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("Comparators on the points: cycles against n (x = not reached)")
    fig.savefig(path, dpi=90)


def _draw_chain(
    ax: Any, row: ResultRow, label: str, style: str = "-", colour: str | None = None
) -> None:
    points = chain(row)
    ax.plot(points[:, 0], points[:, 1], style, lw=1.0, color=colour, label=label)
    ax.plot(points[-1, 0], points[-1, 1], "o", ms=3, color=colour)


def _shape_figures(data: ReportData, out_dir: Path) -> dict[str, Path]:
    grid = data.grid
    shapes = data.shape_rows()
    if not shapes:
        return {}
    target = paper_point(grid.shape_index, np.ones(grid.shape_n))
    made: dict[str, Path] = {}

    def finish(ax: Any) -> None:
        ax.plot(*target, "k*", ms=10, label="target")
        ax.plot(0, 0, "ks", ms=5)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)

    for number, method in ((6, "ccd"), (7, "iccd")):
        if method not in grid.shape_methods:
            continue
        fig = _new_figure(6.5, 6)
        ax = fig.subplots()
        for j, step in enumerate(grid.shape_steps):
            row = shapes.get((method, float(step)))
            if row is not None and row.q is not None:
                status = "" if row.reached else ", not reached"
                _draw_chain(ax, row, f"{format_step(step)}°{status}", colour=f"C{j}")
        finish(ax)
        title = (
            f"Fig. {number}: {method_label(method)}, n = {grid.shape_n}, point {grid.shape_index}"
        )
        fig.suptitle(title)
        path = out_dir / f"fig{number}_{method}_shapes.png"
        fig.savefig(path, dpi=90)
        made[title] = path

    fig = _new_figure(5.0 * len(grid.shape_steps), 5.2)
    axes = np.atleast_1d(fig.subplots(1, len(grid.shape_steps), squeeze=False)[0])
    for ax, step in zip(axes, grid.shape_steps, strict=True):
        for k, method in enumerate(grid.shape_methods):
            row = shapes.get((method, float(step)))
            if row is not None and row.q is not None:
                _draw_chain(ax, row, method_label(method), colour=f"C{k}")
        ax.set_title(f"max step {format_step(step)}°", fontsize=9)
        finish(ax)
    title = "Fig. 8: CCD against iCCD"
    fig.suptitle(f"{title}, n = {grid.shape_n}, point {grid.shape_index}")
    path = out_dir / "fig8_ccd_vs_iccd.png"
    fig.savefig(path, dpi=90)
    made[title] = path
    return made


def make_figures(
    out_dir: str | Path,
    rows: Iterable[ResultRow],
    grid: Grid,
    paper: Iterable[PaperTime] | None = None,
    distribution: Iterable[DistributionRow] | None = None,
) -> dict[str, Path]:
    """Draw the PNG figures into ``out_dir``.

    The paper's Fig. 2-8, the comparators and, with rows of the distribution study, its figure
    (``distribution.png``: median and IQR band against n, one panel per step; without rows an
    earlier ``distribution.png`` is removed).

    Returns:
        Figure title -> path, in report order.
    """
    paper = list(load_paper_times() if paper is None else paper)
    made = paper_figures(out_dir, rows, grid, paper)
    made.update(study_figure(out_dir, rows, grid, paper, distribution))
    return made


def paper_figures(
    out_dir: str | Path,
    rows: Iterable[ResultRow],
    grid: Grid,
    paper: Iterable[PaperTime] | None = None,
) -> dict[str, Path]:
    """The figures of :func:`make_figures` that need only the solves (all but the study's).

    They can be drawn while the distribution study runs (its compiled batches release the GIL):
    :func:`baselines.evaluation.runner.run_paper` does so.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = ReportData(rows, load_paper_times() if paper is None else paper, grid, ())
    made: dict[str, Path] = {}
    for (method, task), number in FIGURE_NUMBERS.items():
        if method not in grid.methods:
            continue
        path = out / f"fig{number}_{method}_{task}s.png"
        _series_figure(data, method, task, path)
        made[f"Fig. {number}: {method_label(method)}, {task}s"] = path
    if grid.comparators:
        path = out / "comparators_points.png"
        _comparator_figure(data, path)
        made["Comparators on the points"] = path
    made.update(_shape_figures(data, out))
    return made


def study_figure(
    out_dir: str | Path,
    rows: Iterable[ResultRow],
    grid: Grid,
    paper: Iterable[PaperTime] | None = None,
    distribution: Iterable[DistributionRow] | None = None,
) -> dict[str, Path]:
    """The distribution study's figure of :func:`make_figures` (none without its rows)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = ReportData(
        rows, load_paper_times() if paper is None else paper, grid, distribution or ()
    )
    path = out / "distribution.png"
    if distribution_figure(data, path):
        return {DISTRIBUTION_FIGURE: path}
    path.unlink(missing_ok=True)  # an earlier run's figure would be left unlinked, out of date
    return {}
