"""Twist moves: a ball joint turned about its own bone (vimocap.tracking.twist_moves)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vimocap.body import default_humanoid, forward_kinematics, joint_positions
from vimocap.geometry import exp_so3, geodesic_angle
from vimocap.tracking.tracker import twist_dofs
from vimocap.tracking.twist_moves import twist_about_bone, twist_joints

MODEL = default_humanoid()
NAMES = MODEL.joint_position_names


def _joint(prefix):
    return next(t for t in twist_joints(MODEL) if MODEL.dof_names[t.dofs[0]].startswith(prefix))


def _bent_arm_poses(rng, n, side="l"):
    x = np.tile(MODEL.zero_pose(), (n, 1))
    tj = _joint(f"{side}_shoulder")
    x[:, tj.dofs] = rng.uniform(-0.7, 0.7, (n, 3))
    x[:, MODEL.dof_names.index(f"{side}_elbow_y")] = rng.uniform(0.6, 1.8, n)
    return x, tj


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["l", "r"]))
def test_twist_keeps_the_child_joint_and_turns_the_segment_by_phi(seed, side):
    rng = np.random.default_rng(seed)
    x, tj = _bent_arm_poses(rng, 8, side)
    phi = rng.uniform(-np.pi, np.pi, 8)
    y = twist_about_bone(x, tj, phi)
    P0, P1 = joint_positions(MODEL, x), joint_positions(MODEL, y)
    elbow, hand = NAMES.index(f"{side}_elbow"), NAMES.index(f"{side}_hand")
    np.testing.assert_allclose(P1[:, elbow], P0[:, elbow], atol=1e-12)
    # the hand swings on a circle about the bone line: a chord of 2 r sin(|phi| / 2)
    sh = MODEL.segment_index(f"{side}_upper_arm")
    b = P0[:, elbow] - P0[:, sh]
    b /= np.linalg.norm(b, axis=-1, keepdims=True)
    h = P0[:, hand] - P0[:, sh]
    r = np.linalg.norm(h - np.sum(h * b, axis=-1, keepdims=True) * b, axis=-1)
    moved = np.linalg.norm(P1[:, hand] - P0[:, hand], axis=-1)
    np.testing.assert_allclose(moved, 2.0 * r * np.sin(np.abs(phi) / 2.0), atol=1e-9)
    R0, _ = forward_kinematics(MODEL, x)
    R1, _ = forward_kinematics(MODEL, y)
    k = MODEL.segment_index(f"{side}_upper_arm")
    np.testing.assert_allclose(geodesic_angle(R0[:, k], R1[:, k]), np.abs(phi), atol=1e-9)
    # plain reference: the world rotation between the two is exp(phi b) about the current bone
    np.testing.assert_allclose(R1[:, k] @ np.swapaxes(R0[:, k], -1, -2), exp_so3(phi[:, None] * b), atol=1e-9)
    # only the joint's own DoFs change
    others = np.setdiff1d(np.arange(MODEL.n_dofs), tj.dofs)
    np.testing.assert_array_equal(y[:, others], x[:, others])


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_twist_by_zero_and_by_a_full_turn_is_the_identity(seed):
    rng = np.random.default_rng(seed)
    x, tj = _bent_arm_poses(rng, 5)
    for phi in (0.0, 2.0 * np.pi):
        y = twist_about_bone(x, tj, np.full(5, phi))
        np.testing.assert_allclose(joint_positions(MODEL, y), joint_positions(MODEL, x), atol=1e-9)


def test_twist_stays_within_the_joint_limits():
    rng = np.random.default_rng(3)
    x, tj = _bent_arm_poses(rng, 200)
    lo, hi = MODEL.lower, MODEL.upper
    phi = rng.uniform(-np.pi, np.pi, 200)
    y = twist_about_bone(x, tj, phi, lo, hi)
    assert np.all(y[:, tj.dofs] >= lo[tj.dofs] - 1e-12) and np.all(y[:, tj.dofs] <= hi[tj.dofs] + 1e-12)
    # a turn without a solution inside the limits is not made: the elbow never moves, and half
    # or more of the turns are made
    P0, P1 = joint_positions(MODEL, x), joint_positions(MODEL, y)
    e = NAMES.index("l_elbow")
    np.testing.assert_allclose(P1[:, e], P0[:, e], atol=1e-9)
    made = np.any(y != x, axis=1)
    assert made.mean() > 0.5
    R0, _ = forward_kinematics(MODEL, x)
    R1, _ = forward_kinematics(MODEL, y)
    k = MODEL.segment_index("l_upper_arm")
    np.testing.assert_allclose(geodesic_angle(R0[made, k], R1[made, k]), np.abs(phi[made]), atol=1e-9)


def test_twist_joints_are_the_ball_joints_with_a_twist_dof():
    tj = twist_joints(MODEL)
    assert {MODEL.dof_names[t.dofs[0]].rsplit("_", 1)[0] for t in tj} >= {"l_shoulder", "r_shoulder", "chest"}
    assert set(twist_dofs(MODEL).tolist()) <= {int(d) for t in tj for d in t.dofs}
    for t in tj:
        np.testing.assert_allclose(np.linalg.norm(t.bone), 1.0)
    # restricted to some DoFs: only joints wholly among them
    sh = _joint("l_shoulder")
    assert [t.dofs.tolist() for t in twist_joints(MODEL, sh.dofs)] == [sh.dofs.tolist()]
    assert twist_joints(MODEL, sh.dofs[:2]) == []


def test_twist_rejects_a_single_pose_vector():
    import pytest

    with pytest.raises(ValueError, match="poses"):
        twist_about_bone(MODEL.zero_pose(), _joint("l_shoulder"), 0.3)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["l_shoulder", "r_shoulder", "chest", "neck"]))
def test_twist_angle_matches_the_swing_twist_split_of_the_matrix(seed, joint):
    from vimocap.geometry.quaternions import matrix_to_quat
    from vimocap.tracking.twist_moves import twist_angles

    rng = np.random.default_rng(seed)
    tj = _joint(joint)
    x = np.tile(MODEL.zero_pose(), (16, 1))
    x[:, tj.dofs] = rng.uniform(-np.pi, np.pi, (16, 3))
    tau = twist_angles(x, tj)
    # plain reference: the rotation matrix, its quaternion, the twist about the bone
    w1, w2, w3 = tj.axes
    th = x[:, tj.dofs]
    R = exp_so3(th[:, :1] * w1) @ exp_so3(th[:, 1:2] * w2) @ exp_so3(th[:, 2:3] * w3)
    q = matrix_to_quat(R)
    ref = 2.0 * np.arctan2(q[:, 1:] @ tj.bone, q[:, 0])
    np.testing.assert_allclose(np.cos(tau), np.cos(ref), atol=1e-9)
    np.testing.assert_allclose(np.sin(tau), np.sin(ref), atol=1e-9)
    assert np.all(np.abs(tau) <= np.pi + 1e-12)
    # a twist move adds its angle to the twist (the swing is untouched): tau' = tau + phi
    phi = rng.uniform(-1.0, 1.0, 16)
    y = twist_about_bone(x, tj, phi)
    d = (twist_angles(y, tj) - tau - phi + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(d, 0.0, atol=1e-9)


def test_twist_angle_of_a_pure_bone_rotation_is_the_rotation():
    from vimocap.tracking.twist_moves import twist_angles

    tj = _joint("l_shoulder")
    x = np.tile(MODEL.zero_pose(), (5, 1))
    phi = np.array([-2.5, -0.7, 0.0, 0.4, 3.0])
    y = twist_about_bone(x, tj, phi)
    np.testing.assert_allclose(twist_angles(y, tj), phi, atol=1e-9)


def test_convention_twist_turns_right_handed_about_the_bone():
    """Positive phi turns the segment by the right-hand rule about the bone (joint -> child):
    counter-clockwise seen from the bone's tip looking back at the joint."""
    rng = np.random.default_rng(11)
    x, tj = _bent_arm_poses(rng, 6)
    y = twist_about_bone(x, tj, np.full(6, 0.8))
    P0, P1 = joint_positions(MODEL, x), joint_positions(MODEL, y)
    sh, el, ha = MODEL.segment_index("l_upper_arm"), NAMES.index("l_elbow"), NAMES.index("l_hand")
    bone = P0[:, el] - P0[:, sh]
    bone /= np.linalg.norm(bone, axis=-1, keepdims=True)
    d0, d1 = P0[:, ha] - P0[:, el], P1[:, ha] - P1[:, el]
    assert np.all(np.sum(np.cross(d0, d1) * bone, axis=-1) > 0)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_holding_children_keeps_the_limbs_world_orientation_while_the_trunk_turns(seed):
    from vimocap.tracking.twist_moves import hold_children

    rng = np.random.default_rng(seed)
    chest, kids = _joint("chest"), [_joint("l_shoulder"), _joint("r_shoulder"), _joint("neck")]
    ref = MODEL.zero_pose()
    for j in [chest] + kids:
        ref[j.dofs] = rng.uniform(-0.4, 0.4, 3)
    x = np.tile(ref, (6, 1))
    x[:, chest.dofs] += rng.uniform(-0.3, 0.3, (6, 3))
    y, done = hold_children(x, chest, kids, ref, MODEL.lower, MODEL.upper)
    assert done.all()
    R_ref, _ = forward_kinematics(MODEL, ref)
    R_y, _ = forward_kinematics(MODEL, y)
    for seg in ("l_upper_arm", "r_upper_arm", "l_forearm", "head"):
        k = MODEL.segment_index(seg)
        np.testing.assert_allclose(R_y[:, k], np.broadcast_to(R_ref[k], R_y[:, k].shape), atol=1e-9)
    k = MODEL.segment_index("chest")
    assert np.all(geodesic_angle(R_y[:, k], R_ref[k]) > 1e-3)  # the chest did turn
    np.testing.assert_array_equal(y[:, chest.dofs], x[:, chest.dofs])
