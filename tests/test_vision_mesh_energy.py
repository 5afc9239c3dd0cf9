"""Triangle-mesh silhouettes and their image energy: numba kernels against NumPy references.

The rasteriser's edge functions are exact (vertices snapped to 1/256 pixel, int64 arithmetic),
so the kernel and the reference must agree on every pixel: the tests below demand equality, not
a tolerance for floating-point ties at edges (there are none to tolerate).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vimocap.vision.camera import Camera, intrinsic_matrix
from vimocap.vision.energy import EnergyWeights, FrameObservation
from vimocap.vision.mesh_energy import (MeshMovingBase, mesh_image_energy, mesh_image_energy_moving,
                                        mesh_image_energy_reference, mesh_moving_base)
from vimocap.vision.mesh_render import (ProjectedMesh, _edge_records, project_mesh, project_mesh_reference,
                                        render_mesh_silhouettes, render_mesh_silhouettes_reference, triangle_flags)

W, H = 96, 54


def cameras(n=3, dist=(0.02, -0.01, 0, 0, 0)):
    K = intrinsic_matrix(80.0, 80.0, W / 2 - 0.5, H / 2 - 0.5)
    out = []
    for i in range(n):
        a = 2 * np.pi * i / n + 0.3
        eye = [4.0 * np.cos(a), 4.0 * np.sin(a), 1.2]
        out.append(Camera.look_at(f"cam{i}", W, H, K, eye, [0.0, 0.0, 0.9], dist=list(dist)))
    return out


def icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit sphere: vertices (V, 3), triangles (F, 3) counter-clockwise seen from outside."""
    t = (1 + 5 ** 0.5) / 2
    V = [np.array(v, float) / np.linalg.norm(v) for v in
         ([-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
          [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1])]
    F = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6],
         [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
         [8, 6, 7], [9, 8, 1]]
    for _ in range(subdivisions):
        mid: dict = {}
        F = [f for a, b, c in F for f in _split(V, mid, a, b, c)]
    return np.array(V), np.array(F, dtype=np.int64)


def _split(V, mid, a, b, c):
    """Triangle (a, b, c) as four, its edges' midpoints pushed onto the sphere (V and mid grow)."""

    def m(i, j):
        k = (min(i, j), max(i, j))
        if k not in mid:
            x = V[i] + V[j]
            V.append(x / np.linalg.norm(x))
            mid[k] = len(V) - 1
        return mid[k]

    ab, bc, ca = m(a, b), m(b, c), m(c, a)
    return [a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]


def box() -> tuple[np.ndarray, np.ndarray]:
    """Unit cube about the origin, 12 triangles counter-clockwise seen from outside."""
    V = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    F = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    out = np.einsum("ij,ij->i", n, V[F[:, 0]]) > 0
    F[~out] = F[~out][:, ::-1]
    return V, F


def rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def posed(rng, V, n, scale=(0.25, 0.18, 0.7), spread=0.15):
    """n random poses of the mesh (V, 3): stretched to a body-sized blob about (0, 0, 0.9)."""
    return np.stack([(V * scale) @ rotation(rng).T + [0.0, 0.0, 0.9] + rng.normal(0.0, spread, 3) for _ in range(n)])


def body_and_limb():
    """A closed 'torso' blob and a closed 'arm' blob beside it: (V, F) and the arm's vertex flags."""
    Vt, Ft = icosphere(2)
    Va, Fa = icosphere(1)
    V = np.concatenate([Vt * [0.2, 0.15, 0.45] + [0.0, 0.0, 1.0], Va * [0.05, 0.05, 0.3] + [0.0, 0.3, 1.0]])
    F = np.concatenate([Ft, Fa + len(Vt)])
    arm = np.arange(len(V)) >= len(Vt)
    return V, F, arm


def observation(cams, vertices, F, chamfer=True) -> FrameObservation:
    """The silhouettes of one posed mesh (V, 3), with the distance transform of their Canny edges."""
    mask = render_mesh_silhouettes(project_mesh(vertices[None], F, cams))[0]
    edges = np.stack([cv2.Canny(m * 255, 50, 150) for m in mask])
    dt = np.stack([cv2.distanceTransform((e == 0).astype(np.uint8), cv2.DIST_L2, 3) for e in edges])
    return FrameObservation(mask, dt if chamfer else None)


def _inside_float(uv, F, ok, cull, width, height):
    """Coverage by float geometry, and each pixel's distance (px) to the nearest edge line of a
    drawn triangle: an independent check of the rule away from edges."""
    vv, uu = np.mgrid[0:height, 0:width].astype(np.float64)
    inside = np.zeros((height, width), bool)
    margin = np.full((height, width), np.inf)
    for a, b, c in F:
        if not (ok[a] and ok[b] and ok[c]):
            continue
        p = uv[[a, b, c]]
        A = (p[1, 0] - p[0, 0]) * (p[2, 1] - p[0, 1]) - (p[1, 1] - p[0, 1]) * (p[2, 0] - p[0, 0])
        if A == 0 or (cull and A > 0):
            continue
        s = np.sign(A)
        e = []
        for i in range(3):
            (x0, y0), (x1, y1) = p[i], p[(i + 1) % 3]
            E = s * ((x1 - x0) * (vv - y0) - (y1 - y0) * (uu - x0)) / np.hypot(x1 - x0, y1 - y0)
            e.append(E)
            margin = np.minimum(margin, np.abs(E))
        inside |= (e[0] >= 0) & (e[1] >= 0) & (e[2] >= 0)
    return inside, margin


# ----------------------------------------------------------------------------- projection
@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_projection_kernel_matches_reference(seed):
    rng = np.random.default_rng(seed)
    cams = cameras()
    X = rng.normal([0.0, 0.0, 0.9], 1.5, size=(4, 300, 3))
    X[:, :5] = [c.center_W for c in cams[:1]] + rng.normal(0.0, 0.05, (4, 5, 3))  # at / behind camera 0
    fast = project_mesh(X, np.zeros((0, 3), np.int64), cams)
    ref = project_mesh_reference(X, np.zeros((0, 3), np.int64), cams)
    np.testing.assert_array_equal(fast.valid, ref.valid)
    assert fast.valid.any() and not fast.valid.all()  # some far off-axis or behind: the test sees both
    np.testing.assert_allclose(fast.uv[fast.valid], ref.uv[ref.valid], atol=1e-9)
    assert np.isnan(fast.uv[~fast.valid]).all()
    np.testing.assert_allclose(fast.depth, ref.depth, atol=1e-12)
    np.testing.assert_array_equal(fast.sizes, [[W, H]] * 3)


# ----------------------------------------------------------------------------- silhouettes
_coord = st.one_of(st.floats(-15.0, 55.0), st.integers(-15, 55).map(float), st.floats(-15.0, 55.0).map(
    lambda x: round(x * 2) / 2))  # integers and halves: vertices on pixel centres and edges through them


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(_coord, _coord), min_size=3, max_size=30), st.integers(0, 2**32 - 1), st.booleans())
def test_render_kernel_matches_reference_on_random_triangles(points, seed, cull):
    """Random triangles (either winding, degenerate ones, vertices on pixel centres, outside the
    image, not valid, and far beyond it where the float path draws): kernel == reference on every
    pixel, and == the float geometry wherever a pixel centre is over 0.01 px from every edge line."""
    rng = np.random.default_rng(seed)
    uv = np.array(points, dtype=np.float64)
    V = len(uv)
    if rng.random() < 0.3:
        uv[rng.integers(V)] = rng.choice([-1, 1], 2) * rng.uniform(3e6, 1e8, 2)  # beyond the int64 path
    F = rng.integers(0, V, size=(int(rng.integers(1, 25)), 3))
    ok = rng.random(V) > 0.1
    uvn = np.where(ok[:, None], uv, np.nan)
    proj = ProjectedMesh(uvn[None, None], np.ones((1, 1, V)), ok[None, None], F, np.array([[40, 30]]))
    fast = render_mesh_silhouettes(proj, cull_back=cull)[0, 0]
    ref = render_mesh_silhouettes_reference(proj, cull_back=cull)[0, 0]
    np.testing.assert_array_equal(fast, ref)
    inside, margin = _inside_float(uv, F, ok, cull, 40, 30)
    far = margin > 0.01
    np.testing.assert_array_equal(fast[far], inside[far])


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["icosphere", "box"]))
def test_closed_mesh_silhouette_is_its_front_faces(seed, shape):
    """A closed mesh in view: the union of its front faces covers exactly the pixels of all its
    faces (every point is covered by as many front as back faces; exact arithmetic: no tie
    differs), kernel == reference, through project_mesh with distorted cameras."""
    rng = np.random.default_rng(seed)
    V, F = icosphere(3) if shape == "icosphere" else box()
    cams = cameras()
    proj = project_mesh(posed(rng, V, 3, scale=(0.4, 0.3, 0.9) if shape == "box" else (0.25, 0.18, 0.7)), F, cams)
    assert proj.valid.all()
    front = render_mesh_silhouettes(proj, cull_back=True)
    both = render_mesh_silhouettes(proj, cull_back=False)
    np.testing.assert_array_equal(front, both)
    assert front.reshape(3, 3, -1).sum(axis=-1).min() > 30  # each view shows the mesh
    np.testing.assert_array_equal(front, render_mesh_silhouettes_reference(proj, cull_back=True))
    np.testing.assert_array_equal(both, render_mesh_silhouettes_reference(proj, cull_back=False))
    # reversed winding: the faces drawn are the far ones, whose union is the same outline
    rev = ProjectedMesh(proj.uv, proj.depth, proj.valid, F[:, ::-1], proj.sizes)
    np.testing.assert_array_equal(render_mesh_silhouettes(rev, cull_back=True), front)
    # half the faces away: an open mesh, whose front faces no longer cover what its back faces do
    half = ProjectedMesh(proj.uv, proj.depth, proj.valid, F[: len(F) // 2], proj.sizes)
    assert not np.array_equal(render_mesh_silhouettes(half, cull_back=True),
                              render_mesh_silhouettes(half, cull_back=False))


def test_convention_front_face_orientation():
    """A counter-clockwise (outward normal towards the camera) triangle is a front face: negative
    signed area in OpenCV pixels (v down), drawn with cull_back; the reversed winding is not."""
    cam = Camera("c", W, H, intrinsic_matrix(60.0, 60.0, W / 2 - 0.5, H / 2 - 0.5), None)  # R_CW = I: looks along +z
    X = np.array([[-0.5, -0.3, 2.0], [0.5, -0.3, 2.0], [0.0, 0.5, 2.0]])
    facing = np.array([[0, 2, 1]])
    n = np.cross(X[2] - X[0], X[1] - X[0])
    assert n[2] < 0 and n @ X[0] < 0  # (0, 2, 1) has its normal towards the camera at the origin
    proj = project_mesh(X[None], facing, [cam])
    uv = proj.uv[0, 0]
    A = (uv[2, 0] - uv[0, 0]) * (uv[1, 1] - uv[0, 1]) - (uv[2, 1] - uv[0, 1]) * (uv[1, 0] - uv[0, 0])
    assert A < 0
    front = render_mesh_silhouettes(proj, cull_back=True)[0, 0]
    assert front.sum() > 200
    back = ProjectedMesh(proj.uv, proj.depth, proj.valid, facing[:, ::-1], proj.sizes)
    assert render_mesh_silhouettes(back, cull_back=True).sum() == 0
    np.testing.assert_array_equal(render_mesh_silhouettes(back, cull_back=False)[0, 0], front)
    assert render_mesh_silhouettes_reference(back, cull_back=True).sum() == 0
    # the pixels drawn are those inside the projected triangle (away from its edges)
    inside, margin = _inside_float(uv, facing, [True] * 3, True, W, H)
    np.testing.assert_array_equal(front[margin > 0.01], inside[margin > 0.01])
    assert front[int(round(uv[:, 1].mean())), int(round(uv[:, 0].mean()))] == 1


def test_vertex_behind_the_camera_skips_its_triangles():
    cam = Camera("c", W, H, intrinsic_matrix(60.0, 60.0, W / 2 - 0.5, H / 2 - 0.5), None)
    X = np.array([[-0.5, -0.3, 2.0], [0.5, -0.3, 2.0], [0.0, 0.5, 2.0], [0.6, 0.4, -0.5]])
    F = np.array([[0, 2, 1], [1, 2, 3]])
    proj = project_mesh(X[None], F, [cam])
    np.testing.assert_array_equal(proj.valid[0, 0], [True, True, True, False])
    assert proj.depth[0, 0, 3] == pytest.approx(-0.5)
    one = render_mesh_silhouettes(project_mesh(X[None], F[:1], [cam]), cull_back=False)
    for cull in (True, False):
        np.testing.assert_array_equal(render_mesh_silhouettes(proj, cull_back=cull), one)
        np.testing.assert_array_equal(render_mesh_silhouettes_reference(proj, cull_back=cull), one)
    assert one.sum() > 200


@pytest.mark.parametrize("which", ["icosphere", "box", "body_and_limb"])
def test_fixture_meshes_are_closed_and_outward(which):
    """The meshes the tests rely on: each edge used twice, in opposite directions, and every
    triangle counter-clockwise seen from outside (its normal away from its blob's centre)."""
    if which == "body_and_limb":
        V, F, arm = body_and_limb()
        part = arm[F[:, 0]]
    else:
        V, F = icosphere(2) if which == "icosphere" else box()
        part = np.zeros(len(F), bool)
    directed = {(int(a), int(b)) for t in F for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0]))}
    assert len(directed) == 3 * len(F) and all((b, a) in directed for a, b in directed)
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    for k in np.unique(part):
        sel = part == k
        centre = V[np.unique(F[sel])].mean(axis=0)
        assert np.all(np.einsum("ij,ij->i", n[sel], V[F[sel, 0]] - centre) > 0)


def test_triangle_flags():
    F = np.array([[0, 1, 2], [2, 3, 4], [4, 5, 0]])
    np.testing.assert_array_equal(triangle_flags(np.array([0, 0, 0, 1, 0, 0], bool), F), [False, True, False])
    np.testing.assert_array_equal(triangle_flags(np.array([1, 0, 0, 0, 0, 0], bool), F), [True, False, True])
    with pytest.raises(ValueError, match="vertex_flags"):
        triangle_flags(np.zeros(6), F)
    with pytest.raises(ValueError, match="triangles"):
        triangle_flags(np.zeros(4, bool), F)


# ----------------------------------------------------------------------------- energy
@settings(max_examples=8, deadline=None)
@given(st.integers(0, 2**32 - 1), st.booleans(), st.booleans())
def test_energy_kernel_matches_reference(seed, chamfer, cull):
    rng = np.random.default_rng(seed)
    cams = cameras(int(rng.integers(2, 4)))
    V, F = icosphere(2)
    X = posed(rng, V, 12)
    X[-4:] += rng.uniform(-3.0, 3.0, (4, 1, 3)) * [1.0, 1.0, 0.4]  # across the image borders
    obs = observation(cams, X[0], F, chamfer)
    proj = project_mesh(X, F, cams)
    sil = render_mesh_silhouettes(proj, cull_back=cull)
    assert sil[..., [0, -1], :].any() or sil[..., [0, -1]].any()
    w = EnergyWeights(silhouette=1.0, chamfer=0.5)
    fast, terms = mesh_image_energy(proj, obs, w, cull_back=cull, return_terms=True)
    np.testing.assert_allclose(fast, mesh_image_energy_reference(proj, obs, w, cull_back=cull), atol=1e-12)
    np.testing.assert_allclose(fast, (terms[..., 0] + 0.5 * terms[..., 1]).mean(axis=1), atol=1e-12)
    # particle 0 is the observation: its silhouette term is 0 and it beats the others
    assert np.all(terms[0, :, 0] == 0.0)
    assert np.all(fast[1:] > fast[0])
    if not chamfer:
        assert np.all(terms[..., 1] == 0.0)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**32 - 1), st.booleans(), st.sampled_from(["limb", "cap"]))
def test_moving_energy_matches_the_full_kernel(seed, chamfer, which):
    """Particles that differ only in the moving vertices (an arm blob beside the body, or the
    top cap of one blob, its triangles sharing vertices with the held ones): the held triangles
    drawn once give the full kernel's energies, also where the moving part crosses the body or
    leaves the image, with the base built here or given."""
    rng = np.random.default_rng(seed)
    cams = cameras()
    if which == "limb":
        V, F, vmove = body_and_limb()
    else:
        V, F = icosphere(3)
        V = V * [0.2, 0.15, 0.6] + [0.0, 0.0, 0.9]
        vmove = V[:, 2] > 1.2
    tri_moving = triangle_flags(vmove, F)
    assert 0 < tri_moving.sum() < len(F)
    obs = observation(cams, V, F, chamfer)
    X = np.repeat(V[None], 12, axis=0)
    shift = rng.normal(0.0, 0.3, (12, 3))
    shift[0] = 0.0
    X[:, vmove] += shift[:, None]
    X[5, vmove] += [0.0, 0.0, 3.0]  # out of view
    X[6, vmove] = V[vmove] + cams[0].unproject(np.array([W - 1.0, 20.0]), 4.0) - V[vmove].mean(axis=0)  # on a border
    w = EnergyWeights(silhouette=1.0, chamfer=0.5)
    proj = project_mesh(X, F, cams)
    assert render_mesh_silhouettes(proj)[6, 0, :, -1].any()
    for cull in (True, False):
        full, tf = mesh_image_energy(proj, obs, w, cull_back=cull, return_terms=True)
        fast, tm = mesh_image_energy_moving(proj, obs, tri_moving, w, cull_back=cull, return_terms=True)
        np.testing.assert_allclose(fast, full, atol=1e-12)
        np.testing.assert_allclose(tm, tf, atol=1e-12)
    assert np.ptp(full) > 0  # the particles do differ
    # the held triangles rendered once, from another pose with the same held part, serve every call
    held = V.copy()
    held[vmove] += [0.1, -0.2, 0.05]
    base = mesh_moving_base(project_mesh(held[None], F, cams), obs, tri_moving, w)
    assert isinstance(base, MeshMovingBase) and base.cull_back
    full = mesh_image_energy(proj, obs, w)
    for part in (slice(0, 5), slice(5, 12)):
        np.testing.assert_allclose(mesh_image_energy_moving(project_mesh(X[part], F, cams), obs, tri_moving, w,
                                                            base=base), full[part], atol=1e-12)
    with pytest.raises(ValueError, match="tri_moving"):
        mesh_image_energy_moving(proj, obs, tri_moving[:-1], w)
    with pytest.raises(ValueError, match="base"):
        mesh_image_energy_moving(proj, obs, ~tri_moving, w, base=base)
    with pytest.raises(ValueError, match="base"):
        mesh_image_energy_moving(proj, obs, tri_moving, w, base=base, cull_back=False)
    with pytest.raises(ValueError, match="base"):
        mesh_image_energy_moving(proj, obs, tri_moving, w, base=base._replace(base=base.base[:, :-1]))
    with pytest.raises(ValueError, match="base"):  # the base of another mesh with as many triangles
        mesh_image_energy_moving(proj, obs, tri_moving, w, base=base._replace(triangles=base.triangles[:, ::-1]))
    with pytest.raises(ValueError, match="MeshMovingBase"):
        mesh_image_energy_moving(proj, obs, tri_moving, w, base=tuple(base))
    # what every call draws, found once with the base: the moving triangles, their vertices, their edges
    np.testing.assert_array_equal(base.moving, np.flatnonzero(tri_moving))
    np.testing.assert_array_equal(base.vmoving, np.unique(F[tri_moving]))
    assert base.vmoving.dtype == np.int64
    moved_edges = {(int(min(a, b)), int(max(a, b))) for t in np.flatnonzero(tri_moving)
                   for a, b in ((F[t, 0], F[t, 1]), (F[t, 1], F[t, 2]), (F[t, 2], F[t, 0]))}
    ev, _ec = _edge_records(np.ascontiguousarray(F, dtype=np.int64))
    assert {(int(a), int(b)) for a, b in ev[base.emoving]} == moved_edges


def test_energy_of_nothing_in_view_and_of_an_empty_observation():
    cams = cameras(2)
    V, F = icosphere(2)
    X = posed(np.random.default_rng(3), V, 1, spread=0.0)
    obs = observation(cams, X[0], F)
    # the mesh far above or below every camera's view: no pixel drawn
    # (or collapsed onto camera 0's centre: behind it, and a point for the other)
    away = np.concatenate([X + [0.0, 0.0, 30.0], X - [0.0, 0.0, 30.0], X * 0.0 + cams[0].center_W])
    proj = project_mesh(away, F, cams)
    w = EnergyWeights(silhouette=1.0, chamfer=0.5)
    e, terms = mesh_image_energy(proj, obs, w, return_terms=True)
    assert render_mesh_silhouettes(proj).sum() == 0
    np.testing.assert_array_equal(terms, np.ones_like(terms))
    np.testing.assert_allclose(e, 1.5, atol=1e-15)
    np.testing.assert_allclose(mesh_image_energy_reference(proj, obs, w), 1.5, atol=1e-15)
    # an empty observed mask: only the model's own pixels disagree, e_sil = 1/2
    empty = FrameObservation(np.zeros_like(obs.masks), obs.edge_dt)
    proj = project_mesh(X, F, cams)
    e, terms = mesh_image_energy(proj, empty, w, return_terms=True)
    np.testing.assert_allclose(terms[..., 0], 0.5, atol=1e-15)
    np.testing.assert_allclose(e, mesh_image_energy_reference(proj, empty, w), atol=1e-12)
    tri_moving = np.zeros(len(F), bool)
    tri_moving[:100] = True
    np.testing.assert_allclose(mesh_image_energy_moving(proj, empty, tri_moving, w), e, atol=1e-12)


def test_validation():
    cams = cameras(2)
    V, F = box()
    with pytest.raises(ValueError, match="vertices_W"):
        project_mesh(V, F, cams)
    with pytest.raises(ValueError, match="triangles"):
        project_mesh(V[None], F + 1, cams)
    with pytest.raises(ValueError, match="triangles"):
        project_mesh(V[None], F.astype(float), cams)
    with pytest.raises(ValueError, match="cameras"):
        project_mesh(V[None], F, [])
    proj = project_mesh(V[None] + [0.0, 0.0, 0.9], F, cams)
    with pytest.raises(ValueError, match="valid"):
        ProjectedMesh(proj.uv, proj.depth, proj.valid[:, :1], proj.triangles, proj.sizes)
    with pytest.raises(ValueError, match="sizes"):
        ProjectedMesh(proj.uv, proj.depth, proj.valid, proj.triangles, proj.sizes[:1])
    with pytest.raises(ValueError, match="cameras"):
        mesh_image_energy(proj, FrameObservation(np.zeros((3, H, W), np.uint8)))
    with pytest.raises(ValueError, match="masks are"):
        mesh_image_energy(proj, FrameObservation(np.zeros((2, H + 1, W), np.uint8)))
    with pytest.raises(ValueError, match="proj"):
        mesh_image_energy(object(), FrameObservation(np.zeros((2, H, W), np.uint8)))
    with pytest.raises(ValueError, match="obs"):
        mesh_image_energy(proj, np.zeros((2, H, W), np.uint8))
    other = Camera.look_at("x", W + 2, H, intrinsic_matrix(80.0, 80.0, W / 2, H / 2), [4.0, 0.0, 1.0], [0, 0, 1])
    with pytest.raises(ValueError, match="differ in size"):
        render_mesh_silhouettes(project_mesh(V[None] + [0.0, 0.0, 0.9], F, [cams[0], other]))


def test_convention_tie_rule_partitions_shared_edges():
    """Pixel centres on edges: a square with corners on pixel centres, split along a diagonal that
    passes through centres, is covered once (each centre on the diagonal goes to one triangle) and
    exactly over its area: columns 1..10 (its right edge, not its left) and rows 2..11 (its top
    edge, not its bottom), the centre taken a hair left of and below itself."""
    uv = np.array([[0.0, 2.0], [10.0, 2.0], [10.0, 12.0], [0.0, 12.0]])
    F = np.array([[0, 2, 1], [0, 3, 2]])  # clockwise in (u, v): front faces
    proj = ProjectedMesh(uv[None, None], np.ones((1, 1, 4)), np.ones((1, 1, 4), bool), F, np.array([[16, 16]]))
    one = [render_mesh_silhouettes(ProjectedMesh(proj.uv, proj.depth, proj.valid, F[k:k + 1], proj.sizes))[0, 0]
           for k in range(2)]
    assert not np.any(one[0] & one[1])  # the diagonal's centres are in exactly one of them
    # vertices snap to the nearest 1/256 pixel (halves up): 10 - 0.45/256 is 10, on the centres
    def right_edge_at(u):
        moved = proj.uv.copy()
        moved[..., 1:3, 0] = u
        return ProjectedMesh(moved, proj.depth, proj.valid, F, proj.sizes)

    np.testing.assert_array_equal(render_mesh_silhouettes(right_edge_at(10 - 0.45 / 256)), render_mesh_silhouettes(proj))
    for render in (render_mesh_silhouettes, render_mesh_silhouettes_reference):
        np.testing.assert_array_equal(render(right_edge_at(10 - 0.55 / 256))[0, 0, :, 10], 0)  # at 10 - 1/256
    both = render_mesh_silhouettes(proj)[0, 0]
    np.testing.assert_array_equal(both, one[0] | one[1])
    expect = np.zeros((16, 16), np.uint8)
    expect[2:12, 1:11] = 1
    np.testing.assert_array_equal(both, expect)
    np.testing.assert_array_equal(render_mesh_silhouettes_reference(proj)[0, 0], expect)
    for k in range(2):
        sub = ProjectedMesh(proj.uv, proj.depth, proj.valid, F[k:k + 1], proj.sizes)
        np.testing.assert_array_equal(render_mesh_silhouettes_reference(sub)[0, 0], one[k])
