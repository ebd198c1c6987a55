"""Which seeded episodes an evaluation runs: a split's (:mod:`chain_env.splits`) or a seed's.

Every command that evaluates on seeded episodes (``nlink-eval policies``, ``nlink-train ppo``,
``nlink-train evaluate``, ``nlink-train sweep``) takes a split name and, optionally, an episode
count and a first seed, and resolves them here, once (:func:`resolve_episodes`):

* no seed: the split's episodes, ``reset(seed=first_seed + e)`` of the named split (by default
  ``test``), as many as given or the split's default (300 test, 100 validation episodes);
* a seed ``K``: episodes ``reset(seed=K + e)`` (the seed overrides the split's first seed; the
  count still defaults to the named split's). What they are is then read off the seeds
  (:func:`split_label`): the split that holds the whole range, else ``"custom"``.

Every output names the label and the first seed (a ``split`` column, a line of the Markdown).

>>> from chain_env.splits import TEST, VALIDATION
>>> resolve_episodes("test", None, None) == ("test", TEST.default_episodes, TEST.first_seed)
True
>>> resolve_episodes("test", 100, VALIDATION.first_seed).split
'validation'
"""

from __future__ import annotations

from typing import Literal, NamedTuple

from chain_env.kinematics import validate_count
from chain_env.splits import SPLIT_NAMES, SPLITS, split_of

__all__ = [
    "DEFAULT_SPLIT",
    "EpisodeRange",
    "SplitName",
    "resolve_episodes",
    "split_count",
    "split_label",
]

DEFAULT_SPLIT = "test"
"""The split every report evaluates on unless told otherwise."""
SplitName = Literal["validation", "test"]
"""The names of :data:`chain_env.splits.SPLITS` (a type for settings that name a split)."""


class EpisodeRange(NamedTuple):
    """Episodes ``reset(seed=seed + e)``, ``e < episodes``, and the split they lie in."""

    split: str
    """``"validation"``, ``"test"``, or ``"custom"`` (a range outside both, or across them)."""
    episodes: int
    seed: int
    """The first seed."""


def split_label(seed: int, episodes: int) -> str:
    """The split holding every seed ``seed .. seed + episodes - 1``, else ``"custom"``."""
    first = split_of(seed)
    return first if split_of(seed + max(episodes, 1) - 1) == first else "custom"


def split_count(split: object, episodes: int | None) -> int | None:
    """``episodes``, or where ``None`` the default count of the split named ``split``.

    A name that is no split leaves ``None`` (for the caller's own check to name it).
    """
    if episodes is None and isinstance(split, str) and split in SPLITS:
        return SPLITS[split].default_episodes
    return episodes


def resolve_episodes(
    split: str | None,
    episodes: int | None,
    seed: int | None,
    *,
    minimum: int = 1,
    maximum: int | None = None,
) -> EpisodeRange:
    """The episodes of ``split`` (default :data:`DEFAULT_SPLIT`), or of the seed given.

    Args:
        split: ``"validation"`` or ``"test"``; ``None`` for :data:`DEFAULT_SPLIT`.
        episodes: Episodes to run; ``None`` for the split's default.
        seed: First seed; ``None`` for the split's. A seed overrides the split's first seed;
            the label is then the split of the range (:func:`split_label`).
        minimum: Fewest episodes accepted (``0`` where 0 skips the evaluation).
        maximum: Most episodes accepted, or ``None``.

    Raises:
        ValueError: Naming the split (and the splits), the episodes or the seed.
    """
    name = DEFAULT_SPLIT if split is None else split
    if name not in SPLITS:
        raise ValueError(f"split must be one of {list(SPLIT_NAMES)}, got {name!r}")
    chosen = SPLITS[name]
    count = chosen.default_episodes if episodes is None else episodes
    count = validate_count("episodes", count, minimum=minimum, maximum=maximum)
    if seed is None:
        chosen.seeds(count)  # a count past the split's seeds raises, naming it
        return EpisodeRange(name, count, chosen.first_seed)
    first = validate_count("seed", seed, minimum=0)
    return EpisodeRange(split_label(first, count), count, first)
