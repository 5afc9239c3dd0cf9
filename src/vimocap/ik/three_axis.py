"""Closed-form inverse kinematics of a 3-DoF joint (docs/design.md §4).

Solves ``exp(th1 hat(w1)) exp(th2 hat(w2)) exp(th3 hat(w3)) = R`` for all solutions
with Paden-Kahan subproblems 2 and 1: ``p = w3`` lies on the third axis, so
``rot(w1, th1) rot(w2, th2) p = R p``; subproblem 2 gives ``th1, th2`` and the last angle
is read off the residual ``exp(th3 hat(w3)) = exp(th2 hat(w2))^T exp(th1 hat(w1))^T R``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from vimocap._validate import broadcast_batch, check_matrices, check_unit_axes, check_vectors, readonly_view
from vimocap.geometry.rotations import project_to_so3
from vimocap.ik import _three_axis_kernel as _k
from vimocap.ik.subproblems import LOCK_TOL, PARALLEL_TOL, TANGENT_TOL, _sp1, _sp2_disc

__all__ = ["ThreeAxisIKResult", "three_axis_ik", "three_axis_ik_reference", "three_axis_fk"]

#: Newton iterations of the least-squares refinement (it converges in a handful).
LS_MAX_ITER = 50
#: From this batch size on, angles come from one vectorised numpy.arctan2 (SIMD) pass.
VECTOR_ATAN2_MIN = 64
#: check_unit_axes' zero-length threshold, which the per-target kernel mirrors.
_ZERO_TOL = 1e-12
#: Squared thresholds of the per-target kernel's axis checks (widened by its flag margin).
_ZERO_TOL2 = (_ZERO_TOL * _k._FLAG_MARGIN) ** 2
_PARALLEL_TOL2 = (PARALLEL_TOL * _k._FLAG_MARGIN) ** 2


class ThreeAxisIKResult(NamedTuple):
    """Solutions of a 3-DoF joint.

    angles: (..., 2, 3) radians in (-pi, pi]; row ``j`` is ``(th1, th2, th3)`` of solution
    ``j``; rows past ``count`` are NaN. count: (...) int, 1 or 2. is_ls: (...) bool, set where
    no exact solution exists and row 0 is the least-squares one (closest in the geodesic angle).
    """

    angles: np.ndarray
    count: np.ndarray | int  # type: ignore[assignment]  # shadows tuple.count; the name is public API
    is_ls: np.ndarray | bool  # plain int and bool for a single target


def _validate(w1, w2, w3, R, *, finite_R: bool = True):
    """Check inputs at their own shapes (cheap for shared axes); return arrays and batch shape.

    With ``finite_R=False`` the finiteness of R is left to the kernel (its status 3), which
    saves a full pass over large batches.
    """
    w1 = check_unit_axes(w1, "w1")
    w2 = check_unit_axes(w2, "w2")
    w3 = check_unit_axes(w3, "w3")
    R = check_matrices(R, "R", finite=finite_R)
    for (a, b), name in (((w1, w2), "w1, w2"), ((w2, w3), "w2, w3")):
        s = np.linalg.norm(np.cross(a, b), axis=-1)
        if np.any(s < PARALLEL_TOL):
            raise ValueError(
                f"{name}: axes are parallel (|a x b| < {PARALLEL_TOL:g}); three_axis_ik needs w1 not parallel "
                "to w2 and w2 not parallel to w3"
            )
    try:
        axes_batch = np.broadcast_shapes(w1.shape[:-1], w2.shape[:-1], w3.shape[:-1])
        batch = np.broadcast_shapes(axes_batch, R.shape[:-2])
    except ValueError:
        raise ValueError(
            f"batch dimensions do not broadcast: w1 {w1.shape}, w2 {w2.shape}, w3 {w3.shape}, R {R.shape}"
        ) from None
    return w1, w2, w3, R, axes_batch, batch


def _raise_reflection(status, batch):
    bad = np.unravel_index(int(np.flatnonzero(status == 2)[0]), batch) if batch else ()
    raise ValueError(
        f"R: target at batch index {tuple(int(i) for i in bad)} has det <= 0 (a reflection or singular), "
        "not a rotation"
    )


def three_axis_fk(w1, w2, w3, angles) -> np.ndarray:
    """``exp(th1 hat(w1)) exp(th2 hat(w2)) exp(th3 hat(w3))`` for angles (..., 3) -> (..., 3, 3)."""
    from vimocap.geometry.rotations import axis_angle_to_matrix

    angles = np.asarray(angles, dtype=np.float64)
    return (
        axis_angle_to_matrix(w1, angles[..., 0])
        @ axis_angle_to_matrix(w2, angles[..., 1])
        @ axis_angle_to_matrix(w3, angles[..., 2])
    )


def _run(ang_kernel, yx_kernel, inputs: tuple, Rf, extra: tuple = ()):
    """One kernel pass over targets Rf (N, 3, 3): ``ang_kernel`` (angles written directly) below
    VECTOR_ATAN2_MIN targets, else ``yx_kernel`` and one vectorised arctan2;
    ``(angles (N, 2, 3), count, is_ls, status)``. inputs: the axes arguments before Rf; extra:
    the kernel's arguments after its outputs."""
    n = Rf.shape[0]
    inputs, Rf = tuple(readonly_view(a) for a in inputs), readonly_view(Rf)  # one compile, whoever calls
    count = np.empty(n, dtype=np.int64)
    is_ls = np.empty(n, dtype=np.bool_)
    status = np.empty(n, dtype=np.int8)
    if n < VECTOR_ATAN2_MIN:
        ang = np.empty((n, 2, 3))
        ang_kernel(*inputs, Rf, ang, count, is_ls, status, *extra)
    else:
        Y = np.empty((n, 2, 3))
        X = np.empty((n, 2, 3))
        yx_kernel(*inputs, Rf, Y, X, count, is_ls, status, *extra)
        ang = np.arctan2(Y, X, out=Y)
    return ang, count, is_ls, status


def _run_kernel(Wf, Rf):
    return _run(_k.three_axis_kernel_ang, _k.three_axis_kernel_yx, (Wf,), Rf)


def _solve_projected(run, Rf):
    """``run(rows, R)`` (rows None: every target) over Rf, then again, for the targets the kernel
    found not orthonormal (status 1), on their nearest rotations. ``(angles, count, is_ls, bad, Rf)``:
    bad None, or the status array where some target has status >= 2 (the caller raises); Rf with
    the projected targets in place."""
    ang, count, is_ls, status = run(None, Rf)
    if status.any():
        if (status >= 2).any():
            return ang, count, is_ls, status, Rf
        idx = np.flatnonzero(status == 1)
        Rf = Rf.copy()
        Rf[idx] = project_to_so3(Rf[idx])
        ang[idx], count[idx], is_ls[idx], _ = run(idx, np.ascontiguousarray(Rf[idx]))
    return ang, count, is_ls, None, Rf


_new_tuple = tuple.__new__
_ndarray = np.ndarray
_empty = np.empty
_SHAPE_23 = (2, 3)
_single = None


def three_axis_ik(w1, w2, w3, R) -> ThreeAxisIKResult:
    """All solutions ``(th1, th2, th3)`` of ``exp(th1 w1^) exp(th2 w2^) exp(th3 w3^) = R``.

    w1, w2, w3: (..., 3) joint axes through a common centre (normalised here; zero
    length raises), w1 not parallel to w2 and w2 not parallel to w3, orthogonal or not
    (w1 = w3 is allowed: proper Euler axes). R: (..., 3, 3) target rotation; all inputs
    broadcast. Targets that are not orthonormal within 1e-12 (noisy IMU orientations)
    are replaced by their nearest rotation first; a target with det <= 0 raises.

    Returns :class:`ThreeAxisIKResult` ``(angles (..., 2, 3), count (...), is_ls (...))``:
    two solutions in general, one at gimbal lock (a representative of the family:
    only th1 + th3 is determined there), and for some non-orthogonal axes none, in which
    case row 0 holds the least-squares solution (minimum geodesic angle to R) and
    ``is_ls`` is set. The FK error of exact solutions is at rounding level (< 1e-12),
    also within 1e-12 of gimbal lock.

    Convention: rotations compose left to right from the parent side: w1 is the axis
    nearest the root and the axes are given at the zero pose in the frame of ``R``.
    """
    if type(R) is _ndarray and R.ndim == 2:
        # one target: float64 arrays go straight to numba, which checks them; anything else
        # (TypeError: no float64 signature) or invalid (-1) takes the general path below
        global _single
        if _single is None:
            _single = _k.single_into()
        ang = _empty(_SHAPE_23)
        try:
            code = _single(w1, w2, w3, R, ang)
        except TypeError:
            code = -1
        if code >= 0:
            # tuple.__new__ skips the named tuple's Python-level __new__ (a third of the call)
            return _new_tuple(ThreeAxisIKResult, (ang, code & 3, code > 3))
    checked = _shapes_checked(w1, w2, w3, R)
    if checked is None:
        return _three_axis_ik_stacked(w1, w2, w3, R)  # raises the boundary's error
    a1, a2, a3, Rc, axes_batch, batch = checked
    if int(np.prod(axes_batch)) != 1:
        out = _three_axis_ik_per_target(a1, a2, a3, Rc, batch)
        if out is not None:
            return out
    return _three_axis_ik_stacked(a1, a2, a3, Rc)


def _shapes_checked(w1, w2, w3, R):
    """float64 conversion and shape checks only: ``(w1, w2, w3, R, axes_batch, batch)``, or
    None where they fail, and then :func:`_validate` raises the boundary's errors in their
    usual order. Finiteness, zero length and parallel axes are checked later: by
    :func:`_validate` for one joint, by the kernel for per-target axes.
    """
    try:
        a1 = check_vectors(w1, "w1", finite=False)
        a2 = check_vectors(w2, "w2", finite=False)
        a3 = check_vectors(w3, "w3", finite=False)
        Rc = check_matrices(R, "R", finite=False)
        axes_batch = np.broadcast_shapes(a1.shape[:-1], a2.shape[:-1], a3.shape[:-1])
        batch = np.broadcast_shapes(axes_batch, Rc.shape[:-2])
    except ValueError:
        return None
    return a1, a2, a3, Rc, axes_batch, batch


def _flat_axes(a, batch, n):
    """(..., 3) axes as (n, 3) C-contiguous: a view where they already have the batch shape."""
    if a.shape[:-1] != batch:
        a = np.broadcast_to(a, batch + (3,))
    return np.ascontiguousarray(a.reshape(n, 3))


def _three_axis_ik_per_target(a1, a2, a3, Rc, batch):
    """Per-target axes a1, a2, a3 (..., 3) and targets Rc (..., 3, 3), float64 of checked
    shapes: the kernel checks and normalises the raw axes in its own pass (no (N, 3, 3)
    stack, no NumPy passes over the axes). Returns None where the kernel flags an axis that
    :func:`_validate` then accepts (a margin case), for the stacked path."""
    n = int(np.prod(batch))
    f1, f2, f3 = (_flat_axes(a, batch, n) for a in (a1, a2, a3))
    Rf = np.ascontiguousarray(np.broadcast_to(Rc, batch + (3, 3)).reshape(n, 3, 3))
    ang, count, is_ls, bad = _solve_per_target(f1, f2, f3, Rf)
    if bad is not None:
        if (bad == 4).any():
            _validate(a1, a2, a3, Rc, finite_R=False)  # raises the boundary's error for the axes
            return None
        if (bad == 3).any():
            check_matrices(Rc, "R")  # raises, naming the first NaN or inf
        _raise_reflection(bad, batch)
    return ThreeAxisIKResult(ang.reshape(batch + (2, 3)), count.reshape(batch), is_ls.reshape(batch))


def _three_axis_ik_stacked(w1, w2, w3, R) -> ThreeAxisIKResult:
    """The general path: NumPy validation, then one (1 or N, 3, 3) array of unit axes."""
    w1, w2, w3, R, axes_batch, batch = _validate(w1, w2, w3, R, finite_R=False)
    n = int(np.prod(batch)) if batch else 1
    W = np.stack(np.broadcast_arrays(w1, w2, w3), axis=-2)
    if int(np.prod(axes_batch)) == 1:
        # one joint for all targets: the kernel precomputes its axis quantities once
        Wf = np.ascontiguousarray(W.reshape(1, 3, 3))
    else:
        Wf = np.ascontiguousarray(np.broadcast_to(W, batch + (3, 3)).reshape(n, 3, 3))
    R = np.broadcast_to(R, batch + (3, 3))
    Rf = np.ascontiguousarray(R.reshape(n, 3, 3))
    ang, count, is_ls, bad = solve_unchecked(Wf, Rf)
    if bad is not None:
        if (bad == 3).any():
            check_matrices(R, "R")  # raises, naming the first NaN or inf
        _raise_reflection(bad, batch)
    if not batch:  # one target: plain int and bool, as the fast path gives
        return ThreeAxisIKResult(ang.reshape(2, 3), int(count[0]), bool(is_ls[0]))
    return ThreeAxisIKResult(ang.reshape(batch + (2, 3)), count.reshape(batch), is_ls.reshape(batch))


def solve_unchecked(Wf: np.ndarray, Rf: np.ndarray):
    """Inner solver for callers that validated their input (e.g. the pose manifold).

    Wf: (1 or N, 3, 3) C-contiguous unit axes (rows w1, w2, w3; pairs not parallel);
    Rf: (N, 3, 3) C-contiguous finite targets. Returns ``(angles (N, 2, 3), count (N,),
    is_ls (N,), bad)`` where ``bad`` is None, or the status array when some target has
    det <= 0 (the caller raises).
    """
    def run(rows, R):
        return _run_kernel(Wf if rows is None or Wf.shape[0] == 1 else np.ascontiguousarray(Wf[rows]), R)

    ang, count, is_ls, bad, Rf = _solve_projected(run, Rf)
    if bad is not None:
        return ang, count, is_ls, bad
    if is_ls.any():
        _k.ls_refine_kernel(Wf, Rf, ang, np.flatnonzero(is_ls), LS_MAX_ITER)
    return ang, count, is_ls, None


def _run_axes_kernel(w1, w2, w3, Rf):
    return _run(_k.three_axis_axes_kernel_ang, _k.three_axis_axes_kernel_yx, (w1, w2, w3), Rf,
                (_ZERO_TOL2, _PARALLEL_TOL2))


def _solve_per_target(w1, w2, w3, Rf):
    """:func:`solve_unchecked` for raw per-target axes w1, w2, w3 (N, 3) C-contiguous (any
    length, not yet checked) and targets Rf (N, 3, 3) C-contiguous. ``bad`` is None, or the
    status array when some target has bad axes (4), is not finite (3) or has det <= 0 (2).
    """
    def run(rows, R):
        return _run_axes_kernel(w1, w2, w3, R) if rows is None else _run_axes_kernel(w1[rows], w2[rows], w3[rows], R)

    ang, count, is_ls, bad, Rf = _solve_projected(run, Rf)
    if bad is not None:
        return ang, count, is_ls, bad
    if is_ls.any():
        # the rare least-squares targets: their unit axes as the stacked path normalises them
        idx = np.flatnonzero(is_ls)
        W = np.stack([w / np.linalg.norm(w, axis=-1, keepdims=True) for w in (w1[idx], w2[idx], w3[idx])], axis=-2)
        sub = ang[idx]
        _k.ls_refine_kernel(W, np.ascontiguousarray(Rf[idx]), sub, np.arange(idx.size), LS_MAX_ITER)
        ang[idx] = sub
    return ang, count, is_ls, None


def three_axis_ik_reference(w1, w2, w3, R) -> ThreeAxisIKResult:
    """Plain NumPy reference of :func:`three_axis_ik` built from the public subproblem code.

    Same contract, written for clarity rather than speed; the tests cross-check the
    numba kernel against it. The least-squares branch returns the SP2 closest-point
    guess without the Newton refinement.
    """
    from vimocap.geometry.rotations import axis_angle_to_matrix

    w1, w2, w3, R, _, batch = _validate(w1, w2, w3, R)
    (w1, w2, w3, R), _ = broadcast_batch((w1, 1), (w2, 1), (w3, 1), (R, 2), names=("w1", "w2", "w3", "R"))
    det = np.linalg.det(R)
    if np.any(det <= 0):
        _raise_reflection(np.where(det <= 0, 2, 0).reshape(-1), batch)
    ortho = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-1, -2)) > _k.ORTHO_TOL
    R = np.where(ortho[..., None, None], project_to_so3(R), R)
    p = w3
    q = np.einsum("...ij,...j->...i", R, p)
    # subproblem 2 written out as in docs/design.md §4, keeping the factored discriminant
    c12 = np.sum(w1 * w2, axis=-1)
    cr = np.cross(w1, w2)
    s12 = np.linalg.norm(cr, axis=-1)
    u = (w1 - c12[..., None] * w2) / s12[..., None]
    m = np.cross(w2, u)
    pz = np.sum(w2 * p, axis=-1)
    r = np.sqrt(np.sum(p * u, axis=-1) ** 2 + np.sum(p * m, axis=-1) ** 2)
    a = (np.sum(w1 * q, axis=-1) - c12 * pz) / s12
    disc = _sp2_disc(w1, w2, c12, s12, pz, r, a, q)
    meet = disc >= -TANGENT_TOL
    h = np.sqrt(np.maximum(disc, 0.0))
    a = np.where(meet, a, np.clip(a, -r, r))
    count = np.where(meet & (h > LOCK_TOL), 2, 1)
    ang = np.full(batch + (2, 3), np.nan)
    for j, sign in enumerate((1.0, -1.0)):
        c = pz[..., None] * w2 + a[..., None] * u + (sign * h)[..., None] * m
        th2, _ = _sp1(w2, p, c)
        th1m, _ = _sp1(w1, q, c)
        th1 = -th1m
        E12 = axis_angle_to_matrix(w1, th1) @ axis_angle_to_matrix(w2, th2)
        Rres = np.swapaxes(E12, -1, -2) @ R
        rr = np.stack(
            [Rres[..., 2, 1] - Rres[..., 1, 2], Rres[..., 0, 2] - Rres[..., 2, 0], Rres[..., 1, 0] - Rres[..., 0, 1]],
            axis=-1,
        )
        th3 = np.arctan2(np.sum(w3 * rr, axis=-1), np.trace(Rres, axis1=-2, axis2=-1) - 1.0)
        keep = (j < count)[..., None]
        ang[..., j, :] = np.where(keep, np.stack([th1, th2, th3], axis=-1), np.nan)
    return ThreeAxisIKResult(ang, count.astype(np.int64), ~meet)
