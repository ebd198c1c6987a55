"""Rendering: the numpy raster (``rgb_array``) and the lazily imported ``human`` window."""

from __future__ import annotations

import pickle
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import chain_env  # noqa: F401  (registers the ids)
from chain_env import kinematics, rendering


def _pixel(point: np.ndarray, extent: float, size: int = rendering.DEFAULT_SIZE) -> tuple[int, int]:
    row, col = np.rint(rendering.world_to_pixel(point, extent, size)).astype(int)
    return int(row), int(col)


@pytest.mark.parametrize("n", [1, 2, 10, 100])
@pytest.mark.parametrize("size", [16, 200, rendering.DEFAULT_SIZE])
def test_frame_shape_and_dtype(n: int, size: int) -> None:
    q = np.random.default_rng(n).uniform(-1, 1, n)
    frame = rendering.render_frame(kinematics.forward_kinematics(q), [0.0, n / 2], 0.01, size=size)
    assert frame.shape == (size, size, 3)
    assert frame.dtype == np.uint8
    assert frame.flags.writeable and frame.flags.c_contiguous


def test_frame_shows_base_chain_target_and_end() -> None:
    n = 10
    q = np.full(n, 0.15)
    p = kinematics.forward_kinematics(q)
    target = np.array([-3.0, 4.0])
    frame = rendering.render_frame(p, target, 0.01)
    extent = rendering.MARGIN * n
    assert tuple(frame[_pixel(p[-1], extent)]) == rendering._END
    assert tuple(frame[_pixel(np.zeros(2), extent)]) == rendering._BASE
    # A joint dot in the middle of the chain, and link colour half-way along a link.
    assert tuple(frame[_pixel(p[5], extent)]) == rendering._JOINT
    mid = frame[_pixel((p[2] + p[3]) / 2, extent)]
    assert tuple(mid) not in {rendering._BACKGROUND, rendering._WORKSPACE}
    # The target ring is red until reached, and its centre is left clear.
    ring = np.all(frame == rendering._TARGET, axis=-1)
    assert ring.sum() > 20
    rows, cols = np.nonzero(ring)
    centre = rendering.world_to_pixel(target, extent)
    np.testing.assert_allclose([rows.mean(), cols.mean()], centre, atol=1.0)
    assert tuple(frame[_pixel(target, extent)]) == rendering._WORKSPACE
    # Outside the reachable disk the background is white.
    assert tuple(frame[0, 0]) == rendering._BACKGROUND


def test_reached_target_ring_turns_green() -> None:
    p = kinematics.forward_kinematics(np.zeros(3))
    frame = rendering.render_frame(p, p[-1] + [0.0, 0.001], 0.01)
    assert np.all(frame == rendering._REACHED, axis=-1).sum() > 20
    assert not np.all(frame == rendering._TARGET, axis=-1).any()


def test_one_hundred_links_stay_readable() -> None:
    n = 100
    q = np.random.default_rng(0).uniform(-0.3, 0.3, n)
    p = kinematics.forward_kinematics(q)
    frame = rendering.render_frame(p, [0.0, 50.0], 0.01)
    extent = rendering.MARGIN * n
    colours = rendering._link_colors(n)
    # Every link is drawn in its own colour, base to tip, along the whole chain.
    hits = 0
    for i in range(n):
        mid = _pixel((p[i] + p[i + 1]) / 2, extent)
        pixel = frame[mid]
        assert tuple(pixel) not in {rendering._BACKGROUND, rendering._WORKSPACE}, i
        hits += int(np.abs(pixel.astype(int) - colours[i].astype(int)).max() <= 12)
    assert hits >= 0.8 * n
    assert len(np.unique(colours, axis=0)) >= 50  # a gradient, not a handful of colours


def test_render_frame_rejects_bad_input() -> None:
    p = kinematics.forward_kinematics(np.zeros(2))
    with pytest.raises(ValueError, match="positions"):
        rendering.render_frame(np.zeros((1, 2)), [0.0, 0.0], 0.01)
    with pytest.raises(ValueError, match="positions"):
        rendering.render_frame(np.full((3, 2), np.nan), [0.0, 0.0], 0.01)
    with pytest.raises(ValueError, match="target"):
        rendering.render_frame(p, [0.0, np.inf], 0.01)
    with pytest.raises(ValueError, match="error_limit"):
        rendering.render_frame(p, [0.0, 0.0], 0.0)
    with pytest.raises(ValueError, match="size"):
        rendering.render_frame(p, [0.0, 0.0], 0.01, size=8)
    with pytest.raises(ValueError, match="fps"):
        rendering.HumanWindow(fps=0)


@pytest.mark.parametrize("mode", ["joints", "cyclic"])
def test_env_rgb_array_is_the_raster_of_its_state(mode: str) -> None:
    env = gym.make("NLinkChain-v0", n_links=6, action_mode=mode, render_mode="rgb_array")
    env.reset(seed=1)
    env.step(env.action_space.sample())
    raw = env.unwrapped
    frame = env.render()
    expected = rendering.render_frame(
        kinematics.forward_kinematics(raw.q), raw.target, raw.error_limit, reach=(0.0, 6.0)
    )
    assert isinstance(frame, np.ndarray)
    np.testing.assert_array_equal(frame, expected)
    assert env.render() is not frame  # a fresh frame every call


def test_render_without_mode_warns_and_returns_none() -> None:
    env = gym.make("NLinkChain-v0").unwrapped
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="without a render mode"):
        assert env.render() is None


def test_human_mode_headless() -> None:
    pytest.importorskip("matplotlib")
    env = gym.make("NLinkChain-v0", n_links=4, render_mode="human").unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.reset(seed=0)  # human mode draws on reset and on every step
        env.step(env.action_space.sample())
        assert env.render() is None
    assert env._window is not None and env._window._figure is not None
    twin = pickle.loads(pickle.dumps(env))  # the window is not part of the state
    assert twin._window is None
    np.testing.assert_array_equal(twin.q, env.q)
    env.close()
    env.close()
    assert env._window is None


@pytest.mark.subprocess
def test_no_plotting_library_is_imported_by_the_package() -> None:
    code = (
        "import sys, gymnasium as gym, chain_env, chain_env.rendering; "
        "env = gym.make('NLinkChain-v0', render_mode='rgb_array'); env.reset(seed=0); "
        "env.step(env.action_space.sample()); env.render(); "
        "print(sorted(m for m in ('matplotlib', 'pygame', 'PIL') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


_REFERENCE = Path(__file__).parent / "data" / "render_reference.npz"


def _reference_cases() -> list[tuple[int, dict[str, np.ndarray]]]:
    with np.load(_REFERENCE) as data:
        return [
            (i, {key: data[f"{key}_{i}"] for key in _REFERENCE_KEYS})
            for i in range(int(data["count"]))
        ]


_REFERENCE_KEYS = ("positions", "target", "error_limit", "reach", "frame")


@pytest.mark.parametrize(
    ("index", "case"), [pytest.param(i, case, id=f"frame_{i}") for i, case in _reference_cases()]
)
def test_frames_equal_the_reference_bit_for_bit(index: int, case: dict[str, np.ndarray]) -> None:
    # render_reference.npz holds 39 frames of the raster as it was before it was sped up (issue
    # 18, item 17; rendering.py at 98b4ed7): n from 1 to 1000, 16 to 1000 px, own lengths, an
    # inner radius, reached and far targets, rings that leave the frame, repeated points, and
    # three frames of registered envs (the last three), drawn twice so that the cache is used.
    reach = case["reach"]
    frame = case["frame"]
    for _ in range(2):
        got = rendering.render_frame(
            case["positions"],
            case["target"],
            float(case["error_limit"]),
            reach=None if reach.size == 0 else (float(reach[0]), float(reach[1])),
            size=frame.shape[0],
        )
        assert got.flags.writeable
        np.testing.assert_array_equal(got, frame)
        got[...] = 0  # a caller that scribbles on its frame leaves the next one intact


def test_uncached_frames_equal_the_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    # Frames over _CACHED_SIZE px draw their background afresh: the same pixels.
    monkeypatch.setattr(rendering, "_CACHED_SIZE", 0)
    for _, case in _reference_cases()[::5]:
        reach = case["reach"]
        got = rendering.render_frame(
            case["positions"],
            case["target"],
            float(case["error_limit"]),
            reach=None if reach.size == 0 else (float(reach[0]), float(reach[1])),
            size=case["frame"].shape[0],
        )
        np.testing.assert_array_equal(got, case["frame"])


@pytest.mark.parametrize(
    ("env_id", "seed", "steps", "index"),
    [
        ("NLinkChain-n10-joints-v0", 3, 5, 36),
        ("NLinkChain-n100-cyclic-v0", 4, 7, 37),
        ("NLinkChainGoal-n20-joints-v0", 5, 2, 38),
    ],
)
def test_env_frames_equal_the_reference(env_id: str, seed: int, steps: int, index: int) -> None:
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=seed)
    env.action_space.seed(seed)
    for _ in range(steps):
        env.step(env.action_space.sample())
    with np.load(_REFERENCE) as data:
        np.testing.assert_array_equal(env.render(), data[f"frame_{index}"])
    env.close()
