"""R_WI and R_BS estimation on synthetic data with von Mises-Fisher orientation noise."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from vimocap.calibration import (
    estimate_R_BS,
    estimate_R_WI,
    estimate_R_WI_and_R_BS,
    rotation_mean,
    tilt_from_gravity,
    wahba,
)
from vimocap.calibration.imu_world import GRAVITY
from vimocap.geometry import exp_so3, geodesic_angle, rot_x, rot_y, rot_z
from vimocap.stats import sample_rotation_noise

SIGMA = math.radians(2.0)  # RMS angle of the sensor noise


def _random_rotations(rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], axis=-2)


def _noisy(R, rng, sigma=SIGMA):
    """Each rotation times an independent vMF rotation with RMS angle ``sigma``."""
    flat = R.reshape(-1, 3, 3)
    noise = sample_rotation_noise(np.eye(3), sigma, size=flat.shape[0], rng=rng, as_matrix=True)
    return (flat @ noise).reshape(R.shape)


def _deg(R1, R2):
    return np.rad2deg(geodesic_angle(R1, R2))


@pytest.fixture
def scene():
    """T frames of S sensors: true R_WI, R_BS, random segment orientations R_WB and noisy R_IS."""
    rng = np.random.default_rng(7)
    T, S = 300, 4
    R_WI = _random_rotations(rng, 1)[0]
    R_BS = _random_rotations(rng, S)
    R_WB = _random_rotations(rng, T * S).reshape(T, S, 3, 3)
    R_IS = _noisy(R_WI.T @ R_WB @ R_BS, rng)  # R_WI R_IS = R_WB R_BS, up to sensor noise
    return dict(rng=rng, T=T, S=S, R_WI=R_WI, R_BS=R_BS, R_WB=R_WB, R_IS=R_IS)


def test_convention_R_WI_maps_imu_frame_to_world():
    R_WI = rot_z(math.pi / 2)  # the IMU's x (north) is the world's y
    fit = estimate_R_WI(R_WB=rot_z(math.pi / 2)[None], R_BS=np.eye(3), R_IS=np.eye(3)[None])
    np.testing.assert_allclose(fit.R, R_WI, atol=1e-12)
    np.testing.assert_allclose(fit.R @ [1.0, 0, 0], [0, 1.0, 0], atol=1e-12)


def test_R_WI_with_known_R_BS_is_recovered_within_the_noise(scene):
    fit = estimate_R_WI(scene["R_WB"], scene["R_BS"], scene["R_IS"])
    n = scene["T"] * scene["S"]
    assert fit.n == n and fit.residuals_deg.shape == (scene["T"], scene["S"])
    assert _deg(fit.R, scene["R_WI"]) < 4 * math.degrees(SIGMA) / math.sqrt(n)
    assert abs(fit.rms_deg - math.degrees(SIGMA)) < 0.15 * math.degrees(SIGMA)
    assert fit.singular_values.min() > 0.99
    assert fit.heading_rad is None


def test_R_BS_from_a_calibration_pose(scene):
    rng = scene["rng"]
    # 120 frames of a held T-pose: the segments sway by ~1 deg around a fixed pose.
    T, S = 120, scene["S"]
    pose = _random_rotations(rng, S)
    R_WB = _noisy(np.broadcast_to(pose, (T, S, 3, 3)), rng, sigma=math.radians(1.0))
    R_IS = _noisy(scene["R_WI"].T @ R_WB @ scene["R_BS"], rng)
    fit = estimate_R_BS(R_WB, R_IS, scene["R_WI"])
    assert fit.R.shape == (S, 3, 3) and fit.residuals_deg.shape == (T, S) and fit.rms_deg.shape == (S,)
    err = _deg(fit.R, scene["R_BS"])
    assert np.all(err < 4 * math.degrees(SIGMA) / math.sqrt(T)), err
    np.testing.assert_allclose(fit.rms_deg, math.degrees(SIGMA), rtol=0.25)
    # R_WI defaults to the identity (aligned by construction).
    aligned = estimate_R_BS(R_WB, _noisy(R_WB @ scene["R_BS"], rng))
    assert np.all(_deg(aligned.R, scene["R_BS"]) < 1.0)


def test_joint_R_WI_and_R_BS_from_tracked_frames(scene):
    fit = estimate_R_WI_and_R_BS(scene["R_WB"], scene["R_IS"])
    n = scene["T"] * scene["S"]
    assert _deg(fit.R_WI, scene["R_WI"]) < 4 * math.degrees(SIGMA) / math.sqrt(n)
    assert np.all(_deg(fit.R_BS, scene["R_BS"]) < 4 * math.degrees(SIGMA) / math.sqrt(scene["T"]))
    assert abs(fit.rms_deg - math.degrees(SIGMA)) < 0.15 * math.degrees(SIGMA)
    assert fit.residuals_deg.shape == (scene["T"], scene["S"]) and fit.rms_deg_per_sensor.shape == (scene["S"],)
    assert fit.condition > 0.5 and fit.iterations >= 1 and fit.n_pairs > 0
    # One sensor alone, as a (T, 3, 3) input.
    one = estimate_R_WI_and_R_BS(scene["R_WB"][:, 0], scene["R_IS"][:, 0])
    assert one.R_BS.shape == (1, 3, 3) and _deg(one.R_WI, scene["R_WI"]) < 1.0


def test_joint_problem_needs_two_frames_and_two_rotation_axes(scene):
    with pytest.raises(ValueError, match="at least two frames"):
        estimate_R_WI_and_R_BS(scene["R_WB"][:1], scene["R_IS"][:1])
    # Segments that only turn about the world's vertical: the heading of R_WI and R_BS trade off.
    rng = scene["rng"]
    T = 50
    R_WB = rot_z(rng.uniform(-3, 3, T))[:, None] @ scene["R_WB"][0, :1]
    R_IS = scene["R_WI"].T @ R_WB @ scene["R_BS"][:1]
    with pytest.raises(ValueError, match="one axis"):
        estimate_R_WI_and_R_BS(R_WB, R_IS)
    with pytest.raises(ValueError, match="same shape"):
        estimate_R_WI_and_R_BS(scene["R_WB"], scene["R_IS"][:, :2])


def test_single_frame_heading_is_exact_but_flagged(scene, caplog):
    with caplog.at_level(logging.WARNING, logger="vimocap.calibration.imu_world"):
        fit = estimate_R_WI(scene["R_WB"][0, 0], scene["R_BS"][0], scene["R_IS"][0, 0])
    assert "single pair" in caplog.text and fit.n == 1 and fit.rms_deg < 1e-5
    # Noise is not averaged away: the error is the single sample's noise.
    assert _deg(fit.R, scene["R_WI"]) > 0.05


def test_heading_only_for_level_frames():
    rng = np.random.default_rng(3)
    psi = 1.234
    R_WI = rot_z(psi)
    T = 200
    R_WB = _random_rotations(rng, T)
    R_IS = _noisy(R_WI.T @ R_WB, rng)
    fit = estimate_R_WI(R_WB, np.eye(3), R_IS, tilt=np.eye(3))
    assert abs(fit.heading_rad - psi) < math.radians(0.3)
    np.testing.assert_allclose(fit.R, rot_z(fit.heading_rad), atol=1e-12)  # level by construction: no tilt
    full = estimate_R_WI(R_WB, np.eye(3), R_IS)
    assert _deg(full.R, R_WI) < 0.5
    with pytest.raises(ValueError, match="tilt"):
        estimate_R_WI(R_WB, np.eye(3), R_IS, tilt=np.eye(4))


def test_tilt_from_gravity_then_heading():
    rng = np.random.default_rng(11)
    R_tilt = rot_x(math.radians(3.0)) @ rot_y(math.radians(-2.0))  # the camera world is not quite level
    R_WI = R_tilt @ rot_z(-0.7)
    up_W = R_WI @ [0.0, 0.0, 1.0]
    # Static accelerometer samples of sensors whose pose in W is known (a calibration pose).
    N = 400
    R_WS = _random_rotations(rng, N)
    acc_S = np.einsum("nji,j->ni", R_WS, up_W) * GRAVITY + rng.normal(0, 0.05, (N, 3))
    acc_S[:20] *= 1.5  # twenty samples taken while moving
    tilt = tilt_from_gravity(acc_S, R_WS)
    assert tilt.n_used == N - 20 and tilt.n_rejected == 20
    assert math.degrees(math.acos(np.clip(tilt.up_W @ up_W, -1, 1))) < 0.1
    np.testing.assert_allclose(tilt.R_tilt @ [0, 0, 1.0], tilt.up_W, atol=1e-12)
    assert abs(tilt.tilt_deg - math.degrees(math.acos(up_W[2]))) < 0.1 and 0.1 < tilt.spread_deg < 1.0
    # Heading from frames of known pose, with the tilt fixed.
    R_WB = _random_rotations(rng, 100)
    R_IS = _noisy(R_WI.T @ R_WB, rng)
    fit = estimate_R_WI(R_WB, np.eye(3), R_IS, tilt=tilt.R_tilt)
    assert _deg(fit.R, R_WI) < 0.3 and abs(fit.heading_rad + 0.7) < math.radians(0.3)
    # A sensor lying on the world-defining board (R_WS = I).
    flat = tilt_from_gravity(np.array([[0.0, 0.0, GRAVITY]] * 5))
    np.testing.assert_allclose(flat.R_tilt, np.eye(3), atol=1e-12)
    with pytest.raises(ValueError, match="units must be m/s"):
        tilt_from_gravity(np.array([[0.0, 0.0, 1.0]] * 5))  # in g, not m/s^2
    with pytest.raises(ValueError, match="R_WS"):
        tilt_from_gravity(acc_S, R_WS[:3])


def test_wahba_and_its_degenerate_cases():
    rng = np.random.default_rng(5)
    R = _random_rotations(rng, 1)[0]
    v = rng.normal(size=(20, 3))
    fit = wahba(v, v @ R.T)
    np.testing.assert_allclose(fit.R, R, atol=1e-12)
    assert fit.max_deg < 1e-5  # an angle from arccos near 1 resolves only sqrt(2 eps) rad = 1.2e-6 deg
    with pytest.raises(ValueError, match="two non-parallel"):
        wahba(v[:1], v[:1] @ R.T)  # one direction: the rotation about it is free
    with pytest.raises(ValueError, match="two non-parallel"):
        wahba(np.outer([1, 2, 3.0], [1, 0, 0]), np.outer([1, 2, 3.0], [0, 1, 0]))


def test_rotation_mean_weights_and_axis():
    rng = np.random.default_rng(8)
    R0 = _random_rotations(rng, 2)
    Rs = _noisy(np.broadcast_to(R0, (500, 2, 3, 3)), rng)
    fit = rotation_mean(Rs)
    assert fit.R.shape == (2, 3, 3) and np.all(_deg(fit.R, R0) < 0.5)
    moved = rotation_mean(np.moveaxis(Rs, 0, 1), axis=1)
    np.testing.assert_allclose(moved.R, fit.R, atol=1e-12)
    # Weights: zero weight removes an outlier.
    data = np.concatenate([Rs[:, 0], R0[1][None]])
    w = np.ones(501)
    w[-1] = 0.0
    np.testing.assert_allclose(rotation_mean(data, weights=w).R, rotation_mean(Rs[:, 0]).R, atol=1e-12)
    with pytest.raises(ValueError, match="weights"):
        rotation_mean(data, weights=-w)
    with pytest.raises(ValueError, match="at least one"):
        rotation_mean(np.zeros((0, 3, 3)))


def test_shape_errors_name_the_arguments(scene):
    with pytest.raises(ValueError, match="broadcast"):
        estimate_R_WI(scene["R_WB"], scene["R_BS"], scene["R_IS"][:10, :3])
    with pytest.raises(ValueError, match="R_WB"):
        estimate_R_WI(np.ones((3, 2)), scene["R_BS"], scene["R_IS"])
    with pytest.raises(ValueError, match="R_WI"):
        estimate_R_BS(scene["R_WB"], scene["R_IS"], R_WI=np.eye(4))
    with pytest.raises(ValueError, match="weights"):
        estimate_R_WI(scene["R_WB"], scene["R_BS"], scene["R_IS"], weights=np.zeros(4))


def test_exact_data_is_fitted_exactly(scene):
    R_IS = scene["R_WI"].T @ scene["R_WB"] @ scene["R_BS"]
    fit = estimate_R_WI_and_R_BS(scene["R_WB"][:20], R_IS[:20])
    assert fit.rms_deg < 1e-5
    assert _deg(fit.R_WI, scene["R_WI"]) < 1e-6
    np.testing.assert_allclose(_deg(fit.R_BS, scene["R_BS"]), 0.0, atol=1e-6)
    assert _deg(exp_so3(np.zeros(3)), np.eye(3)) == 0.0


# ---------------------------------------------------------------------------- heading from directions
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from vimocap.calibration import heading_from_directions  # noqa: E402


def _directions(rng, n, max_elevation_deg=60.0):
    """n unit directions with elevation within +-max_elevation_deg (a horizontal part each)."""
    az = rng.uniform(-np.pi, np.pi, n)
    el = np.deg2rad(rng.uniform(-max_elevation_deg, max_elevation_deg, n))
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)


def _robust_cost(h, u, d, w, scale):
    """Reference: the Cauchy cost of the angle residuals about z, for a brute-force search."""
    a = np.arctan2(d[:, 1], d[:, 0]) - np.arctan2(u[:, 1], u[:, 0]) - h
    r = np.angle(np.exp(1j * a))
    return np.sum(w * np.log1p((r / scale) ** 2))


@settings(max_examples=40, deadline=None)
@given(st.floats(-math.pi, math.pi), st.integers(0, 2**31 - 1), st.floats(0.0, 3.0))
def test_heading_from_directions_recovers_a_known_heading(h, seed, noise_deg):
    rng = np.random.default_rng(seed)
    u = _directions(rng, 200)
    d = (rot_z(h) @ u.T).T
    d = d + rng.normal(scale=math.radians(noise_deg), size=d.shape)
    lengths = rng.uniform(0.2, 3.0, size=(200, 1))  # lengths do not matter
    fit = heading_from_directions(u * lengths, d, scale_deg=10.0)
    # 200 pairs with 3 deg of noise per axis: the mean's error is a fraction of a degree
    assert abs(math.degrees(math.remainder(fit.heading_rad - h, 2 * math.pi))) < 0.5 + 0.1 * noise_deg
    assert fit.n == 200 and fit.residuals_deg.shape == (200,)
    assert fit.rms_deg < 3.0 * noise_deg + 0.1


@settings(max_examples=25, deadline=None)
@given(st.floats(-math.pi, math.pi), st.integers(0, 2**31 - 1))
def test_heading_from_directions_is_robust_to_outliers_and_matches_a_brute_force_search(h, seed):
    rng = np.random.default_rng(seed)
    u = _directions(rng, 300)
    d = (rot_z(h) @ u.T).T + rng.normal(scale=math.radians(2.0), size=(300, 3))
    bad = rng.random(300) < 0.2  # a fifth of the pairs from a detector's left/right swap: anywhere
    d[bad] = _directions(rng, int(bad.sum()))
    fit = heading_from_directions(u, d, scale_deg=10.0)
    assert abs(math.degrees(math.remainder(fit.heading_rad - h, 2 * math.pi))) < 1.5
    assert np.median(fit.weights[bad]) < np.median(fit.weights[~bad])
    # the fixed point is a minimum of the weighted cost: no heading within 5 deg on a fine grid is lower
    # by more than rounding (pairs weighed by their horizontal parts, as the fit weighs them)
    uu, dd = u / np.linalg.norm(u, axis=1, keepdims=True), d / np.linalg.norm(d, axis=1, keepdims=True)
    w = np.hypot(uu[:, 0] * dd[:, 1] - uu[:, 1] * dd[:, 0], uu[:, 0] * dd[:, 0] + uu[:, 1] * dd[:, 1])
    grid = fit.heading_rad + np.deg2rad(np.linspace(-5, 5, 2001))
    costs = [_robust_cost(g, uu, dd, w, math.radians(10.0)) for g in grid]
    best = grid[int(np.argmin(costs))]
    assert abs(math.degrees(math.remainder(best - fit.heading_rad, 2 * math.pi))) < 0.05


def test_heading_from_directions_edge_cases():
    rng = np.random.default_rng(0)
    up = np.tile([0.0, 0.0, 1.0], (10, 1))
    with pytest.raises(ValueError, match="horizontal part"):
        heading_from_directions(up, up)  # vertical segments: no heading
    with pytest.raises(ValueError, match="same shape"):
        heading_from_directions(np.ones((3, 3)), np.ones((4, 3)))
    with pytest.raises(ValueError, match="scale_deg"):
        heading_from_directions(np.ones((3, 3)), np.ones((3, 3)), scale_deg=0.0)
    with pytest.raises(ValueError, match="weights"):
        heading_from_directions(np.ones((3, 3)), np.ones((3, 3)), weights=[-1.0, 1.0, 1.0])
    # zero weights and near-vertical pairs leave pairs out, they do not break the fit
    u = _directions(rng, 20)
    d = (rot_z(0.7) @ u.T).T
    u2 = np.vstack([u, up[:2], np.zeros((1, 3))])
    d2 = np.vstack([d, up[:2], np.zeros((1, 3))])
    fit = heading_from_directions(u2, d2, weights=np.r_[np.ones(19), 0.0, np.ones(3)])
    assert fit.n == 19 and np.isnan(fit.residuals_deg[-3:]).all() and np.isnan(fit.residuals_deg[19])
    assert fit.heading_rad == pytest.approx(0.7, abs=1e-9)
    # the convention: R_WI = Rz(h) R_tilt turns a level I's directions into W's
    tilt = rot_x(0.1) @ rot_y(-0.05)
    v_I = _directions(rng, 50)
    R_WI = rot_z(-2.0) @ tilt.T
    fit = heading_from_directions((tilt.T @ v_I.T).T, (R_WI @ v_I.T).T)
    assert fit.heading_rad == pytest.approx(-2.0, abs=1e-9)
