"""Properties of the pure kinematics core (``chain_env.kinematics``, "The chain")."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from chain_env import kinematics as kin

ANGLE = st.floats(-4 * math.pi, 4 * math.pi, allow_nan=False, allow_infinity=False)
LENGTH = st.floats(0.05, 5.0, allow_nan=False, allow_infinity=False)


@st.composite
def chains(draw: st.DrawFn, max_links: int = 12) -> tuple[np.ndarray, np.ndarray]:
    n = draw(st.integers(1, max_links))
    q = draw(arrays(np.float64, n, elements=ANGLE))
    lengths = draw(arrays(np.float64, n, elements=LENGTH))
    return q, lengths


@given(chains())
def test_link_lengths_are_preserved(chain: tuple[np.ndarray, np.ndarray]) -> None:
    q, lengths = chain
    p = kin.forward_kinematics(q, lengths)
    assert p.shape == (q.size + 1, 2)
    np.testing.assert_array_equal(p[0], [0.0, 0.0])
    np.testing.assert_allclose(np.hypot(*np.diff(p, axis=0).T), lengths, rtol=1e-12)


@given(chains())
def test_end_point_within_total_length(chain: tuple[np.ndarray, np.ndarray]) -> None:
    q, lengths = chain
    end = kin.end_point(q, lengths)
    assert np.hypot(*end) <= lengths.sum() * (1 + 1e-12)
    # end_point (pairwise sums) and forward_kinematics (running sums) agree to rounding.
    np.testing.assert_allclose(
        end, kin.forward_kinematics(q, lengths)[-1], atol=1e-12 * lengths.sum()
    )


@given(arrays(np.float64, st.integers(1, 20), elements=LENGTH))
def test_straight_chain_ends_at_total_length(lengths: np.ndarray) -> None:
    p = kin.forward_kinematics(np.zeros(lengths.size), lengths)
    np.testing.assert_allclose(p[-1], [lengths.sum(), 0.0], rtol=1e-14)
    np.testing.assert_allclose(p[:, 0], np.concatenate(([0.0], np.cumsum(lengths))))
    np.testing.assert_array_equal(p[:, 1], 0.0)


def test_unit_chain_default_lengths() -> None:
    np.testing.assert_array_equal(kin.forward_kinematics(np.zeros(10))[-1], [10.0, 0.0])
    np.testing.assert_array_equal(kin.end_point(np.zeros(4)), [4.0, 0.0])


@given(chains(), ANGLE)
def test_rotating_the_base_rotates_everything(
    chain: tuple[np.ndarray, np.ndarray], delta: float
) -> None:
    q, lengths = chain
    turned = q.copy()
    turned[0] += delta
    expected = kin.rotate_about(kin.forward_kinematics(q, lengths), np.zeros(2), delta)
    np.testing.assert_allclose(
        kin.forward_kinematics(turned, lengths), expected, atol=1e-9 * lengths.sum()
    )


@given(chains(), st.integers(0, 11), ANGLE)
def test_rotating_a_joint_rotates_the_links_above_it(
    chain: tuple[np.ndarray, np.ndarray], joint: int, delta: float
) -> None:
    q, lengths = chain
    i = joint % q.size
    p = kin.forward_kinematics(q, lengths)
    moved = q.copy()
    moved[i] += delta
    expected = p.copy()
    expected[i + 1 :] = kin.rotate_about(p[i + 1 :], p[i], delta)
    np.testing.assert_allclose(
        kin.forward_kinematics(moved, lengths), expected, atol=1e-9 * lengths.sum()
    )


@given(chains(), st.integers(-3, 3), st.integers(0, 11))
def test_positions_are_two_pi_periodic(
    chain: tuple[np.ndarray, np.ndarray], turns: int, joint: int
) -> None:
    q, lengths = chain
    shifted = q.copy()
    shifted[joint % q.size] += 2 * math.pi * turns
    np.testing.assert_allclose(
        kin.forward_kinematics(shifted, lengths),
        kin.forward_kinematics(q, lengths),
        atol=1e-9 * lengths.sum(),
    )


def test_batched_forward_kinematics_matches_single() -> None:
    rng = np.random.default_rng(7)
    q = rng.uniform(-np.pi, np.pi, (3, 4, 6))
    lengths = rng.uniform(0.5, 2.0, 6)
    batch = kin.forward_kinematics(q, lengths)
    assert batch.shape == (3, 4, 7, 2)
    for idx in np.ndindex(3, 4):
        np.testing.assert_array_equal(batch[idx], kin.forward_kinematics(q[idx], lengths))
    np.testing.assert_allclose(kin.end_point(q, lengths), batch[..., -1, :], atol=1e-12)
    np.testing.assert_allclose(kin.absolute_angles(q), np.cumsum(q, axis=-1))


@given(
    arrays(np.float64, 2, elements=st.floats(-10, 10)),
    arrays(np.float64, 2, elements=st.floats(-10, 10)),
)
def test_signed_angle_rotates_u_onto_w(u: np.ndarray, w: np.ndarray) -> None:
    angle = float(kin.signed_angle(u, w))
    assert -math.pi <= angle <= math.pi
    nu, nw = np.hypot(*u), np.hypot(*w)
    if nu < 1e-6 or nw < 1e-6:
        return
    turned = kin.rotate_about(u, np.zeros(2), angle)
    np.testing.assert_allclose(turned / nu, w / nw, atol=1e-9)


def test_signed_angle_is_zero_for_zero_vectors() -> None:
    assert kin.signed_angle([0.0, 0.0], [1.0, 2.0]) == 0.0
    assert kin.signed_angle([1.0, 2.0], [0.0, 0.0]) == 0.0
    assert kin.signed_angle([0.0, 0.0], [0.0, 0.0]) == 0.0
    assert kin.signed_angle([1.0, 0.0], [-1.0, 0.0]) == pytest.approx(math.pi)
    assert kin.signed_angle([1.0, 0.0], [0.0, 1.0]) == pytest.approx(math.pi / 2)
    assert kin.signed_angle([1.0, 0.0], [0.0, -1.0]) == pytest.approx(-math.pi / 2)


def test_wrap_angle() -> None:
    q = np.array([0.0, math.pi, -math.pi, 3 * math.pi, 7.0, -7.0, -3 * math.pi + 1e-3])
    wrapped = kin.wrap_angle(q)
    # (-pi, pi], the range of atan2: both +pi and -pi map to +pi.
    assert np.all((wrapped > -math.pi) & (wrapped <= math.pi))
    assert wrapped[1] == wrapped[2] == math.pi
    assert wrapped[4] == pytest.approx(7.0 - 2 * math.pi)
    np.testing.assert_allclose(np.cos(wrapped), np.cos(q), atol=1e-12)
    np.testing.assert_allclose(np.sin(wrapped), np.sin(q), atol=1e-12)


def test_reach_limits() -> None:
    assert kin.reach_limits([1.0] * 10) == (0.0, 10.0)
    assert kin.reach_limits([5.0, 1.0, 1.0]) == (3.0, 7.0)
    assert kin.reach_limits([2.0]) == (2.0, 2.0)


def test_count_link_crossings() -> None:
    straight = kin.forward_kinematics(np.zeros(5))
    assert kin.count_link_crossings(straight) == 0
    # A square-ish loop whose fourth link cuts through the first.
    crossing = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [1.0, -1.0]])
    assert kin.count_link_crossings(crossing) == 1
    # Folded exactly back onto itself: links touch, but nothing crosses properly.
    folded = kin.forward_kinematics([0.0, math.pi, math.pi, math.pi])
    assert kin.count_link_crossings(folded) == 0
    with pytest.raises(ValueError, match="shape"):
        kin.count_link_crossings(np.zeros((4, 3)))


@pytest.mark.parametrize(
    ("n_links", "lengths", "match"),
    [
        (0, None, "n_links"),
        (-3, None, "n_links"),
        (2.0, None, "n_links"),
        (True, None, "n_links"),
        ("3", None, "n_links"),
        (3, [1.0, 2.0], r"shape \(3,\)"),
        (3, [1.0, 0.0, 1.0], r"\[0\.0\] at index \[1\]"),
        (3, [1.0, -1.0, 1.0], "-1.0"),
        (2, [1.0, float("nan")], "nan"),
        (2, [1.0, float("inf")], "inf"),
        (2, ["a", "b"], "numbers"),
        (2, 0.0, r"in \[1e-09, 1e\+09\]"),
        (2, 1e154, r"1e\+154"),  # squares of positions would overflow float64
        (2, 1e-300, "1e-300"),
        (100_001, None, r"n_links must be an integer in \[1, 100000\]"),
        (2**70, None, "n_links"),
        (2, True, "numbers"),
        (2, [10**400, 1], "numbers"),
    ],
)
def test_validate_link_lengths_rejects(n_links: object, lengths: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        kin.validate_link_lengths(n_links, lengths)  # type: ignore[arg-type]


def test_validate_link_lengths_accepts() -> None:
    np.testing.assert_array_equal(kin.validate_link_lengths(3), [1.0, 1.0, 1.0])
    np.testing.assert_array_equal(kin.validate_link_lengths(2, 0.5), [0.5, 0.5])
    np.testing.assert_array_equal(kin.validate_link_lengths(np.int64(2), [1, 2]), [1.0, 2.0])
    source = [1.0, 2.0]
    out = kin.validate_link_lengths(2, source)
    out[0] = 9.0
    assert source == [1.0, 2.0]


@pytest.mark.parametrize(
    ("value", "match"),
    [([0.0, 1.0], r"shape \(3,\)"), ([0.0, np.nan, 0.0], "finite"), (["x"] * 3, "numbers")],
)
def test_validate_angles_rejects(value: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        kin.validate_angles(value, 3)


@pytest.mark.parametrize(
    ("value", "match"),
    [("ab", "pair"), ([1.0], "pair"), ([1.0, np.inf], "finite"), ([[1.0, 2.0]], "pair")],
)
def test_validate_point_rejects(value: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        kin.validate_point(value)


def test_kinematics_imports_no_gymnasium() -> None:
    # chain_env/__init__ registers with gymnasium, so sys.modules cannot tell; read the imports.
    tree = ast.parse(Path(kin.__file__).read_text(encoding="utf-8"))
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            imported.add(node.module.split(".")[0])
    assert "numpy" in imported
    assert not imported & {"gymnasium", "gym", "matplotlib", "numba"}
