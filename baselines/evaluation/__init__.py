"""The evaluation harness behind ``nlink-eval``: the paper's grid, its tables and report.

Everything here runs the solvers and policies of :mod:`baselines` and writes what they did:
the paper grid and its runner (``results.csv``), the distribution study (``distribution.csv``),
the learned policy's rows (``learned.csv``), the report (``report.md`` and the figures), the
one episode loop and the policy evaluation of ``nlink-eval policies``, and the plumbing they
share. The solvers know nothing of this package (``chain_env`` <- ``baselines`` <-
``baselines.evaluation`` <- ``train``).
"""
