"""How one column of ``results.csv`` is written, read and bounded: codecs and value rules.

:class:`Codec` pairs a field type's writer and parser with the type's own rule (floats finite,
integers within int64); :class:`Choice` and :class:`Bounds` are ``Annotated`` marks of a field
(one of a set of words; a range). :func:`codec_for` and :func:`bounds_for` read them from a
field's type; :mod:`baselines.evaluation.results_csv` declares the schema with them.
"""

from __future__ import annotations

import json
import math
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np

__all__ = [
    "NON_NEGATIVE",
    "POSITIVE",
    "STEP",
    "WRAPPED_ANGLE",
    "Bounds",
    "Choice",
    "Codec",
    "bounds_for",
    "codec_for",
    "load_record",
]


@dataclass(frozen=True)
class Codec:
    """How the values of one column are written, parsed and normalised.

    Attributes:
        dump: Value -> CSV text.
        load: ``(text, column)`` -> value; raises :class:`ValueError` naming the column.
        coerce: Normalises a value taken from a solve (numpy scalars to Python ones).
        check: ``(value, column)``: the type's own rule on a parsed value (floats are finite);
            raises :class:`ValueError` naming the column.
    """

    dump: Callable[[Any], str]
    load: Callable[[str, str], Any]
    coerce: Callable[[Any], Any]
    check: Callable[[Any, str], None] = lambda value, column: None


@dataclass(frozen=True)
class Choice:
    """Marks a ``str`` field (in ``Annotated``) whose values are limited to ``values``."""

    values: tuple[str, ...]


@dataclass(frozen=True)
class Bounds:
    """Marks a numeric field (in ``Annotated``) whose values lie in ``[low, high]``.

    ``low_open`` / ``high_open`` exclude an end. On a tuple field (``q``) every element must
    lie in the range; ``None`` (an empty optional column) always passes.

    >>> Bounds(0.0, low_open=True).check(0.5, "x")
    >>> Bounds(0.0, low_open=True).check(0.0, "x")
    Traceback (most recent call last):
    ...
    ValueError: column 'x': 0.0 is not in (0.0, inf)
    """

    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False

    def __str__(self) -> str:
        return (
            f"{'(' if self.low_open else '['}{self.low!r}, {self.high!r}"
            f"{')' if self.high_open or self.high == math.inf else ']'}"
        )

    def contains(self, value: float) -> bool:
        """Whether one number lies in the range."""
        above = value > self.low if self.low_open else value >= self.low
        below = value < self.high if self.high_open else value <= self.high
        return above and below

    def check(self, value: Any, column: str) -> None:
        """Raise :class:`ValueError` naming ``column`` unless ``value`` lies in the range."""
        if value is None:
            return
        for number in value if isinstance(value, tuple) else (value,):
            if not self.contains(number):
                raise ValueError(f"column {column!r}: {number!r} is not in {self}")


NON_NEGATIVE = Bounds(0)
POSITIVE = Bounds(0, low_open=True)
WRAPPED_ANGLE = Bounds(-math.pi, math.pi, low_open=True)
"""An angle wrapped to ``(-pi, pi]`` (``chain_env.kinematics.wrap_angle``)."""


_INT64 = Bounds(-(2**63), 2**63 - 1)
"""Every count fits the solvers' int64 counters."""


def _check_finite(value: Any, column: str) -> None:
    for number in value if isinstance(value, tuple) else (value,):
        if not math.isfinite(number):
            raise ValueError(f"column {column!r}: {number!r} is not a finite number")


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
        check=lambda value, column: None if value is None else inner.check(value, column),
    )


STEP = Codec(
    dump=lambda value: f"{float(value):g}",
    load=_parse(float, "a number"),
    coerce=float,
    check=_check_finite,
)
"""The max step's codec (``Annotated[float, STEP]``): ``1``, ``10``, ``100``, not ``1.0``."""

_BY_TYPE: dict[Any, Codec] = {
    str: Codec(dump=str, load=lambda text, column: text, coerce=str),
    int: Codec(
        dump=lambda v: str(int(v)), load=_parse(int, "an integer"), coerce=int, check=_INT64.check
    ),
    float: Codec(
        dump=_dump_float, load=_parse(float, "a number"), coerce=float, check=_check_finite
    ),
    bool: Codec(dump=lambda v: str(bool(v)), load=_load_bool, coerce=bool),
    Mapping[str, Any]: Codec(dump=_dump_json, load=_load_json, coerce=dict),
    tuple[float, ...]: Codec(
        dump=lambda v: " ".join(_dump_float(x) for x in v),
        load=_load_floats,
        coerce=lambda v: tuple(float(x) for x in v),
        check=_check_finite,
    ),
}


def codec_for(hint: Any) -> Codec:
    """The codec of a field's (resolved) type."""
    if typing.get_origin(hint) is Annotated:
        base, *marks = typing.get_args(hint)
        for mark in marks:
            if isinstance(mark, Codec):
                return mark
            if isinstance(mark, Choice):
                return _choice(mark)
        return codec_for(base)
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(hint)) == 2:
            return _optional(codec_for(args[0]))
    if hint in _BY_TYPE:
        return _BY_TYPE[hint]
    raise TypeError(f"no CSV codec for a field of type {hint!r}")


def bounds_for(hint: Any) -> tuple[Bounds, ...]:
    """The :class:`Bounds` marks of a field's (resolved) type."""
    if typing.get_origin(hint) is not Annotated:
        return ()
    return tuple(mark for mark in typing.get_args(hint)[1:] if isinstance(mark, Bounds))


def load_record(
    cls: Callable[..., Any],
    codecs: Mapping[str, Codec],
    record: Mapping[str | None, Any],
    validate: bool = True,
) -> Any:
    """A row dataclass from one CSV record (as :class:`csv.DictReader` gives it).

    Every column of ``codecs`` is parsed by its codec; with ``validate`` the row's
    ``violations()`` must be empty.

    Raises:
        ValueError: On a missing column, a surplus field or a value that does not parse, naming
            it, or (with ``validate``) a value the schema rules out, naming the rule.
    """
    values: dict[str, Any] = {}
    for name, codec in codecs.items():
        text = record.get(name)
        if text is None:
            raise ValueError(f"column {name!r} is missing")
        values[name] = codec.load(text, name)
    if None in record:  # DictReader puts surplus fields under the key None
        raise ValueError(f"row has more fields than the header: {record[None]!r}")
    row = cls(**values)
    if validate:
        problems = row.violations()
        if problems:
            raise ValueError("impossible row: " + "; ".join(problems))
    return row
