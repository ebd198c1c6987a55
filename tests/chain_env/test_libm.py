"""The step kernels' elementary functions (``chain_env._libm``) against the C library."""

from __future__ import annotations

import math

import numba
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


@numba.njit(error_model="numpy")
def _log1p_both(x: np.ndarray, own: np.ndarray, libm: np.ndarray) -> None:
    # The project's log1p and the C library's (numba's math.log1p) in one vectorisable loop.
    for i in range(x.shape[0]):
        own[i] = _libm.log1p(x[i])
        libm[i] = math.log1p(x[i])


def test_log1p_is_within_1_ulp_of_the_c_library() -> None:
    """The reward's branch-free log1p over the reward's range and far beyond (1 ulp measured
    over 4e7 values: uniform in [0, 1], [0, 2000], log-uniform 1e-300..1e300, (-1, 0) and
    around the bounds of its ``f = x`` branch)."""
    rng = np.random.default_rng(2)
    n = 200_000
    xs = np.concatenate(
        [
            rng.uniform(0.0, 1.0, n),
            rng.uniform(0.0, 2000.0, n),  # e / eps of the reward (e <= 2 L, L / eps ~ 1e3)
            10.0 ** rng.uniform(-16.0, 12.0, n),
            10.0 ** rng.uniform(-300.0, 300.0, n),
            -rng.uniform(0.0, 1.0, n),
            rng.uniform(0.40, 0.43, n),  # the f = x branch ends at 0.41421...
            rng.uniform(-0.30, -0.28, n),  # ... and at -0.29289...
            np.nextafter(_libm._NEAR_HIGH, [-1.0, 2.0]),
            np.nextafter(-_libm._NEAR_LOW, [-1.0, 2.0]),
            [_libm._NEAR_HIGH, -_libm._NEAR_LOW, math.sqrt(2.0) - 1.0, 1.0, 2.0, 3.0],
            [2.0**52, 2.0**53, 2.0**53 + 2.0, 2.0**54, 1e300, np.finfo(np.float64).max],
            [5e-324, 1e-320, 1e-300, 2.0**-53, 2.0**-52, 1e-8, -1e-8, -0.5, -1.0 + 2.0**-53],
        ]
    )
    own = np.empty_like(xs)
    libm = np.empty_like(xs)
    _log1p_both(xs, own, libm)
    # Same sign (log1p keeps x's), so the int64 views are ordered alike: their gap is in ulp.
    ulps = np.abs(own.view(np.int64) - libm.view(np.int64))
    worst = int(np.argmax(ulps))
    assert ulps.max() <= 1, (xs[worst], own[worst], libm[worst])
    # The scalar function (each call compiled on its own) gives the loop's values.
    sample = zip(xs[::997].tolist(), own[::997].tolist(), strict=True)
    assert all(_libm.log1p(x) == v for x, v in sample)


def test_log1p_special_values() -> None:
    # As the C library: +-0 keep their sign, inf and NaN are themselves, -1 is -inf, below NaN.
    for x in (0.0, -0.0, 5e-324, -5e-324, math.inf):
        assert _libm.log1p(x) == math.log1p(x)
        assert math.copysign(1.0, _libm.log1p(x)) == math.copysign(1.0, x)
    assert math.isnan(_libm.log1p(math.nan))
    assert _libm.log1p(-1.0) == -math.inf
    assert math.isnan(_libm.log1p(-1.5)) and math.isnan(_libm.log1p(-math.inf))
    assert _libm.log1p(1.0) == math.log(2.0)
    assert _libm.log1p(np.finfo(np.float64).max) == math.log1p(np.finfo(np.float64).max)


def test_norm_and_clip() -> None:
    assert _libm.norm(3.0, 4.0) == 5.0
    # Where the squares under- or overflow, hypot's answer.
    assert _libm.norm(1e-200, 1e-200) == math.hypot(1e-200, 1e-200)
    assert _libm.norm(1e200, 1e200) == math.hypot(1e200, 1e200)
    assert _libm.clip(2.0, -1.0, 1.0) == 1.0
    assert _libm.clip(-2.0, -1.0, 1.0) == -1.0
    assert _libm.clip(0.25, -1.0, 1.0) == 0.25
