"""Retargeting any human BVH (CMU, Mixamo, Blender rigs) onto a body model through a name map.

Name map (:data:`HUMAN_BVH_NAMES`): for each segment of the default humanoid, the BVH joint names
tried, compared case-insensitively after dropping a namespace prefix (``mixamorig:LeftArm`` ->
``LeftArm``). ``{L}`` stands for ``Left``/``L``/``L_``/``l_`` and the suffix forms ``.L``/``_L``/
``.l``/``_l`` (``R`` likewise). The model's pelvis is the file's ``Hips``/``Pelvis``/``hips``
joint, else its ROOT; its chest is the nearest common ancestor of the two upper arms (CMU
``Spine1``, Mixamo ``Spine2``, Rigify ``spine.003``), so the spine joints in between are folded
into it. A file lacking a joint raises ValueError naming the segments and the names tried.

Method, per frame: each mapped BVH joint's world rotation from its rest orientation, ``C_b``
(BVH rest frames are the file's axes), is brought into the model's world by the file's facing
frame ``M`` and composed with a rest correction: ``C_k = M C_b M^T A_k``. ``A_k`` is the shortest
rotation taking the model's zero-pose bone direction of the long bones (thighs, shanks, upper
arms, forearms) onto the file's rest direction (a T-pose or A-pose file moves the model's
hanging arms there); it is the identity for the pelvis, chest, head and feet, whose rest the
file is taken to share (standing upright, feet flat). Joint rotations ``C_parent^T C_k`` are
decomposed onto the model's axes (:func:`vimocap.body.joint_angles.poses_from_joint_rotations`;
hinges take their axis' component).

Frames: ``M``'s rows are the file's forward, left and up directions at rest: up from the pelvis to
the head, snapped to the nearest file axis (``up="auto"``; a file Y-up by the BVH convention or
Z-up as Blender and some CMU conversions write) or given (``up="y"``/``"z"``, checked against the
skeleton with a warning); left from the right to the left thigh; forward = left x up (the model
faces +x, left +y, up +z). Root: the pelvis joint's position, ``s M p``, with ``s`` the model's leg
length over the file's (so file units need not be known; logged).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping

import numpy as np

from vimocap._validate import check_choice
from vimocap.body.bvh import BvhMotion, bvh_local_rotations
from vimocap.body.joint_angles import poses_from_joint_rotations
from vimocap.body.model import BodyModel
from vimocap.body.trajectory import PoseTrajectory

logger = logging.getLogger(__name__)

__all__ = ["HUMAN_BVH_NAMES", "UP_AXES", "bvh_name_key", "match_human_bvh", "retarget_bvh", "bvh_facing_frame"]

UP_AXES = ("auto", "y", "z")
_LEFT = ("Left", "L", "L_", "l_", "left_")
_LSUFFIX = (".L", "_L", ".l", "_l", "_left")


def _sided(stems: tuple[str, ...], side: str) -> tuple[str, ...]:
    pre = _LEFT if side == "l" else tuple(p.replace("L", "R").replace("l", "r").replace("eft", "ight")
                                          for p in _LEFT)
    suf = _LSUFFIX if side == "l" else tuple(s.replace("L", "R").replace("l", "r").replace("eft", "ight")
                                             for s in _LSUFFIX)
    return tuple(p + s for s in stems for p in pre) + tuple(s[0].lower() + s[1:] + x for s in stems for x in suf)


_LIMBS = {
    "thigh": ("UpLeg", "Thigh", "UpperLeg", "Hip"),
    "shank": ("Leg", "Shin", "LowerLeg", "Knee", "Calf"),
    "foot": ("Foot", "Ankle"),
    "upper_arm": ("Arm", "UpperArm", "Upper_Arm", "Shoulder"),
    "forearm": ("ForeArm", "LowerArm", "Elbow", "Forearm"),
}

#: Model segment -> BVH joint names tried, in order (case-insensitive, namespace dropped). The
#: chest is found from the upper arms (see the module docstring), the pelvis falls back to ROOT.
HUMAN_BVH_NAMES: dict[str, tuple[str, ...]] = {
    "pelvis": ("Hips", "Pelvis", "hip", "root"),
    "head": ("Head", "spine.006"),
    **{f"{side}_{seg}": _sided(stems, side) for side in ("r", "l") for seg, stems in _LIMBS.items()},
}
# CMU's "LeftShoulder" is the clavicle, Rigify's "shoulder.L" too: an upper arm is looked for
# by the arm names first, and "Shoulder" only where the file has no arm joint
_LONG_BONES = ("thigh", "shank", "upper_arm", "forearm")


def bvh_name_key(name: str) -> str:
    """A BVH joint name as the name map compares it: namespace (``prefix:``) dropped, lower case."""
    return name.rsplit(":", 1)[-1].strip().lower()


def match_human_bvh(bvh: BvhMotion, model: BodyModel,
                    names: Mapping[str, tuple[str, ...]] = HUMAN_BVH_NAMES) -> list[int]:
    """For each model segment, the index of the BVH joint that drives it (see the module docstring).

    Raises ValueError naming every segment with no joint and the names tried for it.
    """
    by_key: dict[str, int] = {}
    for i, j in enumerate(bvh.joints):
        by_key.setdefault(bvh_name_key(j.name), i)
    out: dict[str, int] = {}
    missing: list[str] = []
    for seg in model.segment_names:
        if seg == "chest":
            continue
        tried = names.get(seg, (seg,))
        hit = next((by_key[bvh_name_key(n)] for n in tried if bvh_name_key(n) in by_key), None)
        if hit is None and seg == model.segment_names[0]:
            hit = 0
        if hit is None:
            missing.append(f"{seg} (tried {', '.join(tried[:6])}{', ...' if len(tried) > 6 else ''})")
        else:
            out[seg] = hit
    if "chest" in model.segment_names:
        r_arm, l_arm = out.get("r_upper_arm"), out.get("l_upper_arm")
        if r_arm is None or l_arm is None:
            missing.append("chest (the common ancestor of both upper arms)")
        else:
            out["chest"] = _common_ancestor(bvh, r_arm, l_arm)
    if missing:
        raise ValueError(f"bvh: {bvh.source}: cannot retarget onto model {model.name!r}: the file lacks joints for "
                         f"{'; '.join(missing)}. BVH joints: {', '.join(bvh.joint_names)}")
    match = [out[s] for s in model.segment_names]
    for k, b in enumerate(match):
        p = int(model.parent_index[k])
        if p >= 0 and not _is_ancestor(bvh, match[p], b):
            raise ValueError(f"bvh: {bvh.source}: joint {bvh.joints[b].name!r} (model {model.segment_names[k]!r}) "
                             f"is not below {bvh.joints[match[p]].name!r} (model {model.segment_names[p]!r})")
    return match


def _ancestors(bvh: BvhMotion, i: int) -> list[int]:
    out = [i]
    while bvh.joints[out[-1]].parent >= 0:
        out.append(bvh.joints[out[-1]].parent)
    return out


def _is_ancestor(bvh: BvhMotion, a: int, b: int) -> bool:
    return a in _ancestors(bvh, b)[1:]


def _common_ancestor(bvh: BvhMotion, a: int, b: int) -> int:
    mine = _ancestors(bvh, a)[1:]
    theirs = set(_ancestors(bvh, b)[1:])
    return next(i for i in mine if i in theirs)


def _world(bvh: BvhMotion) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World rotations (T, J, 3, 3), positions (T, J, 3) and rest positions (J, 3), file frame and units."""
    L = bvh_local_rotations(bvh)
    T, J = L.shape[:2]
    R = np.empty_like(L)
    p = np.empty((T, J, 3))
    rest = np.empty((J, 3))
    root = bvh.joints[0]
    p_root = np.broadcast_to(root.offset, (T, 3)).copy()
    for c, name in zip(bvh.channel_columns(0), root.channels):
        if name.endswith("position"):
            p_root[:, "XYZ".index(name[0])] += bvh.values[:, c]
    for k, j in enumerate(bvh.joints):
        if j.parent < 0:
            R[:, k], p[:, k], rest[k] = L[:, k], p_root, j.offset
        else:
            R[:, k] = R[:, j.parent] @ L[:, k]
            p[:, k] = p[:, j.parent] + R[:, j.parent] @ j.offset
            rest[k] = rest[j.parent] + j.offset
    return R, p, rest


def bvh_facing_frame(bvh: BvhMotion, match: list[int], model: BodyModel, up: str = "auto") -> np.ndarray:
    """The rotation ``M`` (3, 3) from the file's axes to the model's (forward +x, left +y, up +z),
    from the rest skeleton (see the module docstring). up: ``"auto"``, ``"y"`` or ``"z"``."""
    check_choice(up, "up", UP_AXES)
    _, _, rest = _world(bvh)
    seg = {s: match[k] for k, s in enumerate(model.segment_names)}
    up_raw = rest[seg["head"]] - rest[seg["pelvis"]]
    axis = int(np.argmax(np.abs(up_raw)))
    detected = "xyz"[axis]
    if up == "auto":
        if detected == "x":
            raise ValueError(f"bvh: {bvh.source}: the rest skeleton's pelvis-to-head direction "
                             f"{up_raw.round(3).tolist()} "
                             "is along the file's x axis: not an upright rest pose; pass up='y' or 'z'")
        logger.info("%s: up axis %s%s detected from the rest skeleton", bvh.source,
                    "+" if up_raw[axis] > 0 else "-", detected)
        u = np.zeros(3)
        u[axis] = np.sign(up_raw[axis])
    else:
        u = np.zeros(3)
        u["xyz".index(up)] = 1.0
        if detected != up or up_raw[axis] < 0:
            logger.warning("%s: up=%r given, but the rest skeleton's pelvis-to-head direction is %s",
                           bvh.source, up, up_raw.round(3).tolist())
    left = rest[seg["l_thigh"]] - rest[seg["r_thigh"]]
    left = left - (left @ u) * u
    n = float(np.linalg.norm(left))
    if n < 1e-9:
        raise ValueError(f"bvh: {bvh.source}: the two thighs are at the same place at rest: cannot tell left "
                         "from right")
    left /= n
    forward = np.cross(left, u)
    return np.stack([forward, left, u])


def _shortest_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation by the smallest angle taking unit vector ``a`` onto unit vector ``b``."""
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -1 + 1e-9:  # opposite: any perpendicular axis, the one nearest the model's x
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else v


def _bone_direction_bvh(bvh: BvhMotion, rest: np.ndarray, b: int, child: int | None) -> np.ndarray:
    if child is not None:
        return _unit(rest[child] - rest[b])
    kids = [i for i, j in enumerate(bvh.joints) if j.parent == b]
    if kids:
        return _unit(bvh.joints[kids[0]].offset)
    if len(bvh.joints[b].end_sites):
        return _unit(bvh.joints[b].end_sites[0])
    return np.zeros(3)


def retarget_bvh(bvh: BvhMotion, model: BodyModel, *, up: str = "auto", continuous: bool = True,
                 names: Mapping[str, tuple[str, ...]] = HUMAN_BVH_NAMES) -> PoseTrajectory:
    """The pose trajectory of ``model`` (the default humanoid's segment names) that a human BVH
    motion drives (see the module docstring). Times from 0 at the file's frame time; radians,
    metres, Z up. Raises ValueError naming the joints the file lacks."""
    match = match_human_bvh(bvh, model, names)
    M = bvh_facing_frame(bvh, match, model, up)
    Rw, pw, rest = _world(bvh)
    seg_index = {s: k for k, s in enumerate(model.segment_names)}
    A = np.broadcast_to(np.eye(3), (model.n_segments, 3, 3)).copy()
    for k, s in enumerate(model.segment_names):
        if s.split("_", 1)[-1] not in _LONG_BONES:
            continue
        child = next((c for c in range(model.n_segments) if model.parent_index[c] == k), None)
        if child is not None:
            d_model = _unit(model.segments[child].offset)
        else:  # a forearm: straight on from the upper arm at the zero pose
            d_model = _unit(model.segments[k].offset)
        d_file = _unit(M @ _bone_direction_bvh(bvh, rest, match[k], match[child] if child is not None else None))
        if np.linalg.norm(d_model) > 0 and np.linalg.norm(d_file) > 0:
            A[k] = _shortest_rotation(d_model, d_file)
    C = M @ Rw[:, match] @ M.T @ A  # (T, S, 3, 3)
    R_J = C.copy()
    for k in range(1, model.n_segments):
        R_J[:, k] = np.swapaxes(C[:, int(model.parent_index[k])], -1, -2) @ C[:, k]

    leg_model = float(np.linalg.norm(model.segments[seg_index["l_shank"]].offset)
                      + np.linalg.norm(model.segments[seg_index["l_foot"]].offset))
    leg_file = float(np.linalg.norm(rest[match[seg_index["l_shank"]]] - rest[match[seg_index["l_thigh"]]])
                     + np.linalg.norm(rest[match[seg_index["l_foot"]]] - rest[match[seg_index["l_shank"]]]))
    if not leg_file > 0:
        raise ValueError(f"bvh: {bvh.source}: the left leg has zero length at rest")
    scale = leg_model / leg_file
    logger.warning("%s: retargeted onto %s: root positions scaled by %.6g (leg %.4g file units -> %.4g m)",
                   bvh.source, model.name, scale, leg_file, leg_model)
    root = scale * (pw[:, match[0]] @ M.T)
    poses = poses_from_joint_rotations(model, R_J, root, continuous=continuous)
    times = np.arange(bvh.n_frames) * bvh.frame_time
    return PoseTrajectory(poses, times, model.dof_names, False, bvh.source)
