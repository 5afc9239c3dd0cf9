"""The Camera model: projection (NumPy reference, numba kernel, cv2.projectPoints), back-projection,
validity masks, resizing, triangulation and validation."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vimocap.geometry import exp_so3
from vimocap.vision import Camera, intrinsic_matrix, triangulate
from vimocap.vision.camera import _NUMBA_MIN_POINTS, project_points_reference

K = intrinsic_matrix(1680.0, 1675.0, 540.0, 955.0)
D5 = np.array([-0.05, 0.14, 0.0006, 0.0007, -0.02])
D8 = np.array([0.3, -0.1, 0.001, -0.0005, 0.02, 0.4, -0.05, 0.01])


def _camera(dist=D5, seed=0) -> Camera:
    rng = np.random.default_rng(seed)
    R = exp_so3(rng.normal(size=3))
    return Camera("cam", 1088, 1920, K, dist, R, rng.normal(size=3))


def _points_in_front(cam: Camera, n: int, rng, spread=0.4) -> np.ndarray:
    """World points in front of ``cam`` within about +-spread of its optical axis (normalised)."""
    xy = rng.uniform(-spread, spread, (n, 2))
    z = rng.uniform(0.5, 8.0, n)
    return cam.camera_to_world(np.column_stack([xy * z[:, None], z]))


def _cv2_project(cam: Camera, pts: np.ndarray) -> np.ndarray:
    return cv2.projectPoints(pts.reshape(-1, 3), cam.rvec, cam.t_CW, cam.K, cam.dist)[0].reshape(-1, 2)


@pytest.mark.parametrize("dist", [None, D5, D8], ids=["none", "k5", "rational"])
@pytest.mark.parametrize("n", [7, _NUMBA_MIN_POINTS + 5], ids=["numpy", "numba"])
def test_project_matches_cv2(dist, n):
    cam = _camera(dist)
    pts = _points_in_front(cam, n, np.random.default_rng(1))
    uv, ok = cam.project_with_mask(pts)
    assert ok.all()
    np.testing.assert_allclose(uv, _cv2_project(cam, pts), rtol=0, atol=1e-8)



@pytest.mark.parametrize("n", [7, _NUMBA_MIN_POINTS + 5], ids=["numpy", "numba"])
def test_project_numpy_matches_project_at_any_batch_size(n):
    cam = _camera(D8)
    rng = np.random.default_rng(3)
    pts = rng.normal(scale=3.0, size=(n, 3))  # some behind the camera, some far off axis
    pts[::5] = np.nan  # NaN points project to NaN
    got, want = cam.project_numpy(pts.reshape(1, n, 3)), cam.project(pts)
    assert got.shape == (1, n, 2)
    np.testing.assert_array_equal(np.isnan(got[0]), np.isnan(want))
    np.testing.assert_allclose(got[0], want, rtol=1e-12, atol=1e-7)
    assert np.isfinite(want).any() and np.isnan(want).any()

def test_numba_kernel_matches_numpy_reference_batched():
    cam = _camera(D8)
    rng = np.random.default_rng(2)
    pts = rng.normal(scale=3.0, size=(3, 2000, 3))  # some behind the camera, some far off axis
    uv_fast, ok_fast = cam.project_with_mask(pts)
    uv_ref, ok_ref = project_points_reference(cam.world_to_camera(pts), cam.K, cam.dist, cam.max_r2)
    assert uv_fast.shape == (3, 2000, 2) and ok_fast.shape == (3, 2000)
    np.testing.assert_array_equal(ok_fast, ok_ref)
    assert 0 < ok_fast.sum() < ok_fast.size
    np.testing.assert_allclose(uv_fast[ok_fast], uv_ref[ok_ref], rtol=1e-12, atol=1e-7)
    assert np.all(np.isnan(uv_fast[~ok_fast]))
    # Both paths agree on small batches too (the public method switches by size).
    small, _ = cam.project_with_mask(pts[0, :10])
    np.testing.assert_allclose(small, uv_fast[0, :10], rtol=1e-12, atol=1e-7, equal_nan=True)


@pytest.mark.parametrize("n", [1, 40])
def test_projection_into_many_cameras_matches_each_reference(n):
    from vimocap.vision.camera import project_to_cameras

    cams = [_camera(d, seed=s) for s, d in enumerate([None, D5, D8])]
    rng = np.random.default_rng(5)
    pts = rng.normal(scale=3.0, size=(n, 17, 3))  # some behind some cameras
    uv = project_to_cameras(cams, pts)
    assert uv.shape == (n, 3, 17, 2)
    for c, cam in enumerate(cams):
        ref, ok = project_points_reference(cam.world_to_camera(pts), cam.K, cam.dist, cam.max_r2)
        np.testing.assert_array_equal(np.isfinite(uv[:, c, :, 0]), ok)
        np.testing.assert_allclose(uv[:, c][ok], ref[ok], rtol=1e-12, atol=1e-7)
    with pytest.raises(ValueError, match="points_W"):
        project_to_cameras(cams, pts[0])


def test_nan_points_are_invalid_not_errors():
    cam = _camera()
    uv, ok = cam.project_with_mask(np.array([[np.nan, 0.0, 1.0], [0.0, 0.0, np.inf]]))
    assert not ok.any() and np.all(np.isnan(uv))


def test_distortion_fold_over_is_masked():
    # k2 < 0: r_d(r) = r (1 + k1 r^2 + k2 r^4) peaks, then folds back into the image.
    # The peak of r (1 - 0.2 r^2 - 0.05 r^4) is at r^2 = (sqrt(1.36) - 0.6) / 0.5.
    cam = Camera("c", 640, 480, intrinsic_matrix(500, 500, 320, 240), [-0.2, -0.05, 0, 0, 0])
    np.testing.assert_allclose(cam.max_r2, (np.sqrt(1.36) - 0.6) / 0.5, rtol=2e-3)
    r_lim = np.sqrt(cam.max_r2)
    r = np.array([0.5 * r_lim, 0.99 * r_lim, 1.01 * r_lim, 1.6])
    pts = np.column_stack([r, np.zeros(4), np.ones(4)])
    _uv, ok = cam.project_with_mask(pts)
    assert ok.tolist() == [True, True, False, False]
    # Without the mask, the point 58 deg off axis would land inside the image, nearer the centre
    # than the valid point at 0.99 r_lim: the reason for the mask.
    folded = _cv2_project(cam, pts[3:])
    assert cam.in_image(folded)[0] and folded[0, 0] < _cv2_project(cam, pts[1:2])[0, 0]
    assert np.isinf(_camera([-0.05, 0.14, 0.0, 0.0, 0.0]).max_r2)  # 1 + 3 k1 r^2 + 5 k2 r^4 > 0 for all r
    assert 4.0 < _camera(D5).max_r2 < 6.0  # k3 < 0 folds far outside the image (r ~ 2.25, 66 deg)


def test_undistort_and_unproject_invert_project():
    cam = _camera(D5)
    rng = np.random.default_rng(3)
    pts = _points_in_front(cam, 500, rng)
    uv = cam.project(pts)
    Pc = cam.world_to_camera(pts)
    np.testing.assert_allclose(cam.undistort_points(uv), Pc[:, :2] / Pc[:, 2:], atol=1e-10)
    np.testing.assert_allclose(cam.unproject(uv, Pc[:, 2]), pts, atol=1e-8)
    rays = cam.rays_W(uv)
    d = pts - cam.center_W
    np.testing.assert_allclose(rays, d / np.linalg.norm(d, axis=1, keepdims=True), atol=1e-10)
    np.testing.assert_allclose(np.linalg.norm(cam.rays_C(uv), axis=-1), 1.0)
    ideal = cam.undistort_pixels(uv)
    pinhole = dataclasses.replace(cam, dist=None)
    np.testing.assert_allclose(ideal, pinhole.project(pts), atol=1e-6)
    assert np.all(np.isnan(cam.undistort_points(np.array([[np.nan, 1.0]]))))


@given(
    rotvec=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    t=st.lists(st.floats(-5.0, 5.0), min_size=3, max_size=3),
    xy=st.lists(st.floats(-0.3, 0.3), min_size=2, max_size=2),
    depth=st.floats(0.2, 50.0),
)
def test_property_unproject_project_round_trip(rotvec, t, xy, depth):
    cam = Camera("c", 1088, 1920, K, D5, exp_so3(np.array(rotvec)), t)
    p_C = np.array([xy[0] * depth, xy[1] * depth, depth])
    p_W = cam.camera_to_world(p_C)
    uv = cam.project(p_W)
    np.testing.assert_allclose(cam.unproject(uv, depth), p_W, atol=1e-7 * max(1.0, depth))


def test_scaled_matches_cv2_resize_pixel_grid():
    cam = _camera(D5)
    half = cam.scaled(0.5)
    assert half.size == (544, 960)
    # A bright 2x2 block at full resolution becomes one pixel after INTER_AREA resizing; the block's
    # centre must project, in the half-size camera, onto that pixel.
    img = np.zeros((cam.height, cam.width), np.uint8)
    i, j = 301, 777
    img[2 * j: 2 * j + 2, 2 * i: 2 * i + 2] = 255
    small = cv2.resize(img, half.size, interpolation=cv2.INTER_AREA)
    assert np.argwhere(small == small.max()).tolist() == [[j, i]]
    centre = np.array([2 * i + 0.5, 2 * j + 0.5])
    p_W = cam.unproject(centre, 3.0)
    np.testing.assert_allclose(half.project(p_W), [i, j], atol=1e-6)
    # Non-integer factors: per-axis scale is the rounded size over the old size.
    odd = cam.scaled(1 / 3)
    assert odd.size == (363, 640)
    np.testing.assert_allclose(odd.fx, cam.fx * 363 / 1088)
    np.testing.assert_allclose(odd.scaled(3).fx, odd.fx * 1089 / 363)
    assert cam.resized(1088, 1920).is_close(cam, atol=1e-12)


def test_properties_and_with_pose():
    cam = _camera()
    np.testing.assert_allclose(cam.T_CW @ cam.T_WC, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(cam.T_WC[:3, 3], cam.center_W)
    np.testing.assert_allclose(cam.P, cam.K @ np.hstack([cam.R_CW, cam.t_CW[:, None]]))
    np.testing.assert_allclose(cam.optical_axis_W, cam.R_WC[:, 2])
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (1680.0, 1675.0, 540.0, 955.0)
    moved = cam.with_pose(np.eye(3), [0.0, 0.0, 1.0])
    np.testing.assert_allclose(moved.center_W, [0, 0, -1.0])
    assert moved.K is not cam.K and np.array_equal(moved.K, cam.K)
    with pytest.raises(ValueError):
        cam.K[0, 0] = 1.0  # read-only: cameras are values
    assert cam.dist.shape == (5,) and Camera("c", 10, 10, K, [0.1, 0, 0, 0]).dist.tolist() == [0.1, 0, 0, 0, 0]
    assert not Camera("c", 10, 10, K, None).has_distortion


def test_look_at_matches_target():
    cam = Camera.look_at("c", 1088, 1920, K, eye_W=[3.0, -2.0, 1.8], target_W=[0.0, 0.0, 1.0])
    np.testing.assert_allclose(cam.project(np.array([0.0, 0.0, 1.0])), [cam.cx, cam.cy], atol=1e-9)
    np.testing.assert_allclose(cam.center_W, [3.0, -2.0, 1.8], atol=1e-12)
    with pytest.raises(ValueError, match="parallel"):
        Camera.look_at("c", 10, 10, K, eye_W=[0, 0, 2.0], target_W=[0, 0, 0.0])


def test_triangulate_recovers_points_and_handles_missing_views():
    rng = np.random.default_rng(4)
    cams = [Camera.look_at(f"c{i}", 1088, 1920, K, eye_W=[4 * np.cos(a), 4 * np.sin(a), 2.0],
                           target_W=[0, 0, 1.0], dist=D5) for i, a in enumerate([0.0, 1.7, 3.5])]
    pts = rng.uniform(-0.5, 0.5, (50, 3)) + [0, 0, 1.0]
    uv = np.stack([c.project(pts) for c in cams], axis=1)  # (50, 3, 2)
    np.testing.assert_allclose(triangulate(cams, uv), pts, atol=1e-8)
    uv[:10, 0] = np.nan  # camera 0 misses ten points: two views remain
    uv[:5, 1] = np.nan  # and five of them are seen by one camera only
    X = triangulate(cams, uv)
    assert np.all(np.isnan(X[:5]))
    np.testing.assert_allclose(X[5:], pts[5:], atol=1e-8)
    with pytest.raises(ValueError, match="3 cameras"):
        triangulate(cams, uv[:, :2])


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(K=[[1680, 1.0, 540], [0, 1675, 955], [0, 0, 1]]), "K"),  # skew
        (dict(K=[[-1680, 0, 540], [0, 1675, 955], [0, 0, 1]]), "K"),
        (dict(K=np.eye(4)), "K"),
        (dict(dist=[0.1, 0.2, 0.3]), "dist"),
        (dict(dist=[0.0] * 12), "dist"),
        (dict(R_CW=np.diag([1.0, 1.0, -1.0])), "R_CW"),  # a reflection
        (dict(R_CW=np.eye(3) * 1.01), "R_CW"),
        (dict(t_CW=[0.0, 0.0]), "t_CW"),
        (dict(t_CW=[0.0, np.nan, 0.0]), "t_CW"),
        (dict(width=0), "width"),
        (dict(height=10.5), "height"),
        (dict(name=""), "name"),
        (dict(fps=-30.0), "fps"),
    ],
)
def test_validation_names_the_field(kwargs, field):
    base = dict(name="c", width=1088, height=1920, K=K, dist=D5, R_CW=np.eye(3), t_CW=np.zeros(3))
    base.update(kwargs)
    with pytest.raises(ValueError, match=rf"^{field}:"):
        Camera(**base)


def test_nearly_orthonormal_rotation_is_cleaned():
    R = exp_so3(np.array([0.3, -0.2, 1.0]))
    cam = Camera("c", 10, 10, K, None, R + 1e-8, np.zeros(3))
    np.testing.assert_allclose(cam.R_CW.T @ cam.R_CW, np.eye(3), atol=1e-14)
    exact = Camera("c", 10, 10, K, None, R, np.zeros(3))
    assert np.array_equal(exact.R_CW, R)  # exact rotations stay bit-identical (file round trips)
