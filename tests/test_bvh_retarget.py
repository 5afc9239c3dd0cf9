"""Retargeting human BVH files (CMU, Mixamo, Blender rigs; Y-up or Z-up; T-pose rest) onto the humanoid.

The files are built here from a known motion of the default humanoid: a skeleton in the file's
own conventions (CMU / Mixamo / Rigify joint names with their extra spine, clavicle, hand and toe
joints, a T-pose rest with the arms out sideways, the character facing +Z of a Y-up file, file
units of inches) whose bones point where the model's bones point in every frame. Retargeting it
back must give the model the same joint positions.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vimocap.body import default_humanoid, forward_kinematics
from vimocap.body.bvh import BvhJoint, BvhMotion, format_bvh, parse_bvh, read_bvh
from vimocap.body.retarget import HUMAN_BVH_NAMES, bvh_name_key, retarget_bvh
from vimocap.synth import resolve_motion

HUMAN = default_humanoid()
INCH = 0.0254
#: model axes (forward x, left y, up z) -> a Y-up file facing +Z (left = +X): rows are file axes
TO_YUP = np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]])
#: model axes -> a Z-up file facing -Y (Blender's front view): left = +X
TO_ZUP = np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]])

# rig -> (model segment or helper -> joint name); helpers are the file's extra joints
RIGS = {
    "cmu": {"pelvis": "Hips", "lower_back": "LowerBack", "spine": "Spine", "chest": "Spine1", "neck": "Neck",
            "head": "Head", "{s}_hipjoint": "{S}HipJoint", "{s}_thigh": "{Side}UpLeg", "{s}_shank": "{Side}Leg",
            "{s}_foot": "{Side}Foot", "{s}_toe": "{Side}ToeBase", "{s}_clavicle": "{Side}Shoulder",
            "{s}_upper_arm": "{Side}Arm", "{s}_forearm": "{Side}ForeArm", "{s}_hand": "{Side}Hand"},
    "mixamo": {"pelvis": "mixamorig:Hips", "lower_back": "mixamorig:Spine", "spine": "mixamorig:Spine1",
               "chest": "mixamorig:Spine2", "neck": "mixamorig:Neck", "head": "mixamorig:Head",
               "{s}_thigh": "mixamorig:{Side}UpLeg", "{s}_shank": "mixamorig:{Side}Leg",
               "{s}_foot": "mixamorig:{Side}Foot", "{s}_toe": "mixamorig:{Side}ToeBase",
               "{s}_clavicle": "mixamorig:{Side}Shoulder", "{s}_upper_arm": "mixamorig:{Side}Arm",
               "{s}_forearm": "mixamorig:{Side}ForeArm", "{s}_hand": "mixamorig:{Side}Hand"},
    "rigify": {"pelvis": "spine", "lower_back": "spine.001", "spine": "spine.002", "chest": "spine.003",
               "neck": "spine.004", "head": "spine.006", "{s}_thigh": "thigh.{L}", "{s}_shank": "shin.{L}",
               "{s}_foot": "foot.{L}", "{s}_toe": "toe.{L}", "{s}_clavicle": "shoulder.{L}",
               "{s}_upper_arm": "upper_arm.{L}", "{s}_forearm": "forearm.{L}", "{s}_hand": "hand.{L}"},
}


def _names(rig: str) -> dict[str, str]:
    out = {}
    for key, name in RIGS[rig].items():
        if "{s}" in key:
            for s, side, lr in (("l", "Left", "L"), ("r", "Right", "R")):
                out[key.format(s=s)] = name.format(S=lr, Side=side, L=lr)
        else:
            out[key] = name
    return out


def _seg(name: str) -> int:
    return HUMAN.segment_names.index(name)


def build_bvh(rig: str, poses: np.ndarray, frame_time: float, *, to_file=TO_YUP, units=1 / INCH,
              drop=()) -> str:
    """BVH text of ``poses`` of the humanoid in ``rig``'s names and conventions (see the module docstring)."""
    R_model, p_model = forward_kinematics(HUMAN, poses)  # R_WB (rest = identity), joint centres
    names = _names(rig)
    off = {s: HUMAN.segments[_seg(s)].offset for s in HUMAN.segment_names}
    side = {"l": 1.0, "r": -1.0}
    # model zero pose -> the file's rest, per bone: the arms (hanging at the model's zero pose)
    # abducted by 90 deg about the forward axis into a T-pose
    A = {}
    for s in "lr":
        A[f"{s}_upper_arm"] = A[f"{s}_forearm"] = A[f"{s}_hand"] = \
            Rotation.from_rotvec([side[s] * np.pi / 2, 0, 0]).as_matrix()
    # joints: (key, parent key, rest offset in model axes, the model segment that drives it)
    top = off["chest"]
    J = [("pelvis", None, np.zeros(3), "pelvis"),
         ("lower_back", "pelvis", 0.3 * top, "pelvis"),
         ("spine", "lower_back", 0.3 * top, "pelvis"),
         ("chest", "spine", 0.4 * top, "chest"),
         ("neck", "chest", 0.5 * off["head"], "chest"),
         ("head", "neck", 0.5 * off["head"], "head")]
    for s in "lr":
        if rig == "cmu":  # CMU's extra hip joint between Hips and UpLeg
            J += [(f"{s}_hipjoint", "pelvis", 0.5 * off[f"{s}_thigh"], "pelvis"),
                  (f"{s}_thigh", f"{s}_hipjoint", 0.5 * off[f"{s}_thigh"], f"{s}_thigh")]
        else:
            J.append((f"{s}_thigh", "pelvis", off[f"{s}_thigh"], f"{s}_thigh"))
        J += [(f"{s}_shank", f"{s}_thigh", off[f"{s}_shank"], f"{s}_shank"),
              (f"{s}_foot", f"{s}_shank", off[f"{s}_foot"], f"{s}_foot"),
              (f"{s}_toe", f"{s}_foot", np.array([0.12, 0, -0.05]), f"{s}_foot"),
              (f"{s}_clavicle", "chest", 0.5 * off[f"{s}_upper_arm"], "chest"),
              (f"{s}_upper_arm", f"{s}_clavicle", 0.5 * off[f"{s}_upper_arm"], f"{s}_upper_arm"),
              (f"{s}_forearm", f"{s}_upper_arm", A[f"{s}_forearm"] @ off[f"{s}_forearm"], f"{s}_forearm"),
              (f"{s}_hand", f"{s}_forearm", A[f"{s}_hand"] @ [0, 0, -0.2], f"{s}_forearm")]
    J = [j for j in J if j[0] not in drop]

    def depth_first(key):  # BVH stores joints in depth-first order
        here = [j for j in J if j[0] == key]
        return here + [d for j in J if j[1] == key for d in depth_first(j[0])]

    J = depth_first("pelvis")
    keys = [j[0] for j in J]
    # the lower back carries half the chest's rotation, Spine1 the rest: the spine is folded
    rel = Rotation.from_matrix(np.swapaxes(R_model[:, _seg("pelvis")], -1, -2) @ R_model[:, _seg("chest")])
    half = Rotation.from_rotvec(rel.as_rotvec() / 2).as_matrix()
    W = {}  # each joint's world rotation from the file's rest, in model axes: its bone follows the model's
    for key, _, _, seg in J:
        W[key] = R_model[:, _seg(seg)] @ A.get(key, np.eye(3)).T
        if key in ("lower_back", "spine"):
            W[key] = R_model[:, _seg("pelvis")] @ half
    joints, cols = [], []
    for key, parent, o, _ in J:
        Wf = to_file @ W[key] @ to_file.T
        L = Wf if parent is None else np.swapaxes(to_file @ W[parent] @ to_file.T, -1, -2) @ Wf
        chans = ("Zrotation", "Xrotation", "Yrotation")  # L = Rz Rx Ry, intrinsic
        if parent is None:
            chans = ("Xposition", "Yposition", "Zposition") + chans
            cols.append(units * (p_model[:, _seg("pelvis")] @ to_file.T))
        cols.append(Rotation.from_matrix(L).as_euler("ZXY", degrees=True))
        is_leaf = not any(j[1] == key for j in J)
        ends = units * (to_file @ [0, 0, 0.1])[None] if is_leaf else np.zeros((0, 3))
        joints.append(BvhJoint(names[key], -1 if parent is None else keys.index(parent), units * (to_file @ o),
                               chans, ends))
    bvh = BvhMotion(tuple(joints), frame_time, np.concatenate(cols, axis=1), rig)
    return format_bvh(bvh, decimals=8)


@pytest.fixture(scope="module")
def walk():
    traj = resolve_motion("walk").trajectory
    return traj.poses, float(np.median(np.diff(traj.times)))


def _max_joint_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(forward_kinematics(HUMAN, a)[1] - forward_kinematics(HUMAN, b)[1]).max())


@pytest.mark.parametrize("rig, to_file", [("cmu", TO_YUP), ("mixamo", TO_YUP), ("rigify", TO_ZUP), ("cmu", TO_ZUP)])
def test_retargeted_joints_match_the_motion(tmp_path, walk, rig, to_file):
    poses, dt = walk
    p = tmp_path / f"{rig}.bvh"
    p.write_text(build_bvh(rig, poses, dt, to_file=to_file))
    traj = retarget_bvh(read_bvh(p), HUMAN)
    assert traj.n_frames == len(poses) and traj.times[1] == pytest.approx(dt)
    assert _max_joint_error(traj.poses, poses) < 1e-3  # every joint centre within 1 mm, every frame


def test_up_axis_given_and_checked(walk, caplog):
    poses, dt = walk
    zup = parse_bvh(build_bvh("cmu", poses, dt, to_file=TO_ZUP), "z.bvh")
    auto = retarget_bvh(zup, HUMAN)
    given = retarget_bvh(zup, HUMAN, up="z")
    np.testing.assert_allclose(given.poses, auto.poses, atol=1e-9)
    with caplog.at_level("WARNING"):
        retarget_bvh(zup, HUMAN, up="y")
    assert "up='y' given, but the rest skeleton's pelvis-to-head direction" in caplog.text
    with pytest.raises(ValueError, match="up: expected one of"):
        retarget_bvh(zup, HUMAN, up="x")


def test_a_clip_that_cannot_be_retargeted_names_what_it_lacks(walk):
    poses, dt = walk
    bvh = parse_bvh(build_bvh("mixamo", poses[:3], dt, drop=("l_foot", "l_toe", "r_forearm", "r_hand")), "m.bvh")
    with pytest.raises(ValueError, match=rf"m\.bvh: cannot retarget onto model '{HUMAN.name}'.*lacks joints for "
                                         r"r_forearm \(tried RightForeArm.*l_foot \(tried LeftFoot"):
        retarget_bvh(bvh, HUMAN)


def test_name_map_keys_and_namespace():
    assert bvh_name_key("mixamorig:LeftForeArm") == "leftforearm"
    assert bvh_name_key("Character1:mixamorig:Hips") == "hips"
    assert set(HUMAN.segment_names) - {"chest"} <= set(HUMAN_BVH_NAMES)
    for side, other in (("l", "Right"), ("r", "Left")):
        assert not any(other in n for s, names in HUMAN_BVH_NAMES.items() if s.startswith(side + "_") for n in names)


def test_resolve_motion_takes_any_human_bvh(tmp_path, walk):
    poses, dt = walk
    p = tmp_path / "cmu_walk.bvh"
    p.write_text(build_bvh("cmu", poses, dt))
    mot = resolve_motion(p)
    assert mot.name == "cmu_walk" and mot.trajectory.n_frames == len(poses)
    assert _max_joint_error(mot.trajectory.poses, poses) < 1e-3
    zp = tmp_path / "z.bvh"
    zp.write_text(build_bvh("rigify", poses, dt, to_file=TO_ZUP))
    assert _max_joint_error(resolve_motion(zp, bvh_up="z").trajectory.poses, poses) < 1e-3


def test_mixamo_names_with_colons_load_as_their_own_model(tmp_path, walk):
    from vimocap.body import bvh_forward_kinematics, load_bvh

    poses, dt = walk
    p = tmp_path / "mixamo.bvh"
    p.write_text(build_bvh("mixamo", poses[:5], dt))
    traj, model = load_bvh(p, units_per_metre=1 / INCH)
    assert "mixamorig_LeftForeArm" in model.segment_names
    _, p_file = bvh_forward_kinematics(read_bvh(p), units_per_metre=1 / INCH)
    _, p_model = forward_kinematics(model, traj.poses)
    assert np.abs(p_model - p_file).max() < 1e-6  # the file's own skeleton, joint by joint


def test_synth_cli_takes_up_for_a_bvh_motion():
    import argparse

    from vimocap.cli import synth as synth_cli
    from vimocap.synth.generate import SynthConfig

    parser = argparse.ArgumentParser(prog="vimocap")
    synth_cli.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["synth", "--motion", "clip.bvh", "--up", "z", "--out", "x"])
    assert args.up == "z" and SynthConfig(motion=args.motion, bvh_up=args.up).bvh_up == "z"
    with pytest.raises(ValueError, match=r"SynthConfig\.bvh_up: expected one of"):
        SynthConfig(bvh_up="x")


def test_vimocap_synth_with_a_cmu_clip(tmp_path, walk):
    from vimocap.cli.main import main
    from vimocap.session import load_session

    poses, dt = walk
    clip = tmp_path / "cmu_walk.bvh"
    clip.write_text(build_bvh("cmu", poses, dt, to_file=TO_ZUP))
    rc = main(["synth", "--motion", str(clip), "--up", "z", "--out", str(tmp_path / "s"), "--duration", "2.0",
               "--cameras", "1", "--width", "160", "--height", "96", "--no-progress"])
    assert rc == 0
    session = load_session(tmp_path / "s")
    assert len(session.imus) == 10 and len(session.cameras) == 1
