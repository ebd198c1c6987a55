"""The command line of :class:`train.config.Args`: its flags, parsing, and a run's saved args.

Flag spellings: booleans ``--normalize`` / ``--no-normalize``; choices by value
(``--action-mode cyclic``); ``--net-arch 64 64``; optional numbers and choices take a value or
``none`` (any case, ``--target-kl none``: ``none`` is also what "the algorithm's default" or
"the env id's" is spelled); ``--out`` (or ``--out-dir``) for ``out_dir`` and ``--episodes`` (or
``--eval-episodes``) for ``eval_episodes``, the spellings ``nlink-eval`` and ``nlink-train
sweep`` use; ``--no-progress`` hides the progress (no setting of the run).

:func:`build_parser` builds the argparse command line from the dataclass
(:mod:`train.dataclass_flags`: the field docstrings are the ``--help`` text; without the
sources, as in a zip import, the flags still work, only the help text is missing).
:func:`read_run_args` reads a run's ``config.json`` back.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from train.config import CONFIG_FILE, Args, ArgsError
from train.dataclass_flags import FlagParser, add_field_flags, field_values, flag_names
from train.dataclass_flags import flag_of as field_flag

__all__ = [
    "DESCRIPTION",
    "FLAG_ALIASES",
    "NO_PROGRESS",
    "add_args_flags",
    "args_from",
    "build_parser",
    "flag_of",
    "parse_args",
    "read_run_args",
    "split_progress",
]

DESCRIPTION = (
    "Train an SB3 algorithm (PPO, A2C, SAC, TD3) on an NLinkChain id and evaluate it against CCD "
    "and iCCD. Progress shows on stderr: a bar when stderr is a terminal, else a line per tenth "
    "of the training and one per evaluation; --no-progress hides it."
)
NO_PROGRESS = "--no-progress"
"""The flag that hides a command's progress (not an :class:`Args` field: how a command shows
its work is no setting of the run, so ``config.json`` does not record it)."""

FLAG_ALIASES: dict[str, tuple[str, ...]] = {
    "out_dir": ("--out", "--out-dir"),
    "eval_episodes": ("--episodes", "--eval-episodes"),
    "eval_split": ("--split", "--eval-split"),
}
"""Fields whose flags are not (only) their names: ``--out``, ``--episodes`` and ``--split`` as in
the other commands, the field's own spelling kept as an alias."""


def flag_of(field: str) -> str:
    """The command-line flag of an :class:`Args` field: ``n_links`` -> ``--n-links``.

    A field of :data:`FLAG_ALIASES` has the first of its flags (``out_dir`` -> ``--out``).
    """
    return FLAG_ALIASES.get(field, (field_flag(field),))[0]


def split_progress(argv: Sequence[str] | None = None) -> tuple[list[str], bool]:
    """``argv`` (default ``sys.argv[1:]``) without :data:`NO_PROGRESS`, and whether it was absent.

    Returns:
        The other arguments, for :func:`parse_args`, and ``True`` unless ``--no-progress``
        was given (progress shown).
    """
    tokens = list(sys.argv[1:] if argv is None else argv)
    rest = [token for token in tokens if token != NO_PROGRESS]
    return rest, len(rest) == len(tokens)


def add_args_flags(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup, exclude: Sequence[str] = ()
) -> None:
    """Add the flags of the :class:`Args` fields but ``exclude`` to ``parser`` (or a group)."""
    add_field_flags(
        parser, Args, aliases=FLAG_ALIASES, metavars={"out_dir": "DIR"}, exclude=exclude
    )


def build_parser(prog: str = "nlink-train run", algo: str | None = None) -> argparse.ArgumentParser:
    """The command line of ``nlink-train run``: a flag per :class:`Args` field, ``--no-progress``.

    ``algo`` given (``nlink-train ppo``): no ``--algo`` flag, the algorithm is that one.
    ``--help`` lists every flag with its field's docstring and its default.
    """
    description = DESCRIPTION
    if algo is not None:
        description = description.replace("an SB3 algorithm (PPO, A2C, SAC, TD3)", algo.upper())
    parser = FlagParser(prog=prog, description=description)
    add_args_flags(parser, exclude=("algo",) if algo is not None else ())
    parser.add_argument(
        NO_PROGRESS,
        action="store_true",
        help="Hide the progress on stderr. (default: shown: a bar on a terminal, else lines)",
    )
    return parser


def args_from(
    parser: argparse.ArgumentParser,
    namespace: argparse.Namespace,
    exclude: Sequence[str] = (),
    **fixed: Any,
) -> Args:
    """The :class:`Args` of parsed flags (``fixed`` sets the ``exclude`` fields), validated.

    A value :meth:`Args.validate` refuses exits with status 2 and one line on stderr,
    ``prog: error: argument --flag: ...``, naming the flag of the field at fault.
    """
    values = {**field_values(namespace, Args, exclude), **fixed}
    try:
        return Args(**values)
    except ArgsError as exc:
        flag = flag_names(parser, exc.field) or flag_of(exc.field)
        parser.error(f"argument {flag}: {exc}")


def parse_args(
    argv: Sequence[str] | None = None, prog: str = "nlink-train run", algo: str | None = None
) -> Args:
    """Parse ``argv`` (default ``sys.argv[1:]``) into :class:`Args` (:func:`build_parser`).

    ``algo`` given, the command has no ``--algo`` flag and trains that algorithm.

    ``--no-progress`` is accepted and left out (:func:`split_progress` tells whether it was
    given). A bad flag or value exits with status 2 and one line on stderr naming its flag:
    ``prog: error: argument --n-links: expected an integer, got 'two'``, or, where
    :meth:`Args.validate` refuses the parsed value, ``prog: error: argument --num-envs:
    num_envs must be an integer in [1, 65536], got 0``.
    """
    parser = build_parser(prog, algo)
    namespace = parser.parse_args(None if argv is None else list(argv))
    if algo is None:
        return args_from(parser, namespace)
    return args_from(parser, namespace, exclude=("algo",), algo=algo)


def read_run_args(run_dir: str | Path) -> Args:
    """The :class:`Args` of a saved run, from its ``config.json``.

    Raises:
        ValueError: If ``run_dir`` holds no ``config.json`` or it does not hold valid args.
    """
    path = Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        raise ValueError(f"no {CONFIG_FILE} in {str(run_dir)!r}: not a run directory")
    try:
        saved = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read {str(path)!r}: {exc}") from exc
    if not isinstance(saved, dict) or not isinstance(saved.get("args"), dict):
        raise ValueError(f"{str(path)!r} holds no 'args' object: not a run's config")
    return Args.from_json(saved["args"])
