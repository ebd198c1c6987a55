"""Baseline solvers for NLinkChain: CCD and iCCD (compiled), and comparators.

See :func:`baselines.solve.solve` and :func:`baselines.solve.solve_path`.
"""

from __future__ import annotations

from baselines.policies import CCDPolicy, DLSPolicy, ICCDPolicy, JacobianTransposePolicy
from baselines.result import SolveResult
from baselines.solve import METHODS, solve, solve_path

__all__ = [
    "METHODS",
    "CCDPolicy",
    "DLSPolicy",
    "ICCDPolicy",
    "JacobianTransposePolicy",
    "SolveResult",
    "solve",
    "solve_path",
]
