"""The learned policy's settings (``cyclic_shared.json``): :class:`LearnedSettings`, read strictly.

Every field is checked, in type and range, before anything is built from it: a settings file
is data a user may have edited or been sent, and what it says sizes torch's allocations, the
env's settings and the compiled forward pass. :func:`read_settings` refuses a file larger than
:data:`MAX_SETTINGS_BYTES` without reading it whole, JSON that is not strict (``NaN``,
``Infinity``, a key twice, nesting Python cannot parse) and every field that is not of its
exact type (no ``"10"`` for a number, no ``64.7`` or ``true`` for an integer) or out of its
range. Each refusal is a ``ValueError`` naming the file, the field and the value (cut short).

The bounds are this module's, each a constant with its reason: those of the env
(:mod:`chain_env.constants`: ``n_links``, the max step, the error limit), those of the network
(:data:`MAX_HIDDEN_LAYERS`, :data:`MAX_HIDDEN_SIZE`: ``nlink-train``'s own), and sizes that keep
what is copied from the file small (:data:`MAX_PROVENANCE_BYTES`: the provenance goes into
every ``learned.csv`` row).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from chain_env.arrays import short_repr
from chain_env.constants import (
    DEFAULT_ERROR_LIMIT,
    MAX_LINKS,
    MAX_STEP_DEG_LIMIT,
    MIN_RELATIVE_ERROR_LIMIT,
    MIN_STEP_DEG,
)
from chain_env.schedules import SCHEDULES

__all__ = [
    "ACTIVATIONS",
    "FEATURES_VERSION",
    "MAX_HIDDEN_LAYERS",
    "MAX_HIDDEN_SIZE",
    "MAX_PROVENANCE_BYTES",
    "MAX_PROVENANCE_DEPTH",
    "MAX_SETTINGS_BYTES",
    "MAX_STEPS",
    "LearnedSettings",
    "UnsupportedSettingsError",
    "read_settings",
]

FEATURES_VERSION = 1
"""Version of :func:`baselines.learned.cyclic_joint_features`; another version is refused."""
ACTIVATIONS = ("tanh", "relu")
"""The hidden activations the actor and its compiled forward pass know."""
MAX_HIDDEN_LAYERS = 16
"""Most hidden layers in ``net_arch`` (``nlink-train``'s bound)."""
MAX_HIDDEN_SIZE = 4096
"""Widest hidden layer (``nlink-train``'s bound): 16 layers of 4096 x 4096 float32 are 1 GiB."""
MAX_STEPS = 64
"""Most entries of ``max_step_deg`` (a policy trained or validated at that many steps)."""
MAX_SETTINGS_BYTES = 1 << 20
"""Largest settings file (the shipped one is about 7 KB); a larger one is refused unread."""
MAX_PROVENANCE_BYTES = 64 << 10
"""Largest ``provenance``, as compact JSON (it is copied into every ``learned.csv`` row)."""
MAX_PROVENANCE_DEPTH = 32
"""Deepest nesting of ``provenance`` (the shipped one nests 3 deep), so that writing it as JSON
(every ``learned.csv`` row, the report) never meets Python's recursion limit."""


class UnsupportedSettingsError(ValueError):
    """The learned policy was not made for these settings (names them and what it supports)."""


def _integer(name: str, value: Any, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{name} must be an integer in [{low}, {high}], got {short_repr(value)}")
    return value


def _number(name: str, value: Any, low: float, high: float, *, below: bool = False) -> float:
    """A real number (an int or a float, not a bool) in ``[low, high]`` (``[low, high)``)."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    number = float(value) if ok and abs(value) < 1e308 else math.inf
    inside = low <= number < high if below else low <= number <= high
    if not (ok and math.isfinite(number) and inside):
        bracket = ")" if below else "]"
        raise ValueError(
            f"{name} must be a finite number in [{low:g}, {high:g}{bracket}, "
            f"got {short_repr(value)}"
        )
    return number


def _sequence(name: str, value: Any, low: int, high: int) -> tuple[Any, ...]:
    if not isinstance(value, (list, tuple)) or not low <= len(value) <= high:
        raise ValueError(
            f"{name} must be a list of {low} to {high} entries, got {short_repr(value)}"
        )
    return tuple(value)


def _choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {short_repr(value)}")
    return value


def _check_nesting(value: Any) -> None:
    """Refuse a provenance too deep or with a key that is not a string, without recursion.

    Deeper than :data:`MAX_PROVENANCE_DEPTH` is refused; a key that is not a string would become
    one in JSON (so a resumed row's provenance would not equal the policy's).
    """
    todo = [(value, 1)]
    while todo:
        item, level = todo.pop()
        if isinstance(item, Mapping):
            keys = [key for key in item if not isinstance(key, str)]
            if keys:
                shown = short_repr(keys[0])
                raise ValueError(f"provenance has a key that is not a string: {shown}")
            children: Any = item.values()
        elif isinstance(item, (list, tuple)):
            children = item
        else:
            continue
        if level > MAX_PROVENANCE_DEPTH:
            raise ValueError(f"provenance nests deeper than {MAX_PROVENANCE_DEPTH} levels")
        todo.extend((child, level + 1) for child in children)


def _provenance(value: Any) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ValueError(f"provenance must be a JSON object, got {short_repr(value)}")
    _check_nesting(value)
    try:
        text = json.dumps(dict(value), sort_keys=True, allow_nan=False, separators=(",", ":"))
    except (TypeError, ValueError) as exc:  # a key or value JSON has not, NaN, inf
        raise ValueError(f"provenance is not plain JSON ({exc})") from None
    if len(text.encode("utf-8")) > MAX_PROVENANCE_BYTES:
        raise ValueError(
            f"provenance is {len(text.encode('utf-8'))} bytes of JSON, more than "
            f"{MAX_PROVENANCE_BYTES} (it is copied into every learned.csv row)"
        )
    return value


@dataclass(frozen=True)
class LearnedSettings:
    """What the shipped policy is and where it acts (the JSON beside its weights).

    Every field is checked on construction (:meth:`__post_init__`), so settings built in
    Python and settings read from a file (:meth:`from_json`) obey the same bounds.
    """

    action_mode: str = "cyclic"
    """The env's action mode (``"cyclic"``)."""
    schedule: str = "ccd"
    """The cyclic schedule it was trained with and acts in (one of :data:`SCHEDULES`)."""
    max_step_deg: tuple[float, ...] = (10.0,)
    """The max steps [deg] it supports: those it was trained or validated at."""
    min_links: int = 1
    """The shortest chain it supports."""
    max_links: int = 1000
    """The longest chain it supports (at most :data:`~chain_env.constants.MAX_LINKS`)."""
    error_limit: float = DEFAULT_ERROR_LIMIT
    """The error limit its features are scaled by (the benchmark's)."""
    net_arch: tuple[int, ...] = (64, 64)
    """Hidden layer sizes of the shared network."""
    activation: str = "tanh"
    """Its activation (one of :data:`ACTIVATIONS`)."""
    features_version: int = FEATURES_VERSION
    """:data:`FEATURES_VERSION` of the features it was trained on."""
    provenance: Mapping[str, Any] = field(default_factory=dict)
    """How it was made (training settings, seed, steps, evaluation); informative only, a JSON
    object of at most :data:`MAX_PROVENANCE_BYTES`."""

    def __post_init__(self) -> None:
        """Check every field (types exact, ranges), normalising the sequences to tuples.

        Raises:
            ValueError: Naming the first field that is out of its type or range, and its value.
        """
        version = self.features_version
        if isinstance(version, bool) or not isinstance(version, int) or version != FEATURES_VERSION:
            raise ValueError(
                f"features_version {short_repr(self.features_version)} is not this package's "
                f"{FEATURES_VERSION}"
            )
        if self.action_mode != "cyclic":
            raise ValueError(f"action_mode {short_repr(self.action_mode)} is not 'cyclic'")
        _choice("schedule", self.schedule, SCHEDULES)
        _choice("activation", self.activation, ACTIVATIONS)
        low = _integer("min_links", self.min_links, 1, MAX_LINKS)
        high = _integer("max_links", self.max_links, 1, MAX_LINKS)
        if low > high:
            raise ValueError(f"min_links {low} is above max_links {high}")
        arch = _sequence("net_arch", self.net_arch, 1, MAX_HIDDEN_LAYERS)
        for width in arch:
            _integer("net_arch entries", width, 1, MAX_HIDDEN_SIZE)
        steps = _sequence("max_step_deg", self.max_step_deg, 1, MAX_STEPS)
        steps = tuple(
            _number("max_step_deg entries", s, MIN_STEP_DEG, MAX_STEP_DEG_LIMIT) for s in steps
        )
        # Unit links: the env takes an error limit down to 1e-12 L at every supported n, and
        # one not below the shortest chain's length reaches every target.
        eps = _number(
            "error_limit", self.error_limit, MIN_RELATIVE_ERROR_LIMIT * high, low, below=True
        )
        _provenance(self.provenance)
        object.__setattr__(self, "net_arch", arch)
        object.__setattr__(self, "max_step_deg", steps)
        object.__setattr__(self, "error_limit", eps)

    @classmethod
    def from_json(cls, data: Any, source: str = "settings") -> LearnedSettings:
        """Settings from a parsed JSON object; unknown or ill-typed entries are refused.

        Raises:
            ValueError: Naming ``source``, then the entry that is unknown, of the wrong type
                or out of range, or of another features version, and its value.
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"{source}: expected a JSON object, got {type(data).__name__}")
        unknown = sorted(set(data) - set(cls.__dataclass_fields__))
        if unknown:
            raise ValueError(f"{source}: unknown entries {short_repr(unknown)}")
        try:
            return cls(**data)
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None

    def to_json(self) -> dict[str, Any]:
        """The JSON object of :meth:`from_json`."""
        data = asdict(self)
        data["max_step_deg"] = list(self.max_step_deg)
        data["net_arch"] = list(self.net_arch)
        data["provenance"] = dict(self.provenance)
        return data

    def check(self, n_links: int, max_step_deg: float, action_mode: str = "cyclic") -> None:
        """Refuse settings the policy was not made for.

        Raises:
            UnsupportedSettingsError: Naming the setting and what the policy supports.
        """
        if action_mode != self.action_mode:
            raise UnsupportedSettingsError(
                f"the learned policy acts in {self.action_mode!r} mode, "
                f"not {short_repr(action_mode)}"
            )
        if isinstance(n_links, bool) or not self.min_links <= int(n_links) <= self.max_links:
            raise UnsupportedSettingsError(
                f"the learned policy supports n_links {self.min_links}..{self.max_links}, "
                f"got {short_repr(n_links)}"
            )
        if not any(math.isclose(float(max_step_deg), v) for v in self.max_step_deg):
            shown = ", ".join(f"{v:g}" for v in self.max_step_deg)
            raise UnsupportedSettingsError(
                f"the learned policy supports max_step_deg {shown}, got {short_repr(max_step_deg)}"
            )


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    # json keeps the last of a key given twice; an edited file's first value would be lost.
    data: dict[str, Any] = {}
    for key, value in pairs:
        if key in data:
            raise ValueError(f"key {short_repr(key)} appears twice in one object")
        data[key] = value
    return data


def read_settings(path: str | Path) -> LearnedSettings:
    """The :class:`LearnedSettings` of the settings file ``path``, read strictly.

    The file is refused unread when it is larger than :data:`MAX_SETTINGS_BYTES`; it must be
    UTF-8 JSON without ``NaN``/``Infinity`` or a key twice in one object, and nesting no deeper
    than Python's parser takes.

    Raises:
        ValueError: Naming the file: it cannot be read, is too large, is not strict JSON, or a
            field is unknown, of the wrong type or out of range (naming the field and value).
    """
    shown = repr(str(path))
    try:
        with open(path, "rb") as handle:
            size = os.fstat(handle.fileno()).st_size
            # A bounded read as well as the size: a file may grow, or stat may not know.
            raw = b"" if size > MAX_SETTINGS_BYTES else handle.read(MAX_SETTINGS_BYTES + 1)
    except OSError as exc:
        raise ValueError(f"cannot read the learned policy file {shown}: {exc}") from None
    if size > MAX_SETTINGS_BYTES or len(raw) > MAX_SETTINGS_BYTES:
        raise ValueError(
            f"{shown} is larger than {MAX_SETTINGS_BYTES} bytes ({max(size, len(raw))}): "
            "not a learned policy's settings"
        )
    try:
        data = json.loads(
            raw.decode("utf-8"), parse_constant=_no_constant, object_pairs_hook=_no_duplicates
        )
    except RecursionError:
        raise ValueError(f"{shown} is not readable JSON: it nests too deep") from None
    except (UnicodeDecodeError, ValueError) as exc:  # JSONDecodeError is a ValueError
        raise ValueError(f"{shown} is not readable JSON: {str(exc)[:200]}") from None
    return LearnedSettings.from_json(data, source=shown)
