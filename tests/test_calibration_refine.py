"""Camera orientations refined from keypoints (vimocap.calibration.refine): a rig with one camera
turned off its calibration, keypoints of points moving in the volume."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from vimocap.calibration.refine import leave_one_out_errors, refine_camera_rotations
from vimocap.vision.camera import Camera, intrinsic_matrix

W, H = 640, 480


def _rig(n=4):
    """n cameras on a half circle round the volume (no two facing each other: two opposite
    cameras do not see depth along their common axis, and one of them turned looks to a third
    camera exactly like the other one turned)."""
    K = intrinsic_matrix(500.0, 500.0, W / 2 - 0.5, H / 2 - 0.5)
    return [Camera.look_at(f"cam{i}", W, H, K, [4.0 * np.cos(a), 4.0 * np.sin(a), 1.8], [0, 0, 1.0],
                           dist=[-0.05, 0.01, 0.0, 0.0, 0.0])
            for i, a in enumerate(np.radians(np.linspace(-70, 70, n)))]


def _points(rng, frames=20, joints=15):
    """(F, J, 3) points of a body-sized cloud wandering about the volume's centre."""
    centre = np.cumsum(rng.normal(scale=0.05, size=(frames, 1, 3)), axis=0) + [0, 0, 1.0]
    return centre + rng.uniform([-0.3, -0.3, -0.9], [0.3, 0.3, 0.8], size=(frames, joints, 3))


def _keypoints(cams, X, rng, noise_px=0.0):
    """(F, C, J, 3) projections of X in every camera (+ noise), confidence 0.9."""
    uv = np.stack([c.project(X) for c in cams], axis=1)
    uv = uv + rng.normal(scale=noise_px, size=uv.shape) if noise_px else uv
    return np.concatenate([uv, np.full(uv.shape[:-1] + (1,), 0.9)], axis=-1)


def _turned(cam, rotvec):
    R = Rotation.from_rotvec(rotvec).as_matrix() @ cam.R_CW
    return cam.with_pose(R, -R @ cam.center_W)


def _angle_deg(R1, R2):
    return math.degrees(Rotation.from_matrix(R1 @ R2.T).magnitude())


def _px(cam_a, cam_b, X):
    """Largest distance (px) between where two cameras put the points X: what a turn about
    the optical axis, which points near the image centre hardly show, costs in the image."""
    return float(np.max(np.linalg.norm(cam_a.project(X) - cam_b.project(X), axis=-1)))


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 3), st.floats(0.2, 2.0), st.integers(0, 2**31 - 1))
def test_a_turned_camera_is_turned_back(which, angle_deg, seed):
    rng = np.random.default_rng(seed)
    true = _rig()
    X = _points(rng)
    kp = _keypoints(true, X, rng, noise_px=0.3)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    given_cams = list(true)
    given_cams[which] = _turned(true[which], np.radians(angle_deg) * axis)
    ref = refine_camera_rotations(given_cams, kp)
    # the turned camera comes back to where it sees the points within the keypoints' noise
    # (0.3 px; it was up to 17 px off); the others stay put
    assert _px(ref.cameras[which], true[which], X) < min(0.3, _px(given_cams[which], true[which], X))
    assert _angle_deg(ref.cameras[which].R_CW, true[which].R_CW) < 0.05 + 0.1 * angle_deg
    for c in range(4):
        if c != which:
            assert _px(ref.cameras[c], true[c], X) < 0.1
        # only the orientation changes: centre and intrinsics are the calibration's
        np.testing.assert_allclose(ref.cameras[c].center_W, given_cams[c].center_W, atol=1e-9)
        np.testing.assert_array_equal(ref.cameras[c].K, given_cams[c].K)
        np.testing.assert_array_equal(ref.cameras[c].dist, given_cams[c].dist)
        np.testing.assert_allclose(ref.corrections[c] @ given_cams[c].R_CW, ref.cameras[c].R_CW, atol=1e-12)
    assert ref.error_after_px[f"cam{which}"] < ref.error_before_px[f"cam{which}"]
    assert abs(ref.corrections_deg[f"cam{which}"] - angle_deg) < 0.05 + 0.1 * angle_deg
    assert ref.rejected == ()


def test_an_exact_rig_is_left_as_it_is():
    rng = np.random.default_rng(1)
    cams = _rig()
    X = _points(rng)
    ref = refine_camera_rotations(cams, _keypoints(cams, X, rng))
    for c, cam in enumerate(cams):
        assert ref.corrections_deg[cam.name] < 1e-4
        assert _angle_deg(ref.cameras[c].R_CW, cam.R_CW) < 1e-4
    errs = leave_one_out_errors(cams, _keypoints(cams, X, rng))
    assert max(float(e.max()) for e in errs) < 1e-6


@pytest.mark.parametrize("seed", [2, 3, 4])
def test_outliers_and_missing_keypoints_do_not_pull_the_fit(seed):
    rng = np.random.default_rng(seed)
    true = _rig()
    X = _points(rng, frames=30)
    kp = _keypoints(true, X, rng, noise_px=0.5)
    # a detector's mistakes: 5 % of the keypoints thrown 40-120 px off, 10 % missing
    bad = rng.random(kp.shape[:-1]) < 0.05
    kp[..., :2] += bad[..., None] * rng.choice([-1, 1], size=kp[..., :2].shape) * rng.uniform(40, 120, kp[..., :2].shape)
    gone = rng.random(kp.shape[:-1]) < 0.10
    kp[gone, 2] = 0.0
    kp[gone & (rng.random(gone.shape) < 0.5), :2] = np.nan
    given_cams = list(true)
    given_cams[2] = _turned(true[2], np.radians([0.6, -0.4, 0.3]))
    ref = refine_camera_rotations(given_cams, kp)
    assert _px(given_cams[2], true[2], X) > 5.0
    assert _px(ref.cameras[2], true[2], X) < 0.5
    for c in (0, 1, 3):
        assert _px(ref.cameras[c], true[c], X) < 0.05
    # without the robust loss the outliers pull the fit off
    plain = refine_camera_rotations(given_cams, kp, loss_scale_px=1e6)
    assert _px(plain.cameras[2], true[2], X) > 2 * _px(ref.cameras[2], true[2], X)


def test_the_triangulating_views_consistency_check_halves_the_outliers_effect():
    # an outlier in another view moves the triangulated point for the camera being fitted; over
    # six rigs the fit that drops such views is at least 30 % closer on average (measured: ~55 %)
    with_check, without = [], []
    for seed in range(2, 8):
        rng = np.random.default_rng(seed)
        true = _rig()
        X = _points(rng, frames=30)
        kp = _keypoints(true, X, rng, noise_px=0.5)
        bad = rng.random(kp.shape[:-1]) < 0.05
        kp[..., :2] += (bad[..., None] * rng.choice([-1, 1], size=kp[..., :2].shape)
                        * rng.uniform(40, 120, kp[..., :2].shape))
        given_cams = list(true)
        given_cams[2] = _turned(true[2], np.radians([0.6, -0.4, 0.3]))
        with_check.append(_px(refine_camera_rotations(given_cams, kp).cameras[2], true[2], X))
        without.append(_px(refine_camera_rotations(given_cams, kp, consistency_px=math.inf).cameras[2], true[2], X))
    assert np.mean(with_check) < 0.7 * np.mean(without)


def test_a_correction_above_the_limit_is_refused_and_the_camera_kept():
    rng = np.random.default_rng(3)
    true = _rig()
    X = _points(rng)
    given_cams = list(true)
    given_cams[1] = _turned(true[1], np.radians([0.0, 5.0, 0.0]))
    ref = refine_camera_rotations(given_cams, _keypoints(true, X, rng), max_correction_deg=3.0)
    assert ref.rejected == ("cam1",)
    np.testing.assert_allclose(ref.cameras[1].R_CW, given_cams[1].R_CW, atol=1e-12)
    assert ref.corrections_deg["cam1"] == 0.0
    # with the limit above the error it is found
    ok = refine_camera_rotations(given_cams, _keypoints(true, X, rng), max_correction_deg=8.0)
    assert _px(ok.cameras[1], true[1], X) < 0.05


def test_a_camera_seeing_too_little_is_kept():
    rng = np.random.default_rng(4)
    true = _rig()
    X = _points(rng, frames=2, joints=5)
    kp = _keypoints(true, X, rng)
    kp[:, 3, :, 2] = 0.0  # cam3 sees nothing with enough confidence
    kp[:, 3, :2, 2] = 0.9  # but 4 points
    given_cams = list(true)
    given_cams[3] = _turned(true[3], np.radians([0.5, 0.0, 0.0]))
    ref = refine_camera_rotations(given_cams, kp, min_observations=20)
    np.testing.assert_array_equal(ref.cameras[3].R_CW, given_cams[3].R_CW)
    assert ref.observations["cam3"] == 4


def test_bad_input_is_named():
    cams = _rig()
    kp = np.zeros((2, 4, 5, 3))
    with pytest.raises(ValueError, match="at least 3"):
        refine_camera_rotations(cams[:2], kp[:, :2])
    with pytest.raises(ValueError, match=r"keypoints: expected \(F, 4, J, 3\)"):
        refine_camera_rotations(cams, kp[:, :3])
    with pytest.raises(ValueError, match="rounds"):
        refine_camera_rotations(cams, kp, rounds=0)
    with pytest.raises(ValueError, match="max_correction_deg"):
        refine_camera_rotations(cams, kp, max_correction_deg=-1.0)
    with pytest.raises(ValueError, match=r"cameras\[1\]: expected a Camera"):
        refine_camera_rotations([cams[0], "cam", cams[2]], kp[:, :3])
