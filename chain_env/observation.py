"""The observation's layout: where each quantity of an ``n``-joint chain's observation lies.

The one definition of the observation vector's rows that the single, the vector and the goal
env, the compiled writer (:mod:`chain_env._observe`), the policies and their features read.
The values are :func:`chain_env.task.build_observation`'s; the table of the class docstring of
:class:`chain_env.envs.nlink_chain.NLinkChainEnv` gives each row's meaning and bounds (a test
ties it to this module). In order, as :class:`ObservationLayout` names them: ``cos`` and
``sin`` (``cos q_i``, ``sin q_i``, ``n`` rows each), ``end`` (``p_n / L``), ``target``
(``t / L``), ``offset`` (``(t - p_n) / L``), ``fine`` (``tanh((t - p_n) / (10 eps))``), 2 rows
each, and, in cyclic mode only, ``next_joint`` (the one-hot of the joint moved next, ``n``
rows) and ``ccd_angle`` (``cos, sin`` of CCD's angle at that joint, 2 rows).

Compiled kernels cannot call Python and take ``n`` from their arrays, so the fixed parts are
also module constants: ``cos q_i`` at row ``COS_BLOCK * n + i``, ``sin q_i`` at
``SIN_BLOCK * n + i``, the task rows from ``TASK_BLOCK * n`` (the end point at offset
:data:`END`, then :data:`TARGET`, :data:`OFFSET`, :data:`FINE`, :data:`TASK_ROWS` in all), then,
in cyclic mode, ``n`` one-hot rows and :data:`CCD_ROWS` rows of the CCD angle.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from chain_env.kinematics import validate_count

__all__ = [
    "CCD_ROWS",
    "COS_BLOCK",
    "END",
    "FINE",
    "OFFSET",
    "SIN_BLOCK",
    "TARGET",
    "TASK_BLOCK",
    "TASK_ROWS",
    "ObservationLayout",
]

COS_BLOCK = 0
"""``cos q_i`` lies at row ``COS_BLOCK * n + i``."""
SIN_BLOCK = 1
"""``sin q_i`` lies at row ``SIN_BLOCK * n + i``."""
TASK_BLOCK = 2
"""The task rows (end point, target, offset, fine offset) start at row ``TASK_BLOCK * n``."""
END = 0
"""The end point ``p_n / L`` (x, y), from the first task row."""
TARGET = 2
"""The target ``t / L`` (x, y), from the first task row."""
OFFSET = 4
"""The offset ``(t - p_n) / L`` (x, y), from the first task row."""
FINE = 6
"""The fine offset ``tanh((t - p_n) / (10 eps))`` (x, y), from the first task row."""
TASK_ROWS = 8
"""Number of task rows; the cyclic one-hot rows follow them."""
CCD_ROWS = 2
"""Cyclic mode: ``cos, sin`` of CCD's angle, after the ``n`` one-hot rows (the last rows)."""


@dataclass(frozen=True)
class ObservationLayout:
    """The rows of the observation of ``n_links`` joints, as ``slice``s (module docstring).

    Slicing the last axis of an observation (or a batch of them, numpy or torch) with an
    attribute gives that quantity: ``obs[..., layout.target]`` is ``t / L``. In joints mode
    ``next_joint`` and ``ccd_angle`` are empty slices at the end of the vector.

    Example:
        >>> layout = ObservationLayout(3, cyclic=True)
        >>> layout.target, layout.next_joint, layout.size
        (slice(8, 10, None), slice(14, 17, None), 19)

    Args:
        n_links: Number of joints ``n``, >= 1.
        cyclic: Whether the observation is the cyclic mode's (with the last ``n + 2`` rows).

    Raises:
        ValueError: If ``n_links`` is not an integer >= 1 or ``cyclic`` not a bool.
    """

    n_links: int
    cyclic: bool

    def __post_init__(self) -> None:
        object.__setattr__(self, "n_links", validate_count("n_links", self.n_links))
        if not isinstance(self.cyclic, (bool, np.bool_)):
            raise ValueError(f"cyclic must be a bool, got {self.cyclic!r}")
        object.__setattr__(self, "cyclic", bool(self.cyclic))

    @classmethod
    def from_size(cls, size: Any, cyclic: bool) -> ObservationLayout:
        """The layout whose observations have ``size`` entries (``n`` from the size).

        Raises:
            ValueError: If no ``n >= 1`` gives ``size`` entries in that mode.
        """
        per_joint = TASK_BLOCK + (1 if cyclic else 0)
        fixed = TASK_ROWS + (CCD_ROWS if cyclic else 0)
        n, rest = divmod(int(size) - fixed, per_joint)
        if rest or n < 1:
            if cyclic:
                raise ValueError(
                    f"a cyclic observation has 3 n + 10 entries (n >= 1), got {size}: "
                    "is this a joints-mode observation?"
                )
            raise ValueError(f"a joints-mode observation has 2 n + 8 entries (n >= 1), got {size}")
        return cls(n, cyclic)

    @property
    def task_start(self) -> int:
        """The first task row (the end point's x): ``TASK_BLOCK * n``."""
        return TASK_BLOCK * self.n_links

    @property
    def cos(self) -> slice:
        """``cos q_i``, ``n`` rows."""
        return self._rows(COS_BLOCK * self.n_links, self.n_links)

    @property
    def sin(self) -> slice:
        """``sin q_i``, ``n`` rows."""
        return self._rows(SIN_BLOCK * self.n_links, self.n_links)

    @property
    def end(self) -> slice:
        """End point ``p_n / L``, 2 rows."""
        return self._rows(self.task_start + END, 2)

    @property
    def target(self) -> slice:
        """Target ``t / L``, 2 rows."""
        return self._rows(self.task_start + TARGET, 2)

    @property
    def offset(self) -> slice:
        """Offset ``(t - p_n) / L``, 2 rows."""
        return self._rows(self.task_start + OFFSET, 2)

    @property
    def fine(self) -> slice:
        """Fine offset ``tanh((t - p_n) / (10 eps))``, 2 rows."""
        return self._rows(self.task_start + FINE, 2)

    @property
    def next_joint(self) -> slice:
        """One-hot of the joint the next step moves, ``n`` rows (cyclic; else empty)."""
        return self._rows(self.task_start + TASK_ROWS, self.n_links if self.cyclic else 0)

    @property
    def ccd_angle(self) -> slice:
        """``cos, sin`` of the angle ``p_n - p_j -> t - p_j``, 2 rows (cyclic; else empty)."""
        return self._rows(self.next_joint.stop, CCD_ROWS if self.cyclic else 0)

    @property
    def size(self) -> int:
        """Length of the observation vector: ``2n + 8``, ``3n + 10`` in cyclic mode."""
        return self.ccd_angle.stop

    def bounds(self) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
        """``(low, high)``, float32 arrays of :attr:`size` (the table's min and max)."""
        high = np.ones(self.size, dtype=np.float32)
        high[self.offset] = 2.0
        low = -high
        low[self.next_joint] = 0.0
        return low, high

    @staticmethod
    def _rows(start: int, count: int) -> slice:
        return slice(start, start + count)
