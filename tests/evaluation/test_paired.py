"""``baselines.evaluation.paired`` and ``episode_split``: known answers on hand-made episodes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.evaluation import paired
from baselines.evaluation.episode_split import EpisodeRange, resolve_episodes, split_label
from baselines.evaluation.paired import (
    PAIRED_COLUMNS,
    capped_cycles,
    cycle_ratios,
    paired_from_rows,
    paired_stats,
)
from chain_env.splits import TEST, VALIDATION


def test_known_answer_median_ratio_share_won_tied_and_capped_p90() -> None:
    stats = paired_stats([1, 2, 3], [2, 2, 2])
    # ratios 0.5, 1, 1.5; won in the first only; tied in the second
    assert stats["median_ratio"] == 1.0
    assert stats["share_won"] == pytest.approx(1 / 3)
    assert stats["share_tied"] == pytest.approx(1 / 3)
    assert stats["cycles_p90_capped"] == pytest.approx(np.percentile([1, 2, 3], 90))
    assert set(stats) == set(PAIRED_COLUMNS)
    assert stats["median_ratio_ci_low"] <= 1.0 <= stats["median_ratio_ci_high"]
    assert 0.0 <= stats["share_won_ci_low"] <= 1 / 3 <= stats["share_won_ci_high"] <= 1.0


def test_unreached_episodes_count_at_the_cap_on_both_sides() -> None:
    cap = 100
    policy = capped_cycles([40, 100, 100, 7], [True, False, False, True], cap)
    ccd = capped_cycles([80, 100, 50, 100], [True, False, True, False], cap)
    assert policy.tolist() == [40, 100, 100, 7] and ccd.tolist() == [80, 100, 50, 100]
    stats = paired_stats(policy, ccd)
    # ratios 0.5, 1 (both unreached: a tie at the cap), 2, 0.07
    assert stats["median_ratio"] == pytest.approx((0.5 + 1.0) / 2)
    assert stats["share_won"] == 0.5 and stats["share_tied"] == 0.25
    # the p90 counts the unreached at the cap (the successes alone would give 40 - 3.3)
    assert stats["cycles_p90_capped"] == 100.0


def test_a_ratio_where_ccd_took_no_cycle() -> None:
    # Both start within the error limit: 0 / 0 is a ratio of 1 and a tie.
    assert cycle_ratios([0, 0, 4], [0, 2, 0]).tolist() == [1.0, 0.0, math.inf]
    stats = paired_stats([0, 0], [0, 0])
    assert stats["median_ratio"] == 1.0 and stats["share_won"] == 0.0
    assert stats["share_tied"] == 1.0


def test_ccd_against_itself_is_ratio_one_share_zero_with_point_intervals() -> None:
    cycles = [5, 80, 1000, 3, 3]
    stats = paired_stats(cycles, cycles)
    assert (stats["median_ratio"], stats["median_ratio_ci_low"], stats["median_ratio_ci_high"]) == (
        1.0,
        1.0,
        1.0,
    )
    assert (stats["share_won"], stats["share_won_ci_low"], stats["share_won_ci_high"]) == (
        0.0,
        0.0,
        0.0,
    )
    assert stats["share_tied"] == 1.0


def test_bootstrap_is_seeded_and_does_not_depend_on_the_chunking(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = np.random.default_rng(3)
    policy, ccd = rng.integers(1, 50, 40), rng.integers(1, 50, 40)
    first = paired_stats(policy, ccd)
    assert paired_stats(policy, ccd) == first
    monkeypatch.setattr(paired, "_CHUNK_VALUES", 7 * 40)  # 7 resamples a draw
    assert paired_stats(policy, ccd) == first
    ratios, won = cycle_ratios(policy, ccd), (policy < ccd).astype(float)
    draws = paired._bootstrap(ratios, won, 50, paired.PAIRED_SEED)
    others = paired._bootstrap(ratios, won, 50, paired.PAIRED_SEED + 1)
    assert not np.array_equal(draws[0], others[0])


def test_one_episode_gives_intervals_of_its_point() -> None:
    stats = paired_stats([3], [6])
    assert stats["median_ratio"] == stats["median_ratio_ci_low"] == 0.5
    assert stats["median_ratio_ci_high"] == 0.5
    assert stats["share_won"] == stats["share_won_ci_low"] == stats["share_won_ci_high"] == 1.0


def test_without_a_reference_only_the_capped_p90_is_given() -> None:
    stats = paired_stats(list(range(11)), None)
    assert stats["cycles_p90_capped"] == 9.0
    assert all(math.isnan(stats[c]) for c in PAIRED_COLUMNS if c != "cycles_p90_capped")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"reference": [1, 2]}, "same episodes"),
        ({"reference": [1, 2, 3], "resamples": 0}, "resamples"),
        ({"reference": [1, 2, 3], "resamples": True}, "resamples"),
        ({"reference": [1, 2, 3], "confidence": 1.0}, "confidence"),
    ],
)
def test_paired_stats_refuse_bad_values(kwargs: dict, match: str) -> None:
    reference = kwargs.pop("reference")
    with pytest.raises(ValueError, match=match):
        paired_stats([1, 2, 3], reference, **kwargs)


def _row(policy: str, episode: int, cycles: int, success: bool = True, seed0: int = 10) -> dict:
    return {
        "policy": policy,
        "episode": episode,
        "seed": seed0 + episode,
        "cycles": cycles,
        "success": success,
        "max_cycles": 100,
    }


def test_paired_from_rows_pairs_by_episode_and_refuses_other_episodes() -> None:
    rows = [_row("CCD", 1, 4), _row("CCD", 0, 10), _row("PPO", 0, 5), _row("PPO", 1, 9, False)]
    stats = paired_from_rows(rows)
    # PPO: 5 / 10 and 100 (unreached, at the cap) / 4
    assert stats["PPO"]["median_ratio"] == pytest.approx((0.5 + 25.0) / 2)
    assert stats["PPO"]["share_won"] == 0.5
    assert stats["CCD"]["median_ratio"] == 1.0 and stats["CCD"]["share_won"] == 0.0
    shifted = [*rows[:2], _row("PPO", 0, 5, seed0=11), _row("PPO", 1, 9, seed0=11)]
    with pytest.raises(ValueError, match="other episodes than CCD"):
        paired_from_rows(shifted)


def test_resolve_episodes_defaults_to_the_test_split() -> None:
    assert resolve_episodes(None, None, None) == EpisodeRange(
        "test", TEST.default_episodes, TEST.first_seed
    )
    assert resolve_episodes("validation", None, None) == EpisodeRange(
        "validation", VALIDATION.default_episodes, VALIDATION.first_seed
    )
    assert resolve_episodes("validation", 7, None).episodes == 7


def test_a_seed_overrides_the_split_and_is_labelled_by_its_range() -> None:
    assert resolve_episodes("test", 100, VALIDATION.first_seed).split == "validation"
    assert resolve_episodes("validation", 5, TEST.first_seed + 3).split == "test"
    assert resolve_episodes("test", 5, 0) == EpisodeRange("custom", 5, 0)
    # a range running out of the validation split is no split's
    assert split_label(TEST.first_seed - 2, 5) == "custom"
    assert split_label(VALIDATION.first_seed, 1) == "validation"
    # the count still defaults to the named split's
    assert resolve_episodes("test", None, 3).episodes == TEST.default_episodes


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (("train", None, None), "split must be one of"),
        (("test", 0, None), "episodes"),
        (("test", None, -1), "seed"),
        (("test", 10**6, None), "the test split has"),
    ],
)
def test_resolve_episodes_refuses_bad_values(args: tuple, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        resolve_episodes(*args)
