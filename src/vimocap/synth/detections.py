"""Synthetic 2D keypoint detections: what a person-keypoint detector would report for the
rendered subject, written as COCO-17 results JSON (one file per camera).

Each COCO landmark sits on the model point it stands for in :func:`vimocap.vision.keypoints.
keypoint_mapping` (the wrists on the wrist sites, the ears' midpoint and the face landmarks on the
head centre); the true point is projected through the camera (distortion included) and gets
Gaussian pixel noise (``noise_px`` RMS per axis at full resolution); a fraction ``dropout`` of the
landmarks is missing (score 0), as are those outside the image. Scores of the others: 0.9.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from vimocap._files import write_atomic_text
from vimocap.body.fk import joint_positions
from vimocap.vision.keypoints import COCO_17, keypoint_mapping

__all__ = ["coco_detections", "coco_detections_from_points", "write_coco_detections"]


def _landmark_points(model, poses) -> np.ndarray:
    """(T, 17, 3) world points of the COCO-17 landmarks for poses (T, D)."""
    mapping = keypoint_mapping("coco_17", model, feet=False)
    targets = mapping.model_points(joint_positions(model, poses))  # (T, J, 3)
    head = mapping.names.index("head")
    idx = np.full(len(COCO_17), head)
    for j in range(len(mapping)):
        for lm in np.flatnonzero(mapping.landmark_weights[j] > 0):
            idx[lm] = j
    return targets[:, idx]


def coco_detections(model, camera, poses, rng, *, noise_px: float = 2.0, dropout: float = 0.03) -> list[dict]:
    """COCO results (one dict per frame: ``image_id`` = frame number, 51 keypoint numbers, ``score``)."""
    return coco_detections_from_points(camera, _landmark_points(model, np.atleast_2d(poses)), rng,
                                       noise_px=noise_px, dropout=dropout)


def coco_detections_from_points(camera, points_W, rng, *, noise_px: float = 2.0, dropout: float = 0.03) -> list[dict]:
    """COCO results of world landmarks ``points_W`` (T, 17, 3) in :data:`COCO_17` order, metres
    (see :func:`coco_detections`)."""
    pts = np.asarray(points_W, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[1:] != (len(COCO_17), 3):
        raise ValueError(f"points_W: expected (T, {len(COCO_17)}, 3), got {pts.shape}")
    uv = camera.project(pts)  # (T, 17, 2)
    uv = uv + rng.normal(scale=noise_px, size=uv.shape)
    inside = (np.isfinite(uv).all(axis=-1) & (uv[..., 0] >= 0) & (uv[..., 0] <= camera.width - 1)
              & (uv[..., 1] >= 0) & (uv[..., 1] <= camera.height - 1))
    seen = inside & (rng.random(inside.shape) >= dropout)
    out = []
    for n in range(uv.shape[0]):
        kp = np.zeros((len(COCO_17), 3))
        kp[seen[n], :2] = uv[n, seen[n]]
        kp[seen[n], 2] = 0.9
        out.append({"image_id": int(n), "category_id": 1, "keypoints": [round(float(v), 3) for v in kp.ravel()],
                    "score": 0.9})
    return out


def write_coco_detections(path, detections: list[dict]) -> Path:
    path = Path(path)
    write_atomic_text(path, json.dumps(detections))
    return path
