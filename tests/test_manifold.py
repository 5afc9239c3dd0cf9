"""Pose manifold: active/passive split and reconstruction of passive joints from sensors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vimocap.body import default_humanoid, forward_kinematics
from vimocap.geometry import exp_so3, geodesic_angle
from vimocap.manifold import reconstruct, reconstruct_reference, split_for_sensors

MODEL = default_humanoid()
TRACKING = ("pelvis", "r_shank", "l_shank", "r_forearm", "l_forearm")


def sensors(rng, segments=TRACKING):
    return [(f"imu_{s}", s, exp_so3(rng.normal(size=3))) for s in segments]


def random_poses(rng, n, shrink=0.9):
    """Poses inside the joint limits (a margin keeps the generating branch strictly inside)."""
    lo = np.where(np.isfinite(MODEL.lower), MODEL.lower, -np.pi)
    hi = np.where(np.isfinite(MODEL.upper), MODEL.upper, np.pi)
    mid, half = (lo + hi) / 2, (hi - lo) / 2 * shrink
    x = rng.uniform(mid - half, mid + half, size=(n, MODEL.n_dofs))
    x[:, :3] = rng.normal(scale=[2, 2, 0.2], size=(n, 3)) + [0, 0, 0.9]
    return x


def virtual(x, sens, R_WI=None):
    R_WI = np.eye(3) if R_WI is None else R_WI
    R, _ = forward_kinematics(MODEL, x)
    return np.stack([R_WI.T @ R[..., MODEL.segment_index(seg), :, :] @ R_BS for _, seg, R_BS in sens], axis=-3)


def test_default_split_matches_the_paper():
    sp = split_for_sensors(MODEL, sensors(np.random.default_rng(0)))
    joints = {g.sensor: g.joint for g in sp.groups}
    assert joints == {
        "imu_pelvis": "root",
        "imu_r_shank": "r_hip",
        "imu_l_shank": "l_hip",
        "imu_r_forearm": "r_shoulder",
        "imu_l_forearm": "l_shoulder",
    }
    assert sp.passive.sum() == 15
    assert sp.active_dofs.size == MODEL.n_dofs - 15
    # knees, elbows and the root translation stay active
    for name in ("r_knee_y", "l_knee_y", "r_elbow_y", "l_elbow_y", "root_tx", "root_tz"):
        assert not sp.passive[MODEL.dof_index(name)]
    # the root orientation is solved before the hips and shoulders
    order = [g.joint for g in sp.groups]
    assert order.index("root") < order.index("r_hip") and order.index("root") < order.index("l_shoulder")


def test_shank_and_foot_sensors_make_hip_then_ankle_passive():
    sp = split_for_sensors(MODEL, sensors(np.random.default_rng(0), ("pelvis", "r_shank", "r_foot")))
    order = [g.joint for g in sp.groups]
    assert order == ["root", "r_hip", "r_ankle"]
    assert not sp.passive[MODEL.dof_index("r_knee_y")]


def test_forearm_sensor_makes_shoulder_passive_and_elbow_active():
    sp = split_for_sensors(MODEL, sensors(np.random.default_rng(0), ("r_forearm",)))
    assert sp.groups[0].joint == "r_shoulder"
    assert not sp.passive[MODEL.dof_index("r_elbow_y")]


@settings(max_examples=25)
@given(st.integers(0, 2**32 - 1))
def test_round_trip_recovers_passive_angles_and_sensors(seed):
    rng = np.random.default_rng(seed)
    sens = sensors(rng)
    sp = split_for_sensors(MODEL, sens)
    x = random_poses(rng, 64)
    R_IS = virtual(x, sens)
    x_active = x.copy()
    x_active[:, sp.passive] = rng.normal(size=(64, int(sp.passive.sum())))  # garbage: must be overwritten
    res = reconstruct(sp, x_active, R_IS, reference=x)
    assert res.feasible.all()
    assert not res.is_ls.any()
    # the virtual sensors of the reconstructed pose equal the measurements within 1e-9 rad
    err = geodesic_angle(virtual(res.poses, sens), R_IS)
    assert err.max() < 1e-9
    # and with the true pose as reference, the original passive angles on the matching branch
    np.testing.assert_allclose(res.poses, x, atol=1e-9)


@settings(max_examples=10)
@given(st.integers(0, 2**32 - 1))
def test_kernel_matches_numpy_reference(seed):
    rng = np.random.default_rng(seed)
    sens = sensors(rng)
    sp = split_for_sensors(MODEL, sens)
    x = random_poses(rng, 40)
    R_IS = virtual(x, sens)
    # per-particle noisy orientations: each particle its own draw
    noise = exp_so3(rng.normal(scale=0.03, size=(40, len(sens), 3)))
    R_noisy = R_IS @ noise
    ref_pose = random_poses(rng, 40)
    fast = reconstruct(sp, x, R_noisy, reference=ref_pose)
    ref = reconstruct_reference(sp, x, R_noisy, reference=ref_pose)
    np.testing.assert_allclose(fast.poses, ref.poses, atol=1e-10)
    np.testing.assert_array_equal(fast.feasible, ref.feasible)
    np.testing.assert_array_equal(fast.branch, ref.branch)
    np.testing.assert_array_equal(fast.within_limits, ref.within_limits)


def test_noisy_draws_satisfy_their_own_orientations():
    rng = np.random.default_rng(7)
    sens = sensors(rng)
    sp = split_for_sensors(MODEL, sens)
    x = random_poses(rng, 1)[0]
    R_IS = virtual(x, sens)
    draws = R_IS @ exp_so3(rng.normal(scale=0.04, size=(200, len(sens), 3)))
    res = reconstruct(sp, np.broadcast_to(x, (200, MODEL.n_dofs)), draws)
    err = geodesic_angle(virtual(res.poses, sens), draws)
    # every particle fulfils its own draw exactly (inside the limits or flagged)
    assert err[res.feasible].max() < 1e-9
    assert res.feasible.mean() > 0.8


def test_imu_to_world_rotation_is_applied():
    rng = np.random.default_rng(3)
    sens = sensors(rng)
    sp = split_for_sensors(MODEL, sens)
    R_WI = exp_so3([0.0, 0.0, 1.2])  # heading offset between the IMU and camera worlds
    x = random_poses(rng, 16)
    R_IS = virtual(x, sens, R_WI)
    res = reconstruct(sp, x, R_IS, R_WI=R_WI, reference=x)
    np.testing.assert_allclose(res.poses, x, atol=1e-9)
    wrong = reconstruct(sp, x, R_IS, reference=x)
    assert np.abs(wrong.poses - x).max() > 0.1


def test_broadcast_shapes():
    rng = np.random.default_rng(4)
    sens = sensors(rng)
    sp = split_for_sensors(MODEL, sens)
    x = random_poses(rng, 6).reshape(2, 3, -1)
    R_IS = virtual(x[0, 0], sens)  # one measurement for all particles
    res = reconstruct(sp, x, R_IS)
    assert res.poses.shape == (2, 3, MODEL.n_dofs)
    assert res.feasible.shape == (2, 3) and res.branch.shape == (2, 3, 5)


def test_alternative_decomposition_two_shoulder_axes_and_elbow():
    rng = np.random.default_rng(5)
    sens = sensors(rng, ("r_forearm",))
    passive = {"imu_r_forearm": ("r_shoulder_x", "r_shoulder_z", "r_elbow_y")}
    sp = split_for_sensors(MODEL, sens, passive)
    g = sp.groups[0]
    assert not g.standard and g.between2.size == 1  # the active shoulder_y sits between z and the elbow
    assert not sp.passive[MODEL.dof_index("r_shoulder_y")]
    x = random_poses(rng, 200)
    R_IS = virtual(x, sens)
    res = reconstruct(sp, x, R_IS, reference=x)
    assert not res.is_ls.any()  # the true active angle always admits the true pose
    assert geodesic_angle(virtual(res.poses, sens), R_IS).max() < 1e-9
    np.testing.assert_allclose(res.poses, x, atol=1e-9)


def test_non_orthogonal_decomposition_flags_unreachable_particles():
    # hip flexion and rotation plus the knee passive, hip abduction active between them:
    # the IK axes (y, A z, A y) are not orthogonal, so some targets have no exact solution
    rng = np.random.default_rng(8)
    sens = sensors(rng, ("r_shank",))
    sp = split_for_sensors(MODEL, sens, {"imu_r_shank": ("r_hip_y", "r_hip_z", "r_knee_y")})
    x = random_poses(rng, 300)
    R_IS = virtual(x, sens)
    exact = reconstruct(sp, x, R_IS, reference=x)
    assert not exact.is_ls.any()
    assert geodesic_angle(virtual(exact.poses, sens), R_IS).max() < 1e-9
    # with a wrong active abduction the target can be unreachable: flagged, never hidden
    x_bad = x.copy()
    x_bad[:, MODEL.dof_index("r_hip_x")] += rng.uniform(0.4, 0.9, size=300) * rng.choice([-1, 1], size=300)
    bad = reconstruct(sp, x_bad, R_IS, reference=x_bad)
    ls = bad.is_ls[:, 0]
    assert ls.any()
    assert not bad.feasible[ls].any()
    err = geodesic_angle(virtual(bad.poses, sens), R_IS)[:, 0]
    assert np.all(err[~ls] < 1e-9)
    assert np.all(err[ls] > 1e-6)
    ref = reconstruct_reference(sp, x_bad, R_IS, reference=x_bad)
    np.testing.assert_array_equal(ref.is_ls, bad.is_ls)
    np.testing.assert_allclose(bad.poses[~ls], ref.poses[~ls], atol=1e-9)


def test_out_of_limit_solutions_are_marked():
    rng = np.random.default_rng(6)
    sens = sensors(rng, ("r_shank",))
    sp = split_for_sensors(MODEL, sens)
    x = random_poses(rng, 50)
    hip = MODEL.dof_index("r_hip_x")
    x[:, hip] = MODEL.upper[hip] + 0.3  # beyond the abduction limit on both branches
    res = reconstruct(sp, x, virtual(x, sens), reference=x)
    assert (~res.within_limits[:, 0]).any()
    assert not res.feasible[~res.within_limits[:, 0]].any()


def test_split_errors_name_the_sensor():
    rng = np.random.default_rng(0)
    two_on_pelvis = sensors(rng, ("pelvis", "pelvis"))
    two_on_pelvis[1] = ("imu_b", "pelvis", two_on_pelvis[1][2])
    with pytest.raises(ValueError, match="imu_b"):
        split_for_sensors(MODEL, two_on_pelvis)
    with pytest.raises(ValueError, match="unknown segment"):
        split_for_sensors(MODEL, [("s", "tail", np.eye(3))])
    with pytest.raises(ValueError, match="R_BS"):
        split_for_sensors(MODEL, [("s", "pelvis", 2 * np.eye(3))])
    with pytest.raises(ValueError, match="not a rotational DoF on the chain"):
        split_for_sensors(MODEL, [("s", "r_shank", np.eye(3))], {"s": ("l_hip_y", "l_hip_x", "l_hip_z")})
    with pytest.raises(ValueError, match="unknown sensors"):
        split_for_sensors(MODEL, [("s", "r_shank", np.eye(3))], {"t": "r_hip"})
    with pytest.raises(ValueError, match="already passive"):
        split_for_sensors(MODEL, [("a", "r_shank", np.eye(3)), ("b", "r_foot", np.eye(3))], {"b": "r_hip"})


def test_reconstruct_rejects_bad_shapes():
    sp = split_for_sensors(MODEL, sensors(np.random.default_rng(0)))
    with pytest.raises(ValueError, match="x"):
        reconstruct(sp, np.zeros(5), np.broadcast_to(np.eye(3), (5, 3, 3)))
    with pytest.raises(ValueError, match="R_IS"):
        reconstruct(sp, np.zeros(MODEL.n_dofs), np.broadcast_to(np.eye(3), (4, 3, 3)))
    with pytest.raises(ValueError, match="R_IS"):
        reconstruct(sp, np.zeros(MODEL.n_dofs), np.full((5, 3, 3), np.nan))


def test_kernels_compile_once_whatever_the_callers_arrays():
    """Read-only or writeable inputs, one sensor or several: each manifold and IK kernel gets one
    signature, so a fresh install compiles each once (a read-only array is another numba type; a
    column of a multi-sensor array another layout)."""
    from vimocap.ik import _three_axis_kernel as ik_k
    from vimocap.manifold import _kernels as man_k

    kernels = (ik_k.three_axis_kernel_yx, ik_k.three_axis_kernel_ang, man_k.group_targets, man_k.select_branch)
    rng = np.random.default_rng(5)

    def run(segments, n, frozen):
        sens = sensors(rng, segments)
        x = random_poses(rng, n)
        R_IS = virtual(x, sens)
        ref = x.copy()
        if frozen:
            for a in (x, R_IS, ref):
                a.setflags(write=False)
        assert reconstruct(split_for_sensors(MODEL, sens), x, R_IS, reference=ref).feasible.all()

    # writeable inputs, a few particles (the angle kernel) and many (the atan2-argument kernel):
    # every kernel compiled (or loaded) once, whichever tests ran before
    for n in (10, 100):
        run(TRACKING, n, False)
    counts = [len(k.signatures) for k in kernels]
    for segments in (TRACKING, ("r_forearm",)):
        for n in (10, 100):
            for frozen in (False, True):
                run(segments, n, frozen)
    assert [len(k.signatures) for k in kernels] == counts, [k.signatures for k in kernels]
