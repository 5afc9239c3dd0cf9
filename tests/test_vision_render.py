"""Capsule silhouettes and the image energy: numba kernels against NumPy references."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vimocap.body import default_humanoid
from vimocap.vision.camera import Camera, intrinsic_matrix
from vimocap.vision.energy import (EnergyWeights, FrameObservation, image_energy, image_energy_moving,
                                   image_energy_reference, keypoint_energy, moving_base)
from vimocap.vision.render import (ProjectedCapsules, project_capsules, render_silhouettes,
                                   render_silhouettes_reference)

MODEL = default_humanoid()
W, H = 96, 54


def cameras(n=3):
    K = intrinsic_matrix(80.0, 80.0, W / 2 - 0.5, H / 2 - 0.5)
    out = []
    for i in range(n):
        a = 2 * np.pi * i / n + 0.3
        eye = [4.0 * np.cos(a), 4.0 * np.sin(a), 1.2]
        out.append(Camera.look_at(f"cam{i}", W, H, K, eye, [0.0, 0.0, 0.9], dist=[0.02, -0.01, 0, 0, 0]))
    return out


def poses(rng, n):
    x = np.zeros((n, MODEL.n_dofs))
    x[:, 2] = 0.95
    x[:, 3:] = rng.normal(scale=0.25, size=(n, MODEL.n_dofs - 3))
    x[:, :2] = rng.normal(scale=0.1, size=(n, 2))
    return x


@settings(max_examples=8)
@given(st.integers(0, 2**32 - 1))
def test_render_kernel_matches_reference(seed):
    rng = np.random.default_rng(seed)
    proj = project_capsules(MODEL, cameras(), poses(rng, 3))
    fast = render_silhouettes(proj)
    ref = render_silhouettes_reference(proj)
    np.testing.assert_array_equal(fast, ref)
    assert fast.sum() > 50  # the body is in view


_coord = st.one_of(st.floats(-20.0, 60.0), st.integers(-20, 60).map(float))  # integers: ends on pixel centres
_radius = st.one_of(st.floats(0.0, 12.0), st.sampled_from([0.0, 0.5, 1.0, 2.0]))


@settings(max_examples=60)
@given(st.lists(st.tuples(_coord, _coord, _coord, _coord, _radius, _radius), min_size=1, max_size=6),
       st.sampled_from(["free", "horizontal", "vertical", "point"]))
def test_render_row_chords_match_the_full_grid(capsules, shape):
    """Each row is only tested within its chord of the max-radius stadium: equal to testing every
    pixel, for strong tapers, zero radii, axis-aligned and zero-length axes, ends on pixel centres
    and capsules partly or wholly outside the image."""
    ends = np.array([[[ax, ay], [bx, by]] for ax, ay, bx, by, _, _ in capsules], dtype=np.float64)
    if shape == "horizontal":
        ends[:, 1, 1] = ends[:, 0, 1]
    elif shape == "vertical":
        ends[:, 1, 0] = ends[:, 0, 0]
    elif shape == "point":
        ends[:, 1] = ends[:, 0]
    radius = np.array([[ra, rb] for *_, ra, rb in capsules], dtype=np.float64)
    K = len(capsules)
    proj = ProjectedCapsules(ends=ends.reshape(1, 1, K, 2, 2), radius=radius.reshape(1, 1, K, 2),
                             valid=np.ones((1, 1, K), dtype=bool), sizes=np.array([[40, 30]]))
    fast = render_silhouettes(proj)[0, 0]
    ref = render_silhouettes_reference(proj)[0, 0]
    # where a boundary passes through a pixel centre (zero radius, ends on pixel centres) the
    # kernel's and the reference's rounding may differ; anywhere else they must agree exactly
    vv, uu = np.mgrid[0:30, 0:40].astype(np.float64)
    margin = np.full((30, 40), np.inf)
    for k in range(K):
        (ax, ay), (bx, by) = ends[k]
        ra, rb = radius[k]
        dx, dy = bx - ax, by - ay
        L2 = dx * dx + dy * dy
        t = np.zeros_like(uu) if L2 <= 1e-12 else np.clip(((uu - ax) * dx + (vv - ay) * dy) / L2, 0, 1)
        d = np.hypot(uu - ax - t * dx, vv - ay - t * dy) - (ra + t * (rb - ra))
        margin = np.minimum(margin, np.abs(d))
    differ = fast != ref
    assert np.all(margin[differ] < 1e-9), f"pixels {np.argwhere(differ & (margin >= 1e-9)).tolist()} differ"
    # the energy kernel draws the same rows: its pixel count is the fast render's
    obs = FrameObservation(np.ones((1, 30, 40), dtype=np.uint8))
    _, terms = image_energy(proj, obs, EnergyWeights(chamfer=0.0), return_terms=True)
    n = int(fast.sum())
    expected = 1.0 if n == 0 else 0.5 * (40 * 30 - n) / (40 * 30)
    assert terms[0, 0, 0] == pytest.approx(expected, abs=1e-12)


def test_convention_render_pixel_centres():
    # a vertical capsule straight ahead covers the principal point column, symmetric about it
    cam = cameras(1)[0]
    proj = project_capsules(MODEL, [cam], poses(np.random.default_rng(0), 1) * 0 + MODEL.zero_pose() + np.eye(MODEL.n_dofs)[2] * 0.9)
    sil = render_silhouettes(proj)[0, 0]
    assert sil.any()
    pelvis = cam.project(np.array([0.0, 0.0, 0.9]))
    u, v = int(round(pelvis[0])), int(round(pelvis[1]))
    assert sil[v, u] == 1  # the pelvis centre lies inside its own silhouette


def _observation(cams, truth, chamfer: bool = True) -> FrameObservation:
    """The truth's own silhouettes, with the distance transform of their Canny edges."""
    mask = render_silhouettes(project_capsules(MODEL, cams, truth))[0]
    edges = np.stack([cv2.Canny(m * 255, 50, 150) for m in mask])
    dt = np.stack([cv2.distanceTransform((e == 0).astype(np.uint8), cv2.DIST_L2, 3) for e in edges])
    return FrameObservation(mask, dt if chamfer else None)


@settings(max_examples=8)
@given(st.integers(0, 2**32 - 1))
def test_energy_kernel_matches_reference(seed):
    rng = np.random.default_rng(seed)
    cams = cameras()
    truth = poses(rng, 1)
    obs = _observation(cams, truth)
    proj = project_capsules(MODEL, cams, np.concatenate([truth, poses(rng, 5)]))
    w = EnergyWeights(silhouette=1.0, chamfer=0.5)
    fast, terms = image_energy(proj, obs, w, return_terms=True)
    ref = image_energy_reference(proj, obs, w)
    np.testing.assert_allclose(fast, ref, atol=1e-12)
    # the true pose explains its own silhouette perfectly (its contour lies within a pixel of
    # the mask's edges) and beats the others
    assert np.all(terms[0, :, 0] == 0.0)
    assert np.all(terms[0, :, 1] <= 0.1 + 1e-12)
    assert np.all(fast[1:] > fast[0])


@settings(max_examples=10)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["r_shoulder", "l_hip", "neck", "chest"]), st.booleans())
def test_moving_energy_matches_the_full_kernel(seed, joint, chamfer):
    """Only one joint's subtree differs between particles: drawing the rest once gives the same
    energies as drawing every particle whole (also where the limb crosses the body or leaves the
    image, and with or without the chamfer term)."""
    rng = np.random.default_rng(seed)
    cams = cameras()
    truth = poses(rng, 1)
    obs = _observation(cams, truth, chamfer)
    j = next(jj for jj in MODEL.joints if jj.name == joint)
    x = np.repeat(poses(rng, 1), 12, axis=0)
    x[1:, j.dofs] += rng.normal(scale=1.2, size=(11, j.dofs.size))
    subtree, stack = set(), [j.segment]
    while stack:
        sg = stack.pop()
        subtree.add(sg)
        stack.extend(k.segment for k in MODEL.joints if k.parent_segment == sg)
    moving = np.isin(MODEL.capsule_arrays()[0], sorted(subtree))
    proj = project_capsules(MODEL, cams, x)
    w = EnergyWeights(silhouette=1.0, chamfer=0.5)
    full, tf = image_energy(proj, obs, w, return_terms=True)
    fast, tm = image_energy_moving(proj, obs, moving, w, return_terms=True)
    np.testing.assert_allclose(fast, full, atol=1e-12)
    np.testing.assert_allclose(tm, tf, atol=1e-12)
    assert np.ptp(full) > 0  # the particles do differ
    with pytest.raises(ValueError, match="moving"):
        image_energy_moving(proj, obs, moving[:-1], w)
    # the held capsules rendered once, from another pose with the same held part, serve every call
    held = x[:1].copy()
    held[0, j.dofs] += 0.3  # differs only in the moving subtree
    base = moving_base(project_capsules(MODEL, cams, held), obs, moving, w)
    for part in (slice(0, 5), slice(5, 12)):
        np.testing.assert_allclose(image_energy_moving(project_capsules(MODEL, cams, x[part]), obs, moving, w,
                                                       base=base), full[part], atol=1e-12)
    with pytest.raises(ValueError, match="base"):
        image_energy_moving(proj, obs, ~moving, w, base=base)


def test_observation_mask_counts_and_camera_stacks_are_built_once():
    from vimocap.vision.camera import _stack_kernel_params, kernel_params

    cams = cameras()
    obs = _observation(cams, poses(np.random.default_rng(0), 1), True)
    np.testing.assert_array_equal(obs.mask_counts, obs.masks.reshape(len(cams), -1).sum(axis=1))
    assert obs.mask_counts is obs.mask_counts
    a, b = kernel_params(cams), kernel_params(list(cams))
    assert all(u is v for u, v in zip(a, b))  # the same cameras: the same stack
    for u, v in zip(a, _stack_kernel_params(cams)):
        np.testing.assert_array_equal(u, v)
        assert not u.flags.writeable
    other = kernel_params(cameras(2))
    assert other[0].shape[0] == 2 and other[0] is not a[0]
    caps = MODEL.capsule_arrays()
    assert caps is MODEL.capsule_arrays() and not any(c.flags.writeable for c in caps)
    assert caps[0].dtype == np.int64


def test_energy_grows_with_pose_error():
    rng = np.random.default_rng(1)
    cams = cameras(4)
    truth = poses(rng, 1)
    obs = FrameObservation(render_silhouettes(project_capsules(MODEL, cams, truth))[0])
    steps = [0.0, 0.02, 0.05, 0.1, 0.2]
    x = np.repeat(truth, len(steps), axis=0)
    x[:, 0] += steps  # slide the body sideways
    e = image_energy(project_capsules(MODEL, cams, x), obs)
    assert np.all(np.diff(e) > 0)


def test_energy_rejects_mismatched_observation():
    cams = cameras(2)
    proj = project_capsules(MODEL, cams, poses(np.random.default_rng(0), 2))
    with pytest.raises(ValueError, match="cameras"):
        image_energy(proj, FrameObservation(np.zeros((3, H, W), np.uint8)))
    with pytest.raises(ValueError, match="masks are"):
        image_energy(proj, FrameObservation(np.zeros((2, H + 1, W), np.uint8)))


def test_keypoint_energy_robust_and_weighted():
    kp = np.array([[[10.0, 10.0, 1.0], [20.0, 20.0, 0.0]]])  # second joint undetected
    uv = np.array([[[[10.0, 10.0], [90.0, 90.0]]], [[[13.0, 14.0], [20.0, 20.0]]], [[[500.0, 0.0], [20.0, 20.0]]]])
    e = keypoint_energy(uv, kp, tau=10.0)
    assert e[0] == 0.0  # the undetected joint does not count
    assert e[1] == pytest.approx(25.0 / 100.0)
    assert e[2] == pytest.approx(1.0)  # capped: an outlier costs at most 1


@settings(max_examples=8)
@given(st.integers(0, 2**32 - 1))
def test_capsule_projection_kernel_matches_reference(seed):
    from vimocap.vision.render import project_capsules_reference

    rng = np.random.default_rng(seed)
    x = poses(rng, 4)
    x[0, 0] = 3.0  # partly out of view / near a camera
    fast = project_capsules(MODEL, cameras(), x)
    ref = project_capsules_reference(MODEL, cameras(), x)
    np.testing.assert_array_equal(fast.valid, ref.valid)
    ok = fast.valid[..., None, None] & np.ones_like(fast.ends, dtype=bool)
    np.testing.assert_allclose(fast.ends[ok], ref.ends[ok], atol=1e-9)
    np.testing.assert_allclose(fast.radius[fast.valid], ref.radius[ref.valid], rtol=1e-12)
