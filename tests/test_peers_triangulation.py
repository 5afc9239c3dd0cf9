"""The video peer of benchmarks/peers.py (issue #20 item 5): ``triangulate_session`` (the detected
keypoints of a session triangulated per tracked frame) and ``fit_skeleton`` (a per-frame
least-squares skeleton fit to those points), on a small synthetic session and known poses."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
from _sessions import synced_synthetic_session

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import peers

from vimocap.body.fk import joint_positions
from vimocap.body.humanoid import default_humanoid
from vimocap.session.inputs import InputConfig, load_inputs
from vimocap.session.io import load_cameras
from vimocap.vision.keypoints import COCO_17, FORMATS, KeypointTrack, keypoint_mapping


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """A real session (4 cameras, 2 s at 25 fps, noise-free COCO-17 detections) read as the peers
    read it (video only, every 4th reference frame)."""
    from vimocap.synth import SynthConfig

    folder = synced_synthetic_session(SynthConfig(body="capsules", duration=2.0, cameras=4, width=160, height=96, fps=25.0, seed=11,
                                                  keypoint_noise_px=0.0), tmp_path_factory.mktemp("peers") / "s")
    return load_inputs(folder, InputConfig(need_imus=False, step=4))


def _landmarks(model, poses, fmt, *, rest_on_head: bool = False):
    """(T, L, 3) the world points of ``fmt``'s landmarks for poses (T, D): each landmark that the
    mapping uses on the model point it stands for (both ears on the head point), the others NaN
    or, with rest_on_head, on the head point too (as the synthetic detections put the face)."""
    mapping = keypoint_mapping(fmt, model)
    targets = mapping.model_points(joint_positions(model, poses))
    X = np.full((poses.shape[0], len(FORMATS[fmt]), 3), np.nan)
    if rest_on_head:
        X[:] = targets[:, mapping.names.index("head"), None]
    for j in range(len(mapping)):
        for lm in np.flatnonzero(mapping.landmark_weights[j] > 0):
            X[:, lm] = targets[:, j]
    return X


def _true_landmarks(inputs):
    z = np.load(inputs.session.path(inputs.session.ground_truth.arrays))
    return _landmarks(inputs.model, z["poses_ref"][inputs.frame_index], "coco_17", rest_on_head=True)


def _projected_tracks(inputs, X):
    """Per camera a COCO-17 track over all its frames: at the frame each tracked frame n reads
    (``camera_frames[n, c]``) the exact projections of X[n], at every other frame those of a decoy
    body 0.3 m away (a track read at the wrong frame triangulates the decoy)."""
    tracks = []
    for c, cam in enumerate(load_cameras(inputs.session)):
        count = len(inputs.keypoint_tracks[c])
        kp = np.empty((count, len(COCO_17), 3))
        kp[:, :, :2] = cam.project(X[0] + np.array([0.3, 0.0, 0.0]))
        kp[:, :, 2] = 0.9
        for n in range(inputs.frames):
            kp[inputs.camera_frames[n, c], :, :2] = cam.project(X[n])
        tracks.append(KeypointTrack("coco_17", COCO_17, np.arange(count), kp))
    return tracks


def test_triangulate_session_recovers_the_projected_points_from_each_cameras_own_frame(inputs):
    assert len(set(inputs.camera_frames[0])) == 4  # the cameras' frame numbers differ: the test can see a mix-up
    X = _true_landmarks(inputs)
    pts, names, fmt = peers.triangulate_session(dataclasses.replace(inputs, keypoint_tracks=_projected_tracks(inputs, X)))
    assert fmt == "coco_17" and names == list(COCO_17) and pts.shape == (inputs.frames, len(COCO_17), 3)
    assert np.abs(pts - X).max() < 1e-6  # exact projections through the calibrated cameras: 1 um


def test_triangulate_session_needs_two_confident_views(inputs):
    X = _true_landmarks(inputs)
    tracks = _projected_tracks(inputs, X)
    n = 2
    nose, l_knee, r_ankle = (COCO_17.index(k) for k in ("nose", "left_knee", "right_ankle"))
    for c in range(3):  # the nose missing in three of the four views
        tracks[c].keypoints[inputs.camera_frames[n, c], nose] = [np.nan, np.nan, 0.0]
    for c in range(1, 4):  # the left knee below the confidence threshold (0.5) in three
        tracks[c].keypoints[inputs.camera_frames[n, c], l_knee, 2] = 0.3
    for c in (0, 2):  # the right ankle missing in two: the other two still triangulate it
        tracks[c].keypoints[inputs.camera_frames[n, c], r_ankle] = [np.nan, np.nan, 0.0]
    pts, _, _ = peers.triangulate_session(dataclasses.replace(inputs, keypoint_tracks=tracks))
    assert np.isnan(pts[n, nose]).all() and np.isnan(pts[n, l_knee]).all()
    assert np.abs(pts[n, r_ankle] - X[n, r_ankle]).max() < 1e-6
    ok = np.ones(pts.shape[:2], dtype=bool)
    ok[n, [nose, l_knee]] = False
    assert np.isfinite(pts[ok]).all() and np.abs(pts[ok] - X[ok]).max() < 1e-6  # nothing else lost


def test_triangulate_session_of_the_sessions_own_detections(inputs):
    # the files the synthesis wrote (noise-free, 3 % dropout, the landmarks outside an image
    # missing), read through the session: where a landmark is seen it is where the truth put it
    X = _true_landmarks(inputs)
    pts, _, fmt = peers.triangulate_session(inputs)
    assert fmt == "coco_17"
    seen = np.isfinite(pts).all(axis=-1)
    assert seen.mean() > 0.8
    err = np.linalg.norm(pts[seen] - X[seen], axis=-1)
    # the cameras' frames are up to half a frame period (20 ms) from the reference's: 1-2 cm
    # where the body moves; the standing prelude is exact to the detections' 0.001 px rounding
    assert np.median(err) < 0.001 and err.max() < 0.05


def test_triangulate_session_without_keypoints_names_the_session(inputs):
    with pytest.raises(ValueError, match="no keypoints"):
        peers.triangulate_session(dataclasses.replace(inputs, keypoint_tracks=None))


def _moving_poses(model, T=8):
    """A body walking along a turning path, its legs and arms swinging (T, D)."""
    x = np.tile(model.zero_pose(), (T, 1))
    t = np.arange(T)
    heading = 0.3 + 0.1 * t
    x[:, 0] = 0.5 + 0.1 * np.cumsum(np.cos(heading))
    x[:, 1] = -0.2 + 0.1 * np.cumsum(np.sin(heading))
    x[:, 2] = 0.93
    x[:, model.dof_index("root_rz")] = heading
    swing = np.sin(0.8 * t)
    for name, a, b in (("r_hip_y", -0.1, -0.4), ("l_hip_y", -0.1, 0.4), ("r_knee_y", 0.5, 0.3), ("l_knee_y", 0.5, -0.3),
                       ("r_shoulder_y", 0.0, 0.3), ("l_shoulder_y", 0.0, -0.3), ("r_elbow_y", 0.6, 0.2),
                       ("l_elbow_y", 0.6, -0.2), ("l_shoulder_x", 0.3, 0.0), ("r_shoulder_x", -0.3, 0.0),
                       ("chest_y", 0.1, 0.05)):
        x[:, model.dof_index(name)] = a + b * swing
    return x


#: Joints no landmark of the format stands for: the chest (the spine's bend between the pelvis and
#: the shoulders is not seen) and, without foot landmarks (COCO-17), the feet.
_UNSEEN = {"coco_17": ("chest", "r_toe", "r_heel", "l_toe", "l_heel"), "mediapipe_pose_33": ("chest",)}


@pytest.mark.parametrize("fmt", ["coco_17", "mediapipe_pose_33"])
def test_fit_skeleton_recovers_the_joints_of_a_known_motion(fmt):
    model = default_humanoid()
    poses = _moving_poses(model)
    J = peers.fit_skeleton(model, _landmarks(model, poses, fmt), fmt, np.random.default_rng(0))
    Jt = joint_positions(model, poses)
    assert J.shape == Jt.shape
    err = 1000.0 * np.linalg.norm(J - Jt, axis=-1)  # mm
    names = list(model.joint_position_names)
    seen = [k for k, n in enumerate(names) if n not in _UNSEEN[fmt]]
    # exact points: what is left is the fit's ridge towards the previous pose (0.02 m/rad)
    assert err[:, seen].max() < 5.0
    assert err[:, names.index("chest")].max() < 30.0


def test_fit_skeleton_skips_a_frame_with_too_few_points():
    model = default_humanoid()
    poses = _moving_poses(model, T=6)
    X = _landmarks(model, poses, "coco_17")
    X[:2] = np.nan  # nothing triangulated in frames 0 and 1: frame 2 is the first fit (a full search)
    X[3, 5:] = np.nan  # frame 3: only the face (one fitted point, the head): < 6 points
    X[4, COCO_17.index("left_wrist")] = np.nan  # frame 4: one point fewer, still fitted (from frame 2's pose)
    J = peers.fit_skeleton(model, X, "coco_17", np.random.default_rng(0))
    assert np.isnan(J[[0, 1, 3]]).all()
    keep = [2, 4, 5]
    Jt = joint_positions(model, poses)
    names = list(model.joint_position_names)
    seen = [k for k, n in enumerate(names) if n not in _UNSEEN["coco_17"] + ("l_hand",)]
    assert 1000.0 * np.linalg.norm(J[keep][:, seen] - Jt[keep][:, seen], axis=-1).max() < 5.0
