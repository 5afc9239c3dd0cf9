"""Initialisation from keypoints (triangulation, left/right swaps, pose and scale fit, shape) and the
tracker's keypoint term; the demo's first frames."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vimocap.body import default_humanoid, joint_positions, scale_model
from vimocap.tracking import AnnealingConfig, FrameInput, Tracker
from _tracker_configs import bare
from vimocap.tracking.init import (
    RADIUS_GROUPS,
    correct_left_right_swaps,
    fill_torso,
    fit_capsule_radii,
    fit_pose_to_points,
    initialise_from_keypoints,
    left_right_permutation,
    reprojection_errors,
    scale_capsule_radii,
    silhouette_iou,
    triangulate_keypoints,
)
from vimocap.vision.camera import Camera, intrinsic_matrix
from vimocap.vision.energy import EnergyWeights, FrameObservation
from vimocap.vision.keypoints import keypoint_mapping, read_mediapipe_json
from vimocap.vision.render import project_capsules, render_silhouettes

MODEL = default_humanoid()
MAP = keypoint_mapping("mediapipe_pose_33", MODEL)
W, H = 120, 160


def _cameras(n=4, W=W, H=H, f=170.0):
    K = intrinsic_matrix(f, f, W / 2 - 0.5, H / 2 - 0.5)
    return [Camera.look_at(f"c{i}", W, H, K, [4.0 * np.cos(a), 4.0 * np.sin(a), 1.6], [0, 0, 0.9])
            for i, a in enumerate(np.linspace(0, 2 * np.pi, n, endpoint=False) + 0.3)]


def _pose(heading=0.4, seed=0):
    rng = np.random.default_rng(seed)
    x = MODEL.zero_pose()
    x[2] = 0.93
    x[MODEL.dof_index("root_rz")] = heading
    for name, v in (("r_hip_y", -0.4), ("l_hip_y", 0.2), ("r_knee_y", 0.6), ("l_knee_y", 0.3), ("r_elbow_y", 0.8),
                    ("l_shoulder_x", 0.5), ("r_shoulder_x", -0.3), ("l_elbow_y", 0.4), ("chest_y", 0.1)):
        x[MODEL.dof_index(name)] = v + rng.normal(scale=0.05)
    return x


def _keypoints(model, cams, x, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    pts = MAP.model_points(joint_positions(model, x))
    kp = np.stack([np.column_stack([c.project(pts), np.full(len(MAP), 0.9)]) for c in cams])
    kp[..., :2] += rng.normal(scale=noise, size=kp[..., :2].shape)
    return kp, pts


def test_triangulation_recovers_points_and_drops_an_outlier_view():
    cams = _cameras()
    kp, pts = _keypoints(MODEL, cams, _pose(), noise=0.1)
    kp[2, 5, :2] += 30.0  # one view wrong for one joint
    kp[1, 7, 2] = 0.1  # one view unsure
    X, err, used = triangulate_keypoints(cams, kp, max_error_px=3.0)
    assert np.abs(X - pts).max() < 0.01
    assert not used[2, 5] and used[:, 5].sum() == 3 and not used[1, 7]
    assert err.max() < 3.0
    kp[:, 9, 2] = 0.0
    kp[0, 9, 2] = 0.9
    X, _, used = triangulate_keypoints(cams, kp)
    assert np.all(np.isnan(X[9])) and not used[:, 9].any()  # one view is not enough
    rep = reprojection_errors(cams, pts, kp)
    assert np.isnan(rep[1, 9]) and np.nanmax(rep[:, :5]) < 1.0
    with pytest.raises(ValueError, match="keypoints"):
        triangulate_keypoints(cams, kp[:3])


def test_left_right_swaps_are_found_by_view_consistency():
    cams = _cameras()
    kp, _ = _keypoints(MODEL, cams, _pose(), noise=0.2)
    perm = left_right_permutation(MAP.names)
    assert MAP.names[perm[MAP.names.index("r_knee")]] == "l_knee" and perm[MAP.names.index("head")] == \
        MAP.names.index("head")
    bad = kp.copy()
    bad[1] = bad[1][perm]  # the whole body mislabelled in view 1
    legs = [MAP.names.index(n) for n in MAP.names if n[2:] in ("hip", "knee", "ankle", "heel", "toe")]
    bad[3, legs] = kp[3][perm[legs]]  # and only the legs in view 3
    fixed, flips = correct_left_right_swaps(cams, bad, MAP.names)
    np.testing.assert_allclose(fixed, kp)
    assert flips[1, 0] and flips[3, 1] and flips.sum() == 2
    _same, flips = correct_left_right_swaps(cams, kp, MAP.names)
    assert not flips.any()
    _, flips = correct_left_right_swaps(cams[:2], bad[:2], MAP.names)  # two views cannot tell
    assert not flips.any()


@pytest.mark.parametrize("heading", [0.4, 2.6, -2.0])
def test_pose_and_scale_fit_to_3d_points(heading):
    subject = scale_model(MODEL, 1.08)
    x = _pose(heading)
    x[:3] *= 1.08
    pts = MAP.model_points(joint_positions(subject, x))
    fit = fit_pose_to_points(MODEL, MAP, pts, rng=0)
    assert fit.scale == pytest.approx(1.08, rel=0.01)
    got = MAP.model_points(joint_positions(fit.model, fit.pose))
    assert np.abs(got - pts).max() < 0.01 and fit.rms_m < 0.005
    assert abs(math.remainder(fit.pose[MODEL.dof_index("root_rz")] - heading, 2 * math.pi)) < 0.1
    assert np.all(fit.pose >= MODEL.lower - 1e-9) and np.all(fit.pose <= MODEL.upper + 1e-9)
    fixed = fit_pose_to_points(MODEL, MAP, pts, fit_scale=False, scale=1.08, headings=0, x0=fit.pose, rng=0)
    assert fixed.scale == 1.08 and fixed.rms_m < 0.005
    with pytest.raises(ValueError, match="at least 6"):
        fit_pose_to_points(MODEL, MAP, np.full_like(pts, np.nan))
    with pytest.raises(ValueError, match="headings"):
        fit_pose_to_points(MODEL, MAP, pts, headings=0)


def test_initialise_from_noisy_keypoints_of_several_frames():
    cams = _cameras()
    subject = scale_model(MODEL, 0.95)
    frames, poses = [], []
    for k in range(3):
        x = _pose(1.0 + 0.05 * k, seed=k)
        x[:3] *= 0.95
        frames.append(_keypoints(subject, cams, x, noise=0.3, seed=k)[0])
        poses.append(x)
    init = initialise_from_keypoints(MODEL, cams, frames, MAP, rng=0)
    assert init.scale == pytest.approx(0.95, rel=0.02) and init.scales.shape == (3,)
    assert init.height_m == pytest.approx(0.95 * 1.6266, rel=0.02)
    err = np.linalg.norm(joint_positions(init.model, init.pose) - joint_positions(subject, poses[0]), axis=-1)
    assert err.mean() < 0.03
    assert np.nanmedian(init.reprojection_px) < 1.0


def test_fill_torso_closes_the_waist_gap():
    x = MODEL.zero_pose()[None]
    cam = Camera.look_at("front", 80, 120, intrinsic_matrix(150, 150, 39.5, 59.5), [5, 0, 0.2], [0, 0, 0.2])
    col = lambda m: render_silhouettes(project_capsules(m, [cam], x))[0, 0][:, 40]  # noqa: E731
    filled = fill_torso(MODEL)
    # the scanline through the trunk: the default model's two spheres leave a gap at the waist
    z = lambda v: 0.2 - (v - 59.5) * 5 / 150  # noqa: E731  world height of image row v at the body plane
    rows = [v for v in range(120) if 0.0 < z(v) < 0.45]
    assert col(MODEL)[rows].min() == 0 and col(filled)[rows].min() == 1
    assert filled.n_dofs == MODEL.n_dofs and filled.joint_position_names == MODEL.joint_position_names
    np.testing.assert_allclose(joint_positions(filled, x), joint_positions(MODEL, x))


def test_capsule_radii_fit_recovers_thicker_thighs():
    cams = _cameras(3)
    truth = scale_capsule_radii(MODEL, {"thighs": 1.3, "torso": 0.85})
    poses = np.stack([_pose(0.4, seed=s) for s in range(2)])
    masks = render_silhouettes(project_capsules(truth, cams, poses))
    obs = [FrameObservation(m) for m in masks]
    assert silhouette_iou(truth, cams, poses, masks).min() == 1.0
    _fitted, factors, iou = fit_capsule_radii(MODEL, cams, poses, obs, candidates=(0.85, 1.0, 1.3 / 1.0), sweeps=2)
    assert factors["thighs"] == pytest.approx(1.3) and factors["torso"] == pytest.approx(0.85)
    assert iou > 0.97 and set(factors) == set(RADIUS_GROUPS)
    with pytest.raises(ValueError, match="unknown group"):
        scale_capsule_radii(MODEL, {"tail": 2.0})


def test_tracker_keypoint_term_and_prediction():
    cams = _cameras(3, W=80, H=100, f=110.0)
    x0 = _pose(0.4)
    truth = [x0.copy() for _ in range(3)]
    for k, x in enumerate(truth):
        x[0] += 0.02 * k
        x[MODEL.dof_index("r_elbow_y")] += 0.1 * k
    masks = render_silhouettes(project_capsules(MODEL, cams, np.stack(truth)))
    frames = [FrameInput(FrameObservation(masks[k], None, _keypoints(MODEL, cams, truth[k])[0])) for k in range(3)]
    cfg = bare(
        mode="video",
        annealing=AnnealingConfig(particles=40, layers=3),
        energy=EnergyWeights(keypoints=1.0, keypoint_tau=3.0),
        keypoint_prediction=True,
        motion={"std_joint": 0.02, "std_root": 0.02, "std_translation": 0.01},
    )
    trk = Tracker(MODEL, cams, cfg, keypoint_mapping=MAP)
    far = truth[0].copy()
    far[MODEL.dof_index("l_shoulder_x")] += 0.8
    V = trk.energy(frames[0].obs, np.stack([truth[0], far]))
    assert V[0] < V[1]
    res = trk.track(frames, x0, rng=0)
    err = np.linalg.norm(joint_positions(MODEL, res.poses) - joint_positions(MODEL, np.stack(truth)), axis=-1)
    assert err.mean() < 0.03 and "keypoint_fit" in res.timings
    with pytest.raises(ValueError, match="keypoint_mapping"):
        Tracker(MODEL, cams, cfg, keypoint_mapping="mediapipe")
    with pytest.raises(ValueError, match="keypoint_max_error_px"):
        bare(keypoint_max_error_px=0)
    with pytest.raises(ValueError, match=r"motion\.weight"):
        bare(motion={"weight": -1})


# ---------------------------------------------------------------------------------------------- real data
@pytest.fixture(scope="module")
def demo(shared_data):
    from vimocap.vision.calib_io import read_qualisys_qca
    from vimocap.vision.observations import ObservationConfig, load_observations

    d = shared_data / "pose2sim_demo"
    names = ["cam01", "cam02", "cam03", "cam04"]
    cams = read_qualisys_qca(d / "calibration" / "Calib.qca.txt")
    tracks = [read_mediapipe_json(d / "keypoints" / f"{n}.json") for n in names]
    obs = load_observations([d / "masks" / n for n in names], cams, ObservationConfig((135, 240)), frames=range(5),
                            keypoints=tracks, mapping=MAP, align=["left", "center", "left", "left"])
    return obs


def test_demo_first_frame_init_reprojects_within_bounds(demo):
    cams = demo.cameras
    kps = [correct_left_right_swaps(cams, o.keypoints, MAP.names)[0] for o in demo.observations[:4]]
    init = initialise_from_keypoints(MODEL, cams, kps[::3], MAP, max_error_px=3.0, rng=0)
    assert 1.5 < init.height_m < 1.75  # the subject (the model's proportions)
    rep = init.reprojection_px / (135 / 1080)  # full-resolution pixels
    assert np.nanmedian(rep) < 20.0 and np.nanpercentile(rep, 90) < 45.0
    iou = silhouette_iou(fill_torso(init.model), cams, init.pose, demo.observations[0].masks)[0]
    assert iou.min() > 0.55


def test_demo_short_video_only_track_keeps_the_iou(demo):
    cams, idx = demo.cameras, [0, 1, 2]
    tcams = [cams[i] for i in idx]
    tobs = []
    for o in demo.observations:
        kp = correct_left_right_swaps(tcams, o.keypoints[idx], MAP.names)[0]
        tobs.append(FrameObservation(o.masks[idx], o.edge_dt[idx], kp))
    init = initialise_from_keypoints(MODEL, tcams, [tobs[0].keypoints], MAP, max_error_px=3.0, rng=0)
    model, _, _ = fit_capsule_radii(fill_torso(init.model), tcams, init.pose[None], tobs[:1], sweeps=1)
    cfg = bare(
        mode="video",
        annealing=AnnealingConfig(particles=40, layers=3),
        energy=EnergyWeights(keypoints=0.5, keypoint_tau=4.0),
        keypoint_prediction=True,
        keypoint_max_error_px=3.0,
        motion={"std_translation": 0.01, "std_root": 0.02, "std_joint": 0.03},
    )
    res = Tracker(model, tcams, cfg, keypoint_mapping=MAP).track([FrameInput(o) for o in tobs], init.pose, rng=0)
    masks = np.stack([o.masks for o in demo.observations])
    iou_t = silhouette_iou(model, tcams, res.poses, masks[:, idx])
    iou_out = silhouette_iou(model, [cams[3]], res.poses, masks[:, [3]])
    assert iou_t.mean() > 0.7 and iou_t.min() > 0.6
    assert iou_out.mean() > 0.65  # the left-out view
