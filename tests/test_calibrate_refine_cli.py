"""``vimocap calibrate refine``: a rig with one camera turned, COCO-17 detections of a moving
humanoid in each camera; and the real Pose2Sim demo (skipped where ../shared/data is absent)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vimocap.body import default_humanoid, joint_positions
from vimocap.cli.main import main as cli_main
from vimocap.synth.detections import coco_detections, write_coco_detections
from vimocap.vision.calib_io import load_calibration, load_calibration_metadata, save_calibration
from vimocap.vision.camera import Camera, intrinsic_matrix

MODEL = default_humanoid()
W, H = 640, 480


def _rig():
    K = intrinsic_matrix(520.0, 520.0, W / 2 - 0.5, H / 2 - 0.5)
    return [Camera.look_at(f"cam{i}", W, H, K, [4.5 * np.cos(a), 4.5 * np.sin(a), 1.7], [0, 0, 0.9])
            for i, a in enumerate(np.radians([-75, -25, 25, 75]))]


def _poses(n=40, seed=0):
    rng = np.random.default_rng(seed)
    x = np.tile(MODEL.zero_pose(), (n, 1))
    t = np.linspace(0, 2 * np.pi, n)
    x[:, 0], x[:, 1], x[:, 2] = 0.4 * np.cos(t), 0.3 * np.sin(t), 0.93
    x[:, MODEL.dof_index("root_rz")] = t
    for name, amp in (("r_shoulder_y", -1.2), ("l_shoulder_x", 1.0), ("r_elbow_y", 1.0), ("l_hip_y", -0.6),
                      ("r_knee_y", 0.8)):
        x[:, MODEL.dof_index(name)] = amp * (0.5 + 0.5 * np.sin(2 * t + rng.uniform(0, 6)))
    return x


def _turned(cam, rotvec_deg):
    R = Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix() @ cam.R_CW
    return cam.with_pose(R, -R @ cam.center_W)


def _setup(tmp_path, turned=2, rotvec_deg=(0.5, -0.6, 0.2)):
    true = _rig()
    poses = _poses()
    rng = np.random.default_rng(1)
    files = []
    for cam in true:
        files.append(write_coco_detections(tmp_path / f"{cam.name}.json",
                                           coco_detections(MODEL, cam, poses, rng, noise_px=0.5, dropout=0.02)))
    given_cams = list(true)
    given_cams[turned] = _turned(true[turned], rotvec_deg)
    calib = save_calibration(tmp_path / "calib.toml", given_cams)
    pts = joint_positions(MODEL, poses).reshape(-1, 3)
    return true, given_cams, calib, files, pts


def _px(a, b, X):
    return float(np.max(np.linalg.norm(a.project(X) - b.project(X), axis=-1)))


def test_refine_turns_the_turned_camera_back_and_keeps_the_input(tmp_path, capsys):
    true, given_cams, calib, files, pts = _setup(tmp_path)
    before = calib.read_bytes()
    out = tmp_path / "refined.toml"
    rc = cli_main(["calibrate", "refine", str(calib), "--keypoints", *map(str, files), "--out", str(out), "--json"])
    assert rc == 0
    rep = json.loads(capsys.readouterr().out)
    assert calib.read_bytes() == before
    refined = {c.name: c for c in load_calibration(out)}
    assert _px(given_cams[2], true[2], pts) > 5.0
    assert _px(refined["cam2"], true[2], pts) < 0.6
    for c in (0, 1, 3):
        assert _px(refined[f"cam{c}"], true[c], pts) < 0.3
        np.testing.assert_allclose(refined[f"cam{c}"].center_W, true[c].center_W, atol=1e-9)
    assert max(rep["corrections_deg"], key=rep["corrections_deg"].get) == "cam2"
    assert rep["keypoint_error_after_px"]["cam2"] < 0.5 * rep["keypoint_error_before_px"]["cam2"]
    meta = load_calibration_metadata(out)
    assert meta["source"] == "vimocap calibrate refine" and meta["corrections_deg"] == rep["corrections_deg"]
    # the table form, and --out is never silently replaced
    assert cli_main(["calibrate", "refine", str(calib), "--keypoints", *map(str, files), "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    assert cli_main(["calibrate", "refine", str(calib), "--keypoints", *map(str, files), "--out", str(out),
                     "--overwrite"]) == 0
    assert "cam2: turned" in capsys.readouterr().out


@pytest.mark.parametrize("argv_tail, message", [
    (["--names", "cam0", "cam1", "camX", "cam3"], "camera 'camX', which"),
    (["--names", "cam0", "cam1"], "--names: expected 4 names"),
    (["--step", "0"], "--step"),
])
def test_refine_bad_input_is_named(tmp_path, capsys, argv_tail, message):
    _, _, calib, files, _ = _setup(tmp_path)
    out = tmp_path / "refined.toml"
    rc = cli_main(["calibrate", "refine", str(calib), "--keypoints", *map(str, files), "--out", str(out), *argv_tail])
    assert rc == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_refine_refuses_too_few_cameras_and_its_own_input(tmp_path, capsys):
    _, _, calib, files, _ = _setup(tmp_path)
    assert cli_main(["calibrate", "refine", str(calib), "--keypoints", *map(str, files[:2]),
                     "--out", str(tmp_path / "r.toml")]) == 2
    assert "at least 3" in capsys.readouterr().err
    assert cli_main(["calibrate", "refine", str(calib), "--keypoints", *map(str, files), "--out", str(calib),
                     "--overwrite"]) == 2
    assert "is the input calibration" in capsys.readouterr().err


def test_refine_the_real_demo_finds_cam03_off(tmp_path, capsys, shared_data):
    d = shared_data / "pose2sim_demo"
    out = tmp_path / "refined.toml"
    rc = cli_main(["calibrate", "refine", str(d / "calibration" / "Calib.qca.txt"), "--keypoints",
                   *(str(d / "keypoints" / f"cam0{i}.json") for i in range(1, 5)), "--out", str(out), "--json"])
    assert rc == 0
    rep = json.loads(capsys.readouterr().out)
    corr = rep["corrections_deg"]
    # cam03's keypoints sit ~19 px right and ~17 px below the other views' triangulation (1 deg)
    assert max(corr, key=corr.get) == "cam03" and 0.6 < corr["cam03"] < 1.5
    assert rep["keypoint_error_after_px"]["cam03"] < 0.7 * rep["keypoint_error_before_px"]["cam03"]
    assert rep["alignment"] == {"cam01": "left", "cam02": "center"}
    assert rep["rejected"] == []
