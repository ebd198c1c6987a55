"""``ChainConfig``: the one validated, frozen description of a chain task's fixed settings.

Every environment (:class:`~chain_env.envs.nlink_chain.NLinkChainEnv`, its goal variant and
the vector env) and :func:`baselines.solve` build one from their keyword arguments, or take one
ready-made, so the settings are declared, defaulted and validated in this one place.

>>> config = ChainConfig(n_links=5, max_step_deg=10, action_mode="cyclic")
>>> config.cycle_cap, config.total_length, round(config.max_step, 6)
(50000, 5.0, 0.174533)
>>> config.replace(n_links=20).cycle_cap  # the default cap follows n
200000
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from chain_env import task
from chain_env.arrays import real_array
from chain_env.constants import (
    DEFAULT_ERROR_LIMIT,
    DEFAULT_MAX_STEP_DEG,
    MAX_CYCLE_CAP,
    MAX_CYCLES_PER_LINK,
    MAX_STEP_DEG_LIMIT,
    MIN_RELATIVE_ERROR_LIMIT,
    MIN_STEP_DEG,
)
from chain_env.kinematics import (
    FloatArray,
    validate_count,
    validate_link_lengths,
    validate_positive,
)
from chain_env.reward import reward_code
from chain_env.schedules import validate_schedule

__all__ = [
    "ACTION_MODES",
    "ChainConfig",
    "UnknownSettingError",
    "settings_names",
]

ACTION_MODES: tuple[str, ...] = ("joints", "cyclic")


@dataclass(frozen=True)
class ChainConfig:
    """The fixed settings of a chain task, validated on construction.

    A bad value raises ``ValueError`` naming it; a legal but suspicious one warns
    (``max_step_deg > 180``, ``error_limit >= L``, a ``schedule`` other than ``"ccd"`` in joints
    mode). Fields hold what was given, normalised (``link_lengths`` as a tuple of floats or
    ``None``, ``target`` as a name or an ``(x, y)`` tuple), so that :meth:`replace` re-derives
    everything; the derived values are properties.

    Every number is bounded to what the float64 / int64 arithmetic carries
    (:mod:`chain_env.constants`; ``docs/decisions.md``, "Numeric bounds").

    Attributes:
        n_links: Number of links (and joints), in ``[1, MAX_LINKS]`` (100 000).
        link_lengths: ``None`` for unit links, one length for all, or ``n_links`` lengths, each
            in ``[1e-9, 1e9]``.
        max_step_deg: Largest joint change per step (cycle) [deg], in ``[1e-9, 360]``.
        error_limit: Success radius ``eps``: reached means ``error < error_limit``;
            ``>= 1e-12 L``.
        max_cycles: Cycle cap of an episode or solve, in ``[1, 10**12]``; ``None`` for
            ``10000 n`` (the paper's).
        target: ``"point1"``, ``"point2"``, ``"point3"`` (the paper's), ``"random"`` or a
            reachable ``(x, y)`` (environments only).
        start: ``"straight"`` (``q = 0``) or ``"random"`` (environments only).
        action_mode: ``"joints"`` or ``"cyclic"`` (environments only).
        schedule: Joint order of cyclic mode, ``"ccd"`` or ``"iccd"``.
        reward_type: ``"log"``, ``"dense"`` or ``"sparse"`` (:mod:`chain_env.reward`).
    """

    n_links: int = 10
    link_lengths: tuple[float, ...] | float | None = None
    max_step_deg: float = DEFAULT_MAX_STEP_DEG
    error_limit: float = DEFAULT_ERROR_LIMIT
    max_cycles: int | None = None
    target: str | tuple[float, float] = "random"
    start: str = "straight"
    action_mode: str = "joints"
    schedule: str = "ccd"
    reward_type: str = "log"

    def __post_init__(self) -> None:
        given_lengths = self.link_lengths
        if not isinstance(given_lengths, (type(None), bool, str, bytes, int, float)):
            real_array(given_lengths, "link_lengths")  # complex, strings in a list, ...: refused
        lengths = validate_link_lengths(self.n_links, given_lengths)
        if self.link_lengths is None:
            given: tuple[float, ...] | float | None = None
        elif np.ndim(self.link_lengths) == 0:
            given = float(lengths[0])  # one length for all: stays one under replace(n_links=)
        else:
            given = tuple(float(x) for x in lengths)
        self._set("n_links", int(self.n_links))
        self._set("link_lengths", given)
        step_deg = validate_positive(
            "max_step_deg", self.max_step_deg, MIN_STEP_DEG, MAX_STEP_DEG_LIMIT
        )
        self._set("max_step_deg", step_deg)
        total = float(lengths.sum())
        eps = validate_positive("error_limit", self.error_limit, MIN_RELATIVE_ERROR_LIMIT * total)
        self._set("error_limit", eps)
        if self.max_cycles is not None:
            cap = validate_count("max_cycles", self.max_cycles, maximum=MAX_CYCLE_CAP)
            self._set("max_cycles", cap)
        lengths.setflags(write=False)
        self._set("_lengths", lengths)
        self._set("_fixed_target", self._resolve_target(lengths))
        if not isinstance(self.start, str) or self.start not in task.START_NAMES:
            raise ValueError(f"start must be one of {task.START_NAMES}, got {self.start!r}")
        if not isinstance(self.action_mode, str) or self.action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {self.action_mode!r}")
        self._set("schedule", validate_schedule(self.schedule))
        reward_code(self.reward_type)  # raises ValueError naming a bad reward_type
        if step_deg > 180.0:
            warnings.warn(
                f"max_step_deg={step_deg!r} exceeds 180: a joint can then overshoot a half "
                "turn in one step",
                stacklevel=_caller_level(),
            )
        if eps >= total:
            warnings.warn(
                f"error_limit={eps!r} is not below the total length {total:g}: "
                "almost every target counts as reached",
                stacklevel=_caller_level(),
            )
        if self.action_mode == "joints" and self.schedule != "ccd":
            warnings.warn(
                f"schedule={self.schedule!r} has no effect with action_mode='joints'",
                stacklevel=_caller_level(),
            )

    @classmethod
    def from_settings(cls, config: ChainConfig | None = None, **settings: Any) -> ChainConfig:
        """``config`` with ``settings`` replaced, or a new config from ``settings`` alone.

        This is how the environments read their keyword arguments: ``gymnasium.make(id,
        n_links=5)`` and ``gymnasium.make(id, config=ChainConfig(n_links=5))`` are the same.

        Raises:
            UnknownSettingError: On an unknown setting name (a ``TypeError``, as Python's own
                for an unexpected keyword argument, and a ``ValueError``).
            ValueError: On a ``config`` that is not a :class:`ChainConfig`, or any invalid
                value.
        """
        unknown = sorted(set(settings) - set(settings_names()))
        if unknown:
            more = f" (and {', '.join(map(repr, unknown[1:]))})" if unknown[1:] else ""
            raise UnknownSettingError(
                f"{cls.__name__}.__init__() got an unexpected keyword argument {unknown[0]!r}"
                f"{more}; the settings are {list(settings_names())}"
            )
        if config is None:
            return cls(**settings)
        if not isinstance(config, ChainConfig):
            raise ValueError(f"config must be a ChainConfig or None, got {config!r}")
        return config.replace(**settings) if settings else config

    def replace(self, **changes: Any) -> ChainConfig:
        """A copy with ``changes`` applied and validated again (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    def as_kwargs(self) -> dict[str, Any]:
        """The fields as keyword arguments of ``gymnasium.make`` (JSON-friendly values)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    # --- derived values ---------------------------------------------------------------------

    @property
    def lengths(self) -> FloatArray:
        """Link lengths, shape ``(n,)`` float64, read-only."""
        return self._lengths  # type: ignore[attr-defined,no-any-return]

    @property
    def total_length(self) -> float:
        """``L``, the sum of the link lengths."""
        return float(self._lengths.sum())  # type: ignore[attr-defined]

    @property
    def max_step(self) -> float:
        """Largest joint change per step [rad]."""
        return math.radians(self.max_step_deg)

    @property
    def cycle_cap(self) -> int:
        """``max_cycles``, or the paper's ``10000 n`` where it is ``None``."""
        return MAX_CYCLES_PER_LINK * self.n_links if self.max_cycles is None else self.max_cycles

    @property
    def cyclic(self) -> bool:
        """Cyclic action mode (one joint per step)."""
        return self.action_mode == "cyclic"

    @property
    def fixed_target(self) -> FloatArray | None:
        """The target of every episode (a copy), or ``None`` for ``"random"``."""
        fixed = self._fixed_target  # type: ignore[attr-defined]
        return None if fixed is None else fixed.copy()

    @property
    def random_start(self) -> bool:
        """Whether each episode starts from uniform random angles."""
        return self.start == "random"

    @property
    def reward_code(self) -> int:
        """The compiled reward's code of ``reward_type`` (:func:`chain_env.reward.reward_code`)."""
        return reward_code(self.reward_type)

    # --- helpers ------------------------------------------------------------------------------

    def _set(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)

    def _resolve_target(self, lengths: FloatArray) -> FloatArray | None:
        target = self.target
        if isinstance(target, str):
            if target not in task.TARGET_NAMES:
                raise ValueError(
                    f"target must be one of {task.TARGET_NAMES} or (x, y), got {target!r}"
                )
            return None if target == "random" else task.paper_point(int(target[-1]), lengths)
        point = task.check_reachable(target, lengths, name="target")
        self._set("target", (float(point[0]), float(point[1])))
        return point


def settings_names() -> tuple[str, ...]:
    """The names of :class:`ChainConfig`'s fields, in order."""
    return tuple(f.name for f in dataclasses.fields(ChainConfig))


class UnknownSettingError(TypeError, ValueError):
    """A setting name that :class:`ChainConfig` does not have, worded as Python words it.

    A ``TypeError`` because that is what an unexpected keyword argument is, and what clients
    that probe a constructor catch (TorchRL's ``GymEnv`` passes ``frameskip=`` and drops it on
    a TypeError saying "unexpected keyword argument 'frameskip'"); a ``ValueError`` as well, so
    that the refusals of bad settings that catch ``ValueError`` (the command lines' exit 2)
    still catch it.
    """


def _caller_level() -> int:
    """``stacklevel`` of the user's call: the first frame outside the project and its builders."""
    import sys

    frame = sys._getframe(1)
    level = 1
    while frame is not None and frame.f_globals.get("__name__", "").startswith(
        ("chain_env", "dataclasses", "gymnasium", "baselines")
    ):
        frame = frame.f_back  # type: ignore[assignment]
        level += 1
    return level
