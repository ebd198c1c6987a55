"""Rendering of a planar chain: a pure-numpy raster and a lazily opened window.

:func:`render_frame` draws one RGB frame (uint8, ``H x W x 3``) with numpy alone: no display,
no window, no plotting library, so it works headless and in worker processes. The frame shows
the reachable annulus (light grey), the axes through the base, the links (coloured from dark
purple at the base to green at the tip, so that the order stays readable when 100 links are
2 pixels long each), the joints (as dots, once a link is long enough on screen for a dot to be
seen), the base, the target (a red ring of radius ``max(error_limit, 6 px)``, green once
reached) and the end point (an orange dot). What depends on the frame's geometry alone (the
annulus, the axes, the outlines: a per-pixel pass) is drawn once per geometry and kept, so a
frame of an episode costs a copy and the strokes of the chain and the target.

:class:`HumanWindow` shows frames in a matplotlib window. matplotlib is imported on the first
frame, never at module import, and with a non-interactive backend (a headless machine) the
frames are drawn but no window is opened and nothing warns.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["DEFAULT_SIZE", "HumanWindow", "render_frame", "world_to_pixel"]

DEFAULT_SIZE = 512  # [px] side of the square frame
MARGIN = 1.08  # the frame spans MARGIN * L on each side of the base
UInt8Image = npt.NDArray[np.uint8]

_BACKGROUND = (255, 255, 255)
_WORKSPACE = (242, 242, 242)
_OUTLINE = (190, 190, 190)
_AXES = (215, 215, 215)
_JOINT = (40, 40, 40)
_BASE = (0, 0, 0)
_TARGET = (214, 39, 40)
_REACHED = (44, 160, 44)
_END = (255, 127, 14)
# Viridis-like stops without the pale yellow end, which would vanish on white.
_LINK_STOPS = np.array([(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98)], dtype=float)


def world_to_pixel(
    points: npt.ArrayLike, extent: float, size: int = DEFAULT_SIZE
) -> npt.NDArray[np.float64]:
    """Map world points to (row, column) pixel coordinates of a square frame.

    The frame spans ``[-extent, extent]`` on both axes, ``+y`` up.

    Args:
        points: Shape ``(..., 2)``.
        extent: Half the side of the frame, in world units (> 0).
        size: Side of the frame [px].

    Returns:
        Shape ``(..., 2)``: fractional ``(row, column)``.
    """
    p = np.asarray(points, dtype=np.float64)
    scale = (size - 1) / (2.0 * extent)
    return np.stack(((extent - p[..., 1]) * scale, (p[..., 0] + extent) * scale), axis=-1)


@functools.lru_cache(maxsize=64)
def _disk_offsets(radius: float) -> npt.NDArray[np.int64]:
    """The (row, column) offsets of a disk of ``radius`` px (read-only; few radii recur)."""
    r = max(0, math.ceil(radius))
    dr, dc = np.mgrid[-r : r + 1, -r : r + 1]
    keep = dr * dr + dc * dc <= radius * radius + 0.25
    offsets = np.stack((dr[keep], dc[keep]), axis=-1)
    offsets.flags.writeable = False
    return offsets


def _stamp(img: UInt8Image, centers: npt.NDArray[np.float64], radius: float, color: Any) -> None:
    """Paint a disk of ``radius`` px at every (row, column) centre; ``color`` (3,) or (k, 3).

    ``img`` is C-contiguous (both callers make it so): it is written through a flat view.
    """
    if centers.size == 0:
        return
    offsets = _disk_offsets(radius)
    base = np.rint(centers).astype(np.int64)
    rows = (base[:, 0, None] + offsets[None, :, 0]).ravel()
    cols = (base[:, 1, None] + offsets[None, :, 1]).ravel()
    h, w = img.shape[:2]
    inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    # One flat index per cell, written in the same order as (row, column) pairs: where disks
    # overlap, the last one still wins.
    cells = (rows * w + cols)[inside]
    colors = np.asarray(color, dtype=np.uint8)
    if colors.ndim == 2:
        colors = np.repeat(colors, offsets.shape[0], axis=0)[inside]
    img.reshape(-1, 3)[cells] = colors


def _segment_samples(
    start: npt.NDArray[np.float64], stop: npt.NDArray[np.float64], spacing: float = 0.5
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """Points every ``spacing`` px along each segment, and the segment index of each point."""
    lengths = np.hypot(*(stop - start).T)
    counts = np.ceil(lengths / spacing).astype(np.int64) + 1
    owner = np.repeat(np.arange(start.shape[0]), counts)
    first = np.cumsum(counts) - counts
    t = (np.arange(owner.size) - first[owner]) / np.maximum(counts[owner] - 1, 1)
    points = start[owner] + (stop - start)[owner] * t[:, None]
    return points, owner


def _link_colors(n: int) -> npt.NDArray[np.uint8]:
    """``n`` colours along the gradient stops, base to tip."""
    s = np.linspace(0.0, len(_LINK_STOPS) - 1.0, n) if n > 1 else np.zeros(1)
    lo = np.minimum(np.floor(s).astype(np.int64), len(_LINK_STOPS) - 2)
    frac = (s - lo)[:, None]
    return np.rint(_LINK_STOPS[lo] * (1.0 - frac) + _LINK_STOPS[lo + 1] * frac).astype(np.uint8)


def _background(size: int, extent: float, r_min: float, r_max: float) -> UInt8Image:
    """The frame without the chain and the target, drawn pixel by pixel (read-only).

    It depends on the frame's geometry alone, which stays the same from frame to frame of an
    episode (a target inside the reach leaves ``extent`` at ``MARGIN * r_max``), so
    :func:`render_frame` keeps the last few (:data:`_cached_background`): per pixel it is most
    of a frame's cost.
    """
    scale = (size - 1) / (2.0 * extent)
    # hypot of a column term and a row term, broadcast: the same floats as over a full mgrid.
    index = np.arange(size)
    radius = np.hypot(index[None, :] / scale - extent, extent - index[:, None] / scale)
    inside = (radius <= r_max) & (radius >= r_min)
    palette = np.array((_BACKGROUND, _WORKSPACE), dtype=np.uint8)
    img = np.take(palette, inside.view(np.uint8), axis=0)
    centre = world_to_pixel(np.zeros(2), extent, size)
    img[round(float(centre[0])), :] = _AXES
    img[:, round(float(centre[1]))] = _AXES
    for r in (r_min, r_max):
        if r > 0:
            angles = np.linspace(0.0, 2.0 * np.pi, max(64, int(4 * np.pi * r * scale)))
            ring = np.stack((r * np.cos(angles), r * np.sin(angles)), axis=-1)
            _stamp(img, world_to_pixel(ring, extent, size), 0.0, _OUTLINE)
    img.flags.writeable = False
    return img


_CACHED_SIZE = 1024  # [px] larger frames are rare; 8 cached 1024 px backgrounds take 24 MiB
_cached_background = functools.lru_cache(maxsize=8)(_background)


def render_frame(
    positions: npt.ArrayLike,
    target: npt.ArrayLike,
    error_limit: float,
    reach: tuple[float, float] | None = None,
    size: int = DEFAULT_SIZE,
) -> UInt8Image:
    """Draw the chain, its joints, the target and the end point.

    Args:
        positions: Joint positions and end point, shape ``(n + 1, 2)``
            (:func:`chain_env.kinematics.forward_kinematics`).
        target: Shape ``(2,)``.
        error_limit: Radius of the success disk around the target (world units).
        reach: ``(r_min, r_max)`` of the reachable annulus; ``None`` takes ``r_max`` as the sum of
            the link lengths and ``r_min = 0``.
        size: Side of the square frame [px], at least 16.

    Returns:
        A fresh ``(size, size, 3)`` uint8 RGB image.

    Raises:
        ValueError: On a malformed ``positions`` or ``target``, a non-positive ``error_limit`` or
            a ``size`` below 16.
    """
    p = np.asarray(positions, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 2 or not np.isfinite(p).all():
        raise ValueError(f"positions must be finite with shape (n + 1, 2), got shape {p.shape}")
    if t.shape != (2,) or not np.isfinite(t).all():
        raise ValueError(f"target must be a finite (x, y) pair, got {t.tolist()}")
    if not (math.isfinite(error_limit) and error_limit > 0):
        raise ValueError(f"error_limit must be finite and > 0, got {error_limit!r}")
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 16:
        raise ValueError(f"size must be an integer >= 16, got {size!r}")
    links = np.hypot(*np.diff(p, axis=0).T)
    r_min, r_max = (0.0, float(links.sum())) if reach is None else map(float, reach)
    extent = MARGIN * max(r_max, float(np.hypot(*t)), float(np.abs(p).max()), 1e-9)
    scale = (size - 1) / (2.0 * extent)  # [px per world unit]
    draw = _cached_background if size <= _CACHED_SIZE else _background
    img = draw(int(size), extent, r_min, r_max).copy()
    pix = world_to_pixel(p, extent, size)
    n = p.shape[0] - 1
    link_px = float(links.mean()) * scale
    width = float(np.clip(link_px / 10.0, 1.0, 3.0))  # disk radius of the stroke [px]
    samples, owner = _segment_samples(pix[:-1], pix[1:])
    _stamp(img, samples, width, _link_colors(n)[owner])
    joint_radius = min(0.15 * link_px, 4.0)
    if joint_radius >= 1.5:
        _stamp(img, pix[1:-1], joint_radius, _JOINT)
    _stamp(img, pix[:1], max(width + 2.0, 4.0), _BASE)

    reached = float(np.hypot(*(p[-1] - t))) < error_limit
    ring_px = max(error_limit * scale, 6.0)
    angles = np.linspace(0.0, 2.0 * np.pi, max(64, int(4 * np.pi * ring_px)))
    tpix = world_to_pixel(t, extent, size)
    ring = tpix + ring_px * np.stack((-np.sin(angles), np.cos(angles)), axis=-1)
    _stamp(img, ring, 1.0, _REACHED if reached else _TARGET)
    _stamp(img, pix[-1:], 4.0, _JOINT)
    _stamp(img, pix[-1:], 3.0, _END)
    return img


class HumanWindow:
    """A matplotlib window that shows frames at up to ``fps`` frames per second.

    matplotlib is imported when the first frame arrives. Under a non-interactive backend
    (``agg`` and the like, the default on a machine without a display) frames are drawn into
    the figure but nothing is shown and nothing warns, so ``render_mode="human"`` is harmless
    in CI.

    Args:
        fps: Frames per second, > 0 (the pause after each frame is ``1 / fps``).
        title: Window title.
    """

    def __init__(self, fps: float = 30.0, title: str = "NLinkChain") -> None:
        if not (math.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be finite and > 0, got {fps!r}")
        self.fps = float(fps)
        self.title = title
        self._figure: Any = None
        self._image: Any = None

    def show(self, frame: UInt8Image) -> None:
        """Display ``frame`` (uint8 ``H x W x 3``), opening the window on the first call."""
        import matplotlib
        import matplotlib.pyplot as plt
        from matplotlib.backends import BackendFilter, backend_registry

        interactive = matplotlib.get_backend().lower() not in backend_registry.list_builtin(
            BackendFilter.NON_INTERACTIVE
        )
        if self._figure is None or not plt.fignum_exists(self._figure.number):
            self._figure = plt.figure(self.title, figsize=(6, 6))
            axes = self._figure.add_axes((0.0, 0.0, 1.0, 1.0))
            axes.set_axis_off()
            self._image = axes.imshow(frame, interpolation="nearest")
            if interactive:
                plt.show(block=False)
        else:
            self._image.set_data(frame)
        if interactive:
            plt.pause(1.0 / self.fps)
        else:
            self._figure.canvas.draw()

    def close(self) -> None:
        """Close the window; safe to call more than once."""
        if self._figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self._figure)
        self._figure = None
        self._image = None
