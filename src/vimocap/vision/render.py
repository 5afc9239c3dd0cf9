"""Silhouettes of the body's capsule model for many particles and cameras at once.

Each capsule (two end points and a radius in its segment frame) is projected as a
*tapered stadium*: the end points go through the full camera model (distortion
included) and each end's radius becomes ``f * r / z_C`` pixels. A pixel centre ``q``
is inside when its distance to the projected axis ``a -> b`` is at most the radius
interpolated at the closest point ``t``::

    t = clamp((q - a).(b - a) / |b - a|^2, 0, 1),   |q - a - t (b - a)| <= ra + t (rb - ra)

which is the exact image of a cylinder seen side-on and close to it otherwise; good
enough for silhouette energies at a working resolution of a few hundred pixels wide.

Convention: pixel ``(row v, column u)`` has its centre at ``(u, v)`` in OpenCV pixel
coordinates, as :meth:`vimocap.vision.camera.Camera.project` returns them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from vimocap.body.fk import forward_kinematics
from vimocap.body.model import BodyModel
from vimocap.vision.camera import kernel_params, project_point

__all__ = [
    "ProjectedCapsules",
    "project_capsules",
    "project_capsules_reference",
    "render_silhouettes",
    "render_silhouettes_reference",
]


@dataclass(frozen=True)
class ProjectedCapsules:
    """Capsules of P particles in C cameras.

    ends: (P, C, K, 2, 2) pixel coordinates (u, v) of both end points; radius: (P, C, K, 2)
    pixels; valid: (P, C, K) bool, False where an end is behind the camera (not drawn);
    sizes: (C, 2) image (width, height) of each camera.
    """

    ends: np.ndarray
    radius: np.ndarray
    valid: np.ndarray
    sizes: np.ndarray


def _check_cameras(cameras) -> list:
    cams = list(cameras)
    if not cams:
        raise ValueError("cameras: expected at least one camera")
    for i, c in enumerate(cams):
        if not hasattr(c, "project_with_mask") or not hasattr(c, "world_to_camera"):
            raise ValueError(f"cameras[{i}]: expected a vimocap.vision.Camera, got {type(c).__name__}")
    return cams


def _capsule_inputs(model, cameras, poses, fk):
    cams = _check_cameras(cameras)
    if fk is None:
        if poses is None:
            raise ValueError("poses: give poses (P, D) or fk=(R_WB, p_W)")
        R_WB, p_W = forward_kinematics(model, np.atleast_2d(poses))
    else:
        R_WB, p_W = fk
    seg, p0, p1, r = model.capsule_arrays()
    if seg.size == 0:
        raise ValueError(f"model {model.name!r}: has no capsules to render")
    return cams, R_WB, p_W, seg, p0, p1, r


@njit(cache=True)
def _project_capsules_kernel(R_WB, p_W, seg, p0, p1, rad, Rc, tc, intr, dist, r2max, ends, radius, valid):
    P = R_WB.shape[0]
    K = seg.shape[0]
    C = Rc.shape[0]
    for p in range(P):
        for k in range(K):
            s = seg[k]
            R = R_WB[p, s]
            o = p_W[p, s]
            for e in range(2):
                q = p0[k] if e == 0 else p1[k]
                X = o[0] + R[0, 0] * q[0] + R[0, 1] * q[1] + R[0, 2] * q[2]
                Y = o[1] + R[1, 0] * q[0] + R[1, 1] * q[1] + R[1, 2] * q[2]
                Z = o[2] + R[2, 0] * q[0] + R[2, 1] * q[1] + R[2, 2] * q[2]
                for c in range(C):
                    fx, fy, cx, cy = intr[c, 0], intr[c, 1], intr[c, 2], intr[c, 3]
                    u, v, z, ok = project_point(X, Y, Z, Rc[c], tc[c], fx, fy, cx, cy, dist[c], r2max[c])
                    ends[p, c, k, e, 0] = u
                    ends[p, c, k, e, 1] = v
                    radius[p, c, k, e] = 0.5 * (fx + fy) * rad[k] / z if z > 1e-6 else 0.0
                    if e == 0:
                        valid[p, c, k] = ok
                    else:
                        valid[p, c, k] = valid[p, c, k] and ok


def project_capsules(model: BodyModel, cameras, poses=None, *, fk=None) -> ProjectedCapsules:
    """Project the model's capsules for poses (P, D) into every camera (numba).

    Pass ``fk = (R_WB (P, S, 3, 3), p_W (P, S, 3))`` to reuse forward kinematics already computed.
    """
    cams, R_WB, p_W, seg, p0, p1, r = _capsule_inputs(model, cameras, poses, fk)
    Rc, tc, intr, dist, r2max = kernel_params(cams)
    P, K, C = R_WB.shape[0], seg.size, len(cams)
    ends = np.empty((P, C, K, 2, 2))
    radius = np.empty((P, C, K, 2))
    valid = np.empty((P, C, K), dtype=bool)
    _project_capsules_kernel(np.ascontiguousarray(R_WB), np.ascontiguousarray(p_W), seg, p0, p1, r, Rc, tc, intr,
                             dist, r2max, ends, radius, valid)
    sizes = np.array([[cam.width, cam.height] for cam in cams], dtype=np.int64)
    return ProjectedCapsules(ends, radius, valid, sizes)


def project_capsules_reference(model: BodyModel, cameras, poses=None, *, fk=None) -> ProjectedCapsules:
    """Plain NumPy reference of :func:`project_capsules` through :meth:`Camera.project_with_mask`."""
    cams, R_WB, p_W, seg, p0, p1, r = _capsule_inputs(model, cameras, poses, fk)
    R = R_WB[:, seg]  # (P, K, 3, 3)
    origin = p_W[:, seg]  # (P, K, 3)
    ends_W = np.stack([origin + np.einsum("pkij,kj->pki", R, p0), origin + np.einsum("pkij,kj->pki", R, p1)], axis=2)
    P, K = ends_W.shape[:2]
    ends = np.empty((P, len(cams), K, 2, 2))
    radius = np.empty((P, len(cams), K, 2))
    valid = np.empty((P, len(cams), K), dtype=bool)
    for c, cam in enumerate(cams):
        uv, ok = cam.project_with_mask(ends_W)
        z = cam.world_to_camera(ends_W)[..., 2]
        f = 0.5 * (cam.fx + cam.fy)
        ends[:, c] = uv
        radius[:, c] = np.where(z > 1e-6, f * r[None, :, None] / np.where(z > 1e-6, z, 1.0), 0.0)
        valid[:, c] = ok.all(axis=-1)
    sizes = np.array([[cam.width, cam.height] for cam in cams], dtype=np.int64)
    return ProjectedCapsules(ends, radius, valid, sizes)


@njit(cache=True, inline="always")
def _bbox(ax, ay, bx, by, ra, rb, w, h):
    """Pixel bounding box (u0, u1, v0, v1), clipped to the image, of one tapered stadium."""
    rmax = ra if ra > rb else rb
    u0 = max(int(np.floor(min(ax, bx) - rmax)), 0)
    u1 = min(int(np.ceil(max(ax, bx) + rmax)), w - 1)
    v0 = max(int(np.floor(min(ay, by) - rmax)), 0)
    v1 = min(int(np.ceil(max(ay, by) + rmax)), h - 1)
    return u0, u1, v0, v1


@njit(cache=True, inline="always")
def _fill(buf, ax, ay, bx, by, ra, rb, u0, u1, v0, v1, rlo, rhi):
    """Set buf[v, u] = 1 for the pixel centres inside the stadium, within its bounding box.

    Only each row's chord of the stadium of radius ``R = max(ra, rb)`` about a -> b is tested
    (the union of the end discs' chords and the band's, widened to whole pixels: a pixel of
    margin either side for rounding); every pixel of the tapered stadium lies in it, since its
    disc at ``t`` has radius at most ``R``. rlo / rhi (H,) int64 widen to the columns tested in
    each row (the caller's bounds for reading and clearing buf)."""
    dx = bx - ax
    dy = by - ay
    L2 = dx * dx + dy * dy
    inv = 1.0 / L2 if L2 > 1e-12 else 0.0
    dr = rb - ra
    R = ra if ra > rb else rb
    R2 = R * R
    band = L2 > 1e-12
    L = np.sqrt(L2)
    ux = dx / L if band else 1.0
    uy = dy / L if band else 0.0
    # the band (along-axis s = (x - ax) ux + dya uy in [0, L], across |dya ux - (x - ax) uy| <= R)
    # as x - ax in [s_off + s_k dya, s_off2 + s_k dya] and [h_off1 + h_k dya, h_off2 + h_k dya]
    use_s = abs(ux) > 1e-12
    use_h = abs(uy) > 1e-12
    isx = 1.0 / ux if use_s else 0.0
    isy = 1.0 / uy if use_h else 0.0
    for v in range(v0, v1 + 1):
        lo = np.inf
        hi = -np.inf
        dya = v - ay
        if dya * dya <= R2:
            h = np.sqrt(R2 - dya * dya)
            lo = ax - h
            hi = ax + h
        dyb = v - by
        if dyb * dyb <= R2:
            h = np.sqrt(R2 - dyb * dyb)
            lo = min(lo, bx - h)
            hi = max(hi, bx + h)
        if band:
            xl = -np.inf
            xr = np.inf
            if use_s:
                p = -dya * uy * isx
                q = p + L * isx
                xl = min(p, q)
                xr = max(p, q)
            elif dya * uy < 0.0 or dya * uy > L:
                xl = np.inf
            if use_h:
                p = (dya * ux - R) * isy
                q = (dya * ux + R) * isy
                xl = max(xl, min(p, q))
                xr = min(xr, max(p, q))
            elif abs(dya * ux) > R:
                xl = np.inf
            if xl <= xr:
                lo = min(lo, ax + xl)
                hi = max(hi, ax + xr)
        if lo > hi:
            continue
        s = max(int(np.floor(lo)), u0)
        e = min(int(np.ceil(hi)), u1)
        if s > e:
            continue
        if s < rlo[v]:
            rlo[v] = s
        if e > rhi[v]:
            rhi[v] = e
        qy = v - ay
        row = buf[v]
        for u in range(s, e + 1):
            qx = u - ax
            t = (qx * dx + qy * dy) * inv
            t = min(max(t, 0.0), 1.0)
            ex = qx - t * dx
            ey = qy - t * dy
            rr = ra + t * dr
            # branch-free, so the loop vectorises
            row[u] |= np.uint8(ex * ex + ey * ey <= rr * rr)


@njit(cache=True)
def _render_kernel(ends, radius, valid, sizes, out):
    P, C, K = valid.shape
    for p in range(P):
        for c in range(C):
            w = sizes[c, 0]
            h = sizes[c, 1]
            buf = out[p, c]
            rlo = np.full(h, w, dtype=np.int64)
            rhi = np.full(h, -1, dtype=np.int64)
            for k in range(K):
                if valid[p, c, k]:
                    e = ends[p, c, k]
                    ra = radius[p, c, k, 0]
                    rb = radius[p, c, k, 1]
                    u0, u1, v0, v1 = _bbox(e[0, 0], e[0, 1], e[1, 0], e[1, 1], ra, rb, w, h)
                    _fill(buf, e[0, 0], e[0, 1], e[1, 0], e[1, 1], ra, rb, u0, u1, v0, v1, rlo, rhi)


def render_silhouettes(proj: ProjectedCapsules) -> np.ndarray:
    """Binary silhouettes (P, C, H, W) uint8 (1 = body) of projected capsules.

    All cameras must share one image size here (the tracker's working resolution); use one
    call per camera otherwise.
    """
    if not np.all(proj.sizes == proj.sizes[0]):
        raise ValueError(f"render_silhouettes: cameras differ in size {proj.sizes.tolist()}; render them separately")
    W, H = int(proj.sizes[0, 0]), int(proj.sizes[0, 1])
    P, C = proj.valid.shape[:2]
    out = np.zeros((P, C, H, W), dtype=np.uint8)
    _render_kernel(np.ascontiguousarray(proj.ends), np.ascontiguousarray(proj.radius),
                   np.ascontiguousarray(proj.valid), np.ascontiguousarray(proj.sizes), out)
    return out


def render_silhouettes_reference(proj: ProjectedCapsules) -> np.ndarray:
    """Plain NumPy reference of :func:`render_silhouettes` over the full pixel grid."""
    W, H = int(proj.sizes[0, 0]), int(proj.sizes[0, 1])
    P, C, K = proj.valid.shape
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float64)
    out = np.zeros((P, C, H, W), dtype=np.uint8)
    for p in range(P):
        for c in range(C):
            for k in range(K):
                if not proj.valid[p, c, k]:
                    continue
                (ax, ay), (bx, by) = proj.ends[p, c, k]
                ra, rb = proj.radius[p, c, k]
                dx, dy = bx - ax, by - ay
                L2 = dx * dx + dy * dy
                t = np.zeros_like(uu) if L2 <= 1e-12 else np.clip(((uu - ax) * dx + (vv - ay) * dy) / L2, 0, 1)
                ex, ey = uu - ax - t * dx, vv - ay - t * dy
                inside = ex * ex + ey * ey <= (ra + t * (rb - ra)) ** 2
                out[p, c][inside] = 1
    return out
