"""Pins the geometry conventions of docs/design.md §1 and docs/conventions.md.

Each expected value here is derived by hand (or by scipy with an explicit order translation),
never from the code under test.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from vimocap.geometry import (
    adjoint,
    axis_angle_to_matrix,
    euler_to_matrix,
    exp_twist,
    make_transform,
    matrix_to_euler,
    matrix_to_quat,
    quat_multiply,
    quat_rotate,
    quat_to_matrix,
    quat_wxyz_to_xyzw,
    quat_xyzw_to_wxyz,
    rot_x,
    rot_y,
    rot_z,
    rotation_about_axis,
    twist_from_axis_point,
)

PI = np.pi
DOCS = Path(__file__).resolve().parents[1] / "docs" / "conventions.md"
EX, EY, EZ = np.eye(3)
angle = st.floats(-PI, PI)
finite = st.floats(-1.0, 1.0, allow_nan=False)
quats = st.tuples(finite, finite, finite, finite).map(np.array).filter(lambda q: np.linalg.norm(q) > 0.1)


# --- quaternion order (w, x, y, z) ----------------------------------------------------------


def test_quaternion_is_scalar_first_quarter_turn_about_z_takes_x_to_y():
    a = PI / 2
    q = [np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)]
    np.testing.assert_allclose(quat_to_matrix(q) @ EX, EY, atol=1e-15)
    np.testing.assert_allclose(quat_rotate(q, EX), EY, atol=1e-15)
    np.testing.assert_allclose(quat_to_matrix(q) @ EZ, EZ, atol=1e-15)


@given(angle)
def test_quaternion_about_z_is_rotation_by_plus_a(a):
    q = [np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)]
    np.testing.assert_allclose(quat_to_matrix(q) @ EX, [np.cos(a), np.sin(a), 0.0], atol=1e-15)
    # and the reverse: the matrix of a +a turn about z gives this quaternion (w >= 0 for |a| <= pi)
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    np.testing.assert_allclose(matrix_to_quat(Rz), q, atol=1e-15)


def test_quaternion_about_x_takes_y_to_z():
    a = PI / 2
    np.testing.assert_allclose(quat_to_matrix([np.cos(a / 2), np.sin(a / 2), 0.0, 0.0]) @ EY, EZ, atol=1e-15)


@given(quats)
def test_xyzw_conversion_matches_scipy(q_wxyz):
    q_wxyz = q_wxyz / np.linalg.norm(q_wxyz)
    rot = Rotation.from_quat(quat_wxyz_to_xyzw(q_wxyz))  # scipy is scalar-last
    np.testing.assert_allclose(rot.as_matrix(), quat_to_matrix(q_wxyz), atol=1e-14)
    back = quat_xyzw_to_wxyz(rot.as_quat())
    assert min(np.abs(back - q_wxyz).max(), np.abs(back + q_wxyz).max()) < 1e-14


def test_scipy_as_quat_layout():
    a = 0.7
    q_xyzw = Rotation.from_rotvec([0.0, 0.0, a]).as_quat()
    np.testing.assert_allclose(q_xyzw, [0.0, 0.0, np.sin(a / 2), np.cos(a / 2)], atol=1e-15)  # scipy's layout
    np.testing.assert_allclose(quat_xyzw_to_wxyz(q_xyzw), [np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)], atol=1e-15)


# --- R_ab: maps b coordinates to a, composes by chaining subscripts -------------------------


def test_R_ab_maps_b_coordinates_to_a():
    # Frame b is frame a turned +90 degrees about z: b's x axis is a's y axis.
    R_ab = rot_z(PI / 2)
    np.testing.assert_allclose(R_ab @ EX, EY, atol=1e-15)  # v_b = x_b  ->  v_a = y_a
    # the columns of R_ab are b's axes written in a
    np.testing.assert_allclose(R_ab[:, 0], EY, atol=1e-15)
    np.testing.assert_allclose(R_ab[:, 1], -EX, atol=1e-15)


def test_R_ac_is_R_ab_times_R_bc():
    # c is b turned +90 degrees about b's x axis: c's y axis is b's z axis, which is a's z axis.
    R_ab = rot_z(PI / 2)
    R_bc = rot_x(PI / 2)
    R_ac = R_ab @ R_bc
    np.testing.assert_allclose(R_ac @ EY, EZ, atol=1e-15)
    # c's x axis is b's x axis, which is a's y axis
    np.testing.assert_allclose(R_ac @ EX, EY, atol=1e-15)


@given(quats, quats)
def test_quaternion_composition_follows_R_ab_chaining(q_ab, q_bc):
    q_ac = quat_multiply(q_ab / np.linalg.norm(q_ab), q_bc / np.linalg.norm(q_bc))
    np.testing.assert_allclose(quat_to_matrix(q_ac), quat_to_matrix(q_ab) @ quat_to_matrix(q_bc), atol=1e-14)


def test_elementary_rotations_are_active_right_handed():
    for axis, R, (u, v) in [("x", rot_x, (EY, EZ)), ("y", rot_y, (EZ, EX)), ("z", rot_z, (EX, EY))]:
        np.testing.assert_allclose(R(PI / 2) @ u, v, atol=1e-15)
        np.testing.assert_allclose(rotation_about_axis(axis, PI / 2) @ u, v, atol=1e-15)


# --- Euler: intrinsic = moving axes, extrinsic = fixed axes ---------------------------------


def _R(axis, a):
    return Rotation.from_rotvec(np.asarray(axis, dtype=float) * a).as_matrix()


@given(angle, st.floats(-PI / 2, PI / 2), angle)
def test_intrinsic_zxy_is_Rz_Rx_Ry_about_moving_axes(a0, a1, a2):
    R = euler_to_matrix([a0, a1, a2], "zxy", intrinsic=True)
    np.testing.assert_allclose(R, _R(EZ, a0) @ _R(EX, a1) @ _R(EY, a2), atol=1e-14)
    # the same rotation described with moving axes: z, then the moved x, then the twice-moved y
    R1 = _R(EZ, a0)
    R2 = _R(R1 @ EX, a1) @ R1
    R3 = _R(R2 @ EY, a2) @ R2
    np.testing.assert_allclose(R, R3, atol=1e-14)
    # BVH "Zrotation Xrotation Yrotation" is intrinsic zxy; scipy spells intrinsic in upper case
    np.testing.assert_allclose(R, Rotation.from_euler("ZXY", [a0, a1, a2]).as_matrix(), atol=1e-14)


@given(angle, st.floats(-PI / 2, PI / 2), angle)
def test_extrinsic_zxy_is_Ry_Rx_Rz_about_fixed_axes(a0, a1, a2):
    R = euler_to_matrix([a0, a1, a2], "zxy", intrinsic=False)
    # fixed axes: z first, then the world x, then the world y
    np.testing.assert_allclose(R, _R(EY, a2) @ _R(EX, a1) @ _R(EZ, a0), atol=1e-14)
    np.testing.assert_allclose(R, Rotation.from_euler("zxy", [a0, a1, a2]).as_matrix(), atol=1e-14)


def test_euler_case_is_not_intrinsic_flag():
    ang = [0.3, -0.4, 1.2]
    np.testing.assert_array_equal(euler_to_matrix(ang, "ZXY", intrinsic=False), euler_to_matrix(ang, "zxy", False))
    assert not np.allclose(euler_to_matrix(ang, "zxy", True), euler_to_matrix(ang, "zxy", False))


def test_gimbal_lock_convention_third_angle_zero():
    # pitch exactly +90 degrees in intrinsic xyz: only a0 + a2 is determined
    R = _R(EX, 0.5) @ _R(EY, PI / 2) @ _R(EZ, 0.2)
    ang = matrix_to_euler(R, "xyz")
    assert ang[2] == 0.0
    np.testing.assert_allclose(ang, [0.7, PI / 2, 0.0], atol=1e-14)


# --- twists: (v, w) ordering, v = -w x q ----------------------------------------------------


def test_twist_is_linear_first_with_v_minus_w_cross_q():
    xi = twist_from_axis_point(EZ, [1.0, 0.0, 0.0])
    # -(z x x) = -y
    np.testing.assert_allclose(xi, [0.0, -1.0, 0.0, 0.0, 0.0, 1.0], atol=0)
    # a quarter turn about the vertical line through (1, 0, 0) takes the origin to (1, -1, 0)
    T = exp_twist(xi, PI / 2)
    np.testing.assert_allclose(T[:3, 3], [1.0, -1.0, 0.0], atol=1e-15)


def test_adjoint_ordering_matches_twists():
    # A pure rotation twist about z through the origin, seen from a frame shifted by t:
    # the axis now passes through t, so v = -z x t.
    t = np.array([2.0, 0.0, 0.0])
    xi = adjoint(make_transform(np.eye(3), t)) @ np.array([0, 0, 0, 0, 0, 1.0])
    np.testing.assert_allclose(xi, np.r_[-np.cross(EZ, t), EZ], atol=0)


def test_world_is_z_up_axis_angle_sign():
    # a positive rotation about +z (up) turns x (east, say) towards y: counter-clockwise seen from above
    R = axis_angle_to_matrix(EZ, 0.1)
    assert (R @ EX)[1] > 0


# --- docs ------------------------------------------------------------------------------------


def test_conventions_doc_states_the_conventions():
    text = DOCS.read_text(encoding="utf-8")
    for phrase in ["(w, x, y, z)", "Z up", "(0, 0, -9.81)", "R_ab @ v_b", "R_ac = R_ab @ R_bc",
                   "xi = (v, w)", "Rz(a0) @ Rx(a1) @ Ry(a2)", "Ry(a2) @ Rx(a1) @ Rz(a0)", "radians"]:
        assert phrase in text, phrase


def _doc_blocks():
    return re.findall(r"```python\n(.*?)```", DOCS.read_text(encoding="utf-8"), re.S)


def test_conventions_doc_has_examples():
    assert len(_doc_blocks()) >= 2


@pytest.mark.parametrize("index", range(2))
def test_conventions_doc_examples_run(index):
    code = _doc_blocks()[index]
    assert "assert" in code  # the examples check themselves
    exec(compile(code, f"{DOCS.name}[block {index}]", "exec"), {"__name__": "docs_example"})
