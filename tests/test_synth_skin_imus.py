"""IMUs on the skin of the MakeHuman body: placement, orientation, signals, magnetic disturbances, clock drift."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vimocap.body import default_humanoid, forward_kinematics
from vimocap.body.mesh import load_human
from vimocap.geometry import geodesic_angle
from vimocap.synth.imus import ImuConfig, make_placements
from vimocap.synth.retarget import HumanRetarget, standing_rest_pose
from vimocap.synth.skin_imus import (
    SEGMENT_PARTS,
    SkinImuConfig,
    SkinSensor,
    magnetic_heading_errors,
    place_on_skin,
    sensor_frames,
    simulate_skin_imus,
    triangle_frames,
)

MODEL = default_humanoid()
HUMAN = load_human(1)
RT = HumanRetarget(MODEL, HUMAN)


@pytest.fixture(scope="module")
def placed():
    _nominal, true = make_placements(MODEL, 2.0, np.random.default_rng(1))
    return true, place_on_skin(RT, true)


def _rigid_triangle(bone: str) -> int:
    """A body triangle whose three vertices are skinned to ``bone`` alone."""
    b = HUMAN.bone_index(bone)
    body = HUMAN.body
    rigid = ((body.skin_indices == b) & (body.skin_weights == 1.0)).any(axis=1)
    ok = np.flatnonzero(rigid[body.triangles].all(axis=1))
    assert ok.size, bone
    return int(ok[len(ok) // 2])


def _poses(seed, n=4):
    rng = np.random.default_rng(seed)
    x = np.tile(standing_rest_pose(MODEL), (n, 1))
    x[:, 3:] += rng.normal(scale=0.6, size=(n, MODEL.n_dofs - 3))
    return x


@settings(max_examples=15)
@given(seed=st.integers(0, 2**32 - 1))
def test_imu_on_a_rigid_triangle_follows_its_bone(seed):
    # a triangle skinned to one bone only: the sensor's orientation is the bone's (and its humanoid
    # segment's) times a constant mounting
    for bone, seg in (("foot.R", "r_foot"), ("lowerarm01.L", "l_forearm"), ("head", "head")):
        tri = _rigid_triangle(bone)
        x0 = standing_rest_pose(MODEL)
        P0 = sensor_frames(RT, [SkinSensor("s", seg, "tracking", tri, np.full(3, 1 / 3), np.eye(3), np.eye(3))],
                           x0[None])[0][0, 0]
        R_FS = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))[0]
        R_FS *= np.sign(np.linalg.det(R_FS))
        s = SkinSensor("s", seg, "tracking", tri, np.array([0.2, 0.3, 0.5]), R_FS, np.eye(3))
        x = np.concatenate([x0[None], _poses(seed)])
        R_WS, _p_W = sensor_frames(RT, [s], x)
        G = RT.pose(x).G[:, HUMAN.bone_index(bone)]
        expect = G @ G[0].T @ R_WS[0, 0]
        np.testing.assert_allclose(R_WS[:, 0], expect, atol=1e-9)
        R, _ = forward_kinematics(MODEL, x)
        k = MODEL.segment_index(seg)
        R_BS = np.einsum("nji,njk->nik", R[:, k], R_WS[:, 0])
        np.testing.assert_allclose(R_BS, np.broadcast_to(R_BS[0], R_BS.shape), atol=1e-9)
        np.testing.assert_allclose(P0 @ R_FS, R_WS[0, 0], atol=1e-9)


def test_placement_on_the_segments_skin(placed):
    true, skin = placed
    x0 = standing_rest_pose(MODEL)
    R_WS, p_W = sensor_frames(RT, skin, x0[None])
    R, p = forward_kinematics(MODEL, x0[None])
    tri_part = HUMAN.body.triangle_part
    for j, (pl, s) in enumerate(zip(true, skin)):
        assert s.name == pl.name and s.segment == pl.segment
        assert HUMAN.part_names[tri_part[s.triangle]] in SEGMENT_PARTS[pl.segment][0]
        assert np.all(s.bary >= -1e-12) and abs(s.bary.sum() - 1) < 1e-12
        F = triangle_frames(HUMAN.body.vertices[HUMAN.body.triangles[s.triangle]])
        Fp = triangle_frames(_skinned_triangle(s.triangle, x0))
        np.testing.assert_allclose(R_WS[0, j][:, 2], Fp[:, 2], atol=1e-9)  # flat on the skin: z_S = normal
        k = MODEL.segment_index(pl.segment)
        # close to where the capsule placement puts it, and turned the same within the skin's tilt
        pos_h = p[0, k] + R[0, k] @ pl.position_B
        assert np.linalg.norm(p_W[0, j] - pos_h) < 0.12, pl.name
        R_cap = R[0, k] @ pl.R_BS
        tilt = np.arccos(np.clip(R_cap[:, 2] @ R_WS[0, j][:, 2], -1, 1))
        assert np.degrees(tilt) < 60, pl.name
        # laid flat by the smallest rotation: the whole turn is the tilt of z_S
        assert abs(geodesic_angle(R_cap, R_WS[0, j]) - tilt) < 1e-6, pl.name
        np.testing.assert_allclose(s.R_BS0, R[0, k].T @ R_WS[0, j], atol=1e-9)
        np.testing.assert_allclose(s.position_B0, R[0, k].T @ (p_W[0, j] - p[0, k]), atol=1e-9)
        assert s.placement().segment == pl.segment
        assert F.shape == (3, 3)


def _skinned_triangle(tri, x):
    from vimocap.body.mesh import skin_vertices

    b = HUMAN.body
    v = b.triangles[tri]
    return skin_vertices(b.vertices[v], b.skin_indices[v], b.skin_weights[v], RT.pose(x[None]).transforms)[0]


@dataclass
class _Still:
    pose: np.ndarray

    def poses_at(self, t):
        t = np.asarray(t)
        return np.broadcast_to(self.pose, t.shape + self.pose.shape).copy()


@dataclass
class _Turning:
    pose: np.ndarray
    rate: float

    def poses_at(self, t):
        t = np.asarray(t, dtype=float)
        out = np.broadcast_to(self.pose, t.shape + self.pose.shape).copy()
        out[..., 3] += self.rate * t  # root_rz: turning about the vertical at a constant rate
        return out


def test_signals_at_rest_and_turning(placed):
    _, skin = placed
    imu = ImuConfig(rate_hz=100.0)
    off = SkinImuConfig(magnetic_rate_per_min=0.0, clock_drift_ppm=0.0)
    x0 = standing_rest_pose(MODEL)
    clean, _noisy, info = simulate_skin_imus(RT, _Still(x0), skin, np.eye(3), 0.0, 50, imu, off,
                                            np.random.default_rng(0))
    R_WS = clean.R_IS
    g = np.einsum("tkji,j->tki", R_WS, [0, 0, 9.81])
    np.testing.assert_allclose(clean.acc_S, g, atol=1e-6)  # specific force: +g up at rest
    np.testing.assert_allclose(clean.gyr_S, 0.0, atol=1e-9)
    assert not np.any(info["heading_error"])
    np.testing.assert_allclose(info["scene_times"], np.arange(50) / 100.0)
    clean, _, _ = simulate_skin_imus(RT, _Turning(x0, 1.5), skin, np.eye(3), 0.0, 30, imu, off,
                                     np.random.default_rng(0))
    w_W = np.einsum("tkij,tkj->tki", clean.R_IS, clean.gyr_S)  # angular velocity in W
    np.testing.assert_allclose(w_W, np.broadcast_to([0, 0, 1.5], w_W.shape), atol=1e-5)


def test_clock_drift_and_magnetic_disturbances(placed):
    _, skin = placed
    x0 = standing_rest_pose(MODEL)
    cfg = SkinImuConfig(magnetic_rate_per_min=30.0, magnetic_heading_deg=(10.0, 10.0), magnetic_duration_s=(0.5, 0.5),
                        clock_drift_ppm=500.0)
    imu = ImuConfig(rate_hz=50.0, orientation_noise_deg=0.0, heading_drift_deg_per_sqrt_min=0.0)
    clean, noisy, info = simulate_skin_imus(RT, _Still(x0), skin, np.eye(3), 1.0, 200, imu, cfg,
                                            np.random.default_rng(5))
    np.testing.assert_allclose(np.diff(info["scene_times"]), 1.0 / (50.0 * (1 + 500e-6)), rtol=1e-12)
    assert info["scene_times"][0] == 1.0
    np.testing.assert_allclose(clean.times, np.arange(200) / 50.0)  # stamped on the IMU's own clock
    err = info["heading_error"]
    assert info["events"] and np.abs(err).max() > 0
    # the noisy orientation is the clean one turned about the vertical by the heading error
    rel = np.einsum("tkji,tkjl->tkil", clean.R_IS, noisy.R_IS)
    ang = np.degrees(geodesic_angle(clean.R_IS, noisy.R_IS))
    np.testing.assert_allclose(ang, np.degrees(np.abs(err)), atol=1e-6)
    rel_W = np.einsum("tkij,tkjl,tkml->tkim", clean.R_IS, rel, clean.R_IS)  # in I axes: a z rotation
    np.testing.assert_allclose(rel_W[..., 2, 2], 1.0, atol=1e-9)


@settings(max_examples=20)
@given(seed=st.integers(0, 2**32 - 1), lo=st.floats(1.0, 10.0), hi=st.floats(10.0, 30.0))
def test_magnetic_events_within_their_bounds(seed, lo, hi):
    cfg = SkinImuConfig(magnetic_rate_per_min=3.0, magnetic_heading_deg=(lo, hi), magnetic_duration_s=(1.0, 2.0))
    t = np.arange(0, 60, 0.01)
    err, events = magnetic_heading_errors(t, 3, cfg, np.random.default_rng(seed))
    for e in events:
        assert lo <= abs(e["peak_deg"]) <= hi and 1.0 <= e["duration"] <= 2.0
    for j in range(3):
        ev = [e for e in events if e["sensor"] == j]
        assert np.degrees(np.abs(err[:, j])).max() <= sum(abs(e["peak_deg"]) for e in ev) + 1e-9
        if not ev:
            assert not np.any(err[:, j])
    again, _ = magnetic_heading_errors(t, 3, cfg, np.random.default_rng(seed))
    np.testing.assert_array_equal(err, again)


def test_validation():
    for kw in ({"magnetic_rate_per_min": -1.0}, {"magnetic_heading_deg": (20.0, 5.0)},
               {"magnetic_duration_s": (0.0, 1.0)}, {"clock_drift_ppm": 5000.0}):
        with pytest.raises(ValueError, match=next(iter(kw))):
            SkinImuConfig(**kw)
    with pytest.raises(ValueError, match="placements"):
        place_on_skin(RT, ["pelvis"])
