"""The learned policy's forward pass, compiled (numba): one observation row to one action.

:func:`forward_row` computes, from one raw cyclic observation of ``NLinkChain-v0``, the named
joint's features (those of :func:`baselines.learned.cyclic_joint_features`, which a test ties
to it) and the actor's mean action ``c (1 + clip(g, -1, 1))``, in float64. It allocates
nothing, so that the learned solver (:mod:`baselines.learned_solve`) calls it once per cycle;
:func:`forward_rows` is the batched form behind :meth:`baselines.learned.LearnedPolicy.predict`.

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

__all__ = ["LOG_SCALE", "forward_row", "forward_rows"]

LOG_SCALE = 5.0
"""Divides the features' natural logs: lengths over the error limit span about -5..10 here."""


@numba.njit(cache=True, nogil=True)
def forward_row(
    row: npt.NDArray[np.float32],
    params: npt.NDArray[np.float64],
    sizes: npt.NDArray[np.int64],
    relu: bool,
    max_step: float,
    error_limit: float,
    n: int,
    x: npt.NDArray[np.float64],
    y: npt.NDArray[np.float64],
) -> float:  # pragma: no cover - compiled
    """The actor's mean action for one observation ``row`` of a chain of ``n`` joints.

    Args:
        row: One cyclic observation ``(3 n + 10,)`` (:mod:`chain_env.observation`'s rows).
        params: The flat network (the module's docstring).
        sizes: Layer widths ``(layers + 1,)``.
        relu: ReLU hidden layers (else tanh).
        max_step: The env's max step [rad].
        error_limit: The policy's error limit (absolute length).
        n: Joints of the chain.
        x: Scratch ``(max(sizes),)``: the features on entry to the network.
        y: Scratch ``(max(sizes),)``.

    Returns:
        ``c (1 + clip(g, -1, 1))``, unclipped, where ``c = phi / max_step`` is CCD's action.
    """
    task = TASK_BLOCK * n
    hot = task + TASK_ROWS
    angle = hot + n  # cos, sin of CCD's angle
    joint = 0
    best = row[hot]
    for i in range(1, n):
        if row[hot + i] > best:
            best = row[hot + i]
            joint = i
    # p_j from the observed (cos q_i, sin q_i) as unit complex numbers: their running product
    # is the links' absolute direction, with no transcendental function.
    zc, zs = 1.0, 0.0
    px = 0.0
    py = 0.0
    for i in range(joint):
        c, s = float(row[COS_BLOCK * n + i]), float(row[SIN_BLOCK * n + i])
        norm = math.sqrt(c * c + s * s)
        if norm > 0.0:
            c, s = c / norm, s / norm
        else:
            c, s = 1.0, 0.0
        zc, zs = zc * c - zs * s, zc * s + zs * c
        px += zc
        py += zs
    px /= n
    py /= n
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
    tiny = 1e-12
    x[0] = min(max(ccd, -1.0), 1.0)
    x[1] = phi / math.pi
    x[2] = ccd_cos
    x[3] = ccd_sin
    x[4] = joint / max(n - 1, 1)
    x[5] = lever
    x[6] = reach
    x[7] = error
    x[8] = math.log(max(error / (error_limit / n), tiny)) / LOG_SCALE
    ratio = math.log(max(lever * max_step, tiny) / max(error, tiny)) / LOG_SCALE
    x[9] = min(max(ratio, -2.0), 2.0)
    x[10] = math.sqrt(fx * fx + fy * fy) / math.sqrt(2.0)
    at = 0
    layers = sizes.shape[0] - 1
    for k in range(layers):
        fan_in, fan_out = sizes[k], sizes[k + 1]
        bias = at + fan_in * fan_out
        # Output o is bias_o + w_o0 x_0 + w_o1 x_1 + ... in this order; the loop over o inside
        # (the weights stored (in, out)) keeps that order and vectorises over the outputs.
        for o in range(fan_out):
            y[o] = params[bias + o]
        for i in range(fan_in):
            xi = x[i]
            row = at + i * fan_out
            for o in range(fan_out):
                y[o] += params[row + o] * xi
        if k < layers - 1:
            for o in range(fan_out):
                y[o] = max(y[o], 0.0) if relu else math.tanh(y[o])
        at = bias + fan_out
        for o in range(fan_out):
            x[o] = y[o]
    return ccd * (1.0 + min(max(x[0], -1.0), 1.0))


@numba.njit(cache=True, nogil=True)
def forward_rows(
    obs: npt.NDArray[np.float32],
    params: npt.NDArray[np.float64],
    sizes: npt.NDArray[np.int64],
    relu: bool,
    max_step: float,
    error_limit: float,
    n: int,
) -> npt.NDArray[np.float64]:  # pragma: no cover - compiled
    """:func:`forward_row` of every row of ``obs`` ``(batch, 3 n + 10)``: ``(batch,)``."""
    width = 0
    for k in range(sizes.shape[0]):
        width = max(width, sizes[k])
    x = np.empty(width)
    y = np.empty(width)
    out = np.empty(obs.shape[0])
    for r in range(obs.shape[0]):
        out[r] = forward_row(obs[r], params, sizes, relu, max_step, error_limit, n, x, y)
    return out
