"""Pins the sensor conventions of docs/design.md §3 and docs/conventions.md.

Every expected value is written down by hand from the convention, never computed by the code
under test: ``R_WI @ R_IS = R_WB @ R_BS``; the accelerometer reads the specific force
``R_WS^T (a_W - g_W)`` (a sensor at rest with z up reads +9.81 on z); the gyroscope reads the
angular velocity of S in S (a turn about +z_S at +1 rad/s reads +1 on z).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from vimocap.body import default_humanoid
from vimocap.sensors import ImuPlacement, virtual_imu, virtual_imu_from_derivatives, virtual_orientations

HUMAN = default_humanoid()
D = HUMAN.n_dofs
I3 = np.eye(3)
RZ90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # +90 deg about z
RX90 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # +90 deg about x
RY_M90 = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])  # -90 deg about y: x_S -> +z_B
RX180 = np.diag([1.0, -1.0, -1.0])


def _pelvis(R_BS=I3, position=(0.0, 0.0, 0.0)) -> ImuPlacement:
    return ImuPlacement("s", "pelvis", R_BS, position)


def _dof(name: str) -> int:
    return HUMAN.dof_index(name)


def _motion(t: np.ndarray, **terms):
    """Poses, rates, accelerations for DoFs moving as c0 + c1 t + c2 t^2 (terms: name=(c0, c1, c2))."""
    x = np.zeros((t.size, D))
    xd = np.zeros_like(x)
    xdd = np.zeros_like(x)
    for name, (c0, c1, c2) in terms.items():
        i = _dof(name)
        x[:, i] = c0 + c1 * t + c2 * t * t
        xd[:, i] = c1 + 2 * c2 * t
        xdd[:, i] = 2 * c2
    return x, xd, xdd


def test_root_dofs_are_as_assumed_here():
    # the hand-written expectations below use these axes
    np.testing.assert_array_equal(HUMAN.dof_axis[_dof("root_rz")], [0, 0, 1])
    np.testing.assert_array_equal(HUMAN.dof_axis[_dof("root_rx")], [1, 0, 0])
    np.testing.assert_array_equal(HUMAN.dof_axis[_dof("root_tz")], [0, 0, 1])


def test_orientation_equation_by_hand():
    # pelvis turned +90 deg about z; sensor mounted with R_BS = Rx(90); I turned +90 about z from W
    x = np.zeros(D)
    x[_dof("root_rz")] = math.pi / 2
    R_IS = virtual_orientations(HUMAN, x, [_pelvis(RX90)], R_WI=RZ90)[0]
    # R_WI R_IS = R_WB R_BS  =>  R_IS = Rz90^T Rz90 Rx90 = Rx90
    np.testing.assert_allclose(R_IS, RX90, atol=1e-15)
    R_IS = virtual_orientations(HUMAN, x, [_pelvis(RX90)])[0]
    np.testing.assert_allclose(R_IS, RZ90 @ RX90, atol=1e-15)
    np.testing.assert_allclose(R_IS, [[0, 0, 1], [1, 0, 0], [0, 1, 0]], atol=1e-15)


def test_quaternions_are_scalar_first():
    t = np.linspace(0.0, 1.0, 11)
    sig = virtual_imu_from_derivatives(HUMAN, *_motion(t, root_rz=(0.0, 1.0, 0.0)), t, [_pelvis()])
    # rotation by a = t about +z: q = (cos(a/2), 0, 0, sin(a/2))
    want = np.stack([np.cos(t / 2), 0 * t, 0 * t, np.sin(t / 2)], axis=-1)
    np.testing.assert_allclose(sig.q_IS_wxyz[:, 0], want, atol=1e-15)


@pytest.mark.parametrize(
    ("R_BS", "want"),
    [(I3, (0.0, 0.0, 9.81)), (RX180, (0.0, 0.0, -9.81)), (RY_M90, (9.81, 0.0, 0.0)), (RX90, (0.0, 9.81, 0.0))],
    ids=["z-up", "upside-down", "x-up", "y-up"],
)
def test_specific_force_at_rest(R_BS, want):
    # RX90 maps y_S to +z_B: y_S points up and reads +9.81
    sig = virtual_imu(HUMAN, (np.zeros((3, D)), [0.0, 0.5, 1.0]), [_pelvis(R_BS, (0.1, 0.0, 0.2))], 10.0)
    np.testing.assert_allclose(sig.acc_S[:, 0], np.broadcast_to(want, (sig.n_samples, 3)), atol=1e-12)
    np.testing.assert_allclose(sig.gyr_S, 0.0, atol=1e-15)


def test_specific_force_free_fall_and_upward_acceleration():
    t = np.linspace(0.0, 1.0, 5)
    fall = virtual_imu_from_derivatives(HUMAN, *_motion(t, root_tz=(0.0, 0.0, -9.81 / 2)), t, [_pelvis()])
    np.testing.assert_allclose(fall.acc_S, 0.0, atol=1e-12)  # free fall reads nothing
    up = virtual_imu_from_derivatives(HUMAN, *_motion(t, root_tz=(0.0, 0.0, 1.0)), t, [_pelvis()])  # a = +2 up
    np.testing.assert_allclose(up.acc_S[:, 0], np.broadcast_to([0.0, 0.0, 11.81], (5, 3)), atol=1e-12)
    fwd = virtual_imu_from_derivatives(HUMAN, *_motion(t, root_tx=(0.0, 0.0, 1.5)), t, [_pelvis()])  # a = +3 x
    np.testing.assert_allclose(fwd.acc_S[:, 0], np.broadcast_to([3.0, 0.0, 9.81], (5, 3)), atol=1e-12)


def test_centripetal_acceleration_points_to_the_axis():
    # pelvis turning about world z at w = 2 rad/s; sensor 0.1 m in front of the axis (+x_B), R_BS = I
    t = np.array([0.0])
    sig = virtual_imu_from_derivatives(HUMAN, *_motion(t, root_rz=(0.0, 2.0, 0.0)), t, [_pelvis(I3, (0.1, 0, 0))])
    np.testing.assert_allclose(sig.acc_S[0, 0], [-0.4, 0.0, 9.81], atol=1e-12)  # -w^2 r toward the axis
    np.testing.assert_allclose(sig.gyr_S[0, 0], [0.0, 0.0, 2.0], atol=1e-15)
    # tangential acceleration: angular acceleration 2 rad/s^2 from rest -> +y at r = 0.1 m: 0.2 m/s^2
    sig = virtual_imu_from_derivatives(HUMAN, *_motion(t, root_rz=(0.0, 0.0, 1.0)), t, [_pelvis(I3, (0.1, 0, 0))])
    np.testing.assert_allclose(sig.acc_S[0, 0], [0.0, 0.2, 9.81], atol=1e-12)


@pytest.mark.parametrize(
    ("dof", "R_BS", "want"),
    [
        ("root_rz", I3, (0.0, 0.0, 1.0)),  # about +z_S
        ("root_rz", RY_M90, (1.0, 0.0, 0.0)),  # world z is +x_S
        ("root_rz", RX180, (0.0, 0.0, -1.0)),  # sensor upside down: world z is -z_S
        ("root_rx", RY_M90.T, (0.0, 0.0, 1.0)),  # Ry(+90): z_S along +x_B; turning about world x
    ],
)
def test_gyro_sign(dof, R_BS, want):
    t = np.linspace(0.0, 2.0, 21)
    sig = virtual_imu_from_derivatives(HUMAN, *_motion(t, **{dof: (0.3, 1.0, 0.0)}), t, [_pelvis(R_BS)])
    np.testing.assert_allclose(sig.gyr_S[:, 0], np.broadcast_to(want, (t.size, 3)), atol=1e-14)


def test_gyro_reads_plus_one_through_the_spline_path():
    # the same through virtual_imu: a sampled trajectory turning at +1 rad/s about z_S
    times = np.arange(11) * 0.1
    poses = np.zeros((11, D))
    poses[:, _dof("root_rz")] = times
    sig = virtual_imu(HUMAN, (poses, times), [_pelvis()], 50.0)
    np.testing.assert_allclose(sig.gyr_S[:, 0], np.broadcast_to([0.0, 0.0, 1.0], (sig.n_samples, 3)), atol=1e-12)
