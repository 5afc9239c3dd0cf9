"""Initialisation of tracking: the first pose and the subject's size from multi-view 2D keypoints.

0. :func:`correct_left_right_swaps`: detectors confuse the subject's left and right in some views
   (MediaPipe: the whole body, over stretches of frames); per frame the labelling of each view
   (whole body, then legs and arms separately) that makes the views agree best is chosen.
1. :func:`triangulate_keypoints`: each matched keypoint seen by >= 2 views (confidence at least
   ``min_confidence``) is triangulated (DLT, :func:`vimocap.vision.camera.triangulate`); while
   its worst view reprojects more than ``max_error_px`` away and more than 2 views remain,
   the view whose removal leaves the smallest worst error is dropped (a detector's left/right
   swap in one view).
2. :func:`fit_pose_to_points`: least squares (``scipy.optimize.least_squares``, trust region
   reflective, joint limits as bounds) of the model's matched points (:class:`KeypointMapping`)
   to the 3D points over all DoFs and, optionally, one uniform scale ``s`` of the model
   (``scale_model``: ``joint_positions(s * model, x) = t + s * (joint_positions(model, x_0) )``
   with ``x_0`` the pose without translation). A small ridge pulls the non-root joints towards
   a reference (zero, or the previous pose when tracking: unobservable twists stay put). Started
   from several root headings (a coarse search over ``root_rz``, the first from the hip line)
   plus random restarts; the lowest cost wins.
3. :func:`initialise_from_keypoints`: steps 0-2 on the first frames given; the scale is the
   median of the per-frame fits; the pose is then refitted on the first frame with that scale.

The subject's shape: :func:`fill_torso` replaces the default humanoid's two trunk spheres by
capsules shaped like a trunk, and :func:`fit_capsule_radii` scales the capsule radii per segment
group (coordinate search maximising the silhouette IoU in the given cameras at given poses).
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from vimocap._validate import as_rng
from vimocap.body.fk import forward_kinematics, joint_positions
from vimocap.body.humanoid import scale_model, standing_height
from vimocap.body.model import BodyModel, Capsule
from vimocap.body.surface import ShapeSpace, body_surface, load_shape_space, pose_surface, surface_model
from vimocap.vision.camera import Camera, triangulate
from vimocap.vision.energy import FrameObservation
from vimocap.vision.keypoint_swaps import correct_left_right_swaps, left_right_permutation
from vimocap.vision.keypoints import KeypointMapping
from vimocap.vision.mesh_render import project_mesh, render_mesh_silhouettes
from vimocap.vision.render import project_capsules, render_silhouettes

log = logging.getLogger(__name__)

__all__ = [
    "PoseFit",
    "InitResult",
    "RADIUS_GROUPS",
    "triangulate_keypoints",
    "left_right_permutation",
    "correct_left_right_swaps",
    "fit_pose_to_points",
    "initialise_from_keypoints",
    "reprojection_errors",
    "fill_torso",
    "scale_capsule_radii",
    "silhouette_iou",
    "fit_capsule_radii",
    "surface_silhouette_iou",
    "fit_surface_shape",
]


# ---------------------------------------------------------------------------------------------- triangulation
def triangulate_keypoints(cameras: Sequence[Camera], keypoints, *, min_confidence: float = 0.5,
                          max_error_px: float = 25.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Robust multi-view triangulation of matched keypoints.

    cameras: C cameras whose pixels the keypoints are in; keypoints: (C, J, 3) (u, v, confidence).
    Returns ``points_W`` (J, 3) metres (NaN where fewer than 2 views), ``error_px`` (J,) the worst
    reprojection error (pixels) over the views kept, and ``used`` (C, J) bool.
    """
    cams = list(cameras)
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.ndim != 3 or kp.shape[0] != len(cams) or kp.shape[2] != 3:
        raise ValueError(f"keypoints: expected ({len(cams)}, J, 3), got {kp.shape}")
    C, J = kp.shape[:2]
    good = np.isfinite(kp[..., :2]).all(axis=-1) & (kp[..., 2] >= min_confidence)
    X = np.full((J, 3), np.nan)
    err = np.full(J, np.nan)
    used = np.zeros((C, J), dtype=bool)

    def solve(views):
        x = triangulate([cams[i] for i in views], kp[list(views), j, :2])
        e = max(float(np.linalg.norm(cams[i].project(x) - kp[i, j, :2])) for i in views)
        return x, (e if np.isfinite(e) else np.inf)

    for j in range(J):
        views = tuple(np.flatnonzero(good[:, j]))
        if len(views) < 2:
            continue
        x, e = solve(views)
        while e > max_error_px and len(views) > 2:
            cands = [(solve(sub), sub) for sub in itertools.combinations(views, len(views) - 1)]
            (x, e), views = min(cands, key=lambda c: c[0][1])
        X[j], err[j] = x, e
        used[list(views), j] = True
    return X, err, used


def reprojection_errors(cameras: Sequence[Camera], points_W, keypoints, *, min_confidence: float = 0.5) -> np.ndarray:
    """(C, J) pixel distance of projected points (J, 3) to keypoints (C, J, 3); NaN where the keypoint is
    below ``min_confidence`` or the point is missing."""
    kp = np.asarray(keypoints, dtype=np.float64)
    P = np.asarray(points_W, dtype=np.float64)
    out = np.stack([np.linalg.norm(c.project(P) - kp[i, :, :2], axis=-1) for i, c in enumerate(cameras)])
    return np.where(kp[..., 2] >= min_confidence, out, np.nan)


# ---------------------------------------------------------------------------------------------- pose fit
@dataclass(frozen=True)
class PoseFit:
    """pose: (D,) of ``model``; model: the body model scaled by ``scale`` (the input model if not fitted);
    scale: uniform factor on the input model; height_m: standing height of ``model``; rms_m: RMS
    3D distance (metres) of the matched model points to the targets over the used points; cost:
    the least-squares cost; heading: the starting ``root_rz`` (rad) of the winning start."""

    pose: np.ndarray
    model: BodyModel
    scale: float
    height_m: float
    rms_m: float
    cost: float
    heading: float


def _prepare_targets(mapping: KeypointMapping, points_W, weights) -> tuple[np.ndarray, np.ndarray]:
    P = np.asarray(points_W, dtype=np.float64)
    if P.shape != (len(mapping), 3):
        raise ValueError(f"points_W: expected ({len(mapping)}, 3) matched points, got {P.shape}")
    w = np.ones(len(mapping)) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (len(mapping),) or np.any(w < 0):
        raise ValueError(f"weights: expected ({len(mapping)},) non-negative, got {w.shape}")
    ok = np.isfinite(P).all(axis=1) & (w > 0)
    if ok.sum() < 6:
        raise ValueError(f"points_W: expected at least 6 finite weighted points to fit a pose, got {int(ok.sum())}")
    return np.where(ok[:, None], P, 0.0), np.where(ok, w, 0.0)


def _heading_from_hips(mapping: KeypointMapping, P: np.ndarray, w: np.ndarray) -> float:
    """root_rz that points the model's left (+y at zero pose) along the right-to-left hip (or shoulder) line."""
    for a, b in (("r_hip", "l_hip"), ("r_shoulder", "l_shoulder")):
        if a in mapping.names and b in mapping.names:
            ia, ib = mapping.names.index(a), mapping.names.index(b)
            if w[ia] > 0 and w[ib] > 0:
                left = P[ib] - P[ia]
                return math.atan2(-left[0], left[1])
    return 0.0


def fit_pose_to_points(model: BodyModel, mapping: KeypointMapping, points_W, weights=None, *, fit_scale: bool = True,
                       scale: float = 1.0, scale_bounds: tuple[float, float] = (0.7, 1.4), headings: int = 4,
                       restarts: int = 2, ridge: float = 0.02, x0=None, reference=None, max_nfev: int = 200,
                       rng=None) -> PoseFit:
    """Least-squares pose (and uniform scale) of ``model`` to matched 3D points.

    points_W: (J, 3) targets in W (NaN: unused) for ``mapping``'s points; weights: (J,) >= 0.
    fit_scale: fit the scale within ``scale_bounds``, else keep ``scale``. headings: number of
    root headings tried (evenly spaced, starting from the hip-line heading); restarts: extra
    starts from the best so far with joint angles jittered by ``rng`` (0.3 rad). ridge: weight
    (metres per radian) pulling the non-root joint angles towards ``reference`` (D,) (default
    zero; the previous pose when tracking). x0: an extra start (D,); ``headings=0`` starts from
    ``x0`` only. max_nfev: iteration cap of each least-squares run.
    """
    rng = as_rng(rng)
    if model.joints[0].type != "root":
        raise ValueError(f"model {model.name!r}: expected a root joint first")
    P, w = _prepare_targets(mapping, points_W, weights)
    D = model.n_dofs
    trans = np.flatnonzero(~model.dof_is_rotation)
    root_rot = np.asarray(model.joints[0].rotation_dofs)
    body = np.setdiff1d(np.flatnonzero(model.dof_is_rotation), root_rot)
    B = mapping.model_weights
    sw = np.sqrt(w)[:, None]
    ref = np.zeros(D) if reference is None else np.asarray(reference, dtype=np.float64)
    if ref.shape != (D,):
        raise ValueError(f"reference: expected ({D},), got {ref.shape}")
    ref_body = ref[body]
    lo = np.concatenate([np.where(np.isfinite(model.lower), model.lower, -np.inf), [math.log(scale_bounds[0])]])
    hi = np.concatenate([np.where(np.isfinite(model.upper), model.upper, np.inf), [math.log(scale_bounds[1])]])
    lo[trans], hi[trans] = -np.inf, np.inf
    if not fit_scale:
        lo[-1], hi[-1] = math.log(scale) - 1e-9, math.log(scale) + 1e-9

    def predict(q):  # q (N, D + 1) -> (N, J, 3)
        x = q[:, :D].copy()
        t = x[:, trans].copy()
        x[:, trans] = 0.0
        jp = joint_positions(model, x)
        pts = np.einsum("jp,npc->njc", B, jp)
        return t[:, None, :] + np.exp(q[:, D])[:, None, None] * pts

    def residuals_batch(q):
        r3 = (predict(q) - P[None]) * sw[None]
        return np.concatenate([r3.reshape(q.shape[0], -1), ridge * (q[:, body] - ref_body)], axis=1)

    def fun(q):
        return residuals_batch(q[None])[0]

    def jac(q):
        h = 1e-6
        Q = np.repeat(q[None], D + 2, axis=0)
        Q[1:] += np.eye(D + 1) * h
        R = residuals_batch(Q)
        return ((R[1:] - R[0]) / h).T

    centre = np.average(P, axis=0, weights=w)
    h0 = _heading_from_hips(mapping, P, w)
    starts = []
    if int(headings) <= 0 and x0 is None:
        raise ValueError("headings: expected >= 1 without a start pose x0")
    for k in range(int(headings)):
        q = np.zeros(D + 1)
        q[trans] = centre
        q[root_rot[0]] = h0 + 2 * math.pi * k / int(headings)
        q[-1] = math.log(scale)
        starts.append(q)
    if x0 is not None:
        x0 = np.asarray(x0, dtype=np.float64)
        if x0.shape != (D,):
            raise ValueError(f"x0: expected ({D},), got {x0.shape}")
        starts.append(np.concatenate([x0, [math.log(scale)]]))

    def solve(q):
        q = np.clip(q, lo + 1e-9, hi - 1e-9)
        return least_squares(fun, q, jac=jac, bounds=(lo, hi), method="trf", x_scale=1.0, max_nfev=int(max_nfev))

    best, best_heading = None, 0.0
    for q in starts:
        res = solve(q)
        if best is None or res.cost < best.cost:
            best, best_heading = res, float(q[root_rot[0]])
    if best is None:
        raise ValueError("fit_pose_to_points: no start")
    for _ in range(int(restarts)):
        q = best.x.copy()
        q[body] += rng.normal(scale=0.3, size=body.size)
        res = solve(q)
        if res.cost < best.cost:
            best = res
    q = best.x
    s = float(np.exp(q[-1])) if fit_scale else float(scale)
    q[-1] = math.log(s)
    pose = q[:D].copy()
    pose[root_rot[0]] = (pose[root_rot[0]] + math.pi) % (2 * math.pi) - math.pi  # heading: same pose, wrapped
    fitted_model = model if abs(s - 1.0) < 1e-12 else scale_model(model, s)
    d = np.linalg.norm(predict(q[None])[0] - P, axis=-1)
    rms = float(np.sqrt(np.sum(w * d * d) / np.sum(w)))
    log.debug("pose fit: scale %.3f (height %.3f m), rms %.1f mm over %d points, heading start %.0f deg", s,
             s * standing_height(model), 1000 * rms, int((w > 0).sum()), math.degrees(best_heading))
    return PoseFit(pose, fitted_model, s, s * standing_height(model), rms, float(best.cost), best_heading)


@dataclass(frozen=True)
class InitResult:
    """pose: (D,) first pose of ``model`` (the scaled subject model); scale, height_m: as
    :class:`PoseFit`; points_W: (J, 3) triangulated points of the first frame; triangulation_px:
    (J,) their worst reprojection error over the views kept; reprojection_px: (C, J) distance of
    the fitted model's matched points to the keypoints in every view; scales: per-frame scales."""

    pose: np.ndarray
    model: BodyModel
    scale: float
    height_m: float
    points_W: np.ndarray
    triangulation_px: np.ndarray
    reprojection_px: np.ndarray
    scales: np.ndarray
    fit: PoseFit


def initialise_from_keypoints(model: BodyModel, cameras: Sequence[Camera], keypoints: Sequence,
                              mapping: KeypointMapping, *, fit_scale: bool = True, min_confidence: float = 0.5,
                              max_error_px: float = 25.0, headings: int = 4, restarts: int = 2,
                              fix_swaps: bool = True, rng=None) -> InitResult:
    """First pose and subject scale from the keypoints of the first frames.

    keypoints: per frame a (C, J, 3) array of ``mapping``'s keypoints in the pixels of ``cameras``;
    the first is the frame whose pose is returned. ``max_error_px`` is in those pixels.
    fix_swaps: undo left/right confusions first (:func:`correct_left_right_swaps`, >= 3 cameras).
    """
    rng = as_rng(rng)
    frames = [np.asarray(k, dtype=np.float64) for k in keypoints]
    if not frames:
        raise ValueError("keypoints: expected at least one frame")
    if fix_swaps and len(cameras) >= 3:
        frames = [correct_left_right_swaps(cameras, k, mapping.names, min_confidence=min_confidence)[0]
                  for k in frames]
    tri = [triangulate_keypoints(cameras, k, min_confidence=min_confidence, max_error_px=max_error_px) for k in frames]
    scales = []
    if fit_scale:
        for X, _, used in tri:
            f = fit_pose_to_points(model, mapping, X, used.sum(axis=0) >= 2, fit_scale=True, headings=headings,
                                   restarts=0, rng=rng)
            scales.append(f.scale)
        s = float(np.median(scales))
    else:
        s = 1.0
    X, err, used = tri[0]
    fit = fit_pose_to_points(model, mapping, X, used.sum(axis=0) >= 2, fit_scale=False, scale=s, headings=headings,
                             restarts=restarts, rng=rng)
    pts = mapping.model_points(joint_positions(fit.model, fit.pose))
    rep = reprojection_errors(cameras, pts, frames[0], min_confidence=min_confidence)
    log.info("init: scale %.3f from %d frames, height %.3f m, median reprojection %.1f px", s, len(frames),
             fit.height_m, float(np.nanmedian(rep)))
    return InitResult(fit.pose, fit.model, s, fit.height_m, X, err, rep, np.array(scales), fit)


# ---------------------------------------------------------------------------------------------- shape
#: Segment groups whose capsule radii are scaled together by :func:`fit_capsule_radii`.
RADIUS_GROUPS: dict[str, tuple[str, ...]] = {
    "torso": ("pelvis", "chest"),
    "head": ("head",),
    "thighs": ("r_thigh", "l_thigh"),
    "shanks": ("r_shank", "l_shank"),
    "feet": ("r_foot", "l_foot"),
    "upper_arms": ("r_upper_arm", "l_upper_arm"),
    "forearms": ("r_forearm", "l_forearm"),
}


def fill_torso(model: BodyModel) -> BodyModel:
    """A copy of the humanoid with a fuller trunk: the default model's trunk is two spheres (pelvis,
    chest) with a gap at the waist, far from a person's silhouette.

    In units of the neck's height above the pelvis at the zero pose (``n``, 0.46 m for the default
    model), in the world-aligned zero pose: the pelvis gets a left-right capsule (y = +-0.13 n,
    z = 0.08 n, radius 0.2 n); the chest two upright capsules side by side (y = +-0.1 n, z from
    0.3 n to 0.87 n, radius 0.22 n: a trunk about 0.65 n wide and 0.45 n deep) and a shoulder bar
    (y = +-0.28 n, z = 0.91 n, radius 0.14 n, slightly behind like the shoulders). Needs segments
    ``pelvis`` and ``chest`` and a joint ``neck``.
    """
    for name in ("pelvis", "chest", "head"):
        model.segment_index(name)
    k_p, k_c = model.segment_index("pelvis"), model.segment_index("chest")
    o_p, o_c = model.zero_centres[k_p], model.zero_centres[k_c]
    n = float(model.zero_centres[model.segment_index("head")][2] - o_p[2])
    if not n > 0:
        raise ValueError(f"model {model.name!r}: expected the neck above the pelvis at the zero pose, got {n:.3f} m")
    x_sh = float(np.mean([model.zero_centres[model.segment_index(s)][0] for s in ("r_upper_arm", "l_upper_arm")
                          if s in model.segment_names] or [0.0]) - o_c[0])

    def local(k, origin, p):  # zero-pose world offset from the pelvis -> segment frame
        return model.rest_R_WB[k].T @ (o_p + np.asarray(p) * n - origin)

    pelvis = (Capsule(local(k_p, o_p, [0, -0.13, 0.08]), local(k_p, o_p, [0, 0.13, 0.08]), 0.2 * n),)
    chest = tuple(Capsule(local(k_c, o_c, [0, y, 0.3]), local(k_c, o_c, [0, y, 0.87]), 0.22 * n) for y in (-0.1, 0.1))
    bar = Capsule(local(k_c, o_c, [x_sh / n, -0.28, 0.91]), local(k_c, o_c, [x_sh / n, 0.28, 0.91]), 0.14 * n)
    segs = list(model.segments)
    segs[k_p] = dataclasses.replace(segs[k_p], capsules=pelvis)
    segs[k_c] = dataclasses.replace(segs[k_c], capsules=chest + (bar,))
    return BodyModel(model.name, tuple(segs), model.sites, model.surface_shape, model.surface_offset)


def scale_capsule_radii(model: BodyModel, factors: Mapping[str, float],
                        groups: Mapping[str, Sequence[str]] = RADIUS_GROUPS) -> BodyModel:
    """A copy of ``model`` with the capsule radii of each group's segments times ``factors[group]``."""
    seg_factor: dict[str, float] = {}
    for g, f in factors.items():
        if g not in groups:
            raise ValueError(f"factors: unknown group {g!r}; expected some of {sorted(groups)}")
        f = float(f)
        if not (math.isfinite(f) and f > 0):
            raise ValueError(f"factors[{g!r}]: expected a positive factor, got {f!r}")
        for seg in groups[g]:
            seg_factor[seg] = f
    segs = []
    for s in model.segments:
        f = seg_factor.get(s.name, 1.0)
        caps = tuple(Capsule(c.p0, c.p1, c.radius * f) for c in s.capsules)
        segs.append(dataclasses.replace(s, capsules=caps) if f != 1.0 else s)
    return BodyModel(model.name, tuple(segs), model.sites, model.surface_shape, model.surface_offset)


def silhouette_iou(model: BodyModel, cameras: Sequence[Camera], poses, masks) -> np.ndarray:
    """(P, C) intersection over union of the model's silhouettes for poses (P, D) and masks (P, C, H, W)."""
    poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    m = np.asarray(masks).astype(bool)
    if m.ndim == 3:
        m = m[None]
    if m.shape[:2] != (poses.shape[0], len(cameras)):
        raise ValueError(f"masks: expected ({poses.shape[0]}, {len(cameras)}, H, W), got {m.shape}")
    sil = render_silhouettes(project_capsules(model, cameras, poses)).astype(bool)
    inter = (sil & m).sum(axis=(2, 3))
    union = (sil | m).sum(axis=(2, 3))
    return np.where(union > 0, inter / np.maximum(union, 1), 1.0)


def fit_capsule_radii(model: BodyModel, cameras: Sequence[Camera], poses, observations: Sequence[FrameObservation], *,
                      groups: Mapping[str, Sequence[str]] = RADIUS_GROUPS,
                      candidates: Sequence[float] = (0.7, 0.85, 1.0, 1.15, 1.3, 1.5, 1.7), sweeps: int = 2
                      ) -> tuple[BodyModel, dict[str, float], float]:
    """Scale the capsule radii per group to maximise the mean silhouette IoU over frames and cameras.

    poses: (T, D) poses of the frames of ``observations`` (masks at the cameras' resolution).
    Coordinate search: per sweep, each group in turn takes the candidate factor (relative to the
    current one) with the highest IoU. Returns (model, factors per group, mean IoU).
    """
    poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    if len(observations) != poses.shape[0]:
        raise ValueError(f"observations: expected {poses.shape[0]} frames like poses, got {len(observations)}")
    masks = np.stack([o.masks for o in observations])
    factors = {g: 1.0 for g in groups}

    def score(f):
        return float(silhouette_iou(scale_capsule_radii(model, f, groups), cameras, poses, masks).mean())

    best = score(factors)
    for _ in range(int(sweeps)):
        changed = False
        for g in groups:
            base = factors[g]
            for c in candidates:
                trial = dict(factors)
                trial[g] = base * c
                s = score(trial)
                if s > best + 1e-6:
                    best, factors, changed = s, trial, True
        if not changed:
            break
    log.info("capsule radii factors %s: mean IoU %.3f", {g: round(f, 3) for g, f in factors.items()}, best)
    return scale_capsule_radii(model, factors, groups), factors, best


def surface_silhouette_iou(model: BodyModel, cameras: Sequence[Camera], poses, masks,
                           space: ShapeSpace | None = None) -> np.ndarray:
    """(P, C) silhouette IoU of the model's body surface (:func:`vimocap.body.surface.body_surface`)
    for poses (P, D) against masks (P, C, H, W)."""
    poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    m = np.asarray(masks).astype(bool)
    if m.shape[:2] != (poses.shape[0], len(cameras)):
        raise ValueError(f"masks: expected ({poses.shape[0]}, {len(cameras)}, H, W), got {m.shape}")
    surf = body_surface(model, space)
    verts = pose_surface(surf, forward_kinematics(model, poses))
    sil = render_mesh_silhouettes(project_mesh(verts, surf.triangles, cameras)).astype(bool)
    inter = (sil & m).sum(axis=(2, 3))
    union = (sil | m).sum(axis=(2, 3))
    return np.where(union > 0, inter / np.maximum(union, 1), 1.0)


def fit_surface_shape(height_m: float, cameras: Sequence[Camera], poses, observations: Sequence[FrameObservation], *,
                      space: ShapeSpace | None = None, template: BodyModel | None = None, fit_height: bool = True,
                      fit_offset: bool = True, step: float = 1.0, height_step: float = 0.04,
                      offset_step: float = 0.02, max_offset: float = 0.1, sweeps: int = 5) -> tuple[BodyModel, float]:
    """The body surface's shape (:mod:`vimocap.body.surface`) maximising the mean silhouette IoU
    over frames and cameras: a pattern search from the mean shape at ``height_m`` (metres), per
    sweep the height (times ``1 -+ height_step`` as long as that gains, where ``fit_height``), the
    surface's offset along its normals (``-+ offset_step`` metres within ``[0, max_offset]``, where ``fit_offset``: loose
    clothing) and then each shape coefficient in turn (``-+ step`` standard deviations of the
    persons' spread) moved where that raises the IoU, the steps halved after each sweep. poses: (T, D) the frames' poses (joint
    angles carry over between skeletons of the humanoid's topology). Returns (the skeleton and
    surface of the shape, :func:`~vimocap.body.surface.surface_model`, with its
    ``surface_shape``; its mean IoU)."""
    poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    if len(observations) != poses.shape[0]:
        raise ValueError(f"observations: expected {poses.shape[0]} (one per pose), got {len(observations)}")
    space = load_shape_space() if space is None else space
    masks = np.stack([o.masks for o in observations])
    cache: dict = {}

    def score(c_, h_, o_) -> float:
        key = (tuple(np.round(c_, 9)), round(h_, 9), round(o_, 9))
        if key not in cache:
            m = surface_model(space, c_, h_, template, offset_m=o_)
            cache[key] = float(surface_silhouette_iou(m, cameras, poses, masks, space).mean())
        return cache[key]

    c = np.zeros(space.n_components)
    h = float(height_m)
    o = 0.0
    best = score(c, h, o)
    for _ in range(int(sweeps)):
        if fit_height:
            for f in (1.0 - height_step, 1.0 + height_step):
                # on along the height while that gains: a height far from the start would
                # otherwise be reached only after the offset has filled out the smaller body
                while score(c, h * f, o) > best:
                    h, best = h * f, score(c, h * f, o)
        if fit_offset:
            for d in (-offset_step, offset_step):
                if 0.0 <= o + d <= max_offset and score(c, h, o + d) > best:
                    o, best = o + d, score(c, h, o + d)
        for k in range(space.n_components):
            for d in (-step, step):
                t = c.copy()
                t[k] += d
                if score(t, h, o) > best:
                    c, best = t, score(t, h, o)
        step, height_step, offset_step = step / 2, height_step / 2, offset_step / 2
    return surface_model(space, c, h, template, offset_m=o), best
