"""Numeric array input and values quoted in messages: the one rule, below every other module.

:func:`real_array` is the check every numeric array argument passes (the envs' actions and
reset options, the solvers' targets, starts, paths and link lengths, the kinematics' angles);
:func:`short_repr` quotes a value in a message in at most :data:`REPR_LIMIT` characters, however
large the value.
"""

from __future__ import annotations

import reprlib
from typing import Any

import numpy as np

__all__ = ["REAL_KINDS", "REPR_LIMIT", "real_array", "short_repr"]

REAL_KINDS = "fiu"
"""The numpy dtype kinds of numeric array input: floats, signed and unsigned integers."""

REPR_LIMIT = 200
"""Most characters of a value quoted in a message (:func:`short_repr`)."""

# The first items of a container, as reprlib shows them: a million-row list is quoted as cheaply
# as a short one.
_REPR = reprlib.Repr()  # keyword arguments only from Python 3.12
_REPR.maxlevel = 3
_REPR.maxtuple = _REPR.maxlist = _REPR.maxarray = _REPR.maxdict = _REPR.maxset = 6
_REPR.maxstring = 80
_REPR.maxother = REPR_LIMIT


def short_repr(value: object) -> str:
    """``repr(value)`` for a message: at most :data:`REPR_LIMIT` characters, cheap for any size.

    >>> short_repr([[0.0, 1.0]] * 10**6)
    '[[0.0, 1.0], [0.0, 1.0], [0.0, 1.0], [0.0, 1.0], [0.0, 1.0], [0.0, 1.0], ...]'
    """
    try:
        text = _REPR.repr(value)
    except Exception:  # a broken __repr__ must not replace the error it describes
        text = f"<{type(value).__name__} object>"
    return text if len(text) <= REPR_LIMIT else text[: REPR_LIMIT - 3] + "..."


def real_array(value: object, name: str, what: str = "real numbers") -> np.ndarray:
    """``value`` read by numpy as an array of real numbers (not converted), else ``ValueError``.

    The one rule for numeric array input, the envs' actions and the solvers' targets, starts,
    paths and link lengths alike: numpy's reading of ``value`` must have an integer or float
    dtype (:data:`REAL_KINDS`). Refused, naming ``name`` and the dtype: bools, complex numbers
    (their imaginary part would be dropped), ``datetime64`` and ``timedelta64`` (day numbers),
    strings and bytes (``"1"`` is not read as a number), objects, and masked arrays with a
    masked entry (it holds no value; a masked array without one is its data). Where ``value`` is
    a list or tuple, the message names its first bad entry, ``name[k]`` and the entry's value,
    never the whole list (:func:`short_repr`).

    >>> real_array([1, 2.5], "q0").dtype
    dtype('float64')
    >>> real_array([[0.0, 1.0], [0.0, "1"]], "targets")
    Traceback (most recent call last):
    ...
    ValueError: targets must be real numbers: targets[1] is [0.0, '1']

    Args:
        value: An array, a (nested) list or tuple, or a scalar.
        name: The argument's name, for the message.
        what: What the argument must be, for the message (``"an (N, 2) array of real
            numbers"``).

    Returns:
        ``value`` itself where it is a plain ``ndarray``, else numpy's reading of it (a plain
        ``ndarray``; a masked array's data).

    Raises:
        ValueError: Naming ``name`` and the dtype, or the first bad entry of a list.
    """
    if type(value) is np.ndarray:
        array = value
    elif isinstance(value, np.ma.MaskedArray):
        masked = np.flatnonzero(np.ma.getmaskarray(value))
        if masked.size:
            raise ValueError(
                f"{name} must be {what}, got a masked array with {masked.size} masked "
                f"entries (the first at flat index {int(masked[0])}), which hold no value: fill "
                "them (MaskedArray.filled) or drop them"
            )
        array = np.asarray(value.data)
    elif isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be {what}, got {short_repr(value)}")
    else:
        try:
            array = np.asarray(value)
        except (TypeError, ValueError, OverflowError) as exc:
            raise ValueError(_not_real(value, name, what, None)) from exc
    if array.dtype.kind not in REAL_KINDS:
        raise ValueError(_not_real(value, name, what, array.dtype))
    return array


def _not_real(value: object, name: str, what: str, dtype: np.dtype | None) -> str:
    """The message of :func:`real_array`: the first bad entry of a list, else the dtype."""
    if isinstance(value, (list, tuple)):
        found = _first_bad_entry(value)
        if found is not None:
            k, item = found
            return f"{name} must be {what}: {name}[{k}] is {short_repr(item)}"
    kind = "" if dtype is None else f"dtype {dtype}, "
    return f"{name} must be {what}, got {kind}{short_repr(value)}"


def _first_bad_entry(items: list[Any] | tuple[Any, ...]) -> tuple[int, Any] | None:
    """``(k, items[k])`` of the first entry that is not real numbers or whose shape differs."""
    shape: tuple[int, ...] | None = None
    for k, item in enumerate(items):
        kind = type(item)
        if kind is float or kind is int:  # the usual entries, without numpy
            here: tuple[int, ...] = ()
        elif (kind is list or kind is tuple) and all(type(x) in (float, int) for x in item):
            here = (len(item),)
        else:
            try:
                entry = np.asarray(item)
            except (TypeError, ValueError, OverflowError):
                return k, item
            if entry.dtype.kind not in REAL_KINDS or isinstance(item, np.ma.MaskedArray):
                return k, item
            here = entry.shape
        if shape is None:
            shape = here
        elif here != shape:
            return k, item
    return None
