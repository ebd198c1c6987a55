"""The joint schedules: which joint the ``k``-th cycle of a solve updates.

``docs/semantics.md``, "Joint schedules":

* **CCD** visits joints ``n-1, n-2, ..., 0`` and then starts again from ``n-1``.
* **iCCD** runs passes over a growing window of the last joints: pass 1 visits ``n-1``, pass 2
  visits ``n-1, n-2``, pass ``p`` visits ``n-1`` down to ``n-p``; after pass ``n`` (all joints)
  it starts again at pass 1. One round of ``n`` passes is ``n (n + 1) / 2`` cycles.
* Every solve (every waypoint of a path) starts afresh at cycle 0: joint ``n-1``, pass 1.

This module is the single definition of both orders. The compiled kernels in ``baselines``
inline them for speed and a test ties them to :func:`joint_sequence`.

All functions take the 0-based cycle index ``cycle`` within the solve, as a Python int or an
integer array of any shape (the vector environment uses the latter).
"""

from __future__ import annotations

import math
from typing import Literal, overload

import numpy as np
import numpy.typing as npt

Schedule = Literal["ccd", "iccd"]
SCHEDULES: tuple[Schedule, ...] = ("ccd", "iccd")

IntArray = npt.NDArray[np.int64]

__all__ = [
    "SCHEDULES",
    "Schedule",
    "ccd_joint",
    "iccd_joint",
    "iccd_pass",
    "joint_at",
    "joint_sequence",
    "validate_schedule",
]


def validate_schedule(schedule: object) -> Schedule:
    """Return ``schedule`` if it names a known schedule.

    Raises:
        ValueError: If it is not one of :data:`SCHEDULES`.
    """
    if schedule not in SCHEDULES:
        raise ValueError(f"schedule must be one of {SCHEDULES}, got {schedule!r}")
    return schedule  # type: ignore[return-value]


@overload
def ccd_joint(cycle: int, n_links: int) -> int: ...
@overload
def ccd_joint(cycle: npt.NDArray[np.integer], n_links: int) -> IntArray: ...
def ccd_joint(cycle: int | npt.NDArray[np.integer], n_links: int) -> int | IntArray:
    """Joint updated by CCD at 0-based ``cycle``: ``n - 1 - (cycle mod n)``."""
    return n_links - 1 - cycle % n_links


@overload
def iccd_pass(cycle: int, n_links: int) -> tuple[int, int]: ...
@overload
def iccd_pass(cycle: npt.NDArray[np.integer], n_links: int) -> tuple[IntArray, IntArray]: ...
def iccd_pass(
    cycle: int | npt.NDArray[np.integer], n_links: int
) -> tuple[int, int] | tuple[IntArray, IntArray]:
    """0-based iCCD pass index ``p`` and position ``j`` in it (pass ``p`` has ``p + 1`` joints).

    Within a round, ``r = cycle mod n (n + 1) / 2`` and ``p`` is the largest integer with
    ``p (p + 1) / 2 <= r``; then ``j = r - p (p + 1) / 2``.
    """
    round_length = n_links * (n_links + 1) // 2
    if isinstance(cycle, (int, np.integer)):
        r = int(cycle) % round_length
        p = (math.isqrt(8 * r + 1) - 1) // 2
        return p, r - p * (p + 1) // 2
    r_arr = np.asarray(cycle, dtype=np.int64) % round_length
    p_arr = ((np.sqrt(8.0 * r_arr + 1.0) - 1.0) // 2.0).astype(np.int64)
    # Float square roots can land one off near perfect squares; step to the exact integer.
    p_arr -= p_arr * (p_arr + 1) // 2 > r_arr
    p_arr += (p_arr + 1) * (p_arr + 2) // 2 <= r_arr
    return p_arr, r_arr - p_arr * (p_arr + 1) // 2


@overload
def iccd_joint(cycle: int, n_links: int) -> int: ...
@overload
def iccd_joint(cycle: npt.NDArray[np.integer], n_links: int) -> IntArray: ...
def iccd_joint(cycle: int | npt.NDArray[np.integer], n_links: int) -> int | IntArray:
    """Joint updated by iCCD at 0-based ``cycle``: ``n - 1 - j`` (see :func:`iccd_pass`)."""
    _, position = iccd_pass(cycle, n_links)
    return n_links - 1 - position


def joint_at(schedule: Schedule, cycle: int, n_links: int) -> int:
    """Joint that ``schedule`` updates at 0-based ``cycle`` of a solve with ``n_links`` joints."""
    if schedule == "ccd":
        return ccd_joint(cycle, n_links)
    if schedule == "iccd":
        return iccd_joint(cycle, n_links)
    raise ValueError(f"schedule must be one of {SCHEDULES}, got {schedule!r}")


def joint_sequence(schedule: Schedule, n_links: int, n_cycles: int) -> IntArray:
    """The first ``n_cycles`` joints of ``schedule``, shape ``(n_cycles,)``.

    >>> joint_sequence("ccd", 3, 7).tolist()
    [2, 1, 0, 2, 1, 0, 2]
    >>> joint_sequence("iccd", 3, 8).tolist()
    [2, 2, 1, 2, 1, 0, 2, 2]
    """
    validate_schedule(schedule)
    cycles = np.arange(n_cycles, dtype=np.int64)
    if schedule == "ccd":
        return ccd_joint(cycles, n_links)
    return iccd_joint(cycles, n_links)
