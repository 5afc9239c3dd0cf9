"""How well a tracked RESULT agrees with the session's images: the measure left on a real recording
without ground truth or validation sensors.

- Silhouette IoU per camera and frame: the tracked model's silhouette in the shape it was tracked
  with (``tracker.shape`` of the result's configuration: its capsules,
  :func:`vimocap.vision.render.render_silhouettes`, or its body surface,
  :func:`vimocap.vision.mesh_render.render_mesh_silhouettes`) against the camera's person mask, both at the
  result's working resolution (``|M and O| / |M or O|``; 1 = identical).
- Keypoint error per camera: the distance of each detected 2D keypoint (confidence at least the
  inputs' ``keypoint_min_confidence``) to the tracked model's matching point projected into the
  camera, in the video's full-resolution pixels.

Only the frames the result holds are read (matched by time), at the working resolution the
tracking used. Measured where every camera has a ``masks`` folder (keypoints:
where every camera has ``keypoints``); a camera whose images were used for tracking agrees with
the model by construction more than one left out would (see ``benchmarks/real_video.py``).
"""

from __future__ import annotations

import logging

import numpy as np

from vimocap.body.fk import joint_positions
from vimocap.results.format import TrackingResult, load_result

log = logging.getLogger(__name__)

__all__ = ["image_agreement"]


def _stats(v: np.ndarray) -> dict:
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"mean": None, "median": None, "min": None, "max": None, "count": 0}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "min": float(v.min()), "max": float(v.max()),
            "count": int(v.size)}


def image_agreement(result, session=None) -> dict | None:
    """Silhouette IoU and keypoint error of ``result`` (a :class:`TrackingResult` or RESULT folder)
    in every camera (module docstring); None where a camera has no mask files.

    Returns ``silhouette_iou`` and, with keypoints, ``keypoint_error_px`` (each ``mean``, ``median``,
    ``min``, ``max``, ``count`` over cameras and frames), the same ``per_camera``, and ``per_frame``
    series (the mean over cameras of each frame; NaN-free frames only)."""
    from vimocap.results.images import result_images
    from vimocap.session.io import load_session
    from vimocap.vision.body_silhouettes import BodySilhouettes, result_shape

    if not isinstance(result, TrackingResult):
        result = load_result(result)
    session = session if session is not None else load_session(result.session_path())
    if not session.cameras or any(c.masks is None for c in session.cameras):
        log.info("%s: not every camera has a masks folder: the silhouette IoU is not measured", session.folder)
        return None
    # every frame of the window from the mask files, the result's frames matched by time (frames
    # some camera does not cover, in a ground-truth result, are skipped)
    inputs, pos, on = result_images(result, session, keypoints=True)
    times = result.arrays["times"]
    if not on.all():
        log.info("%s: %d of %d frames are not on the session's timeline: not measured", result.folder,
                 int((~on).sum()), len(times))
    model = result.model
    draw = BodySilhouettes(model, result_shape(result.config))

    def silhouettes(x):  # (C, H, W) bool
        return draw(inputs.cameras, x[None])[0] > 0

    names = list(session.camera_names)
    C, T = len(names), len(times)
    iou = np.full((T, C), np.nan)
    kp_err: list[list[np.ndarray]] = [[] for _ in range(C)]
    kp_frame = np.full(T, np.nan)
    full_scale = [src.size[0] / cam.width for src, cam in zip(inputs.sources, inputs.cameras)]
    mapping = inputs.keypoint_mapping
    if mapping is not None:  # the matched points of the result's own model (a fitted subject's proportions)
        from vimocap.vision.keypoints import keypoint_mapping

        mapping = keypoint_mapping(mapping.format, model, feet=False)
    wanted: dict[int, list[int]] = {}
    for k in np.flatnonzero(on):
        wanted.setdefault(int(pos[k]), []).append(int(k))
    for frame in sorted(wanted):
        obs = next(iter(inputs.observations(frame, frame + 1)))  # mask files: read only the frames wanted
        for i in wanted[frame]:
            x = result.poses[i]
            sil = silhouettes(x)
            m = obs.masks > 0
            union = (sil | m).sum(axis=(1, 2))
            iou[i] = np.where(union > 0, (sil & m).sum(axis=(1, 2)) / np.maximum(union, 1), np.nan)
            if mapping is not None and obs.keypoints is not None:
                pts = mapping.model_points(joint_positions(model, x))
                errs = []
                for c, cam in enumerate(inputs.cameras):
                    kp = obs.keypoints[c]
                    seen = kp[:, 2] > 0
                    if seen.any():
                        d = np.linalg.norm(cam.project(pts[seen]) - kp[seen, :2], axis=-1) * full_scale[c]
                        kp_err[c].append(d)
                        errs.append(d)
                if errs:
                    kp_frame[i] = float(np.median(np.concatenate(errs)))
    out: dict = {
        "working_size": list(inputs.cameras[0].size),
        "silhouette_iou": _stats(iou.ravel()),
        "silhouette_iou_per_camera": {n: _stats(iou[:, c]) for c, n in enumerate(names)},
        "per_frame": {"silhouette_iou": [float(np.nanmean(r)) if np.isfinite(r).any() else None for r in iou]},
    }
    if mapping is not None:
        allk = np.concatenate([np.concatenate(e) for e in kp_err if e]) if any(kp_err) else np.zeros(0)
        out["keypoint_error_px"] = _stats(allk)
        out["keypoint_error_px_per_camera"] = {n: _stats(np.concatenate(kp_err[c]) if kp_err[c] else np.zeros(0))
                                               for c, n in enumerate(names)}
        out["per_frame"]["keypoint_error_px"] = [None if not np.isfinite(v) else float(v) for v in kp_frame]
    return out
