"""The subject of a real recording, from its keypoints and masks: size, shape and first pose.

A session that names no body model file gets the default humanoid, whose two trunk spheres and
thin limbs cover a clothed person's silhouette poorly. :func:`fit_subject` does what
:mod:`vimocap.tracking.init` offers, on the session's own frames:

1. the uniform scale (median over the first frames' least-squares fits to the triangulated
   keypoints; the session's ``[subject] height`` instead where given) and the first frame's pose
   (:func:`~vimocap.tracking.init.initialise_from_keypoints`, left/right swaps undone);
2. the capsule radii per segment group maximising the silhouette IoU on a few frames spread over
   the first ``shape_span`` frames, each frame's pose fitted to its triangulated keypoints
   (:func:`~vimocap.tracking.init.fit_capsule_radii`), once for a trunk shaped like one
   (:func:`~vimocap.tracking.init.fill_torso`) and once for the model's own trunk; the better
   fit is kept (which one that is depends on the subject's build and clothing).

2'. With the mesh shape (``TrackerConfig.shape = "mesh"``), instead: the body surface's shape
   coefficients and height (:func:`~vimocap.tracking.init.fit_surface_shape`; the height only
   where the session gives none) maximising the silhouette IoU on the same frames, which gives
   the segment lengths and joint centres too (:func:`vimocap.body.surface.surface_model`); the
   first pose is fitted again to the keypoints with that skeleton.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from vimocap._validate import as_rng
from vimocap.body.humanoid import standing_height
from vimocap.body.model import BodyModel
from vimocap.body.surface import load_shape_space
from vimocap.tracking.init import (
    fill_torso,
    fit_capsule_radii,
    fit_surface_shape,
    fit_pose_to_points,
    initialise_from_keypoints,
    triangulate_keypoints,
)

log = logging.getLogger(__name__)

__all__ = ["SubjectFit", "fit_subject", "keypoint_pose"]


@dataclass(frozen=True)
class SubjectFit:
    """model: the fitted subject; pose: (D,) its first-frame pose; details: what was fitted
    (scale, height, radius factors, frames used, seconds), JSON-ready."""

    model: BodyModel
    pose: np.ndarray
    details: dict = field(default_factory=dict)


def keypoint_pose(inputs, keypoints, model: BodyModel | None = None, *, x0=None, headings: int = 4,
                  restarts: int = 2, max_error_px: float = 25.0, rng=None) -> np.ndarray:
    """(D,) least-squares pose of ``model`` (default ``inputs.model``) to one frame's keypoints
    (C, J, 3) in the inputs' working pixels, triangulated first (``max_error_px``: outlier limit in
    full-resolution pixels); ValueError where fewer than 6 keypoints are seen by two cameras."""
    px = inputs.cameras[0].width / inputs.sources[0].size[0]  # working / full-resolution pixels
    X, _, used = triangulate_keypoints(inputs.cameras, keypoints, max_error_px=max_error_px * px)
    ok = used.sum(axis=0) >= 2
    if ok.sum() < 6:
        raise ValueError(f"only {int(ok.sum())} keypoints are seen by two cameras")
    return fit_pose_to_points(inputs.model if model is None else model, inputs.keypoint_mapping, X, ok,
                              fit_scale=False, scale=1.0, x0=x0, headings=headings, restarts=restarts, rng=rng).pose


def fit_subject(inputs, *, shape: str = "capsules", init_frames=(0, 3, 6, 9), shape_frames: int = 4,
                shape_span: int = 100, max_error_px: float = 25.0, rng=None,
                shape_space_exclude=()) -> SubjectFit:
    """Fit the subject of ``inputs`` (:class:`~vimocap.session.inputs.SessionInputs` with
    keypoints in every camera) as in the module docstring, its shape as ``shape`` (capsules: the
    radii; mesh: the body surface's shape and height, step 2', in the shape space without the persons
    named in ``shape_space_exclude``). ``max_error_px``: the triangulation's
    outlier limit in the videos' full-resolution pixels (converted to working pixels here).
    Raises ValueError where the session has no keypoints or too few cameras see the subject."""
    t0 = time.perf_counter()
    rng = as_rng(rng)
    if inputs.keypoint_mapping is None:
        raise ValueError(f"{inputs.session.folder}: fitting the subject needs 2D keypoints in every camera "
                         f"('keypoints' in each [[cameras]] entry)")
    if len(inputs.cameras) < 2:
        raise ValueError(f"{inputs.session.folder}: fitting the subject needs at least 2 cameras, got "
                         f"{len(inputs.cameras)}")
    T = inputs.frames
    first = sorted({k for k in init_frames if 0 <= k < T} | {0})
    span = min(T, shape_span)
    spread = sorted({int(k) for k in np.linspace(0, span - 1, shape_frames)} - {0}) if span > 1 else []
    wanted = sorted(set(first) | set(spread))
    obs = {}
    for k in wanted:
        obs[k] = next(iter(inputs.observations(k, k + 1)))
    px = inputs.cameras[0].width / inputs.sources[0].size[0]  # working / full-resolution pixels
    model0 = inputs.model
    height = inputs.session.subject.height
    try:
        init = initialise_from_keypoints(model0, inputs.cameras, [obs[k].keypoints for k in first],
                                         inputs.keypoint_mapping, fit_scale=height is None,
                                         max_error_px=max_error_px * px, rng=rng)
    except ValueError as exc:
        raise ValueError(f"{inputs.session.folder}: fitting the subject to the keypoints of frames {first} failed "
                         f"({exc}); is the subject in view of two cameras there? (--subject session keeps the "
                         f"session's model)") from exc
    model = fill_torso(init.model)
    poses, frames_used = [init.pose], [0]
    for k in spread:
        try:
            poses.append(keypoint_pose(inputs, obs[k].keypoints, init.model, x0=poses[-1], headings=1, restarts=0,
                                       max_error_px=max_error_px, rng=rng))
        except ValueError as exc:
            log.info("subject: frame %d not used for the shape (%s)", k, exc)
            continue
        frames_used.append(k)
    frames_obs = [obs[k] for k in frames_used]
    if shape == "mesh":
        return _fit_surface(inputs, init, np.array(poses), frames_obs, frames_used, obs[0], px, t0, max_error_px, rng,
                            load_shape_space(exclude=shape_space_exclude))
    # the filled trunk against the model's own: a clothed person needs the first, a body made of
    # the model's capsules (a synthetic session) the second; the silhouettes decide
    trials = {"filled": fit_capsule_radii(model, inputs.cameras, np.array(poses), frames_obs),
              "model": fit_capsule_radii(init.model, inputs.cameras, np.array(poses), frames_obs)}
    trunk = max(trials, key=lambda k: trials[k][2])
    model, factors, iou = trials[trunk]
    details = {"method": "keypoints", "scale": round(float(init.scale), 4), "trunk": trunk,
               "iou_fit_by_trunk": {k: round(float(v[2]), 4) for k, v in trials.items()},
               "height_m": round(float(standing_height(model)), 3),
               "radius_factors": {g: round(float(f), 3) for g, f in factors.items()},
               "iou_fit": round(float(iou), 4), "frames": frames_used,
               "first_pose_reprojection_px": round(float(np.nanmedian(init.reprojection_px)) / px, 2),
               "seconds": round(time.perf_counter() - t0, 2)}
    log.info("subject from keypoints: scale %.3f, height %.2f m, radii %s (IoU %.3f on %d frames)", init.scale,
             details["height_m"], details["radius_factors"], iou, len(frames_used))
    return SubjectFit(model, init.pose, details)


def _fit_surface(inputs, init, poses, frames_obs, frames_used, obs0, px, t0, max_error_px, rng,
                 space) -> SubjectFit:
    """Step 2' of the module docstring: the body surface's shape and height from the silhouettes
    (:func:`~vimocap.tracking.init.fit_surface_shape`), the first pose fitted again to the keypoints
    of the first frame (its observation ``obs0``) with the new skeleton."""
    height = inputs.session.subject.height
    h0 = float(height) if height is not None else float(standing_height(init.model))
    model, iou = fit_surface_shape(h0, inputs.cameras, poses, frames_obs, space=space, fit_height=height is None)
    try:
        pose = keypoint_pose(inputs, obs0.keypoints, model, x0=init.pose, headings=1, restarts=0,
                             max_error_px=max_error_px, rng=rng)
    except ValueError:
        pose = init.pose
    details = {"method": "keypoints", "shape": "mesh", "scale": round(float(init.scale), 4),
               "height_m": round(float(standing_height(model)), 3),
               "surface_shape": [round(float(v), 3) for v in (model.surface_shape or ())],
               "surface_offset_m": round(model.surface_offset, 4),
               "shape_space": list(space.persons),
               "iou_fit": round(float(iou), 4), "frames": list(frames_used),
               "first_pose_reprojection_px": round(float(np.nanmedian(init.reprojection_px)) / px, 2),
               "seconds": round(time.perf_counter() - t0, 2)}
    log.info("subject surface from keypoints and masks: height %.2f m, shape %s, offset %.0f mm (IoU %.3f on %d "
             "frames)", details["height_m"], details["surface_shape"], 1e3 * model.surface_offset, iou, len(frames_used))
    return SubjectFit(model, pose, details)
