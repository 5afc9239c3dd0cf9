"""Forward kinematics by the product of exponentials, batched over poses (numba + NumPy reference).

For segment ``k`` with rotational DoFs ``j = 1..m`` on its chain from the root (axes ``w_j``
through centres ``q_j``, all in ``W`` at the zero pose, see :mod:`vimocap.body.model`):

    R_WB_k(x) = exp(th_1 hat(w_1)) ... exp(th_m hat(w_m)) @ R_WB_k(0)
    p_k(x)    = the segment origin (its joint centre) moved by the twists xi_j = (-w_j x q_j, w_j)
                and the root translations.

The fast kernel evaluates this recursively over the tree: with the parent's running product
``C_p`` (``= R_WB_p(x) @ R_WB_p(0)^T``), ``p_k = p_p + C_p (q_k - q_p)`` and
``C_k = C_p @ prod(exp(th hat(w)))`` over the joint's own axes. The NumPy reference
(:func:`forward_kinematics_reference`) evaluates the literal product of 4x4 twist exponentials
of docs/design.md §2 per segment instead; tests hold the two together.

Partial products for the passive-joint solve (docs/design.md §4):
``R_WB_k(x) = P @ R_J @ Q @ R_WB_k(0)`` for a joint ``J`` on the chain to ``k``, where
``P = R_WB_parent(J)(x) @ R_WB_parent(J)(0)^T`` (the FK of the parent segment gives it), ``R_J``
the joint's own product and ``Q`` the product over the joints after ``J``. Because every axis is
fixed at the zero pose, ``Q`` does not depend on the angles of ``J`` or anything before it.
:func:`partial_products` returns ``P`` and ``Q``; :func:`chain_product` any such product.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from vimocap._validate import readonly_view
from vimocap.body.model import BodyModel
from vimocap.geometry.rotations import exp_so3
from vimocap.geometry.twists import exp_twist

__all__ = [
    "forward_kinematics",
    "forward_kinematics_reference",
    "site_positions",
    "joint_positions",
    "chain_product",
    "joint_rotation",
    "partial_products",
]

# ----------------------------------------------------------------------------- vectorisable sin/cos
# libm sin/cos are scalar calls, which keep LLVM from vectorising the loop; this branch-free
# fdlibm-style version (Cody-Waite reduction by pi/2, minimax polynomials on [-pi/4, pi/4]) is
# vectorised by LLVM and accurate to ~1 ulp for |x| < 1e5 rad.
_INV_PIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624879595063154e-21
_MAGIC = 6755399441055744.0  # 1.5 * 2**52: adding and subtracting it rounds to an integer
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11
#: Poses with any |angle| above this fall back to libm sin/cos (reduction loses accuracy).
_SINCOS_MAX = 1e5


@njit(cache=True, fastmath={"contract"})
def _sincos(x, s, c):  # pragma: no cover - compiled
    """Fill s, c with sin, cos of x; returns how many |x| exceed _SINCOS_MAX (those are not
    accurate: the caller falls back to libm)."""
    n_big = 0
    for i in range(x.size):
        xi = x[i]
        n_big += 1 if abs(xi) > _SINCOS_MAX else 0
        j = (xi * _INV_PIO2 + _MAGIC) - _MAGIC
        r = ((xi - j * _PIO2_1) - j * _PIO2_2) - j * _PIO2_3
        z = r * r
        ps = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
        hz = 0.5 * z
        w = 1.0 - hz
        pc = w + (((1.0 - w) - hz) + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6))))))
        q = j - 4.0 * ((j * 0.25 + _MAGIC) - _MAGIC)  # j mod 4 in {-2, -1, 0, 1, 2}
        odd = q == 1.0 or q == -1.0
        sv = pc if odd else ps
        cv = -ps if odd else pc
        sg = -1.0 if (q == 2.0 or q == -2.0 or q == -1.0) else 1.0
        s[i] = sg * sv
        c[i] = sg * cv
    return n_big


# ----------------------------------------------------------------------------- the kernel
_KIND_TRANSLATION = 0
_KIND_X, _KIND_Y, _KIND_Z = 1, 2, 3
_KIND_GENERAL = 4
_CHUNK = 64  # poses per sin/cos block: the scratch (2 x 64 x D doubles) stays in L1


# contract: FMA where LLVM finds a*b+c (more accurate, and one instruction for two); no other fast-math
@njit(cache=True, fastmath={"contract"})
def _fk_kernel(poses, parent, dof_start, dof_count, kind, sign, axis, offset, rest, rest_is_eye,
               R_out, p_out):  # pragma: no cover - compiled
    N, D = poses.shape
    S = parent.shape[0]
    chain = np.empty((S, 9))
    nchunk = min(N, _CHUNK)
    sn = np.empty((nchunk, D))
    cs = np.empty((nchunk, D))
    for c0 in range(0, N, _CHUNK):
        c1 = min(N, c0 + _CHUNK)
        blk = poses[c0:c1]
        m = c1 - c0
        # reshape (not ravel) of a contiguous block is a view in numba, so the writes land
        if _sincos(blk.reshape(m * D), sn[:m].reshape(m * D), cs[:m].reshape(m * D)) > 0:
            for a in range(m):
                for d in range(D):
                    sn[a, d] = np.sin(blk[a, d])
                    cs[a, d] = np.cos(blk[a, d])
        for n in range(c0, c1):
            a = n - c0
            for k in range(S):
                p = parent[k]
                ox = offset[k, 0]
                oy = offset[k, 1]
                oz = offset[k, 2]
                if p < 0:
                    m00, m01, m02, m10, m11, m12, m20, m21, m22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
                    px, py, pz = ox, oy, oz
                else:
                    m00 = chain[p, 0]
                    m01 = chain[p, 1]
                    m02 = chain[p, 2]
                    m10 = chain[p, 3]
                    m11 = chain[p, 4]
                    m12 = chain[p, 5]
                    m20 = chain[p, 6]
                    m21 = chain[p, 7]
                    m22 = chain[p, 8]
                    px = p_out[n, p, 0] + m00 * ox + m01 * oy + m02 * oz
                    py = p_out[n, p, 1] + m10 * ox + m11 * oy + m12 * oz
                    pz = p_out[n, p, 2] + m20 * ox + m21 * oy + m22 * oz
                for d in range(dof_start[k], dof_start[k] + dof_count[k]):
                    kd = kind[d]
                    if kd == _KIND_TRANSLATION:
                        t = poses[n, d]
                        ax = axis[d, 0] * t
                        ay = axis[d, 1] * t
                        az = axis[d, 2] * t
                        px += m00 * ax + m01 * ay + m02 * az
                        py += m10 * ax + m11 * ay + m12 * az
                        pz += m20 * ax + m21 * ay + m22 * az
                        continue
                    s = sign[d] * sn[a, d]
                    c = cs[a, d]
                    # right-multiply the running product by the elementary rotation
                    if kd == _KIND_X:
                        m01, m02 = c * m01 + s * m02, c * m02 - s * m01
                        m11, m12 = c * m11 + s * m12, c * m12 - s * m11
                        m21, m22 = c * m21 + s * m22, c * m22 - s * m21
                    elif kd == _KIND_Y:
                        m00, m02 = c * m00 - s * m02, s * m00 + c * m02
                        m10, m12 = c * m10 - s * m12, s * m10 + c * m12
                        m20, m22 = c * m20 - s * m22, s * m20 + c * m22
                    elif kd == _KIND_Z:
                        m00, m01 = c * m00 + s * m01, c * m01 - s * m00
                        m10, m11 = c * m10 + s * m11, c * m11 - s * m10
                        m20, m21 = c * m20 + s * m21, c * m21 - s * m20
                    else:
                        wx = axis[d, 0]
                        wy = axis[d, 1]
                        wz = axis[d, 2]
                        v = 1.0 - c
                        e00 = c + v * wx * wx
                        e11 = c + v * wy * wy
                        e22 = c + v * wz * wz
                        e01 = v * wx * wy - s * wz
                        e10 = v * wx * wy + s * wz
                        e02 = v * wx * wz + s * wy
                        e20 = v * wx * wz - s * wy
                        e12 = v * wy * wz - s * wx
                        e21 = v * wy * wz + s * wx
                        m00, m01, m02 = (m00 * e00 + m01 * e10 + m02 * e20, m00 * e01 + m01 * e11 + m02 * e21,
                                         m00 * e02 + m01 * e12 + m02 * e22)
                        m10, m11, m12 = (m10 * e00 + m11 * e10 + m12 * e20, m10 * e01 + m11 * e11 + m12 * e21,
                                         m10 * e02 + m11 * e12 + m12 * e22)
                        m20, m21, m22 = (m20 * e00 + m21 * e10 + m22 * e20, m20 * e01 + m21 * e11 + m22 * e21,
                                         m20 * e02 + m21 * e12 + m22 * e22)
                chain[k, 0] = m00
                chain[k, 1] = m01
                chain[k, 2] = m02
                chain[k, 3] = m10
                chain[k, 4] = m11
                chain[k, 5] = m12
                chain[k, 6] = m20
                chain[k, 7] = m21
                chain[k, 8] = m22
                p_out[n, k, 0] = px
                p_out[n, k, 1] = py
                p_out[n, k, 2] = pz
                if rest_is_eye[k]:
                    R_out[n, k, 0, 0] = m00
                    R_out[n, k, 0, 1] = m01
                    R_out[n, k, 0, 2] = m02
                    R_out[n, k, 1, 0] = m10
                    R_out[n, k, 1, 1] = m11
                    R_out[n, k, 1, 2] = m12
                    R_out[n, k, 2, 0] = m20
                    R_out[n, k, 2, 1] = m21
                    R_out[n, k, 2, 2] = m22
                else:
                    for i in range(3):
                        r0 = chain[k, 3 * i]
                        r1 = chain[k, 3 * i + 1]
                        r2 = chain[k, 3 * i + 2]
                        for jj in range(3):
                            R_out[n, k, i, jj] = r0 * rest[k, 0, jj] + r1 * rest[k, 1, jj] + r2 * rest[k, 2, jj]


class _FKPlan:
    """Flat per-DoF / per-segment arrays for the kernel, built once per model."""

    def __init__(self, model: BodyModel) -> None:
        D, S = model.n_dofs, model.n_segments
        self.parent = np.ascontiguousarray(model.parent_index, dtype=np.int64)
        self.dof_start = np.array([int(j.dofs[0]) if len(j.dofs) else 0 for j in model.joints], dtype=np.int64)
        self.dof_count = np.array([len(j.dofs) for j in model.joints], dtype=np.int64)
        self.kind = np.full(D, _KIND_GENERAL, dtype=np.int64)
        self.sign = np.ones(D)
        self.axis = np.ascontiguousarray(model.dof_axis, dtype=np.float64)
        for d in range(D):
            w = model.dof_axis[d]
            if not model.dof_is_rotation[d]:
                self.kind[d] = _KIND_TRANSLATION
                continue
            for i in range(3):
                e = np.zeros(3)
                e[i] = 1.0
                if np.array_equal(w, e) or np.array_equal(w, -e):
                    self.kind[d] = _KIND_X + i
                    self.sign[d] = float(w[i])
        self.offset = np.zeros((S, 3))
        for k, seg in enumerate(model.segments):
            self.offset[k] = seg.offset
        self.rest = np.ascontiguousarray(model.rest_R_WB)
        self.rest_is_eye = np.array([np.array_equal(R, np.eye(3)) for R in model.rest_R_WB], dtype=np.bool_)
        # read-only views whatever the model's arrays are (one that came read-only from a file or
        # a frozen dataclass is another numba type): one compile of the kernel for every model
        for name in ("parent", "dof_start", "dof_count", "kind", "sign", "axis", "offset", "rest", "rest_is_eye"):
            setattr(self, name, readonly_view(getattr(self, name)))


def _plan(model: BodyModel) -> _FKPlan:
    plan = model._cache.get("fk_plan")
    if plan is None:
        plan = _FKPlan(model)
        model._cache["fk_plan"] = plan
    return plan


def _check_model(model) -> BodyModel:
    if not isinstance(model, BodyModel):
        raise ValueError(f"model: expected a BodyModel, got {type(model).__name__}")
    return model


def _check_out(out, shape_R: tuple, shape_p: tuple) -> tuple[np.ndarray, np.ndarray]:
    try:
        R, p = out
    except (TypeError, ValueError):
        raise ValueError("out: expected a pair (R_WB, p_W) of arrays") from None
    for arr, shape, name in ((R, shape_R, "out[0]"), (p, shape_p, "out[1]")):
        if not (isinstance(arr, np.ndarray) and arr.dtype == np.float64 and arr.flags.c_contiguous
                and arr.flags.writeable):
            raise ValueError(f"{name}: expected a writeable C-contiguous float64 array")
        if arr.shape != shape:
            raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    return R, p


def forward_kinematics(model: BodyModel, poses, *, out=None) -> tuple[np.ndarray, np.ndarray]:
    """Segment orientations and origins for poses, numba kernel (one core).

    model: the body model; poses: (..., D) pose vectors (radians, metres).
    Returns ``R_WB`` (..., S, 3, 3), the orientation of each segment frame in ``W``, and
    ``p_W`` (..., S, 3), each segment origin (= its joint centre) in ``W``, metres.
    out: optional pair of preallocated C-contiguous float64 arrays of those shapes, filled and
    returned. Pass it in hot loops: a fresh output of N = 1000 poses is ~1.2 MB, whose page
    faults every call would pay again.
    """
    model = _check_model(model)
    x = model.check_poses(poses)
    batch = x.shape[:-1]
    X = np.ascontiguousarray(x.reshape(-1, model.n_dofs))
    N, S = X.shape[0], model.n_segments
    if out is None:
        R = np.empty(batch + (S, 3, 3))
        p = np.empty(batch + (S, 3))
    else:
        R, p = _check_out(out, batch + (S, 3, 3), batch + (S, 3))
    if N:
        pl = _plan(model)
        _fk_kernel(readonly_view(X), pl.parent, pl.dof_start, pl.dof_count, pl.kind, pl.sign, pl.axis, pl.offset,
                   pl.rest, pl.rest_is_eye, R.reshape(N, S, 3, 3), p.reshape(N, S, 3))
    return R, p


def forward_kinematics_reference(model: BodyModel, poses) -> tuple[np.ndarray, np.ndarray]:
    """Plain NumPy reference of :func:`forward_kinematics`: the literal product of exponentials.

    For every segment ``g_k(x) = exp(xi_1 th_1) ... exp(xi_n th_n) g_k(0)`` over all DoFs on its
    chain (revolute twists ``(-w x q, w)``, prismatic root twists ``(e_i, 0)``), with
    ``g_k(0) = [[R_WB_k(0), q_k], [0, 1]]``. Slow (O(S x chain) 4x4 products); for tests.
    Same shapes as :func:`forward_kinematics`.
    """
    model = _check_model(model)
    x = model.check_poses(poses)
    batch = x.shape[:-1]
    X = x.reshape(-1, model.n_dofs)
    N, S = X.shape[0], model.n_segments
    xi = np.zeros((model.n_dofs, 6))
    rot = model.dof_is_rotation
    xi[rot, :3] = -np.cross(model.dof_axis[rot], model.dof_centre[rot])
    xi[rot, 3:] = model.dof_axis[rot]
    xi[~rot, :3] = model.dof_axis[~rot]
    E = exp_twist(np.broadcast_to(xi, X.shape + (6,)), X)  # (N, D, 4, 4)
    R = np.empty((N, S, 3, 3))
    p = np.empty((N, S, 3))
    for k in range(S):
        g = np.broadcast_to(np.eye(4), (N, 4, 4)).copy()
        for d in model.chain_dofs(k):
            g = g @ E[:, d]
        g0 = np.eye(4)
        g0[:3, :3] = model.rest_R_WB[k]
        g0[:3, 3] = model.zero_centres[k]
        g = g @ g0
        R[:, k] = g[:, :3, :3]
        p[:, k] = g[:, :3, 3]
    return R.reshape(batch + (S, 3, 3)), p.reshape(batch + (S, 3))


def site_positions(model: BodyModel, poses) -> np.ndarray:
    """Positions (..., n_sites, 3) in ``W`` of the model's sites (head top, hands, toes...)."""
    model = _check_model(model)
    R, p = forward_kinematics(model, poses)
    return _sites_from_fk(model, R, p)


def _sites_from_fk(model: BodyModel, R: np.ndarray, p: np.ndarray) -> np.ndarray:
    if not model.sites:
        return np.zeros(p.shape[:-2] + (0, 3))
    seg = np.array([model.segment_index(s.segment) for s in model.sites])
    loc = np.array([s.position for s in model.sites])
    return p[..., seg, :] + np.einsum("...kij,kj->...ki", R[..., seg, :, :], loc)


def joint_positions(model: BodyModel, poses) -> np.ndarray:
    """Joint centres then sites, (..., S + n_sites, 3) in ``W``, metres, for evaluation.

    The names, in order, are ``model.joint_position_names``.
    """
    model = _check_model(model)
    R, p = forward_kinematics(model, poses)
    return np.concatenate([p, _sites_from_fk(model, R, p)], axis=-2)


def chain_product(model: BodyModel, poses, dofs) -> np.ndarray:
    """``exp(th_d1 hat(w_d1)) @ exp(th_d2 hat(w_d2)) @ ...`` over rotational DoF indices ``dofs``,
    in the order given (zero-pose world axes): (..., 3, 3). Translation DoFs are skipped, as they
    do not rotate. An empty ``dofs`` gives identities."""
    model = _check_model(model)
    x = model.check_poses(poses)
    idx = np.asarray(dofs, dtype=np.int64).reshape(-1)
    if np.any((idx < 0) | (idx >= model.n_dofs)):
        raise ValueError(f"dofs: expected indices in [0, {model.n_dofs}), got {idx.tolist()}")
    out = np.broadcast_to(np.eye(3), x.shape[:-1] + (3, 3)).copy()
    for d in idx:
        if model.dof_is_rotation[d]:
            out = out @ exp_so3(x[..., d, None] * model.dof_axis[d])
    return out


def joint_rotation(model: BodyModel, poses, joint) -> np.ndarray:
    """``R_J``: the product of exponentials over one joint's own rotational DoFs, (..., 3, 3)."""
    model = _check_model(model)
    return chain_product(model, poses, model.joint(joint).rotation_dofs)


def partial_products(model: BodyModel, poses, joint, segment) -> tuple[np.ndarray, np.ndarray]:
    """``(P, Q)`` with ``R_WB_segment(x) = P @ R_J(x) @ Q @ R_WB_segment(0)``, each (..., 3, 3).

    ``P`` is the product over the rotational DoFs before ``joint`` on the chain from the root to
    ``segment`` (equal to ``R_WB_parent(x) @ R_WB_parent(0)^T`` of the joint's parent segment),
    ``R_J = joint_rotation(model, poses, joint)``, and ``Q`` the product over the DoFs after the
    joint up to and including ``segment``'s own joint (identity when ``segment`` is the joint's
    segment). ``Q`` does not depend on the joint's own angles. Solving equation (1) of docs/design.md §4:
    ``R_J = P^T R_WB_target R_WB_segment(0)^T Q^T``.
    """
    model = _check_model(model)
    before, _, after = model.split_chain(joint, segment)
    return chain_product(model, poses, before), chain_product(model, poses, after)
