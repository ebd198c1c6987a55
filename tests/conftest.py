"""Shared test configuration: a derandomised hypothesis profile, a headless matplotlib, and the
markers of the expensive tests.

The markers (registered in ``pyproject.toml``; ``make test-fast`` deselects them all):
``subprocess`` (starts Python processes), ``training`` (SB3 learns), ``ray`` (a Ray instance),
``pool`` (process pools), ``slow`` (long solves, long rollouts, first compiles). A test is
marked where it is written (``pytestmark`` or a decorator), or here through the expensive
fixture it uses (:data:`FIXTURE_MARKS`), so that a new test of a fixture is marked without a
line of its own.

``make test`` runs the suite in two pytest-xdist workers; in a worker, numba's cache files are
written and read under a file lock (:func:`lock_numba_cache`). The env's kernels compile in
the foreground (``NLINKCHAIN_COMPILE``, :mod:`chain_env._switch`).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

# Before anything imports matplotlib: render_mode="human" must not need a display in CI.
os.environ.setdefault("MPLBACKEND", "Agg")
# The env's kernels compile in the test process, as numba does on its own, instead of running
# interpreted while a background compiler fills the cache (chain_env._switch): a source edit
# leaves the cache's marker stale, and every worker would then step 60-300x slower. The tests of
# the switch set the mode they test themselves.
os.environ.setdefault("NLINKCHAIN_COMPILE", "foreground")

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


def lock_numba_cache() -> None:
    """Read and write each numba cache index (and its data files) under a file lock.

    numba saves a new signature of a function by reading the function's index, choosing the
    first free data-file number, writing the index, then the data; two processes that save two
    signatures of one function at the same moment can both choose the same number, and the
    index then names the other signature's machine code. The xdist workers share the
    project's cache (the one ``make install`` fills) and, on a fresh clone, compile the same
    kernels at about the same time; the lock (``filelock``, a dependency of the package) makes
    each save and load of one function's cache whole.
    """
    from filelock import FileLock
    from numba.core import caching

    files = caching.IndexDataCacheFile
    if getattr(files, "_locked_by_tests", False):
        return

    def locked(method: Callable[..., Any]) -> Callable[..., Any]:
        def run(self: Any, *args: Any) -> Any:
            with FileLock(self._index_path + ".lock"):
                return method(self, *args)

        return run

    files.save = locked(files.save)
    files.load = locked(files.load)
    files._locked_by_tests = True


if os.environ.get("PYTEST_XDIST_WORKER"):
    lock_numba_cache()


SHARED_FIXTURES = ("quick_run", "learned_run", "local_sweep", "ppo_runs")
"""The expensive fixtures of session or module scope: their tests run in one xdist worker
(``--dist loadgroup``), so that each is built once, not once per worker."""


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark each test with the markers of the expensive fixtures it uses, and group the tests
    of each shared fixture for xdist."""
    xdist = config.pluginmanager.hasplugin("xdist")
    for item in items:
        names = getattr(item, "fixturenames", ())
        for name in names:
            for marker in FIXTURE_MARKS.get(name, ()):
                item.add_marker(marker)
        shared = [name for name in SHARED_FIXTURES if name in names]
        if xdist and shared:
            item.add_marker(pytest.mark.xdist_group(shared[0]))
