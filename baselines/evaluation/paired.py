"""Paired statistics of a policy against CCD on the same episodes (the one implementation).

Two policies run on the same seeded episodes (the same targets and starts) give a pair of cycle
counts per episode; an episode a policy did not reach counts at the cap (:func:`capped_cycles`).
Per policy, against the reference's (CCD's) counts of the same episodes (:func:`paired_stats`):

* ``median_ratio``: the median over the episodes of ``cycles_policy / cycles_ccd``
  (:func:`cycle_ratios`: ``0 / 0`` is 1, the start already within the error limit for both;
  ``c / 0`` with ``c > 0`` is ``inf``, which the same episodes cannot give, as both start in
  the same place);
* ``share_won``: the fraction of episodes where the policy needs strictly fewer cycles;
  ``share_tied``: where it needs as many (two unreached episodes tie at the cap);
* ``cycles_p90_capped``: the 90th percentile of the policy's own cycles over every episode,
  unreached ones at the cap (``cycles_p90`` of the summaries is over the successes only);
* 95 % percentile-bootstrap confidence intervals of the median ratio and the share won: the
  episodes resampled with replacement, pairs kept together, :data:`PAIRED_RESAMPLES`
  resamples drawn by ``numpy.random.default_rng(PAIRED_SEED)`` (the same draws for both
  statistics and for every policy of a given episode count: reproducible, numpy only).

CCD against itself gives ratio 1 and share won 0 (intervals of one point). Without a CCD row
(joints mode has none) the paired columns are ``nan``; ``cycles_p90_capped`` is still given.
``nlink-eval policies`` (:mod:`baselines.evaluation.policy_eval`), ``nlink-train``'s
``eval.csv`` (:mod:`train.evaluate`) and, through it, the sweep's ``runs.csv`` and leaderboard
all take their paired numbers from here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "CONFIDENCE",
    "NOTE",
    "PAIRED_COLUMNS",
    "PAIRED_HEADERS",
    "PAIRED_RESAMPLES",
    "PAIRED_SEED",
    "REFERENCE",
    "capped_cycles",
    "cycle_ratios",
    "paired_by_policy",
    "paired_cells",
    "paired_from_rows",
    "paired_stats",
]

REFERENCE = "CCD"
"""The ``policy`` whose episodes every other policy is paired with."""
PAIRED_RESAMPLES = 2000
"""Bootstrap resamples of each interval."""
PAIRED_SEED = 20
"""Seed of the bootstrap's ``numpy.random.default_rng`` (issue 20)."""
CONFIDENCE = 0.95
"""Coverage of the percentile intervals."""

PAIRED_COLUMNS: tuple[str, ...] = (
    "median_ratio",
    "median_ratio_ci_low",
    "median_ratio_ci_high",
    "share_won",
    "share_won_ci_low",
    "share_won_ci_high",
    "share_tied",
    "cycles_p90_capped",
)
"""The keys :func:`paired_stats` adds to a policy's summary."""

PAIRED_HEADERS: tuple[str, ...] = (
    f"median cycle ratio to {REFERENCE} [95 % CI]",
    f"episodes won vs {REFERENCE} [95 % CI]",
    "tied",
    "p90 cycles (all, unreached at the cap)",
)
"""The Markdown headers of :func:`paired_cells`."""
NOTE = (
    f"Paired with {REFERENCE} on the same episodes (unreached episodes at the cap, both "
    f"sides): the median over the episodes of cycles / {REFERENCE}'s cycles (0 / 0 = 1), the "
    f"share of episodes needing strictly fewer cycles than {REFERENCE}, the share needing as "
    f"many; {100 * CONFIDENCE:.0f} % percentile-bootstrap intervals over the episodes "
    f"({PAIRED_RESAMPLES} paired resamples, numpy default_rng seed {PAIRED_SEED})."
)
"""What the paired columns of a Markdown table mean (``policies.md``, ``eval.md``)."""

# Resampled values held at once (resamples x episodes), so that memory stays bounded.
_CHUNK_VALUES = 4_000_000


def capped_cycles(cycles: Any, success: Any, cap: Any) -> np.ndarray:
    """Cycles per episode with every unreached episode counted at its cap (float64)."""
    counts = np.asarray(cycles, dtype=np.float64)
    return np.where(np.asarray(success, dtype=bool), counts, np.asarray(cap, dtype=np.float64))


def cycle_ratios(policy: Any, reference: Any) -> np.ndarray:
    """``policy / reference`` per episode; ``0 / 0`` is 1, ``c / 0`` (``c > 0``) is ``inf``."""
    mine = np.asarray(policy, dtype=np.float64)
    theirs = np.asarray(reference, dtype=np.float64)
    safe = np.where(theirs > 0, theirs, 1.0)
    ratios = np.where(theirs > 0, mine / safe, np.where(mine > 0, math.inf, 1.0))
    return ratios


def _percentile(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) if values.size else math.nan


def paired_stats(
    policy: Sequence[float] | np.ndarray,
    reference: Sequence[float] | np.ndarray | None,
    *,
    resamples: int = PAIRED_RESAMPLES,
    seed: int = PAIRED_SEED,
    confidence: float = CONFIDENCE,
) -> dict[str, float]:
    """The :data:`PAIRED_COLUMNS` of one policy's capped cycles against the reference's.

    Args:
        policy: The policy's cycles per episode, unreached at the cap (:func:`capped_cycles`).
        reference: CCD's of the same episodes, in the same order; ``None``: no reference (the
            paired columns are ``nan``).
        resamples: Bootstrap resamples, >= 1.
        seed: Seed of the bootstrap's generator.
        confidence: Coverage of the intervals, in (0, 1).

    Raises:
        ValueError: If the two hold different numbers of episodes, or on bad ``resamples`` or
            ``confidence``.
    """
    if isinstance(resamples, bool) or not isinstance(resamples, int) or resamples < 1:
        raise ValueError(f"resamples must be an integer >= 1, got {resamples!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    mine = np.asarray(policy, dtype=np.float64).reshape(-1)
    out = dict.fromkeys(PAIRED_COLUMNS, math.nan)
    out["cycles_p90_capped"] = _percentile(mine, 90)
    if reference is None or mine.size == 0:
        return out
    theirs = np.asarray(reference, dtype=np.float64).reshape(-1)
    if theirs.shape != mine.shape:
        raise ValueError(
            f"paired statistics take the same episodes: {mine.size} of the policy, "
            f"{theirs.size} of {REFERENCE}"
        )
    ratios = cycle_ratios(mine, theirs)
    won = (mine < theirs).astype(np.float64)
    medians, shares = _bootstrap(ratios, won, resamples, seed)
    tail = 100.0 * (1.0 - confidence) / 2.0
    out.update(
        median_ratio=float(np.median(ratios)),
        median_ratio_ci_low=_percentile(medians, tail),
        median_ratio_ci_high=_percentile(medians, 100.0 - tail),
        share_won=float(won.mean()),
        share_won_ci_low=_percentile(shares, tail),
        share_won_ci_high=_percentile(shares, 100.0 - tail),
        share_tied=float(np.mean(mine == theirs)),
    )
    return out


def _bootstrap(
    ratios: np.ndarray, won: np.ndarray, resamples: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """The median ratio and the share won of each resample (pairs resampled together)."""
    rng = np.random.default_rng(seed)
    episodes = ratios.size
    medians = np.empty(resamples)
    shares = np.empty(resamples)
    step = max(1, _CHUNK_VALUES // episodes)
    for start in range(0, resamples, step):
        count = min(step, resamples - start)
        index = rng.integers(0, episodes, size=(count, episodes))
        medians[start : start + count] = np.median(ratios[index], axis=1)
        shares[start : start + count] = won[index].mean(axis=1)
    return medians, shares


def paired_by_policy(
    capped: Mapping[str, Sequence[float] | np.ndarray], reference: str = REFERENCE
) -> dict[str, dict[str, float]]:
    """:func:`paired_stats` of every policy of ``capped`` against ``capped[reference]``.

    Args:
        capped: Each policy's capped cycles, every one over the same episodes in the same
            order.
        reference: The policy paired with (absent: the paired columns are ``nan``).
    """
    theirs = capped.get(reference)
    return {name: paired_stats(cycles, theirs) for name, cycles in capped.items()}


def paired_from_rows(
    rows: Sequence[Mapping[str, Any]], reference: str = REFERENCE
) -> dict[str, dict[str, float]]:
    """:func:`paired_by_policy` of episode rows (``policy``, ``episode``, ``seed``, ...).

    Each policy's rows are put in episode order and paired with the reference's of the same
    seeds.

    Raises:
        ValueError: If a policy's episodes are not the reference's (other seeds).
    """
    by_policy: dict[str, list[Mapping[str, Any]]] = {}
    for row in rows:
        by_policy.setdefault(str(row["policy"]), []).append(row)
    capped: dict[str, np.ndarray] = {}
    seeds: dict[str, list[int]] = {}
    for name, mine in by_policy.items():
        mine = sorted(mine, key=lambda r: int(r["episode"]))
        seeds[name] = [int(r["seed"]) for r in mine]
        cycles, success, caps = ([r[k] for r in mine] for k in ("cycles", "success", "max_cycles"))
        capped[name] = capped_cycles(cycles, success, caps)
    if reference in seeds:
        for name, own in seeds.items():
            if own != seeds[reference]:
                raise ValueError(
                    f"policy {name!r} ran other episodes than {reference} (seeds "
                    f"{own[:3]}... against {seeds[reference][:3]}...): paired statistics need "
                    "the same episodes"
                )
    return paired_by_policy(capped, reference)


def _show(value: float, percent: bool) -> str:
    if not math.isfinite(value):
        return "inf" if value == math.inf else "-"
    return f"{100 * value:.0f} %" if percent else f"{value:.3g}"


def paired_cells(row: Mapping[str, Any]) -> tuple[str, str, str, str]:
    """A summary's paired columns as Markdown cells (:data:`PAIRED_HEADERS`)."""

    def interval(name: str, percent: bool) -> str:
        point = float(row[name])
        if math.isnan(point):
            return "-"
        low, high = (_show(float(row[f"{name}_ci_{end}"]), percent) for end in ("low", "high"))
        return f"{_show(point, percent)} [{low}, {high}]"

    p90 = float(row["cycles_p90_capped"])
    return (
        interval("median_ratio", False),
        interval("share_won", True),
        _show(float(row["share_tied"]), True),
        "-" if math.isnan(p90) else f"{p90:.0f}",
    )
