"""Perception (vimocap.perception, ``vimocap detect``): masks over time, the subject's blobs, the
landmark maps, offline background subtraction, and MediaPipe on real frames of the Pose2Sim demo
(skipped, saying why, where ../shared/data or the detector is absent)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from vimocap.cli.main import main
from vimocap.perception import keypoint_box, mediapipe_to_coco17, smooth_masks, subject_mask, swap_names
from vimocap.perception.background import OfflineBackgroundConfig, offline_background_masks
from vimocap.perception.video_detect import CameraJob, read_state, run_camera
from vimocap.stages.detect import DetectConfig, detect_session
from vimocap.session.io import load_session, update_cameras
from vimocap.vision.keypoint_swaps import left_right_permutation
from vimocap.vision.keypoints import COCO_17, MEDIAPIPE_33, read_keypoints, read_mediapipe_json
from vimocap.vision.observations import read_mask


# ---------------------------------------------------------------------------------------------- masks over time
def _smooth_reference(p: np.ndarray, thr: float) -> np.ndarray:
    """The rule of smooth_masks on a stacked (T, H, W) array."""
    b = p > thr
    out = b.copy()
    out[1:-1] |= b[:-2] & b[2:]
    return out.astype(np.uint8)


@given(arrays(np.float32, st.tuples(st.integers(1, 6), st.integers(1, 5), st.integers(1, 5)),
              elements=st.floats(0, 1, width=32)), st.sampled_from([0.3, 0.5, 0.7]))
def test_smooth_masks_matches_the_reference_and_never_removes_a_detection(p, thr):
    got = np.stack(list(smooth_masks(iter(p), thr)))
    np.testing.assert_array_equal(got, _smooth_reference(p, thr))
    assert np.all(got >= (p > thr))  # only fills: a fast limb seen in frame t stays in frame t


def test_smooth_masks_fills_a_one_frame_hole_and_does_not_lag_a_fast_limb():
    T, W = 6, 60
    p = np.zeros((T, 10, W), dtype=np.float32)
    for t in range(T):
        p[t, 2:8, 10 * t:10 * t + 6] = 1.0  # moves 10 px a frame: its frames do not overlap
    p[:, 4:6, 0:2] = 1.0  # a static part
    p[3, 4:6, 0:2] = 0.0  # ... that the detector drops in frame 3
    got = np.stack(list(smooth_masks(iter(p))))
    assert got[3, 4:6, 0:2].all()  # the hole is filled
    for t in range(T):  # the moving block is where frame t sees it, not where it was
        assert got[t, 2:8, 10 * t:10 * t + 6].all()
        others = np.ones(W, bool)
        others[10 * t:10 * t + 6] = False
        others[0:2] = False
        assert not got[t, 2:8][:, others].any()


def test_the_subject_mask_keeps_the_blobs_of_the_subject_and_cuts_a_neighbour():
    m = np.zeros((100, 200), np.uint8)
    m[20:80, 20:60] = 1  # the subject
    m[30:40, 150:170] = 1  # someone far away
    m[50:60, 60:130] = 1  # a neighbour touching the subject's box
    kp = np.array([[25.0, 25.0, 0.9], [55.0, 75.0, 0.9], [40.0, 50.0, 0.9]])
    box = keypoint_box(kp, (200, 100), margin=0.1)
    clip = keypoint_box(kp, (200, 100), margin=0.5)
    out = subject_mask(m, box, clip)
    assert out[20:80, 20:60].all()
    assert not out[30:40, 150:170].any()
    assert not out[:, clip[2]:].any() and out[50:60, 60:clip[2]].all()
    assert not subject_mask(m, None).any()  # nobody found: empty
    assert keypoint_box(kp[:2], (200, 100)) is None  # too few keypoints


# ---------------------------------------------------------------------------------------------- landmark maps
def test_coco17_is_the_same_points_of_mediapipe():
    kp = np.random.default_rng(0).normal(size=(4, 33, 3))
    coco = mediapipe_to_coco17(kp)
    assert coco.shape == (4, 17, 3)
    for j, name in enumerate(COCO_17):
        np.testing.assert_array_equal(coco[:, j], kp[:, MEDIAPIPE_33.index(name)])
    with pytest.raises(ValueError, match="33, 3"):
        mediapipe_to_coco17(np.zeros((17, 3)))


def test_swap_names_pair_every_left_and_right_landmark():
    names = swap_names()
    perm = left_right_permutation(names)
    np.testing.assert_array_equal(perm[perm], np.arange(33))  # an involution
    for j, n in enumerate(MEDIAPIPE_33):
        other = n.replace("left", "@").replace("right", "left").replace("@", "right")
        assert MEDIAPIPE_33[perm[j]] == (other if other in MEDIAPIPE_33 else n)


# ---------------------------------------------------------------------------------------------- background
def _textured_scene(rng, n=60, w=160, h=120, still=12):
    """BGR frames of a textured static scene and a block that stands still for ``still`` frames, then moves;
    and the block's true masks."""
    bg = rng.integers(40, 200, size=(h, w, 3), dtype=np.uint8)
    bg = cv2.GaussianBlur(bg, (5, 5), 0)
    frames, truth = [], []
    for t in range(n):
        x = 20 if t < still else 20 + 2 * (t - still)
        img = np.clip(bg + rng.normal(0, 2.0, bg.shape), 0, 255).astype(np.uint8)  # sensor noise
        img[40:90, x:x + 25] = (30, 200, 230)
        m = np.zeros((h, w), np.uint8)
        m[40:90, x:x + 25] = 1
        frames.append(img)
        truth.append(m)
    return frames, truth


@pytest.mark.parametrize("method", ["mog2", "knn"])
def test_offline_background_subtraction_keeps_a_subject_that_stands_still_at_the_start(method):
    frames, truth = _textured_scene(np.random.default_rng(1))
    masks = list(offline_background_masks(lambda: iter(frames), len(frames), OfflineBackgroundConfig(method=method)))
    assert len(masks) == len(frames)
    ious = [(m & t).sum() / (m | t).sum() for m, t in zip(masks, truth)]
    assert min(ious[:12]) > 0.8, ious[:12]  # the still start is not learnt as background
    assert np.mean(ious) > 0.85


def test_background_config_refuses_bad_values():
    with pytest.raises(ValueError, match="method"):
        OfflineBackgroundConfig(method="median")
    with pytest.raises(ValueError, match="learn_frames"):
        OfflineBackgroundConfig(learn_frames=0)


# ---------------------------------------------------------------------------------------------- sessions
def _write_video(path: Path, frames, fps=25.0) -> None:
    h, w = frames[0].shape[:2]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    assert vw.isOpened()
    for f in frames:
        vw.write(f)
    vw.release()


def _session(folder: Path, cams: dict, calibration: str, fps: float, synced=True) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    lines = ['format = "vimocap.session"', "version = 1", 'name = "detect-test"', ""]
    for name, video in cams.items():
        lines += ["[[cameras]]", f'name = "{name}"', f'video = "{video}"', f'calibration = "{calibration}"',
                  f"fps = {fps}", ""]
    if synced:
        first = next(iter(cams))
        offs = ", ".join(f"{n} = 0.0" for n in cams)
        lines += ["[sync]", f'reference = "{first}"', f"camera_offsets = {{ {offs} }}", 'method = "test"', ""]
    (folder / "session.toml").write_text("\n".join(lines))
    return folder


def _calibration(folder: Path, names, w=160, h=120) -> str:
    from vimocap.vision import Camera, intrinsic_matrix, save_calibration

    cams = [Camera(n, w, h, intrinsic_matrix(100.0, 100.0, w / 2, h / 2), np.zeros(5), np.eye(3),
                   np.array([0.0, 0.0, 3.0 + i]), 25.0) for i, n in enumerate(names)]
    save_calibration(folder / "cameras.toml", cams)
    return "cameras.toml"


def _two_camera_scene(tmp_path, seed: int, n: int, still: int):
    """A session folder of two cameras ``a``, ``b`` filming one textured scene (``_textured_scene``,
    n frames): (folder, the subject's true masks)."""
    frames, truth = _textured_scene(np.random.default_rng(seed), n=n, still=still)
    root = tmp_path / "s"
    root.mkdir()
    for c in ("a", "b"):
        _write_video(root / f"{c}.mp4", frames)
    _session(root, {"a": "a.mp4", "b": "b.mp4"}, _calibration(root, ["a", "b"]), 25.0)
    return root, truth


def test_background_detection_of_a_session_names_its_masks_and_resumes(tmp_path):
    root, truth = _two_camera_scene(tmp_path, 2, 30, 5)
    rep = detect_session(root, DetectConfig(detector="background", workers=2), progress=False)
    assert [c.frames for c in rep.cameras] == [30, 30]
    s = load_session(root)
    for c in s.cameras:
        assert c.masks == f"masks/{c.name}" and c.keypoints is None
        prov = s.metadata["detection"][c.name]
        assert prov["detector"] == "background" and prov["frames"] == 30 and "date" in prov
    m = read_mask(root / "masks" / "a" / "000010.png")
    assert (m & truth[10]).sum() / (m | truth[10]).sum() > 0.7
    # a second run skips the cameras already done
    again = detect_session(root, DetectConfig(detector="background"), progress=False)
    assert all(c.skipped for c in again.cameras)


def test_an_overwrite_stopped_before_it_names_the_new_masks_leaves_a_session_that_detects_again(tmp_path,
                                                                                             monkeypatch):
    import vimocap.stages.detect as det

    root, _ = _two_camera_scene(tmp_path, 4, 12, 3)
    detect_session(root, DetectConfig(detector="background", workers=1), progress=False)
    (root / "own").mkdir()
    update_cameras(root, {"b": {"masks": "own"}})  # b's masks are the user's: never removed, still named

    class Stopped(Exception):
        pass

    def stopped(jobs, config, progress):
        raise Stopped  # a kill after the old masks are gone, before the new ones are named

    monkeypatch.setattr(det, "_run_jobs", stopped)
    with pytest.raises(Stopped):
        detect_session(root, DetectConfig(detector="background", workers=1), overwrite=True, progress=False)
    s = load_session(root)  # it loads: a's entry no longer names the removed folder
    assert s.camera("a").masks is None and not (root / "masks" / "a").exists()
    assert s.camera("b").masks == "own" and (root / "own").is_dir()
    monkeypatch.undo()
    rep = detect_session(root, DetectConfig(detector="background", workers=1), cameras=["a"], progress=False)
    assert rep.cameras[0].frames == 12 and load_session(root).camera("a").masks == "masks/a"
    assert len(list((root / "masks" / "a").glob("*.png"))) == 12


def test_an_interrupted_camera_resumes_after_its_last_frame(tmp_path):
    frames, _ = _textured_scene(np.random.default_rng(3), n=20, still=3)
    _write_video(tmp_path / "v.mp4", frames)
    job = CameraJob("a", str(tmp_path / "v.mp4"), str(tmp_path / "masks"), str(tmp_path / "a.jsonl"), "background")

    class Killed(Exception):
        pass

    def kill_after_7(name, n, total):
        if n == 7:
            raise Killed

    with pytest.raises(Killed):
        run_camera(job, kill_after_7)
    records, done = read_state(tmp_path / "a.jsonl")
    assert done is None and len(records) == 7
    with open(tmp_path / "a.jsonl", "a") as fh:
        fh.write('{"frame": 7, "keypo')  # a torn line, as a kill mid-write leaves it
    stamp = (tmp_path / "masks" / "000003.png").stat().st_mtime_ns
    seen = []
    done = run_camera(job, lambda name, n, total: seen.append(n))
    assert done["frames"] == 20 and seen[0] == 8  # resumed at frame 7 (reported as 8 done)
    assert (tmp_path / "masks" / "000003.png").stat().st_mtime_ns == stamp  # finished frames are not redone
    assert len(list((tmp_path / "masks").glob("*.png"))) == 20


def test_bad_videos_and_foreign_mask_folders_are_refused_naming_them(tmp_path):
    root = tmp_path / "s"
    root.mkdir()
    (root / "a.mp4").write_bytes(b"not a video at all" * 100)
    _session(root, {"a": "a.mp4"}, _calibration(root, ["a"]), 25.0)
    with pytest.raises(ValueError, match=r"a\.mp4"):
        detect_session(root, DetectConfig(detector="background"), progress=False)
    frames, _ = _textured_scene(np.random.default_rng(4), n=10)
    _write_video(root / "a.mp4", frames)
    (root / "masks" / "a").mkdir(parents=True, exist_ok=True)
    shutil.rmtree(root / "masks" / "a")
    (root / "masks" / "a").mkdir()
    (root / "masks" / "a" / "000000.png").write_bytes(b"someone else's")
    with pytest.raises(ValueError, match="not made by vimocap detect"):
        detect_session(root, DetectConfig(detector="background"), progress=False)
    assert (root / "masks" / "a" / "000000.png").read_bytes() == b"someone else's"


# ---------------------------------------------------------------------------------------------- MediaPipe, real frames
@pytest.fixture(scope="module")
def mediapipe():
    from vimocap.perception.mediapipe_pose import DetectorUnavailable, check_models

    try:
        check_models()
    except DetectorUnavailable as exc:
        pytest.skip(f"MediaPipe is not installed here ({exc})")


FIRST, COUNT = 38, 12  # frames 38-49 of the demo: cam02's detector swaps left and right from frame 41


@pytest.fixture(scope="module")
def demo_clip(shared_data, tmp_path_factory):
    """The Pose2Sim demo's frames FIRST..FIRST+COUNT-1 of every camera as short videos (lossless-ish
    mp4v at high quality is not needed: the detector sees what a user's camera gives)."""
    src = shared_data / "pose2sim_demo"
    root = tmp_path_factory.mktemp("p2s")
    frames = {}
    for c in ("cam01", "cam02", "cam03", "cam04"):
        cap = cv2.VideoCapture(str(src / "videos" / f"{c}.mp4"))
        got = []
        for n in range(FIRST + COUNT):
            ok, f = cap.read()
            assert ok
            if n >= FIRST:
                got.append(f)
        cap.release()
        frames[c] = got
    return src, root, frames


def _demo_session(demo_clip, name: str, frames=None) -> Path:
    src, root, clip = demo_clip
    folder = root / name
    folder.mkdir()
    for c, fr in (frames or clip).items():
        _write_video(folder / f"{c}.mp4", fr, fps=60.0)
    return _session(folder, {c: f"{c}.mp4" for c in clip}, str(src / "calibration" / "Calib.qca.txt"), 60.0)


def _iou(a, b):
    return (a & b).sum() / max(1, (a | b).sum())


@pytest.fixture(scope="module")
def detected_plain(mediapipe, demo_clip):
    """The demo clip's session after ``vimocap detect`` (one worker)."""
    folder = _demo_session(demo_clip, "plain")
    assert main(["detect", str(folder), "--no-progress", "--workers", "1"]) == 0
    return folder


def test_mediapipe_masks_and_keypoints_of_real_frames_match_an_independent_run(detected_plain, demo_clip):
    src, folder = demo_clip[0], detected_plain
    s = load_session(folder)
    for c in s.cameras:
        assert c.masks == f"masks/{c.name}" and c.keypoints == f"keypoints/{c.name}.json"
        assert s.metadata["detection"][c.name]["detector"] == "mediapipe"
        assert s.metadata["detection"][c.name]["version"] == "0.10.21"
        ref = read_mediapipe_json(src / "keypoints" / f"{c.name}.json")
        got = read_mediapipe_json(folder / c.keypoints)
        assert got.frames.tolist() == list(range(COUNT))
        ious, errs = [], []
        for n in range(COUNT):
            m = read_mask(folder / c.masks / f"{n:06d}.png")
            r = read_mask(src / "masks" / c.name / f"{FIRST + n:06d}.png")
            ious.append(_iou(m, r))
            a, b = got.at(n), ref.at(FIRST + n)
            vis = (a[:, 2] > 0.5) & (b[:, 2] > 0.5)
            # the reference is MediaPipe without the swap fix: compare each landmark with its nearer labelling
            perm = left_right_permutation(swap_names())
            d = np.minimum(np.linalg.norm(a[:, :2] - b[:, :2], axis=1), np.linalg.norm(a[:, :2] - b[perm, :2], axis=1))
            errs.append(np.median(d[vis]))
        assert min(ious) > 0.9, (c.name, ious)
        assert np.median(errs) < 10.0, (c.name, errs)
    # cam02's whole-body swaps (frames 41-49 here) are undone: its keypoints now agree with the other views
    cam02 = s.metadata["detection"]["cam02"]
    assert cam02["swapped_frames"] >= 5


def test_a_second_person_in_one_view_is_masked_out(mediapipe, demo_clip):
    src, _, clip = demo_clip
    frames = {c: [f.copy() for f in fr] for c, fr in clip.items()}
    # paste a second person, a smaller copy of the subject (someone further back), beside them in cam01,
    # apart from the subject (MediaPipe locks on either: the subject check undoes a wrong choice)
    pasted = []
    for n, f in enumerate(frames["cam01"]):
        m = read_mask(src / "masks" / "cam01" / f"{FIRST + n:06d}.png").astype(bool)
        ys, xs = np.nonzero(m)
        person = f[ys.min():ys.max() + 1, xs.min():xs.max() + 1]
        pm = m[ys.min():ys.max() + 1, xs.min():xs.max() + 1].astype(np.uint8)
        h, w = int(pm.shape[0] * 0.5), int(pm.shape[1] * 0.5)
        person = cv2.resize(person, (w, h), interpolation=cv2.INTER_AREA)
        pm = cv2.resize(pm, (w, h), interpolation=cv2.INTER_NEAREST).astype(bool)
        x0 = 0 if xs.min() > f.shape[1] - xs.max() else f.shape[1] - w  # the wider free side
        y0 = ys.max() - h  # standing further back, apart from the raised hands
        region = np.zeros(m.shape, bool)
        region[y0:y0 + h, x0:x0 + w] = pm
        patch = f[y0:y0 + h, x0:x0 + w]
        patch[pm] = person[pm]
        pasted.append(region & ~m)
    folder = _demo_session(demo_clip, "two", frames)
    rep = detect_session(folder, DetectConfig(workers=1), progress=False)
    cam01 = next(c for c in rep.cameras if c.name == "cam01")
    assert cam01.detected == COUNT
    got = read_mediapipe_json(folder / "keypoints" / "cam01.json")
    ref = read_mediapipe_json(src / "keypoints" / "cam01.json")
    for n in range(COUNT):
        m = read_mask(folder / "masks" / "cam01" / f"{n:06d}.png").astype(bool)
        assert (m & pasted[n]).sum() < 0.05 * pasted[n].sum(), n  # the second person is not in the mask
        a, b = got.at(n), ref.at(FIRST + n)
        vis = (a[:, 2] > 0.5) & (b[:, 2] > 0.5)
        if vis.sum() >= 5:  # where keypoints are kept they are the subject's
            assert np.median(np.linalg.norm(a[vis, :2] - b[vis, :2], axis=1)) < 40.0, n


def test_nobody_in_any_frame_is_an_error_naming_the_camera_and_frames(mediapipe, tmp_path):
    root = tmp_path / "s"
    root.mkdir()
    grey = [np.full((240, 320, 3), 128, np.uint8) for _ in range(5)]
    _write_video(root / "a.mp4", grey)
    _session(root, {"a": "a.mp4"}, _calibration(root, ["a"], 320, 240), 25.0)
    with pytest.raises(ValueError, match=r"camera 'a'.*nobody was detected in any of its 5 frames \(0-4\)"):
        detect_session(root, DetectConfig(detector="mediapipe", workers=1), progress=False)


def test_keypoint_files_written_by_detect_read_back_as_written(mediapipe, demo_clip, tmp_path):
    from vimocap.stages.detect import _write_keypoints

    rng = np.random.default_rng(5)
    track = rng.uniform(0, 1000, size=(3, 33, 3))
    track[..., 2] = rng.uniform(0, 1, size=(3, 33))
    track[1] = np.nan
    track[1, :, 2] = 0.0
    _write_keypoints(tmp_path / "k.json", track, (1080, 1920), 60.0, "mediapipe", "0.10.21")
    back = read_mediapipe_json(tmp_path / "k.json")
    np.testing.assert_allclose(back.keypoints[[0, 2]], track[[0, 2]], atol=1e-3)
    assert np.isnan(back.keypoints[1, :, 0]).all() and back.image_size == (1080, 1920)
    assert json.loads((tmp_path / "k.json").read_text())["made_by"]["program"] == "vimocap detect"


def test_a_session_of_raw_videos_and_a_qualisys_calibration_loads(detected_plain):
    from vimocap.session.io import load_cameras

    cams = load_cameras(load_session(detected_plain))
    assert [c.name for c in cams] == ["cam01", "cam02", "cam03", "cam04"] and cams[0].size == (1088, 1920)


def test_a_second_detect_run_skips_and_overwrite_redoes(detected_plain, capsys):
    assert main(["detect", str(detected_plain), "--no-progress", "--cameras", "cam04"]) == 0
    assert "cam04: already detected" in capsys.readouterr().out
    stamp = (detected_plain / "masks" / "cam04" / "000000.png").stat().st_mtime_ns
    assert main(["detect", str(detected_plain), "--no-progress", "--cameras", "cam04", "--overwrite",
                 "--workers", "1"]) == 0
    assert (detected_plain / "masks" / "cam04" / "000000.png").stat().st_mtime_ns != stamp
    assert load_session(detected_plain).camera("cam04").masks == "masks/cam04"


def test_masks_of_another_size_and_keypoints_of_another_video_are_refused_naming_them(detected_plain, tmp_path):
    from vimocap.session.inputs import InputConfig, load_inputs

    bad = tmp_path / "bad"
    shutil.copytree(detected_plain, bad)
    for p in sorted((bad / "masks" / "cam02").glob("*.png")):
        m = read_mask(p)
        cv2.imwrite(str(p), cv2.resize(m * 255, (m.shape[1] // 2, m.shape[0] // 2), interpolation=cv2.INTER_NEAREST))
    cfg = InputConfig(need_imus=False)
    with pytest.raises(ValueError, match=r"masks.cam02.*540x960 but its video cam02.mp4 is 1080x1920"):
        load_inputs(bad, cfg)
    shutil.rmtree(bad)
    shutil.copytree(detected_plain, bad)
    doc = json.loads((bad / "keypoints" / "cam03.json").read_text())
    doc["frames"] = doc["frames"][:-2]
    (bad / "keypoints" / "cam03.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=r"cam03.json: camera 'cam03': the file has 10 frames .* the camera has 12"):
        load_inputs(bad, cfg)
    # the untouched session loads
    assert load_inputs(detected_plain, cfg).frames == COUNT


def _ring(n=4, radius=4.0, w=640, h=480):
    from vimocap.vision import Camera, intrinsic_matrix

    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + 0.3
        c = np.array([radius * np.cos(a), radius * np.sin(a), 1.2])
        z = -c / np.linalg.norm(c)
        z[2] = -0.05
        z /= np.linalg.norm(z)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])  # rows: camera axes in W (R_CW)
        cams.append(Camera(f"c{i}", w, h, intrinsic_matrix(500.0, 500.0, w / 2, h / 2), np.zeros(5), R, -R @ c))
    return cams


def _stick_figure() -> np.ndarray:
    """(33, 3) MediaPipe landmarks of a person standing at the origin facing +x (left = +y), metres."""
    side = {"l_": 1.0, "r_": -1.0}
    at = {"eye_inner": (0.10, 0.02, 1.62), "eye": (0.10, 0.04, 1.62), "eye_outer": (0.09, 0.06, 1.62),
          "ear": (0.0, 0.08, 1.60), "mouth": (0.10, 0.03, 1.52), "shoulder": (0.0, 0.20, 1.40),
          "elbow": (0.05, 0.30, 1.15), "hand": (0.15, 0.32, 0.95), "pinky": (0.18, 0.33, 0.88),
          "index": (0.20, 0.31, 0.88), "thumb": (0.19, 0.28, 0.92), "hip": (0.0, 0.10, 0.95),
          "knee": (0.08, 0.11, 0.52), "ankle": (0.0, 0.12, 0.08), "heel": (-0.05, 0.12, 0.03),
          "toe": (0.15, 0.13, 0.02)}
    out = []
    for n in swap_names():
        if n == "nose":
            out.append((0.12, 0.0, 1.58))
        else:
            x, y, z = at[n[2:]]
            out.append((x, side[n[:2]] * y, z))
    return np.array(out)


def test_a_whole_body_swap_takes_the_face_along_and_limb_swaps_do_not():
    from vimocap.perception.landmarks import SWAP_ARMS, SWAP_LEGS
    from vimocap.vision.keypoint_swaps import correct_left_right_swaps

    cams = _ring()
    X = _stick_figure()
    kp = np.stack([np.concatenate([c.project(X), np.ones((33, 1))], axis=1) for c in cams])
    names = swap_names()
    perm = left_right_permutation(names)
    bad = kp.copy()
    bad[1] = kp[1][perm]  # whole body, face included, in view 1
    arms = [j for j, n in enumerate(names) if n[2:] in SWAP_ARMS]
    bad[2, arms] = kp[2][perm[arms]]  # the arms (and hands) alone in view 2
    fixed, flips = correct_left_right_swaps(cams, bad, names, legs=SWAP_LEGS, arms=SWAP_ARMS)
    np.testing.assert_allclose(fixed, kp, atol=1e-9)
    assert flips[1, 0] and flips[2, 2] and flips.sum() == 2


def test_calibrate_refine_of_a_detected_raw_session_writes_its_calibration_folder(detected_plain, tmp_path):
    s = tmp_path / "s"
    shutil.copytree(detected_plain, s)
    assert not (s / "calibration").exists()
    assert main(["calibrate", "refine", str(s), "--json"]) == 0
    assert load_session(s).calibration.cameras == "calibration/refined.toml"
    assert (s / "calibration" / "refined.toml").is_file()


def test_track_detects_first_where_a_camera_has_neither_masks_nor_keypoints(mediapipe, demo_clip, tmp_path, caplog):
    import logging

    folder = _demo_session(demo_clip, "track")
    with caplog.at_level(logging.WARNING, logger="vimocap.stages.track"):
        assert main(["track", str(folder), "--mode", "video", "--keypoints", "0.5", "--out", str(tmp_path / "r"),
                     "--particles", "30", "--layers", "2", "--refine-particles", "0", "--width", "100",
                     "--step", "4", "--no-progress"]) == 0
    assert any("neither masks nor keypoints: detecting them first" in r.getMessage() for r in caplog.records)
    s = load_session(folder)
    assert all(c.masks == f"masks/{c.name}" and c.keypoints == f"keypoints/{c.name}.json" for c in s.cameras)
    from vimocap.results import load_result

    res = load_result(tmp_path / "r")
    assert res.frames == COUNT // 4 and res.details["subject"]["method"] == "keypoints"


def _swap_score_reference(cameras, kp, min_confidence):
    """One labelling's score, view by view (the plain form of keypoint_swaps._swap_scores)."""
    from vimocap.vision.camera import triangulate

    good = np.isfinite(kp[..., :2]).all(axis=-1) & (kp[..., 2] >= min_confidence)
    use = good.sum(axis=0) >= 2
    if not use.any():
        return np.inf
    uv = np.where(good[..., None], kp[..., :2], np.nan)[:, use]
    X = triangulate(cameras, np.moveaxis(uv, 0, 1))
    e = np.concatenate([np.linalg.norm(c.project(X) - uv[i], axis=-1) for i, c in enumerate(cameras)])
    e = e[np.isfinite(e)]
    return float(np.mean(e)) if e.size else np.inf


@given(st.integers(0, 2**31 - 1))
def test_batched_swap_scores_match_the_per_labelling_reference(seed):
    from vimocap.vision.keypoint_swaps import _swap_scores

    rng = np.random.default_rng(seed)
    cams = _ring()
    X = _stick_figure() + rng.normal(0, 0.02, (33, 3))
    kp = np.stack([np.concatenate([c.project(X), rng.uniform(0, 1, (33, 1))], axis=1) for c in cams])
    kp[..., :2] += rng.normal(0, 2.0, kp[..., :2].shape)
    perm = left_right_permutation(swap_names())
    kps = np.stack([kp, kp[:, perm], np.where(rng.uniform(size=(4, 33, 1)) < 0.3, np.nan, kp)])
    kps[2, ..., 2] = np.where(np.isnan(kps[2, ..., 0]), 0.0, kps[2, ..., 2])
    got = _swap_scores(cams, kps, 0.5)
    want = [_swap_score_reference(cams, k, 0.5) for k in kps]
    np.testing.assert_allclose(got, want, rtol=1e-9)


def _swaps_reference(cams, keypoints, names, *, min_confidence=0.5, min_gain=0.7, legs, arms):
    """correct_left_right_swaps one frame at a time, labelling by labelling (the plain form of the
    batched kernel in vision.keypoint_swaps)."""
    import itertools

    from vimocap.vision.camera import triangulate

    kp = np.array(keypoints, dtype=np.float64)
    C = len(cams)
    perm = left_right_permutation(names)
    sided = [j for j, n in enumerate(names) if n[:2] in ("r_", "l_") and perm[j] != j]
    groups = [np.array([j for j in sided if names[j][2:] in part], dtype=np.int64) for part in (legs, arms)]
    rest = np.array([j for j in sided if names[j][2:] not in tuple(legs) + tuple(arms)], dtype=np.int64)

    def labelled(state):
        k = kp.copy()
        for c in range(C):
            for g, rows in enumerate(groups):
                if state[c, g] and rows.size:
                    k[c, rows] = kp[c][perm[rows]]
            if state[c].all() and rest.size:
                k[c, rest] = kp[c][perm[rest]]
        return k

    def score(state):
        return _swap_score_reference(cams, labelled(state), min_confidence)

    state = np.zeros((C, 2), dtype=bool)
    best = score(state)
    for n_swap in range(1, C // 2 + 1):
        for views in itertools.combinations(range(1, C), n_swap):
            trial = np.zeros((C, 2), dtype=bool)
            trial[list(views)] = True
            sc = score(trial)
            if sc < min_gain * best:
                state, best = trial, sc
    for _ in range(2 * C):
        trials = []
        for g in range(2):
            for c in range(C):
                trial = state.copy()
                trial[c, g] = ~trial[c, g]
                trials.append(trial)
        sc = [score(t) for t in trials]
        i = int(np.argmin(sc))
        if not sc[i] < min_gain * best:
            break
        state, best = trials[i], sc[i]
    k = labelled(state)
    good = np.isfinite(k[..., :2]).all(axis=-1) & (k[..., 2] >= min_confidence)
    X = triangulate(cams, np.moveaxis(np.where(good[..., None], k[..., :2], np.nan), 0, 1))
    idx = {n: i for i, n in enumerate(names)}

    def diff(a, b):
        d = X[idx[a]] - X[idx[b]]
        return d if np.all(np.isfinite(d)) else None

    fwd = [d for d in (diff("r_toe", "r_heel"), diff("l_toe", "l_heel")) if d is not None]
    side = [d for d in (diff("l_hip", "r_hip"), diff("l_shoulder", "r_shoulder")) if d is not None]
    mirrored = None
    if fwd and side:
        mirrored = bool(np.dot(np.mean(side, axis=0), np.cross([0.0, 0.0, 1.0], np.mean(fwd, axis=0))) < 0)
    if mirrored or (mirrored is None and state.sum() > state.size / 2):
        state = ~state
        k = labelled(state)
    flips = np.stack([state[:, 0] & state[:, 1], state[:, 0] & ~state[:, 1], state[:, 1] & ~state[:, 0]], axis=1)
    return k, flips


def _random_swapped_frames(rng, cams, F):
    """F frames of a noisy stick figure seen by cams with random confidences, dropouts and swaps
    (whole body, legs or arms) in random views: (F, C, 33, 3)."""
    from vimocap.perception.landmarks import SWAP_ARMS, SWAP_LEGS

    names = swap_names()
    perm = left_right_permutation(names)
    legs = [j for j, n in enumerate(names) if n[2:] in SWAP_LEGS]
    arms = [j for j, n in enumerate(names) if n[2:] in SWAP_ARMS]
    out = []
    for _ in range(F):
        X = _stick_figure() + rng.normal(0, 0.02, (33, 3))
        if rng.uniform() < 0.3:  # some frames without feet: the mirror is then decided by the fewest swaps
            X[[27, 28, 29, 30, 31, 32]] = np.nan
        kp = np.stack([np.concatenate([c.project(X), rng.uniform(0.3, 1, (33, 1))], axis=1) for c in cams])
        kp[..., :2] += rng.normal(0, 1.5, kp[..., :2].shape)
        for c in range(len(cams)):
            kind = rng.integers(0, 5)
            if kind == 1:
                kp[c] = kp[c][perm]
            elif kind == 2:
                kp[c, legs] = kp[c][perm[legs]]
            elif kind == 3:
                kp[c, arms] = kp[c][perm[arms]]
        drop = rng.uniform(size=kp.shape[:2]) < 0.1
        kp[drop] = [np.nan, np.nan, 0.0]
        kp[np.isnan(kp[..., 0]), 2] = 0.0
        out.append(kp)
    return np.stack(out)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([3, 4, 5]))
def test_batched_swap_correction_matches_the_per_frame_reference(seed, n_cams):
    from vimocap.perception.landmarks import SWAP_ARMS, SWAP_LEGS
    from vimocap.vision.keypoint_swaps import correct_left_right_swaps, correct_left_right_swaps_frames

    rng = np.random.default_rng(seed)
    cams = _ring(n_cams)
    kps = _random_swapped_frames(rng, cams, 6)
    names = swap_names()
    fixed, flips = correct_left_right_swaps_frames(cams, kps, names, legs=SWAP_LEGS, arms=SWAP_ARMS)
    assert fixed.shape == kps.shape and flips.shape == (6, n_cams, 3)
    for f in range(6):
        want_k, want_flips = _swaps_reference(cams, kps[f], names, legs=SWAP_LEGS, arms=SWAP_ARMS)
        np.testing.assert_array_equal(flips[f], want_flips)
        np.testing.assert_array_equal(fixed[f], want_k)  # a relabelling: the same numbers, moved
        one_k, one_flips = correct_left_right_swaps(cams, kps[f], names, legs=SWAP_LEGS, arms=SWAP_ARMS)
        np.testing.assert_array_equal(one_flips, want_flips)
        np.testing.assert_array_equal(one_k, want_k)


def _consistent_views_reference(cams, kp, min_conf, limit):
    """One frame's subject check, pair by pair on the points both views see (the plain form of
    stages.detect._consistent_views_frames)."""
    import itertools

    from vimocap.vision.camera import triangulate

    C = len(cams)
    good = np.isfinite(kp[..., :2]).all(axis=-1) & (kp[..., 2] >= min_conf)
    usable = [i for i in range(C) if good[i].sum() >= 6]
    best = [None] * C
    for pair in itertools.combinations(usable, 2):
        use = good[list(pair)].all(axis=0)
        if use.sum() < 6:
            continue
        uv = kp[list(pair)][:, use, :2]
        X = triangulate([cams[i] for i in pair], np.moveaxis(uv, 0, 1))
        for c in range(C):
            seen = good[c] & use
            if c in pair or seen.sum() < 3:
                continue
            proj = np.stack([cams[c].project(x) for x in X])  # point by point: the reference path
            err = float(np.median(np.linalg.norm(proj[seen[use]] - kp[c, seen, :2], axis=-1)))
            if np.isfinite(err) and (best[c] is None or err < best[c][0]):
                best[c] = (err, use, proj)
    judged = [None] * C
    for c in range(C):
        if best[c] is None:
            continue
        err, use, proj = best[c]
        lo, hi = np.nanmin(proj, axis=0), np.nanmax(proj, axis=0)
        size = float(np.hypot(*(hi - lo)))
        if size > 0 and err > limit * size:
            full = np.full((kp.shape[1], 2), np.nan)
            full[use] = proj
            judged[c] = (lo, hi, err, size, full)
    flagged = [c for c in range(C) if judged[c] is not None]
    if C == 3 and len(flagged) > 1:
        worst = max(flagged, key=lambda c: judged[c][2] / judged[c][3])
        judged = [judged[c] if c == worst else None for c in range(C)]
    return judged


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([3, 4, 5]))
def test_batched_subject_check_matches_the_per_frame_reference(seed, n_cams):
    from vimocap.stages.detect import _consistent_views_frames

    rng = np.random.default_rng(seed)
    cams = _ring(n_cams)
    kps = _random_swapped_frames(rng, cams, 6)
    off = rng.uniform(size=(6, n_cams)) < 0.25  # views on someone beside the subject
    kps[..., 0] += np.where(off, rng.uniform(60, 200, off.shape), 0.0)[..., None]
    kps[rng.uniform(size=6) < 0.2, :2] = [np.nan, np.nan, 0.0]  # frames where two views see nobody
    got = _consistent_views_frames(cams, kps, 0.5, 0.15)
    assert len(got) == 6
    for f in range(6):
        want = _consistent_views_reference(cams, kps[f], 0.5, 0.15)
        assert [g is None for g in got[f]] == [w is None for w in want]
        for g, w in zip(got[f], want):
            if w is not None:
                for a, b in zip(g, w):
                    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)


def _subject_mask_reference(mask, box, clip):
    """Blobs reaching into box, cut to clip, by scipy's labelling of the clipped mask."""
    from scipy import ndimage

    m = np.zeros_like(mask, dtype=np.uint8)
    cx0, cy0, cx1, cy1 = clip
    m[cy0:cy1, cx0:cx1] = mask[cy0:cy1, cx0:cx1] > 0
    labels, _ = ndimage.label(m, structure=np.ones((3, 3)))
    x0, y0, x1, y1 = box
    keep = set(np.unique(labels[y0:y1, x0:x1]).tolist()) - {0}
    return np.isin(labels, list(keep)).astype(np.uint8)


@given(arrays(np.uint8, (24, 30), elements=st.integers(0, 1)), st.integers(0, 29), st.integers(0, 23),
       st.integers(1, 30), st.integers(1, 24), st.integers(0, 6))
def test_subject_mask_matches_the_scipy_reference(mask, x0, y0, w, h, grow):
    box = (x0, y0, min(30, x0 + w), min(24, y0 + h))
    clip = (max(0, box[0] - grow), max(0, box[1] - grow), min(30, box[2] + grow), min(24, box[3] + grow))
    np.testing.assert_array_equal(subject_mask(mask, box, clip), _subject_mask_reference(mask, box, clip))
    np.testing.assert_array_equal(subject_mask(mask.astype(bool), box, clip), _subject_mask_reference(mask, box, clip))


def test_a_view_on_someone_else_is_flagged_with_where_the_others_see_the_subject():
    from vimocap.stages.detect import _consistent_views_frames

    def _consistent_views(cams, kp, min_conf, limit):  # one frame
        return _consistent_views_frames(cams, kp[None], min_conf, limit)[0]

    cams = _ring()
    X = _stick_figure()
    kp = np.stack([np.concatenate([c.project(X), np.full((33, 1), 0.9)], axis=1) for c in cams])
    assert all(v is None for v in _consistent_views(cams, kp, 0.5, 0.15))
    other = kp.copy()
    other[2, :, 0] += 150.0  # view 2's detector on a person beside the subject
    flags = _consistent_views(cams, other, 0.5, 0.15)
    assert [f is not None for f in flags] == [False, False, True, False]
    lo, _hi, err, _size, proj = flags[2]
    np.testing.assert_allclose(proj, kp[2, :, :2], atol=1e-6)  # the subject where view 2 should see it
    assert err == pytest.approx(150.0, abs=1.0) and np.all(lo <= kp[2, :, :2].min(axis=0) + 1e-6)
    three = _consistent_views(cams[:3], other[:3], 0.5, 0.15)  # one pair each: the worst view alone
    assert [f is not None for f in three] == [False, False, True]


def test_detect_killed_mid_camera_resumes_and_finishes(mediapipe, demo_clip):
    import os
    import signal
    import subprocess
    import sys
    import time

    folder = _demo_session(demo_clip, "killed")
    cmd = [sys.executable, "-m", "vimocap.cli.main", "detect", str(folder), "--no-progress", "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    state = folder / "detect" / "cam02.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if state.is_file() and len(state.read_text().splitlines()) >= 3:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "detect ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    records, done = read_state(state)
    assert done is None and 3 <= len(records) < COUNT  # cam02 was half-way
    assert read_state(folder / "detect" / "cam01.jsonl")[1] is not None  # cam01 had finished
    assert load_session(folder).camera("cam01").masks is None  # session.toml is written at the end only
    cam01 = (folder / "masks" / "cam01" / "000000.png").stat().st_mtime_ns
    assert subprocess.run(cmd, capture_output=True).returncode == 0
    assert (folder / "masks" / "cam01" / "000000.png").stat().st_mtime_ns == cam01  # the done camera is not redone
    s = load_session(folder)
    for c in s.cameras:
        assert c.masks == f"masks/{c.name}" and len(list((folder / c.masks).glob("*.png"))) == COUNT
        assert read_mediapipe_json(folder / c.keypoints).frames.tolist() == list(range(COUNT))


@pytest.fixture(scope="module")
def human_session(tmp_path_factory):
    """A small rendered MakeHuman session (the person is not the tracker's body; its masks and
    noise-free keypoints exist only under ground_truth/)."""
    from vimocap.synth import SynthConfig, synthesize

    folder = tmp_path_factory.mktemp("human") / "s"
    synthesize(SynthConfig(duration=2.0, cameras=2, width=480, height=360, seed=3, body="human"), folder,
               progress=False)
    return folder


def test_mediapipe_finds_a_rendered_person_where_the_ground_truth_has_them(mediapipe, human_session):
    from vimocap.perception import MediaPipePose
    from vimocap.vision.observations import read_video_frames

    gt = read_keypoints(human_session / "ground_truth" / "keypoints" / "cam0.json")
    ious, errs = [], []
    with MediaPipePose() as det:
        for n, frame in enumerate(read_video_frames(human_session / "videos" / "cam0.mp4")):
            if n >= 30:
                break
            d = det.detect(frame)
            truth = read_mask(human_session / "ground_truth" / "masks" / "cam0" / f"{n:06d}.png")
            ious.append(_iou(d.probability > 0.5, truth > 0))
            a, b = mediapipe_to_coco17(d.keypoints), gt.at(n)
            ok = (a[:, 2] > 0.5) & np.isfinite(b[:, 0])
            if ok.sum() >= 5:
                errs.append(np.median(np.linalg.norm(a[ok, :2] - b[ok, :2], axis=1)))
    assert np.mean(ious[5:]) > 0.85, ious  # after the first frames (MediaPipe's tracker settling)
    assert len(errs) >= 20 and np.median(errs) < 8.0, errs


def test_the_shared_validation_helpers_name_the_field_and_the_value():
    from vimocap._validate import check_choice, check_int, check_number, check_unique_names

    assert check_int(3, "n", 1) == 3 and check_int(None, "n", 1, optional=True) is None
    for bad in (True, 2.0, "3", 0):
        with pytest.raises(ValueError, match=r"n: expected an integer >= 1, got"):
            check_int(bad, "n", 1)
    assert check_number(0.5, "t", 0.0, 1.0, high_open=True) == 0.5
    for bad in (1.0, float("nan"), True, -0.1, "0.5"):
        with pytest.raises(ValueError, match=r"t: expected a finite number in \[0, 1\), got"):
            check_number(bad, "t", 0.0, 1.0, high_open=True)
    assert check_choice("knn", "method", ("mog2", "knn")) == "knn"
    with pytest.raises(ValueError, match=r"method: expected one of \('mog2', 'knn'\), got 'x'"):
        check_choice("x", "method", ("mog2", "knn"))
    with pytest.raises(ValueError, match="'a' is given twice"):
        check_unique_names(["a", "b", "a"], "cameras")
    with pytest.raises(ValueError, match="workers: expected None or an integer >= 1, got 0"):
        DetectConfig(workers=0)
    with pytest.raises(ValueError, match="detector: expected one of"):
        DetectConfig(detector="yolo")
