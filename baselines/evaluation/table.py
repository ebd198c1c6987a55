"""One typed CSV table: schema from a dataclass, scan, read, write, append, resume, validation.

The one copy of this plumbing under every CSV file the project writes (``results.csv``,
``distribution.csv``, ``learned.csv``, ``policies.csv``; the sweep's ``runs.csv`` and
``eval.csv``). ``Table(RowClass, kind="results file")`` reads the schema from a dataclass:

* its fields, in order, are the columns (:attr:`Table.columns`);
* each field's type picks its codec (:func:`baselines.evaluation.csv_fields.codec_for`): ``str``
  and ``int`` as Python prints and parses them, ``bool`` as ``True`` / ``False``, ``float`` as
  ``repr`` (round-trips exactly), ``Mapping`` as JSON with sorted keys, ``tuple[float, ...]`` as
  space-separated ``repr`` floats, ``X | None`` as the empty text for ``None``; an ``Annotated``
  :class:`~baselines.evaluation.csv_fields.Codec` or ``Choice`` mark overrides it, and
  ``codecs={"column": Codec(...)}`` overrides a column's codec (a plain dataclass of
  str / int / float fields needs nothing else);
* what is possible: each type's own rule (floats finite, integers within int64), each field's
  ``Annotated`` :class:`~baselines.evaluation.csv_fields.Bounds`, and ``rules``, a sequence of
  ``(description, holds(row))`` between fields. :meth:`Table.violations` lists what a row
  breaks; :meth:`Table.from_csv` (``validate=True``) refuses such a row.

The file operations, each one function:

* :meth:`Table.scan` reads line by line: a last line cut short (no terminator), a line that is
  not UTF-8 or not one CSV record of the header's columns, a value that does not parse and a
  row that breaks a rule are each dropped with their reason (:class:`DroppedLine`); the scan
  raises on a foreign header only. :meth:`Table.read` gives the rows and the count dropped.
* :meth:`Table.write` replaces the file whole through :func:`write_atomic` (the one atomic
  replace-write: a temporary file in the same directory, :func:`os.replace` over the target,
  removed again if the write fails).
* :meth:`Table.appender` appends rows, each written whole in one unbuffered write (an
  interrupted run loses at most the row being written; a failed write, say on a full disk, is
  cut back to the last whole row).
* :meth:`Table.resume` starts a file fresh, or keeps the valid rows of an earlier run that ran
  under the same settings (``stale(row)`` says why a row did not, ``None`` when it did) and the
  first of duplicate keys (``key`` of the table, by default ``row.key``), rewrites it with the
  kept rows and returns them (:class:`Resumed`), with one note per line dropped.

A row class usually delegates its ``to_csv`` / ``from_csv`` / ``violations`` to its table.
Writing the same rows gives the same bytes (``csv``'s CRLF line ends, UTF-8).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import os
import sys
import typing
from collections.abc import Callable, Hashable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Generic, TypeVar

from baselines.evaluation.csv_fields import Codec, bounds_for, codec_for

__all__ = [
    "DroppedLine",
    "Resumed",
    "Rule",
    "Table",
    "TableAppender",
    "scan_csv",
    "write_atomic",
]

Row = TypeVar("Row")
Rule = tuple[str, Callable[[Any], bool]]
"""``(description, holds(row))``: a rule between a row's fields."""


def write_atomic(path: str | Path, content: str | bytes | Callable[[IO[str]], None]) -> None:
    """Replace ``path`` whole with ``content``: text, bytes, or a function writing to a handle.

    A function is given a text handle. The content is written to a temporary file in the same
    directory, named after this process (so that two processes never share one), that then
    replaces ``path`` (:func:`os.replace`): the old file survives a crash here, and a reader
    never sees half a file. The temporary file is removed if the write fails. Text is UTF-8,
    newlines untranslated (``newline=""``).
    """
    target = Path(path)
    tmp = target.with_name(f"{target.name}.{os.getpid()}.tmp")
    try:
        if isinstance(content, bytes):
            tmp.write_bytes(content)
        else:
            with tmp.open("w", newline="", encoding="utf-8") as handle:
                if isinstance(content, str):
                    handle.write(content)
                else:
                    content(handle)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


@dataclass(frozen=True)
class DroppedLine:
    """A line that :meth:`Table.scan` did not keep.

    Attributes:
        line: Its line number in the file (the header is line 1).
        reason: Why: cut short, not UTF-8, not one CSV record of the header's columns, a
            value that does not parse, or a rule of the schema it breaks.
    """

    line: int
    reason: str

    def __str__(self) -> str:
        return f"line {self.line}: {self.reason}"


@contextlib.contextmanager
def _field_size_limit(limit: int) -> Iterator[None]:
    """Raise :func:`csv.field_size_limit` to at least ``limit`` for the block (process-wide)."""
    old = csv.field_size_limit()
    csv.field_size_limit(min(max(old, limit), sys.maxsize))
    try:
        yield
    finally:
        csv.field_size_limit(old)


def _split_fields(text: str) -> list[str]:
    """The fields of one CSV line (no terminator); :class:`csv.Error` unless exactly one record."""
    records = list(csv.reader([text], strict=True))
    if len(records) != 1:
        raise csv.Error("not one CSV record")
    return records[0]


def scan_csv(
    path: str | Path,
    columns: tuple[str, ...],
    parse: Callable[[Mapping[str, str]], Row],
    kind: str,
    writer: str = "nlink-eval",
) -> tuple[list[tuple[int, Row]], list[DroppedLine]]:
    """Read a CSV file of ``columns`` line by line (what :meth:`Table.scan` does).

    A row is one physical line (no value holds a line break). Blank lines are skipped; the
    field size limit is raised to the longest line while reading.

    Args:
        path: The file.
        columns: Its header.
        parse: Column -> text to a row; raises :class:`ValueError` on a value that does not
            parse or a row the file's schema rules out.
        kind: What the file is, for the message of a foreign header (``"results file"``).
        writer: What writes such files, for that message.

    Returns:
        ``(line number, row)`` of the rows kept, in file order, and the lines dropped.

    Raises:
        ValueError: If the header is not ``columns``.
    """
    data = Path(path).read_bytes()
    lines = data.split(b"\n")
    dropped: list[DroppedLine] = []
    # Rows are written whole, terminator included, and flushed one by one: a last line without
    # its terminator was cut short (a "\r" alone is the first half of the "\r\n" written).
    last = lines.pop()
    if last and not last.endswith(b"\r"):
        dropped.append(DroppedLine(len(lines) + 1, "cut short (no line terminator)"))
    elif last:
        lines.append(last)
    header: tuple[str, ...] = ()
    if lines:
        try:
            header = tuple(_split_fields(lines[0].removesuffix(b"\r").decode("utf-8")))
        except (UnicodeDecodeError, csv.Error):
            header = ()
    if header != columns:
        raise ValueError(
            f"{path} is not a {kind} written by {writer}: its header is "
            f"{list(header)}, expected {list(columns)}"
        )
    kept: list[tuple[int, Row]] = []
    with _field_size_limit(max(map(len, lines)) + 1):
        for number, raw in enumerate(lines[1:], start=2):
            line = raw.removesuffix(b"\r")
            if not line:
                continue
            try:
                fields = _split_fields(line.decode("utf-8"))
                if len(fields) != len(columns):
                    raise ValueError(f"{len(fields)} fields, the header has {len(columns)}")
                record = dict(zip(columns, fields, strict=True))
                kept.append((number, parse(record)))
            except UnicodeDecodeError:
                dropped.append(DroppedLine(number, "not UTF-8 text"))
            except csv.Error as exc:
                dropped.append(DroppedLine(number, f"not a CSV record ({exc})"))
            except ValueError as exc:
                dropped.append(DroppedLine(number, str(exc)))
    dropped.sort(key=lambda d: d.line)
    return kept, dropped


class TableAppender(Generic[Row]):
    """Appends rows to a table's file (header already written), each written whole.

    A row is formatted first, then handed to the operating system in one unbuffered write (a
    loop only if the system takes part of it). A write that fails (a full disk: ``ENOSPC``) or
    is interrupted cuts the file back to its last whole row before the error propagates, so the
    file never ends in part of a row.
    """

    def __init__(self, table: Table[Row], path: str | Path) -> None:
        self._table = table
        self._handle = Path(path).open("ab", buffering=0)
        self._size = os.fstat(self._handle.fileno()).st_size
        self._line = io.StringIO(newline="")
        self._writer = csv.DictWriter(self._line, fieldnames=table.columns)

    def write(self, row: Row) -> None:
        """Append ``row`` whole, terminator included (or nothing of it, then raise)."""
        self._line.seek(0)
        self._line.truncate()
        self._writer.writerow(self._table.to_csv(row))
        encoded = self._line.getvalue().encode("utf-8")
        left = memoryview(encoded)
        try:
            while left:
                left = left[self._handle.write(left) or 0 :]
        except BaseException:
            with contextlib.suppress(OSError):
                os.ftruncate(self._handle.fileno(), self._size)
            raise
        self._size += len(encoded)

    def close(self) -> None:
        """Close the file."""
        self._handle.close()

    def __enter__(self) -> TableAppender[Row]:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


@dataclass
class Resumed(Generic[Row]):
    """What :meth:`Table.resume` kept of an earlier file.

    Attributes:
        rows: The kept rows by key, in file order.
        lines: Each kept row's line number.
        notes: One note per line dropped (``"line 7: ..."``): the scan's first, in line order,
            then the rows dropped after it in the order they were dropped.
    """

    rows: dict[Hashable, Row] = field(default_factory=dict)
    lines: dict[Hashable, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def drop(self, key: Hashable, reason: str) -> None:
        """Drop the kept row of ``key``, noting ``reason`` on its line."""
        self.notes.append(f"line {self.lines.pop(key)}: {reason}")
        del self.rows[key]

    def sort_notes(self) -> None:
        """Put the notes in line order."""
        self.notes.sort(key=lambda note: int(note.split(":", 1)[0].removeprefix("line ")))


def _row_key(row: Any) -> Hashable:
    return row.key


class Table(Generic[Row]):
    """A CSV file's schema and operations, from a dataclass (see the module docstring).

    Args:
        row_type: The row dataclass; its fields are the columns.
        kind: What the file is, for messages (``"results file"``).
        rules: ``(description, holds(row))`` between fields, checked after each field's own.
        key: A row's identity, for :meth:`resume` (by default ``row.key``).
        codecs: Column -> codec, overriding the one its type picks.
        prepare: Called with the parsed values (column -> value) before the row is built;
            raises :class:`ValueError` on values that cannot make a row.
        writer: What writes such files, for the message of a foreign header.
    """

    def __init__(
        self,
        row_type: type[Row],
        *,
        kind: str,
        rules: Sequence[Rule] = (),
        key: Callable[[Row], Hashable] = _row_key,
        codecs: Mapping[str, Codec] | None = None,
        prepare: Callable[[dict[str, Any]], None] | None = None,
        writer: str = "nlink-eval",
    ) -> None:
        hints = typing.get_type_hints(row_type, include_extras=True)
        names = [f.name for f in dataclasses.fields(row_type)]  # type: ignore[arg-type]
        overrides = dict(codecs or {})
        self.row_type = row_type
        self.kind = kind
        self.rules = tuple(rules)
        self.key = key
        self.prepare = prepare
        self.writer = writer
        self.codecs: dict[str, Codec] = {
            name: overrides.get(name) or codec_for(hints[name]) for name in names
        }
        self.columns: tuple[str, ...] = tuple(self.codecs)
        self.checks: dict[str, tuple[Callable[[Any, str], None], ...]] = {
            name: (self.codecs[name].check, *(b.check for b in bounds_for(hints[name])))
            for name in names
        }

    def coerce(self, name: str, value: Any) -> Any:
        """``value`` normalised by column ``name``'s codec (numpy scalars to Python ones)."""
        return self.codecs[name].coerce(value)

    def to_csv(self, row: Row) -> dict[str, str]:
        """The row as CSV strings keyed by :attr:`columns`."""
        return {name: codec.dump(getattr(row, name)) for name, codec in self.codecs.items()}

    def violations(self, row: Row) -> list[str]:
        """The schema's rules ``row`` breaks.

        Each field's type rule and bounds first (one message per field); only when they all
        hold, every rule of :attr:`rules` that fails, by its description.
        """
        found: list[str] = []
        for name, checks in self.checks.items():
            try:
                for check in checks:
                    check(getattr(row, name), name)
            except (ValueError, TypeError) as exc:
                found.append(str(exc))
        if found:  # the rules between fields assume fields that are each possible
            return found
        return [text for text, holds in self.rules if not holds(row)]

    def from_csv(self, record: Mapping[str | None, Any], validate: bool = True) -> Row:
        """A row from one CSV record (as :class:`csv.DictReader` gives it).

        Raises:
            ValueError: On a missing column, a surplus field or a value that does not parse,
                naming it, or (with ``validate``) a value the schema rules out, naming the rule.
        """
        for name in self.columns:
            if record.get(name) is None:
                raise ValueError(f"column {name!r} is missing")
        if None in record:  # DictReader puts surplus fields under the key None
            raise ValueError(f"row has more fields than the header: {record[None]!r}")
        values = {name: codec.load(record[name], name) for name, codec in self.codecs.items()}
        if self.prepare is not None:
            self.prepare(values)
        row = self.row_type(**values)
        if validate:
            problems = self.violations(row)
            if problems:
                raise ValueError("impossible row: " + "; ".join(problems))
        return row

    def scan(self, path: str | Path) -> tuple[list[tuple[int, Row]], list[DroppedLine]]:
        """Read the file line by line, keeping every row that parses and is possible.

        Returns:
            ``(line number, row)`` of the rows kept, in file order, and the lines dropped.

        Raises:
            ValueError: If the header is not :attr:`columns` (a file this table did not write).
        """
        return scan_csv(path, self.columns, self.from_csv, self.kind, self.writer)

    def read(self, path: str | Path) -> tuple[list[Row], int]:
        """The complete, possible rows of the file (:meth:`scan`) and the number dropped."""
        kept, dropped = self.scan(path)
        return [row for _, row in kept], len(dropped)

    def write(self, path: str | Path, rows: Iterable[Row] = ()) -> None:
        """Write the file whole (header and ``rows``), atomically (:func:`write_atomic`)."""

        def content(handle: IO[str]) -> None:
            writer = csv.DictWriter(handle, fieldnames=self.columns)
            writer.writeheader()
            for row in rows:
                writer.writerow(self.to_csv(row))

        write_atomic(path, content)

    def appender(self, path: str | Path) -> TableAppender[Row]:
        """An appender of rows to the file (its header written already), each row whole."""
        return TableAppender(self, path)

    def resume(
        self,
        path: str | Path,
        resume: bool,
        *,
        stale: Callable[[Row], str | None] | None = None,
        refine: Callable[[Resumed[Row]], None] | None = None,
    ) -> Resumed[Row]:
        """Start the file: fresh (replacing any old one) or resumed from an earlier run.

        With ``resume`` and a non-empty file, the rows that :meth:`scan` keeps are kept unless
        ``stale(row)`` gives a reason (``"run under other settings (<reason>)"``) or a row of
        the same key came first (``"a second row of <key>"``); ``refine`` may then drop more
        (:meth:`Resumed.drop`). The file is rewritten with the kept rows, so that new rows
        append cleanly.

        Raises:
            ValueError: If ``path`` is a directory, or (with ``resume``) the file's header is
                foreign.
        """
        target = Path(path)
        if target.is_dir():
            raise ValueError(f"{target} is a directory, not a {self.kind}")
        resumed: Resumed[Row] = Resumed()
        if resume and target.exists() and target.stat().st_size > 0:
            rows, dropped = self.scan(target)
            resumed.notes += [str(line) for line in dropped]
            for number, row in rows:
                key = self.key(row)
                why = stale(row) if stale is not None else None
                if why is not None:
                    resumed.notes.append(f"line {number}: run under other settings ({why})")
                elif key in resumed.rows:
                    resumed.notes.append(f"line {number}: a second row of {key}")
                else:
                    resumed.rows[key] = row
                    resumed.lines[key] = number
            if refine is not None:
                refine(resumed)
        self.write(target, resumed.rows.values())
        return resumed
