"""BVH (Biovision hierarchy) import and export.

A BVH file holds a joint hierarchy (``OFFSET`` of each joint in its parent's frame, file units)
and per frame the channel values: positions in file units, rotations in **degrees**. The
rotation channels of a joint, in file order, compose intrinsically: ``Zrotation Xrotation
Yrotation`` means ``L = Rz(a) @ Rx(b) @ Ry(c)`` (any order is accepted, per joint). At the rest
pose every joint frame is aligned with the file's world axes, which are **Y-up** by convention;
``R_world,k = R_world,parent @ L_k`` and ``p_k = p_parent + R_world,parent @ OFFSET_k``; the root
position is its ``OFFSET`` plus its position channels.

Convention: files are Y-up; vimocap is Z-up. Points convert with
:func:`vimocap.body.frames.yup_to_zup` and rotations with
:func:`vimocap.body.frames.rotation_yup_to_zup` at this boundary, lengths with
``units_per_metre`` (default 100: centimetres, the most common BVH unit).

Model mapping: the BVH joint frame of segment ``k`` is the model's running product
``C_k = R_WB_k(x) R_WB_k(0)^T`` (its rest orientation is the world axes), so the BVH local
rotation of the joint is ``R_ZY^T R_J R_ZY`` with ``R_J`` the model joint rotation, and the BVH
``OFFSET`` of segment ``k`` is its zero-pose offset in Y-up file units. BVH joints are named by
the model's joint names on export; on import a BVH joint matches a model joint by its joint or
its segment name.
"""

from __future__ import annotations

import logging
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vimocap.body.fk import joint_rotation
from vimocap.body.frames import R_ZUP_YUP, yup_to_zup, zup_to_yup
from vimocap.body.joint_angles import poses_from_joint_rotations
from vimocap.body.model import BodyModel, Capsule, Joint, Segment, Site
from vimocap.body.trajectory import PoseTrajectory
from vimocap.geometry.euler import matrix_to_euler, rotation_about_axis

logger = logging.getLogger(__name__)

__all__ = [
    "BvhJoint",
    "BvhMotion",
    "parse_bvh",
    "read_bvh",
    "format_bvh",
    "write_bvh",
    "bvh_local_rotations",
    "bvh_forward_kinematics",
    "poses_to_bvh",
    "bvh_to_poses",
    "model_from_bvh",
    "model_joint_name",
    "save_bvh",
    "load_bvh",
]

_CHANNELS = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_CANON = {c.lower(): c for c in _CHANNELS}


@dataclass(frozen=True, eq=False)
class BvhJoint:
    """One BVH joint: name, parent index (-1 for the root), offset (3,) in the parent's frame
    (file units, Y-up), channel names in file order (``"Zrotation"`` ...), and the offsets of its
    ``End Site`` children (n, 3)."""

    name: str
    parent: int
    offset: np.ndarray
    channels: tuple[str, ...]
    end_sites: np.ndarray

    @property
    def rotation_order(self) -> str:
        """Axis letters of the rotation channels in file order, e.g. ``"zxy"``."""
        return "".join(c[0].lower() for c in self.channels if c.endswith("rotation"))


@dataclass(frozen=True, eq=False)
class BvhMotion:
    """A BVH file's content: joints in file (depth-first) order, frame time (s) and the raw
    channel values (T, C) in file order (file units, degrees)."""

    joints: tuple[BvhJoint, ...]
    frame_time: float
    values: np.ndarray
    source: str = ""

    def __post_init__(self) -> None:
        n = sum(len(j.channels) for j in self.joints)
        v = np.asarray(self.values, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != n:
            raise ValueError(f"values: expected shape (T, {n}) (one column per channel), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError("values: expected finite channel values")
        if not (math.isfinite(self.frame_time) and self.frame_time > 0):
            raise ValueError(f"frame_time: expected a positive number of seconds, got {self.frame_time!r}")
        # channel values are stored in file order, so the joints must be a depth-first pre-order
        path: list[int] = []
        for i, j in enumerate(self.joints):
            if i == 0:
                if j.parent != -1:
                    raise ValueError(f"joints[0] ({j.name!r}): the first joint must be the root (parent -1)")
            else:
                while path and path[-1] != j.parent:
                    path.pop()
                if not path:
                    raise ValueError(f"joints[{i}] ({j.name!r}): joints must be in depth-first order "
                                     f"(parent {j.parent} is not on the path to the previous joint)")
            path.append(i)
        object.__setattr__(self, "values", v)
        object.__setattr__(self, "joints", tuple(self.joints))

    @property
    def n_frames(self) -> int:
        return int(self.values.shape[0])

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def channel_columns(self, joint: int) -> np.ndarray:
        """Column indices in ``values`` of one joint's channels."""
        start = sum(len(j.channels) for j in self.joints[:joint])
        return np.arange(start, start + len(self.joints[joint].channels))


# ----------------------------------------------------------------------------- parsing / writing
class _Tokens:
    def __init__(self, text: str, source: str) -> None:
        self.toks = text.split()
        self.i = 0
        self.source = source

    def next(self, what: str) -> str:
        if self.i >= len(self.toks):
            raise ValueError(f"{self.source}: unexpected end of file, expected {what}")
        t = self.toks[self.i]
        self.i += 1
        return t

    def expect(self, word: str) -> None:
        t = self.next(repr(word))
        if t.upper() != word.upper():
            raise ValueError(f"{self.source}: expected {word!r}, got {t!r} (token {self.i})")

    def number(self, what: str) -> float:
        t = self.next(what)
        try:
            return float(t)
        except ValueError:
            raise ValueError(f"{self.source}: {what}: expected a number, got {t!r} (token {self.i})") from None


def _parse_joint(tk: _Tokens, name: str, parent: int, joints: list) -> None:
    tk.expect("{")
    tk.expect("OFFSET")
    offset = np.array([tk.number(f"{name} OFFSET") for _ in range(3)])
    channels: tuple[str, ...] = ()
    index = len(joints)
    joints.append(None)  # placeholder keeps depth-first order
    ends = []
    while True:
        t = tk.next(f"'}}' closing joint {name!r}")
        u = t.upper()
        if u == "CHANNELS":
            cnt = tk.number(f"{name} CHANNELS count")
            if cnt != int(cnt) or cnt < 0:
                raise ValueError(f"{tk.source}: joint {name!r}: CHANNELS count must be a whole number, got {cnt}")
            chans = []
            for _ in range(int(cnt)):
                c = tk.next(f"{name} channel name")
                if c.lower() not in _CANON:
                    raise ValueError(f"{tk.source}: joint {name!r}: unknown channel {c!r}; expected one of {_CHANNELS}")
                chans.append(_CANON[c.lower()])
            channels = tuple(chans)
        elif u == "JOINT":
            _parse_joint(tk, tk.next("joint name"), index, joints)
        elif u == "END":
            tk.expect("Site")
            tk.expect("{")
            tk.expect("OFFSET")
            ends.append([tk.number(f"{name} End Site OFFSET") for _ in range(3)])
            tk.expect("}")
        elif u == "}":
            break
        else:
            raise ValueError(f"{tk.source}: joint {name!r}: unexpected token {t!r} (token {tk.i})")
    joints[index] = BvhJoint(name, parent, offset, channels, np.array(ends, dtype=np.float64).reshape(-1, 3))


def parse_bvh(text: str, source: str = "<bvh>") -> BvhMotion:
    """Parse BVH text (HIERARCHY with one ROOT, then MOTION)."""
    parts = re.split(r"(?im)^\s*MOTION\s*$", text, maxsplit=1)
    if len(parts) != 2:
        raise ValueError(f"{source}: no MOTION section")
    head, motion = parts
    tk = _Tokens(head, source)
    tk.expect("HIERARCHY")
    tk.expect("ROOT")
    joints: list = []
    _parse_joint(tk, tk.next("root name"), -1, joints)
    if tk.i != len(tk.toks):
        raise ValueError(f"{source}: unexpected {tk.toks[tk.i]!r} after the root joint (only one ROOT is supported)")
    names = [j.name for j in joints]
    for i, n in enumerate(names):
        if names.index(n) != i:
            raise ValueError(f"{source}: duplicate joint name {n!r}")
    m = re.match(r"\s*Frames:\s*(\d+)\s*Frame\s+Time:\s*(\S+)\s*(.*)\Z", motion, re.S | re.I)
    if not m:
        raise ValueError(f"{source}: MOTION: expected 'Frames: <n>' and 'Frame Time: <seconds>'")
    n_frames = int(m.group(1))
    try:
        frame_time = float(m.group(2))
        vals = np.array(m.group(3).split(), dtype=np.float64)
    except ValueError as exc:
        raise ValueError(f"{source}: MOTION: bad number ({exc})") from None
    n_ch = sum(len(j.channels) for j in joints)
    if vals.size != n_frames * n_ch:
        raise ValueError(f"{source}: MOTION: expected {n_frames} frames x {n_ch} channels = {n_frames * n_ch} "
                         f"values, got {vals.size}")
    return BvhMotion(tuple(joints), frame_time, vals.reshape(n_frames, n_ch), source)


def read_bvh(path: str | os.PathLike) -> BvhMotion:
    """Read and parse a BVH file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise ValueError(f"path: cannot read BVH file {str(p)!r} ({exc.strerror})") from None
    return parse_bvh(text, source=p.name)


def format_bvh(bvh: BvhMotion, decimals: int = 6) -> str:
    """BVH text of a :class:`BvhMotion` (tabs for indentation, ``decimals`` after the point)."""
    f = f"{{:.{int(decimals)}f}}"
    out = ["HIERARCHY"]
    children: dict[int, list[int]] = {}
    for i, j in enumerate(bvh.joints):
        children.setdefault(j.parent, []).append(i)

    def num(x: float) -> str:
        s = f.format(x)
        return "0" if float(s) == 0 else s.rstrip("0").rstrip(".") if "." in s else s

    def emit(i: int, depth: int) -> None:
        j = bvh.joints[i]
        ind = "\t" * depth
        out.append(f"{ind}{'ROOT' if j.parent < 0 else 'JOINT'} {j.name}")
        out.append(f"{ind}{{")
        out.append(f"{ind}\tOFFSET {' '.join(num(v) for v in j.offset)}")
        out.append(f"{ind}\tCHANNELS {len(j.channels)} {' '.join(j.channels)}".rstrip())
        for c in children.get(i, []):
            emit(c, depth + 1)
        for e in j.end_sites:
            out.extend([f"{ind}\tEnd Site", f"{ind}\t{{", f"{ind}\t\tOFFSET {' '.join(num(v) for v in e)}",
                        f"{ind}\t}}"])
        out.append(f"{ind}}}")

    emit(0, 0)
    out += ["MOTION", f"Frames: {bvh.n_frames}", f"Frame Time: {bvh.frame_time:.9g}"]
    out += [" ".join(num(v) for v in row) for row in bvh.values]
    return "\n".join(out) + "\n"


def write_bvh(bvh: BvhMotion, path: str | os.PathLike, decimals: int = 6) -> Path:
    """Write a :class:`BvhMotion` to a file; returns the path."""
    p = Path(path)
    p.write_text(format_bvh(bvh, decimals), encoding="utf-8")
    logger.info("wrote BVH %s (%d joints, %d frames)", p, len(bvh.joints), bvh.n_frames)
    return p


# ----------------------------------------------------------------------------- kinematics in the file
def bvh_local_rotations(bvh: BvhMotion) -> np.ndarray:
    """Each joint's rotation relative to its parent, in the file's (Y-up) frame: (T, J, 3, 3).

    The product of the joint's rotation channels in file order (intrinsic), degrees converted.
    """
    T, J = bvh.n_frames, len(bvh.joints)
    L = np.broadcast_to(np.eye(3), (T, J, 3, 3)).copy()
    for k, j in enumerate(bvh.joints):
        cols = bvh.channel_columns(k)
        for c, name in zip(cols, j.channels):
            if name.endswith("rotation"):
                L[:, k] = L[:, k] @ rotation_about_axis(name[0].lower(), np.radians(bvh.values[:, c]))
    return L


def _root_position_file(bvh: BvhMotion) -> np.ndarray:
    root = bvh.joints[0]
    p = np.broadcast_to(root.offset, (bvh.n_frames, 3)).copy()
    for c, name in zip(bvh.channel_columns(0), root.channels):
        if name.endswith("position"):
            p[:, "XYZ".index(name[0])] += bvh.values[:, c]
    for _k, j in enumerate(bvh.joints[1:], start=1):
        if any(c.endswith("position") for c in j.channels):
            logger.warning("%s: position channels of non-root joint %s are ignored", bvh.source, j.name)
    return p


def bvh_forward_kinematics(bvh: BvhMotion, units_per_metre: float = 100.0) -> tuple[np.ndarray, np.ndarray]:
    """World rotations and positions of every BVH joint, converted to vimocap's Z-up world.

    Returns ``R`` (T, J, 3, 3): each joint frame's rotation from its rest orientation, written in
    Z-up (``rotation_yup_to_zup`` of the file's world rotation; equal to ``R_WB`` of a model
    segment whose zero-pose frame is world-aligned), and ``p`` (T, J, 3) in metres.
    """
    upm = _units(units_per_metre)
    L = bvh_local_rotations(bvh)
    T, J = L.shape[:2]
    Rw = np.empty_like(L)
    pw = np.empty((T, J, 3))
    for k, j in enumerate(bvh.joints):
        if j.parent < 0:
            Rw[:, k] = L[:, k]
            pw[:, k] = _root_position_file(bvh)
        else:
            Rw[:, k] = Rw[:, j.parent] @ L[:, k]
            pw[:, k] = pw[:, j.parent] + Rw[:, j.parent] @ j.offset
    return R_ZUP_YUP @ Rw @ R_ZUP_YUP.T, yup_to_zup(pw / upm)


def _units(units_per_metre) -> float:
    u = float(units_per_metre)
    if not (math.isfinite(u) and u > 0):
        raise ValueError(f"units_per_metre: expected a positive number (100 for centimetres), got {units_per_metre!r}")
    return u


# ----------------------------------------------------------------------------- model <-> BVH
def _euler_columns(order: str) -> tuple[str, ...]:
    o = order.lower()
    if sorted(o) != ["x", "y", "z"]:
        raise ValueError(f"rotation_order: expected a permutation of 'xyz' such as 'zxy', got {order!r}")
    return tuple(f"{c.upper()}rotation" for c in o)


def poses_to_bvh(model: BodyModel, poses, frame_time: float, *, rotation_order: str = "zxy",
                 units_per_metre: float = 100.0, source: str = "") -> BvhMotion:
    """A :class:`BvhMotion` of poses (T, D) of ``model`` (see the module docstring).

    Every joint gets 3 rotation channels in ``rotation_order`` (file-frame axes; hinges too), the
    root also ``Xposition Yposition Zposition`` (its joint centre, root OFFSET 0). Leaf segments
    get an ``End Site`` at each of their sites (or a zero offset when they have none).
    """
    X = model.check_poses(poses)
    if X.ndim != 2:
        raise ValueError(f"poses: expected shape (T, {model.n_dofs}), got {X.shape}")
    upm = _units(units_per_metre)
    rot_ch = _euler_columns(rotation_order)
    T = X.shape[0]
    C = R_ZUP_YUP
    has_child = set(int(p) for p in model.parent_index if p >= 0)
    # BVH stores channels in depth-first order of the hierarchy; the model's segment order need
    # not be one (the humanoid lists the legs between the head and the arms)
    order: list[int] = []

    def visit(k: int) -> None:
        order.append(k)
        for c in range(model.n_segments):
            if model.parent_index[c] == k:
                visit(c)

    visit(0)
    new_index = {k: i for i, k in enumerate(order)}
    joints, cols = [], []
    for k in order:
        info = model.joints[k]
        L = C.T @ joint_rotation(model, X, k) @ C
        ang = np.degrees(matrix_to_euler(L, rotation_order.lower()))
        if info.type == "root":
            offset = np.zeros(3)
            channels = ("Xposition", "Yposition", "Zposition") + rot_ch
            centre = X[:, info.dofs[:3]] + info.centre
            cols.append(zup_to_yup(centre) * upm)
        else:
            offset = zup_to_yup(model.segments[k].offset) * upm
            channels = rot_ch
        cols.append(ang)
        ends = np.zeros((0, 3))
        if k not in has_child:
            sites = [st for st in model.sites if model.segment_index(st.segment) == k]
            pts = [model.rest_R_WB[k] @ st.position for st in sites] or [np.zeros(3)]
            ends = zup_to_yup(np.array(pts)) * upm
        parent = int(model.parent_index[k])
        joints.append(BvhJoint(info.name, new_index[parent] if parent >= 0 else -1, offset, channels, ends))
    values = np.concatenate(cols, axis=1) if T else np.zeros((0, sum(len(j.channels) for j in joints)))
    return BvhMotion(tuple(joints), float(frame_time), values, source or model.name)


def model_joint_name(name: str) -> str:
    """A BVH joint name as a model segment/joint name: characters other than letters, digits, ``_``
    and ``-`` (Mixamo's namespace ``mixamorig:``, Blender's ``.L``) become ``_``."""
    return re.sub(r"[^A-Za-z0-9_-]", "_", name)


def _match_joints(bvh: BvhMotion, model: BodyModel) -> list[int]:
    """For each model segment, the index of its BVH joint (by joint or segment name, as written or
    as :func:`model_joint_name` makes it)."""
    by_name = {model_joint_name(j.name): i for i, j in enumerate(bvh.joints)}
    by_name.update({j.name: i for i, j in enumerate(bvh.joints)})
    out = []
    for k in range(model.n_segments):
        cands = [n for n in (model.joint_names[k], model.segment_names[k]) if n in by_name]
        if not cands:
            raise ValueError(
                f"bvh: {bvh.source}: no joint named {model.joint_names[k]!r} or {model.segment_names[k]!r} for "
                f"segment {k} of model {model.name!r}; BVH joints: {', '.join(bvh.joint_names)}"
            )
        out.append(by_name[cands[0]])
    for k, b in enumerate(out):
        p = int(model.parent_index[k])
        bp = bvh.joints[b].parent
        if (p < 0) != (bp < 0) or (p >= 0 and bp != out[p]):
            raise ValueError(
                f"bvh: {bvh.source}: joint {bvh.joints[b].name!r} has parent "
                f"{bvh.joints[bp].name if bp >= 0 else None!r} in the file but "
                f"{model.joint_names[p] if p >= 0 else None!r} in model {model.name!r} (intermediate joints "
                "are not supported)"
            )
    unused = sorted(set(range(len(bvh.joints))) - set(out))
    if unused:
        logger.info("%s: BVH joints not in model %s are ignored: %s", bvh.source, model.name,
                    ", ".join(bvh.joints[i].name for i in unused))
    return out


def bvh_to_poses(bvh: BvhMotion, model: BodyModel, *, units_per_metre: float = 100.0,
                 continuous: bool = True, check_offsets: bool = True) -> np.ndarray:
    """Poses (T, D) of ``model`` reproducing the BVH motion's joint rotations and root position.

    Joint rotations are decomposed into the model's axes (exactly for 3-DoF joints, projected
    onto the axis for hinges, with a logged warning where that loses more than 1e-6 rad).
    ``check_offsets`` logs a warning where the file's offsets differ from the model's by more
    than 1 mm (the motion is then retargeted to the model's proportions).
    """
    upm = _units(units_per_metre)
    match = _match_joints(bvh, model)
    L = bvh_local_rotations(bvh)
    C = R_ZUP_YUP
    R_J = C @ L[:, match] @ C.T
    if check_offsets:
        off = np.array([yup_to_zup(bvh.joints[b].offset / upm) for b in match[1:]]).reshape(-1, 3)
        mod = np.array([s.offset for s in model.segments[1:]]).reshape(-1, 3)
        worst = float(np.abs(off - mod).max()) if len(off) else 0.0
        if worst > 1e-3:
            logger.warning("%s: BVH offsets differ from model %s by up to %.1f mm", bvh.source, model.name, 1e3 * worst)
    root_file = _root_position_file(bvh)
    if match[0] != 0:
        raise ValueError(f"bvh: {bvh.source}: the model's root must be the file's ROOT")
    root = yup_to_zup(root_file / upm)
    return poses_from_joint_rotations(model, R_J, root, continuous=continuous)


def model_from_bvh(bvh: BvhMotion, *, units_per_metre: float = 100.0, name: str | None = None) -> BodyModel:
    """A body model with the BVH hierarchy: each joint's rotation channels become its axes
    (3 channels: a ``ball3`` with world axes in channel order, 1 channel: a ``hinge``; the root
    needs 3 position and 3 rotation channels). Segments and joints are named after the BVH
    joints, End Sites become sites ``<joint>_end`` (and capsules from joint to child). Limits are
    +-pi (the root heading is unbounded). Names are made model names by :func:`model_joint_name`
    (``mixamorig:Hips`` -> ``mixamorig_Hips``)."""
    upm = _units(units_per_metre)
    C = R_ZUP_YUP
    children: dict[int, list[int]] = {}
    for i, j in enumerate(bvh.joints):
        children.setdefault(j.parent, []).append(i)
    names = [model_joint_name(j.name) for j in bvh.joints]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"bvh: {bvh.source}: joint names {dup} coincide once ':', '.' and other characters are "
                         "replaced by '_'")
    renamed = [(j.name, n) for j, n in zip(bvh.joints, names) if j.name != n]
    if renamed:
        logger.info("%s: %d joint names made model names (e.g. %r -> %r)", bvh.source, len(renamed), *renamed[0])
    segs, sites = [], []
    for i, j in enumerate(bvh.joints):
        rot = [c for c in j.channels if c.endswith("rotation")]
        pos = [c for c in j.channels if c.endswith("position")]
        axes = [C[:, "XYZ".index(c[0])] for c in rot]
        labels = tuple(c[0].lower() for c in rot)
        if j.parent < 0:
            if len(rot) != 3 or sorted(pos) != ["Xposition", "Yposition", "Zposition"]:
                raise ValueError(f"bvh: {bvh.source}: root {j.name!r} needs 3 position and 3 rotation channels, "
                                 f"got {list(j.channels)}")
            joint = Joint(names[i], "root", np.array(axes), tuple("r" + lab for lab in labels),
                          np.array([-math.inf, -math.pi, -math.pi]), np.array([math.inf, math.pi, math.pi]))
        else:
            if pos:
                raise ValueError(f"bvh: {bvh.source}: joint {j.name!r} has position channels; only the root may")
            if len(rot) not in (1, 3) or len(set(labels)) != len(labels):
                raise ValueError(f"bvh: {bvh.source}: joint {j.name!r}: expected 1 or 3 distinct rotation channels, "
                                 f"got {list(j.channels)}")
            typ = "ball3" if len(rot) == 3 else "hinge"
            joint = Joint(names[i], typ, np.array(axes), labels, np.full(len(rot), -math.pi), np.full(len(rot), math.pi))
        ends = [yup_to_zup(e / upm) for e in j.end_sites]
        tips = [yup_to_zup(bvh.joints[c].offset / upm) for c in children.get(i, [])] + ends
        caps = []
        for tip in tips:
            length = float(np.linalg.norm(tip))
            if length > 1e-9:
                caps.append(Capsule(np.zeros(3), tip, max(0.1 * length, 1e-3)))
        offset = np.zeros(3) if j.parent < 0 else yup_to_zup(j.offset / upm)
        segs.append(Segment(names[i], None if j.parent < 0 else names[j.parent], joint, offset,
                            np.eye(3), tuple(caps)))
        for e_i, e in enumerate(ends):
            sites.append(Site(f"{names[i]}_end" + (f"{e_i}" if len(ends) > 1 else ""), names[i], e))
    if name is None:
        name = re.sub(r"[^A-Za-z0-9_-]+", "_", Path(bvh.source).stem).strip("_") or "bvh_model"
    return BodyModel(name, tuple(segs), tuple(sites))


def save_bvh(path: str | os.PathLike, model: BodyModel, traj: PoseTrajectory, *, rotation_order: str = "zxy",
             units_per_metre: float = 100.0, decimals: int = 6) -> Path:
    """Write a pose trajectory of ``model`` as a BVH file. Its frames must be uniformly spaced
    (resample first with :func:`vimocap.body.resample` otherwise)."""
    traj.check_model(model)
    if traj.n_frames < 1:
        raise ValueError("traj: expected at least one frame")
    if traj.n_frames > 1:
        dt = np.diff(traj.times)
        if np.abs(dt - dt.mean()).max() > 1e-6 * max(dt.mean(), 1e-9) + 1e-9:
            raise ValueError(f"traj: BVH needs uniformly spaced frames; got intervals {dt.min():.6g}..{dt.max():.6g} s "
                             "(use vimocap.body.resample)")
        frame_time = float(dt.mean())
    else:
        frame_time = 1.0 / 30.0
    bvh = poses_to_bvh(model, traj.poses, frame_time, rotation_order=rotation_order, units_per_metre=units_per_metre,
                       source=traj.source)
    return write_bvh(bvh, path, decimals)


def load_bvh(path: str | os.PathLike, model: BodyModel | None = None, *, units_per_metre: float = 100.0,
             continuous: bool = True) -> tuple[PoseTrajectory, BodyModel]:
    """Read a BVH file as a pose trajectory of ``model`` (default: a model built from the file
    by :func:`model_from_bvh`). Returns ``(trajectory, model)``."""
    bvh = read_bvh(path)
    if model is None:
        model = model_from_bvh(bvh, units_per_metre=units_per_metre)
    poses = bvh_to_poses(bvh, model, units_per_metre=units_per_metre, continuous=continuous)
    times = np.arange(bvh.n_frames) * bvh.frame_time
    return PoseTrajectory(poses, times, model.dof_names, False, bvh.source), model
