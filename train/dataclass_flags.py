"""argparse flags built from a dataclass: one flag per field, its help the field's docstring.

:func:`add_field_flags` adds a flag for each field of a dataclass to an argparse parser (or an
argument group): ``--n-links`` for ``n_links``, more spellings through ``aliases``. The field's
type picks how the flag reads its text:

* ``Literal[...]``: one of the values (argparse ``choices``);
* ``bool``: a pair ``--x`` / ``--no-x`` (:class:`argparse.BooleanOptionalAction`);
* ``int`` / ``float``: a number; ``int | None`` / ``float | None``: a number or ``none`` in any
  case (:func:`number_or_none`);
* ``tuple[int, ...]``: one or more numbers (``--net-arch 64 64``; none at all where the default
  is empty);
* ``str``: the text as given.

The help text of a flag is the string literal under its field, read from the source with
:mod:`ast` (:func:`field_docs`); where the source cannot be read (a zip import) the flags still
parse, with the type and default only. Every flag's help ends with its default.

:class:`FlagParser` is an ``ArgumentParser`` whose errors are one line, ``prog: error: ...``,
with exit status 2 (the usage of a command with fifty flags would bury the message).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import itertools
import re
import textwrap
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal, NoReturn

__all__ = [
    "FlagHelpFormatter",
    "FlagParser",
    "add_field_flags",
    "field_docs",
    "field_values",
    "flag_names",
    "flag_of",
    "number_or_none",
]


_NEGATIVE_NUMBER = re.compile(
    r"^-(?:\d+(?:_\d+)*(?:\.\d*(?:_\d+)*)?|\.\d+(?:_\d+)*)(?:[eE][+-]?\d+)?$"
)


class FlagHelpFormatter(argparse.HelpFormatter):
    """argparse's help layout with a wider column for the flags (their values are long)."""

    def __init__(self, prog: str) -> None:
        super().__init__(prog, max_help_position=36)


class FlagParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line on stderr: ``prog: error: message``.

    Abbreviated flags are refused (``--n`` is no flag), and the help uses
    :class:`FlagHelpFormatter`, unless the caller says otherwise.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)
        kwargs.setdefault("formatter_class", FlagHelpFormatter)
        super().__init__(*args, **kwargs)
        # Python 3.11's argparse takes "-1e-3" (no plain decimal) for a flag, not a value; this
        # is the matcher of later versions, so that --log-std-init -1e-3 reads a number.
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message: str) -> NoReturn:
        """Print ``prog: error: message`` and exit with status 2."""
        self.exit(2, f"{self.prog}: error: {message}\n")


def flag_of(field: str) -> str:
    """The flag of a field: ``n_links`` -> ``--n-links``."""
    return "--" + field.replace("_", "-")


def flag_names(parser: argparse.ArgumentParser, dest: str) -> str | None:
    """How argparse names the flag of ``dest`` in its messages: ``--out/--out-dir``."""
    for action in parser._actions:  # argparse keeps no public index of its actions
        if action.dest == dest and action.option_strings:
            return "/".join(action.option_strings)
    return None


def field_docs(cls: type) -> dict[str, str]:
    """The string literal under each field of the dataclass ``cls``, read from its source.

    Returns:
        The docstrings by field name; empty where the source cannot be read (a zip import,
        a class made at run time).
    """
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    tree = ast.parse(source)
    body = next(node for node in tree.body if isinstance(node, ast.ClassDef)).body
    docs = {}
    for node, following in itertools.pairwise(body):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(following, ast.Expr)
            and isinstance(following.value, ast.Constant)
            and isinstance(following.value.value, str)
        ):
            docs[node.target.id] = inspect.cleandoc(following.value.value)
    return docs


def number_or_none(kind: Callable[[str], Any]) -> Callable[[str], Any]:
    """A flag's reader of an optional number: the number, or ``None`` for ``none`` in any case."""
    name = "an integer" if kind is int else "a number"

    def read(text: str) -> Any:
        if text.strip().lower() == "none":
            return None
        try:
            return kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {name} or none, got {text!r}") from None

    read.__name__ = f"{kind.__name__}_or_none"
    return read


def _number(kind: Callable[[str], Any]) -> Callable[[str], Any]:
    name = "an integer" if kind is int else "a number"

    def read(text: str) -> Any:
        try:
            return kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {name}, got {text!r}") from None

    read.__name__ = kind.__name__
    return read


def _default_text(value: Any) -> str:
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, tuple):
        return " ".join(str(v) for v in value) if value else "none given"
    return str(value)


def _optional_number(hint: Any) -> Any:
    """``int`` or ``float`` where ``hint`` is ``int | None`` or ``float | None``, else ``None``."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        rest = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(rest) == 1 and rest[0] in (int, float):
            return rest[0]
    return None


def _optional_choices(hint: Any) -> tuple[Any, ...] | None:
    """The choices where ``hint`` is ``Literal[...] | None``, else ``None``."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        rest = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(rest) == 1 and typing.get_origin(rest[0]) is Literal:
            return typing.get_args(rest[0])
    return None


def _choice_or_none(text: str) -> str | None:
    """A flag's reader of an optional choice: the text, or ``None`` for ``none`` in any case."""
    return None if text.strip().lower() == "none" else text


def _flag_settings(hint: Any, default: Any) -> dict[str, Any]:
    """The ``add_argument`` settings of a field of type ``hint``."""
    if typing.get_origin(hint) is Literal:
        return {"choices": typing.get_args(hint)}
    choices = _optional_choices(hint)
    if choices is not None:
        return {
            "type": _choice_or_none,
            "choices": (*choices, None),
            "metavar": "{" + ",".join((*choices, "none")) + "}",
        }
    if hint is bool:
        return {"action": argparse.BooleanOptionalAction}
    if hint in (int, float):
        return {"type": _number(hint), "metavar": hint.__name__.upper()}
    optional = _optional_number(hint)
    if optional is not None:
        return {"type": number_or_none(optional), "metavar": f"{optional.__name__.upper()}|none"}
    if typing.get_origin(hint) is tuple:
        item = typing.get_args(hint)[0]
        return {
            "type": _number(item),
            "nargs": "+" if default else "*",
            "metavar": item.__name__.upper(),
        }
    if hint is str:
        return {"metavar": "TEXT"}
    raise TypeError(f"no command-line flag for a field of type {hint!r}")


def add_field_flags(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    cls: type,
    *,
    aliases: Mapping[str, Sequence[str]] | None = None,
    metavars: Mapping[str, str] | None = None,
    exclude: Sequence[str] = (),
) -> None:
    """Add a flag for each field of the dataclass ``cls`` (``dest`` is the field's name).

    Args:
        parser: The parser or argument group.
        cls: A dataclass whose every field has a default.
        aliases: Flags of a field before or after its own: ``{"out_dir": ("--out", ...)}``
            lists every spelling, the first the one shown first.
        metavars: The placeholder of a field's value in the help (default: its type).
        exclude: Fields without a flag.

    Raises:
        TypeError: On a field of a type no flag reads.
    """
    aliases = aliases or {}
    metavars = metavars or {}
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        if f.name in exclude:
            continue
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            raise TypeError(f"field {f.name!r} of {cls.__name__} has no default")
        settings = _flag_settings(hints[f.name], default)
        if f.name in metavars:
            settings["metavar"] = metavars[f.name]
        doc = docs.get(f.name, "").replace("%", "%%")  # argparse formats help with %
        help_text = f"{doc} (default: {_default_text(default)})".lstrip()
        flags = tuple(aliases.get(f.name, (flag_of(f.name),)))
        action = parser.add_argument(*flags, dest=f.name, default=default, **settings)
        # Set after: BooleanOptionalAction appends its own "(default: False)" to a given help.
        action.help = help_text


def field_values(
    namespace: argparse.Namespace, cls: type, exclude: Sequence[str] = ()
) -> dict[str, Any]:
    """The parsed values of the fields of ``cls`` (lists of numbers as tuples)."""
    values = {}
    for f in dataclasses.fields(cls):
        if f.name in exclude:
            continue
        value = getattr(namespace, f.name)
        values[f.name] = tuple(value) if isinstance(value, list) else value
    return values
