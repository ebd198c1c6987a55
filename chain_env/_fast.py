"""Compiled step kernels shared by the single and the vector environment (numba).

One set of kernels advances ``m`` chains at once: the single env
(:class:`~chain_env.envs.nlink_chain.NLinkChainEnv`) runs them with ``m = 1``, the vector env
(:class:`~chain_env.envs.vector.NLinkChainVectorEnv`) with ``m = num_envs``. A chain's results
depend only on its own state and action, through the same float64 operations in the same
order whatever ``m`` is (numba compiles without fast-math: no reassociation, no fused
multiply-add, so a vectorised loop computes what its scalar remainder computes), hence the
vector env equals ``m`` single envs bit for bit by construction; ``tests/test_vector.py``
checks it.

State layout
    Structure of arrays, one column per chain, so that the stages are loops over the chains
    that LLVM vectorises. ``F`` (float64, ``(7n + 5, m)``, :func:`float_rows`):

    ==================  ==================================================================
    rows                content
    ==================  ==================================================================
    ``[0, n)``          joint angles ``q_i`` [rad], unwrapped
    ``[n, 2n)``         ``cos q_i`` (recomputed from ``q_i`` whenever it changes)
    ``[2n, 3n)``        ``sin q_i``
    ``[3n, 4n)``        ``cos theta_i``, ``theta_i = q_0 + ... + q_i`` (cyclic mode)
    ``[4n, 5n)``        ``sin theta_i`` (cyclic mode)
    ``[5n, 7n)``        joint ``i``'s position ``p_i`` at rows ``5n + 2i``, ``5n + 2i + 1``
                        (cyclic mode; valid up to the lowest joint moved since a rebuild)
    ``7n + END``        end point ``p_n`` (x, y)
    ``7n + TARGET``     target ``t`` (x, y)
    ``7n + ERROR``      error ``|p_n - t|``
    ==================  ==================================================================

    ``I`` (int64, ``(INT_ROWS, m)``): ``CYCLES``, ``UPDATES`` (joint updates), ``NEXT`` (the
    joint the next cyclic step moves), ``PASS_END`` (the last joint of the current pass),
    ``LOW`` (the lowest joint moved since the positions were rebuilt) and ``SKIP`` (set by
    the vector env for a sub-env that it resets after the step). ``P``: :func:`new_params`.
    ``W`` (float64, ``(scratch_rows(n), m)``): the stages' scratch, a separate array so that
    the vectorised loops need few run-time alias checks.

Arithmetic (against :func:`chain_env.task.build_observation`, the reference)
    * ``sin``/``cos``: a Cody-Waite reduction by ``pi / 2`` in three parts and fdlibm's
      kernels, branch-free so that it vectorises (:func:`_sincos`); within 2 float64 ulp of
      the C library for ``|x| <= 1e6`` rad, the C library itself beyond. ``tanh``: Cephes'
      rational form below 0.625, ``1 - 2 / (e^{2|x|} + 1)`` above with a reduced Taylor
      ``exp`` (:func:`_tanh`), within 3 ulp. The error is ``sqrt(dx^2 + dy^2)`` (``hypot``
      where the squares would under- or overflow).
    * Link directions are complex products of the ``(cos q_i, sin q_i)`` rows (no second
      trigonometric pass) and lengths are divided by ``L`` as products with ``1 / L``.
    * Joints mode moves every joint: ``n`` ``sincos`` per step, O(n).
    * Cyclic mode is amortised O(1) per step, the CCD kernel's trick: the schedule walks
      down the joints within a pass, and the joints below the moved joint ``j`` keep their
      positions, so a step computes one ``sincos`` (of the new ``q_j``), rotates the end point
      about ``p_j`` by the complex ratio of the new and the old ``(cos q_j, sin q_j)`` and
      updates only joint ``j``'s observation entries. The joint positions and the end point
      are rebuilt from the cached rows once per pass (when the next pivot has moved), from the
      lowest joint moved, which also stops any drift of the end point.

    So the end point equals :func:`chain_env.kinematics.forward_kinematics` of ``q`` within
    ~1e-12 (a few ulp per link and per rotation since the last rebuild;
    ``tests/test_vector.py`` pins it over 1e5 steps), ``q`` itself is exact (the sum of the
    clipped, scaled actions), and the observation, rounded once to float32 from those float64
    values, equals :func:`~chain_env.task.build_observation` bit for bit almost always and
    within one float32 ulp always (``tests/test_env.py`` pins both).

Every kernel checks the actions (finite) before it changes anything, so a rejected action
leaves the state untouched.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from chain_env.task import FINE_SCALE

__all__ = [
    "CYCLES",
    "END",
    "ERROR",
    "INT_ROWS",
    "LOW",
    "NEXT",
    "PASS_END",
    "SKIP",
    "TARGET",
    "UPDATES",
    "float_rows",
    "new_params",
    "reset_rows",
    "scratch_rows",
    "step_batch",
    "step_single",
]

# --- layout (module docstring) ---------------------------------------------------------------
CYCLES, UPDATES, NEXT, PASS_END, LOW, SKIP = range(6)  # rows of I
INT_ROWS = 6
END, TARGET, ERROR = 0, 2, 4  # rows 7n + offset of F
# Rows of the scratch W: the 10 task rows of the observation, the cyclic move's new angle
# and its sin and cos, then the n actions (transposed).
_TASK, _NEW, _ACTIONS = 0, 10, 13
# Entries of P before the link lengths.
_MAX_STEP, _INV_TOTAL, _INV_FINE, _EPS, _CYCLIC, _ICCD = range(6)
_PARAMS = 6

# --- elementary functions ----------------------------------------------------------------
_TRIG_LIMIT = 1.0e6  # [rad] beyond it the 3-part reduction loses bits: use the C library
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
# sqrt(dx^2 + dy^2) is exact enough (1 ulp) unless the squares under- or overflow.
_SQ_LOW = 1e-280
_SQ_HIGH = 1e280

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


def float_rows(n: int) -> int:
    """Number of rows of the float state ``F`` of ``n``-link chains."""
    return 7 * n + 5


def scratch_rows(n: int) -> int:
    """Number of rows of the kernels' float scratch ``W`` for ``n``-link chains."""
    return _ACTIONS + n


def new_params(
    link_lengths: npt.NDArray[np.float64],
    max_step: float,
    error_limit: float,
    cyclic: bool,
    iccd: bool,
) -> npt.NDArray[np.float64]:
    """The constant vector ``P`` of the kernels.

    Args:
        link_lengths: Shape ``(n,)``.
        max_step: Largest joint change per step [rad].
        error_limit: ``eps``.
        cyclic: Cyclic action mode (else joints mode).
        iccd: iCCD schedule (else CCD; cyclic mode only).

    Returns:
        Shape ``(6 + n,)``.
    """
    total = float(np.sum(link_lengths))
    head = [max_step, 1.0 / total, 1.0 / (FINE_SCALE * error_limit), error_limit, cyclic, iccd]
    return np.concatenate((np.array(head, dtype=np.float64), link_lengths)).astype(np.float64)


@njit(**_JIT)
def _clip(value: float, low: float, high: float) -> float:  # pragma: no cover - compiled
    # Selects, not branches, so that the loops that use it vectorise; NaN cannot reach here.
    value = low if value < low else value
    return high if value > high else value


@njit(**_JIT)
def _sincos(x: float) -> tuple[float, float]:  # pragma: no cover - compiled
    """``(sin x, cos x)`` for ``|x| <= _TRIG_LIMIT``, branch-free so that loops vectorise.

    ``k = round(2 x / pi)``, ``r = x - k pi / 2`` in three exact-product steps, fdlibm's
    kernels on ``|r| <= pi / 4``, then the quadrant ``k mod 4`` chosen by arithmetic that is
    exact (products with 1, -0.0 and +-1), not by branches. Beyond the limit the result is
    that of 0 (the callers redo those with the C library), so ``k`` always fits an int64.
    """
    x = x if abs(x) <= _TRIG_LIMIT else 0.0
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


@njit(**_JIT)
def _sincos_checked(x: float) -> tuple[float, float]:  # pragma: no cover - compiled
    """:func:`_sincos` with the C library's functions beyond ``_TRIG_LIMIT`` (scalar use)."""
    if abs(x) > _TRIG_LIMIT:
        return math.sin(x), math.cos(x)
    return _sincos(x)


@njit(**_JIT)
def _tanh(x: float) -> float:  # pragma: no cover - compiled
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


@njit(**_JIT)
def _norm(a: float, b: float) -> float:  # pragma: no cover - compiled
    """``hypot(a, b)`` (scalar use)."""
    s = a * a + b * b
    if _SQ_LOW < s < _SQ_HIGH:
        return math.sqrt(s)
    return math.hypot(a, b)


# --- stages (loops over the chains r = 0 .. m-1) ----------------------------------------------


@njit(**_JIT)
def _load_actions(A: np.ndarray, W: np.ndarray) -> int:  # pragma: no cover - compiled
    """Copy the actions ``(m, w)`` into rows ``_ACTIONS + i`` of ``W``; the first bad row.

    Transposed, so that the stages' loops over the chains vectorise. Returns the first row
    with a NaN or inf, or -1; only scratch is written, so a rejected batch changes no state.
    """
    bad = 0
    for r in range(A.shape[0]):
        for i in range(A.shape[1]):
            a = np.float64(A[r, i])
            bad += not math.isfinite(a)
            W[_ACTIONS + i, r] = a
    if bad == 0:
        return -1
    for r in range(A.shape[0]):
        for i in range(A.shape[1]):
            if not math.isfinite(A[r, i]):
                return r
    return -1  # unreachable


@njit(**_JIT)
def _angle_cosines(F: np.ndarray, n: int, m: int) -> None:  # pragma: no cover - compiled
    """Rows ``cos q_i``, ``sin q_i`` of every chain from ``q`` (one vectorised loop)."""
    big = 0
    for i in range(n):
        for r in range(m):
            q = F[i, r]
            s, c = _sincos(q)
            big += abs(q) > _TRIG_LIMIT
            F[n + i, r] = c
            F[2 * n + i, r] = s
    if big:
        for i in range(n):
            for r in range(m):
                q = F[i, r]
                if abs(q) > _TRIG_LIMIT:
                    F[n + i, r] = math.cos(q)
                    F[2 * n + i, r] = math.sin(q)


@njit(**_JIT)
def _rebuild(F: np.ndarray, P: np.ndarray, r: int, n: int, low: int) -> None:  # pragma: no cover
    """Directions and positions of links ``low .. n-1`` of chain ``r`` (end point included).

    ``theta_i``'s direction is ``theta_{i-1}``'s times ``(cos q_i, sin q_i)``; joints
    ``0 .. low`` and links ``0 .. low-1`` are unchanged and read from the state.
    """
    if low == 0:
        c = 1.0
        s = 0.0
    else:
        c = F[3 * n + low - 1, r]
        s = F[4 * n + low - 1, r]
    x = F[5 * n + 2 * low, r]
    y = F[5 * n + 2 * low + 1, r]
    for i in range(low, n):
        cq = F[n + i, r]
        sq = F[2 * n + i, r]
        if i == 0:
            c = cq
            s = sq
        else:
            c, s = c * cq - s * sq, s * cq + c * sq
        F[3 * n + i, r] = c
        F[4 * n + i, r] = s
        length = P[_PARAMS + i]
        x += length * c
        y += length * s
        F[5 * n + 2 * i + 2, r] = x  # row 7n, 7n + 1 for i = n - 1: the end point
        F[5 * n + 2 * i + 3, r] = y


@njit(**_JIT)
def _end_points(F: np.ndarray, P: np.ndarray, n: int, m: int) -> None:  # pragma: no cover
    """End point of every chain, :func:`_rebuild`'s sums vectorised (joints mode).

    Only the end point is kept: the direction accumulators use the rows of link 0.
    """
    C = 3 * n
    S = 4 * n
    X = 7 * n
    Y = 7 * n + 1
    length = P[_PARAMS]
    for r in range(m):
        c = F[n, r]
        s = F[2 * n, r]
        F[C, r] = c
        F[S, r] = s
        F[X, r] = 0.0 + length * c
        F[Y, r] = 0.0 + length * s
    for i in range(1, n):
        length = P[_PARAMS + i]
        for r in range(m):
            cq = F[n + i, r]
            sq = F[2 * n + i, r]
            pc = F[C, r]
            ps = F[S, r]
            c = pc * cq - ps * sq
            s = ps * cq + pc * sq
            F[C, r] = c
            F[S, r] = s
            F[X, r] = F[X, r] + length * c
            F[Y, r] = F[Y, r] + length * s


@njit(**_JIT)
def _finish(
    F: np.ndarray, P: np.ndarray, W: np.ndarray, n: int, r0: int, r1: int
) -> None:  # pragma: no cover - compiled
    """Error and the 8 task rows of the observation of chains ``r0 .. r1-1``, into ``W``.

    Vectorised: the results go to contiguous float64 rows of the scratch (a separate array,
    so that LLVM needs few run-time alias checks); :func:`_store_observation` copies them into
    the (row-major) observation.
    """
    inv = P[_INV_TOTAL]
    inv_fine = P[_INV_FINE]
    X = 7 * n
    T = _TASK
    odd = 0
    for r in range(r0, r1):
        x = F[X, r]
        y = F[X + 1, r]
        tx = F[X + 2, r]
        ty = F[X + 3, r]
        dx = tx - x
        dy = ty - y
        W[T, r] = _clip(x * inv, -1.0, 1.0)
        W[T + 1, r] = _clip(y * inv, -1.0, 1.0)
        W[T + 2, r] = _clip(tx * inv, -1.0, 1.0)
        W[T + 3, r] = _clip(ty * inv, -1.0, 1.0)
        W[T + 4, r] = _clip(dx * inv, -2.0, 2.0)
        W[T + 5, r] = _clip(dy * inv, -2.0, 2.0)
        W[T + 6, r] = _tanh(dx * inv_fine)
        W[T + 7, r] = _tanh(dy * inv_fine)
        s = dx * dx + dy * dy
        odd += not (_SQ_LOW < s < _SQ_HIGH)
        F[X + 4, r] = math.sqrt(s)
    if odd:
        for r in range(r0, r1):
            dx = F[X + 2, r] - F[X, r]
            dy = F[X + 3, r] - F[X + 1, r]
            F[X + 4, r] = _norm(dx, dy)


@njit(**_JIT)
def _pivot_rows(
    F: np.ndarray,
    I: np.ndarray,  # noqa: E741
    W: np.ndarray,
    n: int,
    r0: int,
    r1: int,
) -> None:  # pragma: no cover - compiled
    """The last two cyclic rows (direction from ``p_n - p_j`` to ``t - p_j``) into ``W``."""
    X = 7 * n
    T = _TASK
    for r in range(r0, r1):
        j = I[NEXT, r]
        px = F[5 * n + 2 * j, r]
        py = F[5 * n + 2 * j + 1, r]
        ux = F[X, r] - px
        uy = F[X + 1, r] - py
        wx = F[X + 2, r] - px
        wy = F[X + 3, r] - py
        cross = ux * wy - uy * wx
        dot = ux * wx + uy * wy
        norm = _norm(cross, dot)
        if norm > 0.0:
            W[T + 8, r] = dot / norm
            W[T + 9, r] = cross / norm
        else:
            W[T + 8, r] = 1.0
            W[T + 9, r] = cross


@njit(**_JIT)
def _store_observation(
    F: np.ndarray,
    I: np.ndarray,  # noqa: E741
    W: np.ndarray,
    obs: np.ndarray,
    n: int,
    r0: int,
    r1: int,
    angles: bool,
) -> None:  # pragma: no cover - compiled
    """Copy the task rows (and, if ``angles``, every ``cos``/``sin q_i``) into ``obs``."""
    T = _TASK
    rows = 10 if obs.shape[1] > 2 * n + 8 else 8
    for r in range(r0, r1):
        if I[SKIP, r]:
            continue
        if angles:
            for i in range(n):
                obs[r, i] = F[n + i, r]
                obs[r, n + i] = F[2 * n + i, r]
        for k in range(8):
            obs[r, 2 * n + k] = W[T + k, r]
        if rows == 10:
            obs[r, 3 * n + 8] = W[T + 8, r]
            obs[r, 3 * n + 9] = W[T + 9, r]


@njit(**_JIT)
def _move_joints(
    F: np.ndarray,
    I: np.ndarray,  # noqa: E741
    P: np.ndarray,
    W: np.ndarray,
    n: int,
    m: int,
) -> None:  # pragma: no cover - compiled
    """Joints mode: ``q_i += clip(a_i, -1, 1) * max_step`` for every chain not skipped.

    The actions are read from the scratch, transposed (rows ``_ACTIONS + i``), so that the
    update vectorises.
    """
    max_step = P[_MAX_STEP]
    U = _ACTIONS
    for i in range(n):
        for r in range(m):
            delta = _clip(W[U + i, r], -1.0, 1.0) * max_step
            delta = 0.0 if I[SKIP, r] else delta
            q = F[i, r]
            moved = delta != 0.0
            F[i, r] = q + delta if moved else q
            I[UPDATES, r] += moved
    for r in range(m):
        I[CYCLES, r] += not I[SKIP, r]


@njit(**_JIT)
def _move_cyclic(
    F: np.ndarray,
    I: np.ndarray,  # noqa: E741
    P: np.ndarray,
    W: np.ndarray,
    obs: np.ndarray,
    n: int,
    m: int,
) -> None:  # pragma: no cover - compiled
    """Cyclic mode: move each chain's scheduled joint (action in row ``_ACTIONS`` of ``W``).

    Three passes over the chains: the new angles, their ``sincos`` (vectorised), then per
    chain the rotation of the end point (or the rebuild at a pass end), the schedule and the
    observation entries of the moved and the next joint.
    """
    max_step = P[_MAX_STEP]
    iccd = P[_ICCD] != 0.0
    N = _NEW  # scratch rows: new angle, its sin, its cos
    for r in range(m):
        j = I[NEXT, r]
        delta = _clip(W[_ACTIONS, r], -1.0, 1.0) * max_step
        delta = 0.0 if I[SKIP, r] else delta
        W[N, r] = F[j, r] + delta if delta != 0.0 else F[j, r]
    big = 0
    for r in range(m):
        q = W[N, r]
        s, c = _sincos(q)
        big += abs(q) > _TRIG_LIMIT
        W[N + 1, r] = s
        W[N + 2, r] = c
    if big:
        for r in range(m):
            q = W[N, r]
            if abs(q) > _TRIG_LIMIT:
                W[N + 1, r] = math.sin(q)
                W[N + 2, r] = math.cos(q)
    hot = 2 * n + 8
    for r in range(m):
        if I[SKIP, r]:
            continue
        j = I[NEXT, r]
        low = I[LOW, r]
        # Counted when the change is not zero, even if it is below q_j's last bit.
        moved = _clip(W[_ACTIONS, r], -1.0, 1.0) * max_step != 0.0
        rc = 1.0
        rs = 0.0
        if moved:
            F[j, r] = W[N, r]
            sn = W[N + 1, r]
            cn = W[N + 2, r]
            co = F[n + j, r]
            so = F[2 * n + j, r]
            F[n + j, r] = cn
            F[2 * n + j, r] = sn
            obs[r, j] = cn
            obs[r, n + j] = sn
            # Rotation by the effective change q_new - q_old: (cn + i sn) / (co + i so).
            rc = cn * co + sn * so
            rs = sn * co - cn * so
            if j < low:
                low = j
        last = I[PASS_END, r]
        if j > last:
            nj = j - 1
        else:  # the pass ends: the next starts at joint n - 1
            nj = n - 1
            if iccd:  # pass k + 1 goes one joint further down (after pass n: pass 1 again)
                I[PASS_END, r] = last - 1 if last > 0 else n - 1
        I[NEXT, r] = nj
        if nj >= low:  # the next pivot has moved (a pass ends): rebuild from the lowest moved
            _rebuild(F, P, r, n, low)
            low = n
        elif moved:  # joints 0 .. j keep their place: rotate the end point about p_j
            px = F[5 * n + 2 * j, r]
            py = F[5 * n + 2 * j + 1, r]
            ux = F[7 * n, r] - px
            uy = F[7 * n + 1, r] - py
            F[7 * n, r] = px + (rc * ux - rs * uy)
            F[7 * n + 1, r] = py + (rs * ux + rc * uy)
        I[LOW, r] = low
        obs[r, hot + j] = 0.0
        obs[r, hot + nj] = 1.0
        I[UPDATES, r] += moved
        I[CYCLES, r] += 1


@njit(**_JIT)
def _advance(
    F: np.ndarray,
    I: np.ndarray,  # noqa: E741
    P: np.ndarray,
    W: np.ndarray,
    obs: np.ndarray,
    m: int,
) -> None:  # pragma: no cover - compiled
    """One step of the ``m`` chains, with their actions already in ``W`` (transposed)."""
    n = P.shape[0] - _PARAMS
    cyclic = P[_CYCLIC] != 0.0
    if cyclic:
        _move_cyclic(F, I, P, W, obs, n, m)
    else:
        _move_joints(F, I, P, W, n, m)
        _angle_cosines(F, n, m)
        _end_points(F, P, n, m)
    _finish(F, P, W, n, 0, m)
    if cyclic:
        _pivot_rows(F, I, W, n, 0, m)
    _store_observation(F, I, W, obs, n, 0, m, not cyclic)


# --- entry points ------------------------------------------------------------------------------


@njit(**_JIT)
def reset_rows(
    F: np.ndarray,
    I: np.ndarray,  # noqa: E741
    P: np.ndarray,
    W: np.ndarray,
    obs: np.ndarray,
    rows: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Start the episodes of chains ``rows`` from the ``q`` and target already in ``F``.

    Rebuilds every cached row, the error and the whole observation row; resets the counters
    and the schedule (joint ``n - 1``, pass 1) and clears the skip flag.
    """
    n = P.shape[0] - _PARAMS
    cyclic = P[_CYCLIC] != 0.0
    for k in range(rows.shape[0]):
        r = rows[k]
        for i in range(n):
            s, c = _sincos_checked(F[i, r])
            F[n + i, r] = c
            F[2 * n + i, r] = s
            obs[r, i] = c
            obs[r, n + i] = s
        F[5 * n, r] = 0.0
        F[5 * n + 1, r] = 0.0
        _rebuild(F, P, r, n, 0)
        I[CYCLES, r] = 0
        I[UPDATES, r] = 0
        I[NEXT, r] = n - 1
        I[PASS_END, r] = n - 1 if P[_ICCD] != 0.0 else 0
        I[LOW, r] = n
        I[SKIP, r] = 0
        if cyclic:
            for i in range(n):
                obs[r, 2 * n + 8 + i] = 1.0 if i == n - 1 else 0.0
        _finish(F, P, W, n, r, r + 1)
        if cyclic:
            _pivot_rows(F, I, W, n, r, r + 1)
        _store_observation(F, I, W, obs, n, r, r + 1, False)


@njit(**_JIT)
def step_batch(
    F: np.ndarray,
    I: np.ndarray,  # noqa: E741
    P: np.ndarray,
    W: np.ndarray,
    A: np.ndarray,
    obs: np.ndarray,
    flags: np.ndarray,
    values: np.ndarray,
    counters: np.ndarray,
    max_cycles: int,
    time_limit: int,
) -> int:  # pragma: no cover - compiled
    """One step of every chain whose skip flag is clear (the vector env), and its outputs.

    Args:
        F: Float state ``(7n + 5, m)``, updated.
        I: Integer state ``(6, m)``, updated.
        P: Constants (:func:`new_params`).
        W: Scratch ``(scratch_rows(n), m)``.
        A: Actions ``(m, n)`` (joints mode) or ``(m, 1)`` (cyclic mode), float32 or
            float64, read in float64, never written.
        obs: Observations ``(m, size)`` float32, updated in place (skipped rows untouched).
        flags: Output bool ``(k, m)``, ``k >= 3``: terminated (``error < eps``), truncated
            (``cycles >= max_cycles`` without termination, or ``cycles >= time_limit``),
            both ``False`` for skipped chains, and ``error < eps``; rows ``3 ..`` are set to
            ``True`` (the info's masks).
        values: Output float64 ``(3m,)``: the errors, then the end points ``(m, 2)``.
        counters: Output int64 ``(3, m)``: cycles, joint updates, next joint.
        max_cycles: The env's cycle cap.
        time_limit: ``max_episode_steps`` (``TimeLimit`` semantics), or a huge number.

    Returns:
        -1, or the first row of ``A`` with a NaN or inf (then nothing has changed).
    """
    bad = _load_actions(A, W)
    if bad >= 0:
        return bad
    m = A.shape[0]
    _advance(F, I, P, W, obs, m)
    n = P.shape[0] - _PARAMS
    eps = P[_EPS]
    for r in range(m):
        live = I[SKIP, r] == 0
        cycles = I[CYCLES, r]
        error = F[7 * n + ERROR, r]
        done = error < eps
        flags[0, r] = live and done
        flags[1, r] = live and ((not done and cycles >= max_cycles) or cycles >= time_limit)
        flags[2, r] = done
        for k in range(3, flags.shape[0]):
            flags[k, r] = True
        values[r] = error
        values[m + 2 * r] = F[7 * n + END, r]
        values[m + 2 * r + 1] = F[7 * n + END + 1, r]
        counters[0, r] = cycles
        counters[1, r] = I[UPDATES, r]
        counters[2, r] = I[NEXT, r]
    return -1


@njit(**_JIT)
def step_single(
    F: np.ndarray,
    I: np.ndarray,  # noqa: E741
    P: np.ndarray,
    W: np.ndarray,
    action: np.ndarray,
    obs: np.ndarray,
) -> tuple[int, float, int]:  # pragma: no cover - compiled
    """One step of a single chain (``m = 1``): the single env's kernel.

    Args:
        F: Float state ``(8n + 15, 1)``.
        I: Integer state ``(6, 1)``.
        P: Constants (:func:`new_params`).
        W: Scratch ``(scratch_rows(n), 1)``.
        action: ``(n,)`` or ``(1,)``, float32 or float64, never written.
        obs: ``(1, size)`` float32, updated in place.

    Returns:
        ``(joint updates since the reset, error, next joint)``, or ``(-1, nan, -1)`` without
        any change if the action has a NaN or inf.
    """
    for i in range(action.shape[0]):
        if not math.isfinite(action[i]):
            return -1, math.nan, -1
    for i in range(action.shape[0]):
        W[_ACTIONS + i, 0] = action[i]
    _advance(F, I, P, W, obs, 1)
    n = P.shape[0] - _PARAMS
    return I[UPDATES, 0], F[7 * n + ERROR, 0], I[NEXT, 0]
