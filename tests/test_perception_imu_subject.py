"""The IMU subject check of ``vimocap detect``: the heading-free agreement of a triangulated skeleton
with the IMU-posed segments (vimocap.perception.imu_agreement), and the stage's re-detection of the
subject where every view consistently sees someone else (vimocap.stages.detect)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vimocap.body import default_humanoid
from vimocap.body.fk import forward_kinematics, joint_positions
from vimocap.geometry.euler import rot_z
from vimocap.geometry.rotations import exp_so3
from vimocap.perception.imu_agreement import (
    LIMB_LANDMARKS,
    MEDIAPIPE_MIRROR,
    imu_agreement,
    inclination_errors,
    limb_segments,
)
from vimocap.vision.keypoints import MEDIAPIPE_33

MODEL = default_humanoid()
SEGMENTS = ("pelvis", "r_shank", "l_shank", "r_thigh", "l_thigh", "r_forearm", "l_forearm", "r_upper_arm",
            "l_upper_arm", "chest")  # the synthetic sessions' sensors (pelvis and chest: no limb)
LIMBS = limb_segments(MODEL, SEGMENTS)
#: MediaPipe landmark -> the model's joint position it sits on (the limbs' landmarks)
_ON_MODEL = {lm: jp for (jps, lms) in LIMB_LANDMARKS.values() for lm, jp in zip(lms, jps)}


def mediapipe_points(model, poses) -> np.ndarray:
    """The model's joint positions at poses (F, D) as MediaPipe-33 landmarks (F, 33, 3) in W, NaN
    for the landmarks without one (the face, the hand's fingers)."""
    P = joint_positions(model, poses)
    names = model.joint_position_names
    out = np.full(P.shape[:-2] + (33, 3), np.nan)
    for i, lm in enumerate(MEDIAPIPE_33):
        if lm in _ON_MODEL:
            out[..., i, :] = P[..., names.index(_ON_MODEL[lm]), :]
    return out


def random_rotations(rng, n) -> np.ndarray:
    return exp_so3(rng.normal(size=(n, 3)) * 2.0)


def imu_orientations(model, poses, R_BS, R_WI, limbs=LIMBS) -> np.ndarray:
    """R_IS (F, n, 3, 3) of sensors mounted by R_BS on the limbs' segments: R_IS = R_WI^T R_WB R_BS."""
    R_WB, _ = forward_kinematics(model, poses)
    seg = np.array([model.segment_index(s) for s in limbs.segments])
    return R_WI.T @ R_WB[:, seg] @ R_BS


def random_poses(rng, n, spread=0.6, root_tilt=0.3) -> np.ndarray:
    x = np.zeros((n, MODEL.n_dofs))
    rot = MODEL.dof_is_rotation
    x[:, rot] = rng.uniform(-spread, spread, size=(n, int(rot.sum())))
    root = MODEL.joint("root")
    heading = np.abs(root.axes[:, 2]) > 0.5
    x[:, root.rotation_dofs[~heading]] = rng.uniform(-root_tilt, root_tilt, size=(n, 2))  # the body's tilt
    x[:, root.rotation_dofs[heading]] = rng.uniform(-np.pi, np.pi, size=(n, 1))  # its heading
    x[:, :3] = rng.uniform(-2, 2, size=(n, 3))
    return x


def test_the_limb_segments_of_the_sensors_and_their_axes():
    assert LIMBS.segments == ("r_shank", "l_shank", "r_thigh", "l_thigh", "r_forearm", "l_forearm", "r_upper_arm",
                              "l_upper_arm")
    assert LIMBS.sensors.tolist() == [1, 2, 3, 4, 5, 6, 7, 8]
    np.testing.assert_allclose(LIMBS.axis_B[:2], [[0, 0, -1], [0, 0, -1]], atol=1e-12)  # the shanks hang down
    assert MEDIAPIPE_33[LIMBS.proximal[0]] == "right_knee" and MEDIAPIPE_33[LIMBS.distal[0]] == "right_ankle"
    assert MEDIAPIPE_33[LIMBS.distal[4]] == "right_wrist"
    assert [MEDIAPIPE_33[i] for i in MEDIAPIPE_MIRROR[[0, 11, 12, 27, 31]]] == [
        "nose", "right_shoulder", "left_shoulder", "right_ankle", "right_foot_index"]
    np.testing.assert_array_equal(MEDIAPIPE_MIRROR[MEDIAPIPE_MIRROR], np.arange(33))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_a_skeleton_posed_like_the_imus_agrees_at_any_heading(seed):
    rng = np.random.default_rng(seed)
    poses = random_poses(rng, 6)
    R_BS = random_rotations(rng, len(LIMBS))
    R_WI = rot_z(rng.uniform(-np.pi, np.pi))  # the heading vimocap calibrate has not found yet
    R_IS = imu_orientations(MODEL, poses, R_BS, R_WI)
    X = mediapipe_points(MODEL, poses)
    args = (R_IS, R_BS, LIMBS.axis_B, LIMBS.proximal, LIMBS.distal)
    err = imu_agreement(X, *args)
    assert err.shape == (6,) and np.all(err < 1e-6), err  # heading unknown (R_WI taken as I): still agrees
    # the whole skeleton turned about the vertical (any heading of W): the same agreement
    X_turned = X @ rot_z(rng.uniform(-np.pi, np.pi)).T + rng.normal(size=3)
    np.testing.assert_allclose(imu_agreement(X_turned, *args), err, atol=1e-9)
    # a tilted IMU frame: its tilt in R_WI is corrected, and ignored it shows
    tilt = exp_so3(np.array([0.4, 0.0, 0.0]))
    R_IS_t = imu_orientations(MODEL, poses, R_BS, R_WI @ tilt)
    assert np.all(imu_agreement(X, R_IS_t, *args[1:], R_WI=R_WI @ tilt) < 1e-6)
    # (a 0.4 rad tilt moves each limb's inclination by up to 0.4 rad, by its direction)
    assert np.nanmax(inclination_errors(X, R_IS_t, *args[1:])) > 0.1


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_another_pose_disagrees_and_an_upside_down_limb_is_not_the_same_line(seed):
    rng = np.random.default_rng(seed)
    poses = random_poses(rng, 5, spread=0.2, root_tilt=0.1)  # limbs within ~35 deg of hanging down
    R_BS = random_rotations(rng, len(LIMBS))
    R_IS = imu_orientations(MODEL, poses, R_BS, np.eye(3))
    X = mediapipe_points(MODEL, poses)
    args = (R_IS, R_BS, LIMBS.axis_B, LIMBS.proximal, LIMBS.distal)
    # someone upside down (each limb the same line, pointed the other way): theta -> pi - theta
    centre = np.nanmean(X, axis=1, keepdims=True)
    flipped = (X - centre) @ exp_so3(np.array([np.pi, 0.0, 0.0])).T + centre
    assert np.all(imu_agreement(flipped, *args) > np.radians(90)), imu_agreement(flipped, *args)
    # someone sitting with the arms raised: thighs horizontal, arms up
    other = np.zeros((5, MODEL.n_dofs))
    for side in ("r", "l"):
        other[:, MODEL.dof_indices(f"{side}_hip_y")] = -np.pi / 2
        other[:, MODEL.dof_indices(f"{side}_knee_y")] = np.pi / 2
        other[:, MODEL.dof_indices(f"{side}_shoulder_x")] = np.pi if side == "r" else -np.pi
    Y = mediapipe_points(MODEL, other) @ rot_z(rng.uniform(-np.pi, np.pi)).T
    assert np.all(imu_agreement(Y, *args) > np.radians(60)), imu_agreement(Y, *args)
    # the same person with left and right exchanged in every view: agrees where the mirror is asked
    swapped = X[:, MEDIAPIPE_MIRROR]
    np.testing.assert_allclose(imu_agreement(swapped, *args, mirror=MEDIAPIPE_MIRROR), imu_agreement(X, *args),
                               atol=1e-9)


def test_missing_landmarks_and_orientations_are_skipped():
    rng = np.random.default_rng(4)
    poses = random_poses(rng, 3)
    R_BS = random_rotations(rng, len(LIMBS))
    R_IS = imu_orientations(MODEL, poses, R_BS, np.eye(3))
    X = mediapipe_points(MODEL, poses)
    X[0, MEDIAPIPE_33.index("right_knee")] = np.nan  # frame 0: the right thigh and shank unseen ...
    X[0, MEDIAPIPE_33.index("left_knee")] += np.array([0.0, 0.0, 1.0])  # ... the left knee 1 m off
    X[1] = np.nan  # frame 1: nothing triangulated
    R_IS[2, :5] = np.nan  # frame 2: five sensors without an orientation
    args = (R_BS, LIMBS.axis_B, LIMBS.proximal, LIMBS.distal)
    e = inclination_errors(X, R_IS, *args)
    assert LIMBS.segments[:4] == ("r_shank", "l_shank", "r_thigh", "l_thigh")
    assert np.isnan(e[0, [0, 2]]).all() and np.all(e[0, [1, 3]] > 0.1) and np.all(e[0, 4:] < 1e-6)
    assert np.isnan(e[1]).all() and np.isnan(e[2, :5]).all() and np.all(e[2, 5:] < 1e-6)
    agree = imu_agreement(X, R_IS, *args)
    assert agree[0] == pytest.approx(np.nanmedian(e[0])) and agree[0] < 1e-6  # 2 of 6 seen segments off
    assert np.isnan(agree[1]) and agree[2] < 1e-6
    with pytest.raises(ValueError, match="points_W"):
        imu_agreement(X[0], R_IS, *args)
    with pytest.raises(ValueError, match="R_IS"):
        imu_agreement(X, R_IS[:, :3], *args)


def _reference(X, R_IS, R_BS, a_B, prox, dist, R_WI):
    """Per frame, per segment, with the angle from atan2 of the cross and dot products."""
    F, n = R_IS.shape[:2]
    out = np.full(F, np.nan)
    up = np.array([0.0, 0.0, 1.0])
    for f in range(F):
        errs = []
        for s in range(n):
            a = R_WI @ R_IS[f, s] @ R_BS[s].T @ a_B[s]
            limb = X[f, dist[s]] - X[f, prox[s]]
            if not (np.all(np.isfinite(a)) and np.all(np.isfinite(limb))):
                continue
            ia = np.arctan2(np.linalg.norm(np.cross(a, up)), a @ up)
            il = np.arctan2(np.linalg.norm(np.cross(limb, up)), limb @ up)
            errs.append(abs(ia - il))
        if errs:
            out[f] = float(np.median(errs))
    return out


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_the_agreement_matches_a_per_frame_reference(seed):
    rng = np.random.default_rng(seed)
    F, n = 7, len(LIMBS)
    X = rng.normal(size=(F, 33, 3))
    X[rng.random((F, 33)) < 0.2] = np.nan
    R_IS = random_rotations(rng, F * n).reshape(F, n, 3, 3)
    R_IS[rng.random((F, n)) < 0.2] = np.nan
    R_BS = random_rotations(rng, n)
    R_WI = random_rotations(rng, 1)[0]
    got = imu_agreement(X, R_IS, R_BS, LIMBS.axis_B, LIMBS.proximal, LIMBS.distal, R_WI=R_WI)
    ref = _reference(X, R_IS, R_BS, LIMBS.axis_B, LIMBS.proximal, LIMBS.distal, R_WI)
    np.testing.assert_allclose(got, ref, atol=1e-9)
    mirrored = imu_agreement(X, R_IS, R_BS, LIMBS.axis_B, LIMBS.proximal, LIMBS.distal, R_WI=R_WI,
                             mirror=MEDIAPIPE_MIRROR)
    ref_m = np.fmin(ref, _reference(X[:, MEDIAPIPE_MIRROR], R_IS, R_BS, LIMBS.axis_B, LIMBS.proximal, LIMBS.distal,
                                    R_WI))
    np.testing.assert_allclose(mirrored, ref_m, atol=1e-9)
