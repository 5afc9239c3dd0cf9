"""A z-buffer triangle rasteriser: depth, triangle id, barycentric weights and a mask per pixel.

Triangles are given by their vertices' pixel coordinates ``uv`` (V, 2) and camera depths
``z`` (V,) (project with :func:`project_vertices`, which runs the full OpenCV camera model of
:class:`vimocap.vision.camera.Camera`, distortion included: the triangle's edges are straight in
the distorted image, fine for triangles of a few pixels). A pixel centre ``q`` is inside a
triangle when its three edge functions have the sign of the triangle's area (zero counts as
inside: a pixel on a shared edge goes to the nearer triangle, or to the first one drawn on a
tie); its depth and weights are interpolated perspective-correctly (``1 / z`` linear in the
image). Triangles with a vertex behind ``near``, an invalid projection or no area are skipped.

:func:`rasterize` is the numba kernel, :func:`rasterize_reference` the NumPy reference (one
triangle at a time over its bounding box, the same arithmetic); they agree on every pixel up
to floating-point ties at edges.

Convention: pixel ``(row v, column u)`` has its centre at OpenCV coordinates ``(u, v)``;
depths are camera ``z`` in metres (``inf`` where no triangle is); ``triangle`` is -1 there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from vimocap._validate import check_int

__all__ = ["Raster", "project_vertices", "rasterize", "rasterize_reference", "NEAR"]

#: Triangles with a vertex closer than this (metres, camera z) are not drawn.
NEAR = 1e-3


@dataclass(frozen=True, eq=False)
class Raster:
    """A rasterised image.

    depth: (H, W) float64 camera z of the nearest surface, metres (``inf``: none).
    triangle: (H, W) int32 index of the triangle seen (-1: none).
    bary: (H, W, 3) float32 perspective-correct weights of the triangle's three vertices (0 where none).
    box: (4,) int64 ``(u0, u1, v0, v1)`` bounding box of the drawn pixels (``u0 > u1`` when empty).
    """

    depth: np.ndarray
    triangle: np.ndarray
    bary: np.ndarray
    box: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        """(H, W) bool: a triangle covers the pixel."""
        return self.triangle >= 0


def project_vertices(camera, points_W) -> tuple[np.ndarray, np.ndarray]:
    """Pixels ``uv`` (..., 2) and camera depths ``z`` (...,) of world points (..., 3), metres.

    Points the camera cannot project (behind it, beyond the distortion's monotonic radius) get
    ``z = -inf`` (their triangles are skipped)."""
    uv, ok = camera.project_with_mask(points_W)
    z = camera.world_to_camera(points_W)[..., 2]
    z = np.where(ok, z, -np.inf)
    uv = np.where(ok[..., None], uv, 0.0)
    return uv, z


def _check(uv, z, triangles, width, height):
    uv = np.ascontiguousarray(np.asarray(uv, dtype=np.float64))
    z = np.ascontiguousarray(np.asarray(z, dtype=np.float64))
    F = np.ascontiguousarray(np.asarray(triangles, dtype=np.int64))
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"uv: expected (V, 2) pixel coordinates, got {uv.shape}")
    if z.shape != (uv.shape[0],):
        raise ValueError(f"z: expected ({uv.shape[0]},) depths, got {z.shape}")
    if F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"triangles: expected (T, 3) vertex indices, got {F.shape}")
    if F.size and (F.min() < 0 or F.max() >= uv.shape[0]):
        raise ValueError(f"triangles: expected vertex indices in [0, {uv.shape[0]}), got [{F.min()}, {F.max()}]")
    for name, v in (("width", width), ("height", height)):
        check_int(v, f"{name} (pixels)", 1)
    return uv, z, F, int(width), int(height)


@njit(cache=True, nogil=True)
def _raster_kernel(uv, z, F, cull, near, depth, tri, bary, box):  # pragma: no cover - numba
    H, W = tri.shape
    for t in range(F.shape[0]):
        a = F[t, 0]
        b = F[t, 1]
        c = F[t, 2]
        za = z[a]
        zb = z[b]
        zc = z[c]
        if not (za > near and zb > near and zc > near):
            continue
        x0 = uv[a, 0]
        y0 = uv[a, 1]
        x1 = uv[b, 0]
        y1 = uv[b, 1]
        x2 = uv[c, 0]
        y2 = uv[c, 1]
        area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
        if not (abs(area) > 1e-12):
            continue
        if cull != 0 and area * cull < 0.0:
            continue
        u0 = max(int(math.ceil(min(x0, min(x1, x2)))), 0)
        u1 = min(int(math.floor(max(x0, max(x1, x2)))), W - 1)
        v0 = max(int(math.ceil(min(y0, min(y1, y2)))), 0)
        v1 = min(int(math.floor(max(y0, max(y1, y2)))), H - 1)
        if u0 > u1 or v0 > v1:
            continue
        inv_area = 1.0 / area
        iza = 1.0 / za
        izb = 1.0 / zb
        izc = 1.0 / zc
        for v in range(v0, v1 + 1):
            y = float(v)
            for u in range(u0, u1 + 1):
                x = float(u)
                w0 = ((x1 - x) * (y2 - y) - (y1 - y) * (x2 - x)) * inv_area
                w1 = ((x2 - x) * (y0 - y) - (y2 - y) * (x0 - x)) * inv_area
                w2 = ((x0 - x) * (y1 - y) - (y0 - y) * (x1 - x)) * inv_area
                if w0 < 0.0 or w1 < 0.0 or w2 < 0.0:
                    continue
                s = w0 * iza + w1 * izb + w2 * izc
                d = 1.0 / s
                if d < depth[v, u]:
                    depth[v, u] = d
                    tri[v, u] = t
                    bary[v, u, 0] = w0 * iza * d
                    bary[v, u, 1] = w1 * izb * d
                    bary[v, u, 2] = w2 * izc * d
                    if u < box[0]:
                        box[0] = u
                    if u > box[1]:
                        box[1] = u
                    if v < box[2]:
                        box[2] = v
                    if v > box[3]:
                        box[3] = v


def _cull_sign(cull_back: bool | int) -> int:
    # Triangles counter-clockwise seen from outside have a negative area in OpenCV pixel
    # coordinates (v grows downwards): keep those when culling back faces.
    return -1 if cull_back else 0


def rasterize(uv, z, triangles, width: int, height: int, *, cull_back: bool = False) -> Raster:
    """Rasterise triangles (T, 3) with vertex pixels ``uv`` (V, 2) and camera depths ``z`` (V,)
    (metres) into a ``width`` x ``height`` image (numba). cull_back: skip triangles whose
    vertices appear clockwise from the camera (the back faces of a counter-clockwise-outward
    closed mesh). See the module docstring."""
    uv, z, F, W, H = _check(uv, z, triangles, width, height)
    depth = np.full((H, W), np.inf)
    tri = np.full((H, W), -1, dtype=np.int32)
    bary = np.zeros((H, W, 3), dtype=np.float32)
    box = np.array([W, -1, H, -1], dtype=np.int64)
    _raster_kernel(uv, z, F, _cull_sign(cull_back), NEAR, depth, tri, bary, box)
    return Raster(depth, tri, bary, box)


def rasterize_reference(uv, z, triangles, width: int, height: int, *, cull_back: bool = False) -> Raster:
    """Plain NumPy reference of :func:`rasterize` (one triangle at a time, in order)."""
    uv, z, F, W, H = _check(uv, z, triangles, width, height)
    cull = _cull_sign(cull_back)
    depth = np.full((H, W), np.inf)
    tri = np.full((H, W), -1, dtype=np.int32)
    bary = np.zeros((H, W, 3), dtype=np.float32)
    for t, (a, b, c) in enumerate(F):
        zs = z[[a, b, c]]
        if not np.all(zs > NEAR):
            continue
        (x0, y0), (x1, y1), (x2, y2) = uv[a], uv[b], uv[c]
        area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
        if not abs(area) > 1e-12 or (cull != 0 and area * cull < 0):
            continue
        u0 = max(math.ceil(min(x0, x1, x2)), 0)
        u1 = min(math.floor(max(x0, x1, x2)), W - 1)
        v0 = max(math.ceil(min(y0, y1, y2)), 0)
        v1 = min(math.floor(max(y0, y1, y2)), H - 1)
        if u0 > u1 or v0 > v1:
            continue
        y, x = np.mgrid[v0:v1 + 1, u0:u1 + 1].astype(np.float64)
        inv = 1.0 / area
        w = np.stack([((x1 - x) * (y2 - y) - (y1 - y) * (x2 - x)) * inv,
                      ((x2 - x) * (y0 - y) - (y2 - y) * (x0 - x)) * inv,
                      ((x0 - x) * (y1 - y) - (y0 - y) * (x1 - x)) * inv], axis=-1)
        iz = 1.0 / zs
        s = w[..., 0] * iz[0] + w[..., 1] * iz[1] + w[..., 2] * iz[2]
        with np.errstate(divide="ignore"):
            d = 1.0 / s
        win = (w >= 0).all(axis=-1) & (d < depth[v0:v1 + 1, u0:u1 + 1])
        depth[v0:v1 + 1, u0:u1 + 1][win] = d[win]
        tri[v0:v1 + 1, u0:u1 + 1][win] = t
        bary[v0:v1 + 1, u0:u1 + 1][win] = (w * iz * d[..., None])[win]
    vs, us = np.nonzero(tri >= 0)
    box = (np.array([us.min(), us.max(), vs.min(), vs.max()], dtype=np.int64) if us.size
           else np.array([W, -1, H, -1], dtype=np.int64))
    return Raster(depth, tri, bary, box)
