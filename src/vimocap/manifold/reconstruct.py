"""Passive joints from sensor orientations: the pose manifold of docs/design.md §4.

``reconstruct`` completes poses whose active entries are set (e.g. the particles of the
tracker) so that every tracking sensor's virtual orientation equals the given one. Each
particle may carry its own sensor orientations (its own von Mises-Fisher draw). The
passive groups are solved root outwards with :func:`vimocap.ik.three_axis_ik`; between
its solutions the one within the joint limits and nearest a reference pose wins, every
angle unwrapped to the representative nearest the reference. Infeasible particles (no
exact solution, or none within the limits) are marked, not hidden.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from vimocap._validate import check_matrices, check_trailing_shape, readonly_view
from vimocap.ik.three_axis import solve_unchecked, three_axis_ik
from vimocap.manifold import _kernels as _k
from vimocap.manifold.split import ManifoldSplit

__all__ = ["ReconstructResult", "reconstruct", "reconstruct_reference", "target_rotations"]

TWO_PI = 2.0 * np.pi


class ReconstructResult(NamedTuple):
    """poses (N, D); feasible (N,): every group exact and within limits; is_ls (N, G);
    within_limits (N, G); branch (N, G) int: the IK solution picked (0 or 1), groups in
    ``split.groups`` order."""

    poses: np.ndarray
    feasible: np.ndarray
    is_ls: np.ndarray
    within_limits: np.ndarray
    branch: np.ndarray


def _prepare(split: ManifoldSplit, x, R_IS, R_WI, reference):
    if not isinstance(split, ManifoldSplit):
        raise ValueError(f"split: expected a ManifoldSplit (see split_for_sensors), got {type(split).__name__}")
    D = split.model.n_dofs
    S = len(split.sensor_names)
    x = check_trailing_shape(x, (D,), "x")
    R_IS = check_trailing_shape(R_IS, (S, 3, 3), "R_IS")
    R_WI = np.eye(3) if R_WI is None else check_matrices(R_WI, "R_WI")
    if R_WI.shape != (3, 3):
        raise ValueError(f"R_WI: expected one (3, 3) rotation, got {R_WI.shape}")
    ref = x if reference is None else check_trailing_shape(reference, (D,), "reference")
    try:
        batch = np.broadcast_shapes(x.shape[:-1], R_IS.shape[:-3], ref.shape[:-1])
    except ValueError:
        raise ValueError(
            f"batch dimensions do not broadcast: x {x.shape}, R_IS {R_IS.shape}, reference {ref.shape}"
        ) from None
    n = int(np.prod(batch)) if batch else 1
    xf = np.ascontiguousarray(np.broadcast_to(x, batch + (D,)).reshape(n, D), dtype=np.float64).copy()
    Rf = np.ascontiguousarray(np.broadcast_to(R_IS, batch + (S, 3, 3)).reshape(n, S, 3, 3))
    reff = np.ascontiguousarray(np.broadcast_to(ref, batch + (D,)).reshape(n, D))
    return xf, Rf, R_WI, reff, batch


def target_rotations(split: ManifoldSplit, R_IS: np.ndarray, R_WI: np.ndarray) -> np.ndarray:
    """``R_WB_k = R_WI R_IS R_BS^T`` per group: (N, G, 3, 3) from R_IS (N, S, 3, 3)."""
    idx = [g.sensor_index for g in split.groups]
    R_BS_T = np.stack([g.R_BS.T for g in split.groups])
    return R_WI @ R_IS[:, idx] @ R_BS_T


def _rodrigues(axis: np.ndarray, theta: np.ndarray) -> np.ndarray:
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s, c = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def _chain(model, x: np.ndarray, dofs: np.ndarray) -> np.ndarray:
    out = np.broadcast_to(np.eye(3), (x.shape[0], 3, 3)).copy()
    for d in dofs:
        out = out @ _rodrigues(model.dof_axis[d], x[:, d])
    return out


def _select(angles, count, ref, lower, upper, tol):
    """Pick per particle the solution within limits nearest ``ref``; angles (N, 2, 3)."""
    a = angles + TWO_PI * np.round((ref[:, None, :] - angles) / TWO_PI)
    valid = np.arange(2)[None, :] < count[:, None]
    within = np.all((a >= lower - tol) & (a <= upper + tol), axis=-1) & valid
    dist = np.sum((a - ref[:, None, :]) ** 2, axis=-1)
    score = np.where(valid, np.where(within, 0.0, 1e6) + dist, np.inf)
    score = np.where(np.isnan(score), np.inf, score)
    branch = np.argmin(score, axis=1)
    rows = np.arange(a.shape[0])
    return a[rows, branch], branch, within[rows, branch]


def reconstruct_reference(split: ManifoldSplit, x, R_IS, R_WI=None, reference=None, *, limit_tol: float = 1e-9):
    """Plain NumPy reference of :func:`reconstruct` (same contract), for the tests."""
    xf, Rf, R_WI, reff, batch = _prepare(split, x, R_IS, R_WI, reference)
    model = split.model
    n, G = xf.shape[0], len(split.groups)
    targets = target_rotations(split, Rf, R_WI)
    is_ls = np.zeros((n, G), dtype=bool)
    within = np.zeros((n, G), dtype=bool)
    branch = np.zeros((n, G), dtype=np.int64)
    for gi, g in enumerate(split.groups):
        P = _chain(model, xf, g.before)
        A = _chain(model, xf, g.between1)
        B = _chain(model, xf, g.between2)
        Q = _chain(model, xf, g.after)
        AB = A @ B
        tr = np.swapaxes
        Rj = tr(P, -1, -2) @ targets[:, gi] @ g.rest_R_WB.T @ tr(Q, -1, -2) @ tr(AB, -1, -2)
        w2 = A @ g.axes[1]
        w3 = AB @ g.axes[2]
        res = three_axis_ik(g.axes[0], w2, w3, Rj)
        lo, hi = model.lower[g.dofs], model.upper[g.dofs]
        chosen, b, ok = _select(res.angles, res.count, reff[:, g.dofs], lo, hi, limit_tol)
        xf[:, g.dofs] = chosen
        is_ls[:, gi], within[:, gi], branch[:, gi] = res.is_ls, ok, b
    feasible = np.all(within & ~is_ls, axis=1)
    return _result(xf, feasible, is_ls, within, branch, batch, model.n_dofs, G)


def _plans(split: ManifoldSplit):
    """Per group, the constant kernel inputs, and the DoFs any chain reads; cached on the split."""
    cached = split.__dict__.get("_kernel_plans")
    if cached is None:
        groups = split.groups
        all_cols = [np.concatenate([g.before, g.between1, g.between2, g.after]).astype(np.int64) for g in groups]
        needed = np.unique(np.concatenate(all_cols)) if all_cols else np.zeros(0, dtype=np.int64)
        plans = []
        for g, cols in zip(groups, all_cols):
            bounds = np.cumsum([0, g.before.size, g.between1.size, g.between2.size, g.after.size]).astype(np.int64)
            plans.append((
                np.ascontiguousarray(cols),
                bounds,
                np.ascontiguousarray(split.model.dof_axis[cols]),
                np.ascontiguousarray(g.rest_R_WB.T),
                np.ascontiguousarray(g.axes.reshape(1, 3, 3)),
                np.intersect1d(g.dofs, needed),
            ))
        cached = (plans, needed.astype(np.int64))
        object.__setattr__(split, "_kernel_plans", cached)
    return cached


def _result(xf, feasible, is_ls, within, branch, batch, D, G):
    return ReconstructResult(
        xf.reshape(batch + (D,)),
        feasible.reshape(batch),
        is_ls.reshape(batch + (G,)),
        within.reshape(batch + (G,)),
        branch.reshape(batch + (G,)),
    )


def reconstruct(split: ManifoldSplit, x, R_IS, R_WI=None, reference=None, *, limit_tol: float = 1e-9):
    """Complete poses on the sensor manifold: set the passive DoFs from sensor orientations.

    split: from :func:`vimocap.manifold.split_for_sensors`. x: (..., D) poses whose active
    entries are used (passive entries are overwritten). R_IS: (..., S, 3, 3) sensor
    orientations in the IMU frame, sensors in ``split.sensor_names`` order, one set per
    particle or broadcast. R_WI: (3, 3) IMU frame to world (identity by default).
    reference: (..., D) pose for choosing between IK solutions and unwrapping angles
    (default: ``x`` itself, e.g. the particle's previous frame).

    Returns :class:`ReconstructResult`. For every feasible particle the virtual sensors of
    the returned pose, ``R_WI^T R_WB_k(pose) R_BS``, equal ``R_IS`` to rounding.

    Convention: the orientation constraint is ``R_WI @ R_IS = R_WB_k(x) @ R_BS``.
    """
    xf, Rf, R_WI, reff, batch = _prepare(split, x, R_IS, R_WI, reference)
    model = split.model
    n, G = xf.shape[0], len(split.groups)
    is_ls = np.zeros((n, G), dtype=bool)
    # one contiguous row per group, the kernels' inputs read-only: one compile of each kernel
    # whatever the number of groups and sensors and wherever the arrays come from
    within = np.zeros((G, n), dtype=bool)
    branch = np.zeros((G, n), dtype=np.int64)
    reff = readonly_view(reff)
    Rj = np.empty((n, 3, 3))
    W = np.empty((n, 3, 3))
    # sines and cosines of just the DoFs the chains read, once, refreshed for a group's
    # angles once it is solved (trig on every DoF cost more than the IK itself)
    plans, needed = _plans(split)
    S = np.empty_like(xf)
    C = np.empty_like(xf)
    th = xf[:, needed]
    S[:, needed], C[:, needed] = np.sin(th), np.cos(th)
    for gi, (g, plan) in enumerate(zip(split.groups, plans)):
        cols, bounds, axes, R0T, Wshared, refresh = plan
        R_IS_g = readonly_view(np.ascontiguousarray(Rf[:, g.sensor_index]))
        _k.group_targets(S, C, cols, axes, bounds, g.axes, R0T, R_WI, R_IS_g, g.R_BS, Rj, W)
        ang, count, ls, bad = solve_unchecked(Wshared if g.standard else W, Rj)
        if bad is not None:
            raise ValueError(f"R_IS: an orientation of sensor {g.sensor!r} has det <= 0 (a reflection), not a rotation")
        _k.select_branch(ang, count, reff, g.dofs, model.lower, model.upper, limit_tol, xf, branch[gi], within[gi])
        is_ls[:, gi] = ls
        if refresh.size:
            th = xf[:, refresh]
            S[:, refresh], C[:, refresh] = np.sin(th), np.cos(th)
    within, branch = within.T, branch.T
    feasible = np.all(within & ~is_ls, axis=1)
    return _result(xf, feasible, is_ls, within, branch, batch, model.n_dofs, G)
