"""The MakeHuman body: loading (bundle and full data), LBS and normals kernels against NumPy references."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import vimocap.body.mesh as mesh
from vimocap.body.mesh import (
    BUNDLED_PERSONS,
    bone_transforms,
    bone_transforms_reference,
    load_human,
    skin_vertices,
    skin_vertices_reference,
    vertex_normals,
    vertex_normals_reference,
)


@pytest.fixture(scope="module")
def bundled():
    old = mesh.human_data_dir
    mesh.human_data_dir = lambda: None
    try:
        return load_human(1)
    finally:
        mesh.human_data_dir = old


def _random_rig(rng, B):
    parents = np.array([-1] + [int(rng.integers(0, b)) for b in range(1, B)])
    head = rng.normal(scale=0.3, size=(B, 3))
    return parents, head


@settings(max_examples=30)
@given(seed=st.integers(0, 2**32 - 1), V=st.integers(1, 40), B=st.integers(1, 8), K=st.integers(1, 4),
       N=st.integers(1, 3))
def test_skinning_kernel_matches_reference(seed, V, B, K, N):
    rng = np.random.default_rng(seed)
    verts = rng.normal(size=(V, 3))
    idx = rng.integers(0, B, size=(V, K))
    w = rng.random((V, K))
    w[rng.random((V, K)) < 0.2] = 0.0
    w[:, 0] += 1e-3
    w /= w.sum(axis=1, keepdims=True)
    parents, head = _random_rig(rng, B)
    G = Rotation.random(N * B, random_state=seed % (2**31)).as_matrix().reshape(N, B, 3, 3)
    root = rng.normal(size=(N, 3))
    T, p = bone_transforms(parents, head, G, root)
    T_ref, p_ref = bone_transforms_reference(parents, head, G, root)
    np.testing.assert_allclose(T, T_ref, atol=1e-12)
    np.testing.assert_allclose(p, p_ref, atol=1e-12)
    np.testing.assert_allclose(skin_vertices(verts, idx, w, T), skin_vertices_reference(verts, idx, w, T), atol=1e-12)
    # bone lengths are kept: each posed head is its parent's rotation of the rest offset
    for b in range(1, B):
        a = parents[b]
        np.testing.assert_allclose(np.linalg.norm(p[:, b] - p[:, a], axis=-1), np.linalg.norm(head[b] - head[a]),
                                   atol=1e-12)


def test_identity_pose_gives_the_rest_mesh(bundled):
    body = bundled.body
    B = len(bundled.bone_names)
    T, _ = bone_transforms(bundled.bone_parents, bundled.bone_head, np.tile(np.eye(3), (B, 1, 1)),
                           bundled.bone_head[0])
    np.testing.assert_allclose(skin_vertices(body.vertices, body.skin_indices, body.skin_weights, T), body.vertices,
                               atol=1e-12)
    # a rigid motion of every bone moves the mesh rigidly
    R = Rotation.from_rotvec([0.3, -0.2, 1.0]).as_matrix()
    T2, _ = bone_transforms(bundled.bone_parents, bundled.bone_head, np.tile(R, (B, 1, 1)), [1.0, 2.0, 0.5])
    moved = skin_vertices(body.vertices, body.skin_indices, body.skin_weights, T2)
    np.testing.assert_allclose(moved, (body.vertices - bundled.bone_head[0]) @ R.T + [1.0, 2.0, 0.5], atol=1e-9)


@settings(max_examples=20)
@given(seed=st.integers(0, 2**32 - 1), V=st.integers(3, 30), T=st.integers(1, 40))
def test_normals_kernel_matches_reference(seed, V, T):
    rng = np.random.default_rng(seed)
    verts = rng.normal(size=(V, 3))
    F = np.stack([rng.choice(V, 3, replace=False) for _ in range(T)])
    np.testing.assert_allclose(vertex_normals(verts, F), vertex_normals_reference(verts, F), atol=1e-9)


def test_body_normals_point_outwards(bundled):
    body = bundled.body
    n = vertex_normals(body.vertices, body.triangles)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    # the torso at hip height: normals point away from the body's vertical axis
    V = body.vertices
    ring = (np.abs(V[:, 2] - 0.95) < 0.01) & (body.vertex_part == bundled.part_index("torso"))
    c = V[ring].mean(axis=0)
    radial = (V[ring] - c)[:, :2]
    assert np.mean(np.einsum("ij,ij->i", n[ring, :2], radial) > 0) > 0.95


def test_bundle_has_the_documented_contents(bundled):
    assert bundled.source.startswith("package:")
    assert bundled.body.vertices.shape == (13380, 3) and bundled.body.triangles.shape == (26756, 3)
    assert len(bundled.bone_names) == 163 and bundled.bone_parents[0] == -1
    assert set(bundled.layers) == {"tights", "skirt", "eyes"}
    np.testing.assert_allclose(bundled.body.skin_weights.sum(axis=1), 1.0, atol=1e-12)
    assert 1.60 < bundled.height_m < 1.70
    assert 1 in BUNDLED_PERSONS and 4 in BUNDLED_PERSONS


def test_bundle_agrees_with_the_full_data(shared_data, bundled):
    full = load_human(1, data_dir=shared_data / "human")
    assert full.source == str(shared_data / "human")
    np.testing.assert_allclose(bundled.body.vertices, full.body.vertices, atol=6e-5)  # 0.1 mm quantum
    np.testing.assert_allclose(bundled.body.skin_weights, full.body.skin_weights, atol=2e-5)
    np.testing.assert_array_equal(bundled.body.triangles, full.body.triangles)
    np.testing.assert_array_equal(bundled.body.skin_indices, full.body.skin_indices)
    np.testing.assert_allclose(bundled.bone_head, full.bone_head, atol=1e-6)
    for k in ("tights", "skirt", "eyes"):
        np.testing.assert_allclose(bundled.layers[k].vertices, full.layers[k].vertices, atol=6e-5)
    for p in range(6):  # every person of the full data loads, soles on the floor
        h = load_human(p, data_dir=shared_data / "human")
        assert abs(h.body.vertices[:, 2].min()) < 1e-6
        assert abs(h.body.vertices[:, 2].max() - h.height_m) < 1e-4


def test_garment_surfaces(bundled):
    none = bundled.surfaces("none")
    tights = bundled.surfaces("tights")
    skirt = bundled.surfaces("skirt")
    assert [s.name for s in none] == ["body", "eyes"]
    assert [s.name for s in tights] == ["body", "tights", "eyes"]
    assert [s.name for s in skirt] == ["body", "tights", "skirt", "eyes"]
    assert len(tights[0].triangles) < len(none[0].triangles)  # skin under the stocking dropped
    assert len(skirt[1].triangles) < len(tights[1].triangles)


def test_validation(bundled):
    with pytest.raises(ValueError, match="person"):
        load_human(6)
    with pytest.raises(ValueError, match="person"):
        load_human(True)
    old = mesh.human_data_dir
    mesh.human_data_dir = lambda: None
    try:
        with pytest.raises(ValueError, match="not bundled"):
            load_human(0)
    finally:
        mesh.human_data_dir = old
    with pytest.raises(ValueError, match="data_dir"):
        load_human(1, data_dir="/nonexistent/folder")
    with pytest.raises(ValueError, match="garment"):
        bundled.surfaces("cape")
    with pytest.raises(ValueError, match="transforms"):
        skin_vertices(np.zeros((2, 3)), np.zeros((2, 1), int), np.ones((2, 1)), np.zeros((3, 3, 3)))
    with pytest.raises(ValueError, match="skin_indices"):
        skin_vertices(np.zeros((2, 3)), np.full((2, 1), 5), np.ones((2, 1)), np.zeros((3, 3, 4)))
    with pytest.raises(ValueError, match="G"):
        bone_transforms(bundled.bone_parents, bundled.bone_head, np.zeros((4, 3, 3)), np.zeros(3))
    with pytest.raises(ValueError, match="bone"):
        bundled.bone_index("tail")
