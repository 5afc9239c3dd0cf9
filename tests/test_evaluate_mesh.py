"""Scoring against the mesh rig's joints: constant-offset removal, the floor and the scaled floor,
flexion angles."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from vimocap.evaluate.mesh_eval import (
    FLEXION_NAMES,
    angle_rmse_deg,
    fit_floor_scale,
    heading_frames,
    lower_limb_flexion_rad,
    offset_free_mpjpe_mm,
    remove_constant_offsets,
    root_relative,
    scale_skeleton,
    score_against_mesh,
    score_tracker_joints,
)
from vimocap.evaluate.metrics import mpjpe_mm

NAMES = ["pelvis", "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle", "l_toe", "r_toe", "l_heel",
         "r_heel", "l_shoulder", "r_shoulder"]


def _rot(axis, angle, v):
    return Rotation.from_rotvec(np.asarray(axis, float) * angle).apply(v)


def _body(angles, heading, shift):
    """Joints (J, 3) of a body with flexion ``angles`` (FLEXION_NAMES order, rad), turned by
    ``heading`` about z and shifted."""
    y = np.array([0.0, 1.0, 0.0])
    j = {"l_hip": np.array([0.0, 0.1, 1.0]), "r_hip": np.array([0.0, -0.1, 1.0]),
         "l_shoulder": np.array([0.0, 0.18, 1.5]), "r_shoulder": np.array([0.0, -0.18, 1.5])}
    j["pelvis"] = 0.5 * (j["l_hip"] + j["r_hip"])
    for s, side in enumerate(("r", "l")):
        h, k, a = angles[3 * s: 3 * s + 3]
        thigh = _rot(-y, h, [0.0, 0.0, -0.45])
        shank = _rot(y, k, thigh / 0.45 * 0.42)
        neutral = np.cross(shank, y) / 0.42
        foot = _rot(-y, a, neutral * 0.2)
        j[f"{side}_knee"] = j[f"{side}_hip"] + thigh
        j[f"{side}_ankle"] = j[f"{side}_knee"] + shank
        j[f"{side}_heel"] = j[f"{side}_ankle"] - 0.05 * foot / 0.2 + np.array([0.0, 0.0, -0.05])
        j[f"{side}_toe"] = j[f"{side}_heel"] + foot
    arr = np.stack([j[n] for n in NAMES])
    return Rotation.from_rotvec([0.0, 0.0, heading]).apply(arr) + shift


def _walk(rng, T=30):
    ang = rng.uniform(-0.6, 0.6, size=(T, 6))
    ang[:, [1, 4]] = rng.uniform(0.0, 1.2, size=(T, 2))  # knee flexion
    heading = np.linspace(0.0, rng.uniform(1.0, 3.0), T)  # the body turns
    shift = np.cumsum(rng.normal(0.0, 0.05, size=(T, 3)), axis=0)
    return ang, np.stack([_body(a, h, s) for a, h, s in zip(ang, heading, shift)])


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_flexion_angles_are_recovered_under_any_heading_and_shift(seed):
    ang, joints = _walk(np.random.default_rng(seed))
    np.testing.assert_allclose(lower_limb_flexion_rad(joints, NAMES), ang, atol=1e-9)


def test_flexion_column_without_its_joints_is_nan():
    _, joints = _walk(np.random.default_rng(0), T=3)
    keep = [n for n in NAMES if n not in ("l_toe", "l_heel")]
    out = lower_limb_flexion_rad(joints[:, [NAMES.index(n) for n in keep]], keep)
    assert np.isnan(out[:, FLEXION_NAMES.index("l_ankle")]).all()
    assert np.isfinite(out[:, FLEXION_NAMES.index("r_ankle")]).all()


def test_angle_rmse_known_values_and_wrap():
    t = np.zeros((4, 2))
    p = np.stack([np.full(4, 0.1), np.full(4, 2 * np.pi - 0.1)], axis=1)
    np.testing.assert_allclose(angle_rmse_deg(p, t), np.rad2deg([0.1, 0.1]), rtol=1e-12)
    p[0, 0] = np.nan
    np.testing.assert_allclose(angle_rmse_deg(p, t)[0], np.rad2deg(0.1), rtol=1e-12)
    with pytest.raises(ValueError, match="pred, truth"):
        angle_rmse_deg(p[:, :1], t)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_constant_offset_in_the_heading_frame_is_removed_exactly(seed):
    rng = np.random.default_rng(seed)
    _, truth = _walk(rng)
    R = heading_frames(truth, NAMES)
    off_F = rng.normal(0.0, 0.05, size=(len(NAMES), 3))  # body-fixed definition differences
    noise = rng.normal(0.0, 0.004, size=truth.shape)
    noise -= noise.mean(axis=0)  # zero-mean in W; the test below allows for its heading-frame mean
    pred = truth + np.einsum("tab,jb->tja", R, off_F) + noise
    raw = mpjpe_mm(pred, truth).mean()
    free = offset_free_mpjpe_mm(pred, truth, R).mean()
    assert raw > 20.0  # the offsets dominate
    assert free < 1000.0 * 0.004 * 2.5  # what is left is about the noise
    # without noise the removal is exact, and a world-frame removal is not (the body turns)
    exact = truth + np.einsum("tab,jb->tja", R, off_F)
    assert offset_free_mpjpe_mm(exact, truth, R).max() < 1e-9
    assert offset_free_mpjpe_mm(exact, truth).mean() > 5.0


def test_remove_constant_offsets_checks_frames_shape():
    x = np.zeros((5, 3, 3))
    with pytest.raises(ValueError, match="frames"):
        remove_constant_offsets(x, x, np.zeros((4, 3, 3)))


def test_score_reports_zero_for_the_truth_and_the_floor_of_a_known_offset():
    rng = np.random.default_rng(1)
    _, mesh = _walk(rng)
    off = rng.normal(0.0, 0.02, size=(len(NAMES), 3))
    floor = mesh + off  # the clip skeleton: constant offsets from the mesh joints
    out = score_against_mesh(mesh, NAMES, mesh, NAMES, floor=floor, floor_names=NAMES)
    assert out["mpjpe_mm"] == pytest.approx(0.0, abs=1e-9)
    assert out["flexion_rmse_deg_mean"] == pytest.approx(0.0, abs=1e-6)
    assert out["floor_mpjpe_mm"] == pytest.approx(1000.0 * np.linalg.norm(off, axis=1).mean(), rel=1e-9)
    assert out["floor_offset_free_mpjpe_mm"] > 1.0  # world-constant offsets are not heading-constant
    assert out["floor_frames_over_150mm"] == 0


def test_score_uses_only_common_joints_and_root_relative_ignores_translation():
    _, mesh = _walk(np.random.default_rng(2))
    sub = ["l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle"]
    pred = mesh[:, [NAMES.index(n) for n in sub]] + np.array([0.3, -0.2, 0.1])
    out = score_against_mesh(pred, sub, mesh, NAMES, root_rel=True)
    assert out["joints"] == sub
    assert out["mpjpe_mm"] == pytest.approx(0.0, abs=1e-9)
    assert "flexion_rmse_deg" not in out  # no shoulders: no sagittal plane
    assert score_against_mesh(pred, sub, mesh, NAMES)["mpjpe_mm"] == pytest.approx(
        1000.0 * np.linalg.norm([0.3, -0.2, 0.1]), rel=1e-9)
    rr = root_relative(pred, sub)
    np.testing.assert_allclose(rr[:, 0] + rr[:, 1], 0.0, atol=1e-12)  # the hips about their midpoint
    with pytest.raises(ValueError, match="pred_names"):
        score_against_mesh(pred[:, :2], sub[:2], mesh, NAMES)


def test_score_restricted_to_a_joint_subset():
    _, mesh = _walk(np.random.default_rng(4))
    pred = mesh.copy()
    pred[:, NAMES.index("l_toe")] += 0.5  # an error outside the subset
    sub = ("l_hip", "r_hip", "l_knee", "r_knee")
    out = score_against_mesh(pred, NAMES, mesh, NAMES, joints=sub)
    assert out["joints"] == ["l_hip", "r_hip", "l_knee", "r_knee"]
    assert out["mpjpe_mm"] == pytest.approx(0.0, abs=1e-9)
    assert score_against_mesh(pred, NAMES, mesh, NAMES)["mpjpe_mm"] > 10.0


def test_score_skips_frames_with_a_missing_joint():
    _, mesh = _walk(np.random.default_rng(5))
    pred = mesh.copy()
    pred[3:, NAMES.index("l_knee"), 0] += 0.1  # 0.1 m error along x from frame 3 on
    pred[:3, NAMES.index("l_knee")] = np.nan  # not seen in the first three frames
    out = score_against_mesh(pred, NAMES, mesh, NAMES)
    assert out["mpjpe_mm"] == pytest.approx(100.0 / len(NAMES), rel=1e-9)
    assert out["frames_scored"] == mesh.shape[0] - 3
    with pytest.raises(ValueError, match="mesh"):
        score_against_mesh(mesh, NAMES, pred, NAMES)


# ------------------------------------------------------------------------------------ the scaled floor
def _scaled_about_floor_under_hips(joints, s):
    """``joints`` (T, J, 3) scaled by s about the floor point under their hip midpoint (written out
    here, not through scale_skeleton)."""
    h = 0.5 * (joints[:, NAMES.index("l_hip")] + joints[:, NAMES.index("r_hip")])
    g = h * np.array([1.0, 1.0, 0.0])
    return g[:, None] + s * (joints - g[:, None])


#: scales of a person against the clip skeleton: 0.8-1.25, at least 3 % from 1 (a size difference)
_SCALES = st.floats(0.8, 1.25).filter(lambda s: abs(s - 1.0) >= 0.03)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), _SCALES)
def test_scaled_floor_of_an_exactly_scaled_copy_is_zero_and_its_floor_is_the_size_difference(seed, s):
    _, clip = _walk(np.random.default_rng(seed))
    mesh = _scaled_about_floor_under_hips(clip, s)  # the person: the clip skeleton s times its size
    out = score_against_mesh(mesh, NAMES, mesh, NAMES, floor=clip, floor_names=NAMES, floor_scale="fit")
    assert out["floor_scale"] == pytest.approx(s, rel=1e-12)
    assert out["scaled_floor_mpjpe_mm"] < 1e-6
    assert out["scaled_floor_mpjpe_mm_max"] < 1e-6
    assert out["scaled_floor_offset_free_mpjpe_mm"] < 1e-6
    # unscaled, every joint is off by |s - 1| times its distance from the scaling centre
    g = 0.5 * (clip[:, NAMES.index("l_hip")] + clip[:, NAMES.index("r_hip")]) * np.array([1.0, 1.0, 0.0])
    want = 1000.0 * abs(s - 1.0) * np.linalg.norm(clip - g[:, None], axis=-1).mean()
    assert out["floor_mpjpe_mm"] == pytest.approx(want, rel=1e-9)
    assert out["floor_mpjpe_mm"] > 10.0
    # the flexion angles and PA-MPJPE do not see a uniform scale
    assert out["scaled_floor_flexion_rmse_deg_mean"] == pytest.approx(out["floor_flexion_rmse_deg_mean"], abs=1e-6)
    assert out["scaled_floor_pa_mpjpe_mm"] == pytest.approx(out["floor_pa_mpjpe_mm"], abs=1e-6)
    np.testing.assert_allclose(scale_skeleton(clip, NAMES, s), mesh, atol=1e-12)


def test_scaling_about_the_hip_midpoint_would_leave_the_hips_low():
    # what scale_skeleton's centre is for: the hips' height scales, their horizontal track does not
    _, clip = _walk(np.random.default_rng(7))
    out = scale_skeleton(clip, NAMES, 1.1)
    il, ir = NAMES.index("l_hip"), NAMES.index("r_hip")
    h0, h1 = 0.5 * (clip[:, il] + clip[:, ir]), 0.5 * (out[:, il] + out[:, ir])
    np.testing.assert_allclose(h1[:, :2], h0[:, :2], atol=1e-12)
    np.testing.assert_allclose(h1[:, 2], 1.1 * h0[:, 2], rtol=1e-12)
    np.testing.assert_allclose(root_relative(out, NAMES), 1.1 * root_relative(clip, NAMES), atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), _SCALES)
def test_floor_scale_is_recovered_from_noisy_shifted_joints(seed, s):
    rng = np.random.default_rng(seed)
    _, clip = _walk(rng)
    mesh = _scaled_about_floor_under_hips(clip, s)
    mesh = mesh + rng.normal(0.0, 0.2, size=(mesh.shape[0], 1, 3))  # where the body stands does not matter
    mesh = mesh + rng.normal(0.0, 0.003, size=mesh.shape)  # 3 mm joint noise
    assert fit_floor_scale(clip, NAMES, mesh, NAMES) == pytest.approx(s, abs=0.005)
    # only the joints the two share count, in either order
    sub = [n for n in NAMES if n not in ("l_toe", "r_toe")][::-1]
    assert fit_floor_scale(clip[:, [NAMES.index(n) for n in sub]], sub, mesh, NAMES) == pytest.approx(s, abs=0.005)


def test_floor_scale_and_scaled_floor_reject_bad_input():
    _, clip = _walk(np.random.default_rng(8), T=6)
    with pytest.raises(ValueError, match="clip, mesh"):
        fit_floor_scale(clip, NAMES, clip[:5], NAMES)
    with pytest.raises(ValueError, match="clip:"):
        fit_floor_scale(clip[:, :-1], NAMES, clip, NAMES)
    with pytest.raises(ValueError, match="mesh:"):
        fit_floor_scale(clip, NAMES, clip[0], NAMES)
    no_hips = [n for n in NAMES if n != "r_hip"]
    with pytest.raises(ValueError, match="mesh_names"):
        fit_floor_scale(clip, NAMES, clip[:, [NAMES.index(n) for n in no_hips]], no_hips)
    with pytest.raises(ValueError, match="clip"):
        fit_floor_scale(clip - 2 * root_relative(clip, NAMES), NAMES, clip, NAMES)  # point-mirrored: s < 0
    bad = clip.copy()
    bad[2, 3, 1] = np.nan
    with pytest.raises(ValueError, match="clip"):
        fit_floor_scale(bad, NAMES, clip, NAMES)
    for scale in (0.0, -1.0, np.inf):
        with pytest.raises(ValueError, match="scale"):
            scale_skeleton(clip, NAMES, scale)
    with pytest.raises(ValueError, match="joints"):
        scale_skeleton(clip[:, :5], NAMES, 1.1)
    with pytest.raises(ValueError, match="floor"):
        score_against_mesh(clip, NAMES, clip, NAMES, floor=clip[:4], floor_names=NAMES)
    with pytest.raises(ValueError, match="floor"):
        score_against_mesh(clip, NAMES, clip, NAMES, floor=clip, floor_names=NAMES[:-1])
    with pytest.raises(ValueError, match="floor_scale"):
        score_against_mesh(clip, NAMES, clip, NAMES, floor_scale=1.1)
    with pytest.raises(ValueError, match="floor_scale"):
        score_against_mesh(clip, NAMES, clip, NAMES, floor=clip, floor_names=NAMES, floor_scale="height")
    with pytest.raises(ValueError, match="pred_names"):
        score_against_mesh(clip, NAMES[:-1], clip, NAMES)


def _truth(rng, s, N=40):
    """A load_mesh_truth-like dict: the clip in tracker names (``root`` for the pelvis), the mesh s
    times its size, one clip joint with no mesh twin."""
    _, mesh_like = _walk(rng, T=N)
    tracker = ["root" if n == "pelvis" else n for n in NAMES]
    clip = np.concatenate([mesh_like, mesh_like[:, :1] + [0.0, 0.0, 0.5]], axis=1)  # + a "neck" the mesh lacks
    return {"mesh": _scaled_about_floor_under_hips(mesh_like, s), "mesh_names": list(NAMES), "clip": clip,
            "clip_names": tracker + ["neck"], "tracker_to_mesh": {t: m for t, m in zip(tracker, NAMES)}}


def test_tracker_scores_carry_one_scaled_floor_per_session():
    s = 1.12
    truth = _truth(np.random.default_rng(9), s)
    tracker = truth["clip_names"]
    idx = np.arange(5, 25)
    pred = truth["clip"][idx]  # a tracker that returns the clip skeleton: its error is the floor
    full = score_tracker_joints(pred, tracker, truth, idx)
    assert full["floor_scale"] == pytest.approx(s, rel=1e-12)
    assert full["scaled_floor_mpjpe_mm"] < 1e-6
    assert full["mpjpe_mm"] == pytest.approx(full["floor_mpjpe_mm"], rel=1e-12) and full["mpjpe_mm"] > 10.0
    # the same scale for other frames, a subset and root-relative scores (over the whole truth)
    truth["clip"][:3] += 0.3 * np.random.default_rng(1).normal(size=truth["clip"][:3].shape)  # outside idx
    s_all = fit_floor_scale(truth["clip"][:, :-1], NAMES, truth["mesh"], NAMES)
    assert abs(s_all - s) > 1e-4  # the test can tell the whole truth from the scored frames
    for kw in ({}, {"subset": ("l_hip", "r_hip", "l_knee", "r_knee")}, {"root_rel": True}):
        out = score_tracker_joints(pred, tracker, truth, idx, **kw)
        assert out["floor_scale"] == pytest.approx(s_all, rel=1e-12)
    out = score_tracker_joints(pred[:4], tracker, truth, idx[:4])
    assert out["floor_scale"] == pytest.approx(s_all, rel=1e-12)
    off = score_tracker_joints(pred, tracker, truth, idx, scaled_floor=False)
    assert not any(k.startswith("scaled_floor_") for k in off) and "floor_scale" not in off
    assert off["floor_mpjpe_mm"] == pytest.approx(full["floor_mpjpe_mm"], rel=1e-12)
