"""2D keypoint readers (MediaPipe 33, COCO-17 / MMPose, OpenPose BODY_25) and the model mapping."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vimocap.body import default_humanoid, joint_positions
from vimocap.vision.camera import Camera, intrinsic_matrix
from vimocap.vision.keypoints import (
    BODY_25,
    COCO_17,
    MEDIAPIPE_33,
    KeypointMapping,
    keypoint_mapping,
    read_coco_json,
    read_keypoints,
    read_mediapipe_json,
    read_openpose_folder,
    to_working_pixels,
)

MODEL = default_humanoid()


def _mp_doc(n_frames=3, null_frame=None):
    rng = np.random.default_rng(0)
    frames = []
    for f in range(n_frames):
        k = np.column_stack([rng.uniform(0, 1080, 33), rng.uniform(0, 1920, 33), rng.uniform(0.2, 1, 33)])
        frames.append({"frame": f, "keypoints": None if f == null_frame else k.round(3).tolist()})
    return {"format": "mediapipe_pose_33", "image_size": [1080, 1920], "fps": 60, "frames": frames}


def _write(path, doc):
    path.write_text(json.dumps(doc))
    return path


def test_mediapipe_reader_shifts_to_pixel_centres_and_marks_missing_frames(tmp_path):
    doc = _mp_doc(3, null_frame=1)
    tr = read_mediapipe_json(_write(tmp_path / "cam.json", doc))
    assert tr.format == "mediapipe_pose_33" and tr.names == MEDIAPIPE_33
    assert tr.image_size == (1080, 1920) and tr.fps == 60.0 and len(tr) == 3
    k0 = np.array(doc["frames"][0]["keypoints"])
    np.testing.assert_allclose(tr.keypoints[0, :, :2], k0[:, :2] - 0.5)  # corner origin -> OpenCV pixel centres
    np.testing.assert_allclose(tr.keypoints[0, :, 2], k0[:, 2])
    assert np.all(np.isnan(tr.keypoints[1, :, :2])) and np.all(tr.keypoints[1, :, 2] == 0)
    assert np.all(tr.at(7)[:, 2] == 0)  # a frame the file does not have
    centre = read_mediapipe_json(tmp_path / "cam.json", pixel_origin="center")
    np.testing.assert_allclose(centre.keypoints[0, :, :2], k0[:, :2])


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d.update(format="coco"), "format"),
    (lambda d: d.update(frames={"a": 1}), "frames"),
    (lambda d: d["frames"][1].update(keypoints=[[1.0, 2.0, 0.5]] * 32), "frames[1].keypoints"),
    (lambda d: d["frames"][2].update(keypoints=[["a", 2.0, 0.5]] * 33), "frames[2].keypoints"),
    (lambda d: d["frames"][0].update(frame=-3), "frames[0].frame"),
    (lambda d: d["frames"][0].pop("keypoints"), "frames[0]"),
    (lambda d: d.update(image_size=[1080]), "image_size"),
    (lambda d: d.update(fps="sixty"), "fps"),
    (lambda d: d["frames"].reverse(), "frame"),
])
def test_mediapipe_reader_rejects_malformed_files_naming_file_and_field(tmp_path, mutate, field):
    doc = _mp_doc(3)
    mutate(doc)
    path = _write(tmp_path / "bad.json", doc)
    with pytest.raises(ValueError, match=r"bad\.json") as exc:
        read_mediapipe_json(path)
    assert field in str(exc.value)


def test_readers_reject_invalid_json_and_missing_files(tmp_path):
    bad = tmp_path / "broken.json"
    bad.write_text("{not json")
    for reader in (read_mediapipe_json, read_coco_json, read_keypoints):
        with pytest.raises(ValueError, match=r"broken\.json.*not valid JSON"):
            reader(bad)
    with pytest.raises(ValueError, match=r"nothere\.json"):
        read_mediapipe_json(tmp_path / "nothere.json")


def test_coco_results_keep_the_best_person_per_image(tmp_path):
    rng = np.random.default_rng(1)
    a = np.column_stack([rng.uniform(0, 640, 17), rng.uniform(0, 480, 17), np.full(17, 0.9)])
    b = a.copy()
    b[:, 2] = 0.3
    b[:, :2] += 50
    c = a.copy()
    c[3, 2] = 0.0  # an unlabelled keypoint
    dets = [{"image_id": 0, "category_id": 1, "keypoints": b.ravel().tolist(), "score": 0.4},
            {"image_id": 0, "category_id": 1, "keypoints": a.ravel().tolist(), "score": 0.9},
            {"image_id": 2, "category_id": 1, "keypoints": c.ravel().tolist(), "score": 0.8}]
    tr = read_coco_json(_write(tmp_path / "coco.json", dets))
    assert tr.names == COCO_17 and tr.frames.tolist() == [0, 2]
    np.testing.assert_allclose(tr.keypoints[0], a)
    assert tr.keypoints[1, 3, 2] == 0 and np.all(np.isnan(tr.keypoints[1, 3, :2]))
    assert read_keypoints(tmp_path / "coco.json").format == "coco_17"
    dets[1]["keypoints"] = dets[1]["keypoints"][:-3]
    with pytest.raises(ValueError, match=r"coco.json: field '\[1\].keypoints'"):
        read_coco_json(_write(tmp_path / "coco.json", dets))
    with pytest.raises(ValueError, match="image_id"):
        read_coco_json(_write(tmp_path / "coco.json", [{"image_id": "x", "keypoints": a.ravel().tolist()}]))


def test_mmpose_predictions(tmp_path):
    xy = np.arange(34, dtype=float).reshape(17, 2)
    doc = [{"frame_id": 5, "instances": [{"keypoints": xy.tolist(), "keypoint_scores": [0.8] * 17}]},
           {"frame_id": 6, "instances": []}]
    tr = read_coco_json(_write(tmp_path / "mm.json", doc))
    assert tr.frames.tolist() == [5, 6]
    np.testing.assert_allclose(tr.keypoints[0, :, :2], xy)
    assert np.all(tr.keypoints[1, :, 2] == 0)
    doc[0]["instances"][0]["keypoint_scores"] = [0.8] * 16
    with pytest.raises(ValueError, match=r"mm.json: field '\[0\].instances\[0\].keypoint_scores'"):
        read_coco_json(_write(tmp_path / "mm.json", doc))


def test_openpose_folder(tmp_path):
    rng = np.random.default_rng(2)
    people = [np.column_stack([rng.uniform(0, 100, 25), rng.uniform(0, 100, 25), np.full(25, s)]) for s in (0.5, 0.7)]
    for f in (3, 1):
        doc = {"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d": p.ravel().tolist()} for p in people]}
        _write(tmp_path / f"clip_{f:012d}_keypoints.json", doc)
    _write(tmp_path / f"clip_{2:012d}_keypoints.json", {"people": []})
    tr = read_openpose_folder(tmp_path)
    assert tr.names == BODY_25 and tr.frames.tolist() == [1, 2, 3]
    np.testing.assert_allclose(tr.keypoints[0], people[1])  # the more confident person
    assert np.all(tr.keypoints[1, :, 2] == 0)
    assert read_keypoints(tmp_path).format == "body_25"
    _write(tmp_path / f"clip_{4:012d}_keypoints.json", {"people": [{"pose_keypoints_2d": [1.0] * 74}]})
    with pytest.raises(ValueError, match=r"clip_000000000004_keypoints.json: field 'people\[0\].pose_keypoints_2d'"):
        read_openpose_folder(tmp_path)
    with pytest.raises(ValueError, match="people"):
        _write(tmp_path / f"clip_{4:012d}_keypoints.json", {"persons": []})
        read_openpose_folder(tmp_path)


@pytest.mark.parametrize("fmt", ["mediapipe_pose_33", "coco_17", "body_25"])
def test_mapping_covers_the_main_joints(fmt):
    mp = keypoint_mapping(fmt, MODEL)
    for name in ("r_hip", "l_hip", "r_knee", "l_knee", "r_ankle", "l_ankle", "r_shoulder", "l_shoulder", "r_elbow",
                 "l_elbow", "r_hand", "l_hand", "head"):
        assert name in mp.names
    assert ("r_heel" in mp.names) == (fmt != "coco_17")
    np.testing.assert_allclose(mp.landmark_weights.sum(axis=1), 1.0)
    np.testing.assert_allclose(mp.model_weights.sum(axis=1), 1.0)
    assert "r_heel" not in keypoint_mapping(fmt, MODEL, feet=False).names
    assert keypoint_mapping(fmt, MODEL, include=["head", "r_hip"]).names == ("r_hip", "head")
    with pytest.raises(ValueError, match="include"):
        keypoint_mapping(fmt, MODEL, include=["tail"])


def test_mapping_applies_landmark_averages_and_model_points():
    mp = keypoint_mapping("mediapipe_pose_33", MODEL)
    k = np.zeros((33, 3))
    k[:, 2] = 0.9
    k[MEDIAPIPE_33.index("left_ear")] = [10, 20, 0.8]
    k[MEDIAPIPE_33.index("right_ear")] = [30, 40, 0.6]
    k[MEDIAPIPE_33.index("left_knee")] = [np.nan, np.nan, 0.0]
    out = mp.apply(k[None])[0]
    head = mp.names.index("head")
    np.testing.assert_allclose(out[head], [20, 30, 0.6])  # midpoint, the lower confidence
    lk = mp.names.index("l_knee")
    assert out[lk, 2] == 0 and np.isnan(out[lk, 0])
    P = joint_positions(MODEL, MODEL.zero_pose())
    pts = mp.model_points(P)
    names = MODEL.joint_position_names
    np.testing.assert_allclose(pts[mp.names.index("r_knee")], P[names.index("r_knee")])
    # the head point lies between neck and head top, at the head sphere's centre height
    k_head = MODEL.segment_index("head")
    centre = MODEL.zero_centres[k_head] + MODEL.segments[k_head].capsules[0].p0
    assert np.linalg.norm(pts[head] - centre) < 1e-9
    with pytest.raises(ValueError, match="keypoints"):
        mp.apply(np.zeros((17, 3)))
    with pytest.raises(ValueError, match="sum to 1"):
        KeypointMapping("coco_17", ("a",), np.zeros((1, 17)), ("x",), np.ones((1, 1)))


def test_to_working_pixels_matches_the_resized_camera():
    cam = Camera("c", 1080, 1920, intrinsic_matrix(1500, 1500, 530, 960), None, np.eye(3), [0, 0, 3.0])
    work = cam.resized(135, 240)
    X = np.random.default_rng(3).uniform(-0.5, 0.5, size=(20, 3))
    uv = cam.project(X)
    kp = np.column_stack([uv, np.full(20, 0.7)])
    out = to_working_pixels(kp, cam.size, work.size)
    np.testing.assert_allclose(out[:, :2], work.project(X), atol=1e-9)
    np.testing.assert_allclose(out[:, 2], 0.7)
    with pytest.raises(ValueError, match="working_size"):
        to_working_pixels(kp, cam.size, (0, 240))


def test_demo_keypoints(shared_data):
    tracks = [read_mediapipe_json(shared_data / "pose2sim_demo" / "keypoints" / f"cam0{i}.json") for i in range(1, 5)]
    assert [t.image_size for t in tracks] == [(1080, 1920), (1080, 1920), (1088, 1920), (1088, 1920)]
    mp = keypoint_mapping("mediapipe_pose_33", MODEL)
    for t in tracks:
        assert len(t) == 100 and t.keypoints.shape == (100, 33, 3) and t.fps == 60.0
        assert np.all(t.keypoints[..., 2] > 0)  # a detection in every frame
        m = mp.apply(t.keypoints)
        assert m.shape == (100, len(mp), 3)
        w, h = t.image_size
        assert np.all((m[..., 0] > -0.5) & (m[..., 0] < w) & (m[..., 1] > -0.5) & (m[..., 1] < h))


def test_keypoints_where_selects_by_the_segments_each_model_point_is_fixed_in():
    """Fixed in the right shank: its knee (the shank's origin) and ankle (its child's origin), not
    the hip or the thigh's other points; moved with the right leg: knee to foot, not the hip."""
    from vimocap.vision.keypoints import keypoint_mapping, keypoints_where

    model = default_humanoid()
    mapping = keypoint_mapping("mediapipe_pose_33", model, feet=True)
    names = lambda ks: {mapping.names[k] for k in ks}  # noqa: E731
    shank = model.segment_index("r_shank")
    assert names(keypoints_where(model, mapping, fixed_in=shank)) == {"r_knee", "r_ankle"}
    leg = np.zeros(model.n_segments, dtype=bool)
    leg[[model.segment_index(n) for n in ("r_thigh", "r_shank", "r_foot")]] = True
    moved = names(keypoints_where(model, mapping, moved_by=leg))
    assert {"r_knee", "r_ankle"} <= moved and "r_hip" not in moved and not any(n.startswith("l_") for n in moved)
    assert keypoints_where(model, mapping, moved_by=np.zeros(model.n_segments, dtype=bool)) == ()
    with pytest.raises(ValueError, match="one of them"):
        keypoints_where(model, mapping)
