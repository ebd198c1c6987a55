"""The benchmark's fixed numbers, each defined here once (``docs/semantics.md``).

Every module that needs one imports it from here: the environments, the solvers, the
evaluation and its report, and the trainer.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

__all__ = [
    "DEFAULT_ERROR_LIMIT",
    "DEFAULT_MAX_STEP_DEG",
    "DEFAULT_PATH_SPACING",
    "GOAL_EPISODE_STEPS",
    "LINK_LENGTH_RANGE",
    "MAX_ARRAY_BYTES",
    "MAX_CYCLES_PER_LINK",
    "MAX_CYCLE_CAP",
    "MAX_LINKS",
    "MAX_NUM_ENVS",
    "MAX_STEP_DEG_LIMIT",
    "MAX_WAYPOINTS",
    "MIN_RELATIVE_ERROR_LIMIT",
    "MIN_STEP_DEG",
    "TRAINING_CYCLES_PER_LINK",
]

DEFAULT_ERROR_LIMIT = 0.01
"""The paper's error limit: reached means ``|p_n - t| < 0.01`` (in link lengths)."""

MAX_CYCLES_PER_LINK = 10_000
"""The paper's cycle cap per solve (per waypoint on a path) is ``10000 n``."""

DEFAULT_PATH_SPACING = 0.5
"""Waypoint spacing of the paper's paths [link lengths]; the paper does not give one (ours)."""

DEFAULT_MAX_STEP_DEG = 10.0
"""Default largest joint change per cycle [deg] (the middle of the paper's 1, 10, 100)."""

# --- What the float64 / int64 arithmetic carries (docs/decisions.md, "Numeric bounds") -------
MAX_LINKS = 100_000
"""Largest ``n_links`` (the state is ``O(n)`` per chain; the paper's largest is 100)."""

LINK_LENGTH_RANGE = (1e-9, 1e9)
"""Allowed link lengths: squares and sums of positions stay far from float64's limits."""

MIN_RELATIVE_ERROR_LIMIT = 1e-12
"""``error_limit >= 1e-12 L``: the reward's ``2 L / eps`` and the fine offset stay finite."""

MAX_STEP_DEG_LIMIT = 360.0
"""Largest ``max_step_deg``: a full turn (above 180 it is legal but warns)."""

MIN_STEP_DEG = 1e-9
"""Smallest ``max_step_deg``: a half turn is then 1.8e11 moves, countable in int64."""

MAX_CYCLE_CAP = 10**12
"""Largest ``max_cycles`` (hours of compiled cycles): counts and ``n`` times them fit int64."""

MAX_WAYPOINTS = 1_000_000
"""Most waypoints a path may have (``ceil(length / spacing)``)."""

MAX_NUM_ENVS = 2**24
"""Most sub-envs of one vector env."""

MAX_ARRAY_BYTES = 8 * 2**30
"""Most memory (8 GiB) that one ``solve_batch`` call or one vector env may ask for.

Estimated from the sizes before anything is allocated (``N`` and ``n_links`` of a batch,
``num_envs`` and ``n_links`` of a vector env); above it the call is refused with a
``ValueError`` naming the sizes and the estimate, instead of a ``MemoryError`` (or the
swapping) midway. A fixed bound, the same on every machine: split a larger batch, or use
fewer sub-envs.
"""

GOAL_EPISODE_STEPS = 50
"""Default episode of the goal env for HER (Gymnasium-Robotics' reach tasks use 50 steps)."""

TRAINING_CYCLES_PER_LINK: Mapping[str, int] = MappingProxyType({"joints": 50, "cyclic": 100})
"""Training horizon per link by action mode: the suite's ``max_episode_steps / n`` and
``nlink-train ppo``'s default (docs/ppo.md: 20 n left too little time for the final approach).
"""
