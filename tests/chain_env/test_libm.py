"""The step kernels' elementary functions (``chain_env._libm``) against the C library."""

from __future__ import annotations

import math

import numpy as np

from chain_env import _libm


def ulps64(a: float, b: float) -> int:
    """Distance of two float64 values in units in the last place."""
    ia, ib = np.array([a, b], dtype=np.float64).view(np.int64).astype(object)
    ia = -(ia & 0x7FFFFFFFFFFFFFFF) if ia < 0 else ia
    ib = -(ib & 0x7FFFFFFFFFFFFFFF) if ib < 0 else ib
    return abs(int(ia) - int(ib))


def test_sincos_is_within_2_ulp_of_the_c_library() -> None:
    """The kernels' branch-free sin/cos (chain_env._libm.sincos), the C library beyond 1e6."""
    rng = np.random.default_rng(0)
    k = rng.integers(-600_000, 600_000, 2000).astype(np.float64)
    xs = np.concatenate(
        [
            rng.uniform(-math.pi, math.pi, 3000),
            rng.uniform(-1e3, 1e3, 2000),
            rng.uniform(-1e6, 1e6, 2000),
            k * (math.pi / 2),  # where the reduction cancels most
            np.nextafter(k * (math.pi / 2), np.inf),
            [0.0, -0.0, 5e-324, -5e-324, 1e-300, math.pi / 4, 3 * math.pi / 4, 355.0, 1e6],
            [1e6 + 1.0, -2.5e7, 1e15, -1e300],  # beyond the limit: the C library's own
        ]
    )
    for x in xs.tolist():
        s, c = _libm.sincos_checked(x)
        assert ulps64(s, math.sin(x)) <= 2 and ulps64(c, math.cos(x)) <= 2, x
        if abs(x) <= 1e6:
            assert (s, c) == _libm.sincos(x)
    assert math.copysign(1.0, _libm.sincos(-0.0)[0]) == -1.0  # sin(-0) = -0


def test_tanh_is_within_3_ulp_of_the_c_library() -> None:
    rng = np.random.default_rng(1)
    xs = np.concatenate(
        [
            rng.uniform(-3.0, 3.0, 4000),
            rng.uniform(-40.0, 40.0, 1000),
            np.geomspace(1e-300, 1.0, 500),
            -np.geomspace(1e-300, 1.0, 500),
            np.nextafter(0.625, [-1.0, 2.0]),
            [0.0, -0.0, 0.625, -0.625, 19.0, 20.0, 25.0, 1e300, -1e300],
        ]
    )
    for x in xs.tolist():
        assert ulps64(_libm.tanh(x), math.tanh(x)) <= 3, x
    assert math.copysign(1.0, _libm.tanh(-0.0)) == -1.0


def test_norm_and_clip() -> None:
    assert _libm.norm(3.0, 4.0) == 5.0
    # Where the squares under- or overflow, hypot's answer.
    assert _libm.norm(1e-200, 1e-200) == math.hypot(1e-200, 1e-200)
    assert _libm.norm(1e200, 1e200) == math.hypot(1e200, 1e200)
    assert _libm.clip(2.0, -1.0, 1.0) == 1.0
    assert _libm.clip(-2.0, -1.0, 1.0) == -1.0
    assert _libm.clip(0.25, -1.0, 1.0) == 0.25
