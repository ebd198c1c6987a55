"""``results.csv``: one solve of the grid per row, its schema, and reading and writing it.

The schema is :class:`ResultRow`: its fields, in order, are the columns (:data:`CSV_COLUMNS`),
and each field's type picks how its value is written and parsed:

* ``str``, ``int``: as Python prints and parses them; ``bool``: ``True`` / ``False``;
* ``float``: ``repr``, which round-trips exactly (a resumed run reads back what it wrote);
* the max step (``Annotated`` with :data:`STEP`): ``:g`` (``1``, ``10``, ``100``);
* the task (``Annotated`` with a :class:`Choice`): one of :data:`TASKS`;
* ``Mapping`` (``extra``): a JSON object with sorted keys;
* ``tuple[float, ...] | None`` (``q``): space-separated ``repr`` floats, empty for ``None``.

Shape-study rows (task ``"shape"``) keep their final joint angles in ``q``; other rows leave it
empty, so the figures of the final chains need nothing but ``results.csv``. The two free-form
columns come last, so that the fixed columns stay aligned for a reader that splits on commas.

The schema also says which values are possible, each rule declared once: every float (and
every angle of ``q``) is finite and every integer fits int64 (the type's rules, in its
:class:`Codec`), a field's range is an
``Annotated`` :class:`Bounds`, and the rules that tie fields together are :data:`ROW_RULES`.
:meth:`ResultRow.from_csv` applies them all (:meth:`ResultRow.violations`).

The file's operations are those of its :class:`baselines.evaluation.table.Table`,
:data:`RESULTS`: rows are written whole and flushed one by one (``RESULTS.appender(path)``);
:func:`scan_results` reads the file line by line: a last line cut short by an interrupted
run, a line that does not parse and a row that breaks a rule are dropped one by one, each
with its reason, and every other row is kept; ``--resume`` then recomputes the solves that
were dropped.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from baselines.evaluation.csv_fields import (
    NON_NEGATIVE,
    POSITIVE,
    STEP,
    WRAPPED_ANGLE,
    Bounds,
    Choice,
    Codec,
)
from baselines.evaluation.table import DroppedLine, Table
from chain_env.constants import DEFAULT_ERROR_LIMIT

__all__ = [
    "CSV_COLUMNS",
    "KEY_COLUMNS",
    "RESULTS",
    "ROW_RULES",
    "STEP",
    "TASKS",
    "Bounds",
    "Choice",
    "Codec",
    "DroppedLine",
    "Key",
    "ResultRow",
    "make_key",
    "read_results",
    "scan_results",
    "write_results",
]

Key = tuple[str, str, int, float, int]
"""``(method, task, index, max_step_deg, n_links)``: what identifies one solve of the grid."""

KEY_COLUMNS: tuple[str, ...] = ("method", "task", "index", "max_step_deg", "n_links")
TASKS: tuple[str, ...] = ("point", "path", "shape")


def make_key(method: str, task: str, index: int, step: float, n_links: int) -> Key:
    """The :data:`Key` of a solve, with its parts normalised (``int`` index, ``float`` step).

    >>> make_key("ccd", "point", 1, 10, 20)
    ('ccd', 'point', 1, 10.0, 20)
    """
    return (str(method), str(task), int(index), float(step), int(n_links))


# ---------------------------------------------------------------------------------------------
# The schema
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ResultRow:
    """One solve of the grid, as written to and read from ``results.csv``.

    The fields are the columns, in order. The fields named like the attributes of
    :class:`baselines.result.SolveResult` (all but ``task``, ``index`` and ``max_step_deg``)
    are copied from it by :meth:`from_result`.

    Attributes:
        method: Solver name (``"ccd"``, ``"iccd"``, ``"jt"``, ``"dls"``, ``"fabrik"``,
            ``"two_joint"``).
        task: ``"point"``, ``"path"`` or ``"shape"`` (the section-4 shape study, point 2).
        index: Paper point or path number, 1-3.
        max_step_deg: The max step [deg].
        n_links: Number of unit links.
        reached: The solve reached its target (every waypoint of a path).
        cycles: Cycles (steps for JT and DLS), summed over waypoints.
        final_error: ``|p_n - t|`` at the end.
        time_s: Wall time of the solve [s].
        joint_updates: Joints moved.
        position_updates: The paper's cost model, ``sum (n - i)`` over updated joints ``i``.
        total_bend: ``sum |q_i|``, ``i >= 1`` [rad].
        max_bend: ``max |q_i|``, ``i >= 1`` [rad].
        crossings: Crossing pairs of non-adjacent links.
        waypoints: Targets solved in sequence (1 for a point).
        waypoints_reached: How many of them were reached.
        error_limit: The error limit of the solve.
        max_cycles: The cycle cap per solve (per waypoint).
        extra: Method-specific counters (JSON object).
        q: Final joint angles [rad] (shape rows), else ``None``.

    Which values are possible is declared once: each type's rule in its :class:`Codec`
    (floats are finite, integers fit int64), each field's range as an ``Annotated``
    :class:`Bounds`, and the rules between fields in :data:`ROW_RULES`. :meth:`from_csv`
    applies them; a row built in code is not checked until :meth:`violations` is asked.
    """

    method: str
    task: Annotated[str, Choice(TASKS)]
    index: Annotated[int, Bounds(1, 3)]
    max_step_deg: Annotated[float, STEP, POSITIVE]
    n_links: Annotated[int, Bounds(1)]
    reached: bool
    cycles: Annotated[int, NON_NEGATIVE]
    final_error: Annotated[float, NON_NEGATIVE]
    time_s: Annotated[float, NON_NEGATIVE]
    joint_updates: Annotated[int, NON_NEGATIVE]
    position_updates: Annotated[int, NON_NEGATIVE]
    total_bend: Annotated[float, NON_NEGATIVE]
    max_bend: Annotated[float, Bounds(0.0, math.pi)]
    crossings: Annotated[int, NON_NEGATIVE]
    waypoints: Annotated[int, Bounds(1)] = 1
    waypoints_reached: Annotated[int, NON_NEGATIVE] = 0
    error_limit: Annotated[float, POSITIVE] = DEFAULT_ERROR_LIMIT
    max_cycles: Annotated[int, NON_NEGATIVE] = 0
    extra: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    q: Annotated[tuple[float, ...] | None, WRAPPED_ANGLE] = None

    @property
    def key(self) -> Key:
        """``(method, task, index, max_step_deg, n_links)``."""
        return make_key(self.method, self.task, self.index, self.max_step_deg, self.n_links)

    @classmethod
    def from_result(
        cls, task: str, index: int, max_step_deg: float, result: Any, keep_q: bool = False
    ) -> ResultRow:
        """Row of a :class:`baselines.result.SolveResult`: its attributes of the same names.

        Args:
            task: ``"point"``, ``"path"`` or ``"shape"``.
            index: Paper point or path number.
            max_step_deg: The max step of the solve [deg].
            result: The ``SolveResult``.
            keep_q: Store the final joint angles (done for shape rows).
        """
        values = {
            name: RESULTS.coerce(name, getattr(result, name))
            for name in CSV_COLUMNS
            if name not in _SOLVE_ARGUMENTS
        }
        if not keep_q:
            values["q"] = None
        return cls(task=task, index=int(index), max_step_deg=float(max_step_deg), **values)

    def to_csv(self) -> dict[str, str]:
        """The row as CSV strings keyed by :data:`CSV_COLUMNS`."""
        return RESULTS.to_csv(self)

    def violations(self) -> list[str]:
        """The schema's rules this row breaks (none for a row a solve gave).

        The rule of each field's type and its :class:`Bounds` first (one message per field),
        then every rule of :data:`ROW_RULES` that fails, by its description.
        """
        return RESULTS.violations(self)

    @classmethod
    def from_csv(cls, record: Mapping[str, str | None], *, validate: bool = True) -> ResultRow:
        """Parse one CSV record (as :class:`csv.DictReader` gives it).

        Args:
            record: Column -> text.
            validate: Also require the values to be possible (:meth:`violations`); without
                it only the parse is checked.

        Raises:
            ValueError: On a missing column or a value that does not parse, naming it, or a
                value the schema rules out, naming the rule.
        """
        return RESULTS.from_csv(record, validate)  # type: ignore[arg-type]


_SOLVE_ARGUMENTS = frozenset(("task", "index", "max_step_deg"))
"""The columns that name the grid cell rather than come from the solve's result."""

_CYCLIC = ("ccd", "iccd")


def _solved_waypoints(row: ResultRow) -> int:
    # A path stops at its first waypoint not reached: that one was solved too.
    return row.waypoints if row.reached else min(row.waypoints, row.waypoints_reached + 1)


def _q_fits(row: ResultRow) -> bool:
    if row.task == "shape":
        return row.q is not None and len(row.q) == row.n_links
    return row.q is None


ROW_RULES: tuple[tuple[str, Callable[[ResultRow], bool]], ...] = (
    (
        "reached must be final_error < error_limit",
        lambda r: r.reached == (r.final_error < r.error_limit),
    ),
    ("waypoints_reached must be <= waypoints", lambda r: r.waypoints_reached <= r.waypoints),
    (
        "reached must be waypoints_reached == waypoints",
        lambda r: r.reached == (r.waypoints_reached == r.waypoints),
    ),
    ("a point or shape row must have 1 waypoint", lambda r: r.task == "path" or r.waypoints == 1),
    ("q must hold n_links angles on a shape row and be empty on the others", _q_fits),
    (
        "max_bend must be <= total_bend <= (n_links - 1) pi",
        lambda r: r.max_bend <= r.total_bend <= (r.n_links - 1) * math.pi,
    ),
    (
        "crossings must be <= (n_links - 1) (n_links - 2) / 2",
        lambda r: r.crossings <= (r.n_links - 1) * (r.n_links - 2) // 2,
    ),
    (
        "CCD / iCCD: joint_updates must equal cycles",
        lambda r: r.method not in _CYCLIC or r.joint_updates == r.cycles,
    ),
    (
        "CCD / iCCD: position_updates must lie in [cycles, n_links cycles]",
        lambda r: r.method not in _CYCLIC or r.cycles <= r.position_updates <= r.n_links * r.cycles,
    ),
    (
        "cycles must be <= max_cycles per waypoint solved",
        lambda r: r.cycles <= r.max_cycles * _solved_waypoints(r),
    ),
    (
        "CCD / iCCD: a row not reached must have run its cap",
        lambda r: r.method not in _CYCLIC or r.reached or r.cycles >= r.max_cycles,
    ),
)
"""The rules between fields: ``(description, holds(row))``, from ``docs/semantics.md`` sections
5 and 7.

Every method stops at its cap (section 5); only CCD and iCCD move one joint per cycle and run
to the cap when they do not reach (section 7).
"""


def _q_length(values: dict[str, Any]) -> None:
    q, n_links = values["q"], values["n_links"]
    if q is not None and len(q) != n_links:
        raise ValueError(f"column 'q' has {len(q)} angles for n_links={n_links}")


RESULTS: Table[ResultRow] = Table(
    ResultRow, kind="results file", rules=ROW_RULES, prepare=_q_length
)
"""The table of ``results.csv`` (:class:`baselines.evaluation.table.Table`)."""

CSV_COLUMNS: tuple[str, ...] = RESULTS.columns
"""The columns of ``results.csv``: the fields of :class:`ResultRow`, in order."""


# ---------------------------------------------------------------------------------------------
# Reading and writing
# ---------------------------------------------------------------------------------------------


def write_results(path: str | Path, rows: Iterable[ResultRow] = ()) -> None:
    """Write ``results.csv``: the header and ``rows``, replacing the file as a whole, atomically."""
    RESULTS.write(path, rows)


def scan_results(path: str | Path) -> tuple[list[tuple[int, ResultRow]], list[DroppedLine]]:
    """Read ``results.csv`` line by line, keeping every row that parses and is possible.

    A row is one physical line (no value of any column holds a line break). A last line
    without its line terminator (an interrupted run, cut short mid-write, even if what is left
    of it would parse), a line that is not UTF-8 or not one CSV record of the header's columns
    (any length: the field size limit is raised to the longest line while reading), a value
    that does not parse and a row that breaks a rule of the schema (:meth:`ResultRow.violations`)
    are each dropped and reported; the rows after them are kept. Blank lines are skipped.

    Returns:
        ``(line number, row)`` of the rows kept, in file order, and the lines dropped.

    Raises:
        ValueError: If the header is not the one :data:`CSV_COLUMNS` describes (not a file
            written by ``nlink-eval``).
    """
    return RESULTS.scan(path)


def read_results(path: str | Path) -> tuple[list[ResultRow], int]:
    """Read ``results.csv``, keeping every complete, possible row (:func:`scan_results`).

    Returns:
        The rows in file order and the number of lines dropped.

    Raises:
        ValueError: If the header is not the one :data:`CSV_COLUMNS` describes (not a file
            written by ``nlink-eval``).
    """
    return RESULTS.read(path)
