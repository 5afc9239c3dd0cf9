"""Offline LOESS smoothing of tracked trajectories (vimocap.results.smooth, ``vimocap smooth``)."""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
import pytest
from _sessions import synced_synthetic_session
from hypothesis import given, settings
from hypothesis import strategies as st

from vimocap.body import default_humanoid, joint_positions
from vimocap.cli import smooth as smooth_cli
from vimocap.geometry.rotations import geodesic_angle
from vimocap.results import build_result, load_result, save_result, truth_result
from vimocap.results.smooth import SmoothConfig, loess_weights, smooth_poses, smooth_result, smooth_result_folder
from vimocap.tracking.twist_moves import TwistJoint, joint_rotation

HUMAN = default_humanoid()


def _times(rng, T, step=0.04, jitter=0.0, drop=0.0):
    t = np.arange(T) * step + rng.uniform(-jitter, jitter, T) * step
    keep = rng.uniform(size=T) >= drop
    keep[:2] = True
    return np.sort(t[keep])


def _loess_reference(t, y, window_s, degree):
    """Plain per-frame weighted polynomial fit (numpy.polyfit) evaluated at each frame's time."""
    out = np.empty_like(y)
    half = 0.5 * window_s
    for i in range(t.size):
        dt = t - t[i]
        sel = np.abs(dt) <= half * (1.0 - 1e-9)
        w = (1.0 - np.abs(dt[sel] / half) ** 3) ** 3
        d = degree
        while d > 0 and np.count_nonzero(w > 0) < d + 1:
            d -= 1
        # polyfit minimises sum (w_i r_i)^2: pass the square roots of the LOESS weights
        coef = np.polyfit(dt[sel] / half, y[sel], d, w=np.sqrt(w))
        out[i] = coef[-1]
    return out


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 3), st.floats(0.15, 0.8), st.booleans())
def test_loess_matches_a_plain_polyfit_per_frame(seed, degree, window, uneven):
    rng = np.random.default_rng(seed)
    t = _times(rng, 40, jitter=0.3 if uneven else 0.0, drop=0.2 if uneven else 0.0)
    y = rng.normal(size=t.size)
    idx, w = loess_weights(t, window, degree)
    fast = np.einsum("tm,tm->t", w, y[idx])
    np.testing.assert_allclose(fast, _loess_reference(t, y, window, degree), atol=1e-8)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-9)  # a constant is reproduced


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 3), st.floats(0.2, 0.8))
def test_loess_reproduces_polynomials_of_its_degree(seed, degree, window):
    rng = np.random.default_rng(seed)
    t = _times(rng, 50, jitter=0.3, drop=0.1)
    coef = rng.normal(size=degree + 1)
    y = np.polyval(coef, t - t.mean())
    idx, w = loess_weights(t, window, degree)
    n_eff = (w != 0).sum(axis=1)
    full = n_eff >= degree + 1  # frames with enough neighbours keep their degree
    np.testing.assert_allclose(np.einsum("tm,tm->t", w, y[idx])[full], y[full], atol=1e-8 * (1 + np.abs(y).max()))


def test_convention_smooth_window_is_the_full_width():
    """``window_s`` is the full width: samples window/2 away (or more) get no weight, closer ones do."""
    t = np.arange(21) * 0.04
    idx, w = loess_weights(t, 0.4, 0)
    i = 10
    dt = np.abs(t[idx[i]] - t[i])
    assert np.all(w[i][dt >= 0.2 - 1e-12] == 0.0)
    assert np.all(w[i][(dt < 0.2 - 1e-9)] > 0.0)
    assert np.count_nonzero(w[i]) == 9  # 0.4 s at 25 fps: frames -4..4


def test_loess_bad_input():
    with pytest.raises(ValueError, match="increasing"):
        loess_weights([0.0, 0.1, 0.1], 0.4, 2)
    with pytest.raises(ValueError, match="finite"):
        loess_weights([0.0, np.nan], 0.4, 2)
    with pytest.raises(ValueError, match="window_s"):
        SmoothConfig(window_s=0.0)
    with pytest.raises(ValueError, match="window_s"):
        SmoothConfig(window_s=float("inf"))
    with pytest.raises(ValueError, match="degree"):
        SmoothConfig(degree=4)
    with pytest.raises(ValueError, match="poses"):
        smooth_poses(HUMAN, np.zeros((5, 3)), np.arange(5) * 0.04)
    with pytest.raises(ValueError, match="times"):
        smooth_poses(HUMAN, np.zeros((5, HUMAN.n_dofs)), np.arange(4) * 0.04)
    x = np.zeros((5, HUMAN.n_dofs))
    x[2, 7] = np.nan
    with pytest.raises(ValueError, match="finite"):
        smooth_poses(HUMAN, x, np.arange(5) * 0.04)


def _motion(T, rng, step=0.04):
    """A smooth motion within the limits: every angle a slow sinusoid about the middle of its range."""
    t = np.arange(T) * step
    lo, hi = np.maximum(HUMAN.lower, -2.0), np.minimum(HUMAN.upper, 2.0)
    mid, amp = 0.5 * (lo + hi), 0.25 * (hi - lo)
    phase = rng.uniform(0, 2 * np.pi, HUMAN.n_dofs)
    x = mid + amp * np.sin(2 * np.pi * 0.5 * t[:, None] + phase)
    x[:, :3] = np.stack([1.2 * t, 0.1 * np.sin(t), 0.95 + 0.02 * np.sin(3 * t)], axis=1)
    return t, x


def _three_axis(model):
    return [TwistJoint(np.asarray(j.rotation_dofs), np.stack([model.dof_axis[d] for d in j.rotation_dofs]),
                       np.zeros(3), j.name) for j in model.joints if len(j.rotation_dofs) == 3]


def test_smooth_poses_keeps_a_still_pose_and_a_uniform_hinge_turn():
    rng = np.random.default_rng(1)
    _, x = _motion(30, rng)
    still = np.repeat(x[:1], 30, axis=0)
    t = np.arange(30) * 0.04
    np.testing.assert_allclose(smooth_poses(HUMAN, still, t), still, atol=1e-9)
    turn = still.copy()
    knee = HUMAN.dof_names.index("r_knee_y")
    turn[:, knee] = np.linspace(0.1, 1.5, 30)  # a uniform flexion: degree 1, kept exactly
    turn[:, :3] += np.outer(t, [1.0, 0.2, 0.0])  # and a uniform walk forward
    np.testing.assert_allclose(smooth_poses(HUMAN, turn, t), turn, atol=1e-9)


def test_smooth_poses_rotation_representation_does_not_matter():
    """The same rotations written with angles 2 pi apart, or a three-axis joint's other Euler
    solution, smooth to the same rotations (quaternion fit with continuous signs)."""
    rng = np.random.default_rng(2)
    t, x = _motion(40, rng)
    y = x.copy()
    y[::3, 6:9] += 2 * np.pi  # the chest's angles wrapped on every third frame
    knee = HUMAN.dof_names.index("l_knee_y")
    y[1::4, knee] -= 2 * np.pi  # and a hinge's
    a, b = smooth_poses(HUMAN, x, t), smooth_poses(HUMAN, y, t)
    for j in _three_axis(HUMAN):
        ang = geodesic_angle(joint_rotation(a, j), joint_rotation(b, j))
        assert np.max(ang) < 1e-7, j.name
    np.testing.assert_allclose(np.angle(np.exp(1j * (a[:, knee] - b[:, knee]))), 0.0, atol=1e-9)


def test_smooth_poses_through_a_half_turn():
    """The root turning through 180 deg: its quaternion's scalar part changes sign there (the
    canonical quaternion flips); the signs are made continuous first, so a uniform turn stays
    uniform (within 1e-5 rad of the raw turn)."""
    T = 40
    t = np.arange(T) * 0.04
    x = np.repeat(HUMAN.zero_pose()[None], T, axis=0)
    x[:, 2] = 0.95
    x[:, 3] = np.linspace(2.8, 3.6, T)  # root yaw across pi
    sm = smooth_poses(HUMAN, x, t)
    root = _three_axis(HUMAN)[0]
    assert root.name == "root"
    assert np.max(geodesic_angle(joint_rotation(sm, root), joint_rotation(x, root))) < 1e-5


def test_smooth_poses_takes_out_jitter_and_keeps_within_limits():
    """White noise of 0.03 rad on every angle: the smoothed poses' joint positions are closer to
    the smooth truth (RMS error at most 0.7 of the noisy one; ~0.55 expected from the weights),
    and every angle stays within its limits."""
    rng = np.random.default_rng(3)
    t, x = _motion(125, rng)
    noisy = x.copy()
    noisy[:, 3:] += rng.normal(0.0, 0.03, (x.shape[0], HUMAN.n_dofs - 3))
    noisy = np.clip(noisy, HUMAN.lower, HUMAN.upper)
    sm = smooth_poses(HUMAN, noisy, t)
    P, Pn, Ps = (joint_positions(HUMAN, p) for p in (x, noisy, sm))
    err_n = np.sqrt(np.mean(np.sum((Pn - P) ** 2, axis=-1)))
    err_s = np.sqrt(np.mean(np.sum((Ps - P) ** 2, axis=-1)))
    assert err_s < 0.7 * err_n, (err_s, err_n)
    rot = HUMAN.dof_is_rotation
    assert np.all(sm[:, rot] >= HUMAN.lower[rot] - 1e-9) and np.all(sm[:, rot] <= HUMAN.upper[rot] + 1e-9)


def test_smooth_poses_near_gimbal_lock():
    """A ball joint passing through gimbal lock of its Euler angles (middle angle at 90 deg): the
    smoothed rotations stay close to the raw smooth ones (the fit is of quaternions, the IK picks
    the angles)."""
    rng = np.random.default_rng(4)
    T = 40
    t = np.arange(T) * 0.04
    x = np.repeat(_motion(1, rng)[1], T, axis=0)
    j = next(jj for jj in _three_axis(HUMAN) if jj.name == "r_shoulder")
    lo, hi = HUMAN.lower[j.dofs[1]], HUMAN.upper[j.dofs[1]]
    x[:, j.dofs[1]] = np.clip(np.pi / 2 + 0.1 * np.sin(2 * np.pi * 0.5 * t), lo, hi)
    x[:, j.dofs[0]] = 0.3 * np.sin(2 * np.pi * 0.3 * t)
    sm = smooth_poses(HUMAN, x, t)
    assert np.all(np.isfinite(sm))
    ang = geodesic_angle(joint_rotation(sm, j), joint_rotation(x, j))
    assert np.max(ang) < np.radians(1.0)


def _sensors():
    return [("pelvis_imu", "pelvis", "tracking"), ("l_forearm_imu", "l_forearm", "validation")]


@pytest.fixture(scope="module")
def synth_session(tmp_path_factory):
    from vimocap.synth import SynthConfig

    # the true clocks (the evaluation reads the measured sensors on the reference timeline)
    return synced_synthetic_session(SynthConfig(body="capsules", motion="walk", duration=2.0, cameras=1, width=160, height=96, seed=5),
                                    tmp_path_factory.mktemp("synth") / "s")


def test_smooth_result_recomputes_sensors_and_keeps_tracking_time(synth_session, tmp_path):
    """A result made from the session's truth with jitter added: smoothing brings its joints
    closer to the truth, its virtual sensors follow the smoothed poses, the tracker's seconds
    and config are kept, energies are dropped; the CLI writes a folder that loads."""
    from vimocap.evaluate.result_eval import evaluate_result
    from vimocap.results.build import virtual_sensor_orientations
    from vimocap.session.io import load_session

    truth = truth_result(synth_session)
    rng = np.random.default_rng(5)
    a = truth.arrays
    noisy_poses = a["poses"].copy()
    noisy_poses[:, 3:] += rng.normal(0.0, 0.03, noisy_poses[:, 3:].shape)
    noisy_poses = np.clip(noisy_poses, truth.model.lower, truth.model.upper)
    sess = load_session(synth_session)
    names = [str(n) for n in a["sensor_names"]]
    segs = [sess.imu(n).segment for n in names]
    noisy = build_result(truth.model, noisy_poses, a["times"], a["frame_index"], session=truth.session,
                         mode="hybrid", sensor_names=names, sensor_roles=[str(r) for r in a["sensor_roles"]],
                         segments=segs, R_BS=a["R_BS"], R_WI=a["R_WI"], energies=np.full(len(a["times"]), 0.1),
                         seconds=12.5, config={"particles": 150}, details={"rng_state": {"x": 1}})
    sm = smooth_result(noisy)
    err = [np.sqrt(np.mean(np.sum((r.arrays["joints"] - a["joints"]) ** 2, axis=-1))) for r in (noisy, sm)]
    assert err[1] < 0.8 * err[0], err
    R_IS = virtual_sensor_orientations(truth.model, sm.poses, segs, a["R_BS"], a["R_WI"])
    from vimocap.geometry.quaternions import quat_to_matrix

    assert np.max(geodesic_angle(quat_to_matrix(sm.arrays["q_IS_virtual_wxyz"]), R_IS)) < 1e-9
    assert sm.seconds == 12.5 and sm.fps == noisy.fps and sm.config["particles"] == 150
    assert np.all(np.isnan(sm.arrays["energies"]))
    assert "rng_state" not in sm.details and sm.details["smoothing"]["window_s"] == 0.4
    # the validation error of the smoothed result is lower than the jittered one's
    src = save_result(noisy, tmp_path / "noisy")
    # the result's session reference is relative to its folder
    src_res = dataclasses.replace(load_result(src))
    assert src_res.frames == noisy.frames
    out = tmp_path / "smoothed"
    code = smooth_cli.run(argparse.Namespace(result=str(src), out=str(out), window=0.4, degree=2, overwrite=False))
    assert code == 0
    back = load_result(out)
    np.testing.assert_allclose(back.poses, sm.poses, atol=1e-12)
    assert back.session_path().resolve() == truth.session_path().resolve()
    ev_n, ev_s = evaluate_result(src), evaluate_result(out)
    assert ev_s["mpjpe_mm"] < ev_n["mpjpe_mm"]
    assert ev_s["validation_deg_mean"] < ev_n["validation_deg_mean"]
    # nothing overwritten without --overwrite, and never the input itself
    before = (out / "result.npz").read_bytes()
    with pytest.raises(ValueError, match="overwrite"):
        smooth_result_folder(src, out)
    assert (out / "result.npz").read_bytes() == before
    with pytest.raises(ValueError, match="input RESULT"):
        smooth_result_folder(src, src, overwrite=True)
    smooth_result_folder(src, out, SmoothConfig(window_s=0.2), overwrite=True)
    assert load_result(out).details["smoothing"]["window_s"] == 0.2


def test_smooth_result_refuses_a_checkpoint(synth_session):
    truth = truth_result(synth_session)
    with pytest.raises(ValueError, match="unfinished"):
        smooth_result(dataclasses.replace(truth, complete=False))
    with pytest.raises(ValueError, match="TrackingResult"):
        smooth_result("not a result")


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_average_poses_takes_the_geodesic_midpoint(seed):
    """Two estimates of the same frames: each three-axis joint's mean is the midpoint of the
    geodesic between its two rotations (slerp at 1/2), whichever estimate comes first; hinges and
    translations the plain mean."""
    from vimocap.geometry.quaternions import matrix_to_quat, quat_slerp, quat_to_matrix
    from vimocap.results.smooth import average_poses

    rng = np.random.default_rng(seed)
    _, a = _motion(12, rng)
    b = np.clip(a + np.r_[np.zeros(3), np.ones(HUMAN.n_dofs - 3)] * rng.normal(0.0, 0.15, a.shape),
                HUMAN.lower, HUMAN.upper)
    b[:, :3] += rng.normal(0.0, 0.02, (a.shape[0], 3))
    m, m2 = average_poses(HUMAN, a, b), average_poses(HUMAN, b, a)
    for j in _three_axis(HUMAN):
        qa, qb = matrix_to_quat(joint_rotation(a, j)), matrix_to_quat(joint_rotation(b, j))
        mid = quat_to_matrix(quat_slerp(qa, qb, 0.5))
        assert np.max(geodesic_angle(joint_rotation(m, j), mid)) < 1e-7, j.name
        assert np.max(geodesic_angle(joint_rotation(m2, j), mid)) < 1e-7, j.name
    hinge = [HUMAN.dof_names.index(n) for n in ("r_knee_y", "l_elbow_y")]
    np.testing.assert_allclose(m[:, hinge], 0.5 * (a[:, hinge] + b[:, hinge]), atol=1e-12)
    np.testing.assert_allclose(m[:, :3], 0.5 * (a[:, :3] + b[:, :3]), atol=1e-12)
    with pytest.raises(ValueError, match="shape"):
        average_poses(HUMAN, a, b[:-1])
    with pytest.raises(ValueError, match="weight_b"):
        average_poses(HUMAN, a, b, weight_b=1.5)
