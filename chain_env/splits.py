"""The benchmark's episode splits: which seeded episodes choose a policy and which judge it.

An episode of the benchmark is ``reset(seed=s)`` of an env (its random reachable target, and
its start if random), so a split is a range of seeds (``docs/semantics.md``, "Evaluation
protocol"):

* ``validation`` (:data:`VALIDATION`): seeds ``12345 + e``. Everything that *chooses* uses it:
  a training run's learning curve and early stopping, picking hyperparameters or a run in a
  sweep, choosing which weights to ship. Its first seed is the one every evaluation used
  before the protocol existed, so the choices made then were made on validation episodes.
* ``test`` (:data:`TEST`): seeds ``500000 + e``, never used to choose anything. Every number
  the project reports (README, a run's ``eval.csv`` and ``eval.md``, a sweep's ``runs.csv``
  and leaderboard, ``nlink-eval policies``, the report) comes from it;
  :data:`TEST_EPISODES` episodes per cell by default, as fewer move a median (CCD's own median
  at ``n = 20`` moves from 247 to 334 between two sets of 100 episodes).

The two ranges are :data:`SPLIT_SIZE` seeds wide and do not overlap. Training envs draw their
episodes from generators seeded by the run's seed (``reset(seed=seed + k)`` once, then the
generator's stream), not from these seeds' first draws.

>>> from chain_env.splits import split_seeds
>>> split_seeds("test", 3)
[500000, 500001, 500002]
>>> split_of(12345 + 99)
'validation'
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "SPLITS",
    "SPLIT_NAMES",
    "SPLIT_SIZE",
    "TEST",
    "TEST_EPISODES",
    "VALIDATION",
    "VALIDATION_EPISODES",
    "Split",
    "split_of",
    "split_seeds",
]

SPLIT_SIZE = 100_000
"""Seeds in each split: episodes ``e`` in ``[0, SPLIT_SIZE)``."""
TEST_EPISODES = 300
"""Default episodes per cell on the test split (the headline rows' minimum)."""
VALIDATION_EPISODES = 100
"""Default episodes per cell on the validation split (a learning curve's point, a choice)."""


@dataclass(frozen=True)
class Split:
    """A named range of episode seeds.

    Attributes:
        name: ``"validation"`` or ``"test"``.
        first_seed: Episode ``e`` of the split is ``reset(seed=first_seed + e)``.
        default_episodes: Episodes per cell when a command is not told how many.
    """

    name: str
    first_seed: int
    default_episodes: int

    def seeds(self, episodes: int, offset: int = 0) -> list[int]:
        """The seeds of episodes ``offset .. offset + episodes - 1``.

        Raises:
            ValueError: If ``episodes`` or ``offset`` is not a non-negative integer or the
                episodes run past the split's :data:`SPLIT_SIZE` seeds.
        """
        for label, value in (("episodes", episodes), ("offset", offset)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{label} must be a non-negative integer, got {value!r}")
        if offset + episodes > SPLIT_SIZE:
            raise ValueError(
                f"the {self.name} split has {SPLIT_SIZE} episodes, "
                f"got offset {offset} + episodes {episodes}"
            )
        return [self.first_seed + offset + e for e in range(episodes)]

    def __contains__(self, seed: object) -> bool:
        return isinstance(seed, int) and self.first_seed <= seed < self.first_seed + SPLIT_SIZE


VALIDATION = Split("validation", 12345, VALIDATION_EPISODES)
TEST = Split("test", 500_000, TEST_EPISODES)
SPLITS: dict[str, Split] = {split.name: split for split in (VALIDATION, TEST)}
"""The splits by name."""
SPLIT_NAMES: tuple[str, ...] = tuple(SPLITS)


def split_seeds(name: str, episodes: int | None = None) -> list[int]:
    """The seeds of the first ``episodes`` episodes of split ``name`` (its default if ``None``).

    Raises:
        ValueError: If ``name`` is not a split (naming the splits) or ``episodes`` is invalid.
    """
    if name not in SPLITS:
        raise ValueError(f"split must be one of {list(SPLIT_NAMES)}, got {name!r}")
    split = SPLITS[name]
    return split.seeds(split.default_episodes if episodes is None else episodes)


def split_of(seed: int) -> str:
    """The split a seed belongs to, or ``"custom"`` for a seed outside both."""
    for split in SPLITS.values():
        if seed in split:
            return split.name
    return "custom"
