"""Convention: MakeHuman's Y-up frame (faces +Z, +X = the person's left) becomes vimocap's Z-up ``W``
(faces +x, +y = left) at load, by :func:`vimocap.body.mesh.makehuman_to_zup`."""

from __future__ import annotations

import numpy as np
import pytest

from vimocap.body.mesh import R_ZUP_MAKEHUMAN, load_human, makehuman_to_zup


def test_convention_makehuman_axes():
    np.testing.assert_array_equal(makehuman_to_zup([0.0, 1.0, 0.0]), [0.0, 0.0, 1.0])  # up
    np.testing.assert_array_equal(makehuman_to_zup([0.0, 0.0, 1.0]), [1.0, 0.0, 0.0])  # forward
    np.testing.assert_array_equal(makehuman_to_zup([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0])  # the person's left
    assert np.linalg.det(R_ZUP_MAKEHUMAN) == pytest.approx(1.0)
    np.testing.assert_allclose(R_ZUP_MAKEHUMAN @ R_ZUP_MAKEHUMAN.T, np.eye(3))
    pts = np.random.default_rng(0).normal(size=(4, 5, 3))
    np.testing.assert_allclose(makehuman_to_zup(pts), np.einsum("ij,...j->...i", R_ZUP_MAKEHUMAN, pts))
    with pytest.raises(ValueError, match="points_mh"):
        makehuman_to_zup(np.zeros((3, 2)))


def test_convention_makehuman_body_in_world():
    h = load_human(1)
    V = h.body.vertices
    assert abs(V[:, 2].min()) < 1e-6  # soles on the floor z = 0, Z up
    head = h.bone_head[h.bone_index("head")]
    assert head[2] > 1.4
    eye = h.bone_head[h.bone_index("eye.L")]
    assert eye[0] > head[0]  # the eyes are in front: the body faces +x
    assert h.bone_head[h.bone_index("upperarm01.L")][1] > 0.1  # left arm at +y
    assert h.bone_head[h.bone_index("upperarm01.R")][1] < -0.1
    F = h.body.triangles
    vol = np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6.0
    assert 0.045 < vol < 0.065  # positive: triangles stay counter-clockwise seen from outside (litres / 1000)
