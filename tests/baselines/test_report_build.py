"""``report.md`` as a whole: the header's facts, the sections in order, the written files."""

from __future__ import annotations

from baselines.grid import Grid
from baselines.report import build_report, write_report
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
