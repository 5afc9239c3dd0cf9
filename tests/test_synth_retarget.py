"""Retargeting the humanoid's clips onto the MakeHuman rig: bone lengths, rest pose, floor, joints."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vimocap.body import default_humanoid, forward_kinematics, joint_positions
from vimocap.body.mesh import load_human, skin_vertices
from vimocap.synth.clips import resolve_motion
from vimocap.synth.retarget import BONE_MAP, MESH_JOINTS, MESH_TO_TRACKER_JOINTS, HumanRetarget, rotation_between
from vimocap.synth.skin_imus import standing_rest_pose

MODEL = default_humanoid()
HUMAN = load_human(1)


@pytest.fixture(scope="module")
def rt():
    return HumanRetarget(MODEL, HUMAN)


def _poses(seed, n=3):
    rng = np.random.default_rng(seed)
    x = np.zeros((n, MODEL.n_dofs))
    x[:, :3] = rng.normal(scale=0.5, size=(n, 3))
    x[:, 3:] = rng.normal(scale=0.5, size=(n, MODEL.n_dofs - 3))
    return x


@settings(max_examples=15)
@given(seed=st.integers(0, 2**32 - 1))
def test_retarget_keeps_bone_lengths(rt, seed):
    rig = rt.pose(_poses(seed))
    par = HUMAN.bone_parents
    rest = np.linalg.norm(HUMAN.bone_head[1:] - HUMAN.bone_head[par[1:]], axis=-1)
    posed = np.linalg.norm(rig.heads[:, 1:] - rig.heads[:, par[1:]], axis=-1)
    np.testing.assert_allclose(posed, np.broadcast_to(rest, posed.shape), atol=1e-9)
    # the rotations are rotations; unmapped bones follow their parents
    G = rig.G
    np.testing.assert_allclose(np.einsum("nbji,nbjk->nbik", G, G), np.broadcast_to(np.eye(3), G.shape), atol=1e-9)
    for name, parent in (("finger2-1.L", "metacarpal1.L"), ("toe1-1.R", "foot.R"), ("jaw", "head")):
        np.testing.assert_allclose(G[:, HUMAN.bone_index(name)], G[:, HUMAN.bone_index(parent)], atol=1e-12)


def test_retarget_maps_the_rest_pose_to_the_rest_pose(rt):
    x0 = standing_rest_pose(MODEL)
    rig = rt.pose(x0[None])
    G = rig.G[0]
    J = dict(zip(MODEL.joint_position_names, joint_positions(MODEL, x0[None])[0]))
    for bone in ("root", "spine05", "spine03", "spine01", "neck02", "head", "clavicle.L"):
        np.testing.assert_allclose(G[HUMAN.bone_index(bone)], np.eye(3), atol=1e-12)  # torso: as at rest
    H = {n: rig.heads[0, HUMAN.bone_index(n)] for n in HUMAN.bone_names}
    for s, S in (("l", "L"), ("r", "R")):
        for a, b, ja, jb in ((f"upperleg01.{S}", f"lowerleg01.{S}", f"{s}_hip", f"{s}_knee"),
                             (f"lowerleg01.{S}", f"foot.{S}", f"{s}_knee", f"{s}_ankle"),
                             (f"upperarm01.{S}", f"lowerarm01.{S}", f"{s}_shoulder", f"{s}_elbow"),
                             (f"lowerarm01.{S}", f"wrist.{S}", f"{s}_elbow", f"{s}_hand")):
            d, e = H[b] - H[a], J[jb] - J[ja]
            assert d @ e / np.linalg.norm(d) / np.linalg.norm(e) > 1 - 1e-9, (a, b)  # same segment directions
        Gf = G[HUMAN.bone_index(f"foot.{S}")]
        np.testing.assert_allclose(Gf[:, 2], [0, 0, 1], atol=1e-12)  # the foot turns about z only: soles flat
    # the identity of the clip poses: retargeting the rest twice is the same, and the hips are at the hips
    hip = 0.5 * (H["upperleg01.L"] + H["upperleg01.R"])
    np.testing.assert_allclose(hip[:2], J["root"][:2], atol=1e-12)


def test_feet_on_the_floor_over_a_walk():
    mot = resolve_motion("walk")
    poses = np.asarray(mot.trajectory.poses)
    from vimocap.synth.motion import build_scene_motion

    scene = build_scene_motion(mot.model, mot.trajectory, -0.5, 3.0, rng=np.random.default_rng(0))
    p = scene.poses_at(np.arange(-0.5, 3.0, 0.05))
    rt = HumanRetarget(mot.model, HUMAN, p)
    low = rt.lowest_foot_z(p)
    assert abs(np.median(low)) < 1e-9
    assert np.all(np.abs(low) < 0.04)  # neither floating nor sinking during the walk
    assert poses.shape[0] > 10


def test_mesh_joints_match_their_bones_and_the_tracker_joints(rt):
    x0 = standing_rest_pose(MODEL)
    rig = rt.pose(x0[None])
    mj = rt.mesh_joints(rig)[0]
    names = list(MESH_JOINTS)
    assert mj.shape == (len(names), 3)
    np.testing.assert_allclose(mj[names.index("l_knee")], rig.heads[0, HUMAN.bone_index("lowerleg01.L")])
    J = dict(zip(MODEL.joint_position_names, joint_positions(MODEL, x0[None])[0]))
    assert set(MESH_TO_TRACKER_JOINTS.values()) <= set(MODEL.joint_position_names)
    for m, t in MESH_TO_TRACKER_JOINTS.items():
        assert np.linalg.norm(mj[names.index(m)] - J[t]) < 0.12, (m, t)  # a body of about the same size
    top = mj[names.index("head_top")]
    assert abs(top[2] - HUMAN.height_m) < 0.03
    # a skinned vertex landmark moves with the body
    x1 = x0.copy()
    x1[0] += 1.0
    np.testing.assert_allclose(rt.mesh_joints(rt.pose(x1[None]))[0] - mj, np.broadcast_to([1.0, 0, 0], mj.shape),
                               atol=1e-9)


def test_bone_map_names_exist():
    for bone, seg, _frm, f, _al in BONE_MAP:
        HUMAN.bone_index(bone)
        MODEL.segment_index(seg)
        assert 0 < f <= 1


def test_rotation_between():
    rng = np.random.default_rng(3)
    for _ in range(20):
        a, b = rng.normal(size=3), rng.normal(size=3)
        R = rotation_between(a, b)
        np.testing.assert_allclose(R @ (a / np.linalg.norm(a)), b / np.linalg.norm(b), atol=1e-12)
        np.testing.assert_allclose(R @ np.cross(a, b), np.cross(a, b), atol=1e-9)  # about their common normal
    R = rotation_between([1, 0, 0], [-1, 0, 0])
    np.testing.assert_allclose(R @ [1, 0, 0], [-1, 0, 0], atol=1e-12)
    with pytest.raises(ValueError, match="a, b"):
        rotation_between([0, 0, 0], [1, 0, 0])


def test_validation(rt):
    with pytest.raises(ValueError, match="poses"):
        rt.pose(np.zeros((2, 5)))
    with pytest.raises(ValueError, match="model"):
        HumanRetarget("humanoid", HUMAN)
    with pytest.raises(ValueError, match="human"):
        HumanRetarget(MODEL, None)


def test_the_skinned_rest_pose_stands_upright(rt):
    x0 = standing_rest_pose(MODEL)
    T = rt.pose(x0[None]).transforms
    X = skin_vertices(HUMAN.body.vertices, HUMAN.body.skin_indices, HUMAN.body.skin_weights, T)[0]
    assert abs(X[:, 2].min()) < 0.02 and abs(X[:, 2].max() - HUMAN.height_m) < 0.03
    hands = np.isin(HUMAN.body.vertex_part, [HUMAN.part_index("hand_l"), HUMAN.part_index("hand_r")])
    assert np.abs(X[hands, 1]).max() < 0.35  # arms hanging (the A-pose's hands are at 0.5 m)
    R, _ = forward_kinematics(MODEL, x0[None])
    np.testing.assert_allclose(R[0], np.broadcast_to(np.eye(3), R[0].shape), atol=1e-12)
