"""The benchmark's fixed numbers, each defined here once (``docs/semantics.md``).

Every module that needs one imports it from here: the environments, the solvers, the
evaluation and its report, and the trainer.
"""

from __future__ import annotations

__all__ = [
    "DEFAULT_ERROR_LIMIT",
    "DEFAULT_MAX_STEP_DEG",
    "DEFAULT_PATH_SPACING",
    "MAX_CYCLES_PER_LINK",
]

DEFAULT_ERROR_LIMIT = 0.01
"""The paper's error limit: reached means ``|p_n - t| < 0.01`` (in link lengths)."""

MAX_CYCLES_PER_LINK = 10_000
"""The paper's cycle cap per solve (per waypoint on a path) is ``10000 n``."""

DEFAULT_PATH_SPACING = 0.5
"""Waypoint spacing of the paper's paths [link lengths]; the paper does not give one (ours)."""

DEFAULT_MAX_STEP_DEG = 10.0
"""Default largest joint change per cycle [deg] (the middle of the paper's 1, 10, 100)."""
