"""GIFs of policies at work: one seeded episode per policy, and the policies side by side.

``nlink-eval policies --animate`` (:func:`baselines.evaluation.policy_eval.run_policies`) calls
:func:`animate_policies`, which replays the first episode of every policy
(``reset(seed=seed)``, the same target for all of them) in an env with
``render_mode="rgb_array"`` and writes

* one GIF per policy: at most ``max_frames`` frames evenly spaced over its episode, the start
  and the last step always among them;
* one side-by-side GIF: the policies' panels at the same env step, on a grid evenly spaced
  over the longest episode (plus each episode's last step); a policy that has finished shows
  its last frame.

Each frame is the env's own ``rgb_array`` frame (:func:`chain_env.rendering.render_frame`),
scaled to ``size`` pixels (area average), under a banner with the policy's name, the cycles so
far and the error (green once reached). Only the chosen steps are rendered: the episode is run
once without rendering to learn its length (unless given), then replayed; the policies and the
env are deterministic, so the replay is the same episode. Pillow (a dependency of matplotlib)
encodes the GIFs, with one palette for all the frames of one call (:func:`gif_palette`).
"""

from __future__ import annotations

import io
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from baselines.evaluation.episodes import run_episodes
from baselines.evaluation.table import write_atomic

__all__ = [
    "DEFAULT_FRAME_MS",
    "DEFAULT_MAX_FRAMES",
    "DEFAULT_SIZE",
    "LAST_FRAME_MS",
    "SIDE_BY_SIDE",
    "Recording",
    "animate_policies",
    "episode_length",
    "frame_steps",
    "gif_name",
    "gif_palette",
    "label_frame",
    "record_episode",
    "write_gif",
]

DEFAULT_MAX_FRAMES = 150
"""Most frames of one GIF (the start and the last step included)."""
DEFAULT_SIZE = 256
"""Side of a panel's chain image [px] (the env renders 512)."""
DEFAULT_FRAME_MS = 70
"""Display time of a frame [ms] (GIF delays are in hundredths of a second)."""
LAST_FRAME_MS = 1500
"""Display time of the last frame [ms], before the GIF loops."""
SIDE_BY_SIDE = "side_by_side"
"""Stem of the side-by-side GIF's file name."""

_BANNER_PX = 38
_GAP_PX = 4
_TEXT = (30, 30, 30)
_REACHED = (44, 160, 44)
_MISSED = (214, 39, 40)
_BANNER = (255, 255, 255)

UInt8Image = npt.NDArray[np.uint8]


@dataclass
class Recording:
    """The rendered frames of one policy's episode.

    Attributes:
        name: The policy's name (drawn in the banner).
        steps: Env steps of the episode (its cycles).
        target: The episode's target ``(x, y)``.
        success: Whether the episode reached the target.
        frames: The labelled frames by env step (``0`` is the start).
    """

    name: str
    steps: int
    target: tuple[float, float]
    success: bool
    frames: dict[int, UInt8Image] = field(default_factory=dict)

    def frame_at(self, step: int) -> UInt8Image:
        """The frame at ``step``, or the last frame once the episode has ended."""
        return self.frames[min(step, self.steps)]


def frame_steps(steps: int, max_frames: int = DEFAULT_MAX_FRAMES) -> list[int]:
    """At most ``max_frames`` env steps evenly spaced over ``0..steps``, both ends included.

    Raises:
        ValueError: If ``steps < 0`` or ``max_frames < 2``.
    """
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
        raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
    if isinstance(max_frames, bool) or not isinstance(max_frames, (int, np.integer)):
        raise ValueError(f"max_frames must be an integer >= 2, got {max_frames!r}")
    if max_frames < 2:
        raise ValueError(f"max_frames must be an integer >= 2, got {max_frames!r}")
    count = min(int(steps) + 1, int(max_frames))
    return sorted({round(x) for x in np.linspace(0, int(steps), count)})


def gif_name(policy: str) -> str:
    """The file name of a policy's GIF: ``CCDPolicy.gif`` (other characters become ``_``)."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", policy) + ".gif"


def episode_length(
    policy: Any,
    env_kwargs: Mapping[str, Any],
    seed: int,
    max_cycles: int | None,
) -> int:
    """Env steps of the episode ``reset(seed=seed)`` (:func:`~.episodes.run_episodes`)."""
    (row,) = run_episodes(policy, env_kwargs, 1, seed, max_cycles)
    return int(row["cycles"])


def _font(size: int) -> Any:
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)  # FreeType (Pillow >= 10.1)
    except (TypeError, ImportError, OSError, AttributeError):
        return ImageFont.load_default()


def label_frame(
    image: npt.ArrayLike,
    name: str,
    cycles: int,
    error: float,
    success: bool,
    size: int = DEFAULT_SIZE,
) -> UInt8Image:
    """An env frame scaled to ``size`` px, under a banner: the name, the cycles and the error.

    Returns:
        A fresh ``(banner + size, size, 3)`` uint8 RGB image.
    """
    from PIL import Image, ImageDraw

    frame = Image.fromarray(np.asarray(image, dtype=np.uint8))
    if frame.size != (size, size):
        frame = frame.resize((size, size), Image.Resampling.BOX)
    canvas = Image.new("RGB", (size, size + _BANNER_PX), _BANNER)
    canvas.paste(frame, (0, _BANNER_PX))
    draw = ImageDraw.Draw(canvas)
    draw.text((6, 3), name, fill=_TEXT, font=_font(14))
    small = _font(12)
    left = f"cycles {cycles}"
    draw.text((6, 21), left, fill=_TEXT, font=small)
    # The error in the target's colour: green once reached, red before.
    right = f"error {error:.4g}" + ("  reached" if success else "")
    x = max(
        6 + draw.textlength(left, font=small) + 12, size - 6 - draw.textlength(right, font=small)
    )
    draw.text((x, 21), right, fill=_REACHED if success else _MISSED, font=small)
    return np.asarray(canvas, dtype=np.uint8).copy()


def record_episode(
    policy: Any,
    env_kwargs: Mapping[str, Any],
    seed: int,
    max_cycles: int | None,
    steps: Iterable[int],
    *,
    name: str,
    size: int = DEFAULT_SIZE,
) -> Recording:
    """Replay the episode ``reset(seed=seed)`` and keep the labelled frames at ``steps``.

    The env is ``gymnasium.make("NLinkChain-v0", **env_kwargs, render_mode="rgb_array")``; the
    episode runs as in :func:`~baselines.evaluation.episodes.run_episodes`, and the frame of its
    last step is always kept (whatever ``steps`` holds).

    Args:
        policy: A policy or a factory, as :func:`~baselines.evaluation.episodes.run_episodes` takes.
        env_kwargs: Env settings, without ``max_cycles`` and ``render_mode``.
        seed: The episode's reset seed.
        max_cycles: The cap in env steps; ``None`` for ``10000 n``.
        steps: The env steps to render (0 is the start).
        name: The name drawn in the banner.
        size: Side of the chain image [px].
    """
    wanted = {int(s) for s in steps}
    recording = Recording(name=name, steps=0, target=(math.nan, math.nan), success=False)

    def observe(episode: int, step: int, env: Any, info: Mapping[str, Any], done: bool) -> None:
        if step in wanted or done:
            recording.frames[step] = label_frame(
                env.render(),
                name,
                int(info["cycles"]),
                float(info["error"]),
                bool(info["is_success"]),
                size,
            )
        if done:
            recording.steps = step
            recording.success = bool(info["is_success"])

    kwargs = dict(env_kwargs, render_mode="rgb_array")
    (row,) = run_episodes(policy, kwargs, 1, seed, max_cycles, name=name, observer=observe)
    recording.target = (float(row["target_x"]), float(row["target_y"]))
    return recording


def gif_palette(images: Sequence[UInt8Image]) -> Any:
    """A 256-colour palette (a Pillow ``P`` image) for frames like ``images``.

    Built from a few frames that show every colour drawn (say the first and the last of each
    episode); :func:`animate_policies` passes the same one to every GIF it writes, so that the
    same frame comes out with the same pixels in each.
    """
    from PIL import Image

    width = max(image.shape[1] for image in images)
    padded = [
        np.pad(image, ((0, 0), (0, width - image.shape[1]), (0, 0)), constant_values=255)
        for image in images
    ]
    return Image.fromarray(np.concatenate(padded, axis=0)).quantize(
        256, method=Image.Quantize.MEDIANCUT
    )


def write_gif(
    path: str | Path,
    images: Sequence[UInt8Image],
    frame_ms: int = DEFAULT_FRAME_MS,
    last_ms: int = LAST_FRAME_MS,
    palette: Any | None = None,
) -> Path:
    """Write ``images`` (RGB, all one shape) as a looping GIF with one palette, atomically.

    Args:
        path: The GIF file.
        images: The frames, in order.
        frame_ms: Display time of each frame but the last [ms].
        last_ms: Display time of the last frame [ms].
        palette: A :func:`gif_palette`; ``None`` builds one from the first and last frames.

    Raises:
        ValueError: If ``images`` is empty.
    """
    from PIL import Image

    if not images:
        raise ValueError("a GIF needs at least one frame")
    if palette is None:
        palette = gif_palette([images[0], images[-1]])
    frames = [
        Image.fromarray(image).quantize(palette=palette, dither=Image.Dither.NONE)
        for image in images
    ]
    durations = [frame_ms] * (len(frames) - 1) + [last_ms]
    out = Path(path)
    encoded = io.BytesIO()
    frames[0].save(
        encoded,
        format="GIF",
        save_all=True,
        append_images=frames[1:],
        duration=durations,
        loop=0,
        optimize=False,
        disposal=1,
    )
    # Encoded whole first, then replaced at once: a full disk leaves no half GIF behind.
    write_atomic(out, encoded.getvalue())
    return out


def _side_by_side(panels: Sequence[UInt8Image]) -> UInt8Image:
    height = panels[0].shape[0]
    gap = np.full((height, _GAP_PX, 3), 255, dtype=np.uint8)
    parts: list[UInt8Image] = []
    for k, panel in enumerate(panels):
        if k:
            parts.append(gap)
        parts.append(panel)
    return np.concatenate(parts, axis=1)


def animate_policies(
    policies: Sequence[tuple[str, Any, Mapping[str, Any]]],
    seed: int,
    max_cycles: int | None,
    out_dir: str | Path,
    *,
    lengths: Sequence[int] | None = None,
    max_frames: int = DEFAULT_MAX_FRAMES,
    size: int = DEFAULT_SIZE,
) -> dict[str, Path]:
    """GIFs of the episode ``reset(seed=seed)`` of each policy, and of them side by side.

    Args:
        policies: ``(name, policy or factory, env_kwargs)`` of each policy, in panel order.
        seed: The episode's reset seed (the first episode of ``nlink-eval policies``).
        max_cycles: The cap in env steps; ``None`` for ``10000 n``.
        out_dir: Directory of the GIFs (created): ``<name>.gif`` (:func:`gif_name`) and
            ``side_by_side.gif``.
        lengths: The episodes' env steps if known (the first episode's ``cycles``); else each
            episode is run once more to count them.
        max_frames: Most frames of a policy's GIF and of the side-by-side grid.
        size: Side of a panel's chain image [px].

    Returns:
        The GIF paths by policy name, and the side-by-side one under ``"side_by_side"``.

    Raises:
        ValueError: If ``policies`` is empty, names repeat or ``lengths`` does not match.
    """
    if not policies:
        raise ValueError("animate_policies needs at least one policy")
    names = [name for name, _, _ in policies]
    if len({gif_name(n) for n in names} | {gif_name(SIDE_BY_SIDE)}) != len(names) + 1:
        raise ValueError(f"policy names must give distinct GIF names, got {names}")
    if lengths is None:
        lengths = [episode_length(p, kw, seed, max_cycles) for _, p, kw in policies]
    if len(lengths) != len(policies):
        raise ValueError(f"{len(lengths)} lengths for {len(policies)} policies")
    common = sorted(set(frame_steps(max(lengths), max_frames)) | {int(n) for n in lengths})
    recordings = []
    for (name, policy, kwargs), length in zip(policies, lengths, strict=True):
        own = frame_steps(int(length), max_frames)
        wanted = set(own) | {s for s in common if s <= length}
        recordings.append(
            (own, record_episode(policy, kwargs, seed, max_cycles, wanted, name=name, size=size))
        )
    directory = Path(out_dir)
    directory.mkdir(parents=True, exist_ok=True)
    # One palette for every GIF: a frame shared by two GIFs has the same pixels in both.
    ends = [rec.frames[s] for _, rec in recordings for s in (0, rec.steps) if s in rec.frames]
    palette = gif_palette(ends)
    paths: dict[str, Path] = {}
    for own, rec in recordings:
        # The replay's own last step is kept even if it differs from the length given.
        images = [rec.frames[s] for s in own if s in rec.frames and s < rec.steps]
        images.append(rec.frames[rec.steps])
        paths[rec.name] = write_gif(directory / gif_name(rec.name), images, palette=palette)
    longest = max(rec.steps for _, rec in recordings)
    grid = sorted({s for s in common if s <= longest} | {rec.steps for _, rec in recordings})
    panels = [_side_by_side([_nearest_frame(rec, s) for _, rec in recordings]) for s in grid]
    paths[SIDE_BY_SIDE] = write_gif(directory / gif_name(SIDE_BY_SIDE), panels, palette=palette)
    return paths


def _nearest_frame(recording: Recording, step: int) -> UInt8Image:
    """The frame at ``step`` (the last once ended), or the latest one before it if not kept."""
    if step >= recording.steps:
        return recording.frames[recording.steps]
    kept = [s for s in recording.frames if s <= step]
    return recording.frames[max(kept)]
