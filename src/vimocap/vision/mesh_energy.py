"""Image energy V(x) of a posed triangle mesh's particles against multi-view observations.

The energy of :mod:`vimocap.vision.energy` with the model silhouette ``M`` drawn from a
triangle mesh (:func:`vimocap.vision.mesh_render.render_mesh_silhouettes`'s coverage rule)
instead of capsules. Per camera, with ``O`` the observed foreground mask:

- ``e_sil = ( |M \\ O| / |M| + |O \\ M| / |O| ) / 2``, 1 when ``M`` is empty;
- ``e_cham``: the mean over the contour pixels of ``M`` (a pixel of ``M`` with a 4-neighbour
  outside ``M`` or on the image border) of ``min(edge_dt / chamfer_scale, 1)``, 1 when ``M`` has
  no contour; only where the observation has ``edge_dt`` and the chamfer weight is positive;

``V`` is ``w_sil e_sil + w_cham e_cham`` averaged over cameras. The per-camera terms are the
capsule energy's own numba helpers (``_camera_terms``; the scans ``_scan_clear``, ``_base_terms`` and
``_moving_terms`` with the contour rule ``_contour_d``, all of :mod:`vimocap.vision.energy`), so both
body models share one definition.

The kernels render each particle into a scratch image (numba, parallel over particles),
keeping each row's drawn span so that only drawn pixels are read and cleared.
:func:`mesh_image_energy_moving` draws only the triangles that move (one limb's refinement)
over the others rendered once (:func:`mesh_moving_base`).

Convention: as :mod:`vimocap.vision.mesh_render`: triangles counter-clockwise seen from
outside, pixel ``(row v, column u)`` centred at OpenCV ``(u, v)``; ``chamfer_scale`` in
working-resolution pixels.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from vimocap.vision.energy import (EnergyWeights, FrameObservation, _base_terms, _camera_terms, _moving_terms,
                                   _scan_clear, _silhouette_energy_reference)
from vimocap.vision.mesh_render import (ProjectedMesh, _chunks, _draw_mesh, _edge_records, _edges_of, _snap,
                                        render_mesh_silhouettes_reference)

__all__ = ["MeshMovingBase", "mesh_image_energy", "mesh_image_energy_moving", "mesh_image_energy_reference",
           "mesh_moving_base"]


@njit(cache=True, inline="always")
def _scratch(H, W, V, F, R):
    """One task's scratch of the mesh kernels: buf (H, W) uint8 and D (H, W) int32 zero, the row
    spans rlo / rhi (H,) empty (W / -1), XY (V, 2) and st (V,) for the snapped vertices, o (F + 1,)
    zero triangle facings, live (R,) for the outline's edge records (R: the mesh's records)."""
    return (np.zeros((H, W), dtype=np.uint8), np.zeros((H, W), dtype=np.int32), np.full(H, W, dtype=np.int64),
            np.full(H, -1, dtype=np.int64), np.empty((V, 2), dtype=np.int64), np.empty(V, dtype=np.int64),
            np.zeros(F + 1, dtype=np.int64), np.empty(R, dtype=np.int64))


@njit(cache=True, parallel=True)
def _mesh_energy_kernel(uv, valid, F, ec, ev, cull, masks, obs_count, dt, use_dt, w_sil, w_cham, cham_scale, chunks,
                        out, terms):
    P, _C, V = valid.shape
    H = masks.shape[1]
    W = masks.shape[2]
    vidx = np.arange(V)
    tidx = np.arange(F.shape[0])
    eidx = np.arange(ev.shape[0])
    for ch in prange(chunks):  # a chunk of particles per task: its scratch images allocated once
        sc = _scratch(H, W, V, F.shape[0], ev.shape[0])
        for p in range(ch * P // chunks, (ch + 1) * P // chunks):
            _particle_energy(uv, valid, F, ec, ev, cull, masks, obs_count, dt, use_dt, w_sil, w_cham, cham_scale, vidx,
                             tidx, eidx, p, p, sc, out, terms)


@njit(cache=True, inline="always")
def _particle_energy(uv, valid, F, ec, ev, cull, masks, obs_count, dt, use_dt, w_sil, w_cham, cham_scale, vidx, tidx,
                     eidx, p, q, sc, out, terms):
    """out[q] and terms[q] of the particle whose projection is uv[p], valid[p]; sc: the task's
    :func:`_scratch` (one tuple: a call of more than 30 arguments reaches numba as ``*args``, which
    it cannot inline)."""
    buf, D, rlo, rhi, XY, st, o, live = sc
    C = valid.shape[1]
    total = 0.0
    for c in range(C):
        all_ok = _snap(uv, valid, p, c, vidx, XY, st)
        _bu0, _bu1, bv0, bv1 = _draw_mesh(buf, D, XY, st, all_ok, o, uv, p, c, F, ec, tidx, ev, eidx, cull, rlo, rhi,
                                          live)
        model_px, overlap, cham, ncont = _scan_clear(buf, masks, c, dt, use_dt, cham_scale, bv0, bv1, rlo, rhi)
        total += _camera_terms(model_px, overlap, obs_count[c], cham, ncont, use_dt, w_sil, w_cham, terms[q, c])
    out[q] = total / C


@njit(cache=True)
def _mesh_static_base(uv, valid, F, ec, ev, held, vheld, eheld, cull, masks, dt, use_dt, cham_scale, base, cont_sat,
                      stats):
    """Per camera, the held triangles ``held`` (their vertices ``vheld``, edge records ``eheld``) of
    particle 0 rendered into ``base`` (C, H, W), with the summed-area tables and stats of
    :func:`vimocap.vision.energy._base_terms`."""
    C = base.shape[0]
    H = base.shape[1]
    W = base.shape[2]
    V = valid.shape[2]
    D = np.zeros((H, W), dtype=np.int32)
    rlo = np.full(H, W, dtype=np.int64)
    rhi = np.full(H, -1, dtype=np.int64)
    XY = np.empty((V, 2), dtype=np.int64)
    st = np.empty(V, dtype=np.int64)
    o = np.zeros(F.shape[0] + 1, dtype=np.int64)
    live = np.empty(eheld.shape[0], dtype=np.int64)
    for c in range(C):
        all_ok = _snap(uv, valid, 0, c, vheld, XY, st)
        _bu0, _bu1, bv0, bv1 = _draw_mesh(base[c], D, XY, st, all_ok, o, uv, 0, c, F, ec, held, ev, eheld, cull, rlo,
                                          rhi, live)
        for v in range(bv0, bv1 + 1):
            rlo[v] = W
            rhi[v] = -1
        _base_terms(base[c], masks, c, dt, use_dt, cham_scale, cont_sat, stats)


@njit(cache=True, parallel=True)
def _mesh_moving_kernel(uv, valid, F, ec, ev, moving, vmoving, emoving, cull, masks, obs_count, dt, use_dt, w_sil,
                        w_cham, cham_scale, base, cont_sat, stats, chunks, out, terms):
    P, _C, V = valid.shape
    H = masks.shape[1]
    W = masks.shape[2]
    for ch in prange(chunks):
        sc = _scratch(H, W, V, F.shape[0], ev.shape[0])
        for p in range(ch * P // chunks, (ch + 1) * P // chunks):
            _moving_particle_energy(uv, valid, F, ec, ev, moving, vmoving, emoving, cull, masks, obs_count, dt, use_dt,
                                    w_sil, w_cham, cham_scale, base, cont_sat, stats, p, p, sc, out, terms)


@njit(cache=True, inline="always")
def _moving_particle_energy(uv, valid, F, ec, ev, moving, vmoving, emoving, cull, masks, obs_count, dt, use_dt, w_sil,
                            w_cham, cham_scale, base, cont_sat, stats, p, q, sc, out, terms):
    """out[q] and terms[q] of the particle whose moving vertices' projection is uv[p], valid[p],
    its moving triangles drawn over ``base``; sc: the task's :func:`_scratch`."""
    buf, D, rlo, rhi, XY, st, o, live = sc
    C = valid.shape[1]
    total = 0.0
    for c in range(C):
        all_ok = _snap(uv, valid, p, c, vmoving, XY, st)
        bu0, bu1, bv0, bv1 = _draw_mesh(buf, D, XY, st, all_ok, o, uv, p, c, F, ec, moving, ev, emoving, cull, rlo,
                                        rhi, live)
        model_px, overlap, cham, ncont = _moving_terms(buf, base[c], masks, c, dt, use_dt, cham_scale, cont_sat, stats,
                                                       bu0, bu1, bv0, bv1, rlo, rhi)
        total += _camera_terms(model_px, overlap, obs_count[c], cham, ncont, use_dt, w_sil, w_cham, terms[q, c])
    out[q] = total / C


class MeshMovingBase(NamedTuple):
    """The held triangles of :func:`mesh_image_energy_moving`, rendered once: ``tri_moving`` (F,)
    flags, ``cull_back`` as rendered, base (C, H, W) uint8 silhouettes, cont_sat (C, 2, H+1, W+1)
    summed-area tables of their contour's chamfer terms and counts, stats (C, 4): pixels, mask
    overlap, contour sum, contour count; and what every call with this base draws (found once
    here rather than per call): ``triangles`` (F, 3) the mesh's, ``moving`` (M,) int64 the moving
    triangles, ``vmoving`` their vertices (sorted), ``emoving`` the edge records they use."""

    tri_moving: np.ndarray
    cull_back: bool
    base: np.ndarray
    cont_sat: np.ndarray
    stats: np.ndarray
    triangles: np.ndarray
    moving: np.ndarray
    vmoving: np.ndarray
    emoving: np.ndarray


def _check_base(base, triangles: np.ndarray, obs: FrameObservation, tri_moving: np.ndarray, cull_back: bool) -> None:
    """Raise ValueError unless ``base`` is the :class:`MeshMovingBase` of these ``triangles``
    (F, 3), moving triangles ``tri_moving`` (F,) bool, ``cull_back`` and this frame's mask shape."""
    if not isinstance(base, MeshMovingBase):
        raise ValueError(f"base: expected a MeshMovingBase, got {type(base).__name__}")
    if (base.base.shape != obs.masks.shape or not np.array_equal(base.tri_moving, tri_moving)
            or base.cull_back != bool(cull_back)
            or not (base.triangles is triangles or np.array_equal(base.triangles, triangles))):
        raise ValueError("base: expected the MeshMovingBase of these triangles, these moving triangles "
                         f"(tri_moving), cull_back={bool(cull_back)} and this frame's mask shape {obs.masks.shape}")


def _check(proj: ProjectedMesh, obs: FrameObservation) -> None:
    if not isinstance(proj, ProjectedMesh):
        raise ValueError(f"proj: expected ProjectedMesh, got {type(proj).__name__}")
    if not isinstance(obs, FrameObservation):
        raise ValueError(f"obs: expected a FrameObservation, got {type(obs).__name__}")
    C, H, W = obs.masks.shape
    if proj.valid.shape[1] != C:
        raise ValueError(f"obs: {C} cameras of masks but the mesh was projected into {proj.valid.shape[1]}")
    if not np.all(proj.sizes == [W, H]):
        raise ValueError(f"obs: masks are {W}x{H} but the cameras are {proj.sizes.tolist()} (use the working cameras)")


def _dt_args(obs: FrameObservation, weights: EnergyWeights):
    use_dt = obs.edge_dt is not None and weights.chamfer > 0
    dt = obs.edge_dt if obs.edge_dt is not None else np.zeros((1, 1, 1), dtype=np.float32)
    return use_dt, dt


def mesh_image_energy(proj: ProjectedMesh, obs: FrameObservation, weights: EnergyWeights = EnergyWeights(), *,
                      cull_back: bool = True, return_terms: bool = False):
    """Silhouette and chamfer energy (P,) of a projected mesh's particles against one frame (numba).

    cull_back: draw only the front faces (the silhouette of a closed mesh; see
    :mod:`vimocap.vision.mesh_render`). With ``return_terms`` also returns the per-camera terms
    (P, C, 2): silhouette, chamfer (0 where the chamfer term is off).
    """
    _check(proj, obs)
    P, C = proj.valid.shape[:2]
    out = np.empty(P)
    terms = np.empty((P, C, 2))
    use_dt, dt = _dt_args(obs, weights)
    ev, ec = _edge_records(proj.triangles)
    _mesh_energy_kernel(proj.uv, proj.valid, proj.triangles, ec, ev, bool(cull_back), obs.masks, obs.mask_counts, dt,
                        use_dt, float(weights.silhouette), float(weights.chamfer), float(weights.chamfer_scale),
                        _chunks(P), out, terms)
    return (out, terms) if return_terms else out


def _moving_flags(proj: ProjectedMesh, obs: FrameObservation, tri_moving) -> np.ndarray:
    """``tri_moving`` checked against ``proj`` and ``obs``: (F,) bool."""
    _check(proj, obs)
    F = proj.triangles.shape[0]
    flags = np.asarray(tri_moving, dtype=np.bool_)
    if flags.shape != (F,):
        raise ValueError(f"tri_moving: expected shape ({F},) (one flag per triangle), got {flags.shape}")
    return flags


def _vertices_of(proj: ProjectedMesh, tris: np.ndarray) -> np.ndarray:
    """The vertices (sorted, int64) of triangles ``tris``: marked rather than ``np.unique``, which
    sorts (a tenth of a millisecond per limb)."""
    mark = np.zeros(proj.valid.shape[2], dtype=bool)
    mark[proj.triangles[tris]] = True
    return np.flatnonzero(mark)


def _render_base(proj: ProjectedMesh, obs: FrameObservation, flags, weights: EnergyWeights,
                 cull_back: bool) -> MeshMovingBase:
    C, H, W = obs.masks.shape
    use_dt, dt = _dt_args(obs, weights)
    base = np.zeros((C, H, W), dtype=np.uint8)
    cont_sat = np.zeros((C, 2, H + 1, W + 1))
    stats = np.zeros((C, 4))
    ev, ec = _edge_records(proj.triangles)
    held = np.flatnonzero(~flags)
    _mesh_static_base(proj.uv, proj.valid, proj.triangles, ec, ev, held, _vertices_of(proj, held),
                      _edges_of(ev, ec, ~flags), bool(cull_back), obs.masks, dt, use_dt, float(weights.chamfer_scale),
                      base, cont_sat, stats)
    moving = np.flatnonzero(flags)
    return MeshMovingBase(flags.copy(), bool(cull_back), base, cont_sat, stats, proj.triangles, moving,
                          _vertices_of(proj, moving), _edges_of(ev, ec, flags))


def mesh_moving_base(proj: ProjectedMesh, obs: FrameObservation, tri_moving,
                     weights: EnergyWeights = EnergyWeights(), *, cull_back: bool = True) -> MeshMovingBase:
    """The triangles not flagged in ``tri_moving`` (F,) bool, of particle 0 of ``proj``, rendered
    once against ``obs``: pass it as ``base`` to every :func:`mesh_image_energy_moving` call whose
    particles hold those triangles where particle 0 has them (e.g. the layers of one limb's
    annealing). See :func:`vimocap.vision.mesh_render.triangle_flags` for flags from vertices."""
    return _render_base(proj, obs, _moving_flags(proj, obs, tri_moving), weights, cull_back)


def mesh_image_energy_moving(proj: ProjectedMesh, obs: FrameObservation, tri_moving,
                             weights: EnergyWeights = EnergyWeights(), *, base: MeshMovingBase | None = None,
                             cull_back: bool = True, return_terms: bool = False):
    """:func:`mesh_image_energy` for particles that differ only in the ``tri_moving`` (F,) bool
    triangles' vertices (one limb while the rest of the pose is held): the other triangles are
    rendered once, from particle 0 (or taken from ``base``, see :func:`mesh_moving_base`), and each
    particle draws only its moving ones over them (the contour terms swapped near them, as
    :func:`vimocap.vision.energy.image_energy_moving` does). Equal to :func:`mesh_image_energy`
    where that premise holds."""
    flags = _moving_flags(proj, obs, tri_moving)
    if base is None:
        base = _render_base(proj, obs, flags, weights, cull_back)
    else:
        _check_base(base, proj.triangles, obs, flags, cull_back)
    P, C = proj.valid.shape[:2]
    out = np.empty(P)
    terms = np.empty((P, C, 2))
    use_dt, dt = _dt_args(obs, weights)
    ev, ec = _edge_records(proj.triangles)
    _mesh_moving_kernel(proj.uv, proj.valid, proj.triangles, ec, ev, base.moving, base.vmoving, base.emoving,
                        bool(cull_back), obs.masks, obs.mask_counts, dt, use_dt,
                        float(weights.silhouette), float(weights.chamfer), float(weights.chamfer_scale), base.base,
                        base.cont_sat, base.stats, _chunks(P), out, terms)
    return (out, terms) if return_terms else out


def mesh_image_energy_reference(proj: ProjectedMesh, obs: FrameObservation, weights: EnergyWeights = EnergyWeights(),
                                *, cull_back: bool = True) -> np.ndarray:
    """Plain NumPy reference of :func:`mesh_image_energy` (renders full images first)."""
    _check(proj, obs)
    sil = render_mesh_silhouettes_reference(proj, cull_back=cull_back).astype(bool)
    return _silhouette_energy_reference(sil, obs, weights)
