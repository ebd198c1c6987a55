"""Elementary functions of the compiled step, written so that LLVM vectorises their loops.

The step kernels (:mod:`chain_env._step`) call these inside loops over the chains. The C
library's ``sin``, ``cos`` and ``tanh`` are calls that stop a loop from vectorising, so these
are branch-free versions of the classic algorithms, accurate to a few ulp:

* ``sin``/``cos`` (:func:`sincos`): a Cody-Waite reduction by ``pi / 2`` in three parts and
  fdlibm's kernels, the quadrant chosen by exact arithmetic instead of branches; within 2
  float64 ulp of the C library for ``|x| <= TRIG_LIMIT`` rad. :func:`sincos_checked` falls back
  to the C library beyond (the loops do the same in a second, rarely taken pass).
* ``tanh`` (:func:`tanh`): Cephes' rational form below 0.625, ``1 - 2 / (e^{2|x|} + 1)`` above
  with a reduced Taylor ``exp``; within 3 ulp.
* ``log1p`` (:func:`log1p`, the ``"log"`` reward's): fdlibm's (as musl writes it), the
  exponent taken from the bits of ``1 + x`` and the rounding of ``1 + x`` corrected, the
  special cases as selects; within 1 ulp.
* :func:`norm`: ``sqrt(a^2 + b^2)``, ``hypot`` where the squares would under- or overflow.
* :func:`clip`: selects, not branches.
* :func:`next_double`: a draw of a NumPy bit generator, through the C function that
  ``np.random.Generator`` itself calls (its address and the state's, from
  ``BitGenerator.ctypes``, are plain integers, so the kernels stay cacheable across processes:
  no address is compiled in). ``Generator.uniform(low, high)`` is ``low + (high - low) *
  next_double()`` in NumPy's C code, so the compiled resets draw NumPy's values bit for bit and
  leave each ``Generator`` where NumPy's own draws would.

numba compiles without fast-math (no reassociation, no fused multiply-add), so a vectorised
loop computes exactly what its scalar remainder computes: the results do not depend on how
many chains are stepped together. ``tests/chain_env/test_libm.py`` checks each against the C
library.
"""

from __future__ import annotations

import ctypes
import functools
import math
from typing import Any

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from chain_env._twins import register_twin

__all__ = [
    "JIT",
    "SQ_HIGH",
    "SQ_LOW",
    "TRIG_LIMIT",
    "clip",
    "log1p",
    "next_double",
    "norm",
    "sincos",
    "sincos_checked",
    "tanh",
]

TRIG_LIMIT = 1.0e6  # [rad] beyond it the 3-part reduction loses bits: use the C library
_TWO_OVER_PI = 6.36619772367581382433e-01
_ROUND = 6755399441055744.0  # 1.5 * 2**52: (x + _ROUND) - _ROUND rounds x to an integer
_PIO2_1 = 1.57079632673412561417e00  # pi / 2 in three parts of 33, 33 and 53 bits (fdlibm)
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624879595063154e-21
_S1 = -1.66666666666666324348e-01  # fdlibm __kernel_sin
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1 = 4.16666666666666019037e-02  # fdlibm __kernel_cos
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11
_INV_LN2 = 1.44269504088896338700e00
_LN2_HI = 6.93147180369123816490e-01  # ln 2 in two parts (fdlibm), k * _LN2_HI exact
_LN2_LO = 1.90821492927058770002e-10
_TANH_SMALL = 0.625  # Cephes tanh: rational form below, exponential form above
_TP0 = -9.64399179425052238628e-01
_TP1 = -9.92877231001918586564e01
_TP2 = -1.61468768441708447952e03
_TQ0 = 1.12811678491632931402e02
_TQ1 = 2.23548839060100448583e03
_TQ2 = 4.84406305325125486048e03
# fdlibm's log1p: where 1 + x falls in [sqrt(2) / 2, sqrt(2)) (x in (-_NEAR_LOW, _NEAR_HIGH),
# the bounds of its tests on the high word of x) the series runs on x itself, no rounding.
_NEAR_HIGH = 0.4142136573791504  # bits 0x3FDA827A00000000
_NEAR_LOW = 0.292893648147583  # bits 0x3FD2BEC500000000
_LG1 = 6.666666666666735130e-01  # fdlibm e_log.c: log(1 + f) = f - f^2 / 2 + s (f^2 / 2 + R)
_LG2 = 3.999999999940941908e-01
_LG3 = 2.857142874366239149e-01
_LG4 = 2.222219843214978396e-01
_LG5 = 1.818357216161805012e-01
_LG6 = 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
# sqrt(dx^2 + dy^2) is exact enough (1 ulp) unless the squares under- or overflow.
SQ_LOW = 1e-280
SQ_HIGH = 1e280


JIT = {"cache": True, "nogil": True, "error_model": "numpy"}
"""The options of every kernel of ``chain_env``: machine code cached on disk, no GIL, and
numpy's error model (a division by zero gives inf or nan, with no check in the loops).

The kernels pass constants to each other as ``np.int64(0)`` or ``np.bool_(False)``, not as
literals: numba types a literal argument as its own type (``Literal[int](0)``) and compiles
the callee again for it, which made a cold start compile most stages two to four times."""


@njit(**JIT)
def clip(value: float, low: float, high: float) -> float:  # pragma: no cover - compiled
    # Selects, not branches, so that the loops that use it vectorise; NaN cannot reach here.
    value = low if value < low else value
    return high if value > high else value


@njit(**JIT)
def sincos(x: float) -> tuple[float, float]:  # pragma: no cover - compiled
    """``(sin x, cos x)`` for ``|x| <= TRIG_LIMIT``, branch-free so that loops vectorise.

    ``k = round(2 x / pi)``, ``r = x - k pi / 2`` in three exact-product steps, fdlibm's
    kernels on ``|r| <= pi / 4``, then the quadrant ``k mod 4`` chosen by arithmetic that is
    exact (products with 1, -0.0 and +-1), not by branches. Beyond the limit the result is
    that of 0 (the callers redo those with the C library), so ``k`` always fits an int64.
    """
    x = x if abs(x) <= TRIG_LIMIT else 0.0
    fn = (x * _TWO_OVER_PI + _ROUND) - _ROUND
    k = np.int64(fn)
    r = ((x - fn * _PIO2_1) - fn * _PIO2_2) - fn * _PIO2_3
    z = r * r
    ps = r + (z * r) * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    pc_tail = z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    hz = 0.5 * z
    w = 1.0 - hz
    pc = w + (((1.0 - w) - hz) + pc_tail)
    odd = np.float64(k & 1)
    # (keep, swap) = (1, -0.0) for even k and (-0.0, 1) for odd k: a + b * (-0.0) == a exactly.
    swap = (2.0 * odd - 1.0) * odd
    keep = (1.0 - 2.0 * odd) * (1.0 - odd)
    s = (ps * keep + pc * swap) * np.float64(1 - (k & 2))
    c = (pc * keep + ps * swap) * np.float64(1 - ((k + 1) & 2))
    if x == 0.0:
        s = x  # sin(-0.0) = -0.0
    return s, c


@njit(**JIT)
def sincos_checked(x: float) -> tuple[float, float]:  # pragma: no cover - compiled
    """:func:`sincos` with the C library's functions beyond ``TRIG_LIMIT`` (scalar use)."""
    if abs(x) > TRIG_LIMIT:
        return math.sin(x), math.cos(x)
    return sincos(x)


@njit(**JIT)
def tanh(x: float) -> float:  # pragma: no cover - compiled
    """``tanh x``, branch-free (Cephes' form; ``exp`` by reduction and a Taylor polynomial)."""
    z = abs(x)
    t = 2.0 * z
    t = 40.0 if t > 40.0 else t  # tanh(20) == 1 in float64
    kf = (t * _INV_LN2 + _ROUND) - _ROUND
    r = (t - kf * _LN2_HI) - kf * _LN2_LO  # |r| <= ln(2) / 2: degree 13 is exact to 1e-17
    p = 1.0 / 6227020800.0
    p = p * r + 1.0 / 479001600.0
    p = p * r + 1.0 / 39916800.0
    p = p * r + 1.0 / 3628800.0
    p = p * r + 1.0 / 362880.0
    p = p * r + 1.0 / 40320.0
    p = p * r + 1.0 / 5040.0
    p = p * r + 1.0 / 720.0
    p = p * r + 1.0 / 120.0
    p = p * r + 1.0 / 24.0
    p = p * r + 1.0 / 6.0
    p = p * r + 0.5
    p = p * r + 1.0
    p = p * r + 1.0
    e = p * np.float64(np.int64(1) << np.int64(kf))  # e^t, 0 <= kf <= 58
    large = 1.0 - 2.0 / (e + 1.0)
    large = -large if x < 0.0 else large
    s = x * x
    small = x + x * s * (((_TP0 * s + _TP1) * s + _TP2) / (((s + _TQ0) * s + _TQ1) * s + _TQ2))
    small = x if x == 0.0 else small  # tanh(-0.0) = -0.0
    return small if z < _TANH_SMALL else large


@intrinsic
def _bits(typingctx: Any, x: Any) -> Any:  # pragma: no cover - compiled
    """The IEEE bits of a float64 as an int64 (a bit cast: vectorises, unlike ``frexp``)."""
    if not isinstance(x, types.Float):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        value = context.cast(builder, args[0], signature.args[0], types.float64)
        return builder.bitcast(value, ir.IntType(64))

    return types.int64(x), codegen


@intrinsic
def _from_bits(typingctx: Any, bits: Any) -> Any:  # pragma: no cover - compiled
    """The float64 of the IEEE bits ``bits`` (int64), :func:`_bits`' inverse."""
    if not isinstance(bits, types.Integer):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        value = context.cast(builder, args[0], signature.args[0], types.int64)
        return builder.bitcast(value, ir.DoubleType())

    return types.float64(bits), codegen


# Python twins of the intrinsics, for the interpreted kernels (chain_env._twins): the same bits.
register_twin(_bits, lambda x: np.float64(x).view(np.int64))
register_twin(_from_bits, lambda bits: np.int64(bits).view(np.float64))


# Inlined into its callers' numba IR: LLVM's inliner leaves a function this size (two
# divisions) a call, which stops the callers' loops from vectorising. The inlined divisions
# take the caller's error model: callers compile with error_model="numpy" (no ZeroDivisionError
# check, which would branch; log1p(-1) divides by zero on purpose).
@njit(inline="always", **JIT)
def log1p(x: float) -> float:  # pragma: no cover - compiled
    """``log(1 + x)``, branch-free: fdlibm's algorithm (musl's ``log1p``), selects for its tests.

    ``1 + x = 2^k (1 + f)`` with ``1 + f`` in ``[sqrt(2) / 2, sqrt(2))``: ``k`` and ``1 + f``
    from the bits of ``u = 1 + x`` (the high word shifted so that the exponent field rounds at
    ``sqrt(2)``), ``c = (1 + x - u) / u`` the first-order correction for the rounding of ``u``
    (exact: ``u - x`` or ``u - 1`` is, by Sterbenz's lemma); ``f = x``, ``k = 0`` where ``1 + x``
    is already in the interval. ``log(1 + f) = f - f^2 / 2 + s (f^2 / 2 + R(s^2))``,
    ``s = f / (2 + f)``, then ``+ k ln 2`` in two parts. ``+-0``, ``inf`` and NaN return ``x``,
    ``-1`` gives ``-inf`` and ``x < -1`` NaN, as the C library's.
    """
    u = 1.0 + x
    ubits = _bits(u)
    # High word + (1.0's - sqrt(2) / 2's): the exponent field is now k of u / sqrt(2) rounded down.
    high = (ubits >> 32) + (0x3FF00000 - 0x3FE6A09E)
    k = (high >> 20) - 0x3FF
    # For k >= 2 (x >= 1) u - x is exact, below u - 1 is; the rounding no longer matters (and c
    # would underflow) once k >= 54. One division either way: a select, not a branch.
    c = 1.0 - (u - x) if k >= 2 else x - (u - 1.0)
    c = (c if k < 54 else 0.0) / u
    reduced = _from_bits((((high & 0xFFFFF) + 0x3FE6A09E) << 32) | (ubits & 0xFFFFFFFF))
    near = -_NEAR_LOW < x < _NEAR_HIGH
    f = x if near else reduced - 1.0
    c = 0.0 if near else c
    dk = 0.0 if near else np.float64(k)
    hfsq = 0.5 * f * f
    s = f / (2.0 + f)
    z = s * s
    w = z * z
    t1 = w * (_LG2 + w * (_LG4 + w * _LG6))
    t2 = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7)))
    y = s * (hfsq + (t2 + t1)) + (dk * _LN2_LO + c) - hfsq + f + dk * _LN2_HI
    y = x if x == 0.0 or not x < math.inf else y  # +-0 (sign kept), inf, NaN
    y = -math.inf if x == -1.0 else y
    return math.nan if x < -1.0 else y


@njit(**JIT)
def norm(a: float, b: float) -> float:  # pragma: no cover - compiled
    """``hypot(a, b)`` (scalar use)."""
    s = a * a + b * b
    if SQ_LOW < s < SQ_HIGH:
        return math.sqrt(s)
    return math.hypot(a, b)


@intrinsic
def next_double(typingctx: Any, function: Any, state: Any) -> Any:  # pragma: no cover - compiled
    """``double (*function)(void *state)`` called on ``state``: one bit generator draw in [0, 1).

    Both arguments are integers: the addresses of a bit generator's ``next_double`` and of its
    state (``BitGenerator.ctypes.next_double`` and ``.state_address``). The caller keeps the
    bit generator alive and passes only non-zero addresses.
    """
    if not (isinstance(function, types.Integer) and isinstance(state, types.Integer)):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        void_p = ir.IntType(8).as_pointer()
        prototype = ir.FunctionType(ir.DoubleType(), [void_p])
        callee = builder.inttoptr(args[0], prototype.as_pointer())
        return builder.call(callee, [builder.inttoptr(args[1], void_p)])

    return types.float64(function, state), codegen


_DRAW = ctypes.CFUNCTYPE(ctypes.c_double, ctypes.c_void_p)


@functools.cache
def _draw_function(function: int) -> Any:
    return _DRAW(function)


def _next_double_twin(function: int, state: int) -> np.float64:
    """:func:`next_double` from Python: the same C function on the same state, by ctypes."""
    return np.float64(_draw_function(int(function))(int(state)))


register_twin(next_double, _next_double_twin)
