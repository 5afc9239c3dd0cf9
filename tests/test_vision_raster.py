"""The z-buffer triangle rasteriser: numba kernel against the NumPy reference, and its geometry."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vimocap.vision.camera import Camera, intrinsic_matrix
from vimocap.vision.raster import project_vertices, rasterize, rasterize_reference

W, H = 48, 36


def _random_mesh(rng, n_tri):
    V = 3 * n_tri
    uv = np.stack([rng.uniform(-8, W + 8, V), rng.uniform(-8, H + 8, V)], axis=1)
    z = rng.uniform(0.5, 5.0, V)
    z[rng.random(V) < 0.03] = -1.0  # a few vertices behind the camera
    F = rng.permutation(V).reshape(n_tri, 3)
    return uv, z, F


@settings(max_examples=40)
@given(seed=st.integers(0, 2**32 - 1), n_tri=st.integers(1, 25), cull=st.booleans())
def test_kernel_matches_reference(seed, n_tri, cull):
    rng = np.random.default_rng(seed)
    uv, z, F = _random_mesh(rng, n_tri)
    a = rasterize(uv, z, F, W, H, cull_back=cull)
    b = rasterize_reference(uv, z, F, W, H, cull_back=cull)
    # same arithmetic: pixels may differ only by floating-point ties at edges; allow 0.5 % of them
    differ = a.triangle != b.triangle
    assert differ.mean() <= 0.005
    same = ~differ & a.mask
    np.testing.assert_allclose(a.depth[same], b.depth[same], rtol=1e-12)
    np.testing.assert_allclose(a.bary[same], b.bary[same], atol=1e-6)
    np.testing.assert_array_equal(a.box, b.box) if not differ.any() else None
    np.testing.assert_allclose(a.bary[a.mask].sum(axis=-1), 1.0, atol=1e-5)


def test_one_triangle_covers_the_pixels_inside_it():
    uv = np.array([[5.2, 4.7], [30.6, 8.1], [12.3, 29.9]])
    z = np.array([2.0, 2.0, 2.0])
    r = rasterize(uv, z, [[0, 1, 2]], W, H)
    vv, uu = np.mgrid[0:H, 0:W]
    P = np.stack([uu, vv], axis=-1).astype(float)

    def side(p, a, b):
        return (b[0] - a[0]) * (p[..., 1] - a[1]) - (b[1] - a[1]) * (p[..., 0] - a[0])

    s = [side(P, uv[i], uv[(i + 1) % 3]) for i in range(3)]
    inside = ((s[0] >= 0) & (s[1] >= 0) & (s[2] >= 0)) | ((s[0] <= 0) & (s[1] <= 0) & (s[2] <= 0))
    np.testing.assert_array_equal(r.mask, inside)
    np.testing.assert_allclose(r.depth[r.mask], 2.0)  # fronto-parallel: constant depth
    vs, us = np.nonzero(inside)
    np.testing.assert_array_equal(r.box, [us.min(), us.max(), vs.min(), vs.max()])
    # barycentric weights reproduce the pixel position (affine at constant depth)
    rec = np.einsum("hwk,kc->hwc", r.bary.astype(float), uv)[r.mask]
    np.testing.assert_allclose(rec, P[r.mask], atol=1e-4)


def test_nearer_triangle_wins_and_perspective_depth():
    uv = np.array([[0.0, 0.0], [40.0, 0.0], [0.0, 30.0], [0.0, 0.0], [40.0, 0.0], [0.0, 30.0]])
    z = np.array([3.0, 3.0, 3.0, 1.0, 1.0, 1.0])
    r = rasterize(uv, z, [[0, 1, 2], [3, 4, 5]], W, H)
    assert np.all(r.triangle[r.mask] == 1)
    # a slanted triangle: 1/z interpolates linearly across the image
    uv2 = np.array([[0.0, 0.0], [40.0, 0.0], [0.0, 30.0]])
    z2 = np.array([1.0, 4.0, 1.0])
    r2 = rasterize(uv2, z2, [[0, 1, 2]], W, H)
    u = np.arange(W)[None, :].repeat(H, 0)
    expect = 1.0 / (1.0 + (u / 40.0) * (1.0 / 4.0 - 1.0))
    np.testing.assert_allclose(r2.depth[r2.mask], expect[r2.mask], rtol=1e-9)


def test_back_faces_of_a_closed_mesh_are_culled():
    # a cube (counter-clockwise outward triangles) seen by a camera: culling does not change the image
    c = np.array([[x, y, z] for x in (-0.3, 0.3) for y in (-0.3, 0.3) for z in (0.7, 1.3)])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    F = np.array([t for a, b, cc, d in quads for t in ((a, b, cc), (a, cc, d))])
    # orient every triangle outwards
    cen = c.mean(axis=0)
    for i, (a, b, cc) in enumerate(F):
        n = np.cross(c[b] - c[a], c[cc] - c[a])
        if n @ (c[a] - cen) < 0:
            F[i] = (a, cc, b)
    cam = Camera.look_at("c", W, H, intrinsic_matrix(80.0, 80.0, W / 2, H / 2), [3.0, 1.5, 2.2], [0.0, 0.0, 1.0])
    uv, z = project_vertices(cam, c)
    full = rasterize(uv, z, F, W, H)
    culled = rasterize(uv, z, F, W, H, cull_back=True)
    np.testing.assert_array_equal(full.mask, culled.mask)
    np.testing.assert_allclose(full.depth[full.mask], culled.depth[culled.mask])
    assert full.mask.sum() > 100
    # culling the front faces instead (reversed winding) leaves the far faces, which are deeper
    back = rasterize(uv, z, F[:, ::-1], W, H, cull_back=True)
    assert np.all(back.depth[back.mask] >= full.depth[back.mask] - 1e-12)


def test_validation():
    with pytest.raises(ValueError, match="uv"):
        rasterize(np.zeros((3, 3)), np.ones(3), [[0, 1, 2]], W, H)
    with pytest.raises(ValueError, match="z"):
        rasterize(np.zeros((3, 2)), np.ones(4), [[0, 1, 2]], W, H)
    with pytest.raises(ValueError, match="triangles"):
        rasterize(np.zeros((3, 2)), np.ones(3), [[0, 1, 3]], W, H)
    with pytest.raises(ValueError, match="width"):
        rasterize(np.zeros((3, 2)), np.ones(3), [[0, 1, 2]], 0, H)
