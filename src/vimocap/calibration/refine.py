"""Refining a calibrated rig from the subject itself: camera orientations from 2D keypoints.

A checkerboard or Qualisys calibration can leave one camera's orientation off by a fraction of a
degree (its keypoints then sit at one constant offset, the same for every joint, from where the
other views triangulate them): every 3D estimate then disagrees with that view
by as much, whatever the tracker does. :func:`refine_camera_rotations` corrects each camera's
orientation about its own centre (the centres, the intrinsics and so the world frame are kept):
a camera's keypoints are compared with the points triangulated from the *other* cameras (DLT,
:func:`vimocap.vision.camera.triangulate`), and the small rotation ``dR`` with
``R_CW' = dR R_CW`` minimising their robust (soft-L1) reprojection error is found by
``scipy.optimize.least_squares``. Cameras are corrected one at a time, the one whose correction
lowers the whole rig's error most first, and only while that gain is marked: the rig's orientations are nearly
free to turn together (the scene shifted a few centimetres, every camera turned to follow it),
so refitting all of them at once drifts along that direction instead of finding the one
camera that is off.

Convention: keypoints in each camera's own pixels (distorted, as detected); angles in degrees
only in the report.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from vimocap._validate import check_int
from vimocap.vision.camera import Camera, triangulate

log = logging.getLogger(__name__)

__all__ = ["RotationRefinement", "refine_camera_rotations", "leave_one_out_errors"]


@dataclass(frozen=True)
class RotationRefinement:
    """cameras: the refined cameras (same order); corrections: (C, 3, 3) each camera's total
    correction ``dR`` (``R_CW' = dR R_CW``); corrections_deg: per camera name its angle;
    error_before_px / error_after_px: per camera the median distance of
    its keypoints to the points triangulated from the other cameras, before and after;
    observations: per camera the number of keypoints compared; rejected: cameras whose
    correction exceeded the limit (kept as given)."""

    cameras: tuple[Camera, ...]
    corrections: np.ndarray
    corrections_deg: dict[str, float]
    error_before_px: dict[str, float]
    error_after_px: dict[str, float]
    observations: dict[str, int]
    rejected: tuple[str, ...]


def _check_keypoints(cameras: Sequence[Camera], keypoints) -> np.ndarray:
    k = np.asarray(keypoints, dtype=np.float64)
    if k.ndim == 3:
        k = k[None]
    if k.ndim != 4 or k.shape[1] != len(cameras) or k.shape[3] != 3:
        raise ValueError(f"keypoints: expected (F, {len(cameras)}, J, 3) pixels and confidences per frame and camera, "
                         f"got {k.shape}")
    return k


def _observations(k: np.ndarray, min_confidence: float) -> np.ndarray:
    """(F*J, C, 2) pixels, NaN where missing or below the confidence."""
    uv = np.where((np.nan_to_num(k[..., 2]) >= min_confidence)[..., None] & np.isfinite(k[..., :2]), k[..., :2], np.nan)
    return np.moveaxis(uv, 1, 2).reshape(-1, k.shape[1], 2)


def _loo_points(cameras: Sequence[Camera], uv: np.ndarray, c: int, max_error_px: float = math.inf) -> np.ndarray:
    """Points (N, 3) triangulated from every camera but c; NaN where fewer than two see them.
    Where a view reprojects more than ``max_error_px`` away (a detector's outlier, or a camera
    far off its calibration) and three or more views remain, the worst is dropped and the point
    triangulated again; a point still inconsistent with two views is NaN."""
    others = [i for i in range(len(cameras)) if i != c]
    cams = [cameras[i] for i in others]
    obs = uv[:, others].copy()
    X = triangulate(cams, obs)
    if not math.isfinite(max_error_px):
        return X
    for _ in range(len(others)):
        ok = np.isfinite(X).all(axis=1)
        E = np.stack([np.linalg.norm(cm.project(np.where(ok[:, None], X, 0.0)) - obs[:, j], axis=-1)
                      for j, cm in enumerate(cams)], axis=1)
        E = np.where(np.isfinite(E), E, -1.0)  # a missing view is no disagreement
        bad = ok & (E.max(axis=1) > max_error_px)
        if not bad.any():
            break
        views = np.isfinite(obs).all(axis=2).sum(axis=1)
        fix = bad & (views >= 3)
        X[bad & ~fix] = np.nan
        if not fix.any():
            break
        rows = np.flatnonzero(fix)
        obs[rows, E[rows].argmax(axis=1)] = np.nan
        X[rows] = triangulate(cams, obs[rows])
    return X


def _loo_distances(cams: Sequence[Camera], uv_ref: np.ndarray, uv: np.ndarray,
                   max_error_px: float) -> list[np.ndarray]:
    """Per camera c, the distances (pixels) of its keypoints ``uv[:, c]`` to the projections of the
    points triangulated from the other cameras' ``uv_ref``."""
    out = []
    for c, cam in enumerate(cams):
        X = _loo_points(cams, uv_ref, c, max_error_px)
        ok = np.isfinite(X).all(axis=1) & np.isfinite(uv[:, c]).all(axis=1)
        out.append(np.linalg.norm(cam.project(X[ok]) - uv[ok, c], axis=-1))
    return out


def leave_one_out_errors(cameras: Sequence[Camera], keypoints, *, min_confidence: float = 0.5,
                         max_error_px: float = math.inf) -> list[np.ndarray]:
    """Per camera, the distances (pixels) of its keypoints to the projections of the points
    triangulated from the other cameras. keypoints: (F, C, J, 3) in each camera's pixels;
    max_error_px: points whose triangulating views disagree by more are left out."""
    cams = list(cameras)
    uv = _observations(_check_keypoints(cams, keypoints), min_confidence)
    return _loo_distances(cams, uv, uv, max_error_px)


def _median_errors(cams: Sequence[Camera], uv: np.ndarray, max_error_px: float) -> list[float]:
    """Per camera its median leave-one-out distance (0 where it has none: a camera left out)."""
    return [float(np.median(e)) if e.size else 0.0 for e in _loo_distances(cams, uv, uv, max_error_px)]


def _fit_rotation(cams, uv_ref, uv, c, consistency_px, loss_scale_px) -> np.ndarray | None:
    """The rotation dR (R_CW' = dR R_CW) of camera c that best reprojects the others' points onto
    its keypoints (soft-L1), or None without enough points."""
    cam = cams[c]
    X = _loo_points(cams, uv_ref, c, consistency_px)
    ok = np.isfinite(X).all(axis=1) & np.isfinite(uv[:, c]).all(axis=1)
    ok[ok] = np.isfinite(cam.project(X[ok])).all(axis=1)  # in front, within the lens model
    if ok.sum() < 3:
        return None
    Xc, target = X[ok], uv[ok, c]
    scale = loss_scale_px if loss_scale_px is not None else 0.01 * max(cam.width, cam.height)

    def residual(r):
        return (_with_rotation(cam, Rotation.from_rotvec(r).as_matrix()).project(Xc) - target).ravel()

    fit = least_squares(residual, np.zeros(3), loss="soft_l1", f_scale=scale, x_scale=1e-3)
    return Rotation.from_rotvec(fit.x).as_matrix()


def _with_rotation(cam: Camera, dR: np.ndarray) -> Camera:
    R = dR @ cam.R_CW
    return cam.with_pose(R, -R @ cam.center_W)


def refine_camera_rotations(cameras: Sequence[Camera], keypoints, *, min_confidence: float = 0.5, rounds: int = 3,
                            max_correction_deg: float = 3.0, loss_scale_px: float | None = None,
                            min_observations: int = 20, min_gain: float = 0.1,
                            consistency_px: float | None = None) -> RotationRefinement:
    """Correct each camera's orientation about its centre so that its keypoints agree with the
    other cameras' triangulation (module docstring).

    cameras: >= 3 calibrated cameras; keypoints: (F, C, J, 3) detections (u, v, confidence) of
    the same J points in every frame and camera, in each camera's own pixels, NaN or confidence
    below ``min_confidence`` for missing ones (left/right swaps of a detector should be undone
    first: they are outliers here). loss_scale_px: soft-L1 scale (default 1 % of the larger
    image side). consistency_px: a point is used only where the views triangulating it agree
    within this (default 2 % of the larger image side). A camera with fewer than
    ``min_observations`` usable keypoints is kept; a
    correction above ``max_correction_deg`` is refused (the camera kept, named in
    ``rejected``): that is a wrong calibration, not a small error, and needs recalibrating.
    Each step fits every camera's correction and keeps the one that lowers the sum of the
    cameras' median errors most, if by at least the fraction ``min_gain``; it stops when none
    does, or after ``rounds`` corrections of every camera.
    """
    cams = list(cameras)
    if len(cams) < 3:
        raise ValueError(f"cameras: expected at least 3 (each is checked against two others), got {len(cams)}")
    for i, cam in enumerate(cams):
        if not isinstance(cam, Camera):
            raise ValueError(f"cameras[{i}]: expected a Camera, got {type(cam).__name__}")
    check_int(rounds, "rounds", 1)
    if not (math.isfinite(max_correction_deg) and max_correction_deg > 0):
        raise ValueError(f"max_correction_deg: expected a positive angle, got {max_correction_deg!r}")
    uv = _observations(_check_keypoints(cams, keypoints), min_confidence)
    names = [cam.name for cam in cams]
    if consistency_px is None:
        consistency_px = 0.02 * max(max(cam.width, cam.height) for cam in cams)
    before = _loo_distances(cams, uv, uv, consistency_px)
    total = [np.eye(3) for _ in cams]
    counts = [int(e.size) for e in before]
    refits = [0] * len(cams)
    rejected: set[int] = set()
    uv_ref = uv.copy()  # the observations the cameras are checked against
    errors = [float(np.median(e)) if e.size else 0.0 for e in before]
    for _ in range(rounds * len(cams)):
        # greedy, one camera a step: each candidate's correction is fitted, and the one that lowers
        # the whole rig's error most is kept (a camera off its calibration also throws off the
        # others' triangulations, so its own error need not be the largest; correcting it lowers
        # everyone's). Refitting all together instead drifts along the rig's near-gauge (the whole
        # scene shifted a little with every camera turned to follow it).
        now = float(np.sum(errors))
        best = None
        for c in range(len(cams)):
            if c in rejected or refits[c] >= rounds or counts[c] < min_observations:
                continue
            dR = _fit_rotation(cams, uv_ref, uv, c, consistency_px, loss_scale_px)
            if dR is None:
                continue
            trial = list(cams)
            trial[c] = _with_rotation(cams[c], dR)
            after_c = _median_errors(trial, uv_ref, consistency_px)
            if best is None or sum(after_c) < best[0]:
                best = (float(sum(after_c)), c, dR, after_c)
        if best is None or not best[0] < now * (1.0 - min_gain):
            break
        _, c, dR, after_c = best
        refits[c] += 1
        angle = math.degrees(Rotation.from_matrix(dR @ total[c]).magnitude())
        if angle > max_correction_deg:
            log.warning("camera %s: orientation correction %.2f deg exceeds %.2f deg, kept as calibrated",
                        names[c], angle, max_correction_deg)
            rejected.add(c)
            # a camera that far off must not be the reference of the others either
            uv_ref[:, c] = np.nan
            errors = _median_errors(cams, uv_ref, consistency_px)
            continue
        total[c] = dR @ total[c]
        cams[c] = _with_rotation(cams[c], dR)
        errors = after_c
    for c in range(len(cams)):
        if counts[c] < min_observations:
            log.warning("camera %s: %d keypoints seen with the others (need %d), orientation kept", names[c],
                        counts[c], min_observations)
    # after: against the cameras kept as references (a refused camera is left out of the others')
    after = _loo_distances(cams, uv_ref, uv, consistency_px)
    corr = {n: round(math.degrees(Rotation.from_matrix(R).magnitude()), 4) for n, R in zip(names, total)}
    med = lambda e: round(float(np.median(e)), 3) if e.size else float("nan")  # noqa: E731
    rep = RotationRefinement(tuple(cams), np.stack(total), corr, {n: med(e) for n, e in zip(names, before)},
                             {n: med(e) for n, e in zip(names, after)}, dict(zip(names, counts)),
                             tuple(names[c] for c in sorted(rejected)))
    log.info("camera orientations refined: %s", ", ".join(
        f"{n} {corr[n]:.2f} deg ({rep.error_before_px[n]:.1f} -> {rep.error_after_px[n]:.1f} px)" for n in names))
    return rep
