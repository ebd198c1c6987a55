"""``report.md`` as a whole: the header's facts, the sections in order, the written files."""

from __future__ import annotations

from dataclasses import replace

from baselines.evaluation.grid import Grid
from baselines.evaluation.report import build_report, write_report
from baselines.evaluation.results_csv import ResultRow
from chain_env.constants import DEFAULT_ERROR_LIMIT, DEFAULT_PATH_SPACING, MAX_CYCLES_PER_LINK

GRID = Grid(n_values=(10,), steps=(100.0,), indices=(3,), comparators=(), shape_steps=())


def test_the_header_states_the_benchmarks_constants_and_the_run():
    text = build_report([], GRID, run_info={"machine": "a test"})
    assert f"error limit {DEFAULT_ERROR_LIMIT:g}," in text
    assert f"a cap of {MAX_CYCLES_PER_LINK} n cycles per solve" in text
    assert f"path waypoints every {DEFAULT_PATH_SPACING:g} link lengths" in text
    assert "`docs/semantics.md`" in text and "shared/" not in text
    assert "- solves in the grid: 4, with results: 0\n- machine: a test\n" in text
    headings = [line for line in text.splitlines() if line.startswith("## ")]
    assert headings == [
        "## Tables 1-4 (the paper's layout)",
        "## Agreement with the paper on reached / not reached",
        "## Shape study (paper section 4)",
        "## Distribution over random targets",
        "## The paper's claims against our numbers",
        "## Comparators",
    ]


def test_write_report_writes_the_report_and_links_the_figures(tmp_path, tiny_grid, tiny_rows):
    report, figures = write_report(tmp_path, tiny_rows, tiny_grid, {"run": "test"})
    text = report.read_text(encoding="utf-8")
    assert report == tmp_path / "report.md" and text.endswith("\n")
    assert text == build_report(
        tiny_rows, tiny_grid, None,
        {t: p.relative_to(tmp_path).as_posix() for t, p in figures.items()}, {"run": "test"},
    )  # fmt: skip
    for title, path in figures.items():
        assert path.parent == tmp_path / "figures"
        assert f"### {title}\n\n![{title}](figures/{path.name})" in text


def _row(method, task, n, *, error_limit=DEFAULT_ERROR_LIMIT, per_link=MAX_CYCLES_PER_LINK):
    return ResultRow(
        method=method, task=task, index=3, max_step_deg=100.0, n_links=n, reached=True,
        cycles=50, final_error=error_limit / 2, time_s=1e-5, joint_updates=50,
        position_updates=200, total_bend=1.0, max_bend=0.5, crossings=0, waypoints=1,
        waypoints_reached=1, error_limit=error_limit, max_cycles=per_link * n,
    )  # fmt: skip


def test_the_header_states_the_settings_of_the_rows_and_the_grid():
    grid = replace(GRID, path_spacing=0.25, error_limit=0.02, cycles_per_link=300)
    # No rows: the grid's settings.
    text = build_report([], grid)
    assert "error limit 0.02, a cap of 300 n cycles per solve (per waypoint on a path), " \
           "path waypoints every 0.25 link lengths." in text  # fmt: skip
    # Rows: theirs (the spacing is not in the rows: the grid's).
    rows = [_row(m, t, 10, error_limit=0.05, per_link=500) for m in ("ccd", "iccd")
            for t in ("point", "path")]  # fmt: skip
    text = build_report(rows, grid)
    assert "error limit 0.05, a cap of 500 n cycles per solve" in text
    assert "every 0.25 link lengths" in text and "0.01" not in text.split("\n\n")[1]
    # Rows that disagree are stated as they are.
    mixed = [*rows[:2], _row("iccd", "point", 10), _row("iccd", "path", 10, per_link=7)]
    text = build_report(mixed, grid)
    assert "error limits 0.01, 0.05 (the rows differ)" in text
    assert "caps of 70, 5000, 100000 cycles per solve (per waypoint on a path; the rows " \
           "differ)" in text  # fmt: skip
