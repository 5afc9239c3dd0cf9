"""The subject fitted to a session's keypoints and masks (vimocap.tracking.subject), the image
agreement of a result (vimocap.evaluate.image_eval, ``vimocap evaluate``), and the real Pose2Sim
demo through ``vimocap track`` (skipped where ../shared/data is absent)."""

from __future__ import annotations

import dataclasses
import json
import re
import shutil

import numpy as np
import pytest

from vimocap.body import joint_positions, standing_height
from vimocap.cli.main import main
from vimocap.evaluate.image_eval import image_agreement
from vimocap.results import truth_result
from vimocap.session.io import load_session, load_subject_model
from vimocap.stages.track import FirstPoseConfig, TrackConfig, track_session
from vimocap.tracking.annealing import AnnealingConfig
from vimocap.tracking.config import RefinementConfig, TrackerConfig
from vimocap.session.inputs import InputConfig, load_inputs

# the session renders the capsule model, so the tracker draws capsules
TINY_VIDEO = TrackConfig(
    tracker=TrackerConfig(
        mode="video", shape="capsules", annealing=AnnealingConfig(particles=40, layers=3), refine=RefinementConfig(particles=20, layers=2)
    ),
    first_pose=FirstPoseConfig(refine=2),
    checkpoint_every=0,
    inputs=InputConfig(working_width=120, step=10),
)


@pytest.fixture(scope="module")
def synced(tmp_path_factory):
    """A small synthetic session (3 cameras, COCO-17 detections), synchronised."""
    from vimocap.synth import SynthConfig, synthesize

    root = tmp_path_factory.mktemp("subject")
    session = root / "session"
    synthesize(SynthConfig(body="capsules", duration=2.5, cameras=3, width=320, height=180, seed=5), session, progress=False)
    assert main(["sync", str(session)]) == 0
    return session


def _without_subject(session, dest, keep_height=False):
    """A copy of the session whose [subject] names no model file (nor, by default, a height)."""
    shutil.copytree(session, dest)
    text = (dest / "session.toml").read_text()
    text = re.sub(r'(?m)^model = "subject/model.toml"\n', "", text)
    if not keep_height:
        text = re.sub(r"(?m)^height = .*\n", "", text)
    (dest / "session.toml").write_text(text)
    return dest


def test_the_subject_is_fitted_to_keypoints_where_the_session_names_no_model(synced, tmp_path):
    session = _without_subject(synced, tmp_path / "s")
    truth = load_subject_model(load_session(synced))
    res = track_session(session, tmp_path / "r", TINY_VIDEO)
    sub = res.details["subject"]
    assert sub["method"] == "keypoints" and res.details["init_method"] == "keypoints"
    assert abs(standing_height(res.model) - standing_height(truth)) < 0.04 * standing_height(truth)
    # the first pose from the triangulated keypoints is close to the truth
    with np.load(synced / "ground_truth" / "truth.npz") as z:
        true_j = z["joints_ref"][res.arrays["frame_index"][0]]
    assert np.linalg.norm(res.arrays["joints"][0] - true_j, axis=-1).mean() < 0.08
    # a synthetic body is made of the default humanoid's own capsules, so the session's model is
    # its exact shape here: the fitted one (from keypoints with 2 px noise) comes close to it
    # (the real demo below, a clothed person, is where fitting the shape matters)
    fitted = image_agreement(res)
    plain = track_session(session, tmp_path / "r2", dataclasses.replace(TINY_VIDEO, subject="session"))
    # the session's model, but the first pose still from the keypoints (auto: every camera has them)
    assert plain.details["subject"]["method"] == "session" and plain.details["init_method"] == "keypoints"
    assert res.details["subject"]["trunk"] == "model"  # the filled trunk fits this body worse
    assert fitted["silhouette_iou"]["mean"] > 0.65
    assert fitted["silhouette_iou"]["mean"] > image_agreement(plain)["silhouette_iou"]["mean"] - 0.06


def test_the_subject_size_comes_from_the_keypoints_not_the_model_file(synced, tmp_path):
    from vimocap.body import save_model, scale_model

    session = _without_subject(synced, tmp_path / "s")
    truth = load_subject_model(load_session(synced))
    save_model(scale_model(truth, 1.15), session / "subject" / "big.toml")
    text = (session / "session.toml").read_text().replace("[subject]\n", '[subject]\nmodel = "subject/big.toml"\n')
    (session / "session.toml").write_text(text)
    cfg = dataclasses.replace(TINY_VIDEO, subject="keypoints")
    res = track_session(session, tmp_path / "r", cfg, stop_after=1)
    assert res.details["subject"]["scale"] == pytest.approx(1 / 1.15, rel=0.04)
    assert standing_height(res.model) == pytest.approx(standing_height(truth), rel=0.04)


def test_a_run_with_a_fitted_subject_resumes_exactly(synced, tmp_path):
    session = _without_subject(synced, tmp_path / "s")
    cfg = dataclasses.replace(TINY_VIDEO, checkpoint_every=2)
    whole = track_session(session, tmp_path / "whole", cfg)
    part = track_session(session, tmp_path / "part", cfg, stop_after=3)
    assert not part.complete and part.frames == 3
    done = track_session(session, tmp_path / "part", cfg)
    assert done.complete
    same = lambda d: {k: v for k, v in d.items() if k != "seconds"}  # noqa: E731
    assert same(done.details["subject"]) == same(whole.details["subject"])
    np.testing.assert_array_equal(done.poses, whole.poses)


def test_the_mesh_subject_is_fitted_saved_and_resumed(synced, tmp_path):
    """With the mesh shape the subject fit finds the body surface's shape, height and offset from
    the first frames' keypoints and masks; the RESULT's model file keeps it and a resumed run
    goes on with it to the same poses."""
    from vimocap.body import load_model

    session = _without_subject(synced, tmp_path / "s")
    truth = load_subject_model(load_session(synced))
    cfg = dataclasses.replace(TINY_VIDEO, tracker=dataclasses.replace(TINY_VIDEO.tracker, shape="mesh"),
                              checkpoint_every=2)
    whole = track_session(session, tmp_path / "whole", cfg)
    sub = whole.details["subject"]
    assert sub["method"] == "keypoints" and sub["shape"] == "mesh"
    w = np.asarray(whole.model.surface_shape)
    assert w.shape == (6,) and w.sum() == pytest.approx(1.0, abs=1e-9) and sub["surface_shape"] == pytest.approx(w, abs=1e-3)
    assert abs(standing_height(whole.model) - standing_height(truth)) < 0.06 * standing_height(truth)
    # the session's person is made of capsules, seen at 120 px: the surface fits it only so far
    # (a MakeHuman body rendered and fitted reaches 0.98, tests/test_body_surface.py)
    assert sub["iou_fit"] > 0.5 and -0.05 <= whole.model.surface_offset <= 0.2
    saved = load_model(tmp_path / "whole" / "model.toml")
    assert saved.surface_shape == pytest.approx(whole.model.surface_shape, abs=1e-12)
    assert saved.surface_offset == pytest.approx(whole.model.surface_offset, abs=1e-12)
    part = track_session(session, tmp_path / "part", cfg, stop_after=3)
    assert not part.complete
    done = track_session(session, tmp_path / "part", cfg)
    assert done.complete
    np.testing.assert_array_equal(done.poses, whole.poses)


def test_the_subject_fitted_once_is_the_tracks_own_and_the_session_can_name_it(synced, tmp_path, capsys):
    """vimocap subject: the model a track with the same configuration fits, written as a body-model
    file; with --use the session names it and a later track uses it without fitting again."""
    from vimocap.body.model_io import model_to_dict
    from vimocap.stages.subject import SUBJECT_FILE, fit_session_subject

    session = _without_subject(synced, tmp_path / "s")
    tracked = track_session(session, tmp_path / "r", TINY_VIDEO, stop_after=1)
    assert tracked.details["subject"]["method"] == "keypoints"
    before = (session / "session.toml").read_text()
    rep = fit_session_subject(session, TINY_VIDEO)
    assert rep.path == session / SUBJECT_FILE and not rep.used
    assert model_to_dict(rep.model) == model_to_dict(tracked.model)  # the same fit, to the last digit
    assert (session / "session.toml").read_text() == before  # without use the session is left as it was
    # nothing is replaced unasked, and the session names only a file inside it
    with pytest.raises(ValueError, match="exists; give another file or --overwrite"):
        fit_session_subject(session, TINY_VIDEO)
    with pytest.raises(ValueError, match="outside the session folder"):
        fit_session_subject(session, TINY_VIDEO, out=tmp_path / "elsewhere.toml", use=True)
    with pytest.raises(ValueError, match=r"ends in \.toml"):
        fit_session_subject(session, TINY_VIDEO, out="subject/fitted.txt")
    assert not (tmp_path / "elsewhere.toml").exists() and (session / "session.toml").read_text() == before
    # the command line, with the same inputs; --use names the file
    argv = ["subject", str(session), "--width", "120", "--step", "10", "--seed", str(TINY_VIDEO.seed), "--shape",
            "capsules", "--overwrite", "--use"]
    assert main(argv) == 0
    assert "subject fitted" in capsys.readouterr().out
    assert load_session(session).subject.model == SUBJECT_FILE
    assert model_to_dict(load_subject_model(load_session(session))) == model_to_dict(tracked.model)
    again = track_session(session, tmp_path / "r2", TINY_VIDEO, stop_after=1)
    assert again.details["subject"]["method"] == "session"
    assert model_to_dict(again.model) == model_to_dict(tracked.model)
    # a session without keypoints: the error says what to run
    bare = _without_subject(synced, tmp_path / "bare")
    text = (bare / "session.toml").read_text()
    (bare / "session.toml").write_text(re.sub(r'(?m)^keypoints = ".*"\n', "", text))
    with pytest.raises(ValueError, match="run 'vimocap detect"):
        fit_session_subject(bare, TINY_VIDEO)
    assert not (bare / SUBJECT_FILE).exists()


def test_the_surface_is_fitted_again_on_a_tracks_poses(synced, tmp_path, capsys):
    """vimocap subject --from RESULT: the body surface fitted on the RESULT's tracked poses (frames
    evenly spread over it) against the session's masks, written as the first fit is; with --use a
    later track draws it. Bad input names what is wrong and writes nothing."""
    from vimocap.body.model_io import model_to_dict
    from vimocap.body.surface import load_shape_space
    from vimocap.results import load_result
    from vimocap.stages.subject import REFIT_FILE, refit_session_subject
    from vimocap.tracking.init import surface_silhouette_iou

    session = _without_subject(synced, tmp_path / "s", keep_height=True)
    cfg = dataclasses.replace(TINY_VIDEO, tracker=dataclasses.replace(TINY_VIDEO.tracker, shape="mesh"))
    first = track_session(session, tmp_path / "r", cfg)
    before = (session / "session.toml").read_text()
    rep = refit_session_subject(session, tmp_path / "r", frames=4)
    d = rep.details
    assert d["method"] == "refit" and not rep.used and rep.path == session / REFIT_FILE
    assert (session / "session.toml").read_text() == before
    n = first.poses.shape[0]
    assert len(d["frames"]) == min(4, n) and d["frames"][0] == 0 and d["frames"][-1] == n - 1
    assert d["frames"] == sorted(set(d["frames"]))
    assert d["surface_offset_m_before"] == pytest.approx(first.model.surface_offset, abs=1e-4)
    assert standing_height(rep.model) == pytest.approx(load_session(session).subject.height, abs=0.02)
    # the IoU it reports is the written surface's own on those poses and masks
    from vimocap.session.inputs import load_inputs as _load

    inputs = _load(load_session(session), dataclasses.replace(cfg.inputs, step=1, need_imus=False, masks="files",
                                                                 edges="none"))
    pos = np.searchsorted(inputs.frame_times, first.arrays["times"][d["frames"]])
    masks = np.stack([next(iter(inputs.observations(int(k), int(k) + 1))).masks for k in pos])
    iou = surface_silhouette_iou(rep.model, inputs.cameras, first.poses[d["frames"]], masks, load_shape_space())
    assert float(iou.mean()) == pytest.approx(d["iou_fit"], abs=1e-4)
    assert 0.3 < d["iou_fit"] <= 1.0
    # nothing is replaced unasked; a capsule track, another session's track and no frames are refused
    with pytest.raises(ValueError, match="exists; give another file or --overwrite"):
        refit_session_subject(session, tmp_path / "r")
    caps = track_session(session, tmp_path / "rc", TINY_VIDEO, stop_after=2)
    with pytest.raises(ValueError, match="tracked with the capsules"):
        refit_session_subject(session, caps.folder, out="subject/other.toml")
    other = _without_subject(synced, tmp_path / "other", keep_height=True)
    with pytest.raises(ValueError, match="was tracked on"):
        refit_session_subject(other, tmp_path / "r")
    with pytest.raises(ValueError, match="frames: expected an integer >= 1"):
        refit_session_subject(session, tmp_path / "r", frames=0, out="subject/other.toml")
    assert not (session / "subject" / "other.toml").exists() and not (other / REFIT_FILE).exists()
    # the command line: --use names it, and a later track draws that surface
    assert main(["subject", str(session), "--from", str(tmp_path / "r"), "--frames", "4", "--overwrite", "--use"]) == 0
    assert "fitted again on 4 tracked poses" in capsys.readouterr().out
    assert load_session(session).subject.model == REFIT_FILE
    again = track_session(session, tmp_path / "r2", cfg, stop_after=1)
    assert again.details["subject"]["method"] == "session"
    assert model_to_dict(again.model) == model_to_dict(rep.model)
    assert load_result(tmp_path / "r2").model.surface_offset == pytest.approx(rep.model.surface_offset, abs=1e-12)


def test_subject_keypoints_without_keypoints_is_an_error(synced, tmp_path):
    session = _without_subject(synced, tmp_path / "s")
    text = (session / "session.toml").read_text()
    (session / "session.toml").write_text(re.sub(r'(?m)^keypoints = ".*"\n', "", text))
    cfg = dataclasses.replace(TINY_VIDEO, subject="keypoints")
    with pytest.raises(ValueError, match="needs 2D keypoints in every camera"):
        track_session(session, tmp_path / "r", cfg)
    # auto falls back to the session's model and the coarse search
    res = track_session(session, tmp_path / "r", TINY_VIDEO, stop_after=1)
    assert res.details["subject"]["method"] == "session" and res.details["init_method"] == "search"


def test_subject_height_scales_the_default_humanoid(synced, tmp_path):
    session = _without_subject(synced, tmp_path / "s", keep_height=True)
    s = load_session(session)
    assert standing_height(load_subject_model(s)) == pytest.approx(s.subject.height, rel=1e-9)


def test_image_agreement_of_the_truth_and_of_a_shifted_truth(synced, tmp_path):
    truth = truth_result(synced, mode="video")
    good = image_agreement(truth)
    # masks are the true silhouettes at full resolution; the keypoints the true points + 2 px noise
    assert good["silhouette_iou"]["mean"] > 0.9
    assert good["keypoint_error_px"]["median"] < 4.0
    assert set(good["silhouette_iou_per_camera"]) == set(load_session(synced).camera_names)
    shifted = truth.poses.copy()
    shifted[:, 0] += 0.15  # 15 cm along x
    from dataclasses import replace

    moved = replace(truth, arrays={**truth.arrays, "joints": joint_positions(truth.model, shifted), "poses": shifted})
    bad = image_agreement(moved)
    assert bad["silhouette_iou"]["mean"] < good["silhouette_iou"]["mean"] - 0.2
    assert bad["keypoint_error_px"]["median"] > 2 * good["keypoint_error_px"]["median"]


def test_evaluate_reports_the_image_agreement(synced, tmp_path, capsys):
    res = track_session(synced, tmp_path / "r", TINY_VIDEO)
    assert main(["evaluate", str(res.folder), "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert 0.5 < ev["silhouette_iou_mean"] <= 1.0 and ev["keypoint_error_px_median"] > 0
    assert set(ev["silhouette_iou_per_camera"]) == set(load_session(synced).camera_names)
    assert main(["evaluate", str(res.folder), "--min-iou", "0.999"]) == 1
    assert "silhouette IoU" in capsys.readouterr().out
    assert main(["evaluate", str(res.folder), "--json", "--no-images"]) == 0
    assert json.loads(capsys.readouterr().out)["silhouette_iou_mean"] is None


def test_evaluate_in_a_camera_the_tracking_left_out(synced, tmp_path, capsys):
    import tomli_w
    import tomllib

    from vimocap.session.io import session_from_dict

    shutil.copytree(synced, tmp_path / "two")
    doc = tomllib.loads((tmp_path / "two" / "session.toml").read_text())
    left = doc["cameras"][-1]["name"]
    doc["cameras"] = doc["cameras"][:-1]
    doc["sync"]["camera_offsets"].pop(left)
    for k in ("camera_drifts",):
        doc["sync"].get(k, {}).pop(left, None)
    session_from_dict(doc)  # still a valid session
    (tmp_path / "two" / "session.toml").write_text(tomli_w.dumps(doc))
    res = track_session(tmp_path / "two", tmp_path / "r", TINY_VIDEO)
    assert main(["evaluate", str(res.folder), "--json", "--images-session", str(synced)]) == 0
    ev = json.loads(capsys.readouterr().out)
    per = ev["silhouette_iou_per_camera"]
    assert left in per and len(per) == 3 and ev["images_session"] == str(synced)
    # the left-out view agrees less well than the views the tracking fitted, yet it is the same body
    assert 0.3 < per[left] < max(v for k, v in per.items() if k != left) + 0.05


def _pose2sim_session(demo, folder, cameras=("cam01", "cam02", "cam03", "cam04")):
    from vimocap.vision.calib_io import read_qualisys_qca, save_calibration

    folder.mkdir()
    save_calibration(folder / "calib.toml", read_qualisys_qca(demo / "calibration" / "Calib.qca.txt"))
    lines = ['format = "vimocap.session"', "version = 1", 'name = "pose2sim-demo"', ""]
    for c in cameras:
        lines += ["[[cameras]]", f'name = "{c}"', f'video = "{demo / "videos" / (c + ".mp4")}"',
                  'calibration = "calib.toml"', "fps = 60.0", f'masks = "{demo / "masks" / c}"',
                  f'keypoints = "{demo / "keypoints" / (c + ".json")}"', ""]
    offsets = ", ".join(f"{c} = 0.0" for c in cameras)
    lines += ["[sync]", f'reference = "{cameras[0]}"', f"camera_offsets = {{ {offsets} }}", 'method = "given"']
    (folder / "session.toml").write_text("\n".join(lines) + "\n")
    return folder


def test_the_real_demo_through_vimocap_track(shared_data, tmp_path):
    demo = shared_data / "pose2sim_demo"
    session = _pose2sim_session(demo, tmp_path / "p2s")
    inputs = load_inputs(session, InputConfig(working_width=100, need_imus=False))
    # the 1080-px videos on the 1088-px calibration: as the keypoints say (benchmarks/real_video.py)
    assert inputs.alignment == ["left", "center", "left", "left"]
    cfg = TrackConfig(
        tracker=TrackerConfig(
            mode="video", annealing=AnnealingConfig(particles=60, layers=4), refine=RefinementConfig(particles=0)
        ),
        checkpoint_every=0,
        inputs=InputConfig(working_width=100, end=0.25, need_imus=False),
    )
    res = track_session(session, tmp_path / "r", cfg)
    assert res.details["subject"]["method"] == "keypoints"
    agree = image_agreement(res)
    # the default humanoid as it is gives ~0.55 here; the fitted subject ~0.8
    assert agree["silhouette_iou"]["mean"] > 0.7
    assert agree["keypoint_error_px"]["median"] < 30.0


def test_a_subject_out_of_view_in_the_first_frames_is_named(synced, tmp_path):
    import json as _json

    session = _without_subject(synced, tmp_path / "s")
    for f in sorted((session / "keypoints").glob("*.json")):
        dets = _json.loads(f.read_text())
        for d in dets:
            d["keypoints"] = [0.0] * len(d["keypoints"])  # nothing detected
        f.write_text(_json.dumps(dets))
    cfg = dataclasses.replace(TINY_VIDEO, subject="keypoints")
    with pytest.raises(ValueError, match=r"fitting the subject to the keypoints of frames \[0, 3, 6, 9\] failed"):
        track_session(session, tmp_path / "r", cfg)
    assert not (tmp_path / "r" / "result.toml").exists()
    # auto goes on with the session's model and the coarse search, and says why
    res = track_session(session, tmp_path / "r", TINY_VIDEO, stop_after=1)
    assert res.details["subject"]["method"] == "session" and res.details["init_method"] == "search"
    assert "failed" in res.details["subject"]["keypoints_fit_failed"]


def test_calibrate_refine_a_session_names_the_refined_cameras(synced, tmp_path, capsys):
    from scipy.spatial.transform import Rotation

    from vimocap.geometry import rot_z
    from vimocap.session.format import CalibrationResults
    from vimocap.session.io import load_cameras, update_calibration
    from vimocap.vision.calib_io import load_calibration, save_calibration

    session = tmp_path / "s"
    shutil.copytree(synced, session)
    s = load_session(session)
    true = load_cameras(s)
    calib = session / s.cameras[0].calibration
    turned = list(load_calibration(calib))
    k = [c.name for c in turned].index(true[1].name)
    R = Rotation.from_rotvec(np.radians([0.4, -0.5, 0.3])).as_matrix() @ turned[k].R_CW
    turned[k] = turned[k].with_pose(R, -R @ turned[k].center_W)
    save_calibration(calib, turned)
    update_calibration(session, CalibrationResults(R_WI=rot_z(0.3), method="test"))
    with np.load(session / "ground_truth" / "truth.npz") as z:
        pts = z["joints_ref"].reshape(-1, 3)

    def px(a, b):
        return float(np.max(np.linalg.norm(a.project(pts) - b.project(pts), axis=-1)))

    assert px(load_cameras(load_session(session))[1], true[1]) > 3.0
    assert main(["calibrate", "refine", str(session), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    s2 = load_session(session)
    assert s2.calibration.cameras == "calibration/refined.toml" and (session / "calibration" / "refined.toml").is_file()
    np.testing.assert_allclose(s2.calibration.R_WI, rot_z(0.3))  # the rest of [calibration] is kept
    cams = load_cameras(s2)
    assert px(cams[1], true[1]) < 1.0
    assert max(rep["corrections_deg"], key=rep["corrections_deg"].get) == true[1].name
    for c in (0, 2):
        assert px(cams[c], true[c]) < 0.5
    # a session names its own keypoint files
    assert main(["calibrate", "refine", str(session), "--keypoints", "a.json"]) == 2
    assert "names its cameras' keypoint files" in capsys.readouterr().err
