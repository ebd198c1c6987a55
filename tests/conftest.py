"""Shared test configuration: a derandomised hypothesis profile, a headless matplotlib, and the
markers of the expensive tests.

The markers (registered in ``pyproject.toml``; ``make test-fast`` deselects them all):
``subprocess`` (starts Python processes), ``training`` (SB3 learns), ``ray`` (a Ray instance),
``pool`` (process pools), ``slow`` (long solves, long rollouts, first compiles). A test is
marked where it is written (``pytestmark`` or a decorator), or here through the expensive
fixture it uses (:data:`FIXTURE_MARKS`), so that a new test of a fixture is marked without a
line of its own.
"""

from __future__ import annotations

import os

# Before anything imports matplotlib: render_mode="human" must not need a display in CI.
os.environ.setdefault("MPLBACKEND", "Agg")

import pytest
from hypothesis import settings

# Derandomised so that a failure reproduces on every machine (numpy's own CI profile).
settings.register_profile("ci", derandomize=True, deadline=None, database=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

FIXTURE_MARKS: dict[str, tuple[str, ...]] = {
    # nlink-eval paper --quick for real: 150 solves and the distribution study.
    "quick_run": ("slow",),
    # nlink-eval paper --quick --learned (tests/evaluation/test_learned_paper.py).
    "learned_run": ("slow",),
    # A two-trial sweep over two worker processes, each trial a PPO training.
    "local_sweep": ("training", "pool"),
    # Two tiny PPO trainings (tests/evaluation/test_policy_eval.py).
    "ppo_runs": ("training",),
    # The tiny PPO budget of tests/train (a test that asks for it trains).
    "tiny_args": ("training",),
    "tiny_argv": ("training",),
}
"""Fixture name -> the markers of every test that uses it (directly or through a fixture)."""


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark each test with the markers of the expensive fixtures it uses."""
    for item in items:
        for name in getattr(item, "fixturenames", ()):
            for marker in FIXTURE_MARKS.get(name, ()):
                item.add_marker(marker)
