"""Baseline solvers for NLinkChain: CCD and iCCD (compiled), and comparators.

See :func:`baselines.solve.solve`, :func:`baselines.solve.solve_path` and
:func:`baselines.batch.solve_batch` (many targets in one compiled call).
"""

from __future__ import annotations

from baselines.batch import BatchResult, solve_batch
from baselines.policies import CCDPolicy, DLSPolicy, ICCDPolicy, JacobianTransposePolicy
from baselines.result import SolveResult
from baselines.solve import METHODS, solve, solve_path

__all__ = [
    "METHODS",
    "BatchResult",
    "CCDPolicy",
    "DLSPolicy",
    "ICCDPolicy",
    "JacobianTransposePolicy",
    "SolveResult",
    "solve",
    "solve_batch",
    "solve_path",
]
