"""Scoring against the mesh rig's joints: constant-offset removal, the floor, flexion angles."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from vimocap.evaluate.mesh_eval import (
    FLEXION_NAMES,
    angle_rmse_deg,
    heading_frames,
    lower_limb_flexion_rad,
    offset_free_mpjpe_mm,
    remove_constant_offsets,
    root_relative,
    score_against_mesh,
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
