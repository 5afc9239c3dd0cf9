"""The subject's surface for the tracker: a coarse MakeHuman mesh skinned to the humanoid's segments.

The bundled shape space (``vimocap/data/body_surface.npz``, CC0, made by
``docs/scripts/bundle_surface.py`` from the six MakeHuman bodies of ``../shared/data/human``) holds
one coarse closed mesh (501 vertices, 992 triangles: a triangle a few pixels wide at the
tracker's working resolution, spent on the trunk and the limbs rather than on the face, the hands
and the feet) in each of the six body shapes, and a coarser one on 250 of those vertices (493
triangles) for the first annealing layers, posed in the default humanoid's
zero pose (upright, arms hanging, faces +x), with each shape's
joint centres read off its rig, and per vertex up to three segment weights. A *shape* is the
mean of the persons plus a combination of their principal components (:class:`ShapeSpace`):
coefficients in units of each component's standard deviation over the persons, so that 0 is the
mean body and +-1 a typical spread. The first component is mostly height (it is removed by
scaling to the subject's height), the next ones build (girth) and sex-related proportions. A
model records its shape as *person weights* (the affine combination of the bundled persons it
is), which mean the same shape whatever persons the space that found it was made of.

From a shape, :func:`surface_model` makes the tracker's skeleton (the default humanoid's joints,
axes and limits with the shape's joint centres as segment offsets and sites, scaled to a height)
and :func:`body_surface` the mesh bound to a model's segments: vertex ``i`` with segments ``s_k``,
weights ``w_k`` and positions ``b_ik`` in each segment's frame goes to

    v_i(x) = sum_k w_k (R_WB_{s_k}(x) b_ik + p_W_{s_k}(x))          (linear-blend skinning)

for the forward kinematics ``(R_WB, p_W)`` of pose ``x`` (:func:`pose_surface`, numba;
:func:`pose_surface_reference`, NumPy). ``b_ik = R_WB_k(0)^T (v_i(0) - p_W_k(0))`` from the
shape's vertices in the zero pose, scaled with the model.

Convention: metres, world ``W`` Z-up; in the zero pose the root joint centre (the hip midpoint)
is at the origin, so a model's root translation puts it in the world as the capsule model's.
Triangles are counter-clockwise seen from outside (outward normals).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
from dataclasses import dataclass
from importlib import resources

import numpy as np
from numba import njit, prange

from vimocap._validate import check_number
from vimocap.body.fk import forward_kinematics
from vimocap.body.mesh import vertex_normals
from vimocap.body.humanoid import default_humanoid, scale_to_height, standing_height
from vimocap.body.model import BodyModel, Capsule, Segment, Site

logger = logging.getLogger(__name__)

__all__ = ["SHAPES", "BodySurface", "ShapeSpace", "load_shape_space", "surface_model", "body_surface",
           "pose_surface", "pose_surface_reference"]

#: The body shapes the tracker explains images with (``TrackerConfig.shape``).
SHAPES = ("capsules", "mesh")

_BUNDLE = "body_surface.npz"
#: principal components kept in a shape (the six persons span five)
N_COMPONENTS = 3


@dataclass(frozen=True, eq=False)
class BodySurface:
    """A triangle mesh skinned to a body model's segments (see the module docstring).

    triangles: (F, 3) int64, counter-clockwise seen from outside. segments: (V, K) int64 segment
    indices; weights: (V, K) float64, rows sum to 1 (0 for unused slots); local: (V, K, 3) each
    vertex in each of its segments' frames, metres. vertex_segment: (V,) the segment of the
    largest weight. coarser: the same body as a coarser mesh on a subset of these vertices (the
    first annealing layers', ``AnnealingConfig.coarse_layers``), or None.
    """

    triangles: np.ndarray
    segments: np.ndarray
    weights: np.ndarray
    local: np.ndarray
    coarser: BodySurface | None = None

    def subset(self, vertex_index, triangles) -> BodySurface:
        """The surface of the vertices ``vertex_index`` (V',) (their skinning rows as they are) with
        ``triangles`` (F', 3) indexing into them; ValueError for an index out of range."""
        idx = np.asarray(vertex_index, dtype=np.int64)
        tri = np.asarray(triangles, dtype=np.int64)
        if idx.ndim != 1 or idx.size < 3 or idx.min() < 0 or idx.max() >= self.n_vertices:
            raise ValueError(f"vertex_index: expected (V',) rows of the {self.n_vertices} vertices, got shape "
                             f"{idx.shape}, range {idx.min() if idx.size else None}..{idx.max() if idx.size else None}")
        if tri.ndim != 2 or tri.shape[1] != 3 or tri.size == 0 or tri.min() < 0 or tri.max() >= idx.size:
            raise ValueError(f"triangles: expected (F', 3) indices into the {idx.size} kept vertices, got shape "
                             f"{tri.shape}")
        return BodySurface(tri, self.segments[idx], self.weights[idx], self.local[idx])

    @property
    def n_vertices(self) -> int:
        return int(self.segments.shape[0])

    @property
    def vertex_segment(self) -> np.ndarray:
        return self.segments[np.arange(self.n_vertices), np.argmax(self.weights, axis=1)]

    def vertex_flags(self, segment_flags) -> np.ndarray:
        """(V,) bool: the vertex has weight on a segment flagged in ``segment_flags`` (S,) bool."""
        f = np.asarray(segment_flags, dtype=bool)
        return ((self.weights > 0) & f[self.segments]).any(axis=1)


@dataclass(frozen=True, eq=False)
class ShapeSpace:
    """Body shapes of the bundled persons (see the module docstring).

    all_persons: the names of every bundled person (the order of a model's ``surface_shape``);
    persons: those spanning this space (:func:`load_shape_space` may leave some out);
    triangles (F, 3); segments, weights (V, K); person_vertices (N, V, 3) and person_joints
    (N, J, 3) of every bundled person in the zero pose, root at the origin, metres;
    mean_weights (N,) the mean of the spanning persons (0 for the others); basis_weights (n, N):
    each principal component, scaled to one standard deviation over the spanning persons, as
    a combination of the persons (its entries sum to 0); joint_names (J,) the humanoid's joint
    position names; segment_names (S,); coarser_vertex_index (V',) and coarser_triangles (F', 3):
    the coarser mesh on a subset of the vertices (:attr:`BodySurface.coarser`), or None.

    A shape's *person weights* ``w`` (N,) (summing to 1, negative allowed: the shape is the
    affine combination ``sum_i w_i X_i`` of the persons' vertices and joints) are what a model
    records (``surface_shape``): they mean the same shape whichever persons spanned the space
    that found them. Coefficients ``c`` (n,) are the space's own: ``w = mean_weights + c @ basis_weights``.
    """

    all_persons: tuple
    persons: tuple
    triangles: np.ndarray
    segments: np.ndarray
    weights: np.ndarray
    person_vertices: np.ndarray
    person_joints: np.ndarray
    mean_weights: np.ndarray
    basis_weights: np.ndarray
    joint_names: tuple
    segment_names: tuple
    coarser_vertex_index: np.ndarray | None = None
    coarser_triangles: np.ndarray | None = None

    @property
    def n_components(self) -> int:
        return int(self.basis_weights.shape[0])

    def person_weights(self, coefficients=None) -> np.ndarray:
        """(N,) person weights of coefficients (n,) (zero-padded; None: the mean shape);
        ValueError when longer than n or not finite."""
        c = np.zeros(self.n_components)
        if coefficients is not None:
            a = np.asarray(coefficients, dtype=np.float64).ravel()
            if a.size > self.n_components or not np.all(np.isfinite(a)):
                raise ValueError(f"coefficients: expected at most {self.n_components} finite numbers, got "
                                 f"{a.tolist()}")
            c[:a.size] = a
        return self.mean_weights + c @ self.basis_weights

    def shape_of(self, person_weights) -> tuple[np.ndarray, np.ndarray]:
        """Vertices (V, 3) and joint centres (J, 3) of the shape with ``person_weights`` (N,) in the
        zero pose (root at 0), metres; ValueError unless N finite weights summing to 1."""
        w = np.asarray(person_weights, dtype=np.float64).ravel()
        if w.size != len(self.all_persons) or not np.all(np.isfinite(w)) or abs(w.sum() - 1.0) > 1e-6:
            raise ValueError(f"surface_shape: expected {len(self.all_persons)} finite person weights summing to 1 "
                             f"(the persons {list(self.all_persons)}), got {w.tolist()}")
        return (np.einsum("n,nvi->vi", w, self.person_vertices), np.einsum("n,nji->ji", w, self.person_joints))

    def shape(self, coefficients=None) -> tuple[np.ndarray, np.ndarray]:
        """Vertices (V, 3) and joint centres (J, 3) of the shape of ``coefficients`` (n,)."""
        return self.shape_of(self.person_weights(coefficients))


@functools.lru_cache(maxsize=1)
def _bundle() -> dict:
    with resources.files("vimocap.data").joinpath(_BUNDLE).open("rb") as fh:
        d = np.load(fh)
        out = {k: d[k] for k in d.files}
    for v in out.values():
        v.setflags(write=False)
    return out


def load_shape_space(exclude=(), n_components: int = N_COMPONENTS) -> ShapeSpace:
    """The bundled shape space without the persons named in ``exclude`` (e.g. the subject of a
    benchmark, so that its own shape is not in the space), ``n_components`` kept (at most the
    number of persons left minus one)."""
    d = _bundle()
    persons = tuple(str(p) for p in d["persons"])
    ex = tuple(exclude)
    unknown = [p for p in ex if p not in persons]
    if unknown:
        raise ValueError(f"exclude: unknown person(s) {unknown}; the shape space has {list(persons)}")
    keep = [i for i, p in enumerate(persons) if p not in ex]
    if len(keep) < 2:
        raise ValueError(f"exclude: at least two persons must remain of {list(persons)}")
    n = int(n_components)
    if not 0 <= n <= len(keep) - 1:
        raise ValueError(f"n_components: expected 0..{len(keep) - 1} for {len(keep)} persons, got {n_components!r}")
    V = d["vertices"].astype(np.float64)
    J = d["joints"].astype(np.float64)
    X = np.concatenate([V.reshape(len(persons), -1), J.reshape(len(persons), -1)], axis=1)[keep]
    U, _, _ = np.linalg.svd(X - X.mean(axis=0), full_matrices=False)
    # X - mean = U diag(s) Vt: one standard deviation (s / sqrt(m)) along component k is the
    # combination U[:, k] / sqrt(m) of the spanning persons
    m = len(keep)
    mean_w = np.zeros(len(persons))
    mean_w[keep] = 1.0 / m
    basis_w = np.zeros((n, len(persons)))
    basis_w[:, keep] = U[:, :n].T / np.sqrt(m)
    return ShapeSpace(persons, tuple(persons[i] for i in keep), d["triangles"].astype(np.int64),
                      d["segments"].astype(np.int64), d["weights"].astype(np.float64), V, J, mean_w, basis_w,
                      tuple(str(n) for n in d["joint_names"]), tuple(str(n) for n in d["segment_names"]),
                      d["coarser_vertex_index"].astype(np.int64), d["coarser_triangles"].astype(np.int64))


def _check_space(space: ShapeSpace, model: BodyModel) -> None:
    if not isinstance(space, ShapeSpace):
        raise ValueError(f"space: expected a ShapeSpace, got {type(space).__name__}")
    if tuple(model.segment_names) != space.segment_names or tuple(model.joint_position_names) != space.joint_names:
        raise ValueError(f"model {model.name!r}: the body surface needs the default humanoid's segments and joints "
                         f"{list(space.segment_names)}; got {list(model.segment_names)}")


def surface_model(space: ShapeSpace, coefficients=None, height_m: float | None = None,
                  template: BodyModel | None = None, offset_m: float = 0.0) -> BodyModel:
    """The skeleton of the shape of ``coefficients`` (n,) of ``space`` (see :func:`_shape_model`),
    its surface pushed out by ``offset_m`` metres along the normals (``surface_offset``)."""
    _check_space(space, default_humanoid() if template is None else template)
    m = _shape_model(space, space.person_weights(coefficients), height_m, template)
    return m if offset_m == 0.0 else dataclasses.replace(m, surface_offset=offset_m)


def _shape_model(space: ShapeSpace, person_weights, height_m: float | None = None,
                 template: BodyModel | None = None) -> BodyModel:
    """The skeleton of a shape: ``template`` (the default humanoid) with the shape's joint centres
    as offsets and sites, its capsules stretched along each segment to the new lengths and
    the whole scaled to ``height_m`` (None: the shape's own; :func:`~vimocap.body.humanoid.standing_height`). Records
    the shape's person weights as the model's ``surface_shape``."""
    template = default_humanoid() if template is None else template
    _check_space(space, template)
    w = np.asarray(person_weights, dtype=np.float64)
    _, J = space.shape_of(w)
    names = space.joint_names
    pos = {n: J[i] for i, n in enumerate(names)}
    if height_m is not None:
        check_number(height_m, "height_m", 0.3, 3.0)
    zc = template.zero_centres
    # each segment's joint: its position name is the joint's own (segments are named by joints
    # through the humanoid's joint_position_names: root, chest, neck, r_hip, ...)
    seg_joint = {s.name: names[k] for k, s in enumerate(template.segments)}
    segs = []
    for k, s in enumerate(template.segments):
        here = pos[seg_joint[s.name]]
        par = np.zeros(3) if s.parent is None else pos[seg_joint[s.parent]]
        offset = here - par if s.parent is not None else np.zeros(3)
        # capsule ends along the segment scale with its mean length to its children
        kids = [j for j, t in enumerate(template.segments) if t.parent == s.name]
        ratio = float(np.mean([float(np.linalg.norm(pos[seg_joint[template.segments[j].name]] - here))
                               / max(float(np.linalg.norm(zc[j] - zc[k])), 1e-9) for j in kids])) if kids else 1.0
        caps = tuple(Capsule(c_.p0 * ratio, c_.p1 * ratio, c_.radius) for c_ in s.capsules)
        segs.append(Segment(s.name, s.parent, s.joint, offset, s.rest_R_WB, caps))
    sites = []
    for st in template.sites:
        seg = template.segment_index(st.segment)
        R0 = template.segments[seg].rest_R_WB
        sites.append(Site(st.name, st.segment, R0.T @ (pos[st.name] - pos[seg_joint[st.segment]])))
    model = BodyModel(template.name, tuple(segs), tuple(sites), surface_shape=tuple(float(v) for v in w))
    return model if height_m is None else scale_to_height(model, height_m)


def body_surface(model: BodyModel, space: ShapeSpace | None = None) -> BodySurface:
    """The mesh of ``model``'s ``surface_shape`` (the mean where it has none) bound to its segments:
    the shape scaled to the model's standing height, each vertex expressed in its segments' zero-pose
    frames (the model's own joint centres), pushed out along the zero-pose vertex normals by the
    model's ``surface_offset``. Exact for a model made by :func:`surface_model`; for
    another skeleton of the humanoid's topology the mesh stretches near the joints that differ."""
    space = load_shape_space() if space is None else space
    _check_space(space, model)
    w = space.mean_weights if model.surface_shape is None else model.surface_shape
    Vz, _ = space.shape_of(w)
    Vz = Vz * (standing_height(model) / standing_height(_shape_model(space, w)))
    if model.surface_offset != 0.0:
        Vz = Vz + model.surface_offset * vertex_normals(Vz, space.triangles)
    R0, p0 = forward_kinematics(model, model.zero_pose())
    seg = space.segments
    local = np.einsum("vkji,vkj->vki", R0[seg], Vz[:, None, :] - p0[seg])
    surface = BodySurface(space.triangles, seg, space.weights, local)
    if space.coarser_triangles is None:
        return surface
    return dataclasses.replace(surface, coarser=surface.subset(space.coarser_vertex_index, space.coarser_triangles))


def _check_pose_inputs(surface, fk):
    if not isinstance(surface, BodySurface):
        raise ValueError(f"surface: expected a BodySurface, got {type(surface).__name__}")
    R, p = fk
    R = np.asarray(R, dtype=np.float64)
    p = np.asarray(p, dtype=np.float64)
    if R.ndim != 4 or R.shape[2:] != (3, 3) or p.shape != R.shape[:3]:
        raise ValueError(f"fk: expected (R_WB (P, S, 3, 3), p_W (P, S, 3)), got shapes {R.shape}, {p.shape}")
    if int(surface.segments.max()) >= R.shape[1]:
        raise ValueError(f"fk: {R.shape[1]} segments, but the surface uses segment {int(surface.segments.max())}")
    return np.ascontiguousarray(R), np.ascontiguousarray(p)


def pose_surface_reference(surface: BodySurface, fk) -> np.ndarray:
    """Plain NumPy reference of :func:`pose_surface`."""
    R, p = _check_pose_inputs(surface, fk)
    s = surface.segments
    moved = np.einsum("pvkij,vkj->pvki", R[:, s], surface.local) + p[:, s]
    return np.einsum("vk,pvki->pvi", surface.weights, moved)


@njit(cache=True, inline="always")
def _skin_vertex(R, p, q, seg, w, local, i):  # pragma: no cover - numba
    """Vertex i of pose q by linear-blend skinning (the module docstring): (x, y, z) in ``W``;
    shared with the fused kernels of :mod:`vimocap.vision.skinned_energy` (the same bits)."""
    x = 0.0
    y = 0.0
    z = 0.0
    for k in range(seg.shape[1]):
        wk = w[i, k]
        if wk == 0.0:
            continue
        s = seg[i, k]
        b = local[i, k]
        Rs = R[q, s]
        x += wk * (Rs[0, 0] * b[0] + Rs[0, 1] * b[1] + Rs[0, 2] * b[2] + p[q, s, 0])
        y += wk * (Rs[1, 0] * b[0] + Rs[1, 1] * b[1] + Rs[1, 2] * b[2] + p[q, s, 1])
        z += wk * (Rs[2, 0] * b[0] + Rs[2, 1] * b[1] + Rs[2, 2] * b[2] + p[q, s, 2])
    return x, y, z


@njit(cache=True, parallel=True)
def _pose_kernel(R, p, seg, w, local, out):  # pragma: no cover - numba
    P = R.shape[0]
    V = seg.shape[0]
    for q in prange(P):
        for i in range(V):
            x, y, z = _skin_vertex(R, p, q, seg, w, local, i)
            out[q, i, 0] = x
            out[q, i, 1] = y
            out[q, i, 2] = z


def pose_surface(surface: BodySurface, fk) -> np.ndarray:
    """Posed vertices (P, V, 3), metres in ``W``, for forward kinematics ``fk = (R_WB (P, S, 3, 3),
    p_W (P, S, 3))`` (numba, parallel over poses; see the module docstring)."""
    R, p = _check_pose_inputs(surface, fk)
    out = np.empty((R.shape[0], surface.n_vertices, 3))
    _pose_kernel(R, p, surface.segments, surface.weights, np.ascontiguousarray(surface.local), out)
    return out
