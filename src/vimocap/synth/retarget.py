"""Retargeting a clip of the tracker's skeleton (the DeepMimic humanoid) onto the MakeHuman rig.

Per frame, forward kinematics of the clip pose gives each humanoid segment's world rotation
``R_WB_k`` relative to the zero pose (the humanoid's rest: upright, arms hanging, faces +x). Each
mapped MakeHuman bone gets the world rotation (relative to its own rest, the A-pose)

    G_b = R_WB_k @ A_b          (a blended bone: G_b = R_WB_j @ (R_WB_j^T R_WB_k A_b)^f, a slerp)

where the *rest alignment* ``A_b`` (computed once) is the smallest rotation taking the bone's
segment direction in the MakeHuman rest pose onto the same segment's direction in the humanoid's
rest pose (limbs: joint to joint; feet: the heading only, so the soles stay flat); torso, neck
and head have ``A_b = I`` (both rests are upright and face +x). Unmapped bones (fingers, toes,
face, tongue, breasts) follow their parent (``G_b = G_parent``). Bone heads follow the chain
(:func:`vimocap.body.mesh.bone_transforms`), so bone lengths are kept. The root: the midpoint of
the MakeHuman hips (``upperleg01.L/R`` heads) goes to the humanoid's pelvis joint centre (its hip
midpoint), the height scaled by the ratio of the two hip heights, and the whole body is shifted
vertically once per scene so that the median over frames of the lowest foot vertex is on the
floor (as :mod:`vimocap.synth.motion` grounds the capsules).

Joint map (MakeHuman bone -> humanoid segment; see also ``docs/synth-human.md``):

==================================================  ==========================================
MakeHuman bones                                     humanoid segment (rest alignment)
==================================================  ==========================================
root, pelvis.L/R, spine05                           pelvis
spine04, spine03, spine02                           pelvis -> chest, slerp 0.25, 0.5, 0.75
spine01, clavicle.L/R, breast.L/R                   chest
shoulder01.L/R                                      chest -> upper arm (with its A), slerp 0.5
neck01, neck02, neck03                              chest -> head, slerp 0.25, 0.5, 0.75
head (and all face bones)                           head
upperleg01/02.L/R                                   l/r_thigh (hip -> knee)
lowerleg01/02.L/R                                   l/r_shank (knee -> ankle)
foot.L/R (and toes)                                 l/r_foot (heading of ankle -> toe)
upperarm01/02.L/R                                   l/r_upper_arm (shoulder -> elbow)
lowerarm01/02.L/R, wrist.L/R (and fingers)          l/r_forearm (elbow -> hand site)
==================================================  ==========================================

Convention: ``W`` Z-up, metres, radians; ``G`` (..., B, 3, 3) rotations in world axes.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from vimocap.body import BodyModel, forward_kinematics, joint_positions
from vimocap.body.mesh import MeshBody, bone_transforms, skin_vertices

logger = logging.getLogger(__name__)

__all__ = ["standing_rest_pose", "BONE_MAP", "MESH_JOINTS", "MESH_TO_TRACKER_JOINTS", "COCO_FROM_MESH",
           "HumanRetarget", "RetargetedPose", "rotation_between"]

# (MakeHuman bone, humanoid segment, blend-from segment or None, blend fraction, alignment key)
# Alignment keys: None (A = I), a (MakeHuman from-bone, MakeHuman to-bone, humanoid from-joint,
# humanoid to-joint) chain, or "foot" (heading only). "{s}" / "{S}" expand to l/r and L/R.
_SIDED = (
    ("pelvis.{S}", "pelvis", None, 1.0, None),
    ("upperleg01.{S}", "{s}_thigh", None, 1.0, ("upperleg01.{S}", "lowerleg01.{S}", "{s}_hip", "{s}_knee")),
    ("upperleg02.{S}", "{s}_thigh", None, 1.0, ("upperleg01.{S}", "lowerleg01.{S}", "{s}_hip", "{s}_knee")),
    ("lowerleg01.{S}", "{s}_shank", None, 1.0, ("lowerleg01.{S}", "foot.{S}", "{s}_knee", "{s}_ankle")),
    ("lowerleg02.{S}", "{s}_shank", None, 1.0, ("lowerleg01.{S}", "foot.{S}", "{s}_knee", "{s}_ankle")),
    ("foot.{S}", "{s}_foot", None, 1.0, "foot"),
    ("clavicle.{S}", "chest", None, 1.0, None),
    ("breast.{S}", "chest", None, 1.0, None),
    ("shoulder01.{S}", "{s}_upper_arm", "chest", 0.5,
     ("upperarm01.{S}", "lowerarm01.{S}", "{s}_shoulder", "{s}_elbow")),
    ("upperarm01.{S}", "{s}_upper_arm", None, 1.0, ("upperarm01.{S}", "lowerarm01.{S}", "{s}_shoulder", "{s}_elbow")),
    ("upperarm02.{S}", "{s}_upper_arm", None, 1.0, ("upperarm01.{S}", "lowerarm01.{S}", "{s}_shoulder", "{s}_elbow")),
    ("lowerarm01.{S}", "{s}_forearm", None, 1.0, ("lowerarm01.{S}", "wrist.{S}", "{s}_elbow", "{s}_hand")),
    ("lowerarm02.{S}", "{s}_forearm", None, 1.0, ("lowerarm01.{S}", "wrist.{S}", "{s}_elbow", "{s}_hand")),
    ("wrist.{S}", "{s}_forearm", None, 1.0, ("lowerarm01.{S}", "wrist.{S}", "{s}_elbow", "{s}_hand")),
)
_MIDLINE = (
    ("root", "pelvis", None, 1.0, None),
    ("spine05", "pelvis", None, 1.0, None),
    ("spine04", "chest", "pelvis", 0.25, None),
    ("spine03", "chest", "pelvis", 0.5, None),
    ("spine02", "chest", "pelvis", 0.75, None),
    ("spine01", "chest", None, 1.0, None),
    ("neck01", "head", "chest", 0.25, None),
    ("neck02", "head", "chest", 0.5, None),
    ("neck03", "head", "chest", 0.75, None),
    ("head", "head", None, 1.0, None),
)


def _expand(rows):
    out = []
    for s, S in (("l", "L"), ("r", "R")):
        for bone, seg, frm, f, al in rows:
            al2 = al if not isinstance(al, tuple) else tuple(a.format(s=s, S=S) for a in al)
            out.append((bone.format(s=s, S=S), seg.format(s=s, S=S), frm, f, al2))
    return out


#: Mapped MakeHuman bones: (bone, humanoid segment, blend-from segment or None, fraction, alignment).
BONE_MAP: tuple = tuple(_MIDLINE) + tuple(_expand(_SIDED))

#: Mesh-rig joints of the ground truth: name -> ("bone", bone) for a bone head, ("mid", a, b) for
#: the midpoint of two bone heads, or ("vertex", rule) for a body vertex picked in the rest pose:
#: "top" (highest head vertex), "toe_l"/"toe_r" (foremost foot vertex), "heel_l"/"heel_r"
#: (rearmost foot vertex within 3 cm of the floor), "nose" (foremost head vertex within 6 cm below
#: the eyes), "ear_l"/"ear_r" (outermost head vertex within 3 cm of the eyes' height).
MESH_JOINTS: dict = {
    "pelvis": ("mid", "upperleg01.L", "upperleg01.R"),
    "spine": ("bone", "spine02"),
    "neck": ("bone", "neck01"),
    "head": ("bone", "head"),
    "head_top": ("vertex", "top"),
    "r_hip": ("bone", "upperleg01.R"), "r_knee": ("bone", "lowerleg01.R"), "r_ankle": ("bone", "foot.R"),
    "r_toe": ("vertex", "toe_r"), "r_heel": ("vertex", "heel_r"),
    "l_hip": ("bone", "upperleg01.L"), "l_knee": ("bone", "lowerleg01.L"), "l_ankle": ("bone", "foot.L"),
    "l_toe": ("vertex", "toe_l"), "l_heel": ("vertex", "heel_l"),
    "r_shoulder": ("bone", "upperarm01.R"), "r_elbow": ("bone", "lowerarm01.R"), "r_wrist": ("bone", "wrist.R"),
    "l_shoulder": ("bone", "upperarm01.L"), "l_elbow": ("bone", "lowerarm01.L"), "l_wrist": ("bone", "wrist.L"),
    "r_eye": ("bone", "eye.R"), "l_eye": ("bone", "eye.L"),
    "nose": ("vertex", "nose"), "r_ear": ("vertex", "ear_r"), "l_ear": ("vertex", "ear_l"),
}

#: Mesh joint -> the tracker's joint (``model.joint_position_names`` of the default humanoid).
#: ``spine`` (the spine02 head, about the humanoid chest joint's height) and ``neck`` (the base of
#: the neck, a few cm above the humanoid's neck joint, which sits at shoulder height) are
#: approximate correspondences; ``head`` and the eyes have none.
MESH_TO_TRACKER_JOINTS: dict = {
    "pelvis": "root", "spine": "chest", "neck": "neck", "head_top": "head_top",
    "r_hip": "r_hip", "r_knee": "r_knee", "r_ankle": "r_ankle", "r_toe": "r_toe", "r_heel": "r_heel",
    "l_hip": "l_hip", "l_knee": "l_knee", "l_ankle": "l_ankle", "l_toe": "l_toe", "l_heel": "l_heel",
    "r_shoulder": "r_shoulder", "r_elbow": "r_elbow", "r_wrist": "r_hand",
    "l_shoulder": "l_shoulder", "l_elbow": "l_elbow", "l_wrist": "l_hand",
}


#: COCO-17 landmark -> mesh joint (:data:`vimocap.vision.keypoints.COCO_17` order).
COCO_FROM_MESH: dict = {
    "nose": "nose", "left_eye": "l_eye", "right_eye": "r_eye", "left_ear": "l_ear", "right_ear": "r_ear",
    "left_shoulder": "l_shoulder", "right_shoulder": "r_shoulder", "left_elbow": "l_elbow",
    "right_elbow": "r_elbow", "left_wrist": "l_wrist", "right_wrist": "r_wrist", "left_hip": "l_hip",
    "right_hip": "r_hip", "left_knee": "l_knee", "right_knee": "r_knee", "left_ankle": "l_ankle",
    "right_ankle": "r_ankle",
}


def standing_rest_pose(model) -> np.ndarray:
    """(D,) the zero pose lifted so that the humanoid's soles are on the floor (``z = 0``)."""
    from vimocap.body import joint_positions

    x = np.zeros(model.n_dofs)
    jp = joint_positions(model, x[None])[0]
    names = model.joint_position_names
    sole = min(jp[names.index(n)][2] for n in ("l_heel", "l_toe", "r_heel", "r_toe"))
    x[model.joints[0].dofs[2]] = -sole
    return x


def rotation_between(a, b) -> np.ndarray:
    """The smallest rotation (3, 3) taking direction ``a`` (3,) onto direction ``b`` (3,)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if not (na > 1e-12 and nb > 1e-12):
        raise ValueError(f"a, b: expected non-zero directions, got {a.tolist()}, {b.tolist()}")
    a, b = a / na, b / nb
    v = np.cross(a, b)
    s, c = np.linalg.norm(v), float(a @ b)
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        return Rotation.from_rotvec(np.pi * perp / np.linalg.norm(perp)).as_matrix()
    return Rotation.from_rotvec(v / s * np.arctan2(s, c)).as_matrix()


@dataclass(frozen=True, eq=False)
class RetargetedPose:
    """MakeHuman rig poses for N frames: G (N, B, 3, 3) world rotations relative to the rest,
    heads (N, B, 3) posed bone heads (m, ``W``), transforms (N, B, 3, 4) skinning transforms."""

    G: np.ndarray
    heads: np.ndarray
    transforms: np.ndarray


class HumanRetarget:
    """Retargets poses of ``model`` (the default humanoid's topology) onto ``human``'s rig (see
    the module docstring). ``ground_poses`` (M, D): frames over which the floor offset is
    computed once (None: :func:`standing_rest_pose`, soles on the floor)."""

    def __init__(self, model: BodyModel, human: MeshBody, ground_poses: np.ndarray | None = None) -> None:
        if not isinstance(model, BodyModel):
            raise ValueError(f"model: expected a BodyModel, got {type(model).__name__}")
        if not isinstance(human, MeshBody):
            raise ValueError(f"human: expected a MeshBody, got {type(human).__name__}")
        self.model, self.human = model, human
        names = model.joint_position_names
        need = {"root", "l_hip", "l_knee", "l_ankle", "l_shoulder", "l_elbow", "l_hand", "l_toe", "l_heel"}
        missing = sorted(n for n in need | {n.replace("l_", "r_", 1) for n in need} if n not in names)
        if missing:
            raise ValueError(f"model: expected the default humanoid's joints, {model.name!r} lacks {missing}")
        B = len(human.bone_names)
        zero = np.zeros((1, model.n_dofs))
        jp0 = joint_positions(model, zero)[0]
        J = {n: jp0[i] for i, n in enumerate(names)}
        hh = human.bone_head
        self._seg = np.full(B, -1, dtype=np.int64)
        self._from = np.full(B, -1, dtype=np.int64)
        self._frac = np.ones(B)
        self._A = np.tile(np.eye(3), (B, 1, 1))
        for bone, seg, frm, f, al in BONE_MAP:
            b = human.bone_index(bone)
            self._seg[b] = model.segment_index(seg)
            if frm is not None:
                self._from[b] = model.segment_index(frm)
                self._frac[b] = f
            if al == "foot":
                d = human.bone_tail[b] - hh[b]
                side = "l" if bone.endswith(".L") else "r"
                t = J[f"{side}_toe"] - J[f"{side}_heel"]
                self._A[b] = rotation_between(np.r_[d[:2], 0.0], np.r_[t[:2], 0.0])
            elif al is not None:
                a0, a1, j0, j1 = al
                self._A[b] = rotation_between(hh[human.bone_index(a1)] - hh[human.bone_index(a0)], J[j1] - J[j0])
        self._parents = human.bone_parents
        self._hip = (human.bone_index("upperleg01.L"), human.bone_index("upperleg01.R"))
        hipmid = 0.5 * (hh[self._hip[0]] + hh[self._hip[1]])
        self._hip_offset = hipmid - hh[0]  # rest: root head -> hip midpoint
        sole_h = min(J["l_heel"][2], J["l_toe"][2], J["r_heel"][2], J["r_toe"][2])
        self.height_scale = float(hipmid[2] / (J["root"][2] - sole_h))
        self._root_j = names.index("root")
        fparts = [human.part_index("foot_l"), human.part_index("foot_r")]
        self._foot_v = np.flatnonzero(np.isin(human.body.vertex_part, fparts))
        self._landmarks = self._pick_landmarks()
        self.floor_offset = 0.0
        g = (standing_rest_pose(model)[None] if ground_poses is None
             else np.atleast_2d(np.asarray(ground_poses, dtype=np.float64)))
        low = self.lowest_foot_z(g)
        self.floor_offset = -float(np.median(low))
        logger.info("retarget %s -> %s: hip height scale %.3f, floor offset %.1f mm", model.name, human.name,
                    self.height_scale, 1e3 * self.floor_offset)

    # ------------------------------------------------------------------ rotations
    def bone_rotations(self, poses) -> np.ndarray:
        """G (N, B, 3, 3) for poses (N, D) (see the module docstring)."""
        poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
        if poses.shape[-1] != self.model.n_dofs:
            raise ValueError(f"poses: expected (N, {self.model.n_dofs}), got {poses.shape}")
        R, _ = forward_kinematics(self.model, poses)
        return self._rotations(R)

    def _rotations(self, R_WB) -> np.ndarray:
        N = R_WB.shape[0]
        B = len(self._parents)
        G = np.empty((N, B, 3, 3))
        for b in range(B):
            k = self._seg[b]
            if k < 0:
                G[:, b] = G[:, self._parents[b]] if self._parents[b] >= 0 else R_WB[:, 0]
                continue
            Gk = R_WB[:, k] @ self._A[b]
            j = self._from[b]
            if j >= 0:  # a fraction of the way from the from-segment (A = I) to this one
                Rj = R_WB[:, j]
                rel = Rotation.from_matrix(np.einsum("nji,njk->nik", Rj, Gk)).as_rotvec()
                Gk = Rj @ Rotation.from_rotvec(self._frac[b] * rel).as_matrix()
            G[:, b] = Gk
        return G

    def pose(self, poses) -> RetargetedPose:
        """The rig pose (:class:`RetargetedPose`) of ``poses`` (N, D)."""
        poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
        if poses.shape[-1] != self.model.n_dofs:
            raise ValueError(f"poses: expected (N, {self.model.n_dofs}), got {poses.shape}")
        R, p = forward_kinematics(self.model, poses)
        G = self._rotations(R)
        target = p[:, 0].copy()  # the humanoid's pelvis joint centre = its hip midpoint
        target[:, 2] = self.height_scale * target[:, 2] + self.floor_offset
        root = target - np.einsum("nij,j->ni", G[:, 0], self._hip_offset)
        T, heads = bone_transforms(self._parents, self.human.bone_head, G, root)
        return RetargetedPose(G, heads, T)

    def lowest_foot_z(self, poses) -> np.ndarray:
        """(N,) lowest z of the feet's body vertices, metres, for poses (N, D)."""
        body = self.human.body
        v = self._foot_v
        T = self.pose(poses).transforms
        pts = skin_vertices(body.vertices[v], body.skin_indices[v], body.skin_weights[v], T)
        return pts[..., 2].min(axis=-1)

    # ------------------------------------------------------------------ joints
    def _pick_landmarks(self) -> dict:
        body = self.human.body
        V = body.vertices
        part = body.vertex_part
        out = {}
        head = np.flatnonzero(part == self.human.part_index("head"))
        out["top"] = int(head[np.argmax(V[head, 2])])
        eye_z = 0.5 * (self.human.bone_head[self.human.bone_index("eye.L"), 2]
                       + self.human.bone_head[self.human.bone_index("eye.R"), 2])
        face = head[(V[head, 2] < eye_z) & (V[head, 2] > eye_z - 0.06)]
        out["nose"] = int(face[np.argmax(V[face, 0])])
        band = head[np.abs(V[head, 2] - eye_z) < 0.03]
        out["ear_l"] = int(band[np.argmax(V[band, 1])])
        out["ear_r"] = int(band[np.argmin(V[band, 1])])
        for s in ("l", "r"):
            foot = np.flatnonzero(part == self.human.part_index(f"foot_{s}"))
            low = foot[V[foot, 2] < 0.03]
            b = self.human.bone_index("foot.L" if s == "l" else "foot.R")
            d = self.human.bone_tail[b] - self.human.bone_head[b]
            d = np.r_[d[:2], 0.0] / np.linalg.norm(d[:2])
            out[f"toe_{s}"] = int(foot[np.argmax(V[foot] @ d)])
            out[f"heel_{s}"] = int(low[np.argmin(V[low] @ d)])
        return out

    def mesh_joints(self, rig: RetargetedPose) -> np.ndarray:
        """(N, J, 3) positions of :data:`MESH_JOINTS` (in that order), metres, ``W``."""
        body = self.human.body
        names = list(MESH_JOINTS)
        vid = [self._landmarks[MESH_JOINTS[n][1]] for n in names if MESH_JOINTS[n][0] == "vertex"]
        vp = skin_vertices(body.vertices[vid], body.skin_indices[vid], body.skin_weights[vid], rig.transforms)
        out = np.empty(rig.heads.shape[:1] + (len(names), 3))
        k = 0
        for j, n in enumerate(names):
            spec = MESH_JOINTS[n]
            if spec[0] == "bone":
                out[:, j] = rig.heads[:, self.human.bone_index(spec[1])]
            elif spec[0] == "mid":
                out[:, j] = 0.5 * (rig.heads[:, self.human.bone_index(spec[1])]
                                   + rig.heads[:, self.human.bone_index(spec[2])])
            else:
                out[:, j] = vp[:, k]
                k += 1
        return out
