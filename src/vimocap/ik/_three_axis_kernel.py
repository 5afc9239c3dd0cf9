"""numba kernel for :func:`vimocap.ik.three_axis_ik`; inputs are validated by the caller.

The kernel inlines subproblems 2 and 1 in 2D coordinates so that each target needs
one square root, six ``atan2`` and no ``sin``/``cos``: the cosines and sines of theta1
and theta2 come straight from the same coordinates their ``atan2`` uses, and theta3
is read off the residual rotation, so a wrong-but-consistent theta1 near gimbal lock
is absorbed by theta3 instead of showing up as FK error.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from vimocap.ik.subproblems import LOCK_TOL, TANGENT_TOL

ORTHO_TOL = 1e-12


@njit(cache=True, inline="always", fastmath={"contract"})
def _rot_inv_apply(k0, k1, k2, c, s, x0, x1, x2):
    """rot(k, -theta) x for unit k with cos/sin of theta given (Rodrigues)."""
    kx = k0 * x0 + k1 * x1 + k2 * x2
    cx0 = k1 * x2 - k2 * x1
    cx1 = k2 * x0 - k0 * x2
    cx2 = k0 * x1 - k1 * x0
    t = (1.0 - c) * kx
    return (c * x0 - s * cx0 + t * k0, c * x1 - s * cx1 + t * k1, c * x2 - s * cx2 + t * k2)


#: Number of axis quantities per joint that :func:`_solve_one` reads from ``pre``.
N_PRE = 20


@njit(cache=True, inline="always")
def _axis_pre(w10, w11, w12, w20, w21, w22, w30, w31, w32):
    """Axis-only quantities of one joint from unit axes w1, w2, w3 (scalars); an N_PRE-tuple.

    Compiled without FMA contraction in every caller, so the shared-axes and per-target
    kernels get the same bits for the same axes.
    """
    c12 = w10 * w20 + w11 * w21 + w12 * w22
    n0 = w11 * w22 - w12 * w21
    n1 = w12 * w20 - w10 * w22
    n2 = w10 * w21 - w11 * w20
    s12 = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    n0 /= s12
    n1 /= s12
    n2 /= s12
    u0 = (w10 - c12 * w20) / s12
    u1 = (w11 - c12 * w21) / s12
    u2 = (w12 - c12 * w22) / s12
    # m = w2 x u = -n: the (u, m) plane turns counter-clockwise about w2
    v0 = (w20 - c12 * w10) / s12
    v1 = (w21 - c12 * w11) / s12
    v2 = (w22 - c12 * w12) / s12
    pz = w20 * w30 + w21 * w31 + w22 * w32
    pu = w30 * u0 + w31 * u1 + w32 * u2
    pm = -(w30 * n0 + w31 * n1 + w32 * n2)
    r = math.sqrt(pu * pu + pm * pm)
    # basis (e, f) of the plane orthogonal to w3, f = w3 x e, for theta3
    e0 = w20 - pz * w30
    e1 = w21 - pz * w31
    e2 = w22 - pz * w32
    ne = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    e0 /= ne
    e1 /= ne
    e2 /= ne
    f0 = w31 * e2 - w32 * e1
    f1 = w32 * e0 - w30 * e2
    f2 = w30 * e1 - w31 * e0
    return (c12, s12, n0, n1, n2, v0, v1, v2, pz, pu, pm, r, e0, e1, e2, f0, f1, f2, 1.0 / s12, 1.0 / (r * r))


@njit(cache=True)
def _precompute(w, pre):
    """Axis-only quantities of one joint; w (3, 3) rows w1, w2, w3 (unit); pre (N_PRE,)."""
    vals = _axis_pre(w[0, 0], w[0, 1], w[0, 2], w[1, 0], w[1, 1], w[1, 2], w[2, 0], w[2, 1], w[2, 2])
    for i in range(N_PRE):
        pre[i] = vals[i]


@njit(cache=True, inline="always", fastmath={"contract"})
def _solve_one(w, pre, R, Y, X, ang, i, do_atan2):
    """Solve target R (3, 3) with unit axes w (3, 3) and their quantities pre (N_PRE,) from
    :func:`_precompute`; return (count, is_ls). Outputs as :func:`_solve_core`."""
    axes = (w[0, 0], w[0, 1], w[0, 2], w[1, 0], w[1, 1], w[1, 2], w[2, 0], w[2, 1], w[2, 2])
    q = (pre[0], pre[1], pre[2], pre[3], pre[4], pre[5], pre[6], pre[7], pre[8], pre[9], pre[10], pre[11],
         pre[12], pre[13], pre[14], pre[15], pre[16], pre[17], pre[18], pre[19])
    return _solve_core(axes, q, R, Y, X, ang, i, do_atan2)


@njit(cache=True, inline="always", fastmath={"contract"})
def _solve_core(axes, q, R, Y, X, ang, i, do_atan2):
    """Solve target R (3, 3) given the unit axes (9-tuple: w1, w2, w3) and the quantities of
    :func:`_axis_pre` (N_PRE-tuple) as scalars; return (count, is_ls). Tuples rather than 29
    arguments: CPython compiles a call of more than 30 arguments to CALL_FUNCTION_EX, which
    numba cannot inline.

    With ``do_atan2`` the angles go to ang[i] (2, 3); otherwise the ``atan2`` arguments go to
    Y[i], X[i] (2, 3) for one vectorised ``numpy.arctan2`` (SIMD) over the whole batch,
    which is several times faster than scalar libm calls.
    """
    w10, w11, w12, w20, w21, w22, w30, w31, w32 = axes
    c12, s12, n0, n1, n2, v0, v1, v2, pz, pu, pm, r, e0, e1, e2, f0, f1, f2, inv_s12, inv_r2 = q
    # q = R w3 and R e
    q0 = R[0, 0] * w30 + R[0, 1] * w31 + R[0, 2] * w32
    q1 = R[1, 0] * w30 + R[1, 1] * w31 + R[1, 2] * w32
    q2 = R[2, 0] * w30 + R[2, 1] * w31 + R[2, 2] * w32
    re0 = R[0, 0] * e0 + R[0, 1] * e1 + R[0, 2] * e2
    re1 = R[1, 0] * e0 + R[1, 1] * e1 + R[1, 2] * e2
    re2 = R[2, 0] * e0 + R[2, 1] * e1 + R[2, 2] * e2
    a = ((w10 * q0 + w11 * q1 + w12 * q2) - c12 * pz) * inv_s12
    qv = q0 * v0 + q1 * v1 + q2 * v2
    qn = q0 * n0 + q1 * n1 + q2 * n2
    aa = abs(a)
    qq = qv * qv + qn * qn
    cv = pz * s12 - a * c12
    # h^2 = r^2 - a^2 (circle of p) = |q'|^2 - cv^2 (circle of q). Near gimbal lock q
    # approaches the w1 axis and only the second form keeps the tiny radius |q'| exact
    # (there both terms are tiny, so the unfactored difference loses nothing).
    if qq < r * r:
        disc = qq - cv * cv
    else:
        disc = (r - aa) * (r + aa)
    is_ls = False
    if disc >= -TANGENT_TOL:
        h = math.sqrt(disc) if disc > 0.0 else 0.0
        # Closer than LOCK_TOL the two branches are one member of the gimbal-lock family.
        count = 2 if h > LOCK_TOL else 1
        # c lies on both circles: |c_perp| = r about w2 and |c'| = |q'| about w1, so the
        # cosines and sines need no square roots.
        inv2 = inv_r2
        inv1 = 1.0 / qq if qq > 1e-300 else 0.0
    else:
        # circles apart: closest points, refined later by the caller's LS step
        a = r if a > 0 else -r
        h = 0.0
        count = 1
        is_ls = True
        cv = pz * s12 - a * c12
        inv2 = inv_r2
        den1 = math.sqrt((cv * cv) * qq)
        inv1 = 1.0 / den1 if den1 > 1e-300 else 0.0
    for j in range(count):
        cm = h if j == 0 else -h
        # theta2: p_perp (pu, pm) -> c_perp (a, cm) about w2
        s2n = pu * cm - pm * a
        c2n = pu * a + pm * cm
        c2 = c2n * inv2
        s2 = s2n * inv2
        # theta1: c' (cv, cn) -> q' (qv, qn) about w1, in the (v, n) plane
        cn = -cm
        s1n = cv * qn - cn * qv
        c1n = cv * qv + cn * qn
        if inv1 > 0.0:
            c1 = c1n * inv1
            s1 = s1n * inv1
        else:
            # q on the w1 axis (gimbal lock): theta1 = atan2(0, 0) = 0, theta3 takes it all
            c1 = 1.0
            s1 = 0.0
            s1n = 0.0
            c1n = 1.0
        # theta3 from the residual rotation E2^T E1^T R acting on e (orthogonal to w3)
        x0, x1, x2 = _rot_inv_apply(w10, w11, w12, c1, s1, re0, re1, re2)
        x0, x1, x2 = _rot_inv_apply(w20, w21, w22, c2, s2, x0, x1, x2)
        s3n = f0 * x0 + f1 * x1 + f2 * x2
        c3n = e0 * x0 + e1 * x1 + e2 * x2
        if do_atan2:
            ang[i, j, 0] = math.atan2(s1n, c1n)
            ang[i, j, 1] = math.atan2(s2n, c2n)
            ang[i, j, 2] = math.atan2(s3n, c3n)
        else:
            Y[i, j, 0] = s1n
            X[i, j, 0] = c1n
            Y[i, j, 1] = s2n
            X[i, j, 1] = c2n
            Y[i, j, 2] = s3n
            X[i, j, 2] = c3n
    if count == 1:
        for k in range(3):
            if do_atan2:
                ang[i, 1, k] = np.nan
            else:
                Y[i, 1, k] = np.nan
                X[i, 1, k] = np.nan
    return count, is_ls


@njit(cache=True, inline="always")
def _target_status(R):
    """0: a rotation; 1: not orthonormal within ORTHO_TOL (project first); 2: det <= 0; 3: NaN or inf."""
    total = 0.0
    for a in range(3):
        for b in range(3):
            total += R[a, b]
    if not math.isfinite(total):
        return 3
    det = (
        R[0, 0] * (R[1, 1] * R[2, 2] - R[1, 2] * R[2, 1])
        - R[0, 1] * (R[1, 0] * R[2, 2] - R[1, 2] * R[2, 0])
        + R[0, 2] * (R[1, 0] * R[2, 1] - R[1, 1] * R[2, 0])
    )
    if not det > 0.0:
        return 2
    worst = 0.0
    for a in range(3):
        for b in range(a, 3):
            d = R[0, a] * R[0, b] + R[1, a] * R[1, b] + R[2, a] * R[2, b]
            if a == b:
                d -= 1.0
            if abs(d) > worst:
                worst = abs(d)
    return 1 if worst > ORTHO_TOL else 0


@njit(cache=True, inline="always", fastmath={"contract"})
def _batch_loop(W, R, Y, X, ang, count, is_ls, status, do_atan2):
    n = R.shape[0]
    pre = np.empty(32)
    # Two loops rather than a per-target branch keep the shared-axes body free of
    # array-view selection.
    if W.shape[0] == 1:
        w = W[0]
        _precompute(w, pre)
        for i in range(n):
            Ri = R[i]
            status[i] = _target_status(Ri)
            c, ls = _solve_one(w, pre, Ri, Y, X, ang, i, do_atan2)
            count[i] = c
            is_ls[i] = ls
    else:
        for i in range(n):
            wi = W[i]
            _precompute(wi, pre)
            Ri = R[i]
            status[i] = _target_status(Ri)
            c, ls = _solve_one(wi, pre, Ri, Y, X, ang, i, do_atan2)
            count[i] = c
            is_ls[i] = ls


@njit(cache=True, fastmath={"contract"})
def three_axis_kernel_yx(W, R, Y, X, count, is_ls, status):
    """W (M, 3, 3) with M == 1 (shared axes) or M == N; R (N, 3, 3).

    Outputs: Y, X (N, 2, 3) the atan2 arguments of the angles (NaN past count), count (N,),
    is_ls (N,), status (N,) as :func:`_target_status`. Targets with status != 0 are still
    solved so the loop has no early exit; the caller projects or raises. The ``do_atan2``
    flag is a literal in each kernel, so numba compiles each loop without the other branch; as a
    runtime argument the branch stays inside the loop, which is markedly slower.
    """
    _batch_loop(W, R, Y, X, Y, count, is_ls, status, False)


@njit(cache=True)
def three_axis_kernel_ang(W, R, ang, count, is_ls, status):
    """As :func:`three_axis_kernel_yx` but writes the angles ang (N, 2, 3) with scalar atan2."""
    _batch_loop(W, R, ang, ang, ang, count, is_ls, status, True)


#: Targets whose axis quantities are computed ahead of their solves, in one SIMD loop; small
#: enough that the scratch (N_SCRATCH * BLOCK doubles) stays in L1 until the solves read it
#: (docs/benchmarks.md has the block sizes tried).
BLOCK = 64
#: Rows of the scratch: 9 unit-axis components, the N_PRE quantities, the bad-axes flag.
N_SCRATCH = 9 + N_PRE + 1
#: Margin of the in-kernel axis checks over the boundary's thresholds: they flag a little
#: more than :func:`vimocap.ik.three_axis._validate` rejects, and the caller hands every
#: flagged batch to that NumPy validation, which decides (and words the error) exactly.
_FLAG_MARGIN = 1.0 + 1e-6


@njit(cache=True, inline="always")
def _unit(x0, x1, x2):
    """x / |x| as NumPy's ``x / np.linalg.norm(x, axis=-1)`` computes it (same sum order,
    no FMA, a true division), and |x|^2."""
    nn2 = x0 * x0 + x1 * x1 + x2 * x2
    nn = math.sqrt(nn2)
    return x0 / nn, x1 / nn, x2 / nn, nn2


@njit(cache=True, error_model="numpy")
def _precompute_block(w1, w2, w3, zero_tol2, parallel_tol2, S):
    """Normalise and check the raw axes of m targets and fill their axis quantities.

    w1, w2, w3: (3m,) flat raw axes (any length, not yet checked; target b at [3b:3b+3]),
    m <= BLOCK. S: (N_SCRATCH * BLOCK,) scratch, row k of target b at ``S[k * BLOCK + b]``:
    rows 0-8 the unit axes w1, w2, w3, rows 9.. the quantities of :func:`_axis_pre`, the
    last row 1.0 where an axis is zero-length or not finite or w1 ~ w2 or w2 ~ w3 (within
    _FLAG_MARGIN of the thresholds, given squared), else 0.0; flagged targets hold garbage.

    Written for LLVM's loop vectoriser (each step is one SIMD op over several targets, which
    hides the latency of the chained square roots and divisions): flat inputs give the loads
    a compile-time stride (with run-time strides LLVM versions the loop on a unit stride and
    runs the scalar copy), one flat scratch array keeps the run-time alias checks few, and the
    body is branch-free (the NumPy error model: a zero divisor gives inf or NaN, not an
    exception). No FMA contraction: see :func:`_axis_pre`.
    """
    m = w1.shape[0] // 3
    for b in range(m):
        a10, a11, a12, m1 = _unit(w1[3 * b], w1[3 * b + 1], w1[3 * b + 2])
        a20, a21, a22, m2 = _unit(w2[3 * b], w2[3 * b + 1], w2[3 * b + 2])
        a30, a31, a32, m3 = _unit(w3[3 * b], w3[3 * b + 1], w3[3 * b + 2])
        # |w2 x w3|^2 (|w1 x w2| is s12 below); NaN and inf fail the comparisons
        d0 = a21 * a32 - a22 * a31
        d1 = a22 * a30 - a20 * a32
        d2 = a20 * a31 - a21 * a30
        s23 = d0 * d0 + d1 * d1 + d2 * d2
        v = _axis_pre(a10, a11, a12, a20, a21, a22, a30, a31, a32)
        ok = (
            (m1 > zero_tol2) & (m1 < math.inf) & (m2 > zero_tol2) & (m2 < math.inf) & (m3 > zero_tol2)
            & (m3 < math.inf) & (v[1] * v[1] >= parallel_tol2) & (s23 >= parallel_tol2)
        )
        # written out: a loop over the tuple would index it with a switch, which blocks SIMD
        S[b] = a10
        S[BLOCK + b] = a11
        S[2 * BLOCK + b] = a12
        S[3 * BLOCK + b] = a20
        S[4 * BLOCK + b] = a21
        S[5 * BLOCK + b] = a22
        S[6 * BLOCK + b] = a30
        S[7 * BLOCK + b] = a31
        S[8 * BLOCK + b] = a32
        S[9 * BLOCK + b] = v[0]
        S[10 * BLOCK + b] = v[1]
        S[11 * BLOCK + b] = v[2]
        S[12 * BLOCK + b] = v[3]
        S[13 * BLOCK + b] = v[4]
        S[14 * BLOCK + b] = v[5]
        S[15 * BLOCK + b] = v[6]
        S[16 * BLOCK + b] = v[7]
        S[17 * BLOCK + b] = v[8]
        S[18 * BLOCK + b] = v[9]
        S[19 * BLOCK + b] = v[10]
        S[20 * BLOCK + b] = v[11]
        S[21 * BLOCK + b] = v[12]
        S[22 * BLOCK + b] = v[13]
        S[23 * BLOCK + b] = v[14]
        S[24 * BLOCK + b] = v[15]
        S[25 * BLOCK + b] = v[16]
        S[26 * BLOCK + b] = v[17]
        S[27 * BLOCK + b] = v[18]
        S[28 * BLOCK + b] = v[19]
        S[29 * BLOCK + b] = 0.0 if ok else 1.0


@njit(cache=True, inline="always", fastmath={"contract"})
def _per_target_loop(w1, w2, w3, R, Y, X, ang, count, is_ls, status, zero_tol2, parallel_tol2, do_atan2):
    n = R.shape[0]
    f1 = w1.reshape(3 * n)
    f2 = w2.reshape(3 * n)
    f3 = w3.reshape(3 * n)
    S = np.empty(N_SCRATCH * BLOCK)
    for start in range(0, n, BLOCK):
        stop = min(start + BLOCK, n)
        _precompute_block(f1[3 * start:3 * stop], f2[3 * start:3 * stop], f3[3 * start:3 * stop], zero_tol2,
                          parallel_tol2, S)
        for i in range(start, stop):
            b = i - start
            Ri = R[i]
            st = _target_status(Ri)
            status[i] = 4 if S[29 * BLOCK + b] != 0.0 else st
            axes = (S[b], S[BLOCK + b], S[2 * BLOCK + b], S[3 * BLOCK + b], S[4 * BLOCK + b], S[5 * BLOCK + b],
                    S[6 * BLOCK + b], S[7 * BLOCK + b], S[8 * BLOCK + b])
            q = (S[9 * BLOCK + b], S[10 * BLOCK + b], S[11 * BLOCK + b], S[12 * BLOCK + b], S[13 * BLOCK + b],
                 S[14 * BLOCK + b], S[15 * BLOCK + b], S[16 * BLOCK + b], S[17 * BLOCK + b], S[18 * BLOCK + b],
                 S[19 * BLOCK + b], S[20 * BLOCK + b], S[21 * BLOCK + b], S[22 * BLOCK + b], S[23 * BLOCK + b],
                 S[24 * BLOCK + b], S[25 * BLOCK + b], S[26 * BLOCK + b], S[27 * BLOCK + b], S[28 * BLOCK + b])
            c, ls = _solve_core(axes, q, Ri, Y, X, ang, i, do_atan2)
            count[i] = c
            is_ls[i] = ls


@njit(cache=True, fastmath={"contract"})
def three_axis_axes_kernel_yx(w1, w2, w3, R, Y, X, count, is_ls, status, zero_tol2, parallel_tol2):
    """Per-target axes, checked and normalised here: w1, w2, w3 (N, 3) raw axes; R (N, 3, 3).

    Outputs as :func:`three_axis_kernel_yx`, and status 4 where a target's axes fail the
    checks of :func:`_precompute_block` (its other outputs are then meaningless). Each target
    goes through the same operations as in :func:`three_axis_kernel_yx` with its axes
    normalised by NumPy and shared (the unit axes and axis quantities come out bit for bit
    the same); LLVM may fuse different multiply-adds in the two solve loops, so the angles
    can differ by rounding, which moves the split of th1 and th3 near gimbal lock.
    """
    _per_target_loop(w1, w2, w3, R, Y, X, Y, count, is_ls, status, zero_tol2, parallel_tol2, False)


@njit(cache=True)
def three_axis_axes_kernel_ang(w1, w2, w3, R, ang, count, is_ls, status, zero_tol2, parallel_tol2):
    """As :func:`three_axis_axes_kernel_yx` but writes the angles ang (N, 2, 3) with scalar atan2."""
    _per_target_loop(w1, w2, w3, R, ang, ang, ang, count, is_ls, status, zero_tol2, parallel_tol2, True)


# --- least-squares refinement (rare path: non-orthogonal axes, unreachable target) ---------


@njit(cache=True)
def _rodrigues(k, th, out):
    c = math.cos(th)
    s = math.sin(th)
    t = 1.0 - c
    x, y, z = k[0], k[1], k[2]
    out[0, 0] = c + t * x * x
    out[0, 1] = t * x * y - s * z
    out[0, 2] = t * x * z + s * y
    out[1, 0] = t * x * y + s * z
    out[1, 1] = c + t * y * y
    out[1, 2] = t * y * z - s * x
    out[2, 0] = t * x * z - s * y
    out[2, 1] = t * y * z + s * x
    out[2, 2] = c + t * z * z


@njit(cache=True)
def _objective(W, Rt, th, E1, E2, E3, out_axes):
    """Return -trace(Rt^T R(th)) (monotone in the geodesic error) and the world axes."""
    _rodrigues(W[0], th[0], E1)
    _rodrigues(W[1], th[1], E2)
    _rodrigues(W[2], th[2], E3)
    E12 = E1 @ E2
    Rth = E12 @ E3
    out_axes[0] = W[0]
    out_axes[1] = E1 @ W[1]
    out_axes[2] = E12 @ W[2]
    return -np.sum(Rt * Rth), Rth


@njit(cache=True)
def _hat(a):
    out = np.zeros((3, 3))
    out[0, 1] = -a[2]
    out[0, 2] = a[1]
    out[1, 0] = a[2]
    out[1, 2] = -a[0]
    out[2, 0] = -a[1]
    out[2, 1] = a[0]
    return out


@njit(cache=True)
def ls_refine_kernel(W, R, ang, idx, max_iter):
    """Damped Newton on F(th) = -trace(R^T R(th)) for the targets in idx (solution slot 0).

    F is monotone in the geodesic angle between R and R(th), so its minima are the
    least-squares solutions in the rotation metric; the SP2 closest-point guess is the start.
    """
    E1 = np.empty((3, 3))
    E2 = np.empty((3, 3))
    E3 = np.empty((3, 3))
    axes = np.empty((3, 3))
    axes_new = np.empty((3, 3))
    th = np.empty(3)
    cand = np.empty(3)
    g = np.empty(3)
    H = np.empty((3, 3))
    shared = W.shape[0] == 1
    for t in range(idx.shape[0]):
        i = idx[t]
        Wi = W[0] if shared else W[i]
        Ri = R[i]
        for k in range(3):
            th[k] = ang[i, 0, k]
        f, Rth = _objective(Wi, Ri, th, E1, E2, E3, axes)
        for _ in range(max_iter):
            Q = Rth @ Ri.T
            hats = (_hat(axes[0]), _hat(axes[1]), _hat(axes[2]))
            for a in range(3):
                g[a] = -np.trace(hats[a] @ Q)
                for b in range(a, 3):
                    H[a, b] = -np.trace(hats[a] @ hats[b] @ Q)
                    H[b, a] = H[a, b]
            gn = math.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
            if gn < 1e-15:
                break
            # Levenberg damping until the model is convex, then a backtracking line search.
            mu = 0.0
            step = np.zeros(3)
            for _k in range(60):
                A = H + mu * np.eye(3)
                ok = A[0, 0] > 0 and (A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]) > 0 and np.linalg.det(A) > 0
                if ok:
                    step = -np.linalg.solve(A, g)
                    break
                mu = max(2.0 * mu, 1e-6 * (1.0 + gn))
            alpha = 1.0
            improved = False
            for _k in range(40):
                for c in range(3):
                    cand[c] = th[c] + alpha * step[c]
                fc, Rc = _objective(Wi, Ri, cand, E1, E2, E3, axes_new)
                if fc < f:
                    improved = True
                    break
                alpha *= 0.5
            if not improved:
                break
            smax = 0.0
            for c in range(3):
                if abs(alpha * step[c]) > smax:
                    smax = abs(alpha * step[c])
                th[c] = cand[c]
            f = fc
            Rth = Rc
            axes[:, :] = axes_new
            if smax < 1e-16:
                break
        for k in range(3):
            ang[i, 0, k] = math.atan2(math.sin(th[k]), math.cos(th[k]))


@njit(cache=True, inline="always")
def _load_axis(w, W, a):
    nn = 0.0
    for k in range(3):
        if not math.isfinite(w[k]):
            return False
        nn += w[k] * w[k]
    nn = math.sqrt(nn)
    if nn <= 1e-12:
        return False
    for k in range(3):
        W[0, a, k] = w[k] / nn
    return True


def _single_into(w1, w2, w3, R, ang):
    """One target, with the boundary checks done here so a single call stays cheap.

    Writes the solutions into ``ang`` (2, 3) and returns ``count | is_ls << 2``, or -1 for
    invalid input (the caller reruns the general path, which raises the descriptive
    ValueError). An int return and a caller-owned output keep the call free of boxing.
    """
    for i in range(2):
        for j in range(3):
            ang[i, j] = np.nan
    if w1.shape[0] != 3 or w2.shape[0] != 3 or w3.shape[0] != 3 or R.shape[0] != 3 or R.shape[1] != 3:
        return -1
    # one heap allocation for all scratch (each allocation is a sizeable share of a single-target call)
    buf = np.empty(50)
    W = buf[:9].reshape((1, 3, 3))
    Rt = buf[9:18].reshape((1, 3, 3))
    pre = buf[18:]
    if not (_load_axis(w1, W, 0) and _load_axis(w2, W, 1) and _load_axis(w3, W, 2)):
        return -1
    for a in range(2):
        x = W[0, a]
        y = W[0, a + 1]
        c0 = x[1] * y[2] - x[2] * y[1]
        c1 = x[2] * y[0] - x[0] * y[2]
        c2 = x[0] * y[1] - x[1] * y[0]
        if math.sqrt(c0 * c0 + c1 * c1 + c2 * c2) < 1e-9:
            return -1
    for a in range(3):
        for b in range(3):
            if not math.isfinite(R[a, b]):
                return -1
            Rt[0, a, b] = R[a, b]
    st = _target_status(Rt[0])
    if st >= 2:
        return -1
    if st == 1:
        U, _, Vt = np.linalg.svd(Rt[0])
        P = U @ Vt
        Rt[0] = P
    _precompute(W[0], pre)
    out = ang.reshape((1, 2, 3))
    count, is_ls = _solve_one(W[0], pre, Rt[0], out, out, out, 0, True)
    if is_ls:
        ls_refine_kernel(W, Rt, out, np.zeros(1, dtype=np.int64), 50)
    return count | (4 if is_ls else 0)


#: float64 signatures only (C-contiguous and any layout): other types raise TypeError in the
#: dispatcher, cheaply, and the caller takes the general path that converts them.
_SINGLE_SIGS = [
    "int64(float64[::1], float64[::1], float64[::1], float64[:, ::1], float64[:, ::1])",
    "int64(float64[:], float64[:], float64[:], float64[:, :], float64[:, ::1])",
]
_single_dispatcher = None


def single_into():
    """The compiled single-target kernel (compiled, or loaded from the cache, on first use)."""
    global _single_dispatcher
    if _single_dispatcher is None:
        _single_dispatcher = njit(_SINGLE_SIGS, cache=True)(_single_into)
    return _single_dispatcher
