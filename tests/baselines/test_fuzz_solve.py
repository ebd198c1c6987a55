"""Property-based fuzzing of ``solve`` and ``solve_path``: every input works or is named.

Arguments are drawn from valid values and the audit's hostile ones. Whatever is drawn, the
solve either returns an honest result (``reached`` exactly when the error recomputed by forward
kinematics is under the limit, cycles within the cap, finite numbers) or raises ``ValueError``
naming the argument; nothing else. Valid caps are small so that every example stays fast.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from baselines import METHODS, solve, solve_batch, solve_path
from chain_env.kinematics import end_point
from tests.chain_env.test_fuzz import HOSTILE

ARGUMENTS = {
    "n_links": st.integers(1, 6),
    "max_step_deg": st.floats(1e-9, 360.0),
    "error_limit": st.floats(1e-6, 1.0),
    "max_cycles": st.integers(1, 300),
    "q0": st.lists(st.floats(-10.0, 10.0), min_size=1, max_size=6),
    "link_lengths": st.one_of(st.floats(1e-3, 1e3), st.lists(st.floats(0.1, 10.0), min_size=3)),
}


@st.composite
def solve_arguments(draw: st.DrawFn) -> dict[str, Any]:
    out: dict[str, Any] = {"n_links": draw(ARGUMENTS["n_links"]), "max_step_deg": 10.0}
    out["max_cycles"] = draw(ARGUMENTS["max_cycles"])
    for key in draw(st.lists(st.sampled_from(sorted(ARGUMENTS)), unique=True, max_size=3)):
        out[key] = draw(ARGUMENTS[key]) if draw(st.booleans()) else draw(HOSTILE)
    if isinstance(out.get("max_cycles"), int) and not isinstance(out["max_cycles"], bool):
        # A valid but huge cap on an unreachable target would run for hours: keep it small.
        out["max_cycles"] = min(out["max_cycles"], 300) if out["max_cycles"] > 0 else -1
    return out


def _check_result(result: Any, waypoints: np.ndarray, lengths: Any) -> None:
    assert np.isfinite(result.q).all() and np.isfinite(result.final_error)
    assert 0 <= result.cycles <= result.max_cycles * result.waypoints
    assert result.joint_updates >= 0 and result.position_updates >= 0
    reached_to = waypoints[
        result.waypoints_reached - 1 if result.reached else result.waypoints_reached
    ]
    error = float(np.hypot(*(end_point(result.q, lengths) - reached_to)))
    assert abs(error - result.final_error) <= 1e-9 * max(1.0, error)
    assert result.reached == (result.waypoints_reached == result.waypoints)


@settings(max_examples=200)
@given(
    st.sampled_from(METHODS),
    solve_arguments(),
    st.one_of(
        st.sampled_from([1, 2, 3]),
        st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0)),
        HOSTILE,
    ),
)
def test_solve(method: str, kwargs: dict[str, Any], target: Any) -> None:
    n, step = kwargs.pop("n_links"), kwargs.pop("max_step_deg")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # unreachable targets warn
        try:
            result = solve(method, n, target, step, **kwargs)
        except ValueError as exc:
            names = ("n_links", "max_step_deg", "target", *kwargs)
            assert any(name in str(exc) for name in names), (kwargs, target, str(exc))
            return
    lengths = kwargs.get("link_lengths")
    lengths = None if lengths is None else np.broadcast_to(lengths, (n,))
    from chain_env.task import paper_point

    if isinstance(target, (int, np.integer)) and not isinstance(target, bool):
        point = paper_point(int(target), np.ones(n) if lengths is None else lengths)
    else:
        point = np.asarray(target, dtype=np.float64)
    _check_result(result, point[None, :], lengths)
    assert result.reached == (result.final_error < result.error_limit)


@settings(max_examples=100)
@given(
    st.sampled_from(["ccd", "iccd", "fabrik"]),
    st.integers(1, 5),
    st.one_of(st.sampled_from([1, 2, 3]), HOSTILE),
    st.one_of(st.floats(0.05, 5.0), HOSTILE),
    st.integers(1, 200),
)
def test_solve_path(method: str, n: int, path: Any, spacing: Any, cap: int) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        try:
            result = solve_path(method, n, path, 10.0, spacing=spacing, max_cycles=cap)
        except ValueError as exc:
            assert "path" in str(exc) or "spacing" in str(exc), (path, spacing, str(exc))
            return
    from chain_env.task import paper_path

    is_index = isinstance(path, (int, np.integer)) and not isinstance(path, bool)
    waypoints = paper_path(int(path), np.ones(n), spacing) if is_index else path
    _check_result(result, np.asarray(waypoints, dtype=np.float64), None)


# --- Kinds the env's action check refuses are refused here too (issue 18, item 13) -------------

BAD_KINDS = {
    # kind: (array of the shape, a word of the message)
    "masked": (lambda s: np.ma.masked_array(np.ones(s), mask=np.eye(*s[-2:], dtype=bool)
                                          if len(s) == 2 else np.eye(1, s[0], dtype=bool)[0]),
               "masked"),
    "complex": (lambda s: np.ones(s) + 1j, "complex128"),
    "datetime64": (lambda s: np.ones(s, dtype="datetime64[D]"), "datetime64[D]"),
    "timedelta64": (lambda s: np.ones(s, dtype="timedelta64[s]"), "timedelta64[s]"),
    "str": (lambda s: np.full(s, "1"), "<U1"),
    "str_list": (lambda s: np.full(s, "1").tolist(), "'1'"),
    "bytes": (lambda s: np.full(s, b"1"), "S1"),
    "object": (lambda s: np.ones(s, dtype=object), "object"),
    "bool": (lambda s: np.ones(s, dtype=bool), "bool"),
}  # fmt: skip

N_LINKS = 3
PLACES = {
    # where: (the argument's name, its shape, the call with the bad value)
    "solve-target": ("target", (2,), lambda v: solve("ccd", N_LINKS, v, 10.0)),
    "solve-q0": ("q0", (N_LINKS,), lambda v: solve("ccd", N_LINKS, 1, 10.0, q0=v)),
    "solve-link_lengths": (
        "link_lengths",
        (N_LINKS,),
        lambda v: solve("ccd", N_LINKS, 1, 10.0, link_lengths=v),
    ),
    "solve_path-path": ("path", (4, 2), lambda v: solve_path("ccd", N_LINKS, v, 10.0)),
    "solve_batch-targets": ("targets", (4, 2), lambda v: solve_batch("ccd", N_LINKS, v, 10.0)),
    "solve_batch-q0-rows": (
        "q0",
        (4, N_LINKS),
        lambda v: solve_batch("ccd", N_LINKS, np.ones((4, 2)), 10.0, q0=v),
    ),
    "solve_batch-q0-shared": (
        "q0",
        (N_LINKS,),
        lambda v: solve_batch("jt", N_LINKS, np.ones((4, 2)), 10.0, q0=v),
    ),
}


@pytest.mark.parametrize("kind", sorted(BAD_KINDS))
@pytest.mark.parametrize("place", sorted(PLACES))
def test_kinds_other_than_real_numbers_are_refused(place: str, kind: str) -> None:
    name, shape, call = PLACES[place]
    make, word = BAD_KINDS[kind]
    with pytest.raises(ValueError) as info, warnings.catch_warnings():
        warnings.simplefilter("error")  # no ComplexWarning: refused before any cast
        call(make(shape))
    message = str(info.value)
    assert name in message and word in message, message
    assert len(message) < 1000


def test_real_kinds_give_the_float64_results_bit_for_bit() -> None:
    q0 = np.array([0.25, -0.5, 1.0])
    target = np.array([1.5, 1.25])
    expected = solve("iccd", 3, target, 10.0, q0=q0)
    for q, t in [
        (np.ma.masked_array(q0), np.ma.masked_array(target, mask=[False, False])),
        (q0.astype(np.float32).astype(np.float64).tolist(), target.tolist()),
        (list(q0), tuple(target)),
    ]:
        got = solve("iccd", 3, t, 10.0, q0=q)
        assert got.cycles == expected.cycles and np.array_equal(got.q, expected.q)
    ints = solve_batch("ccd", 3, np.array([[1, 1], [2, 0]]), 10.0, q0=np.zeros(3, np.int8))
    floats = solve_batch("ccd", 3, np.array([[1.0, 1.0], [2.0, 0.0]]), 10.0)
    assert np.array_equal(ints.q, floats.q) and np.array_equal(ints.cycles, floats.cycles)
