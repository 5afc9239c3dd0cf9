"""A synthetic session of the MakeHuman body (``--body human``): what the session names, the ground
truth beside it, the renderer (colours, motion blur) and the options."""

from __future__ import annotations

import argparse
import glob
import json
import tomllib

import cv2
import numpy as np
import pytest

from vimocap.body import default_humanoid
from vimocap.body.mesh import load_human
from vimocap.cli import synth as synth_cli
from vimocap.session import load_cameras, load_session
from vimocap.synth import SynthConfig, synthesize
from vimocap.synth.human import MATERIALS, HumanFrameRenderer, HumanSurfaces, make_human_appearance
from vimocap.synth.retarget import MESH_JOINTS, HumanRetarget, standing_rest_pose
from vimocap.synth.scene import SceneConfig, make_background, make_lighting
from vimocap.vision.camera import Camera, intrinsic_matrix

CFG = SynthConfig(duration=1.9, cameras=2, width=240, height=136, fps=20.0, max_offset=0.3, max_tail=0.1, seed=4,
                  body="human", garment="tights")


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    out = tmp_path_factory.mktemp("human") / "session"
    return synthesize(CFG, out, progress=False)


def test_session_names_no_ground_truth_files(made):
    s = made
    raw = tomllib.loads((s.folder / "session.toml").read_text())
    assert set(raw["subject"]) == {"height"}  # no model
    assert abs(raw["subject"]["height"] - load_human(1).height_m) < 1e-3
    for cam in raw["cameras"]:
        assert set(cam) == {"name", "video", "calibration", "fps"}  # no masks, no keypoints
    text = (s.folder / "session.toml").read_text()
    for word in ("masks", "keypoints", "model.toml"):
        assert word not in text
    assert not (s.folder / "masks").exists() and not (s.folder / "keypoints").exists()
    assert not (s.folder / "subject").exists()
    assert all(c.masks is None and c.keypoints is None for c in s.cameras)
    assert s.subject.model is None and len(s.imus) == 10
    gt = s.folder / "ground_truth"
    assert (gt / "subject_model.toml").is_file() and (gt / "keypoints" / "cam0.json").is_file()
    assert len(glob.glob(str(gt / "masks" / "cam1" / "*.png"))) > 0
    assert load_session(s.folder) == s


def test_truth_holds_the_mesh_joints_inside_the_masks(made):
    s = made
    gt = np.load(s.path(s.ground_truth.arrays))
    summary = tomllib.loads(s.path(s.ground_truth.summary).read_text())
    assert summary["body"]["kind"] == "human" and summary["body"]["garment"] == "tights"
    names = list(gt["mesh_joint_names"])
    assert names == list(MESH_JOINTS)
    assert set(gt["mesh_to_tracker_joint"]) <= set(gt["joint_names"])
    hits = total = 0
    for cam in load_cameras(s):
        mj = gt[f"mesh_joints_{cam.name}"]
        n = summary["frames"][cam.name]
        assert mj.shape == (n, len(names), 3) and gt[f"joints_{cam.name}"].shape[0] == n  # the clip's, beside
        files = sorted(glob.glob(str(s.folder / "ground_truth" / "masks" / cam.name / "*.png")))
        assert len(files) == n
        kp = json.loads((s.folder / "ground_truth" / "keypoints" / f"{cam.name}.json").read_text())
        assert len(kp) == n
        inner = [names.index(j) for j in ("pelvis", "l_knee", "r_knee", "spine", "l_hip", "r_hip")]
        uv, ok = cam.project_with_mask(mj[:, inner])
        inside = ok & cam.in_image(uv, 2)
        for k in range(0, n, 4):
            m = cv2.imread(files[k], cv2.IMREAD_GRAYSCALE)
            assert set(np.unique(m)) <= {0, 255}
            for j in np.flatnonzero(inside[k]):
                total += 1
                hits += m[int(round(uv[k, j, 1])), int(round(uv[k, j, 0]))] > 0
        # keypoints are noise-free projections of the mesh joints
        k0 = np.array(kp[0]["keypoints"]).reshape(17, 3)
        lhip = cam.project(mj[0, names.index("l_hip")])
        if k0[11, 2] > 0:
            np.testing.assert_allclose(k0[11, :2], lhip, atol=2e-3)
    assert total > 20 and hits / total > 0.95
    assert gt["imu_heading_error"].shape == gt["q_IS_true_wxyz"].shape[:2]
    assert np.all(np.diff(gt["imu_scene_times"]) < 1.0 / 100.0)  # the IMU clock runs fast (20 ppm)


def _camera(W=120, H=90):
    return Camera.look_at("c", W, H, intrinsic_matrix(110.0, 110.0, W / 2, H / 2), [3.2, 0.4, 1.1], [0.0, 0.0, 0.85])


def _renderer(blur, garment="none", seed=0):
    model = default_humanoid()
    rt = HumanRetarget(model, load_human(1))
    cam = _camera()
    cfg = SceneConfig(noise_sigma=0.0, gain_drift=0.0, gradient=0.0)
    bg = make_background(cam, cfg, 5.0, [0, 0, 0], np.random.default_rng(0))
    return rt, HumanFrameRenderer(rt, cam, bg, make_human_appearance(np.random.default_rng(1)), cfg,
                                  np.random.default_rng(seed), garment=garment, blur_samples=blur), cfg


def test_motion_blur_averages_sub_frames():
    rt, sharp, cfg = _renderer(1)
    _, blurred, _ = _renderer(5)
    x0 = standing_rest_pose(rt.model)
    still = lambda t: np.broadcast_to(x0, np.shape(t) + x0.shape).copy()  # noqa: E731

    def moving(t):
        out = still(t)
        out[..., 1] += 3.0 * np.asarray(t)  # 3 m/s sideways
        return out

    light = make_lighting(np.zeros(1), None, cfg, np.random.default_rng(2))
    f1, m1 = next(sharp.render(np.zeros(1), still, light, 25.0))
    f5, m5 = next(blurred.render(np.zeros(1), still, light, 25.0))
    assert m1.sum() > 0
    np.testing.assert_array_equal(m1, m5)
    assert np.abs(f1.astype(int) - f5.astype(int)).max() <= 1  # a still body: blur changes nothing
    f1, m1 = next(sharp.render(np.zeros(1), moving, light, 25.0))
    f5, m5 = next(blurred.render(np.zeros(1), moving, light, 25.0))
    # moving: the blurred frame has intermediate values along the edges that no sharp render has
    edge = (cv2.dilate(m1, np.ones((5, 5), np.uint8)) > 0) & ~(cv2.erode(m1, np.ones((5, 5), np.uint8)) > 0)
    assert np.abs(f1.astype(int) - f5.astype(int))[edge].mean() > 3
    assert abs(int(m5.sum() // 255) - int(m1.sum() // 255)) < 0.2 * m1.sum() // 255


def test_colours_per_part():
    h = load_human(1)
    s = HumanSurfaces.build(h, "none")
    mat = np.array(MATERIALS)[s.material]
    parts = np.array(h.part_names)[s.part]
    assert set(mat[parts == "hand_l"]) == {"skin"}
    assert set(mat[parts == "foot_r"]) == {"shoes"}
    assert set(mat[parts == "shin_l"]) == {"trousers"}
    assert {"skin", "hair"} <= set(mat[parts == "head"])
    assert "shirt" in set(mat[parts == "torso"]) and "eyes" in set(mat)
    sk = HumanSurfaces.build(h, "skirt")
    assert "skirt" in set(np.array(MATERIALS)[sk.material])


def test_default_is_the_human_and_options_are_checked():
    assert SynthConfig().body == "human"
    for kw, word in (({"body": "robot"}, "body"), ({"body": "human", "person": 6}, "person"),
                     ({"body": "human", "garment": "cape"}, "garment"), ({"body": "capsules", "garment": "skirt"}, "garment"),
                     ({"body": "human", "motion_blur": 0}, "motion_blur")):
        with pytest.raises(ValueError, match=word):
            SynthConfig(duration=2.0, **kw)


def test_cli_options():
    parser = argparse.ArgumentParser(prog="vimocap")
    sub = parser.add_subparsers(dest="command")
    synth_cli.add_parser(sub)
    args = parser.parse_args(["synth", "--out", "x", "--body", "human", "--person", "4", "--garment", "skirt",
                              "--motion-blur", "3", "--magnetic-disturbances", "0", "--clock-drift", "-10"])
    assert (args.body, args.person, args.garment, args.motion_blur) == ("human", 4, "skirt", 3)
    assert args.magnetic_disturbances == 0 and args.clock_drift == -10
    assert parser.parse_args(["synth", "--out", "x"]).body == "human"


def test_deterministic_for_a_seed(made, tmp_path):
    again = synthesize(CFG, tmp_path / "again", progress=False)
    a, b = np.load(made.path(made.ground_truth.arrays)), np.load(again.path(again.ground_truth.arrays))
    assert sorted(a.files) == sorted(b.files)
    for k in a.files:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    for cam in ("cam0", "cam1"):
        m1 = sorted((made.folder / "ground_truth" / "masks" / cam).glob("*.png"))
        m2 = sorted((again.folder / "ground_truth" / "masks" / cam).glob("*.png"))
        assert [p.read_bytes() for p in m1] == [p.read_bytes() for p in m2]
    assert (made.folder / "imu" / "pelvis.txt").read_text() == (again.folder / "imu" / "pelvis.txt").read_text()


def test_outdoor_scene_sways_shades_and_keeps_the_passer_by_out_of_the_mask():
    from vimocap.synth.human import PasserBy
    from vimocap.synth.outdoor import OutdoorConfig, cloud_cover, make_outdoor_view, sun_direction

    model = default_humanoid()
    rt = HumanRetarget(model, load_human(1))
    cam = _camera(160, 120)
    sun = sun_direction(np.random.default_rng(3))
    assert 0.55 < sun[2] < 0.91 and abs(np.linalg.norm(sun) - 1) < 1e-12
    oc = OutdoorConfig()
    view = make_outdoor_view(cam, oc, 9.0, [0, 0, 0], sun, 0.4, np.random.default_rng(0))
    a, b = view.frame(0.0), view.frame(0.7)
    moved = np.abs(a - b).max(axis=-1) > 1e-4
    assert moved.any() and not moved.reshape(-1)[np.setdiff1d(np.arange(moved.size), view.fol_idx)].any()
    cover = cloud_cover(np.linspace(0, 30, 300), oc, np.random.default_rng(1))
    assert cover.min() >= 0 and cover.max() <= 1 and np.ptp(cover) > 0.05
    x0 = standing_rest_pose(model)
    still = lambda t: np.broadcast_to(x0, np.shape(t) + x0.shape).copy()  # noqa: E731

    def beside(t):  # the passer-by 1.5 m to the subject's side, farther from the camera
        out = still(t)
        out[..., 0] -= 1.5
        out[..., 1] -= 1.2
        return out

    cfg = SceneConfig(noise_sigma=0.0, light_W=tuple(sun))
    app = make_human_appearance(np.random.default_rng(1))
    light = make_lighting(np.zeros(1), None, cfg, np.random.default_rng(2))
    alone = HumanFrameRenderer(rt, cam, view.background, app, cfg, np.random.default_rng(0), outdoor=view)
    f1, m1 = next(alone.render(np.zeros(1), still, light, 25.0))
    both = HumanFrameRenderer(rt, cam, view.background, app, cfg, np.random.default_rng(0), outdoor=view,
                              passer_by=PasserBy(HumanRetarget(model, load_human(4)), beside, app))
    f2, m2 = next(both.render(np.zeros(1), still, light, 25.0))
    np.testing.assert_array_equal(m1, m2)  # the passer-by is drawn but not masked
    assert (np.abs(f1.astype(int) - f2.astype(int)).max(axis=-1) > 10).sum() > 50
    # the hard shadow falls on the ground, away from the sun
    _, _, _, _, X = alone.draw(rt.pose(x0[None]).transforms[0])
    sh = alone.shadow(X)
    assert sh.sum() > 20 and np.all(alone._is_floor[sh])
    vs, us = np.nonzero(sh)
    ground = alone._floor_xy[vs, us]
    feet = X[X[:, 2] < 0.05, :2].mean(axis=0)
    assert (ground.mean(axis=0) - feet) @ sun[:2] < 0
    with pytest.raises(ValueError, match="setting"):
        SynthConfig(duration=2.0, body="capsules", setting="outdoor")
    with pytest.raises(ValueError, match="shadow_strength"):
        OutdoorConfig(shadow_strength=2.0)


def test_a_session_that_names_ground_truth_is_refused(made, tmp_path):
    """vimocap.session.truth_inputs (the demo's and benchmarks/tracking.py's check): the made
    session is clean; masks under ground_truth/, a body model, or (before detection) masks anywhere
    are named as truth reaching the tracker."""
    import shutil

    from vimocap.session.truth_inputs import TruthInputError, check_no_truth_inputs, truth_inputs

    info = check_no_truth_inputs(made.folder)
    assert info["subject_model"] is None and all(v is None for v in info["named"].values())
    assert truth_inputs(made.folder) == [] and truth_inputs(made.folder, detected=True) == []

    def variant(name, insert_after, line, folder=None):
        copy = tmp_path / name
        shutil.copytree(made.folder, copy)
        if folder:
            (copy / folder).mkdir(parents=True)
        toml = copy / "session.toml"
        text = toml.read_text()
        k = text.index(insert_after) + len(insert_after)
        toml.write_text(text[:k] + line + text[k:])
        return copy

    under_truth = variant("gt", 'name = "cam0"\n', 'masks = "ground_truth/masks/cam0"\n')
    assert truth_inputs(under_truth, detected=True) == ["cameras.cam0.masks = ground_truth/masks/cam0"]
    with pytest.raises(TruthInputError, match=r"ground truth reaches the tracker through cameras\.cam0\.masks"):
        check_no_truth_inputs(under_truth, detected=True)
    own = variant("own", 'name = "cam0"\n', 'masks = "masks/cam0"\n', folder="masks/cam0")
    assert truth_inputs(own, detected=True) == []  # what vimocap detect writes
    assert truth_inputs(own) == ["cameras.cam0.masks = masks/cam0"]  # named before any detection
    model = variant("model", "[subject]\n", 'model = "ground_truth/subject_model.toml"\n')
    assert truth_inputs(model, detected=True) == ["subject.model = ground_truth/subject_model.toml"]

