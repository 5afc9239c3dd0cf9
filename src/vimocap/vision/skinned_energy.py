"""The mesh image energy straight from the forward kinematics: skin, project, draw and score in one kernel.

:func:`vimocap.vision.mesh_energy.mesh_image_energy` scores a mesh already posed
(:func:`vimocap.body.surface.pose_surface`, (P, V, 3)) and projected
(:func:`vimocap.vision.mesh_render.project_mesh`, (P, C, V, 2) pixels): for the tracker's hundreds
of particles those two arrays are megabytes written and read again on every energy call. The
kernels here take the segments' poses instead and, per particle, skin its vertices, project them
into each camera and score them from a scratch buffer of that particle alone, with the same
helpers (:func:`vimocap.body.surface._skin_vertex`, :func:`vimocap.vision.camera.project_xyz`,
the snap, rasteriser and scans of :mod:`vimocap.vision.mesh_render` and
:mod:`vimocap.vision.mesh_energy`): the energies are those of the unfused chain bit for bit.
:func:`skinned_mesh_energy_moving` skins and projects only the vertices of the moving triangles
(one limb's refinement), drawn over the rest of the body rendered once from the first pose
(:func:`skinned_mesh_moving_base`).

Convention: ``fk = (R_WB (P, S, 3, 3), p_W (P, S, 3))`` as
:func:`vimocap.body.fk.forward_kinematics` returns it (metres, world ``W``); the surface's
triangles counter-clockwise seen from outside; pixels as :mod:`vimocap.vision.mesh_render`.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from vimocap.body.surface import BodySurface, _check_pose_inputs, _skin_vertex, pose_surface
from vimocap.vision.camera import camera_tuple, kernel_params, project_xyz
from vimocap.vision.energy import EnergyWeights, FrameObservation
from vimocap.vision.mesh_energy import (MeshMovingBase, _check_base, _dt_args, _moving_particle_energy, _particle_energy,
                                        _scratch, mesh_moving_base)
from vimocap.vision.mesh_render import _chunks, _edge_records, project_mesh
from vimocap.vision.render import _check_cameras

__all__ = ["skinned_mesh_energy", "skinned_mesh_energy_moving", "skinned_mesh_moving_base"]


@njit(cache=True, inline="always")
def _skin_project(R, p, q, seg, w, local, vidx, Rc, tc, intr, dist, r2max, X, UVk, OKk):
    """Vertices ``vidx`` (n,) of pose q skinned and projected into every camera, in the order of
    ``vidx``: UVk (C, n, 2) pixels and OKk (C, n) valid (the arithmetic of ``pose_surface`` then
    ``project_mesh``); X (n, 3) scratch. Consecutive points, so that the projection loop
    vectorises; where ``vidx`` is every vertex, UVk and OKk can be the (1, C, V, ...) arrays'
    first rows themselves."""
    C = Rc.shape[0]
    n = vidx.shape[0]
    for k in range(n):
        x, y, z = _skin_vertex(R, p, q, seg, w, local, vidx[k])
        X[k, 0] = x
        X[k, 1] = y
        X[k, 2] = z
    for c in range(C):
        cam = camera_tuple(Rc, tc, intr, dist, r2max, c)
        for k in range(n):
            u, v, _zc, ok = project_xyz(X[k, 0], X[k, 1], X[k, 2], cam)
            UVk[c, k, 0] = u
            UVk[c, k, 1] = v
            OKk[c, k] = ok


@njit(cache=True, inline="always")
def _spread(vidx, UVk, OKk, uv, valid):
    """The projections of :func:`_skin_project` put at their vertices ``vidx``: uv (1, C, V, 2),
    valid (1, C, V)."""
    for c in range(UVk.shape[0]):
        for k in range(vidx.shape[0]):
            i = vidx[k]
            uv[0, c, i, 0] = UVk[c, k, 0]
            uv[0, c, i, 1] = UVk[c, k, 1]
            valid[0, c, i] = OKk[c, k]


@njit(cache=True, inline="always")
def _projection_scratch(C, V):
    """One task's scratch of the projection: uv (1, C, V, 2), valid (1, C, V), X (V, 3)."""
    return np.empty((1, C, V, 2)), np.empty((1, C, V), dtype=np.bool_), np.empty((V, 3))


@njit(cache=True, parallel=True)
def _skinned_energy_kernel(R, p, seg, w, local, Rc, tc, intr, dist, r2max, F, ec, ev, cull, masks, obs_count, dt,
                           use_dt, w_sil, w_cham, cham_scale, chunks, out, terms):
    P = R.shape[0]
    V = seg.shape[0]
    C = Rc.shape[0]
    H = masks.shape[1]
    W = masks.shape[2]
    vidx = np.arange(V)
    tidx = np.arange(F.shape[0])
    eidx = np.arange(ev.shape[0])
    for ch in prange(chunks):  # a chunk of particles per task: its scratch allocated once
        uv, valid, X = _projection_scratch(C, V)
        sc = _scratch(H, W, V, F.shape[0], ev.shape[0])
        for q in range(ch * P // chunks, (ch + 1) * P // chunks):
            _skin_project(R, p, q, seg, w, local, vidx, Rc, tc, intr, dist, r2max, X, uv[0], valid[0])
            _particle_energy(uv, valid, F, ec, ev, cull, masks, obs_count, dt, use_dt, w_sil, w_cham, cham_scale, vidx,
                             tidx, eidx, 0, q, sc, out, terms)


@njit(cache=True, parallel=True)
def _skinned_moving_kernel(R, p, seg, w, local, Rc, tc, intr, dist, r2max, F, ec, ev, moving, vmoving, emoving, cull,
                           masks, obs_count, dt, use_dt, w_sil, w_cham, cham_scale, base, cont_sat, stats, chunks, out,
                           terms):
    P = R.shape[0]
    V = seg.shape[0]
    C = Rc.shape[0]
    H = masks.shape[1]
    W = masks.shape[2]
    for ch in prange(chunks):
        uv, valid, X = _projection_scratch(C, V)
        UVk = np.empty((C, vmoving.shape[0], 2))  # the moving vertices' projections, in their order
        OKk = np.empty((C, vmoving.shape[0]), dtype=np.bool_)
        sc = _scratch(H, W, V, F.shape[0], ev.shape[0])
        for q in range(ch * P // chunks, (ch + 1) * P // chunks):
            _skin_project(R, p, q, seg, w, local, vmoving, Rc, tc, intr, dist, r2max, X, UVk, OKk)
            _spread(vmoving, UVk, OKk, uv, valid)
            _moving_particle_energy(uv, valid, F, ec, ev, moving, vmoving, emoving, cull, masks, obs_count, dt, use_dt,
                                    w_sil, w_cham, cham_scale, base, cont_sat, stats, 0, q, sc, out, terms)


def _inputs(surface: BodySurface, fk, cameras, obs: FrameObservation):
    R, p = _check_pose_inputs(surface, fk)
    cams = _check_cameras(cameras)
    if not isinstance(obs, FrameObservation):
        raise ValueError(f"obs: expected a FrameObservation, got {type(obs).__name__}")
    C, H, W = obs.masks.shape
    if len(cams) != C:
        raise ValueError(f"obs: {C} cameras of masks but {len(cams)} cameras given")
    sizes = [(cam.width, cam.height) for cam in cams]
    if any(s != (W, H) for s in sizes):
        raise ValueError(f"obs: masks are {W}x{H} but the cameras are {sizes} (use the working cameras)")
    return R, p, kernel_params(cams)


def skinned_mesh_energy(surface: BodySurface, fk, cameras, obs: FrameObservation,
                        weights: EnergyWeights = EnergyWeights(), *, cull_back: bool = True,
                        return_terms: bool = False):
    """Silhouette and chamfer energy (P,) of ``surface`` posed by ``fk`` (P poses) in ``cameras``
    against one frame: :func:`vimocap.vision.mesh_energy.mesh_image_energy` of
    ``project_mesh(pose_surface(surface, fk), ...)`` without those arrays (numba, parallel over
    particles). ``return_terms``: also the per-camera terms (P, C, 2)."""
    R, p, (Rc, tc, intr, dist, r2max) = _inputs(surface, fk, cameras, obs)
    P, C = R.shape[0], obs.masks.shape[0]
    out = np.empty(P)
    terms = np.empty((P, C, 2))
    use_dt, dt = _dt_args(obs, weights)
    ev, ec = _edge_records(surface.triangles)
    _skinned_energy_kernel(R, p, surface.segments, surface.weights, np.ascontiguousarray(surface.local), Rc, tc, intr,
                           dist, r2max, surface.triangles, ec, ev, bool(cull_back), obs.masks, obs.mask_counts, dt,
                           use_dt, float(weights.silhouette), float(weights.chamfer), float(weights.chamfer_scale),
                           _chunks(P), out, terms)
    return (out, terms) if return_terms else out


def skinned_mesh_moving_base(surface: BodySurface, fk, cameras, obs: FrameObservation, tri_moving,
                             weights: EnergyWeights = EnergyWeights(), *, cull_back: bool = True) -> MeshMovingBase:
    """The triangles not flagged in ``tri_moving`` (F,) bool, of the first pose of ``fk``, rendered
    once against ``obs`` (:func:`vimocap.vision.mesh_energy.mesh_moving_base` of that pose)."""
    R, p, _params = _inputs(surface, fk, cameras, obs)
    first = pose_surface(surface, (R[:1], p[:1]))
    return mesh_moving_base(project_mesh(first, surface.triangles, cameras), obs, tri_moving, weights,
                            cull_back=cull_back)


def skinned_mesh_energy_moving(surface: BodySurface, fk, cameras, obs: FrameObservation, tri_moving,
                               base: MeshMovingBase, weights: EnergyWeights = EnergyWeights(), *,
                               cull_back: bool = True, return_terms: bool = False):
    """:func:`skinned_mesh_energy` for poses that differ only in the ``tri_moving`` (F,) bool
    triangles' vertices, drawn over ``base`` (:func:`skinned_mesh_moving_base`): only those
    vertices are skinned and projected. Equal, bit for bit, to
    :func:`vimocap.vision.mesh_energy.mesh_image_energy_moving` with the same base."""
    R, p, (Rc, tc, intr, dist, r2max) = _inputs(surface, fk, cameras, obs)
    F = surface.triangles.shape[0]
    flags = np.asarray(tri_moving, dtype=np.bool_)
    if flags.shape != (F,):
        raise ValueError(f"tri_moving: expected shape ({F},) (one flag per triangle), got {flags.shape}")
    _check_base(base, surface.triangles, obs, flags, cull_back)
    P, C = R.shape[0], obs.masks.shape[0]
    out = np.empty(P)
    terms = np.empty((P, C, 2))
    use_dt, dt = _dt_args(obs, weights)
    ev, ec = _edge_records(surface.triangles)
    _skinned_moving_kernel(R, p, surface.segments, surface.weights, np.ascontiguousarray(surface.local), Rc, tc, intr,
                           dist, r2max, surface.triangles, ec, ev, base.moving, base.vmoving, base.emoving,
                           bool(cull_back), obs.masks, obs.mask_counts, dt, use_dt, float(weights.silhouette),
                           float(weights.chamfer), float(weights.chamfer_scale), base.base, base.cont_sat, base.stats,
                           _chunks(P), out, terms)
    return (out, terms) if return_terms else out
