"""Scoring a trajectory against the *mesh rig's* joints of a ``--body human`` session (issue #20).

The tracker's skeleton and the rendered MakeHuman body define their joints differently (see
``docs/synth-human.md``), so beside each MPJPE this module gives

- the **floor**: the source clip's own skeleton joints (``joints_ref`` of ``truth.npz``, what the
  body was posed by) scored the same way against the mesh joints -- the error that the
  joint-definition difference alone sets;
- the **scaled floor**: the same clip skeleton scaled uniformly to the rendered person's size
  (one scale per session, :func:`fit_floor_scale`, applied by :func:`scale_skeleton`): the clip
  skeleton has one size, so for a person taller or shorter than it the unscaled floor also
  holds the size difference, which a tracker that fits the subject's size does not make;
- the **offset-free MPJPE**: the MPJPE after each joint's constant offset (its mean error over the
  frames, expressed in a per-frame body heading frame) is removed -- what remains is the error
  that varies over time;
- the lower-limb flexion angles (hip, knee, ankle, both sides) computed from joint *positions*
  with one definition for every body (:func:`lower_limb_flexion_rad`), so a tracker, a peer and
  the mesh rig are compared on the same footing.

All positions are metres in the world ``W`` (Z up); errors are millimetres or degrees.
"""

from __future__ import annotations

import numpy as np

from vimocap._validate import check_vectors
from vimocap.evaluate.metrics import _check_joints, mpjpe_mm, pa_mpjpe_mm

__all__ = [
    "FLEXION_NAMES",
    "LIMB_JOINTS",
    "angle_rmse_deg",
    "fit_floor_scale",
    "heading_frames",
    "load_mesh_truth",
    "lower_limb_flexion_rad",
    "offset_free_mpjpe_mm",
    "remove_constant_offsets",
    "root_relative",
    "scale_skeleton",
    "score_against_mesh",
    "score_result_against_mesh",
    "score_tracker_joints",
]

#: The angles of :func:`lower_limb_flexion_rad`, in its column order.
FLEXION_NAMES = ("r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle")


def _idx(names, name):
    try:
        return list(names).index(name)
    except ValueError:
        return None


def heading_frames(joints, names) -> np.ndarray:
    """(T, 3, 3) ``R_WH``: per frame the body heading frame (x forward, y left, z = world up) from
    the hips: y along ``r_hip -> l_hip`` projected on the floor. joints (T, J, 3) m in ``W``;
    names: J joint names containing ``l_hip`` and ``r_hip``."""
    joints = check_vectors(joints, "joints")
    il, ir = _idx(names, "l_hip"), _idx(names, "r_hip")
    if joints.ndim != 3 or il is None or ir is None:
        raise ValueError(f"joints, names: expected (T, J, 3) with l_hip and r_hip, got {joints.shape}, {list(names)}")
    y = joints[:, il] - joints[:, ir]
    y[:, 2] = 0.0
    n = np.linalg.norm(y, axis=-1, keepdims=True)
    y = np.where(n > 1e-9, y / np.where(n > 1e-9, n, 1.0), np.array([0.0, 1.0, 0.0]))
    z = np.broadcast_to(np.array([0.0, 0.0, 1.0]), y.shape)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1)


def remove_constant_offsets(pred, truth, frames=None) -> np.ndarray:
    """``pred`` (T, J, 3) with each joint's mean error over the frames removed.

    frames: optional (T, 3, 3) ``R_WF``; the offset is then constant in ``F`` (a body-fixed
    definition difference turns with the body): ``e_F = R_WF^T (pred - truth)``, its mean over T
    per joint is subtracted in ``F`` and mapped back. NaN frames are ignored in the mean."""
    pred, truth = _check_joints(pred, truth)
    if pred.ndim != 3:
        raise ValueError(f"pred: expected (T, J, 3), got {pred.shape}")
    e = pred - truth
    if frames is None:
        return pred - np.nanmean(e, axis=0, keepdims=True)
    R = np.asarray(frames, dtype=np.float64)
    if R.shape != (pred.shape[0], 3, 3):
        raise ValueError(f"frames: expected shape ({pred.shape[0]}, 3, 3), got {R.shape}")
    e_F = np.einsum("tba,tjb->tja", R, e)
    mean_F = np.nanmean(e_F, axis=0)
    return pred - np.einsum("tab,jb->tja", R, mean_F)


def offset_free_mpjpe_mm(pred, truth, frames=None) -> np.ndarray:
    """(T,) MPJPE (mm) after :func:`remove_constant_offsets`."""
    return mpjpe_mm(remove_constant_offsets(pred, truth, frames), truth)


def _signed_angle(a, b, axis):
    """Angle (rad) from a to b about ``axis`` (all (T, 3); axis unit)."""
    return np.arctan2(np.einsum("ti,ti->t", np.cross(a, b), axis), np.einsum("ti,ti->t", a, b))


def lower_limb_flexion_rad(joints, names) -> np.ndarray:
    """(T, 6) flexion angles, rad, in :data:`FLEXION_NAMES` order, from joint positions (T, J, 3).

    Sagittal plane per frame: lateral axis ``y`` = ``r_hip -> l_hip``, up = hip midpoint ->
    shoulder midpoint made orthogonal to ``y``, forward = ``y x up``. Each segment is projected on
    that plane; angles are signed (hip and knee flexion, ankle dorsiflexion positive):

    - hip: angle of the thigh (hip -> knee) from straight down (-up), about ``-y`` (flexion +);
    - knee: angle from the thigh's to the shank's (knee -> ankle) direction, about ``y`` (flexion +);
    - ankle: angle from the shank-perpendicular forward direction to the foot (heel -> toe), about
      ``-y`` (dorsiflexion +).

    A column whose joints are missing from ``names`` is NaN. Needs l/r_hip and l/r_shoulder."""
    joints = check_vectors(joints, "joints")
    if joints.ndim != 3:
        raise ValueError(f"joints: expected (T, J, 3), got {joints.shape}")
    names = list(names)
    need = ("l_hip", "r_hip", "l_shoulder", "r_shoulder")
    if any(n not in names for n in need):
        raise ValueError(f"names: need {need}, got {names}")
    J = {n: joints[:, i] for i, n in enumerate(names)}
    y = J["l_hip"] - J["r_hip"]
    y = y / np.linalg.norm(y, axis=-1, keepdims=True)
    up = 0.5 * (J["l_shoulder"] + J["r_shoulder"]) - 0.5 * (J["l_hip"] + J["r_hip"])
    up = up - np.einsum("ti,ti->t", up, y)[:, None] * y
    up = up / np.linalg.norm(up, axis=-1, keepdims=True)

    def proj(v):
        return v - np.einsum("ti,ti->t", v, y)[:, None] * y

    T = joints.shape[0]
    out = np.full((T, 6), np.nan)
    for s, side in enumerate(("r", "l")):
        hip, knee, ankle = (J.get(f"{side}_{k}") for k in ("hip", "knee", "ankle"))
        toe, heel = J.get(f"{side}_toe"), J.get(f"{side}_heel")
        if knee is not None:
            thigh = proj(knee - hip)
            out[:, 3 * s] = _signed_angle(-up, thigh, -y)
            if ankle is not None:
                shank = proj(ankle - knee)
                out[:, 3 * s + 1] = _signed_angle(thigh, shank, y)
                if toe is not None and heel is not None:
                    # the foot's neutral direction: the shank turned 90 deg forward (about -y)
                    neutral = np.cross(shank, y)
                    out[:, 3 * s + 2] = _signed_angle(neutral, proj(toe - heel), -y)
    return out


def angle_rmse_deg(pred, truth) -> np.ndarray:
    """(K,) RMS over frames of the wrapped difference of two (T, K) angle arrays (rad), degrees;
    NaN frames ignored (an all-NaN column gives NaN)."""
    pred = np.asarray(pred, dtype=np.float64)
    truth = np.asarray(truth, dtype=np.float64)
    if pred.shape != truth.shape or pred.ndim != 2:
        raise ValueError(f"pred, truth: expected equal (T, K) shapes, got {pred.shape} and {truth.shape}")
    d = np.angle(np.exp(1j * (pred - truth)))
    ok = np.isfinite(d)
    n = ok.sum(axis=0)
    s = np.where(ok, d * d, 0.0).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.rad2deg(np.sqrt(np.where(n > 0, s / np.maximum(n, 1), np.nan)))


def root_relative(joints, names) -> np.ndarray:
    """(T, J, 3) joints minus the per-frame hip midpoint (for peers without a global position)."""
    joints = check_vectors(joints, "joints")
    il, ir = _idx(names, "l_hip"), _idx(names, "r_hip")
    if joints.ndim != 3 or il is None or ir is None:
        raise ValueError(f"joints, names: expected (T, J, 3) with l_hip and r_hip, got {joints.shape}")
    return joints - 0.5 * (joints[:, il] + joints[:, ir])[:, None]


def _check_named(joints, names, what: str, names_what: str) -> tuple[np.ndarray, list[str]]:
    """(T, J, 3) finite joints and their J names, with l_hip and r_hip among them."""
    joints = check_vectors(joints, what)
    names = [str(n) for n in names]
    if joints.ndim != 3 or joints.shape[1] != len(names):
        raise ValueError(f"{what}: expected (T, {len(names)}, 3) for its {len(names)} names, got {joints.shape}")
    if "l_hip" not in names or "r_hip" not in names:
        raise ValueError(f"{names_what}: expected l_hip and r_hip among them, got {names}")
    return joints, names


def fit_floor_scale(clip, clip_names, mesh, mesh_names) -> float:
    """The rendered person's size relative to the clip skeleton: one scale ``s`` for the session.

    clip (T, J, 3), mesh (T, M, 3): the clip skeleton's and the mesh rig's joints at the same T
    frames, m in ``W``; clip_names / mesh_names their names in the *mesh* naming, both with
    ``l_hip`` and ``r_hip``. With ``c'_tj`` and ``m'_tj`` each body's joints relative to its own
    hip midpoint in frame t (:func:`root_relative`), over every frame and every joint the two
    share, ``s`` is the least-squares scale

        s = argmin_s sum_tj |m'_tj - s c'_tj|^2 = sum_tj <m'_tj, c'_tj> / sum_tj |c'_tj|^2.

    Both bodies are in the same pose in the same world axes (the mesh was posed by the clip), so
    no rotation is fitted; taking each body about its own hip midpoint leaves out where the body
    is (the retargeting's vertical shift onto the floor), so ``s`` measures size alone. The
    joint-definition differences (e.g. the shoulders 5-7 cm apart, ``docs/synth-human.md``)
    enter the fit as they enter the floor: ``s`` is the scale that makes the clip skeleton
    nearest the mesh joints, not the ratio of the standing heights."""
    clip, clip_names = _check_named(clip, clip_names, "clip", "clip_names")
    mesh, mesh_names = _check_named(mesh, mesh_names, "mesh", "mesh_names")
    if clip.shape[0] != mesh.shape[0]:
        raise ValueError(f"clip, mesh: expected the same frames, got {clip.shape[0]} and {mesh.shape[0]}")
    common = [n for n in mesh_names if n in clip_names]
    c = root_relative(clip, clip_names)[:, [clip_names.index(n) for n in common]]
    m = root_relative(mesh, mesh_names)[:, [mesh_names.index(n) for n in common]]
    den = float(np.sum(c * c))
    if len(common) < 3 or den < 1e-12:
        raise ValueError(f"clip: no size to scale (joints in common with the mesh: {common})")
    s = float(np.sum(m * c)) / den
    if not s > 0.0:
        raise ValueError(f"clip, mesh: the least-squares scale is {s:g}, not positive (not the same pose?)")
    return s


def scale_skeleton(joints, names, scale: float) -> np.ndarray:
    """(T, J, 3) ``joints`` (m in ``W``, names with ``l_hip`` and ``r_hip``) scaled by ``scale`` per
    frame about ``g_t``, the point on the floor (z = 0) under the hip midpoint ``h_t``:
    ``p' = g_t + scale (p - g_t)`` with ``g_t = (h_t,x, h_t,y, 0)``.

    The centre moves with the body, so the scaling changes the body's size and not its path: the
    hips keep their horizontal track and their height becomes ``scale`` times theirs, as the
    retargeting places the rendered person (its hip midpoint on the clip's, the height scaled by
    the ratio of the hip heights; ``vimocap.synth.retarget``) -- a taller body stands on the same
    floor. Scaling about the hip midpoint itself would leave the hips at the clip's height and put
    the feet ``(scale - 1)`` times the hip height under the floor, an error of the scaling and
    no joint-definition difference; a fixed centre (the world origin) would scale the walked path
    as well."""
    joints, names = _check_named(joints, names, "joints", "names")
    scale = float(scale)
    if not (np.isfinite(scale) and scale > 0.0):
        raise ValueError(f"scale: expected a finite positive number, got {scale}")
    g = 0.5 * (joints[:, names.index("l_hip")] + joints[:, names.index("r_hip")])
    g[:, 2] = 0.0
    return g[:, None] + scale * (joints - g[:, None])


def _num(x):
    x = float(x)
    return x if np.isfinite(x) else None


#: The twelve limb joints every peer has (COCO-17's body landmarks), mesh names.
LIMB_JOINTS = ("r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle",
               "r_shoulder", "r_elbow", "r_wrist", "l_shoulder", "l_elbow", "l_wrist")


def score_against_mesh(pred, pred_names, mesh, mesh_names, *, floor=None, floor_names=None, floor_scale=None,
                       root_rel: bool = False, joints=None) -> dict:
    """Scores of ``pred`` (T, J, 3) against the mesh joints ``mesh`` (T, M, 3), both in ``W``, m.

    A frame where a common joint of ``pred`` is NaN is left out (``frames_scored`` counts the
    others); the flexion angles use the frames where their joints are finite.
    pred_names / mesh_names / floor_names: the joint names of each array in the *mesh* naming
    (map tracker names through ``MESH_TO_TRACKER_JOINTS`` first); the common joints are scored.
    floor: the clip skeleton's joints (T, F, 3) scored the same way (the floor). floor_scale
    (needs ``floor``): a scale ``s`` > 0, or ``"fit"`` for :func:`fit_floor_scale` of ``floor``
    and ``mesh`` over the given frames and all the joints they share; the floor scaled by
    :func:`scale_skeleton` is then scored as well (the scaled floor) and ``s`` reported as
    ``floor_scale``. root_rel: compare after :func:`root_relative`. joints: score only these
    (mesh names, e.g. :data:`LIMB_JOINTS`) of the common ones. Returns a JSON-ready dict:
    ``joints`` (the common ones), ``mpjpe_mm`` (mean over frames), ``mpjpe_mm_max``,
    ``frames_over_150mm``, ``pa_mpjpe_mm``, ``offset_free_mpjpe_mm`` (offsets constant in the
    hips' heading frame), per-joint errors, ``flexion_rmse_deg`` per angle and their mean, and
    each with a ``floor_`` twin and (with floor_scale) a ``scaled_floor_`` twin."""
    pred = check_vectors(pred, "pred", finite=False)  # NaN: a joint not seen in that frame (triangulation)
    mesh = check_vectors(mesh, "mesh")
    if pred.ndim != 3 or mesh.ndim != 3 or pred.shape[0] != mesh.shape[0]:
        raise ValueError(f"pred, mesh: expected (T, J, 3) and (T, M, 3) with equal T, got {pred.shape}, {mesh.shape}")
    pred_names, mesh_names = list(pred_names), list(mesh_names)
    if len(pred_names) != pred.shape[1] or len(mesh_names) != mesh.shape[1]:
        raise ValueError(f"pred_names, mesh_names: expected {pred.shape[1]} and {mesh.shape[1]} names, got "
                         f"{len(pred_names)} and {len(mesh_names)}")
    sets = [set(pred_names)]
    if floor is not None:
        floor = check_vectors(floor, "floor")
        floor_names = list(floor_names)
        if floor.ndim != 3 or floor.shape[0] != mesh.shape[0] or floor.shape[1] != len(floor_names):
            raise ValueError(f"floor: expected ({mesh.shape[0]}, {len(floor_names)}, 3) (mesh's frames, one joint per "
                             f"floor_names), got {floor.shape}")
        sets.append(set(floor_names))
    elif floor_scale is not None:
        raise ValueError("floor_scale: needs floor (the clip skeleton's joints)")
    common = [n for n in mesh_names if all(n in s for s in sets) and (joints is None or n in joints)]
    if len(common) < 4 or "l_hip" not in common or "r_hip" not in common:
        raise ValueError(f"pred_names: too few joints in common with the mesh (need >= 4 with the hips), got {common}")
    truth = mesh[:, [mesh_names.index(n) for n in common]]
    frames = heading_frames(truth, common)
    out: dict = {"joints": common, "root_relative": root_rel}
    rows = [("", pred, pred_names)] + ([("floor_", floor, floor_names)] if floor is not None else [])
    if floor_scale is not None:
        if isinstance(floor_scale, str):
            if floor_scale != "fit":
                raise ValueError(f"floor_scale: expected a number or 'fit', got {floor_scale!r}")
            floor_scale = fit_floor_scale(floor, floor_names, mesh, mesh_names)
        out["floor_scale"] = float(floor_scale)
        rows.append(("scaled_floor_", scale_skeleton(floor, floor_names, floor_scale), floor_names))
    t_ang = lower_limb_flexion_rad(mesh, mesh_names)
    tr = root_relative(truth, common) if root_rel else truth
    for prefix, arr, names in rows:
        p = arr[:, [names.index(n) for n in common]]
        ok = np.isfinite(p).all(axis=(1, 2))  # frames with every common joint
        if not ok.any():
            raise ValueError(f"pred: no frame has all of {common}")
        p, t_ok = p[ok], tr[ok]
        if root_rel:
            p = root_relative(p, common)
        m = mpjpe_mm(p, t_ok)
        err = 1000.0 * np.linalg.norm(p - t_ok, axis=-1)
        out[f"{prefix}frames_scored"] = int(ok.sum())
        out[f"{prefix}mpjpe_mm"] = _num(m.mean())
        out[f"{prefix}mpjpe_mm_max"] = _num(m.max())
        out[f"{prefix}frames_over_150mm"] = int(np.sum(m > 150.0))
        out[f"{prefix}pa_mpjpe_mm"] = _num(pa_mpjpe_mm(p, t_ok).mean())
        out[f"{prefix}offset_free_mpjpe_mm"] = _num(offset_free_mpjpe_mm(p, t_ok, frames[ok]).mean())
        out[f"{prefix}joint_error_mm"] = {n: _num(err[:, j].mean()) for j, n in enumerate(common)}
        if {"l_shoulder", "r_shoulder"} <= set(names):
            sel = [i for i, n in enumerate(names)
                   if n in ("l_hip", "r_hip", "l_shoulder", "r_shoulder") or n.endswith(("knee", "ankle", "toe", "heel"))]
            full = np.isfinite(arr[:, sel]).all(axis=(1, 2))
            ang = np.full((arr.shape[0], len(FLEXION_NAMES)), np.nan)
            if full.any():
                ang[full] = lower_limb_flexion_rad(arr[full][:, sel], [names[i] for i in sel])
            rm = angle_rmse_deg(ang, t_ang)
            out[f"{prefix}flexion_rmse_deg"] = {k: _num(v) for k, v in zip(FLEXION_NAMES, rm)}
            out[f"{prefix}flexion_rmse_deg_mean"] = _num(np.nanmean(rm)) if np.isfinite(rm).any() else None
    return out


def load_mesh_truth(session_folder) -> dict:
    """The mesh-rig ground truth of a ``--body human`` session (``ground_truth/truth.npz``):
    ``mesh`` (N, M, 3) ``mesh_joints_ref``, ``mesh_names`` (M,), ``clip`` (N, J, 3) the clip
    skeleton's ``joints_ref``, ``clip_names`` (J,) and ``tracker_to_mesh`` (tracker joint -> mesh
    joint, from ``mesh_to_tracker_*``). Positions in ``W``, m, at the reference camera's frames."""
    from vimocap.session.io import load_session

    session = load_session(session_folder, check_calibration=False)
    if session.ground_truth is None:
        raise ValueError(f"session_folder: {session_folder} has no [ground_truth]")
    with np.load(session.path(session.ground_truth.arrays), allow_pickle=False) as z:
        if "mesh_joints_ref" not in z:
            raise ValueError(f"session_folder: {session_folder} has no mesh-rig truth (not a --body human session)")
        pairs = dict(zip((str(n) for n in z["mesh_to_tracker_joint"]), (str(n) for n in z["mesh_to_tracker_mesh"])))
        return {"mesh": np.array(z["mesh_joints_ref"]), "mesh_names": [str(n) for n in z["mesh_joint_names"]],
                "clip": np.array(z["joints_ref"]), "clip_names": [str(n) for n in z["joint_names"]],
                "tracker_to_mesh": pairs}


def score_tracker_joints(joints, tracker_names, truth: dict, frame_index, *, root_rel: bool = False,
                         subset=None, scaled_floor: bool = True) -> dict:
    """:func:`score_against_mesh` of tracker-named joints (T, J, 3) at reference frames
    ``frame_index`` (T,) against :func:`load_mesh_truth`'s ``truth``, with the clip skeleton's
    joints as the floor (both renamed through ``tracker_to_mesh``; unmapped joints dropped);
    subset: score only these mesh joints. scaled_floor: also the scaled floor, its scale
    :func:`fit_floor_scale` over *every* frame of ``truth`` and every mapped clip joint -- one
    number per session, the same whatever ``frame_index``, ``subset`` or ``root_rel``."""
    idx = np.asarray(frame_index, dtype=np.int64)
    if idx.ndim != 1 or idx.size == 0 or idx.min() < 0 or idx.max() >= truth["mesh"].shape[0]:
        raise ValueError(f"frame_index: expected (T,) frame numbers in [0, {truth['mesh'].shape[0]}), got {idx}")
    m = truth["tracker_to_mesh"]
    keep = [i for i, n in enumerate(tracker_names) if n in m]
    fkeep = [i for i, n in enumerate(truth["clip_names"]) if n in m]
    fnames = [m[truth["clip_names"][i]] for i in fkeep]
    scale = fit_floor_scale(truth["clip"][:, fkeep], fnames, truth["mesh"], truth["mesh_names"]) if scaled_floor else None
    return score_against_mesh(np.asarray(joints)[:, keep], [m[tracker_names[i]] for i in keep],
                              truth["mesh"][idx], truth["mesh_names"],
                              floor=truth["clip"][idx][:, fkeep], floor_names=fnames, floor_scale=scale,
                              root_rel=root_rel, joints=subset)


def score_result_against_mesh(result, *, root_rel: bool = False, subset=None, scaled_floor: bool = True) -> dict:
    """:func:`score_tracker_joints` of a RESULT folder (or :class:`TrackingResult`) of a ``--body
    human`` session (with the floor and, by default, the scaled floor)."""
    from vimocap.results.format import TrackingResult, load_result

    if not isinstance(result, TrackingResult):
        result = load_result(result)
    a = result.arrays
    truth = load_mesh_truth(result.session_path())
    return score_tracker_joints(a["joints"], [str(n) for n in a["joint_names"]], truth, a["frame_index"],
                                root_rel=root_rel, subset=subset, scaled_floor=scaled_floor)
