"""Orientation fusion with imufusion 1.3.3: its unit, order and frame conventions pinned at the boundary."""

from __future__ import annotations

import numpy as np
import pytest

from vimocap.geometry import geodesic_angle, quat_to_matrix, rot_z
from vimocap.io import ImuRecording, fuse_orientations, initial_orientation, read_xsens_txt

G = 9.81


def _still(n=101, rate=100.0, acc=(0.0, 0.0, G), gyr=(0.0, 0.0, 0.0), mag=None):
    t = np.arange(n) / rate
    return ImuRecording("s", t, acc=np.tile(acc, (n, 1)), gyr=np.tile(gyr, (n, 1)),
                        mag=None if mag is None else np.tile(mag, (n, 1)), rate_hz=rate)


def test_initial_orientation_heading_without_magnetometer():
    q = initial_orientation(np.array([0.0, 0, G]))
    np.testing.assert_allclose(quat_to_matrix(q), np.eye(3), atol=1e-12)
    # sensor x vertical: the y axis sets the heading
    R = quat_to_matrix(initial_orientation(np.array([-G, 0.0, 0.0])))
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(R @ [0, 1, 0], [1, 0, 0], atol=1e-12)
    with pytest.raises(ValueError, match="zero specific force"):
        initial_orientation(np.zeros(3))
    with pytest.raises(ValueError, match="parallel to gravity"):
        initial_orientation(np.array([0, 0, G]), mag=np.array([0, 0, -1.0]))


def test_time_steps_follow_the_recording():
    # a gap of 0.5 s at 1 rad/s still integrates to the right angle
    t = np.concatenate([np.arange(50) / 100.0, 1.0 + np.arange(51) / 100.0])
    rec = ImuRecording("g", t, acc=np.tile([0, 0, G], (101, 1)), gyr=np.tile([0, 0, 1.0], (101, 1)), rate_hz=100)
    R = quat_to_matrix(fuse_orientations(rec))
    assert np.degrees(geodesic_angle(R[-1], R[0] @ rot_z(t[-1] - t[0]))) < 0.05


def test_rejects_missing_streams():
    rec = ImuRecording("q", np.arange(3.0), q_IS_wxyz=np.tile([1.0, 0, 0, 0], (3, 1)), rate_hz=1.0)
    with pytest.raises(ValueError, match="needs acc and gyr"):
        fuse_orientations(rec)
    with pytest.raises(ValueError, match="no magnetometer"):
        fuse_orientations(_still(), use_magnetometer=True)
    with pytest.raises(ValueError, match="gain"):
        fuse_orientations(_still(), gain=-1.0)


def test_real_thigh_standing_is_gravity_aligned(shared_data):
    r = read_xsens_txt(shared_data / "imu" / "walking_xsens_upperLeg.txt")
    R = quat_to_matrix(fuse_orientations(r))
    still = slice(0, 180)
    up_S = R[still, 2, :]
    acc = r.acc[still] / np.linalg.norm(r.acc[still], axis=1, keepdims=True)
    ang = np.degrees(np.arccos(np.clip(np.sum(up_S * acc, axis=1), -1, 1)))
    assert np.median(ang) < 1.0


def test_real_fusion_agrees_with_the_sensors_own_orientations(shared_data):
    # data_xsens.txt holds the Xsens filter's own R_GS; its G turns out NWU (magnetic north on x,
    # like imufusion's NWU here): the two filters agree within a few degrees
    r = read_xsens_txt(shared_data / "imu" / "data_xsens.txt")
    R_ours = quat_to_matrix(fuse_orientations(r, use_magnetometer=True))
    R_xsens = quat_to_matrix(r.q_IS_wxyz)
    ang = np.degrees(geodesic_angle(R_ours, R_xsens))
    assert np.median(ang) < 5.0 and np.percentile(ang, 95) < 8.0
    tilt = np.degrees(np.arccos(np.clip(np.sum(R_ours[:, 2, :] * R_xsens[:, 2, :], axis=1), -1, 1)))
    assert np.median(tilt) < 2.0
    # and not a rotated convention: swapping in ENU would be 90 degrees off
    assert np.median(np.degrees(geodesic_angle(rot_z(np.pi / 2) @ R_ours, R_xsens))) > 60


def test_session_sensors_without_orientations_get_fused_ones(monkeypatch):
    # read_sensor_recordings once replaced such a recording by the bare quaternion array
    import types

    import vimocap.io
    from vimocap.session.inputs import read_sensor_recordings

    monkeypatch.setattr(vimocap.io, "read_imu", lambda path, fmt, sensor=None: _still())
    entry = types.SimpleNamespace(name="s", format="xsens_txt", column=None, data="s.txt")
    session = types.SimpleNamespace(imus=[entry], path=lambda rel: rel)
    (rec,) = read_sensor_recordings(session)
    assert isinstance(rec, ImuRecording) and rec.q_IS_wxyz.shape == (101, 4)
    np.testing.assert_allclose(quat_to_matrix(rec.q_IS_wxyz[-1]), np.eye(3), atol=1e-6)
