"""Image energy V(x) of particles against multi-view observations (docs/design.md §6).

Per camera, with ``M`` the model silhouette and ``O`` the observed foreground mask:

- silhouette disagreement in both directions,
  ``e_sil = ( |M \\ O| / |M| + |O \\ M| / |O| ) / 2`` (0: identical, 1: disjoint);
- chamfer distance of the model contour to image edges: the mean over contour pixels of
  the distance transform of the edge map, divided by ``chamfer_scale`` pixels and capped at 1;
- optionally 2D keypoints: the confidence-weighted mean of ``min(d^2, tau^2) / tau^2`` for
  the reprojection distance ``d`` of each detected joint (:func:`keypoint_energy`).

``V`` is the weighted sum averaged over cameras. The silhouette kernel renders each
particle into a scratch image and compares it in one pass (numba, parallel over particles).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from vimocap.vision.render import ProjectedCapsules, _bbox, _fill

__all__ = ["EnergyWeights", "FrameObservation", "MovingBase", "image_energy", "image_energy_moving",
           "image_energy_reference", "keypoint_energy", "moving_base"]


@dataclass(frozen=True)
class EnergyWeights:
    """Weights of the energy terms; ``chamfer_scale`` and ``keypoint_tau`` in working-resolution pixels."""

    silhouette: float = field(default=1.0, metadata={"doc": "weight of the silhouette term"})
    chamfer: float = field(default=0.3, metadata={"doc": "weight of the chamfer (edge) term"})
    keypoints: float = field(default=0.0, metadata={"doc": "weight of the 2D keypoint term (0: silhouettes alone)"})
    chamfer_scale: float = field(default=10.0, metadata={"doc": "the chamfer term's robust scale, working pixels"})
    keypoint_tau: float = field(default=3.0, metadata={"doc": "the keypoint term's robust scale, working pixels"})


@dataclass(frozen=True)
class FrameObservation:
    """One frame of every camera at the working resolution.

    masks: (C, H, W) uint8, 1 = foreground. edge_dt: (C, H, W) float32 distance (pixels) to the
    nearest image edge, or None. keypoints: (C, J, 3) (u, v, confidence) in working pixels with
    confidence 0 for missing joints, or None.
    """

    masks: np.ndarray
    edge_dt: np.ndarray | None = None
    keypoints: np.ndarray | None = None

    @property
    def mask_counts(self) -> np.ndarray:
        """(C,) int64 foreground pixels per camera (computed once; the masks are not changed)."""
        n = self.__dict__.get("_mask_counts")
        if n is None:
            n = self.masks.reshape(self.masks.shape[0], -1).sum(axis=1, dtype=np.int64)
            object.__setattr__(self, "_mask_counts", n)
        return n

    def __post_init__(self) -> None:
        m = np.asarray(self.masks)
        if m.ndim != 3:
            raise ValueError(f"masks: expected shape (C, H, W), got {m.shape}")
        object.__setattr__(self, "masks", np.ascontiguousarray(m, dtype=np.uint8))
        if self.edge_dt is not None:
            d = np.ascontiguousarray(self.edge_dt, dtype=np.float32)
            if d.shape != m.shape:
                raise ValueError(f"edge_dt: expected shape {m.shape} like masks, got {d.shape}")
            object.__setattr__(self, "edge_dt", d)
        if self.keypoints is not None:
            k = np.asarray(self.keypoints, dtype=np.float64)
            if k.ndim != 3 or k.shape[0] != m.shape[0] or k.shape[2] != 3:
                raise ValueError(f"keypoints: expected shape ({m.shape[0]}, J, 3), got {k.shape}")
            object.__setattr__(self, "keypoints", k)


_ALL = np.zeros(0, dtype=np.bool_)


@njit(cache=True, inline="always")
def _draw(buf, ends, radius, valid, p, c, select, want, rlo, rhi):
    """Fill particle p's capsules in camera c into buf (H, W): all of them where ``select`` is
    empty, else those with ``select[k] == want``; returns their pixel bounding box (u0, u1, v0, v1),
    empty (u1 < u0) when none is in view. rlo / rhi (H,): each row's drawn columns lie within
    [rlo, rhi] (widened here; start them at W / -1)."""
    H = buf.shape[0]
    W = buf.shape[1]
    bu0, bu1, bv0, bv1 = W, -1, H, -1
    for k in range(valid.shape[2]):
        if not valid[p, c, k] or (select.size > 0 and select[k] != want):
            continue
        e = ends[p, c, k]
        ra = radius[p, c, k, 0]
        rb = radius[p, c, k, 1]
        u0, u1, v0, v1 = _bbox(e[0, 0], e[0, 1], e[1, 0], e[1, 1], ra, rb, W, H)
        if u1 < u0 or v1 < v0:
            continue
        _fill(buf, e[0, 0], e[0, 1], e[1, 0], e[1, 1], ra, rb, u0, u1, v0, v1, rlo, rhi)
        bu0 = min(bu0, u0)
        bu1 = max(bu1, u1)
        bv0 = min(bv0, v0)
        bv1 = max(bv1, v1)
    return bu0, bu1, bv0, bv1


@njit(cache=True, inline="always")
def _contour_d(buf, dt, c, v, u, cham_scale):
    """Chamfer term of a silhouette pixel (v, u) of buf on its contour (a 4-neighbour outside or the
    image border): its edge distance over ``cham_scale``, capped at 1; -1 for an interior pixel."""
    H = buf.shape[0]
    W = buf.shape[1]
    if (u == 0 or v == 0 or u == W - 1 or v == H - 1 or buf[v, u - 1] == 0 or buf[v, u + 1] == 0
            or buf[v - 1, u] == 0 or buf[v + 1, u] == 0):
        d = dt[c, v, u] / cham_scale
        return d if d < 1.0 else 1.0
    return -1.0


@njit(cache=True, inline="always")
def _camera_terms(model_px, overlap, oc, cham, ncont, use_dt, w_sil, w_cham, out):
    """One camera's silhouette and chamfer terms into out (2,); returns their weighted sum."""
    e_sil = 0.5 * ((model_px - overlap) / max(model_px, 1) + (oc - overlap) / max(oc, 1))
    if model_px == 0:
        e_sil = 1.0
    e_cham = cham / ncont if ncont > 0 else 1.0
    out[0] = e_sil
    out[1] = e_cham if use_dt else 0.0
    return w_sil * e_sil + (w_cham * e_cham if use_dt else 0.0)


@njit(cache=True, inline="always")
def _scan_clear(buf, masks, c, dt, use_dt, cham_scale, bv0, bv1, rlo, rhi):
    """Pixels, mask overlap, contour chamfer sum and contour count of the silhouette in buf (H, W),
    read only within each row's drawn span [rlo[v], rhi[v]] of rows bv0..bv1 (a body's bounding
    box is mostly empty); clears those spans and resets rlo / rhi for the next drawing."""
    W = buf.shape[1]
    model_px = 0
    overlap = 0
    cham = 0.0
    ncont = 0
    for v in range(bv0, bv1 + 1):
        for u in range(rlo[v], rhi[v] + 1):
            if buf[v, u]:
                model_px += 1
                if masks[c, v, u]:
                    overlap += 1
                if use_dt:
                    d = _contour_d(buf, dt, c, v, u, cham_scale)
                    if d >= 0.0:
                        cham += d
                        ncont += 1
    for v in range(bv0, bv1 + 1):
        for u in range(rlo[v], rhi[v] + 1):
            buf[v, u] = 0
        rlo[v] = W
        rhi[v] = -1
    return model_px, overlap, cham, ncont


@njit(cache=True, parallel=True)
def _energy_kernel(ends, radius, valid, masks, obs_count, dt, use_dt, w_sil, w_cham, cham_scale, out, terms):
    P, C, _K = valid.shape
    H = masks.shape[1]
    W = masks.shape[2]
    for p in prange(P):
        buf = np.zeros((H, W), dtype=np.uint8)
        rlo = np.full(H, W, dtype=np.int64)
        rhi = np.full(H, -1, dtype=np.int64)
        total = 0.0
        for c in range(C):
            _bu0, _bu1, bv0, bv1 = _draw(buf, ends, radius, valid, p, c, _ALL, False, rlo, rhi)
            model_px, overlap, cham, ncont = _scan_clear(buf, masks, c, dt, use_dt, cham_scale, bv0, bv1, rlo, rhi)
            total += _camera_terms(model_px, overlap, obs_count[c], cham, ncont, use_dt, w_sil, w_cham, terms[p, c])
        out[p] = total / C


@njit(cache=True, inline="always")
def _base_terms(buf, masks, c, dt, use_dt, cham_scale, cont_sat, stats):
    """Camera c's held silhouette buf (H, W) (see :func:`_static_base`): summed-area tables
    cont_sat[c] (2, H+1, W+1) of its contour's chamfer terms and counts, and stats[c] (4,):
    pixels, overlap with the mask, contour sum, contour count."""
    H = buf.shape[0]
    W = buf.shape[1]
    px = 0
    ov = 0
    csum = 0.0
    ccnt = 0
    for v in range(H):
        rs = 0.0
        rn = 0.0
        for u in range(W):
            if buf[v, u]:
                px += 1
                if masks[c, v, u]:
                    ov += 1
                if use_dt:
                    d = _contour_d(buf, dt, c, v, u, cham_scale)
                    if d >= 0.0:
                        rs += d
                        rn += 1.0
                        csum += d
                        ccnt += 1
            cont_sat[c, 0, v + 1, u + 1] = cont_sat[c, 0, v, u + 1] + rs
            cont_sat[c, 1, v + 1, u + 1] = cont_sat[c, 1, v, u + 1] + rn
    stats[c, 0] = px
    stats[c, 1] = ov
    stats[c, 2] = csum
    stats[c, 3] = ccnt


@njit(cache=True)
def _static_base(ends, radius, valid, moving, masks, dt, use_dt, cham_scale, base, cont_sat, stats):
    """Per camera, the capsules that do not move (particle 0's) rendered into ``base`` (C, H, W),
    summed-area tables (C, 2, H+1, W+1) of their contour's chamfer terms and counts, and
    stats (C, 4): pixels, overlap with the mask, contour sum, contour count."""
    C = base.shape[0]
    H = base.shape[1]
    W = base.shape[2]
    rlo = np.full(H, W, dtype=np.int64)
    rhi = np.full(H, -1, dtype=np.int64)
    for c in range(C):
        _draw(base[c], ends, radius, valid, 0, c, moving, False, rlo, rhi)
        _base_terms(base[c], masks, c, dt, use_dt, cham_scale, cont_sat, stats)


@njit(cache=True, inline="always")
def _moving_terms(buf, S, masks, c, dt, use_dt, cham_scale, cont_sat, stats, bu0, bu1, bv0, bv1, rlo, rhi):
    """Camera c's pixels, mask overlap, contour chamfer sum and count of the union of the held
    silhouette S (H, W) (its terms in cont_sat and stats, see :func:`_base_terms`) and the moving
    parts drawn in buf within the box (bu0, bu1, bv0, bv1) and the row spans rlo / rhi; clears buf
    there and resets rlo / rhi."""
    H = buf.shape[0]
    W = buf.shape[1]
    model_px = int(stats[c, 0])
    overlap = int(stats[c, 1])
    cham = stats[c, 2]
    ncont = int(stats[c, 3])
    if bu1 >= bu0:
        for v in range(bv0, bv1 + 1):
            for u in range(rlo[v], rhi[v] + 1):
                if buf[v, u] and not S[v, u]:
                    model_px += 1
                    if masks[c, v, u]:
                        overlap += 1
        if use_dt:
            # contour status changes only at the moving pixels and their 4-neighbours: per
            # row, swap the static contour's share of the span that covers them (this
            # row's drawn span widened by one, and the rows above and below) for the union's
            for v in range(max(bv0 - 1, 0), min(bv1 + 1, H - 1) + 1):
                a = W
                b = -1
                for vv in range(max(v - 1, 0), min(v + 1, H - 1) + 1):
                    if rlo[vv] <= rhi[vv]:
                        a = min(a, rlo[vv])
                        b = max(b, rhi[vv])
                if a > b:
                    continue
                a = max(a - 1, 0)
                b = min(b + 1, W - 1)
                cham -= (cont_sat[c, 0, v + 1, b + 1] - cont_sat[c, 0, v, b + 1]
                         - cont_sat[c, 0, v + 1, a] + cont_sat[c, 0, v, a])
                ncont -= int(cont_sat[c, 1, v + 1, b + 1] - cont_sat[c, 1, v, b + 1]
                             - cont_sat[c, 1, v + 1, a] + cont_sat[c, 1, v, a] + 0.5)
                for u in range(a, b + 1):
                    if buf[v, u] or S[v, u]:
                        edge = (u == 0 or v == 0 or u == W - 1 or v == H - 1
                                or (buf[v, u - 1] == 0 and S[v, u - 1] == 0)
                                or (buf[v, u + 1] == 0 and S[v, u + 1] == 0)
                                or (buf[v - 1, u] == 0 and S[v - 1, u] == 0)
                                or (buf[v + 1, u] == 0 and S[v + 1, u] == 0))
                        if edge:
                            d = dt[c, v, u] / cham_scale
                            cham += d if d < 1.0 else 1.0
                            ncont += 1
        for v in range(bv0, bv1 + 1):
            for u in range(rlo[v], rhi[v] + 1):
                buf[v, u] = 0
            rlo[v] = W
            rhi[v] = -1
    return model_px, overlap, cham, ncont


@njit(cache=True, parallel=True)
def _moving_energy_kernel(ends, radius, valid, moving, masks, obs_count, dt, use_dt, w_sil, w_cham, cham_scale,
                          base, cont_sat, stats, out, terms):
    P, C, _K = valid.shape
    H = masks.shape[1]
    W = masks.shape[2]
    for p in prange(P):
        buf = np.zeros((H, W), dtype=np.uint8)
        rlo = np.full(H, W, dtype=np.int64)
        rhi = np.full(H, -1, dtype=np.int64)
        total = 0.0
        for c in range(C):
            bu0, bu1, bv0, bv1 = _draw(buf, ends, radius, valid, p, c, moving, True, rlo, rhi)
            model_px, overlap, cham, ncont = _moving_terms(buf, base[c], masks, c, dt, use_dt, cham_scale, cont_sat,
                                                           stats, bu0, bu1, bv0, bv1, rlo, rhi)
            total += _camera_terms(model_px, overlap, obs_count[c], cham, ncont, use_dt, w_sil, w_cham, terms[p, c])
        out[p] = total / C


class MovingBase(NamedTuple):
    """The held capsules of :func:`image_energy_moving`, rendered once: ``moving`` (K,) flags,
    base (C, H, W) uint8 silhouettes, cont_sat (C, 2, H+1, W+1) summed-area tables of their
    contour's chamfer terms and counts, stats (C, 4): pixels, mask overlap, contour sum, count."""

    moving: np.ndarray
    base: np.ndarray
    cont_sat: np.ndarray
    stats: np.ndarray


def _moving_args(proj: ProjectedCapsules, obs: FrameObservation, moving, weights: EnergyWeights):
    _check(proj, obs)
    K = proj.valid.shape[2]
    moving = np.asarray(moving, dtype=np.bool_)
    if moving.shape != (K,):
        raise ValueError(f"moving: expected shape ({K},) (one flag per capsule), got {moving.shape}")
    use_dt = obs.edge_dt is not None and weights.chamfer > 0
    dt = obs.edge_dt if obs.edge_dt is not None else np.zeros((1, 1, 1), dtype=np.float32)
    return (moving, use_dt, dt, np.ascontiguousarray(proj.ends), np.ascontiguousarray(proj.radius),
            np.ascontiguousarray(proj.valid))


def moving_base(proj: ProjectedCapsules, obs: FrameObservation, moving,
                weights: EnergyWeights = EnergyWeights()) -> MovingBase:
    """The capsules not flagged in ``moving`` (K,) of particle 0 of ``proj``, rendered once against
    ``obs``: pass it as ``base`` to every :func:`image_energy_moving` call whose particles hold
    those capsules where particle 0 has them (e.g. the layers of one limb's annealing)."""
    return _render_base(_moving_args(proj, obs, moving, weights), obs, weights)


def _render_base(args, obs: FrameObservation, weights: EnergyWeights) -> MovingBase:
    moving, use_dt, dt, ends, radius, valid = args
    C, H, W = obs.masks.shape
    base = np.zeros((C, H, W), dtype=np.uint8)
    cont_sat = np.zeros((C, 2, H + 1, W + 1))
    stats = np.zeros((C, 4))
    _static_base(ends, radius, valid, moving, obs.masks, dt, use_dt, float(weights.chamfer_scale), base, cont_sat,
                 stats)
    return MovingBase(moving, base, cont_sat, stats)


def image_energy_moving(proj: ProjectedCapsules, obs: FrameObservation, moving,
                        weights: EnergyWeights = EnergyWeights(), *, base: MovingBase | None = None,
                        return_terms: bool = False):
    """:func:`image_energy` for particles that differ only in the ``moving`` capsules (K,) bool
    (e.g. one limb while the rest of the pose is held): the other capsules are rendered once,
    from particle 0 (or taken from ``base``, see :func:`moving_base`), and each particle only
    draws its moving ones over them (with the contour terms swapped near them). Equal to
    :func:`image_energy` where that premise holds; faster by about the ratio of the body's image
    area to the limb's.
    """
    args = _moving_args(proj, obs, moving, weights)
    moving, use_dt, dt, ends, radius, valid = args
    P, C, _K = proj.valid.shape
    if base is None:
        base = _render_base(args, obs, weights)
    elif not isinstance(base, MovingBase) or base.base.shape != obs.masks.shape or not np.array_equal(base.moving,
                                                                                                   moving):
        raise ValueError("base: expected the MovingBase of these moving capsules at this frame's mask shape "
                         f"{obs.masks.shape}")
    out = np.empty(P)
    terms = np.empty((P, C, 2))
    _moving_energy_kernel(ends, radius, valid, moving, obs.masks, obs.mask_counts, dt, use_dt,
                          float(weights.silhouette), float(weights.chamfer), float(weights.chamfer_scale), base.base,
                          base.cont_sat, base.stats, out, terms)
    return (out, terms) if return_terms else out


def _check(proj: ProjectedCapsules, obs: FrameObservation):
    if not isinstance(proj, ProjectedCapsules):
        raise ValueError(f"proj: expected ProjectedCapsules, got {type(proj).__name__}")
    if not isinstance(obs, FrameObservation):
        raise ValueError(f"obs: expected a FrameObservation, got {type(obs).__name__}")
    C, H, W = obs.masks.shape
    if proj.valid.shape[1] != C:
        raise ValueError(f"obs: {C} cameras of masks but the capsules were projected into {proj.valid.shape[1]}")
    if not np.all(proj.sizes == [W, H]):
        raise ValueError(f"obs: masks are {W}x{H} but the cameras are {proj.sizes.tolist()} (use the working cameras)")


def image_energy(proj: ProjectedCapsules, obs: FrameObservation, weights: EnergyWeights = EnergyWeights(),
                 *, return_terms: bool = False):
    """Silhouette and chamfer energy (P,) of projected particles against one frame.

    With ``return_terms`` also returns the per-camera terms (P, C, 2): silhouette, chamfer.
    """
    _check(proj, obs)
    P, C = proj.valid.shape[:2]
    out = np.empty(P)
    terms = np.empty((P, C, 2))
    use_dt = obs.edge_dt is not None and weights.chamfer > 0
    dt = obs.edge_dt if obs.edge_dt is not None else np.zeros((1, 1, 1), dtype=np.float32)
    obs_count = obs.mask_counts
    _energy_kernel(np.ascontiguousarray(proj.ends), np.ascontiguousarray(proj.radius),
                   np.ascontiguousarray(proj.valid), obs.masks, obs_count, dt, use_dt, float(weights.silhouette),
                   float(weights.chamfer), float(weights.chamfer_scale), out, terms)
    return (out, terms) if return_terms else out


def image_energy_reference(proj: ProjectedCapsules, obs: FrameObservation, weights: EnergyWeights = EnergyWeights()):
    """Plain NumPy reference of :func:`image_energy` (renders full images first)."""
    from vimocap.vision.render import render_silhouettes_reference

    _check(proj, obs)
    return _silhouette_energy_reference(render_silhouettes_reference(proj).astype(bool), obs, weights)


def _silhouette_energy_reference(sil: np.ndarray, obs: FrameObservation, weights: EnergyWeights) -> np.ndarray:
    """The energy (P,) of model silhouettes ``sil`` (P, C, H, W) bool against ``obs`` (NumPy, the
    module docstring's definitions); shared by the capsule and mesh references."""
    obs_mask = obs.masks.astype(bool)[None]  # O in the module docstring
    model_px = sil.sum(axis=(2, 3))
    overlap = (sil & obs_mask).sum(axis=(2, 3))
    oc = obs_mask.sum(axis=(2, 3))
    e_sil = 0.5 * ((model_px - overlap) / np.maximum(model_px, 1) + (oc - overlap) / np.maximum(oc, 1))
    e_sil = np.where(model_px == 0, 1.0, e_sil)
    total = weights.silhouette * e_sil
    if obs.edge_dt is not None and weights.chamfer > 0:
        pad = np.pad(sil, ((0, 0), (0, 0), (1, 1), (1, 1)), constant_values=False)
        interior = pad[..., :-2, 1:-1] & pad[..., 2:, 1:-1] & pad[..., 1:-1, :-2] & pad[..., 1:-1, 2:]
        contour = sil & ~interior
        d = np.minimum(obs.edge_dt[None] / weights.chamfer_scale, 1.0)
        n = contour.sum(axis=(2, 3))
        e_cham = np.where(n > 0, (d * contour).sum(axis=(2, 3)) / np.maximum(n, 1), 1.0)
        total = total + weights.chamfer * e_cham
    return total.mean(axis=1)


def keypoint_energy(joints_uv: np.ndarray, keypoints: np.ndarray, tau: float) -> np.ndarray:
    """Robust keypoint reprojection energy (P,).

    joints_uv: (P, C, J, 2) projected model joints (NaN where not visible), matched one to one
    with keypoints (C, J, 3) (u, v, confidence). Returns the confidence-weighted mean of
    ``min(d^2, tau^2) / tau^2``; 0 where no keypoint has confidence.
    """
    kp = np.asarray(keypoints, dtype=np.float64)
    uv = np.asarray(joints_uv, dtype=np.float64)
    if uv.shape[1:3] != kp.shape[:2] or uv.shape[-1] != 2:
        raise ValueError(f"joints_uv: expected (P, {kp.shape[0]}, {kp.shape[1]}, 2), got {uv.shape}")
    d2 = np.sum((uv - kp[None, ..., :2]) ** 2, axis=-1)
    conf = np.where(np.isfinite(kp[..., 2]) & (kp[..., 2] > 0), kp[..., 2], 0.0)
    cost = np.where(np.isfinite(d2), np.minimum(d2, tau * tau) / (tau * tau), 1.0)
    wsum = conf.sum()
    if wsum <= 0:
        return np.zeros(uv.shape[0])
    return (cost * conf[None]).sum(axis=(1, 2)) / wsum
