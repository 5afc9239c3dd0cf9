"""A skinned human body mesh (MakeHuman, CC0): loading and linear-blend skinning.

The data are MakeHuman's ``hm08`` body with its default 163-bone rig and 4 skin weights per
vertex, three layers (``tights``, ``skirt``, ``eyes``) and six body shapes (``F1_short_slim``,
``F2_average``, ``F3_heavy``, ``M1_heavy``, ``M2_average``, ``M3_tall_slim``; ``../shared/data/
human``, see its README). The package bundles the topology, the weights and the subjects listed
in :data:`BUNDLED_PERSONS` (``vimocap/data/makehuman_body.npz``, quantised, see
``docs/scripts/bundle_human.py``); the full data set is read when present.

Convention: MakeHuman's frame is Y-up, the body faces +Z, +X is the person's left. It is
converted at load by :func:`makehuman_to_zup` into vimocap's world ``W``: Z up, the body faces
+x, +y is its left (the default humanoid's rest orientation); soles at ``z = 0`` in the rest pose
(MakeHuman's A-pose: arms ~45 degrees down), metres.

Skinning: bone ``b`` carries a rigid transform ``T_b = [R_b | t_b]`` (3, 4) that maps a rest-pose
point (``W``) to its posed position; a vertex with bone indices ``i_k`` and weights ``w_k``
(summing to 1) goes to ``sum_k w_k T_{i_k} [x; 1]`` (:func:`skin_vertices`, numba, and
:func:`skin_vertices_reference`, NumPy). :func:`bone_transforms` builds ``T_b`` from world
rotations relative to the rest pose and the posed root position.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
from numba import njit

from vimocap._validate import check_choice, check_int, readonly_view

logger = logging.getLogger(__name__)

__all__ = [
    "R_ZUP_MAKEHUMAN",
    "makehuman_to_zup",
    "PERSON_NAMES",
    "BUNDLED_PERSONS",
    "GARMENTS",
    "MeshSurface",
    "MeshBody",
    "human_data_dir",
    "load_human",
    "bone_transforms",
    "bone_transforms_reference",
    "skin_vertices",
    "skin_vertices_reference",
    "vertex_normals",
    "vertex_normals_reference",
]

#: Rotation from MakeHuman's frame (Y up, faces +Z, +X = left) to vimocap's ``W`` (Z up, faces +x,
#: +y = left): columns are MakeHuman's x, y, z axes in ``W``. A cyclic permutation (det +1).
R_ZUP_MAKEHUMAN = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
R_ZUP_MAKEHUMAN.setflags(write=False)

#: The six body shapes of the data set, in its order (``--person INDEX``).
PERSON_NAMES = ("F1_short_slim", "F2_average", "F3_heavy", "M1_heavy", "M2_average", "M3_tall_slim")
#: Person indices whose shapes are bundled in the package (the others need the full data set).
BUNDLED_PERSONS = (1, 4)
#: Garment options: ``none`` (the body, painted per part), ``tights`` (the body stocking over
#: the body), ``skirt`` (tights and the ankle-length skirt).
GARMENTS = ("none", "tights", "skirt")

_BUNDLE = "makehuman_body.npz"
_LAYERS = ("tights", "skirt", "eyes")


def makehuman_to_zup(points_mh) -> np.ndarray:
    """Points or directions (..., 3) in MakeHuman's Y-up frame -> vimocap's Z-up ``W`` (same units).

    Convention: MakeHuman ``(x_left, y_up, z_forward)`` becomes ``W = (forward, left, up)``, i.e.
    ``p_W = R_ZUP_MAKEHUMAN @ p_MH``; right-handed, so triangle winding (outward normals) is kept.
    """
    p = np.asarray(points_mh, dtype=np.float64)
    if p.ndim < 1 or p.shape[-1] != 3:
        raise ValueError(f"points_mh: expected an array (..., 3), got shape {p.shape}")
    return p @ R_ZUP_MAKEHUMAN.T


@dataclass(frozen=True, eq=False)
class MeshSurface:
    """One skinned triangle mesh (the body or a layer) in the rest pose, in ``W``.

    vertices: (V, 3) metres. triangles: (T, 3) int64 vertex indices, counter-clockwise seen from
    outside. skin_indices: (V, 4) int64 bone indices; skin_weights: (V, 4) float64, rows sum to 1.
    vertex_part: (V,) int64 index into :attr:`MeshBody.part_names` (the dominant bone's part).
    """

    name: str
    vertices: np.ndarray
    triangles: np.ndarray
    skin_indices: np.ndarray
    skin_weights: np.ndarray
    vertex_part: np.ndarray

    @property
    def triangle_part(self) -> np.ndarray:
        """(T,) part of each triangle: the part of most of its vertices (of its first one on a tie)."""
        p = self.vertex_part[self.triangles]
        out = p[:, 0].copy()
        same12 = p[:, 1] == p[:, 2]
        out[same12] = p[same12, 1]
        return out

    def without_triangles(self, drop: np.ndarray) -> MeshSurface:
        """A copy without the triangles where ``drop`` (T,) bool is True (vertices kept)."""
        return MeshSurface(self.name, self.vertices, self.triangles[~np.asarray(drop, bool)], self.skin_indices,
                           self.skin_weights, self.vertex_part)


@dataclass(frozen=True, eq=False)
class MeshBody:
    """A MakeHuman person in the rest pose (A-pose), in ``W`` (see the module docstring).

    person: index 0..5 (:data:`PERSON_NAMES`); name; height_m: standing height, metres.
    body: the closed body surface; layers: ``tights``, ``skirt``, ``eyes`` surfaces.
    bone_names (B,), bone_parents (B,) int64 (-1 for the root; parent < child), bone_head /
    bone_tail (B, 3) metres, rest pose. part_names: names of ``vertex_part``.
    body_hidden_by_tights (V_body,), tights_hidden_by_skirt (V_tights,): vertices under a layer.
    source: where the data came from.
    """

    person: int
    name: str
    height_m: float
    body: MeshSurface
    layers: dict = field(repr=False)
    bone_names: tuple
    bone_parents: np.ndarray
    bone_head: np.ndarray
    bone_tail: np.ndarray
    part_names: tuple
    body_hidden_by_tights: np.ndarray
    tights_hidden_by_skirt: np.ndarray
    source: str = ""

    def bone_index(self, name: str) -> int:
        try:
            return self.bone_names.index(name)
        except ValueError:
            raise ValueError(f"bone: expected one of the rig's {len(self.bone_names)} bones, got {name!r}") from None

    def part_index(self, name: str) -> int:
        try:
            return self.part_names.index(name)
        except ValueError:
            raise ValueError(f"part: expected one of {self.part_names}, got {name!r}") from None

    def _under_skirt(self, s: MeshSurface) -> np.ndarray:
        # leg triangles (thighs, shins) wholly above the skirt's hem + 3 cm: inside the tube
        legs = [self.part_index(p) for p in ("thigh_l", "thigh_r", "shin_l", "shin_r")]
        hem = float(self.layers["skirt"].vertices[:, 2].min()) + 0.03
        return (np.isin(s.vertex_part[s.triangles], legs) & (s.vertices[s.triangles, 2] > hem)).all(axis=1)

    def surfaces(self, garment: str = "none") -> list[MeshSurface]:
        """The surfaces to draw for ``garment`` (:data:`GARMENTS`), inner triangles hidden by a
        layer dropped (all three vertices marked hidden; with the skirt also the legs' triangles
        above its hem + 3 cm, which LBS pushes through the tube in a stride), eyes included."""
        check_choice(garment, "garment", GARMENTS)
        out = []
        body = self.body
        if garment in ("tights", "skirt"):
            body = body.without_triangles(self.body_hidden_by_tights[body.triangles].all(axis=1))
        if garment == "skirt":
            body = body.without_triangles(self._under_skirt(body))
        out.append(body)
        if garment in ("tights", "skirt"):
            t = self.layers["tights"]
            if garment == "skirt":
                t = t.without_triangles(self.tights_hidden_by_skirt[t.triangles].all(axis=1))
                t = t.without_triangles(self._under_skirt(t))
            out.append(t)
        if garment == "skirt":
            out.append(self.layers["skirt"])
        out.append(self.layers["eyes"])
        return out


# ----------------------------------------------------------------------------- loading
def human_data_dir() -> Path | None:
    """The full MakeHuman data folder, if found: ``$VIMOCAP_HUMAN_DATA``, else ``shared/data/human``
    beside the repository (``../shared/data/human`` from its root) or the working folder."""
    cands = []
    env = os.environ.get("VIMOCAP_HUMAN_DATA")
    if env:
        cands.append(Path(env))
    here = Path(__file__).resolve()
    if len(here.parents) > 3:
        cands.append(here.parents[3].parent / "shared" / "data" / "human")
    cands.append(Path.cwd().parent / "shared" / "data" / "human")
    for c in cands:
        if (c / "body.npz").is_file() and (c / "subjects.npz").is_file():
            return c
    return None


def _check_person(person) -> int:
    check_int(person, f"person (an index of {', '.join(PERSON_NAMES)})", 0, len(PERSON_NAMES) - 1)
    return int(person)


def _surface(name, V, tri, idx, w, part) -> MeshSurface:
    w = np.asarray(w, dtype=np.float64)
    w = w / w.sum(axis=1, keepdims=True)
    arrs = [makehuman_to_zup(V), np.asarray(tri, dtype=np.int64), np.asarray(idx, dtype=np.int64), w,
            np.asarray(part, dtype=np.int64)]
    for a in arrs:
        a.setflags(write=False)
    return MeshSurface(name, *arrs)


def _from_full(folder: Path, person: int) -> dict:
    d = np.load(folder / "body.npz")
    s = np.load(folder / "subjects.npz")
    out = {k: d[k] for k in d.files}
    out["vertices"] = s["body_vertices"][person]
    for layer in _LAYERS:
        out[f"{layer}_vertices"] = s[f"{layer}_vertices"][person]
    out["bone_head"] = s["bone_head"][person]
    out["bone_tail"] = s["bone_tail"][person]
    out["height_m"] = float(s["height_m"][person])
    return out


def _from_bundle(person: int) -> dict:
    path = Path(str(resources.files("vimocap").joinpath("data", _BUNDLE)))
    if not path.is_file():
        raise ValueError(f"person: the bundled body file {_BUNDLE} is missing from the package ({path})")
    b = np.load(path)
    persons = [int(p) for p in b["persons"]]
    if person not in persons:
        raise ValueError(f"person: {person} ({PERSON_NAMES[person]}) is not bundled in the package (bundled: "
                         f"{persons}) and the full MakeHuman data (shared/data/human, or $VIMOCAP_HUMAN_DATA) "
                         f"was not found")
    j = persons.index(person)
    q = float(b["position_quantum_m"])
    wq = float(b["weight_quantum"])
    out = {}
    for prefix in ("",) + tuple(f"{layer}_" for layer in _LAYERS):
        out[f"{prefix}triangles"] = b[f"{prefix}triangles"].astype(np.int64)
        out[f"{prefix}skin_indices"] = b[f"{prefix}skin_indices"].astype(np.int64)
        out[f"{prefix}skin_weights"] = b[f"{prefix}skin_weights"].astype(np.float64) * wq
        out[f"{prefix}vertex_part"] = b[f"{prefix}vertex_part"]
        out[f"{prefix}vertices"] = b[f"{prefix}vertices"][j].astype(np.float64) * q
    for k in ("bone_names", "bone_parents", "part_names", "body_hidden_by_tights", "tights_hidden_by_skirt"):
        out[k] = b[k]
    out["bone_head"] = b["bone_head"][j]
    out["bone_tail"] = b["bone_tail"][j]
    out["height_m"] = float(b["height_m"][j])
    return out


def load_human(person: int = 1, *, data_dir: str | os.PathLike | None = None) -> MeshBody:
    """The MakeHuman person ``person`` (0..5, :data:`PERSON_NAMES`) in the rest pose, in ``W``.

    data_dir: the full data folder (``body.npz``, ``subjects.npz``); None: :func:`human_data_dir`
    if found, else the package's bundle (persons :data:`BUNDLED_PERSONS` only).
    Raises ValueError for a bad index or a person that is not available.
    """
    person = _check_person(person)
    folder = Path(data_dir) if data_dir is not None else human_data_dir()
    if data_dir is not None and not (Path(data_dir) / "body.npz").is_file():
        raise ValueError(f"data_dir: expected a folder with body.npz and subjects.npz, got {folder}")
    if folder is not None:
        raw, source = _from_full(folder, person), str(folder)
    else:
        raw, source = _from_bundle(person), f"package:{_BUNDLE}"
    body = _surface("body", raw["vertices"], raw["triangles"], raw["skin_indices"], raw["skin_weights"],
                    raw["vertex_part"])
    layers = {layer: _surface(layer, raw[f"{layer}_vertices"], raw[f"{layer}_triangles"],
                              raw[f"{layer}_skin_indices"], raw[f"{layer}_skin_weights"], raw[f"{layer}_vertex_part"])
              for layer in _LAYERS}
    arr = {}
    for k in ("bone_head", "bone_tail"):
        arr[k] = makehuman_to_zup(raw[k])
        arr[k].setflags(write=False)
    parents = np.asarray(raw["bone_parents"], dtype=np.int64)
    parents.setflags(write=False)
    hid_t = np.asarray(raw["body_hidden_by_tights"], dtype=bool)
    hid_s = np.asarray(raw["tights_hidden_by_skirt"], dtype=bool)
    hid_t.setflags(write=False)
    hid_s.setflags(write=False)
    logger.info("MakeHuman person %d (%s) from %s", person, PERSON_NAMES[person], source)
    return MeshBody(person, PERSON_NAMES[person], float(raw["height_m"]), body, layers,
                    tuple(str(n) for n in raw["bone_names"]), parents, arr["bone_head"], arr["bone_tail"],
                    tuple(str(n) for n in raw["part_names"]), hid_t, hid_s, source)


# ----------------------------------------------------------------------------- bone transforms
def _check_bone_inputs(parents, head, G, root_W):
    parents = np.asarray(parents, dtype=np.int64)
    B = parents.shape[0]
    head = np.asarray(head, dtype=np.float64)
    G = np.asarray(G, dtype=np.float64)
    root_W = np.asarray(root_W, dtype=np.float64)
    if head.shape != (B, 3):
        raise ValueError(f"bone_head: expected ({B}, 3), got {head.shape}")
    if G.ndim < 3 or G.shape[-3:] != (B, 3, 3):
        raise ValueError(f"G: expected (..., {B}, 3, 3) world rotations, got {G.shape}")
    if root_W.shape != G.shape[:-3] + (3,):
        raise ValueError(f"root_W: expected {G.shape[:-3] + (3,)}, got {root_W.shape}")
    if np.any(parents >= np.arange(B)):
        raise ValueError("bone_parents: expected every parent index below its child's")
    return parents, head, G, root_W


def bone_transforms_reference(parents, bone_head, G, root_W) -> tuple[np.ndarray, np.ndarray]:
    """Skinning transforms from world rotations relative to the rest pose (NumPy).

    parents: (B,) int (-1: root); bone_head: (B, 3) rest heads, metres (``W``); G: (..., B, 3, 3)
    world rotation of each bone relative to its rest orientation; root_W: (..., 3) posed head of
    bone 0. A child's posed head is its parent's transform applied to its rest head, so bone
    lengths are kept. Returns ``(T (..., B, 3, 4), heads (..., B, 3))`` with
    ``T_b = [G_b | p_b - G_b h_b]``.
    """
    parents, head, G, root_W = _check_bone_inputs(parents, bone_head, G, root_W)
    B = parents.shape[0]
    p = np.empty(G.shape[:-3] + (B, 3))
    for b in range(B):
        a = parents[b]
        if a < 0:
            p[..., b, :] = root_W
        else:
            p[..., b, :] = p[..., a, :] + np.einsum("...ij,j->...i", G[..., a, :, :], head[b] - head[a])
    T = np.concatenate([G, (p - np.einsum("...bij,bj->...bi", G, head))[..., None]], axis=-1)
    return T, p


@njit(cache=True, nogil=True)
def _bone_kernel(parents, head, G, root, T, p):  # pragma: no cover - numba
    N = G.shape[0]
    B = parents.shape[0]
    for n in range(N):
        for b in range(B):
            a = parents[b]
            for i in range(3):
                if a < 0:
                    p[n, b, i] = root[n, i]
                else:
                    s = p[n, a, i]
                    for j in range(3):
                        s += G[n, a, i, j] * (head[b, j] - head[a, j])
                    p[n, b, i] = s
            for i in range(3):
                t = p[n, b, i]
                for j in range(3):
                    T[n, b, i, j] = G[n, b, i, j]
                    t -= G[n, b, i, j] * head[b, j]
                T[n, b, i, 3] = t


def bone_transforms(parents, bone_head, G, root_W) -> tuple[np.ndarray, np.ndarray]:
    """:func:`bone_transforms_reference` as a numba kernel (same arguments and results)."""
    parents, head, G, root_W = _check_bone_inputs(parents, bone_head, G, root_W)
    batch = G.shape[:-3]
    B = parents.shape[0]
    Gf = np.ascontiguousarray(G.reshape(-1, B, 3, 3))
    N = Gf.shape[0]
    T = np.empty((N, B, 3, 4))
    p = np.empty((N, B, 3))
    _bone_kernel(parents, np.ascontiguousarray(head), Gf, np.ascontiguousarray(root_W.reshape(N, 3)), T, p)
    return T.reshape(batch + (B, 3, 4)), p.reshape(batch + (B, 3))


# ----------------------------------------------------------------------------- skinning
def _check_skin(vertices, skin_indices, skin_weights, transforms):
    V = np.asarray(vertices, dtype=np.float64)
    idx = np.asarray(skin_indices, dtype=np.int64)
    w = np.asarray(skin_weights, dtype=np.float64)
    T = np.asarray(transforms, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"vertices: expected (V, 3), got {V.shape}")
    if idx.shape != w.shape or idx.ndim != 2 or idx.shape[0] != V.shape[0]:
        raise ValueError(f"skin_indices, skin_weights: expected both ({V.shape[0]}, K), got {idx.shape}, {w.shape}")
    if T.ndim < 3 or T.shape[-2:] != (3, 4):
        raise ValueError(f"transforms: expected (..., B, 3, 4), got {T.shape}")
    B = T.shape[-3]
    if idx.size and (idx.min() < 0 or idx.max() >= B):
        raise ValueError(f"skin_indices: expected bone indices in [0, {B}), got [{idx.min()}, {idx.max()}]")
    return V, idx, w, T


def skin_vertices_reference(vertices, skin_indices, skin_weights, transforms) -> np.ndarray:
    """Linear blend skinning (NumPy): rest vertices (V, 3), skin_indices / skin_weights (V, K),
    transforms (..., B, 3, 4) -> posed vertices (..., V, 3) (same units and frame as the inputs)."""
    V, idx, w, T = _check_skin(vertices, skin_indices, skin_weights, transforms)
    Vh = np.concatenate([V, np.ones((V.shape[0], 1))], axis=1)
    M = np.einsum("vk,...vkij->...vij", w, T[..., idx, :, :])  # blended (..., V, 3, 4)
    return np.einsum("...vij,vj->...vi", M, Vh)


@njit(cache=True, nogil=True)
def _skin_kernel(V, idx, w, T, out):  # pragma: no cover - numba
    N = T.shape[0]
    n_v = V.shape[0]
    K = idx.shape[1]
    for n in range(N):
        for v in range(n_v):
            x = V[v, 0]
            y = V[v, 1]
            z = V[v, 2]
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            for k in range(K):
                wk = w[v, k]
                if wk == 0.0:
                    continue
                M = T[n, idx[v, k]]
                a0 += wk * (M[0, 0] * x + M[0, 1] * y + M[0, 2] * z + M[0, 3])
                a1 += wk * (M[1, 0] * x + M[1, 1] * y + M[1, 2] * z + M[1, 3])
                a2 += wk * (M[2, 0] * x + M[2, 1] * y + M[2, 2] * z + M[2, 3])
            out[n, v, 0] = a0
            out[n, v, 1] = a1
            out[n, v, 2] = a2


def skin_vertices(vertices, skin_indices, skin_weights, transforms) -> np.ndarray:
    """:func:`skin_vertices_reference` as a numba kernel (same arguments and result)."""
    V, idx, w, T = _check_skin(vertices, skin_indices, skin_weights, transforms)
    batch = T.shape[:-3]
    Tf = np.ascontiguousarray(T.reshape((-1,) + T.shape[-3:]))
    out = np.empty((Tf.shape[0], V.shape[0], 3))
    _skin_kernel(np.ascontiguousarray(V), np.ascontiguousarray(idx), np.ascontiguousarray(w), Tf, out)
    return out.reshape(batch + (V.shape[0], 3))


# ----------------------------------------------------------------------------- normals
def _check_normals(vertices, triangles):
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(triangles, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"vertices: expected (V, 3), got {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"triangles: expected (T, 3), got {F.shape}")
    if F.size and (F.min() < 0 or F.max() >= V.shape[0]):
        raise ValueError(f"triangles: expected vertex indices in [0, {V.shape[0]}), got [{F.min()}, {F.max()}]")
    return V, F


def vertex_normals_reference(vertices, triangles) -> np.ndarray:
    """Unit vertex normals (V, 3): area-weighted sums of the (counter-clockwise) triangle normals
    (NumPy); (0, 0, 0) for a vertex in no triangle."""
    V, F = _check_normals(vertices, triangles)
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    n = np.zeros_like(V)
    for k in range(3):
        np.add.at(n, F[:, k], fn)
    L = np.linalg.norm(n, axis=1, keepdims=True)
    return np.where(L > 0, n / np.where(L > 0, L, 1.0), 0.0)


@njit(cache=True, nogil=True)
def _normals_kernel(V, F, n):  # pragma: no cover - numba
    n[:] = 0.0
    for t in range(F.shape[0]):
        a = F[t, 0]
        b = F[t, 1]
        c = F[t, 2]
        e1x = V[b, 0] - V[a, 0]
        e1y = V[b, 1] - V[a, 1]
        e1z = V[b, 2] - V[a, 2]
        e2x = V[c, 0] - V[a, 0]
        e2y = V[c, 1] - V[a, 1]
        e2z = V[c, 2] - V[a, 2]
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        for k in range(3):
            v = F[t, k]
            n[v, 0] += nx
            n[v, 1] += ny
            n[v, 2] += nz
    for v in range(V.shape[0]):
        L = np.sqrt(n[v, 0] ** 2 + n[v, 1] ** 2 + n[v, 2] ** 2)
        if L > 0:
            n[v, 0] /= L
            n[v, 1] /= L
            n[v, 2] /= L


def vertex_normals(vertices, triangles) -> np.ndarray:
    """:func:`vertex_normals_reference` as a numba kernel."""
    V, F = _check_normals(vertices, triangles)
    n = np.empty(V.shape)
    # read-only C views whatever the caller's arrays: one compile of the kernel
    _normals_kernel(readonly_view(np.ascontiguousarray(V)), readonly_view(np.ascontiguousarray(F)), n)
    return n
