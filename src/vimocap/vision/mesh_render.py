"""Silhouettes of a posed triangle mesh for many particles and cameras at once.

The mesh's vertices, already posed per particle (``vertices_W`` (P, V, 3) metres in ``W``), go
through the full camera model (distortion included, :func:`vimocap.vision.camera.project_point`);
each triangle is then drawn with straight edges between its projected vertices (fine for the
triangles of a body mesh, a few pixels or less at the tracker's working resolution).

Orientation. The triangles wind counter-clockwise seen from outside: the outward normal of
``(a, b, c)`` is ``n = (b - a) x (c - a)``. In the camera frame (x right, y down, z forward) the
triangle faces the camera (its normal points towards the centre, ``n . a < 0``) exactly when
``det[a b c] = a . (b x c) = a . n < 0``, which is ``z_a z_b z_c`` times the 2D cross product of the
projections ``(x/z, y/z)``; ``u = fx x'' + cx``, ``v = fy y'' + cy`` with positive focal lengths (and
the distortion, inside its trusted radius) keep that sign. So, with the signed pixel area::

    A = (u_b - u_a)(v_c - v_a) - (v_b - v_a)(u_c - u_a)

a triangle faces the camera (front face) when ``A < 0`` and faces away (back face) when
``A > 0``: v points down, so a front face runs counter-clockwise *on the screen* but clockwise in
the mathematical (u, v) orientation. With ``cull_back`` only front faces are drawn (the union of a
closed mesh's front faces is its silhouette), without it both; triangles with a vertex not
``valid`` or of zero area are never drawn. There is no depth test (a silhouette is coverage only).

Coverage. A drawn triangle is taken in its order of positive area (a front face as ``(a, c, b)``);
pixel centre ``q`` is inside when each of its edges ``i -> j`` has the edge function
``E_ij(q) = (u_j - u_i)(q_v - v_i) - (v_j - v_i)(q_u - u_i) > 0``, or ``E_ij(q) = 0`` on an edge
that runs down the image (``v_j > v_i``) or horizontally to the right (``v_j = v_i``, ``u_j > u_i``).
That tie rule (``q`` taken a hair left of and below itself) gives a centre on an edge shared by
two triangles to exactly one of them, so that the number of triangles over a pixel is the sum,
over the edges, of +1 right of each upward and -1 right of each downward edge of the drawn
triangles: the kernel adds those crossings along each pixel row and sums them, and the edges
shared by two front faces cancel, so that a closed mesh costs a sign per triangle and a walk of
its outline (a few hundred crossings per view), however many of its triangles lie inside it.

Exact arithmetic. Vertices are snapped to 1/256 pixel (``round(256 u)``, as GPUs do); the areas,
edge functions and crossings are then exact int64 arithmetic, so the numba kernel and the NumPy
reference (each triangle tested directly over its bounding box) agree on every pixel, and a
closed mesh fully in view draws the same pixels with and without ``cull_back`` (every point is
under as many front as back faces). A triangle with a vertex beyond 2^21 pixels of the image
origin (where the products could overflow) is tested pixel by pixel in float64 instead, by the
same formula in both.

Convention: pixel ``(row v, column u)`` has its centre at ``(u, v)`` in OpenCV pixel coordinates,
as :meth:`vimocap.vision.camera.Camera.project` returns them; ``depth`` is camera ``z``, metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numba import njit, prange

from vimocap.vision.camera import kernel_params, project_point
from vimocap.vision.render import _check_cameras

__all__ = [
    "ProjectedMesh",
    "project_mesh",
    "project_mesh_reference",
    "render_mesh_silhouettes",
    "render_mesh_silhouettes_reference",
    "triangle_flags",
]

#: Fixed-point units per pixel of the snapped vertices (8 sub-pixel bits).
_SHIFT = 8
_ONE = 1 << _SHIFT
#: Vertices within this many pixels of the origin use the exact int64 edge functions.
_LIMIT = 2.0 ** 21


@dataclass(frozen=True)
class ProjectedMesh:
    """A triangle mesh of P particles in C cameras.

    uv: (P, C, V, 2) float64 pixel coordinates (u, v) of the vertices (NaN where not valid);
    depth: (P, C, V) camera z, metres; valid: (P, C, V) bool, the vertex is projectable (in front
    of the camera and within the distortion's trusted radius); triangles: (F, 3) int64 vertex
    indices, counter-clockwise seen from outside; sizes: (C, 2) int64 image (width, height).
    """

    uv: np.ndarray
    depth: np.ndarray
    valid: np.ndarray
    triangles: np.ndarray
    sizes: np.ndarray

    def __post_init__(self) -> None:
        uv = np.ascontiguousarray(self.uv, dtype=np.float64)
        if uv.ndim != 4 or uv.shape[-1] != 2:
            raise ValueError(f"uv: expected shape (P, C, V, 2), got {uv.shape}")
        P, C, V = uv.shape[:3]
        depth = np.ascontiguousarray(self.depth, dtype=np.float64)
        valid = np.ascontiguousarray(self.valid, dtype=np.bool_)
        for name, shape in (("depth", depth.shape), ("valid", valid.shape)):
            if shape != (P, C, V):
                raise ValueError(f"{name}: expected shape {(P, C, V)} like uv, got {shape}")
        tri = _check_triangles(self.triangles, V)
        sizes = np.ascontiguousarray(self.sizes, dtype=np.int64)
        if sizes.shape != (C, 2) or np.any(sizes <= 0):
            raise ValueError(f"sizes: expected ({C}, 2) positive image (width, height), got {sizes.tolist()}")
        arrays: dict[str, np.ndarray] = {"uv": uv, "depth": depth, "valid": valid, "triangles": tri, "sizes": sizes}
        for name, value in arrays.items():
            object.__setattr__(self, name, value)


def _check_triangles(triangles, n_vertices: int) -> np.ndarray:
    t = np.asarray(triangles)
    if t.ndim != 2 or t.shape[1] != 3 or not (np.issubdtype(t.dtype, np.integer) or t.size == 0):
        raise ValueError(f"triangles: expected (F, 3) integer vertex indices, got {t.dtype} {t.shape}")
    t = np.ascontiguousarray(t, dtype=np.int64)
    if t.size and (t.min() < 0 or t.max() >= n_vertices):
        raise ValueError(f"triangles: expected vertex indices in [0, {n_vertices}), got [{t.min()}, {t.max()}]")
    return t


def _mesh_inputs(vertices_W, triangles, cameras):
    cams = _check_cameras(cameras)
    X = np.asarray(vertices_W, dtype=np.float64)
    if X.ndim != 3 or X.shape[-1] != 3:
        raise ValueError(f"vertices_W: expected shape (P, V, 3) (posed vertices per particle), got {X.shape}")
    return cams, np.ascontiguousarray(X), _check_triangles(triangles, X.shape[1])


def triangle_flags(vertex_flags, triangles) -> np.ndarray:
    """(F,) bool: a triangle is flagged when any of its vertices is (e.g. it moves when one of its
    vertices moves). vertex_flags: (V,) bool; triangles: (F, 3) vertex indices."""
    f = np.asarray(vertex_flags)
    if f.ndim != 1 or f.dtype != np.bool_:
        raise ValueError(f"vertex_flags: expected a (V,) bool array, got {f.dtype} {f.shape}")
    return f[_check_triangles(triangles, f.size)].any(axis=1)


@njit(cache=True, parallel=True)
def _project_mesh_kernel(X, Rc, tc, intr, dist, r2max, uv, depth, valid):
    P, V = X.shape[0], X.shape[1]
    C = Rc.shape[0]
    for p in prange(P):
        for c in range(C):
            fx, fy, cx, cy = intr[c, 0], intr[c, 1], intr[c, 2], intr[c, 3]
            for i in range(V):
                u, v, z, ok = project_point(X[p, i, 0], X[p, i, 1], X[p, i, 2], Rc[c], tc[c], fx, fy, cx, cy, dist[c],
                                            r2max[c])
                uv[p, c, i, 0] = u
                uv[p, c, i, 1] = v
                depth[p, c, i] = z
                valid[p, c, i] = ok


def project_mesh(vertices_W, triangles, cameras) -> ProjectedMesh:
    """Project posed vertices (P, V, 3) of a mesh with ``triangles`` (F, 3) into every camera
    (numba, parallel over particles; the camera model of :meth:`Camera.project`)."""
    cams, X, tri = _mesh_inputs(vertices_W, triangles, cameras)
    Rc, tc, intr, dist, r2max = kernel_params(cams)
    P, V, C = X.shape[0], X.shape[1], len(cams)
    uv = np.empty((P, C, V, 2))
    depth = np.empty((P, C, V))
    valid = np.empty((P, C, V), dtype=bool)
    _project_mesh_kernel(X, Rc, tc, intr, dist, r2max, uv, depth, valid)
    sizes = np.array([[cam.width, cam.height] for cam in cams], dtype=np.int64)
    return ProjectedMesh(uv, depth, valid, tri, sizes)


def project_mesh_reference(vertices_W, triangles, cameras) -> ProjectedMesh:
    """Plain NumPy reference of :func:`project_mesh` through :meth:`Camera.project_with_mask`."""
    cams, X, tri = _mesh_inputs(vertices_W, triangles, cameras)
    uv_ok = [cam.project_with_mask(X) for cam in cams]
    uv = np.stack([u for u, _ in uv_ok], axis=1)
    valid = np.stack([ok for _, ok in uv_ok], axis=1)
    depth = np.stack([cam.world_to_camera(X)[..., 2] for cam in cams], axis=1)
    sizes = np.array([[cam.width, cam.height] for cam in cams], dtype=np.int64)
    return ProjectedMesh(uv, depth, valid, tri, sizes)


# ----------------------------------------------------------------------------- edges
_EDGES: dict = {}


def _edge_records(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mesh's edges for the kernels, built once per triangle list: ``ev`` (R, 2) int64 vertex
    pairs (lo < hi), ``ec`` (R, 2) int64 the triangles using them, coded ``t << 1 | b`` with b = 1
    where t runs the edge hi -> lo (``F << 1`` fills a missing second). An edge of more than two
    triangles spans several records (their crossings add)."""
    key = triangles.tobytes()
    hit = _EDGES.get(key)
    if hit is not None:
        return hit
    F = triangles
    nF = F.shape[0]
    e = np.stack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=1).reshape(-1, 2)
    lo, hi = e.min(axis=1), e.max(axis=1)
    back = (e[:, 0] > e[:, 1]).astype(np.int64)
    order = np.lexsort((hi, lo))
    n = order.size
    lo_s, hi_s = lo[order], hi[order]
    new = np.r_[True, (lo_s[1:] != lo_s[:-1]) | (hi_s[1:] != hi_s[:-1])] if n else np.zeros(0, bool)
    first_of_edge = np.maximum.accumulate(np.where(new, np.arange(n), 0)) if n else np.zeros(0, np.int64)
    first = (np.arange(n) - first_of_edge) % 2 == 0  # the first of each pair of an edge's triangles
    rec_s = np.cumsum(first) - 1
    R = int(rec_s[-1]) + 1 if n else 0
    ev = np.zeros((R, 2), dtype=np.int64)
    ec = np.full((R, 2), nF << 1, dtype=np.int64)
    ev[rec_s, 0], ev[rec_s, 1] = lo_s, hi_s
    code = (order // 3 << 1) | back[order]
    ec[rec_s[first], 0] = code[first]
    ec[rec_s[~first], 1] = code[~first]
    for a in (ev, ec):
        a.setflags(write=False)
    if len(_EDGES) >= 16:
        _EDGES.clear()
    _EDGES[key] = (ev, ec)
    return ev, ec


def _edges_of(ev: np.ndarray, ec: np.ndarray, tri_flags: np.ndarray) -> np.ndarray:
    """Indices of the edge records that a flagged triangle (F,) uses."""
    f = np.r_[tri_flags, False]
    return np.flatnonzero(f[ec[:, 0] >> 1] | f[ec[:, 1] >> 1])


# ----------------------------------------------------------------------------- rasterisation
@njit(cache=True, inline="always")
def _snap(uv, valid, p, c, vidx, XY, st):
    """Vertices ``vidx`` of particle p in camera c snapped to 1/256 pixel into XY (V, 2) int64,
    with st (V,) 0: not valid, 1: snapped, 2: beyond ``_LIMIT`` (its triangles drawn in float64);
    returns whether all of them snapped."""
    n_ok = 0
    for k in range(vidx.shape[0]):
        i = np.uint64(vidx[k])  # unsigned: no negative-index wraparound test
        x = uv[p, c, i, 0]
        y = uv[p, c, i, 1]
        if not valid[p, c, i]:
            st[i] = 0
        elif abs(x) <= _LIMIT and abs(y) <= _LIMIT:
            XY[i, 0] = int(math.floor(x * _ONE + 0.5))
            XY[i, 1] = int(math.floor(y * _ONE + 0.5))
            st[i] = 1
            n_ok += 1
        else:
            st[i] = 2
    return n_ok == vidx.shape[0]


@njit(cache=True)
def _direct(uv, p, c, a, b, d, cull, D, rlo, rhi):
    """Add the coverage of one triangle with a vertex beyond ``_LIMIT`` to the row differences D,
    tested pixel by pixel in float64 (the reference's arithmetic); returns its rows (v0, v1)."""
    H = D.shape[0]
    W = D.shape[1]
    x0, y0 = uv[p, c, a, 0], uv[p, c, a, 1]
    x1, y1 = uv[p, c, b, 0], uv[p, c, b, 1]
    x2, y2 = uv[p, c, d, 0], uv[p, c, d, 1]
    A = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
    if not (abs(A) > 0.0 and abs(A) < np.inf) or (A > 0 and cull):
        return H, -1
    if A < 0:  # a front face: (a, c, b) has positive area
        x1, y1, x2, y2 = x2, y2, x1, y1
    u0 = int(math.ceil(max(min(x0, min(x1, x2)), 0.0)))
    u1 = int(math.floor(min(max(x0, max(x1, x2)), W - 1.0)))
    v0 = int(math.ceil(max(min(y0, min(y1, y2)), 0.0)))
    v1 = int(math.floor(min(max(y0, max(y1, y2)), H - 1.0)))
    if u0 > u1 or v0 > v1:
        return H, -1
    b0 = y1 > y0 or (y1 == y0 and x1 > x0)
    b1 = y2 > y1 or (y2 == y1 and x2 > x1)
    b2 = y0 > y2 or (y0 == y2 and x0 > x2)
    for v in range(v0, v1 + 1):
        y = float(v)
        for u in range(u0, u1 + 1):
            x = float(u)
            e0 = (x1 - x0) * (y - y0) - (y1 - y0) * (x - x0)
            e1 = (x2 - x1) * (y - y1) - (y2 - y1) * (x - x1)
            e2 = (x0 - x2) * (y - y2) - (y0 - y2) * (x - x2)
            if (e0 > 0 or (e0 == 0 and b0)) and (e1 > 0 or (e1 == 0 and b1)) and (e2 > 0 or (e2 == 0 and b2)):
                D[v, u] += 1
                rlo[v] = min(rlo[v], u)
                if u + 1 < W:
                    D[v, u + 1] -= 1
                    rhi[v] = max(rhi[v], u + 1)
                else:
                    rhi[v] = max(rhi[v], u)
    return v0, v1


@njit(cache=True, inline="always")
def _classify(XY, st, all_ok, uv, p, c, F, tidx, cull, o, D, rlo, rhi):
    """o[t] for each triangle t of ``tidx``: its order of positive area, +1 as given, -1 reversed,
    0 where it is not drawn (a vertex not valid, zero area, a culled back face, or a vertex beyond
    ``_LIMIT``: such a triangle is drawn here instead, :func:`_direct`). Returns the rows (v0, v1)
    the direct ones touched."""
    bv0 = D.shape[0]
    bv1 = -1
    if all_ok:  # every vertex snapped: one branch-free pass
        for k in range(tidx.shape[0]):
            t = np.uint64(tidx[k])
            a = np.uint64(F[t, 0])
            b = np.uint64(F[t, 1])
            d = np.uint64(F[t, 2])
            x0 = XY[a, 0]
            y0 = XY[a, 1]
            A = (XY[b, 0] - x0) * (XY[d, 1] - y0) - (XY[b, 1] - y0) * (XY[d, 0] - x0)
            o[t] = (1 if A > 0 and not cull else 0) - (1 if A < 0 else 0)
        return bv0, bv1
    for k in range(tidx.shape[0]):
        t = np.uint64(tidx[k])
        a = np.uint64(F[t, 0])
        b = np.uint64(F[t, 1])
        d = np.uint64(F[t, 2])
        s = st[a] * st[b] * st[d]  # 0: a vertex not valid, 1: all snapped, more: one beyond _LIMIT
        o[t] = 0
        if s == 0:
            continue
        if s > 1:
            v0, v1 = _direct(uv, p, c, a, b, d, cull, D, rlo, rhi)
            bv0 = min(bv0, v0)
            bv1 = max(bv1, v1)
            continue
        x0 = XY[a, 0]
        y0 = XY[a, 1]
        A = (XY[b, 0] - x0) * (XY[d, 1] - y0) - (XY[b, 1] - y0) * (XY[d, 0] - x0)
        o[t] = (1 if A > 0 and not cull else 0) - (1 if A < 0 else 0)
    return bv0, bv1


@njit(cache=True, inline="always")
def _crossings(XY, o, ec, ev, eidx, D, rlo, rhi, bv0, bv1, live):
    """Add the crossings of the pixel rows by the edge records ``eidx`` to D (H, W): a record's
    weight is the sum over its triangles t (``ec``) of ``o[t]``, negated where t runs the edge
    hi -> lo (``o`` (F + 1,), ``o[F] = 0`` for a record's missing second triangle): a drawn
    triangle, taken in its positive order, counts +1 right of its upward edges and -1 right of its
    downward ones; summed over the triangles that share an edge, most edges of a closed mesh
    cancel and only its outline is walked. Row ``v`` is crossed where ``y_top <= 256 v <
    y_bottom``; pixel ``u`` is right of the crossing where ``(256 u - x_a) dy - (256 v - y_a) dx >
    0`` (exact). Widens the rows (bv0, bv1) and returns them. live: (len(eidx),) int64 scratch.

    The records of non-zero weight (the outline: about a seventh of them on a body) are listed
    first, without a branch, then walked: a test of each record's weight in the walking loop
    mispredicted about once per outline record (6-7 % of the mesh energy's time; the crossings
    themselves are the same, in the same order)."""
    H = D.shape[0]
    W = D.shape[1]
    n = 0
    for k in range(eidx.shape[0]):
        e = eidx[k]
        c0 = ec[np.uint64(e), 0]
        c1 = ec[np.uint64(e), 1]
        w = o[np.uint64(c0 >> 1)] * (1 - 2 * (c0 & 1)) + o[np.uint64(c1 >> 1)] * (1 - 2 * (c1 & 1))
        live[np.uint64(n)] = e
        n += w != 0
    for k in range(n):
        e = np.uint64(live[k])
        c0 = ec[e, 0]
        c1 = ec[e, 1]
        w = o[np.uint64(c0 >> 1)] * (1 - 2 * (c0 & 1)) + o[np.uint64(c1 >> 1)] * (1 - 2 * (c1 & 1))
        i = np.uint64(ev[e, 0])
        j = np.uint64(ev[e, 1])
        xa = XY[i, 0]
        ya = XY[i, 1]
        xb = XY[j, 0]
        yb = XY[j, 1]
        if ya == yb:
            continue
        cnt = -w  # lo -> hi runs down: -w right of it
        if ya > yb:
            xa, ya, xb, yb = xb, yb, xa, ya
            cnt = w
        v0 = max((ya + _ONE - 1) >> _SHIFT, 0)
        v1 = min((yb - 1) >> _SHIFT, H - 1)
        if v0 > v1:
            continue
        bv0 = min(bv0, v0)
        bv1 = max(bv1, v1)
        dx = xb - xa
        dy = yb - ya
        den = dy * _ONE
        num = xa * dy + (v0 * _ONE - ya) * dx  # the first pixel right of it is u = num // den + 1
        step = dx * _ONE
        inv = 1.0 / den
        for v in range(v0, v1 + 1):
            # num // den by a float estimate and an exact correction (cheaper than integer division)
            est = num * inv
            if est >= W:  # floor(num / den) >= W - 1: right of the image
                num += step
                continue
            u = 0  # floor(num / den) <= -1: left of the image
            if est > -1.0:
                q = int(math.floor(est))
                if q * den > num:
                    q -= 1
                elif (q + 1) * den <= num:
                    q += 1
                u = max(q + 1, 0)
            num += step
            if u >= W:
                continue
            D[v, u] += cnt
            if u < rlo[v]:
                rlo[v] = u
            if u > rhi[v]:
                rhi[v] = u
    return bv0, bv1


@njit(cache=True, inline="always")
def _resolve(buf, D, rlo, rhi, bv0, bv1):
    """buf[v, u] = 1 where the running sum of D along the row (the number of drawn triangles
    over the pixel) is positive, within each row's span (widened to the border where the sum
    stays positive); clears D. Returns the columns (u0, u1) of the spans."""
    W = buf.shape[1]
    bu0 = W
    bu1 = -1
    for v in range(bv0, bv1 + 1):
        a = rlo[v]
        b = rhi[v]
        if a > b:
            continue
        s = 0
        for u in range(a, b + 1):
            s += D[v, u]
            D[v, u] = 0
            buf[v, u] = s > 0
        if s > 0:
            for u in range(b + 1, W):
                buf[v, u] = 1
            rhi[v] = W - 1
        bu0 = min(bu0, a)
        bu1 = max(bu1, rhi[v])
    return bu0, bu1


@njit(cache=True, inline="always")
def _draw_mesh(buf, D, XY, st, all_ok, o, uv, p, c, F, ec, tidx, ev, eidx, cull, rlo, rhi, live):
    """Draw triangles ``tidx`` of F (their vertices snapped by :func:`_snap`, ``all_ok`` its result;
    their edge records ``eidx``, with ``ec`` of :func:`_edge_records`) into buf (H, W), zero where
    not drawn: returns the box (u0, u1, v0, v1) of the row spans, empty (u1 < u0) when none. rlo /
    rhi (H,): each row's drawn columns lie within [rlo, rhi] (widened here; start them at W / -1).
    D (H, W) int32, o (F + 1,) int64: zero scratch, left so; live (len(eidx),) int64: scratch."""
    bv0, bv1 = _classify(XY, st, all_ok, uv, p, c, F, tidx, cull, o, D, rlo, rhi)
    bv0, bv1 = _crossings(XY, o, ec, ev, eidx, D, rlo, rhi, bv0, bv1, live)
    for k in range(tidx.shape[0]):  # the facing of triangles outside tidx must read 0 next time
        o[np.uint64(tidx[k])] = 0
    bu0, bu1 = _resolve(buf, D, rlo, rhi, bv0, bv1)
    return bu0, bu1, bv0, bv1


@njit(cache=True, parallel=True)
def _render_kernel(uv, valid, F, ec, ev, cull, chunks, out):
    P, C, H, W = out.shape
    V = valid.shape[2]
    vidx = np.arange(V)
    tidx = np.arange(F.shape[0])
    eidx = np.arange(ev.shape[0])
    for ch in prange(chunks):  # a chunk of particles per task: its scratch allocated once
        XY = np.empty((V, 2), dtype=np.int64)
        st = np.empty(V, dtype=np.int64)
        o = np.zeros(F.shape[0] + 1, dtype=np.int64)
        live = np.empty(ev.shape[0], dtype=np.int64)
        D = np.zeros((H, W), dtype=np.int32)
        rlo = np.full(H, W, dtype=np.int64)
        rhi = np.full(H, -1, dtype=np.int64)
        for p in range(ch * P // chunks, (ch + 1) * P // chunks):
            for c in range(C):
                all_ok = _snap(uv, valid, p, c, vidx, XY, st)
                _bu0, _bu1, bv0, bv1 = _draw_mesh(out[p, c], D, XY, st, all_ok, o, uv, p, c, F, ec, tidx, ev, eidx,
                                                  cull, rlo, rhi, live)
                for v in range(bv0, bv1 + 1):
                    rlo[v] = W
                    rhi[v] = -1


def _chunks(P: int) -> int:
    """Tasks for P particles: a few per thread (load balance), each reusing its scratch."""
    return max(1, min(P, 4 * numba.get_num_threads()))


def _common_size(proj: ProjectedMesh, what: str) -> tuple[int, int]:
    if not isinstance(proj, ProjectedMesh):
        raise ValueError(f"proj: expected ProjectedMesh, got {type(proj).__name__}")
    if not np.all(proj.sizes == proj.sizes[0]):
        raise ValueError(f"{what}: cameras differ in size {proj.sizes.tolist()}; render them separately")
    return int(proj.sizes[0, 0]), int(proj.sizes[0, 1])


def render_mesh_silhouettes(proj: ProjectedMesh, *, cull_back: bool = True) -> np.ndarray:
    """Binary silhouettes (P, C, H, W) uint8 (1 = body) of a projected mesh (numba, parallel over
    particles); see the module docstring for the coverage rule and ``cull_back``.

    All cameras must share one image size here (the tracker's working resolution)."""
    W, H = _common_size(proj, "render_mesh_silhouettes")
    P, C = proj.valid.shape[:2]
    out = np.zeros((P, C, H, W), dtype=np.uint8)
    ev, ec = _edge_records(proj.triangles)
    _render_kernel(proj.uv, proj.valid, proj.triangles, ec, ev, bool(cull_back), _chunks(P), out)
    return out


def render_mesh_silhouettes_reference(proj: ProjectedMesh, *, cull_back: bool = True) -> np.ndarray:
    """Plain NumPy reference of :func:`render_mesh_silhouettes`: one triangle at a time, the
    coverage rule tested directly at every pixel centre of its bounding box."""
    W, H = _common_size(proj, "render_mesh_silhouettes_reference")
    P, C, _V = proj.valid.shape
    F = proj.triangles
    out = np.zeros((P, C, H, W), dtype=np.uint8)
    for p in range(P):
        for c in range(C):
            uv = proj.uv[p, c]
            ok = proj.valid[p, c]
            small = ok & np.all(np.abs(np.where(ok[:, None], uv, 0.0)) <= _LIMIT, axis=1)
            XY = np.floor(np.where(small[:, None], uv, 0.0) * _ONE + 0.5).astype(np.int64)
            for t in np.flatnonzero(ok[F].all(axis=1)):
                a, b, d = F[t]
                exact = small[a] and small[b] and small[d]
                _draw_reference(out[p, c], XY[[a, b, d]] if exact else uv[[a, b, d]], exact, cull_back)
    return out


def _draw_reference(img: np.ndarray, pts: np.ndarray, exact: bool, cull_back: bool) -> None:
    (x0, y0), (x1, y1), (x2, y2) = pts
    A = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
    if A == 0 or not np.isfinite(A) or (A > 0 and cull_back):
        return
    if A < 0:  # a front face: (a, c, b) has positive area
        (x1, y1), (x2, y2) = (x2, y2), (x1, y1)
    H, W = img.shape
    one = _ONE if exact else 1
    u0 = max(math.ceil(min(x0, x1, x2) / one), 0)
    u1 = min(math.floor(max(x0, x1, x2) / one), W - 1)
    v0 = max(math.ceil(min(y0, y1, y2) / one), 0)
    v1 = min(math.floor(max(y0, y1, y2) / one), H - 1)
    if u0 > u1 or v0 > v1:
        return
    y, x = np.mgrid[v0:v1 + 1, u0:u1 + 1]
    if exact:
        x, y = x.astype(np.int64) * _ONE, y.astype(np.int64) * _ONE
    else:
        x, y = x.astype(np.float64), y.astype(np.float64)
    inside = np.ones(x.shape, dtype=bool)
    for (xi, yi), (xj, yj) in (((x0, y0), (x1, y1)), ((x1, y1), (x2, y2)), ((x2, y2), (x0, y0))):
        E = (xj - xi) * (y - yi) - (yj - yi) * (x - xi)
        inside &= (E > 0) | ((E == 0) & (yj > yi or (yj == yi and xj > xi)))  # ties: see the module docstring
    img[v0:v1 + 1, u0:u1 + 1][inside] = 1
