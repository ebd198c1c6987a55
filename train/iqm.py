"""rliable's interquartile mean with its stratified-bootstrap confidence interval, seeded.

:func:`iqm_interval` is the one estimate behind every "IQM [95 % CI]" of ``nlink-train``: the
sweep's leaderboard (:mod:`train.leaderboard`), its learning curves (:mod:`train.curves`) and
the learned table over seeds (:mod:`train.learned_table`). The IQM is the 25 % trimmed mean of
``rliable.metrics.aggregate_iqm``; the interval is ``rliable.library.get_interval_estimates``'
percentile interval over :data:`BOOTSTRAP_REPS` resamples, runs resampled within each task.

rliable (and its ``arch`` bootstrap) is the optional ``stats`` extra:
``pip install "nlink-chain[stats]"``. Its stratified bootstrap draws from numpy's global RNG;
each estimate seeds it with :data:`BOOTSTRAP_SEED` and puts the caller's state back.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

import numpy as np

__all__ = [
    "BOOTSTRAP_REPS",
    "BOOTSTRAP_SEED",
    "CONFIDENCE",
    "STATS_INSTALL",
    "global_rng",
    "iqm_interval",
    "require_rliable",
]

BOOTSTRAP_REPS = 2000
"""Bootstrap resamples of every interval (rliable's own default for profiles)."""
BOOTSTRAP_SEED = 0
"""Seed of numpy's global RNG for each bootstrap: the intervals are reproducible."""
CONFIDENCE = 0.95
"""Coverage of the intervals."""
STATS_INSTALL = 'pip install "nlink-chain[stats]"'
"""How to install rliable (in a checkout: ``pip install -e ".[stats]"``)."""


def require_rliable() -> None:
    """Check that rliable imports.

    Raises:
        ImportError: Naming the install command, if it does not.
    """
    try:
        import rliable.library
        import rliable.metrics  # noqa: F401
    except ImportError as exc:
        raise ImportError(
            f"the leaderboard needs rliable, which is not installed ({exc}): {STATS_INSTALL} "
            '(in a checkout: pip install -e ".[stats]")'
        ) from exc


@contextlib.contextmanager
def global_rng(seed: int) -> Iterator[None]:
    """Seed numpy's global RNG (rliable's bootstrap draws from it), then restore it."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def _iqm(scores: np.ndarray) -> np.ndarray:
    from rliable import metrics

    return np.array([metrics.aggregate_iqm(scores)])


def iqm_interval(
    scores: Any,
    *,
    reps: int = BOOTSTRAP_REPS,
    seed: int = BOOTSTRAP_SEED,
    confidence: float = CONFIDENCE,
) -> tuple[float, float, float]:
    """The IQM of ``scores`` and its stratified-bootstrap confidence interval (rliable).

    Args:
        scores: A ``(runs, tasks)`` array (a 1-D array is one task); runs are resampled within
            each task.
        reps: Bootstrap resamples, >= 1.
        seed: Seed of numpy's global RNG for the bootstrap (restored afterwards).
        confidence: Coverage of the interval, in (0, 1).

    Returns:
        ``(iqm, low, high)``.

    Raises:
        ValueError: On an empty or non-finite ``scores``, or bad ``reps`` / ``confidence``.
    """
    from rliable import library

    matrix = np.asarray(scores, dtype=float)
    if matrix.ndim == 1:
        matrix = matrix[:, None]
    if matrix.ndim != 2 or matrix.size == 0 or not np.all(np.isfinite(matrix)):
        raise ValueError(f"scores must be a non-empty finite (runs, tasks) array, got {matrix!r}")
    if isinstance(reps, bool) or not isinstance(reps, int) or reps < 1:
        raise ValueError(f"reps must be an integer >= 1, got {reps!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    with global_rng(seed):
        point, interval = library.get_interval_estimates(
            {"scores": matrix}, _iqm, reps=reps, confidence_interval_size=confidence
        )
    return (
        float(point["scores"][0]),
        float(interval["scores"][0, 0]),
        float(interval["scores"][1, 0]),
    )
