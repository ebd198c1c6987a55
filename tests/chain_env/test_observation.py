"""The observation layout: known offsets, sizes, bounds, the inverse of the size, validation."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

from chain_env import observation, task
from chain_env.observation import ObservationLayout

NAMES = ("cos", "sin", "end", "target", "offset", "fine", "next_joint", "ccd_angle")


def _slices(layout: ObservationLayout) -> dict[str, tuple[int, int]]:
    return {name: (getattr(layout, name).start, getattr(layout, name).stop) for name in NAMES}


def test_known_offsets_at_three_joints_in_joints_mode() -> None:
    layout = ObservationLayout(3, cyclic=False)
    assert _slices(layout) == {
        "cos": (0, 3),
        "sin": (3, 6),
        "end": (6, 8),
        "target": (8, 10),
        "offset": (10, 12),
        "fine": (12, 14),
        "next_joint": (14, 14),
        "ccd_angle": (14, 14),
    }
    assert layout.size == 14 and layout.task_start == 6


def test_known_offsets_at_three_joints_in_cyclic_mode() -> None:
    layout = ObservationLayout(3, cyclic=True)
    assert _slices(layout) == {
        "cos": (0, 3),
        "sin": (3, 6),
        "end": (6, 8),
        "target": (8, 10),
        "offset": (10, 12),
        "fine": (12, 14),
        "next_joint": (14, 17),
        "ccd_angle": (17, 19),
    }
    assert layout.size == 19


def test_known_bounds_at_three_joints() -> None:
    low, high = ObservationLayout(3, cyclic=True).bounds()
    assert low.dtype == high.dtype == np.float32
    assert high.tolist() == [1.0] * 10 + [2.0, 2.0] + [1.0] * 7
    assert low.tolist() == [-1.0] * 10 + [-2.0, -2.0, -1.0, -1.0] + [0.0] * 3 + [-1.0, -1.0]
    joints_low, joints_high = ObservationLayout(3, cyclic=False).bounds()
    np.testing.assert_array_equal(joints_low, low[:14])
    np.testing.assert_array_equal(joints_high, high[:14])


@pytest.mark.parametrize("cyclic", [False, True])
@pytest.mark.parametrize("n", [1, 2, 7, 100])
def test_slices_tile_the_vector_and_the_constants_agree(n: int, cyclic: bool) -> None:
    layout = ObservationLayout(n, cyclic)
    rows = np.concatenate([np.arange(layout.size)[getattr(layout, name)] for name in NAMES])
    assert rows.tolist() == list(range(layout.size))
    assert layout.size == task.observation_size(n, cyclic) == (3 * n + 10 if cyclic else 2 * n + 8)
    # The module constants the compiled kernels use, against the slices.
    assert layout.cos.start == observation.COS_BLOCK * n
    assert layout.sin.start == observation.SIN_BLOCK * n
    t = observation.TASK_BLOCK * n
    assert layout.task_start == t
    assert layout.end.start == t + observation.END
    assert layout.target.start == t + observation.TARGET
    assert layout.offset.start == t + observation.OFFSET
    assert layout.fine.start == t + observation.FINE
    assert layout.next_joint.start == t + observation.TASK_ROWS
    if cyclic:
        assert layout.ccd_angle.stop - layout.ccd_angle.start == observation.CCD_ROWS
    assert ObservationLayout.from_size(layout.size, cyclic) == layout


def test_slices_pick_the_quantities_of_build_observation() -> None:
    q = np.array([0.3, -1.2, 2.0])
    end, target = np.array([0.5, 0.25]), np.array([-0.75, 1.0])
    total, eps = 3.0, 0.01
    obs = task.build_observation(q, end, target, total, eps, 1, np.array([0.1, 0.2]))
    layout = ObservationLayout(3, cyclic=True)
    np.testing.assert_allclose(obs[layout.cos], np.cos(q), rtol=1e-6)
    np.testing.assert_allclose(obs[layout.sin], np.sin(q), rtol=1e-6)
    np.testing.assert_allclose(obs[layout.end], end / total, rtol=1e-6)
    np.testing.assert_allclose(obs[layout.target], target / total, rtol=1e-6)
    np.testing.assert_allclose(obs[layout.offset], (target - end) / total, rtol=1e-6)
    np.testing.assert_allclose(obs[layout.fine], np.tanh((target - end) / (10 * eps)), rtol=1e-6)
    assert obs[layout.next_joint].tolist() == [0.0, 1.0, 0.0]
    assert float(np.hypot(*obs[layout.ccd_angle])) == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("size", "cyclic", "match"),
    [
        (14 + 1, False, "joints-mode observation has 2 n \\+ 8 entries"),
        (8, False, "got 8"),
        (14, True, "is this a joints-mode observation"),
        (10, True, "3 n \\+ 10"),
    ],
)
def test_from_size_refuses_sizes_of_no_chain(size: int, cyclic: bool, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ObservationLayout.from_size(size, cyclic)


@pytest.mark.parametrize(
    ("n", "cyclic", "match"),
    [(0, False, "n_links"), (2.0, True, "n_links"), (True, True, "n_links"), (3, 1, "cyclic")],
)
def test_invalid_layouts_are_refused(n: object, cyclic: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ObservationLayout(n, cyclic)  # type: ignore[arg-type]


def test_layout_is_frozen_and_hashable() -> None:
    layout = ObservationLayout(np.int64(4), np.bool_(True))  # type: ignore[arg-type]
    assert layout == ObservationLayout(4, True) and type(layout.n_links) is int
    assert len({layout, ObservationLayout(4, True)}) == 1
    with pytest.raises(AttributeError):
        layout.n_links = 5  # type: ignore[misc]


def test_docstring_example_runs() -> None:
    result = doctest.testmod(observation, raise_on_error=False)
    assert result.attempted >= 1 and result.failed == 0
