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

Rows are written whole and flushed one by one (:class:`ResultAppender`); :func:`read_results`
drops a last line cut short by an interrupted run, which ``--resume`` then recomputes.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import types
import typing
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np

from chain_env.constants import DEFAULT_ERROR_LIMIT

__all__ = [
    "CSV_COLUMNS",
    "KEY_COLUMNS",
    "STEP",
    "TASKS",
    "Choice",
    "Codec",
    "Key",
    "ResultAppender",
    "ResultRow",
    "make_key",
    "read_results",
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
# Column codecs: how a value of each field type is written to and read from its CSV text
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Codec:
    """How the values of one column are written, parsed and normalised.

    Attributes:
        dump: Value -> CSV text.
        load: ``(text, column)`` -> value; raises :class:`ValueError` naming the column.
        coerce: Normalises a value taken from a solve (numpy scalars to Python ones).
    """

    dump: Callable[[Any], str]
    load: Callable[[str, str], Any]
    coerce: Callable[[Any], Any]


@dataclass(frozen=True)
class Choice:
    """Marks a ``str`` field (in ``Annotated``) whose values are limited to ``values``."""

    values: tuple[str, ...]


def _parse(kind: type, what: str) -> Callable[[str, str], Any]:
    def load(text: str, column: str) -> Any:
        try:
            return kind(text)
        except ValueError as exc:
            raise ValueError(f"column {column!r}: {text!r} is not {what}") from exc

    return load


def _load_bool(text: str, column: str) -> bool:
    if text == "True":
        return True
    if text == "False":
        return False
    raise ValueError(f"column {column!r} must be True or False, got {text!r}")


def _dump_float(value: float) -> str:
    # repr round-trips a float exactly, so a resumed run reads back the numbers it wrote.
    return repr(float(value))


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"extra value {value!r} is not JSON serialisable")


def _dump_json(value: Mapping[str, Any]) -> str:
    return json.dumps(dict(value), sort_keys=True, default=_json_default)


def _load_json(text: str, column: str) -> dict[str, Any]:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"column {column!r}: {text!r} is not JSON") from exc
    if not isinstance(value, dict):
        raise ValueError(f"column {column!r} must be a JSON object, got {text!r}")
    return value


def _load_floats(text: str, column: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split())
    except ValueError as exc:
        raise ValueError(f"column {column!r} holds a value that is not a number") from exc


def _choice(choice: Choice) -> Codec:
    def load(text: str, column: str) -> str:
        if text not in choice.values:
            raise ValueError(f"column {column!r} must be one of {choice.values}, got {text!r}")
        return text

    return Codec(dump=str, load=load, coerce=str)


def _optional(inner: Codec) -> Codec:
    """``None`` as the empty text, anything else as ``inner`` writes it."""
    return Codec(
        dump=lambda value: "" if value is None else inner.dump(value),
        load=lambda text, column: None if text == "" else inner.load(text, column),
        coerce=lambda value: None if value is None else inner.coerce(value),
    )


STEP = Codec(dump=lambda value: f"{float(value):g}", load=_parse(float, "a number"), coerce=float)
"""The max step's codec (``Annotated[float, STEP]``): ``1``, ``10``, ``100``, not ``1.0``."""

_BY_TYPE: dict[Any, Codec] = {
    str: Codec(dump=str, load=lambda text, column: text, coerce=str),
    int: Codec(dump=lambda v: str(int(v)), load=_parse(int, "an integer"), coerce=int),
    float: Codec(dump=_dump_float, load=_parse(float, "a number"), coerce=float),
    bool: Codec(dump=lambda v: str(bool(v)), load=_load_bool, coerce=bool),
    Mapping[str, Any]: Codec(dump=_dump_json, load=_load_json, coerce=dict),
    tuple[float, ...]: Codec(
        dump=lambda v: " ".join(_dump_float(x) for x in v),
        load=_load_floats,
        coerce=lambda v: tuple(float(x) for x in v),
    ),
}


def _codec_for(hint: Any) -> Codec:
    """The codec of a field's (resolved) type."""
    if typing.get_origin(hint) is Annotated:
        base, *marks = typing.get_args(hint)
        for mark in marks:
            if isinstance(mark, Codec):
                return mark
            if isinstance(mark, Choice):
                return _choice(mark)
        return _codec_for(base)
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(hint)) == 2:
            return _optional(_codec_for(args[0]))
    if hint in _BY_TYPE:
        return _BY_TYPE[hint]
    raise TypeError(f"no CSV codec for a field of type {hint!r}")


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
    """

    method: str
    task: Annotated[str, Choice(TASKS)]
    index: int
    max_step_deg: Annotated[float, STEP]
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
    error_limit: float = DEFAULT_ERROR_LIMIT
    max_cycles: int = 0
    extra: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    q: tuple[float, ...] | None = None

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
            name: _CODECS[name].coerce(getattr(result, name))
            for name in CSV_COLUMNS
            if name not in _SOLVE_ARGUMENTS
        }
        if not keep_q:
            values["q"] = None
        return cls(task=task, index=int(index), max_step_deg=float(max_step_deg), **values)

    def to_csv(self) -> dict[str, str]:
        """The row as CSV strings keyed by :data:`CSV_COLUMNS`."""
        return {name: codec.dump(getattr(self, name)) for name, codec in _CODECS.items()}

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
        values = {name: codec.load(text[name], name) for name, codec in _CODECS.items()}
        q, n_links = values["q"], values["n_links"]
        if q is not None and len(q) != n_links:
            raise ValueError(f"column 'q' has {len(q)} angles for n_links={n_links}")
        return cls(**values)


_HINTS = typing.get_type_hints(ResultRow, include_extras=True)
_CODECS: dict[str, Codec] = {
    field.name: _codec_for(_HINTS[field.name]) for field in dataclasses.fields(ResultRow)
}

CSV_COLUMNS: tuple[str, ...] = tuple(_CODECS)
"""The columns of ``results.csv``: the fields of :class:`ResultRow`, in order."""

_SOLVE_ARGUMENTS = frozenset(("task", "index", "max_step_deg"))
"""The columns that name the grid cell rather than come from the solve's result."""


# ---------------------------------------------------------------------------------------------
# Reading and writing
# ---------------------------------------------------------------------------------------------


def _writer(handle: Any) -> csv.DictWriter[str]:
    return csv.DictWriter(handle, fieldnames=CSV_COLUMNS)


def write_results(path: str | Path, rows: Iterable[ResultRow] = ()) -> None:
    """Write ``results.csv``: the header and ``rows``, replacing the file as a whole.

    It is written to a temporary file that then replaces ``path`` (:func:`os.replace`), so the
    old file survives a crash here.
    """
    target = Path(path)
    tmp = target.with_name(target.name + ".tmp")
    with tmp.open("w", newline="", encoding="utf-8") as handle:
        writer = _writer(handle)
        writer.writeheader()
        for row in rows:
            writer.writerow(row.to_csv())
    os.replace(tmp, target)


class ResultAppender:
    """Appends rows to a ``results.csv`` (header already written) and flushes each one."""

    def __init__(self, path: str | Path) -> None:
        self._handle = Path(path).open("a", newline="", encoding="utf-8")
        self._writer = _writer(self._handle)

    def write(self, row: ResultRow) -> None:
        """Append ``row`` whole, terminator included, and flush it."""
        self._writer.writerow(row.to_csv())
        self._handle.flush()

    def close(self) -> None:
        """Close the file."""
        self._handle.close()

    def __enter__(self) -> ResultAppender:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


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
