"""Pinned conventions of the imufusion boundary: units, frame (NWU), quaternion direction."""

from __future__ import annotations

import numpy as np
import pytest

from vimocap.geometry import geodesic_angle, quat_to_matrix, rot_z
from vimocap.io import ImuRecording, fuse_orientations
from vimocap.io.fusion import acc_to_imufusion, gyr_to_imufusion, quat_from_imufusion

G = 9.81


def _still(n=101, rate=100.0, acc=(0.0, 0.0, G), gyr=(0.0, 0.0, 0.0), mag=None):
    t = np.arange(n) / rate
    return ImuRecording("s", t, acc=np.tile(acc, (n, 1)), gyr=np.tile(gyr, (n, 1)),
                        mag=None if mag is None else np.tile(mag, (n, 1)), rate_hz=rate)


def test_convention_imufusion_still_flat_is_z_up():
    q = fuse_orientations(_still())
    R = quat_to_matrix(q)
    np.testing.assert_allclose(R[:, :, 2], np.tile([0, 0, 1], (101, 1)), atol=1e-6)  # sensor z is up in I


def test_convention_imufusion_maps_sensor_to_global():
    # sensor x axis pointing up (the accelerometer reads +g on x): R_IS @ e_x = up, not R_IS^T
    R = quat_to_matrix(fuse_orientations(_still(acc=(G, 0, 0))))
    np.testing.assert_allclose(R[-1] @ [1, 0, 0], [0, 0, 1], atol=1e-6)


def test_convention_imufusion_gyro_z_positive_one_radian():
    # +1 rad/s about the sensor's z (given in rad/s, imufusion wants deg/s) for 1 s = +1 rad about +z
    R = quat_to_matrix(fuse_orientations(_still(gyr=(0, 0, 1.0))))
    assert np.degrees(geodesic_angle(R[-1], R[0] @ rot_z(1.0))) < 0.01
    rotvec_z = np.arctan2(R[-1][1, 0], R[-1][0, 0]) - np.arctan2(R[0][1, 0], R[0][0, 0])
    assert rotvec_z == pytest.approx(1.0, abs=1e-4)


def test_convention_imufusion_gyro_is_in_the_sensor_frame():
    # a sensor with x up turning about its own (horizontal) z: R_IS(t) = R_IS(0) Rz(t)
    R0 = np.array([[0.0, 0, -1], [0, 1, 0], [1, 0, 0]])  # sensor x -> I's z
    t = np.arange(101) / 100.0
    R_true = R0 @ rot_z(t)
    acc = np.einsum("nji,j->ni", R_true, [0, 0, G])  # specific force seen by the sensor
    rec = ImuRecording("b", t, acc=acc, gyr=np.tile([0, 0, 1.0], (101, 1)), rate_hz=100.0)
    R = quat_to_matrix(fuse_orientations(rec, init_s=0.0))
    err = np.degrees(geodesic_angle(R, R[0] @ np.swapaxes(R_true[0], 0, 1) @ R_true))
    assert err.max() < 0.5


def test_convention_imufusion_magnetometer_gives_nwu():
    # field horizontal part along the sensor's y axis (northern hemisphere: pointing down too):
    # sensor y points north = I's x; I's y is west
    R = quat_to_matrix(fuse_orientations(_still(mag=(0.0, 0.4, -0.9))))
    np.testing.assert_allclose(R[-1] @ [0, 1, 0], [1, 0, 0], atol=1e-5)
    np.testing.assert_allclose(R[-1] @ [1, 0, 0], [0, -1, 0], atol=1e-5)


def test_convention_imufusion_unit_conversions():
    np.testing.assert_allclose(gyr_to_imufusion(np.array([[np.pi, 0, 0]])), [[180, 0, 0]], rtol=1e-6)
    np.testing.assert_allclose(acc_to_imufusion(np.array([[0, 0, 9.80665]])), [[0, 0, 1]], rtol=1e-6)
    np.testing.assert_allclose(quat_from_imufusion(np.array([2.0, 0, 0, 0], dtype=np.float32)), [1, 0, 0, 0])
