"""The learned policy's forward pass, compiled (numba): observation rows to actions.

From a raw cyclic observation row of ``NLinkChain-v0`` the pass computes the named joint's
features (those of :func:`baselines.learned.cyclic_joint_features`, which a test ties to it),
then the network's gain ``g`` and the actor's mean action ``c (1 + clip(g, -1, 1))``, in
float64, for several rows at a time ("lanes": row ``l`` of the network's scratch arrays is
observation row ``l``'s). The pieces are shared by :func:`forward_rows` (behind
:meth:`baselines.learned.LearnedPolicy.predict`) and the learned solver
(:mod:`baselines.learned_solve`), so both compute the same bits:

* :func:`link_prefix`: the running product of the observed links' directions ``(cos q_i,
  sin q_i)`` (normalised, as unit complex numbers: no transcendental function) and the running
  sum of the positions it gives, entry ``i`` for the links below joint ``i``. Entry ``i + 1``
  is computed from entry ``i`` alone, so the solver may keep the entries of the joints that
  did not move from one cycle to the next (the same values as recomputed);
* :func:`joint_features`: the features of joint ``j`` from its position ``p_j``;
* :func:`network`: every layer, each output the bias plus the products in the order of the
  inputs (no reassociation: a row's bits do not depend on the other rows), vectorised over the
  outputs, with :func:`chain_env._libm.tanh` (branch-free, within 3 ulp of the C library's) so
  that the activations vectorise too (4x the scalar pass with ``math.tanh``).

The network is flat: ``params`` holds every layer's weight, transposed (row-major
``(in, out)``: torch stores ``(out, in)``), then its bias, ``sizes`` the layer widths from the
features' count to the head's 1, ``relu`` the hidden activation (else ``tanh``); the last
layer is linear.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from chain_env._libm import JIT, tanh
from chain_env.observation import (
    COS_BLOCK,
    END,
    FINE,
    OFFSET,
    SIN_BLOCK,
    TARGET,
    TASK_BLOCK,
    TASK_ROWS,
)

__all__ = [
    "CHUNK",
    "LOG_SCALE",
    "forward_rows",
    "joint_features",
    "link_prefix",
    "network",
    "network_scratch",
]

LOG_SCALE = 5.0
"""Divides the features' natural logs: lengths over the error limit span about -5..10 here."""
CHUNK = 64
"""Rows per network call in :func:`forward_rows` (the lanes of its scratch arrays)."""
_TINY = 1e-12

Floats = npt.NDArray[np.float64]


@numba.njit(**JIT)
def link_prefix(
    row: npt.NDArray[np.float32],
    n: int,
    start: int,
    stop: int,
    prefix: Floats,
    lane: int,
) -> None:  # pragma: no cover - compiled
    """Entries ``start + 1 .. stop`` of the links' running product and position sum.

    ``prefix`` is ``(4, n + 1, lanes)``: rows ``zc``, ``zs`` (the direction of link ``i`` as
    a unit complex number, entry ``i + 1``) and ``px``, ``py`` (the sum of the directions of
    links ``0 .. i - 1``: ``n`` times ``p_i`` for unit links); entry 0 must hold ``(1, 0, 0,
    0)`` and entries ``.. start`` be current.
    """
    zc = prefix[0, start, lane]
    zs = prefix[1, start, lane]
    px = prefix[2, start, lane]
    py = prefix[3, start, lane]
    for i in range(start, stop):
        c, s = float(row[COS_BLOCK * n + i]), float(row[SIN_BLOCK * n + i])
        norm = math.sqrt(c * c + s * s)
        if norm > 0.0:
            c, s = c / norm, s / norm
        else:
            c, s = 1.0, 0.0
        zc, zs = zc * c - zs * s, zc * s + zs * c
        px += zc
        py += zs
        prefix[0, i + 1, lane] = zc
        prefix[1, i + 1, lane] = zs
        prefix[2, i + 1, lane] = px
        prefix[3, i + 1, lane] = py


@numba.njit(**JIT)
def joint_features(
    row: npt.NDArray[np.float32],
    n: int,
    joint: int,
    px: float,
    py: float,
    max_step: float,
    error_limit: float,
    x: Floats,
    lane: int,
) -> float:  # pragma: no cover - compiled
    """Write joint ``joint``'s features into ``x[lane, :11]``; return CCD's action ``c``.

    Args:
        row: One cyclic observation ``(3 n + 10,)`` (:mod:`chain_env.observation`'s rows).
        n: Joints of the chain.
        joint: The joint the observation names.
        px: ``p_j`` (x), in units of ``L``: :func:`link_prefix`'s sum over ``n``.
        py: ``p_j`` (y).
        max_step: The env's max step [rad].
        error_limit: The policy's error limit (absolute length).
        x: The network's input ``(lanes, width)``.
        lane: The row's lane.
    """
    task = TASK_BLOCK * n
    angle = task + TASK_ROWS + n  # cos, sin of CCD's angle
    ux, uy = row[task + END] - px, row[task + END + 1] - py
    wx, wy = row[task + TARGET] - px, row[task + TARGET + 1] - py
    lever = math.sqrt(ux * ux + uy * uy)
    reach = math.sqrt(wx * wx + wy * wy)
    ox, oy = float(row[task + OFFSET]), float(row[task + OFFSET + 1])
    error = math.sqrt(ox * ox + oy * oy)
    fx, fy = float(row[task + FINE]), float(row[task + FINE + 1])
    ccd_cos, ccd_sin = float(row[angle]), float(row[angle + 1])
    phi = math.atan2(ccd_sin, ccd_cos)
    ccd = phi / max_step
    x[lane, 0] = min(max(ccd, -1.0), 1.0)
    x[lane, 1] = phi / math.pi
    x[lane, 2] = ccd_cos
    x[lane, 3] = ccd_sin
    x[lane, 4] = joint / max(n - 1, 1)
    x[lane, 5] = lever
    x[lane, 6] = reach
    x[lane, 7] = error
    x[lane, 8] = math.log(max(error / (error_limit / n), _TINY)) / LOG_SCALE
    ratio = math.log(max(lever * max_step, _TINY) / max(error, _TINY)) / LOG_SCALE
    x[lane, 9] = min(max(ratio, -2.0), 2.0)
    x[lane, 10] = math.sqrt(fx * fx + fy * fy) / math.sqrt(2.0)
    return ccd


@numba.njit(**JIT)
def network(
    x: Floats,
    y: Floats,
    params: Floats,
    sizes: npt.NDArray[np.int64],
    relu: bool,
    first: int,
    stop: int,
) -> None:  # pragma: no cover - compiled
    """Every layer for lanes ``first .. stop - 1``: ``x[l, :sizes[0]]`` in, the gain ``x[l, 0]``.

    ``x`` and ``y`` are ``(>= stop, max(sizes))`` scratch. Output ``o`` of a lane is
    ``bias_o + w_0o x_0 + w_1o x_1 + ...`` in this order (vectorised over the outputs, as the
    weights are stored ``(in, out)``), whatever the lanes.
    """
    at = 0
    layers = sizes.shape[0] - 1
    for k in range(layers):
        fan_in, fan_out = sizes[k], sizes[k + 1]
        bias = at + fan_in * fan_out
        b = params[bias : bias + fan_out]
        hidden = k < layers - 1
        # Slices and loops from 0: numba then indexes without wrapping negative indices
        # around, and LLVM vectorises the loops over the outputs.
        for lane in range(first, stop):
            xl = x[lane]
            yl = y[lane]
            for o in range(fan_out):
                yl[o] = b[o]
            for i in range(fan_in):
                xi = xl[i]
                w = params[at + i * fan_out : at + (i + 1) * fan_out]
                for o in range(fan_out):
                    yl[o] += w[o] * xi
            if not hidden:
                for o in range(fan_out):
                    xl[o] = yl[o]
            elif relu:
                for o in range(fan_out):
                    xl[o] = max(yl[o], 0.0)
            else:
                for o in range(fan_out):
                    xl[o] = tanh(yl[o])
        at = bias + fan_out


@numba.njit(**JIT)
def network_scratch(sizes: npt.NDArray[np.int64], lanes: int) -> tuple[Floats, Floats]:
    """Zeroed ``x`` and ``y`` of :func:`network` for ``lanes`` rows: ``(lanes, max(sizes))``."""
    width = 0
    for k in range(sizes.shape[0]):
        width = max(width, sizes[k])
    return np.zeros((lanes, width)), np.zeros((lanes, width))


@numba.njit(**JIT)
def forward_rows(
    obs: npt.NDArray[np.float32],
    params: Floats,
    sizes: npt.NDArray[np.int64],
    relu: bool,
    max_step: float,
    error_limit: float,
    n: int,
) -> Floats:  # pragma: no cover - compiled
    """The mean action ``c (1 + clip(g, -1, 1))`` of every row of ``obs`` ``(batch, 3 n + 10)``."""
    batch = obs.shape[0]
    # Scratch for the rows of one chunk only, and only entry 0 of the prefix set (link_prefix
    # writes the others before they are read): a call of one row (the env loop's) stays small.
    width = max(1, min(CHUNK, batch))
    x, y = network_scratch(sizes, width)
    prefix = np.empty((4, n + 1, width))
    prefix[:, 0, :] = 0.0
    prefix[0, 0, :] = 1.0
    ccd = np.empty(width)
    out = np.empty(batch)
    hot = TASK_BLOCK * n + TASK_ROWS
    for first in range(0, batch, CHUNK):
        lanes = min(CHUNK, batch - first)
        for lane in range(lanes):
            row = obs[first + lane]
            joint = 0
            best = row[hot]
            for i in range(1, n):
                if row[hot + i] > best:
                    best = row[hot + i]
                    joint = i
            link_prefix(row, n, 0, joint, prefix, lane)
            px = prefix[2, joint, lane] / n
            py = prefix[3, joint, lane] / n
            ccd[lane] = joint_features(row, n, joint, px, py, max_step, error_limit, x, lane)
        network(x, y, params, sizes, relu, 0, lanes)
        for lane in range(lanes):
            out[first + lane] = ccd[lane] * (1.0 + min(max(x[lane, 0], -1.0), 1.0))
    return out
