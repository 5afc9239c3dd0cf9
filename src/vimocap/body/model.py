"""Body model: a kinematic tree of rigid segments, each moved by one joint (dataclasses).

A :class:`BodyModel` is a tuple of :class:`Segment` s in topological order (every parent before
its children, the root first). Each segment is moved by its proximal :class:`Joint`: a chain of
revolute axes through one joint centre (``"ball3"``: three mutually orthogonal axes, ``"hinge"``:
one axis) or, for the root, 3 translations along the world axes followed by 3 orthogonal
rotations about the root joint centre (``"root"``).

The pose vector ``x`` (``(..., D)``) is the concatenation of the joints' DoFs in segment order;
entries are named ``"<joint>_<label>"`` (``"root_tx"``, ``"r_hip_y"``...), see
:attr:`BodyModel.dof_names` and :meth:`BodyModel.dof_indices`.

Convention (docs/design.md §2): every axis ``w_j`` and joint centre ``q_j`` is given in the
world frame ``W`` at the zero pose ``x = 0``; a segment's origin is its joint centre; its
orientation at the zero pose is ``rest_R_WB = R_WB_k(0)``. Then, with the product of
exponentials over the rotational DoFs on the chain from the root to segment ``k``,

    R_WB_k(x) = exp(th_1 hat(w_1)) ... exp(th_m hat(w_m)) @ R_WB_k(0).

Angles in radians, lengths in metres.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from vimocap._validate import check_choice, check_exact_shape
from vimocap._validate import readonly as _readonly

logger = logging.getLogger(__name__)

__all__ = [
    "JOINT_TYPES",
    "TRANSLATION_LABELS",
    "Capsule",
    "Joint",
    "Segment",
    "Site",
    "JointInfo",
    "BodyModel",
]

#: Joint types: the root (3 translations + 3 rotations), a 3-DoF ball joint, a 1-DoF hinge.
JOINT_TYPES: tuple[str, ...] = ("root", "ball3", "hinge")
#: Labels of the root translation DoFs, along world x, y, z in this order.
TRANSLATION_LABELS: tuple[str, ...] = ("tx", "ty", "tz")
_N_ROT = {"root": 3, "ball3": 3, "hinge": 1}
# Axes closer to orthogonal than this are orthogonalised exactly (hand-written files carry
# rounded decimals); further off is an error.
_ORTHO_TOL = 1e-6


def _float_array(value, shape: tuple[int, ...], name: str, *, allow_inf: bool = False) -> np.ndarray:
    return _readonly(check_exact_shape(value, shape, name, allow_inf=allow_inf))


def _name(value, name: str) -> str:
    if not isinstance(value, str) or not value or not value.replace("_", "a").replace("-", "a").isalnum():
        raise ValueError(f"{name}: expected a non-empty name of letters, digits, '_' or '-', got {value!r}")
    return value


@dataclass(frozen=True, eq=False)
class Capsule:
    """A capsule (sphere-swept segment) rigidly attached to a segment, for silhouettes.

    p0, p1: (3,) end points of the axis in the segment frame ``B``, metres (equal for a sphere);
    radius: metres, > 0.
    """

    p0: np.ndarray
    p1: np.ndarray
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "p0", _float_array(self.p0, (3,), "p0"))
        object.__setattr__(self, "p1", _float_array(self.p1, (3,), "p1"))
        r = float(self.radius) if isinstance(self.radius, (int, float, np.number)) else float("nan")
        if not (math.isfinite(r) and r > 0):
            raise ValueError(f"radius: expected a positive number of metres, got {self.radius!r}")
        object.__setattr__(self, "radius", r)

    def scaled(self, factor: float) -> Capsule:
        return Capsule(self.p0 * factor, self.p1 * factor, self.radius * factor)


@dataclass(frozen=True, eq=False)
class Joint:
    """A joint: revolute axes through one centre (plus the root's 3 translations).

    name: joint name, prefix of its DoF names.
    type: ``"root"``, ``"ball3"`` or ``"hinge"``.
    axes: (m, 3) rotation axes in ``W`` at the zero pose, in product order (m = 3, or 1 for a
        hinge); normalised here; ``root``/``ball3`` axes must be mutually orthogonal (within 1e-6,
        then orthogonalised exactly). Either handedness is accepted.
    axis_labels: m labels; the DoF names are ``f"{name}_{label}"``.
    lower, upper: (m,) joint limits of the rotations, radians (``-inf``/``inf`` allowed).
    translation_lower, translation_upper: (3,) limits of the root translations along world
        x, y, z, metres; only for the root (default unbounded).

    Convention: for a root the pose holds ``tx, ty, tz`` first, then the rotations.
    """

    name: str
    type: str
    axes: np.ndarray
    axis_labels: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    translation_lower: np.ndarray | None = None
    translation_upper: np.ndarray | None = None

    def __post_init__(self) -> None:
        _name(self.name, "name")
        check_choice(self.type, "type", JOINT_TYPES)
        m = _N_ROT[self.type]
        axes = np.array(_float_array(self.axes, (m, 3), "axes"))
        norms = np.linalg.norm(axes, axis=1)
        if np.any(norms < 1e-9):
            raise ValueError(f"axes: zero-length axis in {axes.tolist()}")
        axes /= norms[:, None]
        if m == 3:
            dots = [abs(float(axes[i] @ axes[j])) for i, j in ((0, 1), (0, 2), (1, 2))]
            if max(dots) > _ORTHO_TOL:
                raise ValueError(
                    f"axes: a {self.type} joint needs three mutually orthogonal axes (|dot| <= {_ORTHO_TOL:g}), "
                    f"got {axes.tolist()} with |dots| {[round(d, 9) for d in dots]}"
                )
            # exact orthogonalisation keeps the Euler decomposition exact
            a1 = axes[1] - (axes[1] @ axes[0]) * axes[0]
            axes[1] = a1 / np.linalg.norm(a1)
            c = np.cross(axes[0], axes[1])
            axes[2] = c if c @ axes[2] > 0 else -c
            axes += 0.0  # no negative zeros in files
        object.__setattr__(self, "axes", _readonly(axes))
        labels = tuple(self.axis_labels)
        if len(labels) != m:
            raise ValueError(f"axis_labels: expected {m} labels for a {self.type} joint, got {list(labels)}")
        for i, lab in enumerate(labels):
            _name(lab, f"axis_labels[{i}]")
        if len(set(labels)) != m or (self.type == "root" and set(labels) & set(TRANSLATION_LABELS)):
            raise ValueError(f"axis_labels: expected distinct labels (not tx/ty/tz), got {list(labels)}")
        object.__setattr__(self, "axis_labels", labels)
        lo = _float_array(self.lower, (m,), "lower", allow_inf=True)
        hi = _float_array(self.upper, (m,), "upper", allow_inf=True)
        if np.any(lo > hi):
            raise ValueError(f"lower/upper: expected lower <= upper, got lower {lo.tolist()}, upper {hi.tolist()}")
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)
        if self.type == "root":
            tl = np.full(3, -np.inf) if self.translation_lower is None else self.translation_lower
            tu = np.full(3, np.inf) if self.translation_upper is None else self.translation_upper
            tl = _float_array(tl, (3,), "translation_lower", allow_inf=True)
            tu = _float_array(tu, (3,), "translation_upper", allow_inf=True)
            if np.any(tl > tu):
                raise ValueError(f"translation_lower/upper: expected lower <= upper, got {tl.tolist()}, {tu.tolist()}")
            object.__setattr__(self, "translation_lower", tl)
            object.__setattr__(self, "translation_upper", tu)
        elif self.translation_lower is not None or self.translation_upper is not None:
            raise ValueError(f"translation_lower/upper: only the root joint has translations, not a {self.type}")

    @property
    def n_dofs(self) -> int:
        return _N_ROT[self.type] + (3 if self.type == "root" else 0)

    @property
    def dof_labels(self) -> tuple[str, ...]:
        return (TRANSLATION_LABELS if self.type == "root" else ()) + self.axis_labels


@dataclass(frozen=True, eq=False)
class Segment:
    """A rigid body segment and the joint that moves it relative to its parent.

    name: segment name; parent: parent segment name, ``None`` for the root.
    joint: the proximal joint; its centre is the segment origin.
    offset: (3,) joint centre minus the parent's joint centre, in ``W`` at the zero pose,
        metres (for the root: its joint centre at the zero pose).
    rest_R_WB: (3, 3) orientation ``R_WB_k(0)`` of the segment frame at the zero pose
        (identity by default; must be a rotation within 1e-6, re-orthonormalised).
    capsules: volumetric shape in the segment frame.
    """

    name: str
    parent: str | None
    joint: Joint
    offset: np.ndarray
    rest_R_WB: np.ndarray = field(default_factory=lambda: np.eye(3))
    capsules: tuple[Capsule, ...] = ()

    def __post_init__(self) -> None:
        _name(self.name, "name")
        if self.parent is not None:
            _name(self.parent, "parent")
        if not isinstance(self.joint, Joint):
            raise ValueError(f"joint: expected a Joint, got {type(self.joint).__name__}")
        if (self.parent is None) != (self.joint.type == "root"):
            raise ValueError(
                f"joint.type: the root segment (parent None) needs a 'root' joint and only it; "
                f"got parent {self.parent!r} with joint type {self.joint.type!r}"
            )
        object.__setattr__(self, "offset", _float_array(self.offset, (3,), "offset"))
        R = np.array(_float_array(self.rest_R_WB, (3, 3), "rest_R_WB"))
        err = float(np.abs(R.T @ R - np.eye(3)).max())
        if err > 1e-6 or np.linalg.det(R) < 0:
            raise ValueError(f"rest_R_WB: expected a rotation matrix (R^T R = I, det +1), got {R.tolist()}")
        if err > 1e-13:
            U, _, Vt = np.linalg.svd(R)
            R = U @ Vt
        object.__setattr__(self, "rest_R_WB", _readonly(R))
        caps = tuple(self.capsules)
        for i, c in enumerate(caps):
            if not isinstance(c, Capsule):
                raise ValueError(f"capsules[{i}]: expected a Capsule, got {type(c).__name__}")
        object.__setattr__(self, "capsules", caps)


@dataclass(frozen=True, eq=False)
class Site:
    """A named point fixed on a segment (end effector: head top, hand, toe), for evaluation.

    segment: name of the segment; position: (3,) in the segment frame ``B``, metres.
    """

    name: str
    segment: str
    position: np.ndarray

    def __post_init__(self) -> None:
        _name(self.name, "name")
        _name(self.segment, "segment")
        object.__setattr__(self, "position", _float_array(self.position, (3,), "position"))


@dataclass(frozen=True, eq=False)
class JointInfo:
    """Everything about one joint that the manifold code needs (derived; read-only arrays).

    name, type: as in :class:`Joint`.
    segment: index of the segment the joint moves (the joint is that segment's proximal joint).
    parent_segment: index of the parent segment (-1 for the root).
    dofs: (n,) indices into the pose vector of all its DoFs (root: tx, ty, tz, then rotations).
    rotation_dofs: (m,) indices of its rotational DoFs, in product order.
    axes: (m, 3) unit rotation axes in ``W`` at the zero pose, same order as ``rotation_dofs``.
    centre: (3,) joint centre in ``W`` at the zero pose, metres.
    lower, upper: (m,) limits of the rotational DoFs, radians.
    """

    name: str
    type: str
    segment: int
    parent_segment: int
    dofs: np.ndarray
    rotation_dofs: np.ndarray
    axes: np.ndarray
    centre: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


def _ro_int(a) -> np.ndarray:
    return _readonly(a, np.int64)


@dataclass(frozen=True, eq=False)
class BodyModel:
    """A kinematic tree of segments; see the module docstring for the conventions.

    Configuration: ``name``, ``segments`` (root first, parents before children), ``sites``,
    ``surface_shape``: the subject's surface as weights of the bundled body shapes
    (:mod:`vimocap.body.surface`), or None (the mean shape where a surface is asked for);
    ``surface_offset``: metres the surface is pushed out along its normals (loose clothing).


    Derived attributes (read-only):

    - ``n_segments`` S, ``n_dofs`` D, ``segment_names`` (S,), ``dof_names`` (D,),
      ``site_names``, ``joint_names`` (S,) (joint ``k`` moves segment ``k``).
    - ``parent_index`` (S,) int, -1 for the root.
    - ``joints``: tuple of S :class:`JointInfo`, indexed like the segments.
    - ``dof_segment`` (D,) segment whose joint owns each DoF; ``dof_is_rotation`` (D,) bool.
    - ``dof_axis`` (D, 3): rotation axis (or translation direction) in ``W`` at the zero pose.
    - ``dof_centre`` (D, 3): a point on each rotation axis, the joint centre at the zero pose
      (zero for translations).
    - ``lower``, ``upper`` (D,): joint limits (radians; metres for translations).
    - ``zero_centres`` (S, 3): joint centres = segment origins in ``W`` at the zero pose.
    - ``rest_R_WB`` (S, 3, 3): ``R_WB_k(0)``.
    """

    name: str
    segments: tuple[Segment, ...]
    sites: tuple[Site, ...] = ()
    surface_shape: tuple[float, ...] | None = None
    surface_offset: float = 0.0

    n_segments: int = field(init=False, repr=False)
    n_dofs: int = field(init=False, repr=False)
    segment_names: tuple[str, ...] = field(init=False, repr=False)
    joint_names: tuple[str, ...] = field(init=False, repr=False)
    dof_names: tuple[str, ...] = field(init=False, repr=False)
    site_names: tuple[str, ...] = field(init=False, repr=False)
    parent_index: np.ndarray = field(init=False, repr=False)
    joints: tuple[JointInfo, ...] = field(init=False, repr=False)
    dof_segment: np.ndarray = field(init=False, repr=False)
    dof_is_rotation: np.ndarray = field(init=False, repr=False)
    dof_axis: np.ndarray = field(init=False, repr=False)
    dof_centre: np.ndarray = field(init=False, repr=False)
    lower: np.ndarray = field(init=False, repr=False)
    upper: np.ndarray = field(init=False, repr=False)
    zero_centres: np.ndarray = field(init=False, repr=False)
    rest_R_WB: np.ndarray = field(init=False, repr=False)
    _segment_index: dict[str, int] = field(init=False, repr=False)
    _joint_index: dict[str, int] = field(init=False, repr=False)
    _dof_index: dict[str, int] = field(init=False, repr=False)
    _site_index: dict[str, int] = field(init=False, repr=False)
    _cache: dict = field(init=False, repr=False)  # derived arrays (chains, the FK plan), made on first use

    def __post_init__(self) -> None:
        _name(self.name, "name")
        segs = tuple(self.segments)
        sites = tuple(self.sites)
        if not segs:
            raise ValueError("segments: expected at least the root segment, got none")
        for i, s in enumerate(segs):
            if not isinstance(s, Segment):
                raise ValueError(f"segments[{i}]: expected a Segment, got {type(s).__name__}")
        for i, st in enumerate(sites):
            if not isinstance(st, Site):
                raise ValueError(f"sites[{i}]: expected a Site, got {type(st).__name__}")
        set_ = object.__setattr__
        set_(self, "segments", segs)
        set_(self, "sites", sites)
        if self.surface_shape is not None:
            try:
                shape = tuple(float(v) for v in self.surface_shape)
            except (TypeError, ValueError):
                raise ValueError(f"surface_shape: expected a sequence of numbers, got {self.surface_shape!r}") from None
            if not all(np.isfinite(shape)):
                raise ValueError(f"surface_shape: expected finite numbers, got {list(shape)}")
            set_(self, "surface_shape", shape)
        off = self.surface_offset
        if isinstance(off, bool) or not isinstance(off, (int, float, np.floating)) or not -0.05 <= float(off) <= 0.2:
            raise ValueError(f"surface_offset: expected metres in [-0.05, 0.2], got {off!r}")
        set_(self, "surface_offset", float(off))
        if segs[0].parent is not None:
            raise ValueError(f"segments[0] ({segs[0].name!r}): the first segment must be the root (parent None)")
        index: dict[str, int] = {}
        parents = []
        for i, s in enumerate(segs):
            if s.name in index:
                raise ValueError(f"segments[{i}].name: duplicate segment name {s.name!r}")
            if i > 0:
                if s.parent is None:
                    raise ValueError(f"segments[{i}] ({s.name!r}).parent: only segments[0] may be the root")
                if s.parent not in index:
                    raise ValueError(
                        f"segments[{i}] ({s.name!r}).parent: {s.parent!r} is not a segment listed before it "
                        "(segments must be in topological order, parents first)"
                    )
            parents.append(-1 if s.parent is None else index[s.parent])
            index[s.name] = i
        jnames = [s.joint.name for s in segs]
        for i, jn in enumerate(jnames):
            if jnames.index(jn) != i:
                raise ValueError(f"segments[{i}] ({segs[i].name!r}).joint.name: duplicate joint name {jn!r}")
        site_names = [s.name for s in sites]
        for i, st in enumerate(sites):
            if site_names.index(st.name) != i or st.name in jnames:
                raise ValueError(f"sites[{i}].name: {st.name!r} duplicates another site or joint name")
            if st.segment not in index:
                raise ValueError(f"sites[{i}] ({st.name!r}).segment: unknown segment {st.segment!r}")

        S = len(segs)
        parent_index = np.array(parents, dtype=np.int64)
        centres = np.zeros((S, 3))
        for k, s in enumerate(segs):
            centres[k] = s.offset if parents[k] < 0 else centres[parents[k]] + s.offset
        dof_names: list[str] = []
        dof_seg, dof_rot, dof_axis, dof_centre, lo, hi = [], [], [], [], [], []
        joints = []
        for k, s in enumerate(segs):
            j = s.joint
            start = len(dof_names)
            if j.type == "root":
                assert j.translation_lower is not None and j.translation_upper is not None  # Joint sets them
                for a, lab in enumerate(TRANSLATION_LABELS):
                    dof_names.append(f"{j.name}_{lab}")
                    dof_rot.append(False)
                    dof_axis.append(np.eye(3)[a])
                    dof_centre.append(np.zeros(3))
                    lo.append(j.translation_lower[a])
                    hi.append(j.translation_upper[a])
                    dof_seg.append(k)
            rot_start = len(dof_names)
            for a, lab in enumerate(j.axis_labels):
                dof_names.append(f"{j.name}_{lab}")
                dof_rot.append(True)
                dof_axis.append(j.axes[a])
                dof_centre.append(centres[k])
                lo.append(j.lower[a])
                hi.append(j.upper[a])
                dof_seg.append(k)
            joints.append(
                JointInfo(
                    name=j.name,
                    type=j.type,
                    segment=k,
                    parent_segment=parents[k],
                    dofs=_ro_int(np.arange(start, len(dof_names))),
                    rotation_dofs=_ro_int(np.arange(rot_start, len(dof_names))),
                    axes=j.axes,
                    centre=_readonly(centres[k]),
                    lower=j.lower,
                    upper=j.upper,
                )
            )
        for i, dn in enumerate(dof_names):
            if dof_names.index(dn) != i:
                raise ValueError(f"dof names: {dn!r} occurs twice (joint name + axis label must be unique)")
        set_(self, "n_segments", S)
        set_(self, "n_dofs", len(dof_names))
        set_(self, "segment_names", tuple(s.name for s in segs))
        set_(self, "joint_names", tuple(jnames))
        set_(self, "dof_names", tuple(dof_names))
        set_(self, "site_names", tuple(site_names))
        set_(self, "parent_index", _ro_int(parent_index))
        set_(self, "joints", tuple(joints))
        set_(self, "dof_segment", _ro_int(dof_seg))
        rot = np.array(dof_rot, dtype=bool)
        rot.setflags(write=False)
        set_(self, "dof_is_rotation", rot)
        set_(self, "dof_axis", _readonly(np.array(dof_axis)))
        set_(self, "dof_centre", _readonly(np.array(dof_centre)))
        set_(self, "lower", _readonly(np.array(lo)))
        set_(self, "upper", _readonly(np.array(hi)))
        set_(self, "zero_centres", _readonly(centres))
        set_(self, "rest_R_WB", _readonly(np.stack([s.rest_R_WB for s in segs])))
        set_(self, "_segment_index", index)
        set_(self, "_joint_index", {jn: k for k, jn in enumerate(jnames)})
        set_(self, "_dof_index", {dn: i for i, dn in enumerate(dof_names)})
        set_(self, "_site_index", {sn: i for i, sn in enumerate(site_names)})
        set_(self, "_cache", {})

    # ----------------------------------------------------------------- lookups
    def segment_index(self, segment: str | int) -> int:
        """Index of a segment given by name (or index, checked)."""
        if isinstance(segment, (int, np.integer)) and not isinstance(segment, bool):
            if not 0 <= int(segment) < self.n_segments:
                raise ValueError(f"segment: expected an index in [0, {self.n_segments}), got {segment}")
            return int(segment)
        k = self._segment_index.get(segment) if isinstance(segment, str) else None
        if k is None:
            raise ValueError(f"segment: unknown segment {segment!r}; known: {', '.join(self.segment_names)}")
        return k

    def joint(self, joint: str | int) -> JointInfo:
        """:class:`JointInfo` by joint name (``"r_hip"``), segment name (``"r_thigh"``) or index."""
        if isinstance(joint, str) and joint in self._joint_index:
            return self.joints[self._joint_index[joint]]
        if isinstance(joint, str) and joint not in self._segment_index:
            raise ValueError(
                f"joint: unknown joint {joint!r}; known joints: {', '.join(self.joint_names)} "
                "(segment names are accepted too)"
            )
        return self.joints[self.segment_index(joint)]

    def dof_index(self, name: str) -> int:
        """Index of one named pose entry, e.g. ``"root_tx"``, ``"r_knee_y"``."""
        try:
            return self._dof_index[name]
        except (KeyError, TypeError):
            raise ValueError(f"name: unknown DoF {name!r}; known: {', '.join(self.dof_names)}") from None

    def dof_indices(self, names: str | Iterable[str]) -> np.ndarray:
        """Indices (int array) of named pose entries, in the order given; a single name gives shape (1,)."""
        if isinstance(names, str):
            names = [names]
        return np.array([self.dof_index(n) for n in names], dtype=np.int64)

    def site_index(self, name: str) -> int:
        try:
            return self._site_index[name]
        except (KeyError, TypeError):
            raise ValueError(f"site: unknown site {name!r}; known: {', '.join(self.site_names)}") from None

    # ------------------------------------------------------------------ chains
    def segment_chain(self, segment: str | int) -> np.ndarray:
        """Segment indices from the root to ``segment`` (inclusive), root first."""
        k = self.segment_index(segment)
        key = ("segchain", k)
        if key not in self._cache:
            chain = []
            while k >= 0:
                chain.append(k)
                k = int(self.parent_index[k])
            self._cache[key] = _ro_int(chain[::-1])
        return self._cache[key]

    def chain_dofs(self, segment: str | int, *, rotations_only: bool = False) -> np.ndarray:
        """DoF indices on the chain from the root to ``segment`` (its own joint included), in
        product-of-exponentials order (root first). With ``rotations_only`` the root
        translations are left out (they do not change orientations)."""
        k = self.segment_index(segment)
        key = ("dofchain", k, bool(rotations_only))
        if key not in self._cache:
            parts = [self.joints[s].rotation_dofs if rotations_only else self.joints[s].dofs
                     for s in self.segment_chain(k)]
            self._cache[key] = _ro_int(np.concatenate(parts))
        return self._cache[key]

    def split_chain(self, joint: str | int, segment: str | int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rotational DoFs on the chain to ``segment`` split around ``joint``: ``(before, at, after)``.

        ``joint`` must be on the chain from the root to ``segment``. Then
        ``R_WB_segment(x) = P @ R_J @ Q @ R_WB_segment(0)`` with ``P``, ``R_J``, ``Q`` the products of
        exponentials over ``before``, ``at`` and ``after`` (see :func:`vimocap.body.partial_products`).
        """
        jinfo = self.joint(joint)
        k = self.segment_index(segment)
        chain = self.segment_chain(k)
        if jinfo.segment not in chain:
            raise ValueError(
                f"joint: {jinfo.name!r} is not on the chain from the root to segment {self.segment_names[k]!r} "
                f"(chain: {', '.join(self.joint_names[s] for s in chain)})"
            )
        pos = int(np.flatnonzero(chain == jinfo.segment)[0])

        def rot(segs) -> np.ndarray:
            if len(segs) == 0:
                return _ro_int(np.zeros(0))
            return _ro_int(np.concatenate([self.joints[s].rotation_dofs for s in segs]))

        return rot(chain[:pos]), jinfo.rotation_dofs, rot(chain[pos + 1:])

    # ------------------------------------------------------------------ misc
    def zero_pose(self, batch_shape: Sequence[int] = ()) -> np.ndarray:
        """Zero pose vector(s), shape ``(*batch_shape, D)``."""
        return np.zeros(tuple(batch_shape) + (self.n_dofs,))

    @property
    def joint_position_names(self) -> tuple[str, ...]:
        """Names of the points returned by :func:`vimocap.body.joint_positions`: joints, then sites."""
        return self.joint_names + self.site_names

    def capsule_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """All capsules as flat arrays: segment index (K,), p0 (K, 3), p1 (K, 3) in the segment
        frames, radius (K,), metres. Read-only, built once per model (the renderer asks on every call)."""
        cached = self.__dict__.get("_capsule_cache")
        if cached is not None:
            return cached
        seg, p0, p1, r = [], [], [], []
        for k, s in enumerate(self.segments):
            for c in s.capsules:
                seg.append(k)
                p0.append(c.p0)
                p1.append(c.p1)
                r.append(c.radius)
        out = (_ro_int(seg), _readonly(np.array(p0, dtype=np.float64).reshape(-1, 3)),
               _readonly(np.array(p1, dtype=np.float64).reshape(-1, 3)), _readonly(np.array(r, dtype=np.float64)))
        object.__setattr__(self, "_capsule_cache", out)  # frozen model: its capsules never change
        return out

    def check_poses(self, poses, name: str = "poses") -> np.ndarray:
        """Validate poses ``(..., D)`` (float, finite) and return them as float64."""
        from vimocap._validate import check_trailing_shape

        try:
            return check_trailing_shape(poses, (self.n_dofs,), name)
        except ValueError as exc:
            raise ValueError(f"{exc} (model {self.name!r} has D = {self.n_dofs} DoFs)") from None

    def within_limits(self, poses, tol: float = 0.0) -> np.ndarray:
        """Boolean (..., D): each entry within ``[lower - tol, upper + tol]``."""
        x = self.check_poses(poses)
        return (x >= self.lower - tol) & (x <= self.upper + tol)
