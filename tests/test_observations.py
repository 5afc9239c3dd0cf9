"""Observations: masks from files or background subtraction, resizing, edges, the demo's data."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from vimocap.body import default_humanoid
from vimocap.vision.calib_io import read_qualisys_qca
from vimocap.vision.camera import Camera, intrinsic_matrix
from vimocap.vision.keypoints import keypoint_mapping, read_mediapipe_json
from vimocap.vision.observations import (
    BackgroundConfig,
    ObservationConfig,
    background_masks,
    choose_alignment,
    crop_camera,
    edge_distance,
    fit_camera_to_image,
    iter_observations,
    keep_largest_component,
    load_observations,
    mask_files,
    read_mask,
    read_video_frames,
    resize_mask,
    working_cameras,
)

CAM = Camera("c", 1088, 1920, intrinsic_matrix(1600, 1600, 540, 960), [-0.05, 0.14, 0, 0, 0], np.eye(3), [0, 0, 3.0])


def test_crop_and_fit_camera_move_only_the_principal_point():
    X = np.random.default_rng(0).uniform(-0.4, 0.4, size=(10, 3))
    crop = crop_camera(CAM, 1080, 1920, left=4, top=0)
    np.testing.assert_allclose(crop.project(X), CAM.project(X) - [4, 0], atol=1e-9)
    assert crop.size == (1080, 1920)
    assert fit_camera_to_image(CAM, (1088, 1920)) is CAM
    np.testing.assert_allclose(fit_camera_to_image(CAM, (1080, 1920), "left").project(X), CAM.project(X))
    np.testing.assert_allclose(fit_camera_to_image(CAM, (1080, 1920), "center").K, crop.K)
    with pytest.raises(ValueError, match="align"):
        fit_camera_to_image(CAM, (1080, 1920), "right")
    w = working_cameras([CAM, CAM], [(1088, 1920), (1080, 1920)], (135, 240), ["left", "center"])
    assert all(c.size == (135, 240) for c in w)
    np.testing.assert_allclose(w[1].K, crop.resized(135, 240).K)


def test_read_mask_accepts_0_255_and_0_1_images(tmp_path):
    m = np.zeros((20, 30), dtype=np.uint8)
    m[5:10, 8:20] = 1
    cv2.imwrite(str(tmp_path / "a.png"), m * 255)
    cv2.imwrite(str(tmp_path / "b.png"), m)
    np.testing.assert_array_equal(read_mask(tmp_path / "a.png"), m)
    np.testing.assert_array_equal(read_mask(tmp_path / "b.png"), m)
    (tmp_path / "c.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match=r"c\.png: cannot read"):
        read_mask(tmp_path / "c.png")


def test_mask_files_sorted_by_frame_number(tmp_path):
    for n in (10, 2, 1):
        cv2.imwrite(str(tmp_path / f"{n:06d}.png"), np.zeros((4, 4), np.uint8))
    assert [p.name for p in mask_files(tmp_path)] == ["000001.png", "000002.png", "000010.png"]
    cv2.imwrite(str(tmp_path / "mask.png"), np.zeros((4, 4), np.uint8))
    with pytest.raises(ValueError, match=r"mask\.png: expected the file name to end in a frame number"):
        mask_files(tmp_path)
    with pytest.raises(ValueError, match=r"no \.png masks"):
        (tmp_path / "empty").mkdir()
        mask_files(tmp_path / "empty")


def _two_blobs(H=400, W=300):
    m = np.zeros((H, W), dtype=np.uint8)
    m[50:300, 100:200] = 1  # the body
    m[120:123, 200:280] = 1  # a thin arm (3 px)
    m[110:135, 280:290] = 1  # the hand
    m[350:380, 20:60] = 1  # a false blob
    return m


def test_largest_component_full_and_at_working_resolution():
    m = _two_blobs()
    full = keep_largest_component(m)
    assert full[360, 30] == 0 and full[120, 285] == 1 and full.sum() == m.sum() - 30 * 40
    small = resize_mask(m, (75, 100), largest_component=True)
    # the 3-px arm vanishes at 1/4 resolution but its hand stays attached to the body
    ref = resize_mask(full, (75, 100))
    np.testing.assert_array_equal(small, ref)
    assert resize_mask(m, (75, 100))[90, 10] == 1  # without: the false blob stays
    assert keep_largest_component(np.zeros((5, 5), np.uint8)).sum() == 0


def test_resize_mask_is_area_average_then_half():
    m = np.zeros((8, 8), dtype=np.uint8)
    m[0:2, 0:2] = 1  # a full 2x2 cell
    m[0, 2] = 1  # a quarter cell
    m[2:4, 2] = 1  # half a cell
    out = resize_mask(m, (4, 4))
    np.testing.assert_array_equal(out[0, :2], [1, 0])
    assert out[1, 1] == 1  # exactly 0.5 counts as foreground
    with pytest.raises(ValueError, match="working_size"):
        resize_mask(m, (0, 4))


def test_edge_distance_is_the_exact_distance_to_canny_edges():
    m = np.zeros((40, 50), dtype=np.uint8)
    m[10:30, 15:35] = 1
    dt = edge_distance(m)
    edges = cv2.Canny(m * 255, 50, 150) > 0
    ev, eu = np.nonzero(edges)
    vv, uu = np.mgrid[0:40, 0:50]
    ref = np.sqrt((vv[..., None] - ev) ** 2 + (uu[..., None] - eu) ** 2).min(axis=-1)
    np.testing.assert_allclose(dt, ref, atol=1e-3)
    assert dt.dtype == np.float32 and np.all(dt[edges] == 0)
    assert np.all(edge_distance(np.zeros((5, 6), np.uint8)) == pytest.approx(np.hypot(5, 6)))
    grey = (np.add.outer(np.arange(40), np.arange(50)) % 2 * 200).astype(np.uint8)
    assert edge_distance(grey).shape == (40, 50)


def _moving_square_frames(n=40, H=60, W=80, seed=0):
    rng = np.random.default_rng(seed)
    bg = rng.integers(40, 90, size=(H, W, 3)).astype(np.uint8)
    frames, truth = [], []
    for i in range(n):
        img = np.clip(bg.astype(int) + rng.normal(0, 2, bg.shape), 0, 255).astype(np.uint8)
        t = np.zeros((H, W), dtype=np.uint8)
        x = 5 + i
        t[20:40, x:x + 15] = 1
        img[t > 0] = (220, 200, 180)
        frames.append(img)
        truth.append(t)
    return bg, frames, truth


def test_background_subtraction_finds_a_moving_subject():
    bg, frames, truth = _moving_square_frames()
    rng = np.random.default_rng(1)
    empty = [np.clip(bg.astype(int) + rng.normal(0, 2, bg.shape), 0, 255).astype(np.uint8) for _ in range(30)]
    masks = list(background_masks(frames, BackgroundConfig(history=100), background=empty))
    assert len(masks) == len(frames)
    ious = [(m & t).sum() / max((m | t).sum(), 1) for m, t in zip(masks, truth)]
    assert np.mean(ious) > 0.8 and min(ious) > 0.6
    with pytest.raises(ValueError, match="BackgroundConfig"):
        BackgroundConfig(history=0)


@pytest.mark.parametrize("backend", ["opencv", "pyav"])
def test_read_video_frames(tmp_path, backend):
    _, frames, _ = _moving_square_frames(n=12)
    path = tmp_path / "v.mp4"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25, (80, 60))
    for f in frames:
        w.write(f)
    w.release()
    out = list(read_video_frames(path, backend=backend))
    assert len(out) == 12 and out[0].shape == (60, 80, 3) and out[0].dtype == np.uint8
    grey = next(read_video_frames(path, backend=backend, grey=True))
    assert grey.shape == (60, 80)
    with pytest.raises(ValueError, match=r"missing\.mp4"):
        next(read_video_frames(tmp_path / "missing.mp4", backend=backend))


def _mask_dir(path, masks):
    path.mkdir()
    for i, m in enumerate(masks):
        cv2.imwrite(str(path / f"{i:06d}.png"), m * 255)
    return path


def test_iter_observations_on_synthetic_masks(tmp_path):
    _, _, truth = _moving_square_frames(n=4)
    d0 = _mask_dir(tmp_path / "c0", truth)
    d1 = _mask_dir(tmp_path / "c1", truth[:3])
    cfg = ObservationConfig((40, 30))
    out = list(iter_observations([d0, d1], cfg))
    assert [f for f, _ in out] == [0, 1, 2]  # the frames both cameras have
    o = out[0][1]
    assert o.masks.shape == (2, 30, 40) and o.edge_dt.shape == (2, 30, 40) and o.keypoints is None
    np.testing.assert_array_equal(o.masks[0], resize_mask(truth[0], (40, 30)))
    with pytest.raises(ValueError, match="c1: no mask for frames \\[3\\]"):
        list(iter_observations([d0, d1], cfg, frames=[3]))
    assert next(iter_observations([d0], ObservationConfig((40, 30), edges=None)))[1].edge_dt is None
    with pytest.raises(ValueError, match="videos"):
        list(iter_observations([d0], ObservationConfig((40, 30), edges="image")))
    with pytest.raises(ValueError, match="edges"):
        ObservationConfig((40, 30), edges="sobel")


def test_keypoint_image_size_must_match_the_masks(tmp_path):
    _, _, truth = _moving_square_frames(n=2)
    d0 = _mask_dir(tmp_path / "c0", truth)
    doc = {"format": "mediapipe_pose_33", "image_size": [100, 60], "fps": 25,
           "frames": [{"frame": i, "keypoints": [[10.0, 10.0, 0.9]] * 33} for i in range(2)]}
    (tmp_path / "k.json").write_text(json.dumps(doc))
    tr = read_mediapipe_json(tmp_path / "k.json")
    mp = keypoint_mapping("mediapipe_pose_33", default_humanoid())
    with pytest.raises(ValueError, match=r"k\.json: field 'image_size'"):
        list(iter_observations([d0], ObservationConfig((40, 30)), keypoints=[tr], mapping=mp))


# ---------------------------------------------------------------------------------------------- real data
def test_demo_masks_keypoints_and_alignment(shared_data):
    demo = shared_data / "pose2sim_demo"
    names = ["cam01", "cam02", "cam03", "cam04"]
    cams = read_qualisys_qca(demo / "calibration" / "Calib.qca.txt")
    tracks = [read_mediapipe_json(demo / "keypoints" / f"{n}.json") for n in names]
    mp = keypoint_mapping("mediapipe_pose_33", default_humanoid())
    align, scores = choose_alignment(cams, [t.image_size for t in tracks],
                                     [np.stack([t.at(f) for t in tracks]) for f in range(0, 30, 10)])
    assert align[2:] == ["left", "left"] and len(scores) == 4  # cam03/cam04 match the calibration's size
    assert min(scores.values()) < 20.0  # pixels, median over views and landmarks
    obs = load_observations([demo / "masks" / n for n in names], cams, ObservationConfig((135, 240)), frames=[0, 22],
                            keypoints=tracks, mapping=mp, align=align)
    assert obs.frames.tolist() == [0, 22] and [c.size for c in obs.cameras] == [(135, 240)] * 4
    summary = json.loads((demo / "summary.json").read_text())
    for i, f in enumerate(obs.frames):
        o = obs.observations[i]
        for c, n in enumerate(names):
            full = summary["cameras"][n]["mask_area_px"][f]
            w, h = tracks[c].image_size
            # the area at 1/8 resolution follows the full-resolution area (largest blob only)
            assert o.masks[c].sum() == pytest.approx(full * 135 * 240 / (w * h), rel=0.1)
            k = o.keypoints[c]
            seen = k[:, 2] > 0
            u = np.clip(np.round(k[seen, 0]).astype(int), 0, 134)
            v = np.clip(np.round(k[seen, 1]).astype(int), 0, 239)
            assert o.masks[c][v, u].mean() > 0.8  # keypoints fall on the person
    # cam01 frame 22 has a false blob by the raised hand (README): the largest component drops it
    m = read_mask(demo / "masks" / "cam01" / "000022.png")
    assert keep_largest_component(m).sum() < m.sum() - 5000


@pytest.mark.parametrize("backend", ["opencv", "pyav"])
def test_demo_vp9_video_decodes(shared_data, backend):
    frames = read_video_frames(shared_data / "pose2sim_demo" / "videos" / "cam02.mp4", backend=backend, grey=True)
    first = next(frames)
    frames.close()
    assert first.shape == (1920, 1080) and first.dtype == np.uint8 and first.std() > 5


def test_image_edges_from_the_video(tmp_path):
    _, frames, truth = _moving_square_frames(n=3)
    d0 = _mask_dir(tmp_path / "c0", truth)
    path = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25, (80, 60))
    for f in frames:
        w.write(f)
    w.release()
    out = list(iter_observations([d0], ObservationConfig((80, 60), edges="image"), frames=[2, 0], videos=[path]))
    assert [f for f, _ in out] == [2, 0]
    dt = out[0][1].edge_dt[0]
    assert dt[20, 7 + 2 - 1:7 + 2 + 2].min() < 1.5  # an edge at the square's left side (x = 7 in frame 2)
    assert dt[30, 14] > 3  # none inside the uniform square
