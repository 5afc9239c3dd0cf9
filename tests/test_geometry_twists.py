"""SE(3): transforms, twists (v, w), exponential, product of exponentials, adjoint."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from vimocap.geometry import (
    adjoint,
    exp_so3,
    exp_twist,
    make_transform,
    product_of_exponentials,
    transform_inverse,
    transform_points,
    twist_from_axis_point,
    twist_hat,
    twist_vee,
)

PI = np.pi
finite = st.floats(-1.0, 1.0, allow_nan=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)
points = vec3.map(lambda v: 2.0 * v)  # metres, a body-sized volume
unit3 = vec3.filter(lambda v: np.linalg.norm(v) > 0.1).map(lambda v: v / np.linalg.norm(v))
angles = st.one_of(st.sampled_from([0.0, 1e-12, 1e-9, 1e-5, 0.009, 0.011, PI - 1e-9, PI, -PI]),
                   st.floats(-2 * PI, 2 * PI))
rotations = st.builds(lambda s: Rotation.random(random_state=s).as_matrix(), st.integers(0, 10**6))
transforms = st.builds(lambda R, t: _T(R, t), rotations, points)


def _T(R, t):
    """A 4x4 transform assembled by hand, independently of make_transform."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def _hat4(xi):
    v, w = xi[:3], xi[3:]
    X = np.zeros((4, 4))
    X[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
    X[:3, 3] = v
    return X


# --- transforms ----------------------------------------------------------------------------


@given(rotations, points)
def test_make_transform(R, t):
    np.testing.assert_array_equal(make_transform(R, t), _T(R, t))


def test_make_transform_broadcasts():
    R = Rotation.random(5, random_state=0).as_matrix()
    T = make_transform(R, [1.0, 2.0, 3.0])
    assert T.shape == (5, 4, 4)
    np.testing.assert_array_equal(T[:, :3, 3], np.tile([1.0, 2.0, 3.0], (5, 1)))
    assert make_transform(np.eye(3), np.zeros((2, 7, 3))).shape == (2, 7, 4, 4)


@given(transforms)
def test_transform_inverse(T):
    Ti = transform_inverse(T)
    np.testing.assert_allclose(Ti, np.linalg.inv(T), atol=1e-13)
    np.testing.assert_allclose(Ti @ T, np.eye(4), atol=1e-14)
    np.testing.assert_array_equal(Ti[3], [0, 0, 0, 1.0])


@given(transforms, points)
def test_transform_points_matches_homogeneous_product(T, p):
    np.testing.assert_allclose(transform_points(T, p), (T @ np.append(p, 1.0))[:3], atol=1e-14)


@given(transforms, transforms, points)
def test_transform_composition_convention(T_ab, T_bc, p_c):
    """T_ac = T_ab @ T_bc and p_a = T_ab p_b."""
    p_b = transform_points(T_bc, p_c)
    np.testing.assert_allclose(transform_points(T_ab @ T_bc, p_c), transform_points(T_ab, p_b), atol=1e-13)
    np.testing.assert_allclose(transform_points(transform_inverse(T_bc), p_b), p_c, atol=1e-13)


def test_transform_points_broadcasts():
    rng = np.random.default_rng(1)
    T = make_transform(Rotation.random(4, random_state=1).as_matrix(), rng.normal(size=(4, 3)))
    p = rng.normal(size=(4, 3))
    out = transform_points(T, p)
    np.testing.assert_allclose(out, [transform_points(T[i], p[i]) for i in range(4)])
    many = rng.normal(size=(10, 3))
    assert transform_points(T[0], many).shape == (10, 3)
    assert transform_points(T[:, None], many).shape == (4, 10, 3)


# --- twists --------------------------------------------------------------------------------


@given(unit3, points, st.floats(-3.0, 3.0))
def test_twist_from_axis_point_ordering_and_invariance(w, q, s):
    xi = twist_from_axis_point(w, q)
    assert xi.shape == (6,)
    np.testing.assert_allclose(xi[:3], -np.cross(w, q), atol=1e-15)  # v first
    np.testing.assert_allclose(xi[3:], w, atol=1e-15)  # w last
    # any point on the axis gives the same twist
    np.testing.assert_allclose(twist_from_axis_point(w, q + s * w), xi, atol=1e-14)
    # non-unit axes are normalised
    np.testing.assert_allclose(twist_from_axis_point(3.5 * w, q), xi, atol=1e-14)


def test_twist_from_axis_point_broadcasts():
    w = np.eye(3)
    xi = twist_from_axis_point(w, [1.0, 2.0, 3.0])
    assert xi.shape == (3, 6)
    np.testing.assert_allclose(xi[2], np.r_[-np.cross([0, 0, 1.0], [1.0, 2.0, 3.0]), 0, 0, 1.0])


@given(vec3, vec3, points)
def test_twist_hat_vee(v, w, p):
    xi = np.r_[v, w]
    X = twist_hat(xi)
    np.testing.assert_array_equal(X, _hat4(xi))
    np.testing.assert_array_equal(twist_vee(X), xi)
    # the velocity field of the twist: w x p + v
    np.testing.assert_allclose((X @ np.append(p, 1.0))[:3], np.cross(w, p) + v, atol=1e-15)


@given(unit3, points, angles)
def test_exp_revolute_twist_matches_expm(w, q, theta):
    xi = twist_from_axis_point(w, q)
    np.testing.assert_allclose(exp_twist(xi, theta), expm(_hat4(xi) * theta), atol=1e-13)


@given(vec3, vec3, angles)
def test_exp_general_twist_matches_expm(v, w, theta):
    xi = np.r_[v, w]
    np.testing.assert_allclose(exp_twist(xi, theta), expm(_hat4(xi) * theta), atol=1e-13)


@given(unit3, points, angles, points)
def test_revolute_exp_rotates_about_the_axis(w, q, theta, p):
    """exp(xi theta) p = q + R (p - q), R = exp(hat(w) theta); points on the axis are fixed."""
    T = exp_twist(twist_from_axis_point(w, q), theta)
    R = Rotation.from_rotvec(w * theta).as_matrix()
    np.testing.assert_allclose(T[:3, :3], R, atol=1e-14)
    np.testing.assert_allclose(transform_points(T, p), q + R @ (p - q), atol=1e-13)
    np.testing.assert_allclose(transform_points(T, q + 0.7 * w), q + 0.7 * w, atol=1e-13)


@given(unit3, st.floats(-2.0, 2.0))
def test_prismatic_exp_translates(v, d):
    T = exp_twist(np.r_[v, 0.0, 0.0, 0.0], d)
    np.testing.assert_array_equal(T[:3, :3], np.eye(3))
    np.testing.assert_allclose(T[:3, 3], v * d, atol=1e-15)


@pytest.mark.parametrize("theta", [1e-12, 1e-9, 1e-6, 1e-3])
def test_exp_twist_small_angle_relative_accuracy(theta):
    xi = twist_from_axis_point([0.0, 0.6, 0.8], [0.3, -0.2, 1.1])
    T = exp_twist(xi, theta)
    # Taylor series of the 4x4 exponential: exact to far below rounding for these angles
    X = _hat4(xi) * theta
    series, term = np.eye(4), np.eye(4)
    for k in range(1, 8):
        term = term @ X / k
        series = series + term
    off = ~np.eye(4, dtype=bool)
    off[3] = False
    # entries of size ~theta must be relatively accurate; the diagonal, 1 - O(theta^2), absolutely
    np.testing.assert_allclose(T[off], series[off], rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(T, series, rtol=0, atol=3e-16)


def test_exp_twist_broadcasts():
    rng = np.random.default_rng(2)
    xi = rng.normal(size=(5, 6))
    th = rng.normal(size=(3, 1))
    T = exp_twist(xi, th)
    assert T.shape == (3, 5, 4, 4)
    np.testing.assert_allclose(T[2, 4], expm(_hat4(xi[4]) * th[2, 0]), atol=1e-13)


# --- product of exponentials ---------------------------------------------------------------


@given(st.integers(1, 6), st.integers(0, 10**6))
def test_poe_matches_plain_composition(m, seed):
    rng = np.random.default_rng(seed)
    w = rng.normal(size=(m, 3))
    q = rng.normal(size=(m, 3))
    xis = twist_from_axis_point(w, q)
    xis[rng.random(m) < 0.25, 3:] = 0.0  # some prismatic joints
    thetas = rng.uniform(-PI, PI, size=m)
    T0 = _T(Rotation.random(random_state=seed).as_matrix(), rng.normal(size=3))
    expected = np.eye(4)
    for j in range(m):
        expected = expected @ expm(_hat4(xis[j]) * thetas[j])
    expected = expected @ T0
    np.testing.assert_allclose(product_of_exponentials(xis, thetas, T0), expected, atol=1e-12)


def test_poe_batched_and_edge_cases():
    rng = np.random.default_rng(3)
    B, m = 7, 4
    xis = twist_from_axis_point(rng.normal(size=(m, 3)), rng.normal(size=(m, 3)))
    thetas = rng.normal(size=(B, m))
    T0 = make_transform(np.eye(3), [0.0, 0.0, 1.0])
    out = product_of_exponentials(xis, thetas, T0)
    assert out.shape == (B, 4, 4)
    for b in range(B):
        np.testing.assert_allclose(out[b], product_of_exponentials(xis, thetas[b], T0), atol=1e-14)
    np.testing.assert_allclose(product_of_exponentials(xis, np.zeros(m), T0), T0, atol=0)
    np.testing.assert_array_equal(product_of_exponentials(np.zeros((0, 6)), np.zeros(0), T0), T0)
    np.testing.assert_allclose(product_of_exponentials(xis, thetas[0]),
                               product_of_exponentials(xis, thetas[0], np.eye(4)))


@given(st.floats(-PI, PI), st.floats(-PI, PI), st.floats(0.1, 1.0), st.floats(0.1, 1.0))
def test_poe_planar_two_link_arm(t1, t2, l1, l2):
    """Murray, Li, Sastry's planar arm: the end point is the textbook trigonometric formula."""
    z = [0.0, 0.0, 1.0]
    xis = np.stack([twist_from_axis_point(z, [0.0, 0.0, 0.0]), twist_from_axis_point(z, [l1, 0.0, 0.0])])
    T0 = _T(np.eye(3), [l1 + l2, 0.0, 0.0])
    T = product_of_exponentials(xis, [t1, t2], T0)
    tip = [l1 * np.cos(t1) + l2 * np.cos(t1 + t2), l1 * np.sin(t1) + l2 * np.sin(t1 + t2), 0.0]
    np.testing.assert_allclose(T[:3, 3], tip, atol=1e-14)
    np.testing.assert_allclose(T[:3, :3], Rotation.from_rotvec([0, 0, t1 + t2]).as_matrix(), atol=1e-14)


@given(unit3, unit3, points, st.floats(-PI, PI), st.floats(-PI, PI))
def test_poe_orientation_is_product_of_axis_rotations(w1, w2, q, t1, t2):
    """docs/design.md §2: R_WB(x) = exp(t1 hat(w1)) exp(t2 hat(w2)) R_WB(0), with a shared joint centre."""
    R0 = Rotation.from_rotvec([0.1, 0.2, 0.3]).as_matrix()
    T = product_of_exponentials(twist_from_axis_point(np.stack([w1, w2]), q), [t1, t2], _T(R0, q))
    np.testing.assert_allclose(T[:3, :3], exp_so3(w1 * t1) @ exp_so3(w2 * t2) @ R0, atol=1e-14)
    np.testing.assert_allclose(T[:3, 3], q, atol=1e-13)  # the joint centre does not move


# --- adjoint -------------------------------------------------------------------------------


@given(transforms, vec3, vec3)
def test_adjoint_conjugates_twists(T, v, w):
    xi = np.r_[v, w]
    np.testing.assert_allclose(_hat4(adjoint(T) @ xi), T @ _hat4(xi) @ np.linalg.inv(T), atol=1e-13)


@given(transforms, transforms)
def test_adjoint_is_a_homomorphism(T1, T2):
    np.testing.assert_allclose(adjoint(T1 @ T2), adjoint(T1) @ adjoint(T2), atol=1e-13)
    np.testing.assert_allclose(adjoint(transform_inverse(T1)), np.linalg.inv(adjoint(T1)), atol=1e-12)


@given(transforms, unit3, points, angles)
def test_exp_of_adjoint_twist(T, w, q, theta):
    xi = twist_from_axis_point(w, q)
    np.testing.assert_allclose(exp_twist(adjoint(T) @ xi, theta), T @ exp_twist(xi, theta) @ np.linalg.inv(T),
                               atol=1e-12)


def test_adjoint_batched():
    T = make_transform(Rotation.random(3, random_state=4).as_matrix(), np.random.default_rng(4).normal(size=(3, 3)))
    A = adjoint(T)
    assert A.shape == (3, 6, 6)
    np.testing.assert_array_equal(A[1], adjoint(T[1]))


# --- bad input -----------------------------------------------------------------------------

BAD_T = np.eye(4)
BAD_T[3, 0] = 0.5


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda: make_transform(np.eye(4), np.zeros(3)), "R"),
        (lambda: make_transform(np.eye(3), np.zeros(4)), "t"),
        (lambda: make_transform(np.eye(3), [np.nan, 0, 0]), "t"),
        (lambda: make_transform(np.tile(np.eye(3), (2, 1, 1)), np.zeros((3, 3))), "R batch"),
        (lambda: transform_inverse(np.eye(3)), "T"),
        (lambda: transform_inverse(BAD_T), "T"),
        (lambda: transform_points(np.eye(4), np.zeros(2)), "p"),
        (lambda: transform_points(BAD_T, np.zeros(3)), "T"),
        (lambda: twist_from_axis_point([0.0, 0.0, 0.0], [1.0, 0, 0]), "w"),
        (lambda: twist_from_axis_point([1.0, 0, 0], [1.0, 0]), "q"),
        (lambda: twist_hat(np.zeros(5)), "xi"),
        (lambda: twist_vee(np.eye(3)), "X"),
        (lambda: exp_twist(np.zeros(6), np.nan), "theta"),
        (lambda: exp_twist(np.zeros(3), 1.0), "xi"),
        (lambda: exp_twist(np.zeros((2, 6)), np.zeros(3)), "xi batch"),
        (lambda: product_of_exponentials(np.zeros(6), np.zeros(1), np.eye(4)), "xis"),
        (lambda: product_of_exponentials(np.zeros((3, 6)), np.zeros(2), np.eye(4)), "thetas"),
        (lambda: product_of_exponentials(np.zeros((3, 6)), [0.0, np.inf, 0.0], np.eye(4)), "thetas"),
        (lambda: product_of_exponentials(np.zeros((3, 6)), np.zeros(3), np.eye(3)), "T0"),
        (lambda: product_of_exponentials(np.zeros((3, 6)), np.zeros(3), BAD_T), "T0"),
        (lambda: adjoint(np.eye(6)), "T"),
    ],
)
def test_bad_input_raises_value_error_naming_argument(call, name):
    with pytest.raises(ValueError) as err:
        call()
    msg = str(err.value)
    assert msg.startswith(name + ":") or (name.endswith("batch") and name in msg), msg


def test_shape_messages_state_expected_and_actual():
    with pytest.raises(ValueError, match=r"thetas: expected shape \(\.\.\., m\) with m = 3 .* got \(2,\)"):
        product_of_exponentials(np.zeros((3, 6)), np.zeros(2), np.eye(4))
    with pytest.raises(ValueError, match=r"xi: expected shape \(\.\.\., 6\), got \(3,\)"):
        exp_twist(np.zeros(3), 1.0)
