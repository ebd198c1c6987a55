"""``baselines.evaluation.animate``: frames of seeded episodes, their labels, and the GIFs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from PIL import Image

import chain_env  # noqa: F401  (registers NLinkChain-v0)
from baselines.evaluation.animate import (
    DEFAULT_SIZE,
    SIDE_BY_SIDE,
    animate_policies,
    episode_length,
    frame_steps,
    gif_name,
    label_frame,
    record_episode,
)
from baselines.policies import CCDPolicy, ICCDPolicy

CYCLIC = {"n_links": 4, "max_step_deg": 10.0, "action_mode": "cyclic"}
POLICIES = [
    ("CCDPolicy", CCDPolicy, {**CYCLIC, "schedule": "ccd"}),
    ("ICCDPolicy", ICCDPolicy, {**CYCLIC, "schedule": "iccd"}),
]


def _frames(path) -> list[np.ndarray]:
    with Image.open(path) as gif:
        assert gif.format == "GIF"
        out = []
        for k in range(gif.n_frames):
            gif.seek(k)
            out.append(np.asarray(gif.convert("RGB")))
    return out


def _greenish(image: np.ndarray) -> bool:
    rgb = image.astype(int)
    return bool(((rgb[..., 1] > 120) & (rgb[..., 0] < 100) & (rgb[..., 2] < 100)).any())


def test_frame_steps_subsample_long_episodes_and_keep_both_ends():
    assert frame_steps(0) == [0]
    assert frame_steps(10) == list(range(11))
    assert frame_steps(149, 150) == list(range(150))
    long = frame_steps(50_000, 150)
    assert len(long) == 150 and long[0] == 0 and long[-1] == 50_000
    assert long == sorted(set(long))
    assert max(np.diff(long)) - min(np.diff(long)) <= 1  # evenly spaced
    for bad in ({"steps": -1}, {"steps": 1.5}, {"steps": 3, "max_frames": 1}):
        with pytest.raises(ValueError):
            frame_steps(**bad)


def test_gif_names_are_file_names():
    assert gif_name("CCDPolicy") == "CCDPolicy.gif"
    assert gif_name("PPO/run 1") == "PPO_run_1.gif"


def test_label_frame_puts_a_banner_over_the_scaled_env_frame():
    env = gym.make("NLinkChain-v0", **CYCLIC, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    missed = label_frame(frame, "CCDPolicy", 12, 0.5, success=False)
    assert missed.shape == (missed.shape[0], DEFAULT_SIZE, 3) and missed.dtype == np.uint8
    banner = missed.shape[0] - DEFAULT_SIZE
    assert banner > 0
    scaled = Image.fromarray(frame).resize((DEFAULT_SIZE, DEFAULT_SIZE), Image.Resampling.BOX)
    np.testing.assert_array_equal(missed[banner:], np.asarray(scaled))
    assert (missed[:banner] < 128).any()  # the text
    assert not _greenish(missed[:banner])  # the error in red before it is reached
    assert _greenish(label_frame(frame, "CCDPolicy", 12, 0.005, success=True)[:banner])
    # Different labels change only the banner.
    other = label_frame(frame, "ICCDPolicy", 3, 0.25, success=False)
    np.testing.assert_array_equal(other[banner:], missed[banner:])
    assert (other[:banner] != missed[:banner]).any()


def test_record_episode_keeps_the_steps_asked_for_and_the_last():
    name, policy, kwargs = POLICIES[0]
    length = episode_length(policy, kwargs, 12345, None)
    assert length > 3
    recording = record_episode(policy, kwargs, 12345, None, {0, 3}, name=name)
    assert sorted(recording.frames) == [0, 3, length]
    assert recording.steps == length and recording.success
    env = gym.make("NLinkChain-v0", **kwargs)
    env.reset(seed=12345)
    assert recording.target == tuple(env.unwrapped.target)
    np.testing.assert_array_equal(recording.frame_at(length + 100), recording.frames[length])
    # A cap cuts the replay: its last step is kept, unreached.
    cut = record_episode(policy, kwargs, 12345, 2, {0, 1, 2, 3}, name=name)
    assert sorted(cut.frames) == [0, 1, 2] and cut.steps == 2 and not cut.success


def test_animate_policies_writes_a_gif_per_policy_and_a_side_by_side(tmp_path):
    paths = animate_policies(POLICIES, 12345, None, tmp_path / "gifs", max_frames=10)
    assert set(paths) == {"CCDPolicy", "ICCDPolicy", SIDE_BY_SIDE}
    assert paths[SIDE_BY_SIDE] == tmp_path / "gifs" / "side_by_side.gif"
    gifs = {name: _frames(path) for name, path in paths.items()}
    for name, _, _ in POLICIES:
        assert 1 < len(gifs[name]) <= 10
        assert gifs[name][0].shape[1] == DEFAULT_SIZE
        assert _greenish(gifs[name][-1][:-DEFAULT_SIZE])  # reached, in the last frame's banner
    # The same start and target in every first frame, pixel for pixel (one shared palette).
    np.testing.assert_array_equal(
        gifs["CCDPolicy"][0][-DEFAULT_SIZE:], gifs["ICCDPolicy"][0][-DEFAULT_SIZE:]
    )
    side = gifs[SIDE_BY_SIDE]
    assert 1 < len(side) <= 10 + len(POLICIES)
    assert side[0].shape[1] > 2 * DEFAULT_SIZE
    # The last side-by-side frame is each policy's last frame, side by side.
    width = DEFAULT_SIZE
    np.testing.assert_array_equal(side[-1][:, :width], gifs["CCDPolicy"][-1])
    np.testing.assert_array_equal(side[-1][:, -width:], gifs["ICCDPolicy"][-1])


def test_animate_policies_refuses_what_it_cannot_draw(tmp_path):
    with pytest.raises(ValueError, match="at least one policy"):
        animate_policies([], 0, None, tmp_path)
    with pytest.raises(ValueError, match="distinct GIF names"):
        animate_policies([POLICIES[0], POLICIES[0]], 0, None, tmp_path)
    with pytest.raises(ValueError, match="lengths"):
        animate_policies(POLICIES, 0, None, tmp_path, lengths=[3])
    assert not any(tmp_path.iterdir())
