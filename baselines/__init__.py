"""Baseline solvers for NLinkChain: CCD and iCCD (compiled), and comparators.

See :func:`baselines.solve.solve` and :func:`baselines.solve.solve_path`.
"""

from __future__ import annotations

from baselines.result import SolveResult

__all__ = ["SolveResult"]
