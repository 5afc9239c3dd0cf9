"""Annealing and the per-frame tracker on a small synthetic scene."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vimocap.body import default_humanoid, forward_kinematics, joint_positions
from vimocap.geometry import exp_so3, geodesic_angle
from vimocap.manifold import split_for_sensors
from vimocap.stats.orientation_noise import sample_rotation_noise
from vimocap.tracking import AnnealingConfig, FrameInput, Tracker, TrackerConfig, anneal, beta_for_survival
from vimocap.tracking.annealing import _ess, _weights, systematic_resample
from vimocap.vision.camera import Camera, intrinsic_matrix
from vimocap.vision.energy import FrameObservation
from vimocap.vision.render import project_capsules, render_silhouettes


@given(st.integers(0, 2**32 - 1), st.floats(0.1, 0.9))
def test_beta_gives_the_survival_rate(seed, rate):
    V = np.random.default_rng(seed).exponential(size=200)
    beta = beta_for_survival(V, rate)
    assert _ess(_weights(V, beta)) == pytest.approx(rate * 200, rel=1e-3)


def test_beta_ignores_infeasible_particles():
    V = np.array([1.0, 2.0, np.inf, 3.0])
    w = _weights(V, beta_for_survival(V, 0.5))
    assert w[2] == 0.0 and w.sum() == pytest.approx(1.0)
    with pytest.raises(ValueError, match="infeasible"):
        beta_for_survival(np.full(3, np.inf), 0.5)


def test_systematic_resampling_is_unbiased():
    w = np.array([0.1, 0.2, 0.3, 0.4])
    counts = np.zeros(4)
    rng = np.random.default_rng(0)
    for _ in range(2000):
        counts += np.bincount(systematic_resample(np.repeat(w, 25) / 25, rng) // 25, minlength=4)
    np.testing.assert_allclose(counts / counts.sum(), w, atol=0.005)


def test_anneal_finds_the_minimum_of_a_quadratic():
    target = np.array([0.3, -1.2, 0.8])
    rng = np.random.default_rng(1)
    x0 = rng.normal(scale=1.0, size=(200, 3))
    res = anneal(lambda x: np.sum((x - target) ** 2, axis=1), x0, AnnealingConfig(particles=200, layers=12), rng)
    assert np.linalg.norm(res.estimate - target) < 0.05
    assert np.all(np.diff(res.betas) >= 0)  # the schedule sharpens layer by layer


def test_anneal_respects_projection_and_inactive_dims():
    rng = np.random.default_rng(2)
    x0 = np.zeros((100, 2))
    x0[:, 0] = rng.normal(scale=0.5, size=100)

    def project(x, rng_):
        x = x.copy()
        x[:, 1] = 2.0 * x[:, 0]  # the "passive" dimension follows the active one
        return x, x[:, 0] > -0.5  # and some particles are infeasible

    res = anneal(lambda x: (x[:, 0] - 0.4) ** 2, x0, AnnealingConfig(particles=100, layers=8, diffusion=2.0), rng,
                 project=project, active=np.array([0]))
    np.testing.assert_allclose(res.particles[:, 1], 2.0 * res.particles[:, 0])
    assert abs(res.estimate[0] - 0.4) < 0.1
    assert np.all(res.weights[res.particles[:, 0] <= -0.5] == 0)


def test_annealing_config_validation():
    with pytest.raises(ValueError, match="survival_rate"):
        AnnealingConfig(survival_rate=1.5)
    with pytest.raises(ValueError, match="particles"):
        AnnealingConfig(particles=1)
    with pytest.raises(ValueError, match="mode"):
        TrackerConfig(mode="magic")


MODEL = default_humanoid()
W, H = 80, 45


def _scene(n_frames=4, seed=0):
    rng = np.random.default_rng(seed)
    K = intrinsic_matrix(75.0, 75.0, W / 2 - 0.5, H / 2 - 0.5)
    cams = [Camera.look_at(f"c{i}", W, H, K, [4.5 * np.cos(a), 4.5 * np.sin(a), 1.3], [0, 0, 0.9])
            for i, a in enumerate(np.linspace(0, 2 * np.pi, 4, endpoint=False) + 0.4)]
    X = np.zeros((n_frames, MODEL.n_dofs))
    X[:, 2] = 0.92
    t = np.arange(n_frames) / 25.0
    X[:, 0] = 0.4 * t  # walking forward
    for name, amp in (("r_hip_y", -0.5), ("l_hip_y", 0.5), ("r_knee_y", 0.6), ("r_shoulder_y", 0.4)):
        X[:, MODEL.dof_index(name)] = amp * np.sin(2 * np.pi * t)
    sens = [(f"imu_{s}", s, exp_so3(rng.normal(size=3) * 0.3)) for s in ("pelvis", "r_shank", "l_shank", "r_foot", "l_foot")]
    split = split_for_sensors(MODEL, sens)
    R, _ = forward_kinematics(MODEL, X)
    R_IS = np.stack([R[:, MODEL.segment_index(s)] @ R_BS for _, s, R_BS in sens], axis=1)
    noisy = np.stack([sample_rotation_noise(R_IS[i], np.deg2rad(2.0), rng=rng) for i in range(n_frames)])
    masks = render_silhouettes(project_capsules(MODEL, cams, X))
    frames = [FrameInput(FrameObservation(masks[i]), noisy[i]) for i in range(n_frames)]
    return cams, split, sens, X, frames


def test_hybrid_tracking_follows_a_synthetic_motion_and_keeps_the_imu_constraints():
    cams, split, sens, X, frames = _scene()
    cfg = TrackerConfig(mode="hybrid", annealing=AnnealingConfig(particles=60, layers=4), orientation_sigma_deg=2.0)
    res = Tracker(MODEL, cams, cfg, split=split).track(frames, X[0], rng=3)
    err = np.linalg.norm(joint_positions(MODEL, res.poses) - joint_positions(MODEL, X), axis=-1).mean(axis=1)
    assert err.max() < 0.06  # metres
    # the estimate agrees with each tracking sensor within a few sigma of its noise
    R, _ = forward_kinematics(MODEL, res.poses)
    virt = np.stack([R[:, MODEL.segment_index(s)] @ R_BS for _, s, R_BS in sens], axis=1)
    meas = np.stack([f.R_IS for f in frames])
    assert np.rad2deg(geodesic_angle(virt, meas)).max() < 4 * 2.0 * 2
    assert res.poses.shape == (4, MODEL.n_dofs) and res.frames == 4 and res.fps > 0


def test_modes_need_their_inputs():
    cams, split, _, X, frames = _scene(1)
    with pytest.raises(ValueError, match="split"):
        Tracker(MODEL, cams, TrackerConfig(mode="hybrid"))
    trk = Tracker(MODEL, cams, TrackerConfig(mode="hybrid", annealing=AnnealingConfig(particles=10, layers=1)), split)
    with pytest.raises(ValueError, match="R_IS"):
        trk.step(X[0], FrameInput(frames[0].obs, None), 0)
    imu = Tracker(MODEL, cams, TrackerConfig(mode="imu", annealing=AnnealingConfig(particles=10, layers=1)), split)
    pose, _ = imu.step(X[0], FrameInput(None, frames[0].R_IS), 0)
    assert pose.shape == (MODEL.n_dofs,)


def test_anneal_goes_on_when_no_particle_is_feasible():
    def project(x, rng_):
        return x, np.zeros(x.shape[0], dtype=bool)

    res = anneal(lambda x: np.sum((x - 1.0) ** 2, axis=1), np.zeros((40, 2)), AnnealingConfig(particles=40, layers=6),
                 0, project=project)
    assert np.all(np.isfinite(res.estimate)) and np.all(np.isfinite(res.energies))
    assert np.linalg.norm(res.best - 1.0) < np.sqrt(2.0)  # it still moved towards the minimum


def test_limb_groups_partition_the_sampled_dofs_by_limb():
    from vimocap.tracking import limb_groups

    groups = limb_groups(MODEL, np.arange(MODEL.n_dofs))
    names = [[MODEL.dof_names[d] for d in g] for g in groups]
    # root translation, chest, then one group per limb hanging off the trunk; no DoF twice
    assert names[0] == [MODEL.dof_names[d] for d in MODEL.joints[0].dofs if not MODEL.dof_is_rotation[d]]
    assert all(n.startswith("chest") for n in names[1])
    flat = np.concatenate(groups)
    assert flat.size == np.unique(flat).size
    assert set(flat.tolist()) == set(range(MODEL.n_dofs)) - set(MODEL.joints[0].rotation_dofs.tolist())
    r_arm = next(g for g in groups if MODEL.dof_index("r_elbow_y") in g)
    assert {MODEL.dof_names[d].split("_")[1] for d in r_arm} == {"shoulder", "elbow"}
    # only the sampled DoFs are kept (hybrid: the knee alone of a leg)
    knee = MODEL.dof_index("r_knee_y")
    assert any(g.tolist() == [knee] for g in limb_groups(MODEL, np.array([knee, 0])))


@pytest.mark.parametrize("mode", ["hybrid", "video"])
def test_limb_refinement_never_raises_the_energy_and_finds_a_misplaced_arm(mode):
    cams, split, sens, X, frames = _scene(1)
    start = X[0].copy()
    arm = [MODEL.dof_index(n) for n in ("r_shoulder_x", "r_shoulder_y", "r_elbow_y")]
    start[arm] += [0.5, -0.6, 0.7]  # the right arm well off
    base = TrackerConfig(mode=mode, annealing=AnnealingConfig(particles=40, layers=3), orientation_sigma_deg=0.0)
    refined = TrackerConfig(mode=mode, annealing=AnnealingConfig(particles=40, layers=3), orientation_sigma_deg=0.0,
                            refine_particles=40, refine_layers=4, refine_spread=6.0)
    trk0 = Tracker(MODEL, cams, base, split=split)
    trk1 = Tracker(MODEL, cams, refined, split=split)
    assert len(trk1.limb_groups) >= 4 and not trk0.limb_groups
    x0, e0 = trk0.step(start, frames[0], np.random.default_rng(7))
    x1, e1 = trk1.step(start, frames[0], np.random.default_rng(7))
    # same random numbers up to the refinement, which keeps a limb only where it lowers the energy
    assert e1 <= e0 + 1e-12
    hand = MODEL.joint_position_names.index("r_hand")
    err = lambda x: np.linalg.norm(joint_positions(MODEL, x)[hand] - joint_positions(MODEL, X[0])[hand])  # noqa: E731
    assert err(x1) < err(x0)
    if mode == "hybrid":  # the IMU constraints still hold after the refinement
        R, _ = forward_kinematics(MODEL, x1)
        virt = np.stack([R[MODEL.segment_index(s)] @ R_BS for _, s, R_BS in sens])
        assert np.rad2deg(geodesic_angle(virt, frames[0].R_IS)).max() < 1e-6


def test_refine_config_is_checked():
    with pytest.raises(ValueError, match="refine_particles"):
        TrackerConfig(refine_particles=1)
    with pytest.raises(ValueError, match="refine_spread"):
        TrackerConfig(refine_particles=10, refine_spread=0.0)
    from vimocap.tracking.run import TrackConfig

    for bad in ({"refine_particles": 60.0}, {"refine_layers": -1}, {"refine_particles": 1}):
        with pytest.raises(ValueError, match="refine_"):
            TrackConfig(**bad)
