"""IMU-only knee angle: a synthetic hinge with known flexion, and the real thigh + shank walk."""

from __future__ import annotations

import numpy as np
import pytest

from vimocap.geometry import axis_angle_to_matrix, log_so3, matrix_to_quat, rot_x, rot_y, rot_z
from vimocap.io import ImuRecording, align_recordings, knee_angles, read_xsens_txt, stride_period
from vimocap.io.knee import find_static_period

RATE = 100.0
G = np.array([0.0, 0.0, 9.81])


def _imu(name, R, counter0=0):
    """Ideal gyro (backward differences, as the fusion integrates) and gravity-only accelerometer."""
    n = R.shape[0]
    gyr = np.zeros((n, 3))
    gyr[1:] = log_so3(np.swapaxes(R[:-1], 1, 2) @ R[1:]) * RATE
    acc = np.einsum("nji,j->ni", R, G)
    return ImuRecording(name, np.arange(n) / RATE, acc=acc, gyr=gyr, counter=counter0 + np.arange(n), rate_hz=RATE)


def _synthetic_leg(seconds=8.0):
    t = np.arange(int(seconds * RATE)) / RATE
    walk = np.clip(t - 1.5, 0, None)  # standing still for 1.5 s
    ramp = np.clip(walk / 0.5, 0, 1)
    flex = np.deg2rad(30.0) * (1 - np.cos(2 * np.pi * walk / 1.1)) * ramp  # 0..60 deg, 1.1 s strides
    # thigh: hanging (sensor x down the leg, as in the real data), swinging about the hip
    R_IT0 = rot_z(0.7) @ rot_y(np.pi / 2) @ rot_x(0.1)
    swing = np.deg2rad(20.0) * np.sin(2 * np.pi * walk / 1.1) * ramp
    R_IT = rot_z(0.7)[None] @ axis_angle_to_matrix(np.array([0.0, 1.0, 0.0]), swing) @ rot_z(-0.7)[None] @ R_IT0
    j_T = np.array([0.3, 0.1, -0.95])
    j_T /= np.linalg.norm(j_T)
    R_TS0 = rot_x(0.2) @ rot_z(-0.1)  # shank sensor mounted a little differently
    R_IS = R_IT @ axis_angle_to_matrix(j_T, flex) @ R_TS0
    return t, flex, j_T, R_IT, R_IS


def test_synthetic_hinge_is_recovered_from_the_fused_imus():
    _t, flex, j_T, R_IT, R_IS = _synthetic_leg()
    thigh, shank = _imu("thigh", R_IT), _imu("shank", R_IS)
    k = knee_angles(thigh, shank)
    assert k.static.start == 0
    err = np.degrees(k.flexion - flex)
    assert np.sqrt(np.mean(err**2)) < 0.3 and np.abs(err).max() < 0.6
    assert abs(np.dot(k.axis_thigh, j_T)) > 0.995
    assert k.axis_spread < 0.1
    # without a magnetometer each fused sensor has its own heading: the offset is found
    assert abs(np.degrees(k.heading_offset)) > 1.0
    # with the true orientations (one common frame, no fusion) the offset is ~0 and the
    # decomposition exact up to the finite-difference gyros that locate the axis
    exact = knee_angles(thigh.with_orientations(matrix_to_quat(R_IT)), shank.with_orientations(matrix_to_quat(R_IS)))
    assert abs(np.degrees(exact.heading_offset)) < 0.5
    np.testing.assert_allclose(exact.flexion, flex, atol=np.deg2rad(0.3))
    np.testing.assert_allclose(exact.abduction, 0.0, atol=np.deg2rad(0.3))
    np.testing.assert_allclose(exact.rotation, 0.0, atol=np.deg2rad(0.3))
    period, corr = stride_period(exact.flexion[200:], RATE)
    assert period == pytest.approx(1.1, abs=0.02) and corr > 0.8


def test_alignment_on_common_counters():
    _, _, _, R_IT, R_IS = _synthetic_leg(3.0)
    a = _imu("a", R_IT, counter0=100)
    b = _imu("b", R_IS, counter0=150)
    a2, b2 = align_recordings(a, b)
    assert a2.counter[0] == b2.counter[0] == 150 and a2.n_samples == b2.n_samples == a.n_samples - 50
    c = _imu("c", R_IS, counter0=10_000)
    with pytest.raises(ValueError, match="not recorded together"):
        align_recordings(a, c)


def test_no_static_period_raises():
    with pytest.raises(ValueError, match="no static period"):
        find_static_period([np.full(500, 1.0)], 100.0)


@pytest.fixture(scope="module")
def real_knee(shared_data):
    thigh = read_xsens_txt(shared_data / "imu" / "walking_xsens_upperLeg.txt")
    shank = read_xsens_txt(shared_data / "imu" / "walking_xsens_lowerLeg.txt")
    return knee_angles(thigh, shank)


def test_real_walk_knee_angle_is_periodic_at_the_stride_rate(real_knee):
    k = real_knee
    walking = k.t > 4.0  # standing for ~2.5 s, then walking
    period, corr = stride_period(k.flexion[walking], k.rate_hz, min_s=0.5, max_s=2.0)
    assert 0.8 <= period <= 1.4
    assert corr > 0.6


def test_real_walk_knee_angle_range(real_knee):
    k = real_knee
    flex = np.degrees(k.flexion)
    walking = k.t > 4.0
    period, _ = stride_period(k.flexion[walking], k.rate_hz)
    w = int(round(period * k.rate_hz))
    idx = np.flatnonzero(walking)
    strides = [flex[idx[i:i + w]] for i in range(0, idx.size - w, w)]
    assert len(strides) >= 15
    p2p = np.array([s.max() - s.min() for s in strides])
    assert np.all((p2p >= 30) & (p2p <= 90)), p2p
    assert -10 < np.percentile(flex, 1) and np.percentile(flex, 99) < 80  # ~0..70 deg flexion
    assert abs(np.median(flex[k.static])) < 1.0  # zero at the static (straight-leg) period
    assert k.axis_spread < 0.5  # hinge-like relative motion
    # ab/adduction and rotation stay small compared to flexion
    assert np.percentile(np.abs(np.degrees(k.abduction)), 95) < 15
    assert np.percentile(np.abs(np.degrees(k.rotation)), 95) < 20


def test_real_walk_heading_offset_agrees_with_the_magnetometer(shared_data, real_knee):
    # with magnetometers both sensors share magnetic north, so the hinge-based heading offset
    # must come out small, and the flexion must match the 6-axis result
    thigh = read_xsens_txt(shared_data / "imu" / "walking_xsens_upperLeg.txt")
    shank = read_xsens_txt(shared_data / "imu" / "walking_xsens_lowerLeg.txt")
    with_mag = knee_angles(thigh, shank, use_magnetometer=True)
    assert abs(np.degrees(with_mag.heading_offset)) < 10
    diff = np.degrees(with_mag.flexion - real_knee.flexion)
    assert np.sqrt(np.mean(diff**2)) < 3.0
