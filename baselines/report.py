"""The report of ``nlink-eval paper``: results schema, paper times, tables, claims, figures.

This module turns the rows of ``results.csv`` into ``report.md`` and the PNG figures. It knows
nothing of how the rows were computed (that is :mod:`baselines.evaluate`); it owns:

* :class:`ResultRow`, one solve as a CSV row (the columns of :data:`CSV_COLUMNS`), and
  :func:`read_results`, which reads them back and drops a truncated last line;
* :func:`load_paper_times`, the paper's Tables 1-4 (``baselines/data/paper_times.csv``, a copy
  of ``shared/paper/paper_times.csv``; time 0 there means "not reached");
* :class:`Grid`, what a report covers (the evaluation defines the paper's and the quick grid);
* :func:`build_report` (the Markdown text) and :func:`make_figures` (matplotlib, Agg canvas,
  no display and no ``pyplot`` state), both called by :func:`write_report`.

Shape-study rows (task ``"shape"``) carry their final joint angles in the ``q`` column (space
separated ``repr`` floats, exact round trip); other rows leave it empty, so the figures of the
final chains need nothing but ``results.csv``.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import statistics
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from chain_env.kinematics import forward_kinematics
from chain_env.task import paper_point

__all__ = [
    "CSV_COLUMNS",
    "KEY_COLUMNS",
    "PAPER_SECTION4",
    "TASKS",
    "Grid",
    "Key",
    "PaperTime",
    "ResultRow",
    "build_report",
    "format_count",
    "format_sig",
    "load_paper_times",
    "make_figures",
    "markdown_table",
    "read_results",
    "write_report",
]

Key = tuple[str, str, int, float, int]
"""``(method, task, index, max_step_deg, n_links)``: what identifies one solve of the grid."""

TASKS: tuple[str, ...] = ("point", "path", "shape")
KEY_COLUMNS: tuple[str, ...] = ("method", "task", "index", "max_step_deg", "n_links")
CSV_COLUMNS: tuple[str, ...] = (
    *KEY_COLUMNS,
    "reached",
    "cycles",
    "final_error",
    "time_s",
    "joint_updates",
    "position_updates",
    "total_bend",
    "max_bend",
    "crossings",
    "waypoints",
    "waypoints_reached",
    "error_limit",
    "max_cycles",
    # The two free-form columns come last, so that the fixed columns stay aligned for a reader
    # that splits on commas; a cut line is recognised by its missing terminator.
    "extra",
    "q",
)
PAPER_COLUMNS: tuple[str, ...] = (*KEY_COLUMNS, "time_s", "reached")
METHOD_LABELS: dict[str, str] = {
    "ccd": "CCD",
    "iccd": "iCCD",
    "jt": "Jacobian transpose",
    "dls": "damped least squares",
    "fabrik": "FABRIK",
    "two_joint": "two-joint plan",
}

# Paper section 4 (n = 100, point 2): CCD reached in 8207 cycles at 1° and not at all at 90°
# and 180°; iCCD reached "for about 32 500 cycles" at all three steps. None = not reached.
PAPER_SECTION4: dict[tuple[str, float], int | None] = {
    ("ccd", 1.0): 8207,
    ("ccd", 90.0): None,
    ("ccd", 180.0): None,
    ("iccd", 1.0): 32500,
    ("iccd", 90.0): 32500,
    ("iccd", 180.0): 32500,
}
NOT_REACHED = "not reached"
MISSING = "–"


def _key(method: str, task: str, index: int, step: float, n_links: int) -> Key:
    return (str(method), str(task), int(index), float(step), int(n_links))


def _fmt_float(x: float) -> str:
    # repr round-trips a float exactly, so a resumed run reads back the numbers it wrote.
    return repr(float(x))


def _fmt_step(step: float) -> str:
    return f"{float(step):g}"


def _parse_bool(text: str, column: str) -> bool:
    if text == "True":
        return True
    if text == "False":
        return False
    raise ValueError(f"column {column!r} must be True or False, got {text!r}")


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"extra value {value!r} is not JSON serialisable")


@dataclass(frozen=True)
class ResultRow:
    """One solve of the grid, as written to and read from ``results.csv``.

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
    """

    method: str
    task: str
    index: int
    max_step_deg: float
    n_links: int
    reached: bool
    cycles: int
    final_error: float
    time_s: float
    joint_updates: int
    position_updates: int
    total_bend: float
    max_bend: float
    crossings: int
    waypoints: int = 1
    waypoints_reached: int = 0
    error_limit: float = 0.01
    max_cycles: int = 0
    extra: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    q: tuple[float, ...] | None = None

    @property
    def key(self) -> Key:
        """``(method, task, index, max_step_deg, n_links)``."""
        return _key(self.method, self.task, self.index, self.max_step_deg, self.n_links)

    @classmethod
    def from_result(
        cls, task: str, index: int, max_step_deg: float, result: Any, keep_q: bool = False
    ) -> ResultRow:
        """Row of a :class:`baselines.result.SolveResult` (through its ``as_row()``).

        Args:
            task: ``"point"``, ``"path"`` or ``"shape"``.
            index: Paper point or path number.
            max_step_deg: The max step of the solve [deg].
            result: The ``SolveResult``.
            keep_q: Store the final joint angles (done for shape rows).
        """
        row = result.as_row()
        return cls(
            method=str(row["method"]),
            task=task,
            index=int(index),
            max_step_deg=float(max_step_deg),
            n_links=int(row["n_links"]),
            reached=bool(row["reached"]),
            cycles=int(row["cycles"]),
            final_error=float(row["final_error"]),
            time_s=float(row["time_s"]),
            joint_updates=int(row["joint_updates"]),
            position_updates=int(row["position_updates"]),
            total_bend=float(row["total_bend"]),
            max_bend=float(row["max_bend"]),
            crossings=int(row["crossings"]),
            waypoints=int(row["waypoints"]),
            waypoints_reached=int(row["waypoints_reached"]),
            error_limit=float(row["error_limit"]),
            max_cycles=int(row["max_cycles"]),
            extra=dict(result.extra),
            q=tuple(float(v) for v in result.q) if keep_q else None,
        )

    def to_csv(self) -> dict[str, str]:
        """The row as CSV strings keyed by :data:`CSV_COLUMNS`."""
        return {
            "method": self.method,
            "task": self.task,
            "index": str(self.index),
            "max_step_deg": _fmt_step(self.max_step_deg),
            "n_links": str(self.n_links),
            "reached": str(bool(self.reached)),
            "cycles": str(self.cycles),
            "final_error": _fmt_float(self.final_error),
            "time_s": _fmt_float(self.time_s),
            "joint_updates": str(self.joint_updates),
            "position_updates": str(self.position_updates),
            "total_bend": _fmt_float(self.total_bend),
            "max_bend": _fmt_float(self.max_bend),
            "crossings": str(self.crossings),
            "waypoints": str(self.waypoints),
            "waypoints_reached": str(self.waypoints_reached),
            "error_limit": _fmt_float(self.error_limit),
            "max_cycles": str(self.max_cycles),
            "extra": json.dumps(dict(self.extra), sort_keys=True, default=_json_default),
            "q": "" if self.q is None else " ".join(_fmt_float(v) for v in self.q),
        }

    @classmethod
    def from_csv(cls, record: Mapping[str, str | None]) -> ResultRow:
        """Parse one CSV record (as :class:`csv.DictReader` gives it).

        Raises:
            ValueError: On a missing column or a value that does not parse, naming it.
        """
        text: dict[str, str] = {}
        for column in CSV_COLUMNS:
            value = record.get(column)
            if value is None:
                raise ValueError(f"column {column!r} is missing")
            text[column] = value
        if None in record:  # DictReader puts surplus fields under the key None
            raise ValueError(f"row has more fields than the header: {record[None]!r}")  # type: ignore[index]
        if text["task"] not in TASKS:
            raise ValueError(f"column 'task' must be one of {TASKS}, got {text['task']!r}")

        def integer(column: str) -> int:
            try:
                return int(text[column])
            except ValueError as exc:
                raise ValueError(f"column {column!r}: {text[column]!r} is not an integer") from exc

        def number(column: str) -> float:
            try:
                return float(text[column])
            except ValueError as exc:
                raise ValueError(f"column {column!r}: {text[column]!r} is not a number") from exc

        try:
            extra = json.loads(text["extra"])
        except json.JSONDecodeError as exc:
            raise ValueError(f"column 'extra': {text['extra']!r} is not JSON") from exc
        if not isinstance(extra, dict):
            raise ValueError(f"column 'extra' must be a JSON object, got {text['extra']!r}")
        n_links = integer("n_links")
        q: tuple[float, ...] | None = None
        if text["q"]:
            try:
                q = tuple(float(v) for v in text["q"].split())
            except ValueError as exc:
                raise ValueError("column 'q' holds a value that is not a number") from exc
            if len(q) != n_links:
                raise ValueError(f"column 'q' has {len(q)} angles for n_links={n_links}")
        return cls(
            method=text["method"],
            task=text["task"],
            index=integer("index"),
            max_step_deg=number("max_step_deg"),
            n_links=n_links,
            reached=_parse_bool(text["reached"], "reached"),
            cycles=integer("cycles"),
            final_error=number("final_error"),
            time_s=number("time_s"),
            joint_updates=integer("joint_updates"),
            position_updates=integer("position_updates"),
            total_bend=number("total_bend"),
            max_bend=number("max_bend"),
            crossings=integer("crossings"),
            waypoints=integer("waypoints"),
            waypoints_reached=integer("waypoints_reached"),
            error_limit=number("error_limit"),
            max_cycles=integer("max_cycles"),
            extra=extra,
            q=q,
        )


def read_results(path: str | Path) -> tuple[list[ResultRow], int]:
    """Read ``results.csv``, keeping every complete row.

    A last line without its line terminator (an interrupted run, cut short mid-write) and a
    line that does not parse are dropped and counted, so that ``--resume`` recomputes them.

    Returns:
        The rows in file order and the number of lines dropped.

    Raises:
        ValueError: If the header is not the one :data:`CSV_COLUMNS` describes (not a file
            written by ``nlink-eval``).
    """
    text = Path(path).read_text(encoding="utf-8")
    dropped = 0
    # Rows are written whole, terminator included, and flushed one by one: a last line without
    # its terminator was cut short, even if what is left of it would parse (a shorter float).
    if text and not text.endswith(("\n", "\r")):
        text = text[: max(text.rfind("\n"), text.rfind("\r")) + 1]
        dropped = 1
    reader = csv.DictReader(io.StringIO(text, newline=""))
    header = tuple(reader.fieldnames or ())
    if header != CSV_COLUMNS:
        raise ValueError(
            f"{path} is not a results file written by nlink-eval: its header is "
            f"{list(header)}, expected {list(CSV_COLUMNS)}"
        )
    rows: list[ResultRow] = []
    while True:
        try:
            record = next(reader)
        except StopIteration:
            break
        except csv.Error:
            dropped += 1
            break
        try:
            rows.append(ResultRow.from_csv(record))
        except ValueError:
            dropped += 1
    return rows, dropped


@dataclass(frozen=True)
class PaperTime:
    """One cell of the paper's Tables 1-4.

    Attributes:
        method: ``"ccd"`` or ``"iccd"``.
        task: ``"point"`` or ``"path"``.
        index: Point or path number, 1-3.
        max_step_deg: 1, 10 or 100.
        n_links: 10, 20, ..., 100.
        time_s: The paper's MATLAB time [s]; 0 where not reached.
        reached: ``time_s > 0``.
    """

    method: str
    task: str
    index: int
    max_step_deg: float
    n_links: int
    time_s: float
    reached: bool

    @property
    def key(self) -> Key:
        """``(method, task, index, max_step_deg, n_links)``."""
        return _key(self.method, self.task, self.index, self.max_step_deg, self.n_links)


def load_paper_times() -> tuple[PaperTime, ...]:
    """The paper's 360 measured times (Tables 1-4), from the package data.

    Raises:
        ValueError: If the data file is malformed (a wrong header, or a ``reached`` flag that
            contradicts its time: the paper writes 0 for "not reached").
    """
    source = resources.files("baselines").joinpath("data", "paper_times.csv")
    reader = csv.DictReader(io.StringIO(source.read_text(encoding="utf-8"), newline=""))
    if tuple(reader.fieldnames or ()) != PAPER_COLUMNS:
        raise ValueError(f"paper_times.csv header {reader.fieldnames} != {list(PAPER_COLUMNS)}")
    cells: list[PaperTime] = []
    for line, record in enumerate(reader, start=2):
        time_s = float(record["time_s"])
        reached = {"yes": True, "no": False}.get(record["reached"])
        if reached is None or reached != (time_s > 0.0):
            raise ValueError(
                f"paper_times.csv line {line}: reached={record['reached']!r} with "
                f"time_s={time_s} (the paper writes 0 for not reached)"
            )
        cells.append(
            PaperTime(
                method=record["method"],
                task=record["task"],
                index=int(record["index"]),
                max_step_deg=float(record["max_step_deg"]),
                n_links=int(record["n_links"]),
                time_s=time_s,
                reached=reached,
            )
        )
    return tuple(cells)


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

    def keys(self) -> list[Key]:
        """Every solve of the grid, in run order.

        The paper's methods on points then paths, the comparators on the points, then the
        shape study.
        """
        keys = [
            _key(method, task, index, step, n)
            for method in self.methods
            for task in ("point", "path")
            for index in self.indices
            for step in self.steps
            for n in self.n_values
        ]
        keys += [
            _key(method, "point", index, step, n)
            for method in self.comparators
            for index in self.indices
            for step in self.steps
            for n in self.n_values
        ]
        keys += [
            _key(method, "shape", self.shape_index, step, self.shape_n)
            for method in self.shape_methods
            for step in self.shape_steps
        ]
        return keys


# ---------------------------------------------------------------------------------------------
# Formatting helpers
# ---------------------------------------------------------------------------------------------


def format_sig(value: float) -> str:
    """Three significant digits without exponents (table cells)."""
    if not math.isfinite(value):
        return MISSING
    magnitude = abs(value)
    if magnitude >= 100:
        return f"{value:.0f}"
    if magnitude >= 10:
        return f"{value:.1f}"
    if magnitude >= 1:
        return f"{value:.2f}"
    return f"{value:.3g}"


def format_count(value: float) -> str:
    """A count or a median of counts: an integer where it is one."""
    if not math.isfinite(value):
        return MISSING
    return str(int(value)) if float(value).is_integer() else f"{value:.1f}"


def _label(task: str, index: int, step: float) -> str:
    return f"{'Path' if task == 'path' else 'Point'} {index} {_fmt_step(step)}°"


def _method_label(method: str) -> str:
    return METHOD_LABELS.get(method, method)


def markdown_table(header: Sequence[str], body: Iterable[Sequence[str]]) -> list[str]:
    """Lines of a Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(cells) + " |" for cells in body]
    return lines


def _cycles_cell(row: ResultRow | None, paper: PaperTime | None = None) -> str:
    if row is None:
        return MISSING
    text = str(row.cycles) if row.reached else f"{NOT_REACHED} ({row.cycles})"
    if paper is not None and paper.reached != row.reached:
        text += " †"
    return text


def _cost(row: ResultRow | None, metric: str) -> float | None:
    """A solve's cost in ``metric``; infinite when not reached, ``None`` when missing."""
    if row is None:
        return None
    return float(getattr(row, metric)) if row.reached else math.inf


def _paper_cost(cell: PaperTime | None) -> float | None:
    if cell is None:
        return None
    return cell.time_s if cell.reached else math.inf


@dataclass
class _Tally:
    first: int = 0
    second: int = 0
    tie: int = 0

    @property
    def total(self) -> int:
        return self.first + self.second + self.tie

    def add(self, a: float | None, b: float | None) -> None:
        if a is None or b is None:
            return
        if a < b:
            self.first += 1
        elif b < a:
            self.second += 1
        else:  # equal costs, or both not reached
            self.tie += 1

    def cell(self) -> str:
        return f"{self.first} / {self.second} / {self.tie}" if self.total else MISSING


def _log_spread(times: Sequence[float], costs: Sequence[float]) -> tuple[float, float]:
    """Pearson r of ``log10`` time against ``log10`` cost, and the spread of their ratio.

    The spread is the standard deviation of ``log10(time / cost)``: 0 when the time is exactly
    proportional to the cost.
    """
    t = np.log10(np.asarray(times, dtype=np.float64))
    c = np.log10(np.asarray(costs, dtype=np.float64))
    if t.size < 3 or np.std(t) == 0.0 or np.std(c) == 0.0:
        return math.nan, math.nan
    return float(np.corrcoef(t, c)[0, 1]), float(np.std(t - c))


# ---------------------------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------------------------


class _Data:
    """Index of the rows and the paper cells by key."""

    def __init__(self, rows: Iterable[ResultRow], paper: Iterable[PaperTime], grid: Grid) -> None:
        self.grid = grid
        self.rows: dict[Key, ResultRow] = {row.key: row for row in rows}
        self.paper: dict[Key, PaperTime] = {cell.key: cell for cell in paper}

    def row(self, method: str, task: str, index: int, step: float, n: int) -> ResultRow | None:
        return self.rows.get(_key(method, task, index, step, n))

    def cell(self, method: str, task: str, index: int, step: float, n: int) -> PaperTime | None:
        return self.paper.get(_key(method, task, index, step, n))

    def grid_cells(self, task: str) -> Iterable[tuple[int, float, int]]:
        for index in self.grid.indices:
            for step in self.grid.steps:
                for n in self.grid.n_values:
                    yield index, step, n


PAPER_TABLES: tuple[tuple[int, str, str, str], ...] = (
    (1, "ccd", "point", "Times for calculation desired point in the method CCD"),
    (2, "ccd", "path", "Times for calculation desired point on the path in the method CCD"),
    (3, "iccd", "point", "Times for calculation desired point with iCCD method"),
    (4, "iccd", "path", "Times for calculation desired point on the path with iCCD method"),
)


def _paper_table(data: _Data, number: int, method: str, task: str, title: str) -> list[str]:
    grid = data.grid
    header = [f"Table {number}", "", *(str(n) for n in grid.n_values)]
    body: list[list[str]] = []
    for index in grid.indices:
        for step in grid.steps:
            rows = [data.row(method, task, index, step, n) for n in grid.n_values]
            cells = [data.cell(method, task, index, step, n) for n in grid.n_values]
            body.append(
                [
                    _label(task, index, step),
                    "cycles",
                    *(_cycles_cell(r, c) for r, c in zip(rows, cells, strict=True)),
                ]
            )
            body.append(
                [
                    "",
                    "position updates",
                    *(MISSING if r is None else str(r.position_updates) for r in rows),
                ]
            )
            body.append(
                [
                    "",
                    "time ours [µs]",
                    *(MISSING if r is None else format_sig(1e6 * r.time_s) for r in rows),
                ]
            )
            body.append(
                [
                    "",
                    "time paper [s]",
                    *(
                        MISSING if c is None else (f"{c.time_s:.3f}" if c.reached else NOT_REACHED)
                        for c in cells
                    ),
                ]
            )
    lines = [f"### Table {number}: {_method_label(method)}, {task}s", "", f'Paper: "{title}."', ""]
    lines += markdown_table(header, body)
    return lines


def _agreement(data: _Data) -> tuple[list[str], dict[str, tuple[int, int]]]:
    lines: list[str] = []
    summary: dict[str, tuple[int, int]] = {}
    disagreements: list[str] = []
    body: list[list[str]] = []
    for number, method, task, _ in PAPER_TABLES:
        agree = total = 0
        both_reached = both_not = 0
        for index, step, n in data.grid_cells(task):
            row = data.row(method, task, index, step, n)
            cell = data.cell(method, task, index, step, n)
            if row is None or cell is None:
                continue
            total += 1
            if row.reached == cell.reached:
                agree += 1
                both_reached += row.reached
                both_not += not row.reached
                continue
            paper_text = f"reached in {cell.time_s:.3f} s" if cell.reached else NOT_REACHED
            ours_text = (
                f"reached in {row.cycles} cycles"
                if row.reached
                else f"not reached after {row.cycles} cycles"
            )
            disagreements.append(
                f"- Table {number}, {_label(task, index, step)}, n = {n}: paper {paper_text}, "
                f"ours {ours_text}."
            )
        summary[f"Table {number}"] = (agree, total)
        body.append(
            [
                f"Table {number} ({_method_label(method)} {task}s)",
                f"{agree} / {total}",
                str(both_reached),
                str(both_not),
                str(total - agree),
            ]
        )
    lines += markdown_table(
        ["table", "agree", "both reached", "both not reached", "disagree (†)"], body
    )
    lines.append("")
    if disagreements:
        lines.append("Cells where reached / not reached differs from the paper:")
        lines.append("")
        lines += disagreements
    else:
        lines.append("Every cell agrees with the paper on reached / not reached.")
    return lines, summary


def _method_versus(
    data: _Data, task: str, first: str, second: str
) -> tuple[list[str], dict[str, _Tally], dict[str, float]]:
    """Cell-by-cell comparison of two methods on ``task`` in every cost measure.

    Returns:
        The table, the tally per measure and the median ``second / first`` cost ratio per
        measure over the cells both reached.
    """
    measures: list[tuple[str, Callable[[str, int, float, int], float | None]]] = [
        ("paper time (MATLAB)", lambda m, i, s, n: _paper_cost(data.cell(m, task, i, s, n))),
        ("our cycles", lambda m, i, s, n: _cost(data.row(m, task, i, s, n), "cycles")),
        (
            "our position updates",
            lambda m, i, s, n: _cost(data.row(m, task, i, s, n), "position_updates"),
        ),
        ("our wall time", lambda m, i, s, n: _cost(data.row(m, task, i, s, n), "time_s")),
    ]
    totals: dict[str, _Tally] = {}
    ratios: dict[str, float] = {}
    body: list[list[str]] = []
    for name, cost in measures:
        per_step = {step: _Tally() for step in data.grid.steps}
        total = _Tally()
        quotients: list[float] = []
        for index, step, n in data.grid_cells(task):
            a, b = cost(first, index, step, n), cost(second, index, step, n)
            per_step[step].add(a, b)
            total.add(a, b)
            if a is not None and b is not None and 0.0 < a < math.inf and b < math.inf:
                quotients.append(b / a)
        totals[name] = total
        ratios[name] = statistics.median(quotients) if quotients else math.nan
        body.append([name, *(per_step[s].cell() for s in data.grid.steps), total.cell()])
    header = [
        f"measure: {_method_label(first)} better / {_method_label(second)} better / tie",
        *(f"{_fmt_step(s)}°" for s in data.grid.steps),
        "all",
    ]
    return markdown_table(header, body), totals, ratios


def _verdict(tally: _Tally, expected_first: bool) -> str:
    if tally.total == 0:
        return "no data"
    if tally.first == tally.second:
        return "undecided"
    return "confirms" if (tally.first > tally.second) == expected_first else "refutes"


def _per_cycle(data: _Data, method: str, task: str) -> float:
    """Mean position updates per cycle of ``method`` on ``task`` (reached and not)."""
    rows = [
        data.row(method, task, i, s, n)
        for i, s, n in data.grid_cells(task)
        if data.row(method, task, i, s, n) is not None
    ]
    cycles = sum(r.cycles for r in rows if r is not None)
    updates = sum(r.position_updates for r in rows if r is not None)
    return updates / cycles if cycles else math.nan


def _time_model(data: _Data) -> list[str]:
    """Which count the paper's times (and ours) follow: cycles or position updates."""
    paper_t: list[float] = []
    ours_t: list[float] = []
    cyc: list[float] = []
    pos: list[float] = []
    for _, method, task, _ in PAPER_TABLES:
        for index, step, n in data.grid_cells(task):
            row = data.row(method, task, index, step, n)
            cell = data.cell(method, task, index, step, n)
            if row is None or cell is None or not (row.reached and cell.reached):
                continue
            if row.cycles <= 0 or row.time_s <= 0.0:
                continue
            paper_t.append(cell.time_s)
            ours_t.append(row.time_s)
            cyc.append(row.cycles)
            pos.append(row.position_updates)
    lines = [
        f"Over the {len(paper_t)} CCD / iCCD cells that both the paper and we reached, how well "
        "each count predicts each time (log-log Pearson r; the spread is the standard deviation "
        "of log10(time / count): 0 means the time is exactly proportional to the count, 0.3 a "
        "factor of two either way):",
        "",
    ]
    body = []
    for name, times in (("paper time (MATLAB)", paper_t), ("our wall time", ours_t)):
        r_c, s_c = _log_spread(times, cyc)
        r_p, s_p = _log_spread(times, pos)
        body.append([name, f"{r_c:.3f}", f"{s_c:.3f}", f"{r_p:.3f}", f"{s_p:.3f}"])
    lines += markdown_table(
        [
            "time",
            "r vs cycles",
            "spread vs cycles",
            "r vs position updates",
            "spread vs position updates",
        ],
        body,
    )
    lines.append("")
    _, s_c = _log_spread(paper_t, cyc)
    _, s_p = _log_spread(paper_t, pos)
    _, o_c = _log_spread(ours_t, cyc)
    _, o_p = _log_spread(ours_t, pos)
    if all(math.isfinite(v) for v in (s_c, s_p, o_c, o_p)):
        better = "position updates" if s_p < s_c else "cycles"
        ours = "cycles" if o_c < o_p else "position updates"
        lines.append(
            f"The paper's times follow our **{better}** more closely (spread {min(s_c, s_p):.3f} "
            f"against {max(s_c, s_p):.3f}), though neither count predicts them to better than "
            f"a factor of {10 ** min(s_c, s_p):.1f} either way (MATLAB overheads, its own "
            "counter). The position updates are the paper's cost model (it recomputes joints "
            "i+1..n after updating joint i). Our wall times follow our **"
            f"{ours}** (spread {min(o_c, o_p):.3f} against {max(o_c, o_p):.3f}): they come from "
            "the compiled kernel with an amortised O(1) update per cycle (positions rebuilt "
            "once per pass), where a cycle costs the same whatever joint it moves."
        )
    else:
        lines.append("Too few cells to fit a time model.")
    return lines


def _shape_rows(data: _Data) -> dict[tuple[str, float], ResultRow]:
    grid = data.grid
    found: dict[tuple[str, float], ResultRow] = {}
    for method in grid.shape_methods:
        for step in grid.shape_steps:
            row = data.row(method, "shape", grid.shape_index, step, grid.shape_n)
            if row is not None:
                found[(method, float(step))] = row
    return found


def _chain(row: ResultRow) -> np.ndarray:
    if row.q is None:
        raise ValueError(f"row {row.key} has no joint angles (only shape rows store q)")
    return forward_kinematics(np.asarray(row.q, dtype=np.float64))


def _shape_spread(rows: Sequence[ResultRow]) -> float:
    """Largest mean distance between corresponding joints of two final chains, over ``L``."""
    chains = [_chain(r) for r in rows if r.q is not None]
    worst = 0.0
    for a in range(len(chains)):
        for b in range(a + 1, len(chains)):
            distance = np.hypot(*(chains[a] - chains[b]).T).mean()
            worst = max(worst, float(distance))
    total = rows[0].n_links if rows else 1
    return worst / total


def _shape_section(data: _Data) -> tuple[list[str], dict[str, Any]]:
    grid = data.grid
    shapes = _shape_rows(data)
    facts: dict[str, Any] = {"shapes": shapes}
    lines = [
        f"n = {grid.shape_n}, point {grid.shape_index}, max steps "
        f"{', '.join(_fmt_step(s) + '°' for s in grid.shape_steps)} (rows with task `shape` in "
        "`results.csv`; their final q is in its `q` column).",
        "",
    ]
    body = []
    for method in grid.shape_methods:
        for step in grid.shape_steps:
            row = shapes.get((method, float(step)))
            paper = PAPER_SECTION4.get((method, float(step)))
            paper_text = MISSING
            if (method, float(step)) in PAPER_SECTION4:
                paper_text = (
                    NOT_REACHED
                    if paper is None
                    else f"about {paper}"
                    if method == "iccd"
                    else str(paper)
                )
            if row is None:
                body.append(
                    [_method_label(method), f"{_fmt_step(step)}°", paper_text, *[MISSING] * 7]
                )
                continue
            body.append(
                [
                    _method_label(method),
                    f"{_fmt_step(step)}°",
                    paper_text,
                    _cycles_cell(row),
                    str(row.position_updates),
                    format_sig(1e6 * row.time_s),
                    f"{math.degrees(row.total_bend):.0f}",
                    f"{math.degrees(row.max_bend):.1f}",
                    str(row.crossings),
                    f"{row.final_error:.4f}",
                ]
            )
    lines += markdown_table(
        [
            "method",
            "max step",
            "paper cycles",
            "our cycles",
            "position updates",
            "time [µs]",
            "total bend [°]",
            "max bend [°]",
            "crossings",
            "final error",
        ],
        body,
    )
    for method in grid.shape_methods:
        rows = [
            shapes[(method, float(s))] for s in grid.shape_steps if (method, float(s)) in shapes
        ]
        facts[f"spread_{method}"] = _shape_spread(rows) if len(rows) >= 2 else math.nan
    return lines, facts


def _claims(data: _Data, shape_facts: Mapping[str, Any]) -> list[str]:
    grid = data.grid
    lines: list[str] = []
    has_pair = {"ccd", "iccd"} <= set(grid.methods)

    # Claims 1 and 2: CCD for single points, iCCD for paths.
    if has_pair:
        for number, task, expected_first, statement in (
            (1, "point", True, "CCD is the better method for reaching a single point."),
            (2, "path", False, "iCCD is the better method for moving the end point along a path."),
        ):
            table, totals, ratios = _method_versus(data, task, "ccd", "iccd")
            lines += [f"### Claim {number}: {statement}", ""]
            lines += table
            lines.append("")
            verdicts = [
                f"{name}: **{_verdict(tally, expected_first)}** ({tally.first} CCD, "
                f"{tally.second} iCCD, {tally.tie} ties of {tally.total} cells; median iCCD / "
                f"CCD {format_sig(ratios[name])})"
                for name, tally in totals.items()
            ]
            lines.append(
                "Verdict by measure (a cell goes to the method that reached at the lower cost; "
                "a not-reached solve costs infinity; the median ratio is over cells both "
                "reached): " + "; ".join(verdicts) + "."
            )
            lines.append("")
            ccd_pc = format_sig(_per_cycle(data, "ccd", task))
            iccd_pc = format_sig(_per_cycle(data, "iccd", task))
            lines.append(
                f"Reason: the measures price a cycle differently. On {task}s a CCD cycle costs "
                f"{ccd_pc} position updates on average and an iCCD cycle {iccd_pc}: "
                "iCCD's passes visit mostly the end joints (pass k visits only the last k), so "
                "the paper's cost model, which recomputes joints i+1..n after updating joint i, "
                "discounts iCCD's cycles by that factor. Our kernel's update costs the same "
                "whatever joint it moves (amortised O(1)), so our wall time ranks the methods as "
                "the cycles do. Where the paper's times and our counts disagree, the median "
                "ratios above show by how much."
            )
            lines.append("")

    # Claim 3: iCCD shapes independent of the step; claim 4: CCD twists at large steps.
    shapes: Mapping[tuple[str, float], ResultRow] = shape_facts.get("shapes", {})
    spread_ccd = shape_facts.get("spread_ccd", math.nan)
    spread_iccd = shape_facts.get("spread_iccd", math.nan)
    lines += ["### Claim 3: iCCD gives about the same final shape whatever the max step.", ""]
    if math.isfinite(spread_ccd) and math.isfinite(spread_iccd):
        iccd_rows = [shapes[key] for key in shapes if key[0] == "iccd"]
        all_reached = all(row.reached for row in iccd_rows)
        closer = spread_iccd < spread_ccd
        lines.append(
            "Largest mean distance between corresponding joints of two final chains of the "
            f"shape study, over L: iCCD {spread_iccd:.4f}, CCD {spread_ccd:.4f}. Our data "
            f"**{'confirms' if closer else 'refutes'}** the claim: iCCD's final shapes differ "
            f"{'less' if closer else 'no less'} from step to step than CCD's (Fig. 7 against "
            f"Fig. 6); iCCD reached at every step: {'yes' if all_reached else 'no'}."
        )
        lines.append("")
        lines.append(
            "Why: iCCD's first passes move only the last links, so the tip turns toward the "
            "target before the base joints move, and each joint's update is mostly far below "
            "the step limit, which then rarely binds; CCD's first sweep turns every joint by up "
            "to a full step, so at 90° or 180° the chain folds at once."
        )
    else:
        lines.append("No data: the shape study is incomplete.")
    lines.append("")

    lines += ["### Claim 4: CCD twists the chain at large max steps.", ""]
    ccd_shapes = [shapes.get(("ccd", float(s))) for s in grid.shape_steps]
    present = [row for row in ccd_shapes if row is not None]
    if len(present) == len(ccd_shapes) >= 2:
        small, large = present[0], present[1:]
        parts = [
            f"{_fmt_step(step)}°: total bend {math.degrees(row.total_bend):.0f}°, largest bend "
            f"{math.degrees(row.max_bend):.0f}°, {row.crossings} crossings"
            for step, row in zip(grid.shape_steps, present, strict=True)
        ]
        twisted = all(
            row.total_bend > small.total_bend or row.crossings > small.crossings for row in large
        )
        lines.append(
            f"Shape study, CCD: {'; '.join(parts)}. Our data "
            f"**{'confirms' if twisted else 'refutes'}** the claim (more bend or more crossings "
            "at each large step than at the smallest; Fig. 6)."
        )
    else:
        lines.append("No data for the CCD shape study.")
    grid_ratio = _bend_ratio(data, "ccd")
    iccd_ratio = _bend_ratio(data, "iccd")
    if math.isfinite(grid_ratio):
        lines.append("")
        lines.append(
            f"Over the paper grid's points (cells reached at both steps), the median ratio of "
            f"total bend at {_fmt_step(max(grid.steps))}° to {_fmt_step(min(grid.steps))}° is "
            f"{grid_ratio:.2f} for CCD and {iccd_ratio:.2f} for iCCD."
        )
    lines.append("")

    # Claim 5: the counts of section 4.
    lines += [
        "### Claim 5: the counts of section 4 (n = 100, point 2).",
        "",
        "The paper: CCD reached in 8207 cycles at 1° and did not reach at 90° and 180°; iCCD "
        "reached at all three steps in about 32 500 cycles.",
        "",
    ]
    body = []
    for (method, step), paper in PAPER_SECTION4.items():
        row = shapes.get((method, step))
        if row is None:
            continue
        if paper is None:
            verdict = "agrees (not reached)" if not row.reached else "disagrees: we reached"
            ratio = MISSING
        elif row.reached:
            verdict = "agrees (reached)"
            ratio = f"{row.cycles / paper:.2f}"
        else:
            verdict = "disagrees: we did not reach"
            ratio = MISSING
        body.append(
            [
                _method_label(method),
                f"{_fmt_step(step)}°",
                NOT_REACHED if paper is None else str(paper),
                _cycles_cell(row),
                ratio,
                str(row.position_updates),
                format_sig(1e6 * row.time_s),
                verdict,
            ]
        )
    if body:
        lines += markdown_table(
            [
                "method",
                "max step",
                "paper cycles",
                "our cycles",
                "ours / paper",
                "position updates",
                "our time [µs]",
                "reached vs paper",
            ],
            body,
        )
        lines.append("")
        paper_ccd = data.cell("ccd", "point", 2, 1.0, 100)
        paper_iccd = data.cell("iccd", "point", 2, 1.0, 100)
        if paper_ccd is not None and paper_iccd is not None:
            lines.append(
                f"The paper's Tables 1 and 3 give {paper_ccd.time_s:.3f} s (CCD) and "
                f"{paper_iccd.time_s:.3f} s (iCCD) for this solve at 1°: "
                f"{1e6 * paper_ccd.time_s / 8207:.0f} µs and "
                f"{1e6 * paper_iccd.time_s / 32500:.0f} µs per cycle of section 4."
            )
            ccd_row, iccd_row = shapes.get(("ccd", 1.0)), shapes.get(("iccd", 1.0))
            if ccd_row is not None and iccd_row is not None and ccd_row.cycles and iccd_row.cycles:
                ccd_pc = ccd_row.position_updates / ccd_row.cycles
                iccd_pc = iccd_row.position_updates / iccd_row.cycles
                paper_ratio = (paper_iccd.time_s / 32500) / (paper_ccd.time_s / 8207)
                lines.append(
                    f"Ours: {ccd_pc:.1f} (CCD) and {iccd_pc:.1f} (iCCD) position updates per "
                    f"cycle, and {1e9 * ccd_row.time_s / ccd_row.cycles:.0f} ns and "
                    f"{1e9 * iccd_row.time_s / iccd_row.cycles:.0f} ns of wall time per cycle. "
                    f"The paper's time per cycle of iCCD is {paper_ratio:.1f} times CCD's, where "
                    f"the position-update model predicts {iccd_pc / ccd_pc:.2f}: "
                    + (
                        "the section-4 counts do not fit the paper's own table times under that "
                        "model."
                        if (paper_ratio > 1.0) != (iccd_pc / ccd_pc > 1.0)
                        else "the section-4 counts fit the model's direction."
                    )
                )
        lines.append("")
    else:
        lines.append("No data: the shape study is incomplete.")
        lines.append("")
    lines += ["### Where the times come from", ""]
    lines += _time_model(data)
    lines.append("")
    return lines


def _bend_ratio(data: _Data, method: str) -> float:
    grid = data.grid
    if len(grid.steps) < 2 or method not in grid.methods:
        return math.nan
    lo, hi = min(grid.steps), max(grid.steps)
    ratios = []
    for index in grid.indices:
        for n in grid.n_values:
            a = data.row(method, "point", index, lo, n)
            b = data.row(method, "point", index, hi, n)
            if a is None or b is None or not (a.reached and b.reached) or a.total_bend <= 0:
                continue
            ratios.append(b.total_bend / a.total_bend)
    return statistics.median(ratios) if ratios else math.nan


def _comparators(data: _Data) -> list[str]:
    grid = data.grid
    lines: list[str] = []
    if not grid.comparators:
        return ["No comparators in this grid.", ""]
    lines += [
        "Summary over the points (cycles are single-joint updates for CCD / iCCD / FABRIK / "
        "two-joint, steps moving every joint for JT / DLS; medians over reached cells):",
        "",
    ]
    body = []
    for method in (*grid.methods, *grid.comparators):
        for step in grid.steps:
            cells = [(i, n) for i in grid.indices for n in grid.n_values]
            present = [r for i, n in cells if (r := data.row(method, "point", i, step, n))]
            reached = [r for r in present if r.reached]
            fewer = _Tally()
            for i, n in cells:
                if method != "ccd":
                    # Joint updates, not cycles: a JT / DLS step moves every joint.
                    fewer.add(
                        _cost(data.row(method, "point", i, step, n), "joint_updates"),
                        _cost(data.row("ccd", "point", i, step, n), "joint_updates"),
                    )
            body.append(
                [
                    _method_label(method),
                    f"{_fmt_step(step)}°",
                    f"{len(reached)} / {len(present)}",
                    format_count(statistics.median(r.cycles for r in reached))
                    if reached
                    else MISSING,
                    format_count(statistics.median(r.joint_updates for r in reached))
                    if reached
                    else MISSING,
                    format_sig(1e6 * statistics.median(r.time_s for r in reached))
                    if reached
                    else MISSING,
                    fewer.cell() if method != "ccd" else MISSING,
                ]
            )
    lines += markdown_table(
        [
            "method",
            "max step",
            "reached",
            "median cycles",
            "median joint updates",
            "median time [µs]",
            "joint updates vs CCD: fewer / more / tie",
        ],
        body,
    )
    lines.append("")
    for method in grid.comparators:
        lines += [f"### {_method_label(method)} (`{method}`), points", ""]
        header = ["row", "", *(str(n) for n in grid.n_values)]
        rows_out = []
        for index in grid.indices:
            for step in grid.steps:
                rows = [data.row(method, "point", index, step, n) for n in grid.n_values]
                rows_out.append(
                    [_label("point", index, step), "cycles", *(_cycles_cell(r) for r in rows)]
                )
                rows_out.append(
                    [
                        "",
                        "time [µs]",
                        *(MISSING if r is None else format_sig(1e6 * r.time_s) for r in rows),
                    ]
                )
        lines += markdown_table(header, rows_out)
        lines.append("")
    return lines


def build_report(
    rows: Iterable[ResultRow],
    grid: Grid,
    paper: Iterable[PaperTime] | None = None,
    figures: Mapping[str, str] | None = None,
    run_info: Mapping[str, Any] | None = None,
) -> str:
    """The Markdown text of ``report.md``.

    Args:
        rows: The solves (rows outside ``grid`` are ignored).
        grid: What the report lays out.
        paper: The paper's times (default :func:`load_paper_times`).
        figures: Figure title -> path relative to the report, listed in the figures section.
        run_info: ``name -> value`` facts about the run, listed at the top.

    Returns:
        The report.
    """
    data = _Data(rows, load_paper_times() if paper is None else paper, grid)
    lines = [
        "# NLinkChain: the paper's evaluation",
        "",
        'Trebuna and Bobovsky (2011), "Cyclic Calculation of Inverse Kinematics for n-link '
        'Serial Mechanism", reproduced under `shared/SPEC.md`: unit links, start straight '
        "along +x, error limit 0.01, a cap of 10000 n cycles per solve (per waypoint on a "
        "path), path waypoints every 0.5 link lengths.",
        "",
        f"Grid: n = {', '.join(str(n) for n in grid.n_values)}; max step "
        f"{', '.join(_fmt_step(s) + '°' for s in grid.steps)}; methods "
        f"{', '.join(_method_label(m) for m in grid.methods)} on points and paths 1-3; "
        f"comparators {', '.join(_method_label(m) for m in grid.comparators) or 'none'} on "
        f"the points; shape study n = {grid.shape_n}, point {grid.shape_index}, "
        f"{', '.join(_fmt_step(s) + '°' for s in grid.shape_steps)}.",
        "",
    ]
    expected = grid.keys()
    present = sum(key in data.rows for key in expected)
    lines.append(f"- solves in the grid: {len(expected)}, with results: {present}")
    for name, value in (run_info or {}).items():
        lines.append(f"- {name}: {value}")
    lines += [
        "",
        'Legend: "not reached (N)" = the solve hit the cap after N cycles; † = reached / not '
        "reached differs from the paper; – = no data. Our times are wall times of one solve on "
        "this machine (compiled kernel); the paper's are MATLAB times on its computer. Position "
        "updates are the paper's cost model, the sum of (n - i) over updated joints i.",
        "",
        "## Tables 1-4 (the paper's layout)",
        "",
    ]
    for number, method, task, title in PAPER_TABLES:
        if method in grid.methods:
            lines += _paper_table(data, number, method, task, title)
            lines.append("")
    lines += ["## Agreement with the paper on reached / not reached", ""]
    agreement, _ = _agreement(data)
    lines += agreement
    lines.append("")
    lines += ["## Shape study (paper section 4)", ""]
    shape_lines, shape_facts = _shape_section(data)
    lines += shape_lines
    lines.append("")
    lines += ["## The paper's claims against our numbers", ""]
    lines += _claims(data, shape_facts)
    lines += ["## Comparators", ""]
    lines += _comparators(data)
    if figures:
        lines += ["## Figures", ""]
        for title, path in figures.items():
            lines += [f"### {title}", "", f"![{title}]({path})", ""]
    return "\n".join(lines).rstrip() + "\n"


# ---------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------

STEP_STYLES = ("-", "--", ":", "-.")
INDEX_COLOURS = ("C0", "C1", "C2", "C3")
FIGURE_NUMBERS: dict[tuple[str, str], int] = {
    ("ccd", "point"): 2,
    ("ccd", "path"): 3,
    ("iccd", "point"): 4,
    ("iccd", "path"): 5,
}


def _new_figure(width: float, height: float) -> Any:
    # A bare Figure draws on the Agg canvas: no pyplot, no display, no global backend switch.
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def _series_figure(data: _Data, method: str, task: str, path: Path) -> None:
    grid = data.grid
    fig = _new_figure(15, 4.6)
    axes = fig.subplots(1, 3)
    panels = (
        (
            "our cycles",
            lambda r, c: None if r is None else float(r.cycles),
            lambda r, c: r is not None and r.reached,
        ),
        (
            "our time [s]",
            lambda r, c: None if r is None else float(r.time_s),
            lambda r, c: r is not None and r.reached,
        ),
        (
            "paper time [s]",
            lambda r, c: None if c is None or not c.reached else c.time_s,
            lambda r, c: True,
        ),
    )
    for ax, (ylabel, value, reached) in zip(axes, panels, strict=True):
        for i, index in enumerate(grid.indices):
            for j, step in enumerate(grid.steps):
                ns_ok, ys_ok, ns_bad, ys_bad = [], [], [], []
                for n in grid.n_values:
                    r = data.row(method, task, index, step, n)
                    c = data.cell(method, task, index, step, n)
                    y = value(r, c)
                    if y is None or y <= 0:
                        continue
                    (ns_ok if reached(r, c) else ns_bad).append(n)
                    (ys_ok if reached(r, c) else ys_bad).append(y)
                colour = INDEX_COLOURS[i % len(INDEX_COLOURS)]
                ax.plot(
                    ns_ok,
                    ys_ok,
                    STEP_STYLES[j % len(STEP_STYLES)],
                    marker="o",
                    ms=3,
                    color=colour,
                    label=_label(task, index, step),
                )
                if ns_bad:
                    ax.plot(ns_bad, ys_bad, "x", color=colour, ms=7)
        ax.set_yscale("log")
        ax.set_xlabel("n (links)")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7, ncol=1)
    number = FIGURE_NUMBERS.get((method, task))
    fig.suptitle(
        f"Fig. {number}: {_method_label(method)}, {task}s (x = not reached, at the cap; the "
        "paper's not-reached cells are left out)"
    )
    fig.savefig(path, dpi=90)


def _comparator_figure(data: _Data, path: Path) -> None:
    grid = data.grid
    methods = (*grid.methods, *grid.comparators)
    fig = _new_figure(4.2 * len(grid.steps), 3.4 * len(grid.indices))
    axes = np.atleast_2d(fig.subplots(len(grid.indices), len(grid.steps), squeeze=False))
    for a, index in enumerate(grid.indices):
        for b, step in enumerate(grid.steps):
            ax = axes[a, b]
            for k, method in enumerate(methods):
                rows = [(n, data.row(method, "point", index, step, n)) for n in grid.n_values]
                ok = [
                    (n, r.cycles) for n, r in rows if r is not None and r.reached and r.cycles > 0
                ]
                bad = [
                    (n, r.cycles)
                    for n, r in rows
                    if r is not None and not r.reached and r.cycles > 0
                ]
                colour = f"C{k % 10}"
                if ok:
                    ax.plot(
                        *zip(*ok, strict=True),
                        "-o",
                        ms=3,
                        color=colour,
                        label=_method_label(method),
                    )
                if bad:
                    ax.plot(*zip(*bad, strict=True), "x", ms=7, color=colour)
            ax.set_yscale("log")
            ax.set_title(_label("point", index, step), fontsize=9)
            ax.set_xlabel("n (links)")
            ax.set_ylabel("cycles")
            ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("Comparators on the points: cycles against n (x = not reached)")
    fig.savefig(path, dpi=90)


def _draw_chain(
    ax: Any, row: ResultRow, label: str, style: str = "-", colour: str | None = None
) -> None:
    chain = _chain(row)
    ax.plot(chain[:, 0], chain[:, 1], style, lw=1.0, color=colour, label=label)
    ax.plot(chain[-1, 0], chain[-1, 1], "o", ms=3, color=colour)


def _shape_figures(data: _Data, out_dir: Path) -> dict[str, Path]:
    grid = data.grid
    shapes = _shape_rows(data)
    if not shapes:
        return {}
    target = paper_point(grid.shape_index, np.ones(grid.shape_n))
    made: dict[str, Path] = {}

    def finish(ax: Any) -> None:
        ax.plot(*target, "k*", ms=10, label="target")
        ax.plot(0, 0, "ks", ms=5)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)

    for number, method in ((6, "ccd"), (7, "iccd")):
        if method not in grid.shape_methods:
            continue
        fig = _new_figure(6.5, 6)
        ax = fig.subplots()
        for j, step in enumerate(grid.shape_steps):
            row = shapes.get((method, float(step)))
            if row is not None and row.q is not None:
                status = "" if row.reached else ", not reached"
                _draw_chain(ax, row, f"{_fmt_step(step)}°{status}", colour=f"C{j}")
        finish(ax)
        title = (
            f"Fig. {number}: {_method_label(method)}, n = {grid.shape_n}, point {grid.shape_index}"
        )
        fig.suptitle(title)
        path = out_dir / f"fig{number}_{method}_shapes.png"
        fig.savefig(path, dpi=90)
        made[title] = path

    fig = _new_figure(5.0 * len(grid.shape_steps), 5.2)
    axes = np.atleast_1d(fig.subplots(1, len(grid.shape_steps), squeeze=False)[0])
    for ax, step in zip(axes, grid.shape_steps, strict=True):
        for k, method in enumerate(grid.shape_methods):
            row = shapes.get((method, float(step)))
            if row is not None and row.q is not None:
                _draw_chain(ax, row, _method_label(method), colour=f"C{k}")
        ax.set_title(f"max step {_fmt_step(step)}°", fontsize=9)
        finish(ax)
    title = "Fig. 8: CCD against iCCD"
    fig.suptitle(f"{title}, n = {grid.shape_n}, point {grid.shape_index}")
    path = out_dir / "fig8_ccd_vs_iccd.png"
    fig.savefig(path, dpi=90)
    made[title] = path
    return made


def make_figures(
    out_dir: str | Path,
    rows: Iterable[ResultRow],
    grid: Grid,
    paper: Iterable[PaperTime] | None = None,
) -> dict[str, Path]:
    """Draw the PNG figures (the paper's Fig. 2-8 and the comparators) into ``out_dir``.

    Returns:
        Figure title -> path, in report order.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = _Data(rows, load_paper_times() if paper is None else paper, grid)
    made: dict[str, Path] = {}
    for (method, task), number in FIGURE_NUMBERS.items():
        if method not in grid.methods:
            continue
        path = out / f"fig{number}_{method}_{task}s.png"
        _series_figure(data, method, task, path)
        made[f"Fig. {number}: {_method_label(method)}, {task}s"] = path
    if grid.comparators:
        path = out / "comparators_points.png"
        _comparator_figure(data, path)
        made["Comparators on the points"] = path
    made.update(_shape_figures(data, out))
    return made


def write_report(
    out_dir: str | Path,
    rows: Iterable[ResultRow],
    grid: Grid,
    run_info: Mapping[str, Any] | None = None,
) -> tuple[Path, dict[str, Path]]:
    """Write ``out_dir/report.md`` and the figures (under ``out_dir/figures``).

    Returns:
        The report's path and the figures (title -> path).
    """
    out = Path(out_dir)
    rows = list(rows)
    paper = load_paper_times()
    figures = make_figures(out / "figures", rows, grid, paper)
    relative = {title: path.relative_to(out).as_posix() for title, path in figures.items()}
    text = build_report(rows, grid, paper, relative, run_info)
    report = out / "report.md"
    report.write_text(text, encoding="utf-8")
    return report, figures
