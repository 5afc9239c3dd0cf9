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
    fewer = imu_agreement(X, R_IS, *args, min_segments=4)  # frame 2 has 3 segments, frame 0 six
    assert fewer[0] == agree[0] and np.isnan(fewer[1]) and np.isnan(fewer[2])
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


# ---------------------------------------------------------------------------------------------- the stage
class _Scene:
    """Person A (the subject, the session's truth) in every frame; person B (A upside down, 1 m
    aside: a pose the IMUs cannot have) where ``b_frames`` says, in every view. The fake detector
    finds B there unless B's box is blanked out, and A elsewhere."""

    def __init__(self, folder, b_rows: range, a_hidden: bool = False):
        from vimocap.session.io import load_cameras, load_session
        from vimocap.session.timing import camera_frame_numbers

        self.session = load_session(folder)
        truth = np.load(folder / "ground_truth" / "truth.npz")
        assert tuple(truth["joint_names"]) == MODEL.joint_position_names
        self.cams = {c.name: c for c in load_cameras(self.session)}
        self.A, self.B = {}, {}
        names = list(self.session.camera_names)
        ref = self.session.sync.reference
        n_ref = np.arange(len(truth[f"frame_times_{ref}"]))
        t = n_ref / self.session.camera(ref).fps + self.session.sync.camera_offsets[ref]
        rows = camera_frame_numbers(self.session, t, n_ref)
        self.b_frames = {n: {int(f) for f in rows[n][list(b_rows)]} for n in names}
        flip = exp_so3(np.array([np.pi, 0.0, 0.0]))
        for n in names:
            J = truth[f"joints_{n}"]  # (frames, 20, 3) in W
            XA = self._landmarks(J)
            centre = J[:, :1]  # the pelvis
            XB = (XA - centre) @ flip.T + centre + np.array([0.0, 1.0, 0.0])
            self.A[n], self.B[n] = self._project(n, XA), self._project(n, XB)
        self.current: dict = {}
        self.a_hidden = a_hidden  # with B blanked out, nobody is found (A hidden behind B)

    @staticmethod
    def _landmarks(J) -> np.ndarray:
        names = MODEL.joint_position_names
        out = np.full(J.shape[:-2] + (33, 3), np.nan)
        for i, lm in enumerate(MEDIAPIPE_33):
            if lm in _ON_MODEL:
                out[..., i, :] = J[..., names.index(_ON_MODEL[lm]), :]
        return out

    def _project(self, n, X) -> np.ndarray:
        uv = self.cams[n].project_numpy(X.reshape(-1, 3)).reshape(X.shape[:-1] + (2,))
        conf = np.where(np.isfinite(uv[..., :1]), 0.9, 0.0)
        # the landmarks the model lacks (face, fingers) where MediaPipe puts them unsure: on the body, confidence 0
        uv = np.where(np.isfinite(uv), uv, np.nanmean(uv, axis=-2, keepdims=True))
        return np.concatenate([uv, conf], axis=-1)

    def reader(self, real):
        def read(path, *args, **kwargs):
            from pathlib import Path

            cam = Path(path).stem
            for f, img in enumerate(real(path, *args, **kwargs)):
                self.current.update(cam=cam, frame=f, image=img)
                yield img

        return read

    def detector(self):
        scene = self
        from vimocap.perception.mediapipe_pose import PoseDetection

        class FakePose:
            def __init__(self, config=None, *, static=False):
                self.version = "fake"

            def __enter__(self):
                return self

            def __exit__(self, *exc):
                return False

            def close(self):
                pass

            def detect(self, image):
                cam, f, original = scene.current["cam"], scene.current["frame"], scene.current["image"]
                H, W = original.shape[:2]
                nobody = np.full((33, 3), np.nan)
                nobody[:, 2] = 0
                if image.shape != original.shape:  # a crop: nobody
                    return PoseDetection(nobody, np.zeros(image.shape[:2], np.float32))
                kp = scene.A[cam][f]
                if f in scene.b_frames[cam]:
                    b = scene.B[cam][f]
                    uv = np.rint(b[b[:, 2] > 0, :2]).astype(int)
                    uv = uv[(uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)]
                    blanked = np.mean(np.any(image[uv[:, 1], uv[:, 0]] != original[uv[:, 1], uv[:, 0]], axis=-1))
                    kp = kp if len(uv) and blanked > 0.5 else b
                    if scene.a_hidden and kp is not b:
                        return PoseDetection(nobody, np.zeros((H, W), np.float32))
                kp = kp.copy()
                prob = np.zeros((H, W), np.float32)
                ok = np.isfinite(kp[:, 0])
                lo = np.clip(np.floor(kp[ok, :2].min(axis=0)) - 4, 0, None).astype(int)
                hi = np.ceil(kp[ok, :2].max(axis=0) + 5).astype(int)
                prob[lo[1]:hi[1], lo[0]:hi[0]] = 1.0
                return PoseDetection(kp, prob)

        return FakePose


def _detect(monkeypatch, folder, scene, config):
    import vimocap.perception.video_detect as vd
    import vimocap.stages.detect as det

    fake = scene.detector()
    monkeypatch.setattr(vd, "MediaPipePose", fake)
    monkeypatch.setattr(det, "MediaPipePose", fake)
    monkeypatch.setattr(vd, "read_video_frames", scene.reader(vd.read_video_frames))
    monkeypatch.setattr(det, "read_video_frames", scene.reader(det.read_video_frames))
    monkeypatch.setattr(det, "resolve_detector", lambda name: ("mediapipe", "fake"))
    return det.detect_session(folder, config, progress=False, overwrite=True)


def _close(got, want, atol=2e-3) -> bool:
    """Keypoints (..., 33, 3) as written (rounded to 3 decimals) against the fake's, on its confident
    landmarks (the file's reader gives the others NaN)."""
    sure = want[..., 2] > 0
    return bool(np.array_equal(sure, got[..., 2] > 0) and np.allclose(got[sure], want[sure], atol=atol))


def _written(folder, name) -> np.ndarray:
    from vimocap.vision.keypoints import read_mediapipe_json

    track = read_mediapipe_json(folder / "keypoints" / f"{name}.json")
    return np.stack([track.at(int(f)) for f in track.frames])


B_ROWS = range(70, 90)  # reference frames 70-89 (1.4-1.8 s): B in every view


@pytest.mark.parametrize("imu_check, a_hidden", [(True, False), (False, False), (True, True)])
def test_a_person_every_view_agrees_on_but_the_imus_do_not_is_replaced_by_the_subject(imu_session, tmp_path,
                                                                                    monkeypatch, caplog, imu_check,
                                                                                    a_hidden):
    import logging
    import shutil

    from vimocap.session.io import load_session
    from vimocap.stages.detect import DetectConfig

    folder = tmp_path / "s"
    shutil.copytree(imu_session, folder)
    scene = _Scene(folder, B_ROWS, a_hidden)
    cfg = DetectConfig(detector="mediapipe", workers=1, imu_disagreement_deg=30.0 if imu_check else None)
    with caplog.at_level(logging.INFO, logger="vimocap.stages.detect"):
        rep = _detect(monkeypatch, folder, scene, cfg)
    meta = load_session(folder).metadata["detection"]
    for cam in rep.cameras:
        got = _written(folder, cam.name)
        b = sorted(scene.b_frames[cam.name])
        assert len(b) == len(B_ROWS)
        rest = np.setdiff1d(np.arange(len(got)), b)
        assert _close(got[rest], scene.A[cam.name][rest])  # A where the detector had A
        if not imu_check:  # without the IMUs, B is the subject in every view (what the check must catch)
            B = scene.B[cam.name][b]
            for g, kb in zip(got[b], B):  # (the swap fix may label B's left and right either way)
                assert _close(g, kb) or _close(g, kb[MEDIAPIPE_MIRROR])
            assert cam.imu_rejected_frames == [] and "imu_disagreement_deg" not in meta[cam.name]
            continue
        assert cam.redetected_frames == [] and cam.dropped_frames == [] and cam.swapped_frames == []
        p = meta[cam.name]
        assert cam.imu_rejected_frames == b and p["imu_disagreement_deg"] == 30.0
        if a_hidden:  # nobody else found: B's keypoints dropped, B cut out of the masks
            assert np.isnan(got[b, :, :2]).all() and cam.imu_redetected_frames == []
            assert (p["imu_rejected_frames"], p["imu_redetected_frames"]) == (20, 0)
            from vimocap.vision.observations import read_mask

            assert all(read_mask(folder / "masks" / cam.name / f"{f:06d}.png").sum() == 0 for f in b)
            continue
        assert _close(got[b], scene.A[cam.name][b])  # A found with B blanked out
        assert cam.imu_redetected_frames == b
        assert (p["imu_rejected_frames"], p["imu_redetected_frames"]) == (20, 20)
        # the masks of those frames are A's (the fake's probability: A's keypoint box), not B's
        from vimocap.vision.observations import read_mask

        f = b[len(b) // 2]
        mask = read_mask(folder / "masks" / cam.name / f"{f:06d}.png") > 0
        a = scene.A[cam.name][f]
        inside = np.rint(a[np.isfinite(a[:, 0]), :2]).astype(int)
        inside = inside[(inside >= 0).all(axis=1) & (inside[:, 0] < 160) & (inside[:, 1] < 120)]
        assert mask[inside[:, 1], inside[:, 0]].mean() > 0.9
    if imu_check:
        again = 0 if a_hidden else 20
        assert any(f"IMU subject check: someone else in every view in 20 frames, the subject detected again in {again}"
                   in r.getMessage() for r in caplog.records)


def test_where_the_imus_agree_nothing_changes_bit_for_bit(imu_session, tmp_path, monkeypatch):
    import shutil

    from vimocap.stages.detect import DetectConfig

    out = {}
    for check in (30.0, None):
        folder = tmp_path / f"s{check}"
        shutil.copytree(imu_session, folder)
        scene = _Scene(folder, range(0))
        rep = _detect(monkeypatch, folder, scene, DetectConfig(detector="mediapipe", workers=1,
                                                               imu_disagreement_deg=check))
        assert all(c.imu_rejected_frames == [] for c in rep.cameras)
        out[check] = {p.relative_to(folder): p.read_bytes() for sub in ("keypoints", "masks")
                      for p in sorted((folder / sub).rglob("*")) if p.is_file()}
    assert out[30.0].keys() == out[None].keys() and len(out[30.0]) > 100
    assert all(out[30.0][k] == out[None][k] for k in out[30.0])


def test_detect_config_refuses_a_bad_imu_threshold():
    from vimocap.stages.detect import DetectConfig

    for bad in (0.0, 181.0, float("nan"), "30"):
        with pytest.raises(ValueError, match="imu_disagreement_deg"):
            DetectConfig(imu_disagreement_deg=bad)
    assert DetectConfig(imu_disagreement_deg=None).imu_disagreement_deg is None


def test_without_imus_or_their_sync_there_is_no_imu_check(imu_session, caplog):
    import dataclasses
    import logging

    from vimocap.session.io import load_session
    from vimocap.stages.detect import _imu_orientations

    s = load_session(imu_session)
    t = np.linspace(1.0, 2.0, 5)
    limbs, R_IS, R_BS, R_WI = _imu_orientations(s, t)
    assert sorted(limbs.segments) == sorted(LIMBS.segments) and R_IS.shape == (5, 8, 3, 3) and R_WI is None
    assert all(type(g) is str for g in limbs.segments) and R_BS.shape == (8, 3, 3)
    np.testing.assert_array_equal(R_BS[0], s.R_BS(s.imus[limbs.sensors[0]].name))
    assert np.isfinite(R_IS).all() and np.isnan(_imu_orientations(s, np.array([-50.0]))[1]).all()
    with caplog.at_level(logging.DEBUG, logger="vimocap.stages.detect"):
        assert _imu_orientations(dataclasses.replace(s, imus=()), t) is None
        assert _imu_orientations(s.with_sync(dataclasses.replace(s.sync, imu_offset=None)), t) is None
    msgs = [r.getMessage() for r in caplog.records]
    assert any(m.startswith("no IMUs") for m in msgs) and any(m.startswith("no [sync] imu_offset") for m in msgs)
