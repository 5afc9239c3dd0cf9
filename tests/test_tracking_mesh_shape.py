"""The tracker drawing the body surface (``TrackerConfig.shape = "mesh"``): its image term is the
mesh energy of the model's skinned surface, and a limb's refinement (the rest of the body drawn
once) gives the same energies as drawing everything."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vimocap.body.fk import forward_kinematics
from vimocap.body.surface import body_surface, load_shape_space, pose_surface, surface_model
from vimocap.tracking.config import TrackerConfig
from vimocap.tracking.tracker import Tracker
from vimocap.tracking.start import on_floor
from vimocap.vision.camera import Camera
from vimocap.vision.energy import FrameObservation, image_energy
from vimocap.vision.mesh_energy import mesh_image_energy_reference
from vimocap.vision.mesh_render import project_mesh, project_mesh_reference, render_mesh_silhouettes
from vimocap.vision.render import project_capsules

SPACE = load_shape_space()
MODEL = surface_model(SPACE, [0.5, -0.5], 1.7)


def _cameras():
    K = np.array([[90.0, 0.0, 60.0], [0.0, 90.0, 45.0], [0.0, 0.0, 1.0]])
    return [Camera.look_at(f"c{k}", 120, 90, K, [3.5 * np.cos(a), 3.5 * np.sin(a), 1.2], [0.0, 0.0, 0.9])
            for k, a in enumerate(2 * np.pi * np.arange(3) / 3)]


def _observation(cams, x):
    s = body_surface(MODEL, SPACE)
    verts = pose_surface(s, forward_kinematics(MODEL, x[None]))
    masks = render_mesh_silhouettes(project_mesh(verts, s.triangles, cams))[0]
    edges = np.zeros(masks.shape, np.float32) + 3.0
    return FrameObservation(masks, edge_dt=edges)


def _tracker(shape, cams):
    return Tracker(MODEL, cams, dataclasses.replace(TrackerConfig(), mode="video", shape=shape))


def _poses(rng, n):
    x0 = on_floor(MODEL, MODEL.zero_pose())
    X = np.tile(x0, (n, 1))
    X[:, 6:] += rng.normal(0.0, 0.25, (n, MODEL.n_dofs - 6))
    return x0, X


def test_mesh_image_term_is_the_mesh_energy():
    cams = _cameras()
    rng = np.random.default_rng(3)
    x0, X = _poses(rng, 12)
    obs = _observation(cams, x0)
    trk = _tracker("mesh", cams)
    got = trk.term_energy("image", X, obs)
    s = body_surface(MODEL, SPACE)
    verts = pose_surface(s, forward_kinematics(MODEL, X))
    ref = mesh_image_energy_reference(project_mesh_reference(verts, s.triangles, cams), obs, trk.config.energy)
    # the same pixels; the float32 edge distances are summed in another order (a pixel more or
    # less would differ by 1e-4 or more)
    assert np.abs(got - ref).max() < 1e-7
    # the true pose explains its own rendered masks best, and differs from the capsules' energy
    assert trk.term_energy("image", x0[None], obs)[0] < got.min()
    cap = image_energy(project_capsules(MODEL, cams, X), obs, trk.config.energy)
    assert not np.allclose(cap, got)
    assert np.allclose(_tracker("capsules", cams).term_energy("image", X, obs), cap)


@pytest.mark.parametrize("limb", ["l_forearm", "r_thigh", "chest"])
def test_mesh_limb_refinement_draws_the_rest_once(limb):
    cams = _cameras()
    rng = np.random.default_rng(7)
    x0, _ = _poses(rng, 1)
    obs = _observation(cams, x0)
    trk = _tracker("mesh", cams)
    k = MODEL.segment_index(limb)
    moving = np.zeros(MODEL.n_segments, bool)
    sub = [k] + [j for j in range(MODEL.n_segments) if k in MODEL.segment_chain(j)]
    moving[sub] = True
    dofs = MODEL.chain_dofs(limb, rotations_only=True)
    own = dofs[MODEL.dof_segment[dofs] == k]
    X = np.tile(x0 + np.r_[np.zeros(6), rng.normal(0, 0.2, MODEL.n_dofs - 6)], (10, 1))
    X[:, own] += rng.normal(0.0, 0.4, (10, own.size))  # the particles differ only in the limb's joint
    base = trk.moving_base(obs, X[0], moving)
    full = trk.energy(obs, X)
    part = trk.energy(obs, X, moving, base)
    assert np.abs(full - part).max() < 1e-12
    assert np.ptp(full) > 0  # the limb's moves change the energy


@pytest.mark.parametrize("coarse_layers", [0, 2])
def test_a_step_draws_the_coarser_surface_in_its_first_layers_only(coarse_layers, monkeypatch):
    import vimocap.tracking.energy_terms as et
    from vimocap.tracking.annealing import AnnealingConfig
    from vimocap.tracking.tracker import FrameInput

    cams = _cameras()
    x0, _ = _poses(np.random.default_rng(5), 1)
    obs = _observation(cams, x0)
    cfg = dataclasses.replace(TrackerConfig(), mode="video", shape="mesh",
                              annealing=AnnealingConfig(particles=12, layers=3, coarse_layers=coarse_layers),
                              refine=dataclasses.replace(TrackerConfig().refine, particles=4, layers=1))
    trk = Tracker(MODEL, cams, cfg)
    surface = trk.term("image").surface
    assert trk.has_coarse_energy and not _tracker("capsules", cams).has_coarse_energy
    drawn = []
    real = et.skinned_mesh_energy

    def spy(surf, fk, *a, **k):
        if fk[0].shape[0] == 12:  # the annealing's calls (the refinement's have 4 particles or 1)
            drawn.append("coarser" if surf is surface.coarser else "surface" if surf is surface else "?")
        return real(surf, fk, *a, **k)

    monkeypatch.setattr(et, "skinned_mesh_energy", spy)
    trk.step(x0, FrameInput(obs=obs), np.random.default_rng(0))
    assert drawn == ["coarser"] * coarse_layers + ["surface"] * (3 - coarse_layers)


def test_unknown_shape_is_refused():
    with pytest.raises(ValueError, match="shape"):
        dataclasses.replace(TrackerConfig(), shape="voxels")


@pytest.mark.parametrize("limb", ["l_forearm", "r_thigh", "chest", "head"])
def test_fused_kernels_equal_the_unfused_chain_bit_for_bit(limb):
    """The tracker's fused kernels (skin, project, draw and score per particle) give the energies
    of posing every vertex, projecting it and scoring the projection, to the last bit; a limb's
    kernel skins only its moving triangles' vertices and agrees with drawing the whole surface."""
    from vimocap.vision.mesh_energy import mesh_image_energy, mesh_image_energy_moving, mesh_moving_base
    from vimocap.vision.skinned_energy import (skinned_mesh_energy, skinned_mesh_energy_moving,
                                               skinned_mesh_moving_base)

    cams = _cameras()
    rng = np.random.default_rng(11)
    x0, Xfree = _poses(rng, 16)
    obs = _observation(cams, x0)
    trk = _tracker("mesh", cams)
    term = trk.term("image")
    s = body_surface(MODEL, SPACE)
    w = trk.config.energy
    fk = forward_kinematics(MODEL, Xfree)
    unfused, uterms = mesh_image_energy(project_mesh(pose_surface(s, fk), s.triangles, cams), obs, w,
                                        return_terms=True)
    fused, fterms = skinned_mesh_energy(s, fk, cams, obs, w, return_terms=True)
    assert np.array_equal(unfused, fused) and np.array_equal(uterms, fterms) and np.ptp(fused) > 0
    assert np.array_equal(trk.term_energy("image", Xfree, obs), fused)

    k = MODEL.segment_index(limb)
    moving = np.zeros(MODEL.n_segments, bool)
    moving[[k] + [j for j in range(MODEL.n_segments) if k in MODEL.segment_chain(j)]] = True
    own = MODEL.chain_dofs(limb, rotations_only=True)
    own = own[MODEL.dof_segment[own] == k]
    X = np.tile(x0, (16, 1))
    X[:, own] += rng.normal(0.0, 0.4, (16, own.size))
    fk = forward_kinematics(MODEL, X)
    flags = term._flags(moving)
    assert 0 < flags.sum() < flags.size
    base = mesh_moving_base(project_mesh(pose_surface(s, fk), s.triangles, cams), obs, flags, w)
    fbase = skinned_mesh_moving_base(s, fk, cams, obs, flags, w)
    assert all(np.array_equal(getattr(base, f), getattr(fbase, f)) for f in ("base", "cont_sat", "stats"))
    whole = mesh_image_energy_moving(project_mesh(pose_surface(s, fk), s.triangles, cams), obs, flags, w, base=base)
    part = skinned_mesh_energy_moving(s, fk, cams, obs, flags, fbase, w)
    assert np.array_equal(whole, part)
    # and the moving kernel's premise holds: the whole surface drawn gives the same energies (its
    # contour sums run in another order: equal to rounding)
    full = mesh_image_energy(project_mesh(pose_surface(s, fk), s.triangles, cams), obs, w)
    assert np.abs(whole - full).max() < 1e-12 and np.ptp(full) > 0


def test_fused_kernels_refuse_bad_input():
    from vimocap.vision.skinned_energy import skinned_mesh_energy, skinned_mesh_energy_moving

    cams = _cameras()
    x0, X = _poses(np.random.default_rng(0), 3)
    obs = _observation(cams, x0)
    s = body_surface(MODEL, SPACE)
    fk = forward_kinematics(MODEL, X)
    with pytest.raises(ValueError, match="3 cameras of masks but 2"):
        skinned_mesh_energy(s, fk, cams[:2], obs)
    with pytest.raises(ValueError, match="fk"):
        skinned_mesh_energy(s, (fk[0][:, :3], fk[1][:, :3]), cams, obs)
    with pytest.raises(ValueError, match="tri_moving"):
        skinned_mesh_energy_moving(s, fk, cams, obs, np.ones(3, bool), None)
    with pytest.raises(ValueError, match="base"):
        skinned_mesh_energy_moving(s, fk, cams, obs, np.ones(s.triangles.shape[0], bool), None)
