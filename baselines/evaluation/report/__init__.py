"""The report of ``nlink-eval paper``: ``report.md`` and the figures from ``results.csv``.

It knows nothing of how the rows were computed (that is :mod:`baselines.evaluation.runner`). Its
modules:

* :mod:`~baselines.evaluation.report.markdown`: number formats, labels and Markdown tables;
* :mod:`~baselines.evaluation.report.paper_data`: the paper's Tables 1-4
  (``baselines/data/paper_times.csv``; time 0 there means "not reached") and its section-4
  counts;
* :mod:`~baselines.evaluation.report.data`: the rows and the paper's cells by key, and costs;
* :mod:`~baselines.evaluation.report.tables`: Tables 1-4 with our numbers, the agreement, the
comparators;
* :mod:`~baselines.evaluation.report.claims`: the shape study and the paper's claims with our
verdicts;
* :mod:`~baselines.evaluation.report.distribution`: the distribution study over random targets
  (tables, figure, and its word on each claim);
* :mod:`~baselines.evaluation.report.learned`: the learned policy on the points, paths and random
  targets (``--learned``), and its rows in Tables 1-4;
* :mod:`~baselines.evaluation.report.learned_claims`: where it stands against CCD and iCCD;
* :mod:`~baselines.evaluation.report.figures`: the paper's Fig. 2-8 and a comparator figure;
* :mod:`~baselines.evaluation.report.build`: :func:`build_report` (the Markdown text) and
  :func:`write_report` (``report.md`` and the figures).
"""

from __future__ import annotations

from baselines.evaluation.report.build import build_report, write_report
from baselines.evaluation.report.figures import make_figures
from baselines.evaluation.report.markdown import format_count, format_sig, markdown_table
from baselines.evaluation.report.paper_data import PAPER_SECTION4, PaperTime, load_paper_times

__all__ = [
    "PAPER_SECTION4",
    "PaperTime",
    "build_report",
    "format_count",
    "format_sig",
    "load_paper_times",
    "make_figures",
    "markdown_table",
    "write_report",
]
