"""Synthetic COCO-17 detections: they read back through the COCO reader and the model mapping
onto the projections of the model points they stand for."""

from __future__ import annotations

import numpy as np

from vimocap.body import default_humanoid, joint_positions
from vimocap.synth.detections import coco_detections, write_coco_detections
from vimocap.vision.camera import Camera, intrinsic_matrix
from vimocap.vision.keypoints import keypoint_mapping, read_keypoints

MODEL = default_humanoid()


def _camera():
    K = intrinsic_matrix(500.0, 500.0, 319.5, 179.5)
    return Camera.look_at("c", 640, 360, K, [4.0, 0.5, 1.2], [0.0, 0.0, 0.9])


def _poses(n=5, seed=0):
    rng = np.random.default_rng(seed)
    X = np.zeros((n, MODEL.n_dofs))
    X[:, 2] = 0.92
    X[:, 6:] = rng.normal(scale=0.2, size=(n, MODEL.n_dofs - 6))
    return X


def test_noise_free_detections_read_back_onto_the_model_points(tmp_path):
    cam, X = _camera(), _poses()
    det = coco_detections(MODEL, cam, X, np.random.default_rng(1), noise_px=0.0, dropout=0.0)
    track = read_keypoints(write_coco_detections(tmp_path / "c.json", det))
    assert track.format == "coco_17" and list(track.frames) == list(range(len(X)))
    mapping = keypoint_mapping("coco_17", MODEL, feet=False)
    expected = cam.project(mapping.model_points(joint_positions(MODEL, X)))
    for n in range(len(X)):
        got = mapping.apply(track.at(n))
        assert np.all(got[:, 2] > 0)
        np.testing.assert_allclose(got[:, :2], expected[n], atol=2e-3)  # 3 decimals in the file


def test_detection_noise_and_dropout_have_the_stated_size():
    cam, X = _camera(), _poses(400, seed=2)
    clean = coco_detections(MODEL, cam, X, np.random.default_rng(3), noise_px=0.0, dropout=0.0)
    noisy = coco_detections(MODEL, cam, X, np.random.default_rng(3), noise_px=2.0, dropout=0.1)
    a = np.array([d["keypoints"] for d in clean]).reshape(len(X), 17, 3)
    b = np.array([d["keypoints"] for d in noisy]).reshape(len(X), 17, 3)
    seen = b[..., 2] > 0
    assert abs(1.0 - seen.mean() - 0.1) < 0.02  # dropout fraction, 6800 landmarks
    rms = np.sqrt(np.mean((b[seen][:, :2] - a[seen][:, :2]) ** 2))
    assert abs(rms - 2.0) < 0.1  # per-axis RMS noise, pixels
