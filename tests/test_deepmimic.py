"""DeepMimic clip import: exact against an independent composition of the clip's quaternions,
on every bundled clip; parsing errors; resampling and looping."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vimocap.body import (
    PoseTrajectory,
    default_humanoid,
    forward_kinematics,
    joint_rotation,
    load_deepmimic,
    loop_to_duration,
    parse_deepmimic,
    clip_to_trajectory,
    resample,
)

HUMAN = default_humanoid()
CLIPS = ["humanoid3d_dance_a", "humanoid3d_jump", "humanoid3d_kick", "humanoid3d_punch", "humanoid3d_run",
         "humanoid3d_walk", "walker_turn_left0"]

# The clip's joints in frame order with their parents (DeepMimic humanoid), written out here
# independently of vimocap.body.deepmimic.
ORDER = ["root", "chest", "neck", "right_hip", "right_knee", "right_ankle", "right_shoulder", "right_elbow",
         "left_hip", "left_knee", "left_ankle", "left_shoulder", "left_elbow"]
PARENT = {"chest": "root", "neck": "chest", "right_hip": "root", "right_knee": "right_hip",
          "right_ankle": "right_knee", "right_shoulder": "chest", "right_elbow": "right_shoulder"}
PARENT.update({k.replace("right", "left"): v.replace("right", "left") for k, v in list(PARENT.items())})
HINGES = {"right_knee", "right_elbow", "left_knee", "left_elbow"}
# Y-up -> Z-up: (x, y, z) -> (x, -z, y)
C = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])


def reference_pose(frames: np.ndarray, urdf_offsets: dict | None = None):
    """World orientations (T, 13, 3, 3) and positions (T, 13, 3) in Z-up, by composing the
    clip's normalised quaternions along the tree in the file's Y-up frame (scipy rotations)."""
    col = 8
    local = {"root": Rotation.from_quat(frames[:, [5, 6, 7, 4]]).as_matrix()}  # scipy is (x, y, z, w)
    for name in ORDER[1:]:
        if name in HINGES:
            local[name] = Rotation.from_rotvec(frames[:, col, None] * [0, 0, 1.0]).as_matrix()
            col += 1
        else:
            local[name] = Rotation.from_quat(frames[:, [col + 1, col + 2, col + 3, col]]).as_matrix()
            col += 4
    world, pos = {}, {}
    for name in ORDER:
        if name == "root":
            world[name] = local[name]
            pos[name] = frames[:, 1:4]
        else:
            par = PARENT[name]
            world[name] = world[par] @ local[name]
            if urdf_offsets is not None:
                pos[name] = pos[par] + world[par] @ (0.25 * urdf_offsets[name])
    R = np.stack([C @ world[n] @ C.T for n in ORDER], axis=1)
    p = np.stack([pos[n] @ C.T for n in ORDER], axis=1) if urdf_offsets is not None else None
    return R, p


def urdf_offsets(path) -> dict:
    root = ET.fromstring(path.read_text().replace("\x00", ""))
    return {j.get("name"): np.array([float(v) for v in j.find("origin").get("xyz").split()])
            for j in root.findall("joint")}


def synthetic_frames(seed: int, T: int = 12) -> np.ndarray:
    rng = np.random.default_rng(seed)
    cols = [np.full((T, 1), 1 / 30.0), rng.normal(size=(T, 3)) + [0, 0.9, 0]]
    for name in ORDER:
        if name in HINGES:
            cols.append(rng.uniform(-2, 2, size=(T, 1)))
        else:
            q = rng.normal(size=(T, 4))
            cols.append(q / np.linalg.norm(q, axis=1, keepdims=True) * rng.uniform(0.97, 1.03, size=(T, 1)))
    F = np.concatenate(cols, axis=1)
    F[-1, 0] = 0.0
    return F


def _clip_json(F, loop="wrap") -> str:
    return json.dumps({"Loop": loop, "Frames": F.tolist()})


# ----------------------------------------------------------------------------- real clips
@pytest.mark.parametrize("name", CLIPS)
def test_real_clip_import_is_exact(shared_data, name):
    path = shared_data / "motions" / f"{name}.txt"
    data = json.loads(path.read_text())
    F = np.array(data["Frames"], dtype=float)
    traj = load_deepmimic(path, HUMAN)
    assert traj.poses.shape == (F.shape[0], 34)
    assert traj.loop == (data["Loop"] == "wrap")
    assert np.allclose(traj.times, np.concatenate([[0], np.cumsum(F[:-1, 0])]))
    R, p = forward_kinematics(HUMAN, traj.poses)
    R_ref, p_ref = reference_pose(F, urdf_offsets(shared_data / "motions" / "skeleton" / "humanoid.urdf"))
    assert np.abs(R - R_ref).max() < 1e-9
    assert np.abs(p[:, 0] - F[:, 1:4] @ C.T).max() < 1e-12  # root position, Z-up
    assert np.abs(p - p_ref).max() < 1e-9  # every joint centre, with the URDF offsets x 0.25
    # angles continuous in time: no 2 pi jumps or Euler-branch switches between frames, except
    # where a shoulder switches solution to stay within its limits (dance_a raises the right
    # arm over the head past -180 deg abduction, and back)
    jump = np.abs(np.diff(traj.poses, axis=0)) > 1.0
    shoulders = np.concatenate([HUMAN.joint(j).dofs for j in ("r_shoulder", "l_shoulder")])
    others = np.setdiff1d(np.arange(3, 34), shoulders)
    assert not jump[:, others].any()
    assert jump[:, shoulders].any(axis=1).sum() <= 2  # there and back
    # the bundled clips stay within the default joint limits
    assert HUMAN.within_limits(traj.poses, tol=1e-9).all()


def test_real_clip_facing_and_height(shared_data):
    traj = load_deepmimic(shared_data / "motions" / "humanoid3d_walk.txt", HUMAN)
    _, p = forward_kinematics(HUMAN, traj.poses)
    # walks forward along +x (the model faces +x), pelvis about 0.85 m above the floor
    assert p[-1, 0, 0] - p[0, 0, 0] > 1.0
    assert 0.8 < np.median(p[:, 0, 2]) < 0.9
    head = p[:, HUMAN.segment_index("head"), 2]
    assert np.all(head > p[:, 0, 2] + 0.3)


def test_real_clip_resample_and_loop(shared_data):
    traj = load_deepmimic(shared_data / "motions" / "walker_turn_left0.txt", HUMAN)
    r = resample(HUMAN, traj, 120.0)
    assert np.allclose(np.diff(r.times), 1 / 120.0)
    assert r.duration <= traj.duration + 1e-12
    looped = resample(HUMAN, traj, 60.0, duration=3 * traj.duration)
    _, p = forward_kinematics(HUMAN, looped.poses)
    step = np.linalg.norm(np.diff(p[:, 0, :2], axis=0), axis=1)
    assert step.max() < 3 * np.median(step)  # no jump at the cycle boundaries
    yaw = looped.poses[:, HUMAN.dof_index("root_rz")]
    assert yaw[-1] - yaw[0] > 2.5 * (traj.poses[-1, 3] - traj.poses[0, 3]) > 0  # keeps turning left


# ----------------------------------------------------------------------------- synthetic clips
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_synthetic_clip_import_is_exact(seed):
    F = synthetic_frames(seed)
    traj = clip_to_trajectory(parse_deepmimic(_clip_json(F)), HUMAN)
    R, p = forward_kinematics(HUMAN, traj.poses)
    R_ref, _ = reference_pose(F)
    assert np.abs(R - R_ref).max() < 1e-9
    assert np.allclose(p[:, 0], F[:, 1:4] @ C.T)
    # the principal solution per frame reproduces the same orientations
    traj2 = clip_to_trajectory(parse_deepmimic(_clip_json(F)), HUMAN, continuous=False)
    assert np.abs(forward_kinematics(HUMAN, traj2.poses)[0] - R_ref).max() < 1e-9


def test_hinge_sign_convention():
    """Clip knee angles are about local +z (Y-up: the character's right); vimocap knee flexion is
    positive about +y, so the pose holds minus the clip angle; elbows keep the sign."""
    F = synthetic_frames(4, T=3)
    F[:, 4:8] = [1, 0, 0, 0]
    traj = clip_to_trajectory(parse_deepmimic(_clip_json(F)), HUMAN)
    assert np.allclose(traj.poses[:, HUMAN.dof_index("r_knee_y")], -F[:, 20])
    assert np.allclose(traj.poses[:, HUMAN.dof_index("r_elbow_y")], F[:, 29])


def test_quaternion_normalisation():
    F = synthetic_frames(5)
    G = F.copy()
    G[:, 8:12] *= 1.03
    a = clip_to_trajectory(parse_deepmimic(_clip_json(F)), HUMAN).poses
    b = clip_to_trajectory(parse_deepmimic(_clip_json(G)), HUMAN).poses
    assert np.allclose(a, b, atol=1e-12)


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda d: d.update(Frames=[f[:43] for f in d["Frames"]]), r"expected shape \(T, 44\)"),
        (lambda d: d.update(Loop="forever"), "Loop"),
        (lambda d: d["Frames"][2].__setitem__(0, 0.0), r"Frames\[2\]\[0\]: expected a positive frame duration"),
        (lambda d: d["Frames"][1].__setitem__(8, float("nan")), "finite"),
        (lambda d: [d["Frames"][3].__setitem__(i, 0.0) for i in range(4, 8)], "zero length"),
        (lambda d: d.pop("Frames"), "Frames"),
    ],
)
def test_parse_errors(mutate, match):
    d = json.loads(_clip_json(synthetic_frames(6)))
    mutate(d)
    with pytest.raises(ValueError, match=match):
        parse_deepmimic(json.dumps(d))  # Python's json writes and reads NaN
    with pytest.raises(ValueError, match="not valid JSON"):
        parse_deepmimic("{")


def test_missing_file(tmp_path):
    with pytest.raises(ValueError, match="cannot read"):
        load_deepmimic(tmp_path / "nothing.txt")


# ----------------------------------------------------------------------------- resampling
def _smooth_traj() -> PoseTrajectory:
    t = np.arange(31) / 30.0
    rng = np.random.default_rng(8)
    amp = rng.uniform(-0.5, 0.5, size=34)
    x = np.sin(2 * np.pi * t[:, None] * 0.5 + amp) * 0.6
    x[:, :3] = t[:, None] * [1.0, 0.2, 0.0] + [0, 0, 0.9]
    return PoseTrajectory(x, t, HUMAN.dof_names, False, "smooth")


def test_resample_reproduces_frames_and_slerps_between():
    traj = _smooth_traj()
    same = resample(HUMAN, traj, 30.0)
    R0, p0 = forward_kinematics(HUMAN, traj.poses)
    R1, p1 = forward_kinematics(HUMAN, same.poses)
    assert np.allclose(R0, R1, atol=1e-10) and np.allclose(p0, p1, atol=1e-10)
    half = resample(HUMAN, traj, 60.0)
    assert half.n_frames == 61
    for info in HUMAN.joints:
        if info.type == "hinge":
            continue
        A = joint_rotation(HUMAN, traj.poses[:-1], info.name)
        B = joint_rotation(HUMAN, traj.poses[1:], info.name)
        M = joint_rotation(HUMAN, half.poses[1::2], info.name)
        # the midpoint is half-way along the geodesic from A to B
        rel_am = Rotation.from_matrix(np.swapaxes(A, -1, -2) @ M).as_rotvec()
        rel_ab = Rotation.from_matrix(np.swapaxes(A, -1, -2) @ B).as_rotvec()
        assert np.allclose(rel_am, 0.5 * rel_ab, atol=1e-10)
    k = HUMAN.dof_index("r_knee_y")
    assert np.allclose(half.poses[1::2, k], 0.5 * (traj.poses[:-1, k] + traj.poses[1:, k]))


def test_loop_to_duration_moves_each_cycle_on():
    F = synthetic_frames(9, T=5)
    F[:, 1:4] = np.linspace([0, 0.9, 0], [1.0, 0.9, 0.5], 5)  # Y-up: forward x and to the right (+z)
    F[-1, 4:] = F[0, 4:]
    F[:, 4:8] = [1, 0, 0, 0]
    traj = clip_to_trajectory(parse_deepmimic(_clip_json(F)), HUMAN)
    long = loop_to_duration(HUMAN, traj, 2.5 * traj.duration)
    assert long.n_frames == 1 + 3 * (traj.n_frames - 1)
    assert np.allclose(np.diff(long.times), np.diff(traj.times)[0])
    tdofs = HUMAN.joints[0].dofs[:3]
    disp = traj.poses[-1, tdofs] - traj.poses[0, tdofs]
    assert np.allclose(long.poses[8, tdofs] - long.poses[4, tdofs], disp, atol=1e-12)
    assert np.allclose(long.poses[4::4, 6:], long.poses[0, 6:][None], atol=1e-9)
    with pytest.raises(ValueError, match="not a looping clip"):
        loop_to_duration(HUMAN, PoseTrajectory(traj.poses, traj.times, traj.dof_names, False), 10.0)


def test_resample_errors():
    traj = _smooth_traj()
    with pytest.raises(ValueError, match="rate_hz"):
        resample(HUMAN, traj, 0.0)
    with pytest.raises(ValueError, match="not a looping clip"):
        resample(HUMAN, traj, 30.0, duration=5.0)
    other = default_humanoid().dof_names[:-1] + ("extra",)
    with pytest.raises(ValueError, match="do not match"):
        resample(HUMAN, PoseTrajectory(traj.poses, traj.times, other), 30.0)
