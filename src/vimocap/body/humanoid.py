"""The default human model: the DeepMimic humanoid (34 DoF), and scaling to a subject's height.

Topology and segment offsets come from the bundled ``vimocap/data/humanoid.urdf`` (pybullet_data,
zlib licence, see ``vimocap/data/ATTRIBUTION.md``), scaled by 0.25 as DeepMimic loads it and
converted from the file's Y-up frame with :func:`vimocap.body.frames.yup_to_zup`.

Segments (joint in brackets), in pose order:
pelvis (root: 3 translations + 3 rotations), chest (chest), head (neck), r_thigh (r_hip),
r_shank (r_knee), r_foot (r_ankle), r_upper_arm (r_shoulder), r_forearm (r_elbow), then the
same for the left side. 34 DoF = 6 + 3 + 3 + 2 x (3 + 1 + 3 + 3 + 1).

Convention: at the zero pose the model stands upright with the arms hanging down, faces world
``+x`` (x forward, y to its left, z up), every segment frame is world-aligned
(``R_WB_k(0) = I``) and the pelvis joint centre is at the origin, so the root translation
``root_tx, root_ty, root_tz`` is the pelvis position in ``W``. The feet's soles are 0.881 m below
the pelvis (before scaling). Ball-joint axes are the world axes in the order given by
:class:`HumanoidConfig` (DoF names ``r_hip_y``, ``r_hip_x``...; root rotations ``root_rz``...).
Sign of the main anatomical motions (right side; the left side mirrors x and z):

- chest/neck ``_y`` > 0: bend forward; ``_x`` > 0: lean to the left; ``_z`` > 0: turn left.
- hip ``_y`` < 0: flexion (thigh forward); ``_x`` < 0: abduction of the right leg.
- knee ``_y`` > 0 (axis +y): flexion. Elbow ``_y`` > 0 (axis -y): flexion.
- ankle ``_y`` > 0: plantar flexion (toes down).
- shoulder ``_y`` < 0: flexion (arm forward); ``_x`` < 0: abduction of the right arm.
"""

from __future__ import annotations

import logging
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

from vimocap.body.frames import yup_to_zup
from vimocap.body.model import BodyModel, Capsule, Joint, Segment, Site
from vimocap.geometry.euler import euler_to_matrix

logger = logging.getLogger(__name__)

__all__ = [
    "HumanoidConfig",
    "DEFAULT_LIMITS_DEG",
    "URDF_SCALE",
    "default_humanoid",
    "scale_model",
    "scale_to_height",
    "standing_height",
]

#: DeepMimic loads humanoid.urdf scaled by this factor.
URDF_SCALE = 0.25

# (urdf joint, segment name, joint name, parent segment); wrist links are fixed: they become a
# site and a sphere on the forearm.
_LAYOUT = (
    ("root", "pelvis", "root", None),
    ("chest", "chest", "chest", "pelvis"),
    ("neck", "head", "neck", "chest"),
    ("right_hip", "r_thigh", "r_hip", "pelvis"),
    ("right_knee", "r_shank", "r_knee", "r_thigh"),
    ("right_ankle", "r_foot", "r_ankle", "r_shank"),
    ("right_shoulder", "r_upper_arm", "r_shoulder", "chest"),
    ("right_elbow", "r_forearm", "r_elbow", "r_upper_arm"),
    ("left_hip", "l_thigh", "l_hip", "pelvis"),
    ("left_knee", "l_shank", "l_knee", "l_thigh"),
    ("left_ankle", "l_foot", "l_ankle", "l_shank"),
    ("left_shoulder", "l_upper_arm", "l_shoulder", "chest"),
    ("left_elbow", "l_forearm", "l_elbow", "l_upper_arm"),
)
_WRISTS = (("right_wrist", "r_forearm", "r_hand"), ("left_wrist", "l_forearm", "l_hand"))

#: Limits of the right side and the midline in degrees, per joint and axis label: (lower, upper).
#: The left side mirrors the x and z limits (``[-upper, -lower]``). Anatomical ranges, widened
#: where the bundled DeepMimic clips go further.
DEFAULT_LIMITS_DEG: dict[str, dict[str, tuple[float, float]]] = {
    "root": {"z": (-math.inf, math.inf), "y": (-180.0, 180.0), "x": (-180.0, 180.0)},
    "chest": {"y": (-30.0, 80.0), "x": (-40.0, 40.0), "z": (-50.0, 50.0)},
    "neck": {"y": (-60.0, 75.0), "x": (-45.0, 45.0), "z": (-80.0, 80.0)},
    "r_hip": {"y": (-130.0, 30.0), "x": (-60.0, 30.0), "z": (-60.0, 60.0)},
    "r_knee": {"y": (-5.0, 150.0)},
    "r_ankle": {"y": (-65.0, 60.0), "x": (-35.0, 55.0), "z": (-60.0, 40.0)},
    "r_shoulder": {"y": (-180.0, 70.0), "x": (-180.0, 45.0), "z": (-120.0, 100.0)},
    "r_elbow": {"y": (-5.0, 150.0)},
}


@dataclass(frozen=True)
class HumanoidConfig:
    """Options of :func:`default_humanoid`.

    *_order: the world axes of each 3-DoF joint in product order (``"yxz"``: exp about y, then x,
    then z); the DoF labels are the letters (the root's are ``"r" + letter``).
    limits_deg: per joint (right side and midline) and axis letter, (lower, upper) in degrees.
    """

    root_order: str = "zyx"
    spine_order: str = "yxz"
    hip_order: str = "yxz"
    ankle_order: str = "yxz"
    shoulder_order: str = "xzy"
    limits_deg: dict[str, dict[str, tuple[float, float]]] = field(default_factory=lambda: DEFAULT_LIMITS_DEG)
    name: str = "deepmimic_humanoid"

    def __post_init__(self) -> None:
        for f in ("root_order", "spine_order", "hip_order", "ankle_order", "shoulder_order"):
            v = getattr(self, f)
            if not isinstance(v, str) or sorted(v.lower()) != ["x", "y", "z"]:
                raise ValueError(f"{f}: expected a permutation of 'xyz' such as 'yxz', got {v!r}")


_E = {"x": np.array([1.0, 0.0, 0.0]), "y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0])}


def _vec(text: str | None) -> np.ndarray:
    return np.array([float(t) for t in (text or "0 0 0").split()])


def _child(el: ET.Element, tag: str) -> ET.Element:
    """The first ``tag`` child of a URDF element (the bundled file has them all)."""
    found = el.find(tag)
    if found is None:
        raise ValueError(f"humanoid.urdf: <{el.tag} name={el.get('name')!r}> has no <{tag}>")
    return found


def _read_urdf() -> ET.Element:
    text = resources.files("vimocap").joinpath("data", "humanoid.urdf").read_text(encoding="utf-8")
    # the pybullet file ends with a NUL byte, which XML parsers reject; the copy stays unmodified
    return ET.fromstring(text.replace("\x00", ""))


def _link_capsules(link: ET.Element) -> list[Capsule]:
    """Collision shapes of a URDF link (Y-up link frame) as capsules in the Z-up segment frame."""
    out = []
    for col in link.findall("collision"):
        org = col.find("origin")
        xyz = _vec(org.get("xyz") if org is not None else None) * URDF_SCALE
        rpy = _vec(org.get("rpy") if org is not None else None)
        # URDF rpy: fixed-axis roll, pitch, yaw = extrinsic "xyz"
        R = euler_to_matrix(rpy, "xyz", intrinsic=False)
        shape = _child(col, "geometry")[0]
        if shape.tag == "sphere":
            r = float(shape.attrib["radius"]) * URDF_SCALE
            p0 = p1 = xyz
        elif shape.tag == "capsule":
            r = float(shape.attrib["radius"]) * URDF_SCALE
            half = 0.5 * float(shape.attrib["length"]) * URDF_SCALE  # cylinder part; caps add r
            ax = R @ np.array([0.0, 0.0, 1.0])
            p0, p1 = xyz + half * ax, xyz - half * ax
        elif shape.tag == "box":
            size = _vec(shape.get("size")) * URDF_SCALE
            order = np.argsort(size)
            # along the longest edge; radius from the two shorter edges (area-preserving mean)
            r = 0.5 * math.sqrt(size[order[0]] * size[order[1]])
            half = max(0.5 * size[order[2]] - r, 0.0)
            ax = R[:, order[2]]
            p0, p1 = xyz - half * ax, xyz + half * ax
        else:
            raise ValueError(
                f"humanoid.urdf: unsupported collision geometry {shape.tag!r} in link {link.get('name')!r}")
        out.append(Capsule(yup_to_zup(p0), yup_to_zup(p1), r))
    return out


def _mirror(lo: float, hi: float) -> tuple[float, float]:
    return -hi, -lo


def default_humanoid(config: HumanoidConfig | None = None) -> BodyModel:
    """The 34-DoF DeepMimic humanoid in the Z-up world (see the module docstring)."""
    cfg = HumanoidConfig() if config is None else config
    if not isinstance(cfg, HumanoidConfig):
        raise ValueError(f"config: expected a HumanoidConfig, got {type(cfg).__name__}")
    robot = _read_urdf()
    links = {lk.get("name"): lk for lk in robot.findall("link")}
    jorig = {}
    for j in robot.findall("joint"):
        org = j.find("origin")
        jorig[j.get("name")] = _vec(org.get("xyz") if org is not None else None) * URDF_SCALE

    def order_for(joint_name: str) -> str:
        base = joint_name[2:] if joint_name[:2] in ("r_", "l_") else joint_name
        return {"root": cfg.root_order, "chest": cfg.spine_order, "neck": cfg.spine_order,
                "hip": cfg.hip_order, "ankle": cfg.ankle_order, "shoulder": cfg.shoulder_order}[base].lower()

    def limits(joint_name: str, letter: str) -> tuple[float, float]:
        left = joint_name.startswith("l_")
        key = "r_" + joint_name[2:] if left else joint_name
        try:
            lo, hi = cfg.limits_deg[key][letter]
        except KeyError:
            raise ValueError(f"config.limits_deg: missing limits for joint {key!r}, axis {letter!r}") from None
        if left and letter in ("x", "z"):
            lo, hi = _mirror(lo, hi)
        return math.radians(lo), math.radians(hi)

    segments = []
    for urdf_name, seg_name, joint_name, parent in _LAYOUT:
        offset = yup_to_zup(jorig[urdf_name]) if parent is not None else np.zeros(3)
        if joint_name.endswith(("knee", "elbow")):
            # knee flexion moves the shank back: +y; elbow flexion moves the forearm forward: -y
            axis = _E["y"] if joint_name.endswith("knee") else -_E["y"]
            lo, hi = limits(joint_name, "y")
            joint = Joint(joint_name, "hinge", axis[None], ("y",), np.array([lo]), np.array([hi]))
        else:
            order = order_for(joint_name)
            lims = [limits(joint_name, c) for c in order]
            labels = tuple(("r" + c) if joint_name == "root" else c for c in order)
            joint = Joint(joint_name, "root" if parent is None else "ball3", np.stack([_E[c] for c in order]),
                          labels, np.array([a for a, _ in lims]), np.array([b for _, b in lims]))
        caps = _link_capsules(links[urdf_name])
        segments.append(Segment(seg_name, parent, joint, offset, np.eye(3), tuple(caps)))
    # fixed wrist links: their sphere joins the forearm, their origin is the hand site
    seg_index = {s.name: i for i, s in enumerate(segments)}
    sites = []
    for urdf_name, seg_name, site_name in _WRISTS:
        origin = yup_to_zup(jorig[urdf_name])
        extra = [Capsule(c.p0 + origin, c.p1 + origin, c.radius) for c in _link_capsules(links[urdf_name])]
        k = seg_index[seg_name]
        s = segments[k]
        segments[k] = Segment(s.name, s.parent, s.joint, s.offset, s.rest_R_WB, s.capsules + tuple(extra))
        sites.append(Site(site_name, seg_name, origin))
    # head top: top of the head sphere; toes and heels: front and back of the foot's sole
    head = segments[seg_index["head"]].capsules[0]
    sites.insert(0, Site("head_top", "head", head.p1 + np.array([0.0, 0.0, head.radius])))
    for side in ("r", "l"):
        foot = links["right_ankle" if side == "r" else "left_ankle"]
        box = _child(foot, "collision")
        centre = yup_to_zup(_vec(_child(box, "origin").get("xyz")) * URDF_SCALE)
        size = _vec(_child(box, "geometry")[0].get("size")) * URDF_SCALE  # Y-up x (length), y (height), z
        sole = centre[2] - 0.5 * size[1]
        sites.append(Site(f"{side}_toe", f"{side}_foot", np.array([centre[0] + 0.5 * size[0], 0.0, sole])))
        sites.append(Site(f"{side}_heel", f"{side}_foot", np.array([centre[0] - 0.5 * size[0], 0.0, sole])))
    return BodyModel(cfg.name, tuple(segments), tuple(sites))


def standing_height(model: BodyModel) -> float:
    """Vertical extent (metres) of the model at the zero pose: lowest to highest point over its
    sites and capsule surfaces (world z)."""
    if not isinstance(model, BodyModel):
        raise ValueError(f"model: expected a BodyModel, got {type(model).__name__}")
    zs = []
    for k, s in enumerate(model.segments):
        R, c = model.rest_R_WB[k], model.zero_centres[k]
        for cap in s.capsules:
            for pt in (cap.p0, cap.p1):
                z = float((c + R @ pt)[2])
                zs += [z - cap.radius, z + cap.radius]
    for st in model.sites:
        k = model.segment_index(st.segment)
        zs.append(float((model.zero_centres[k] + model.rest_R_WB[k] @ st.position)[2]))
    if len(zs) < 2:
        raise ValueError(f"model: {model.name!r} has no capsules or sites to measure a height from")
    return max(zs) - min(zs)


def scale_model(model: BodyModel, factor: float, name: str | None = None) -> BodyModel:
    """A copy with every length (offsets, capsules, sites, root translation limits) times ``factor``."""
    if not isinstance(model, BodyModel):
        raise ValueError(f"model: expected a BodyModel, got {type(model).__name__}")
    f = float(factor)
    if not (math.isfinite(f) and f > 0):
        raise ValueError(f"factor: expected a positive finite number, got {factor!r}")
    segs = []
    for s in model.segments:
        j = s.joint
        if j.type == "root":
            assert j.translation_lower is not None and j.translation_upper is not None  # Joint sets them
            j = Joint(j.name, j.type, j.axes, j.axis_labels, j.lower, j.upper,
                      j.translation_lower * f, j.translation_upper * f)
        segs.append(Segment(s.name, s.parent, j, s.offset * f, s.rest_R_WB, tuple(c.scaled(f) for c in s.capsules)))
    sites = tuple(Site(st.name, st.segment, st.position * f) for st in model.sites)
    return BodyModel(model.name if name is None else name, tuple(segs), sites, model.surface_shape, model.surface_offset)


def scale_to_height(model: BodyModel, height_m: float) -> BodyModel:
    """Uniformly scaled copy whose :func:`standing_height` is ``height_m`` metres."""
    h = float(height_m)
    if not (math.isfinite(h) and 0.3 <= h <= 3.0):
        raise ValueError(f"height_m: expected a body height in metres in [0.3, 3.0], got {height_m!r}")
    return scale_model(model, h / standing_height(model))
