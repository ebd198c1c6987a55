"""What an evaluation covers: :class:`Grid`, the paper's grid and a quick one.

The paper's grid (:data:`PAPER_GRID`, ``baselines/data/paper_times.csv``, the paper's Tables
1-4): n = 10, 20, ..., 100; max step 1°, 10°, 100°; CCD and iCCD on points 1-3 and paths 1-3;
the comparators (JT, DLS, FABRIK, two-joint) on the points only; then the paper's section-4
shape study (n = 100, point 2, 1°, 90°, 180°, CCD and iCCD). :data:`QUICK_GRID` is the same at
n = 10, 20 with the shape study at n = 20.

A grid also fixes the distribution study that follows the paper's solves
(:mod:`baselines.evaluation.distribution`): for each of its methods, steps and sizes, ``targets``
seeded random reachable targets (1000 on the paper's grid, 100 on the quick one; 0 skips the study),
and each paper point moved by ``sensitivity_radius`` in ``sensitivity_directions`` seeded
random directions.

A grid also carries the settings every one of its solves runs under (the error limit, the cap
per link and the paths' waypoint spacing, by default the contract's
:mod:`chain_env.constants`), so that the runner, the resume check and the report read them
from one place.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from baselines.evaluation.results_csv import Key, make_key
from chain_env.constants import DEFAULT_ERROR_LIMIT, DEFAULT_PATH_SPACING, MAX_CYCLES_PER_LINK
from chain_env.kinematics import validate_count

__all__ = [
    "DEFAULT_SEED",
    "DEFAULT_SENSITIVITY_DIRECTIONS",
    "DEFAULT_SENSITIVITY_RADIUS",
    "DEFAULT_TARGETS",
    "PAPER_GRID",
    "QUICK_GRID",
    "QUICK_TARGETS",
    "Grid",
]

DEFAULT_TARGETS = 1000
"""Random targets per cell of the distribution study (``nlink-eval paper --targets``)."""
QUICK_TARGETS = 100
"""The same on the quick grid (``--quick``)."""
DEFAULT_SEED = 2011
"""Seed of the distribution study's targets and directions (the paper's year)."""
DEFAULT_SENSITIVITY_DIRECTIONS = 100
"""Random directions each paper point is moved in by the sensitivity study."""
DEFAULT_SENSITIVITY_RADIUS = 1e-9
"""How far the sensitivity study moves each paper point [link lengths]."""


@dataclass(frozen=True)
class Grid:
    """What one evaluation covers (and so what the report's tables lay out).

    >>> grid = Grid(n_values=(10, 20), steps=(1.0, 10.0))
    >>> len(grid.keys())  # 2 methods x 2 tasks x 3 x 2 x 2 + 4 comparators x 3 x 2 x 2 + 2 x 3
    102
    >>> grid.keys()[-1]
    ('iccd', 'shape', 2, 180.0, 100)

    Attributes:
        n_values: Chain sizes, the tables' columns.
        steps: Max steps [deg] of the paper grid.
        indices: Paper points (and paths).
        methods: The paper's methods, on points and paths.
        comparators: Other solvers, on the points only.
        shape_n: Chain size of the shape study.
        shape_index: Paper point of the shape study.
        shape_steps: Max steps [deg] of the shape study.
        shape_methods: Methods of the shape study.
        error_limit: The error limit of every solve.
        cycles_per_link: The cap per solve (per waypoint on a path) is this times ``n``.
        path_spacing: Waypoint spacing of the paths [link lengths].
        targets: Random reachable targets per cell (method, step, n) of the distribution
            study; 0 skips the study.
        seed: Seed of the study's targets (``default_rng([seed, n])``) and directions
            (``default_rng([seed, n, index])``), >= 0.
        sensitivity_directions: Random directions each paper point is moved in, >= 1.
        sensitivity_radius: How far each paper point is moved [link lengths], finite, > 0.

    Raises:
        ValueError: On a study setting out of range, naming it.
    """

    n_values: tuple[int, ...]
    steps: tuple[float, ...]
    indices: tuple[int, ...] = (1, 2, 3)
    methods: tuple[str, ...] = ("ccd", "iccd")
    comparators: tuple[str, ...] = ("jt", "dls", "fabrik", "two_joint")
    shape_n: int = 100
    shape_index: int = 2
    shape_steps: tuple[float, ...] = (1.0, 90.0, 180.0)
    shape_methods: tuple[str, ...] = ("ccd", "iccd")
    error_limit: float = DEFAULT_ERROR_LIMIT
    cycles_per_link: int = MAX_CYCLES_PER_LINK
    path_spacing: float = DEFAULT_PATH_SPACING
    targets: int = DEFAULT_TARGETS
    seed: int = DEFAULT_SEED
    sensitivity_directions: int = DEFAULT_SENSITIVITY_DIRECTIONS
    sensitivity_radius: float = DEFAULT_SENSITIVITY_RADIUS

    def __post_init__(self) -> None:
        object.__setattr__(self, "targets", validate_count("targets", self.targets, 0))
        object.__setattr__(self, "seed", validate_count("seed", self.seed, 0))
        directions = validate_count("sensitivity_directions", self.sensitivity_directions, 1)
        object.__setattr__(self, "sensitivity_directions", directions)
        radius = self.sensitivity_radius
        numeric = isinstance(radius, (int, float)) and not isinstance(radius, bool)
        if not numeric or not math.isfinite(radius) or radius <= 0.0:
            raise ValueError(f"sensitivity_radius must be a finite number > 0, got {radius!r}")
        object.__setattr__(self, "sensitivity_radius", float(radius))

    def cap(self, n_links: int) -> int:
        """The cycle cap of one solve (one waypoint) of ``n_links`` links.

        >>> PAPER_GRID.cap(20)
        200000
        """
        return self.cycles_per_link * int(n_links)

    def keys(self) -> list[Key]:
        """Every solve of the grid, in run order.

        The paper's methods on points then paths, the comparators on the points, then the
        shape study.
        """
        keys = [
            make_key(method, task, index, step, n)
            for method in self.methods
            for task in ("point", "path")
            for index in self.indices
            for step in self.steps
            for n in self.n_values
        ]
        keys += [
            make_key(method, "point", index, step, n)
            for method in self.comparators
            for index in self.indices
            for step in self.steps
            for n in self.n_values
        ]
        keys += [
            make_key(method, "shape", self.shape_index, step, self.shape_n)
            for method in self.shape_methods
            for step in self.shape_steps
        ]
        return keys

    def distribution_cells(self) -> list[tuple[float, int]]:
        """The units of the distribution study, ``(max_step_deg, n_links)``, in run order.

        Each unit solves every one of :attr:`methods` on the same targets (none when
        :attr:`targets` is 0).

        >>> Grid(n_values=(10, 20), steps=(1, 10)).distribution_cells()
        [(1.0, 10), (1.0, 20), (10.0, 10), (10.0, 20)]
        >>> Grid(n_values=(10,), steps=(1,), targets=0).distribution_cells()
        []
        """
        if self.targets == 0 or not self.methods:
            return []
        return [(float(step), int(n)) for step in self.steps for n in self.n_values]


PAPER_GRID = Grid(n_values=tuple(range(10, 101, 10)), steps=(1.0, 10.0, 100.0))
"""The paper's grid (its Tables 1-4) and its shape study (section 4)."""

QUICK_GRID = Grid(n_values=(10, 20), steps=(1.0, 10.0, 100.0), shape_n=20, targets=QUICK_TARGETS)
"""A small grid for smoke tests: the same rows, tables and figures at n = 10 and 20, and the
distribution study with 100 targets per cell."""
