"""Unit quaternions, scalar-first ``(w, x, y, z)``, batched over leading dimensions.

Convention: every public quaternion array is scalar-first ``(..., 4)`` and named
``*_wxyz``. Scalar-last sources (scipy, ROS, Unity) are converted at the I/O
boundary with :func:`quat_xyzw_to_wxyz` / :func:`quat_wxyz_to_xyzw` only.
``q`` and ``-q`` are the same rotation (double cover); canonical form has ``w >= 0``.
"""

from __future__ import annotations

import numpy as np

from vimocap._validate import check_matrices, check_vectors

__all__ = [
    "quat_to_matrix",
    "matrix_to_quat",
    "quat_normalize",
    "quat_canonical",
    "quat_multiply",
    "quat_conjugate",
    "quat_rotate",
    "quat_xyzw_to_wxyz",
    "quat_wxyz_to_xyzw",
    "quat_align_sign",
    "rotvec_to_quat",
    "quat_to_rotvec",
    "quat_slerp",
    "resample_quaternions",
]


def _check_quat(q, name: str) -> np.ndarray:
    q = check_vectors(q, name, dim=4)
    n = np.linalg.norm(q, axis=-1)
    if np.any(n < 1e-12):
        raise ValueError(f"{name}: zero-length quaternion cannot be normalised")
    return q


def quat_normalize(q_wxyz) -> np.ndarray:
    """Scale (..., 4) quaternions to unit length (zero-length input raises ValueError)."""
    q = _check_quat(q_wxyz, "q_wxyz")
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_canonical(q_wxyz) -> np.ndarray:
    """Normalise and pick the sign with ``w >= 0``; for ``w == 0`` the first non-zero of x, y, z is > 0."""
    q = quat_normalize(q_wxyz)
    return _canonical(q)


def _canonical(q: np.ndarray) -> np.ndarray:
    # Sign of the first component that is not (numerically) zero, scanning w, x, y, z.
    sign = np.ones(q.shape[:-1])
    decided = np.zeros(q.shape[:-1], dtype=bool)
    # Exact zero test: a tolerance here could flip a tiny positive w to negative.
    for i in range(4):
        c = q[..., i]
        here = ~decided & (c != 0.0)
        sign = np.where(here, np.sign(c), sign)
        decided |= here
    return q * sign[..., None]


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - w * z)
    out[..., 0, 2] = 2 * (x * z + w * y)
    out[..., 1, 0] = 2 * (x * y + w * z)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - w * x)
    out[..., 2, 0] = 2 * (x * z - w * y)
    out[..., 2, 1] = 2 * (y * z + w * x)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def quat_to_matrix(q_wxyz) -> np.ndarray:
    """Rotation matrix of a (..., 4) scalar-first quaternion (normalised first) -> (..., 3, 3)."""
    return _quat_to_matrix(_check_quat(q_wxyz, "q_wxyz"))


def _matrix_to_quat(R: np.ndarray) -> np.ndarray:
    # Shepperd's method: choose the largest of 4w^2, 4x^2, 4y^2, 4z^2 to divide by.
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    cand = np.stack([tr, m00, m11, m22], axis=-1)
    k = np.argmax(cand, axis=-1)
    q = np.empty(R.shape[:-2] + (4,))
    r21 = R[..., 2, 1] - R[..., 1, 2]
    r02 = R[..., 0, 2] - R[..., 2, 0]
    r10 = R[..., 1, 0] - R[..., 0, 1]
    s01 = R[..., 0, 1] + R[..., 1, 0]
    s02 = R[..., 0, 2] + R[..., 2, 0]
    s12 = R[..., 1, 2] + R[..., 2, 1]
    # each candidate written as unnormalised quaternion
    q0 = np.stack([1 + tr, r21, r02, r10], axis=-1)
    q1 = np.stack([r21, 1 + m00 - m11 - m22, s01, s02], axis=-1)
    q2 = np.stack([r02, s01, 1 - m00 + m11 - m22, s12], axis=-1)
    q3 = np.stack([r10, s02, s12, 1 - m00 - m11 + m22], axis=-1)
    allq = np.stack([q0, q1, q2, q3], axis=-2)
    q = np.take_along_axis(allq, k[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return _canonical(q)


def matrix_to_quat(R) -> np.ndarray:
    """Quaternion (..., 4), scalar-first, unit, with ``w >= 0``, of a (..., 3, 3) rotation.

    Canonical sign as :func:`quat_canonical` (for a half turn, ``w == 0``, the first non-zero
    of x, y, z is positive), so the result is a function of ``R`` alone.

    Slightly non-orthonormal input gives the quaternion of a nearby rotation; use
    :func:`vimocap.geometry.project_to_so3` first for the nearest one.
    """
    return _matrix_to_quat(check_matrices(R, "R"))


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_multiply(a_wxyz, b_wxyz) -> np.ndarray:
    """Hamilton product ``a * b`` (..., 4); ``matrix(a*b) = matrix(a) @ matrix(b)``."""
    return _qmul(check_vectors(a_wxyz, "a_wxyz", dim=4), check_vectors(b_wxyz, "b_wxyz", dim=4))


def quat_conjugate(q_wxyz) -> np.ndarray:
    """Conjugate ``(w, -x, -y, -z)``: the inverse rotation for unit quaternions."""
    q = check_vectors(q_wxyz, "q_wxyz", dim=4)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_rotate(q_wxyz, v) -> np.ndarray:
    """Rotate vectors (..., 3) by unit quaternions (..., 4): ``matrix(q) @ v``."""
    q = quat_normalize(q_wxyz)
    v = check_vectors(v, "v")
    qv = q[..., 1:]
    t = 2.0 * np.cross(qv, v)
    return v + q[..., :1] * t + np.cross(qv, t)


def quat_xyzw_to_wxyz(q_xyzw) -> np.ndarray:
    """Scalar-last (scipy, ROS) to scalar-first: ``(x, y, z, w) -> (w, x, y, z)``."""
    q = check_vectors(q_xyzw, "q_xyzw", dim=4)
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def quat_wxyz_to_xyzw(q_wxyz) -> np.ndarray:
    """Scalar-first to scalar-last: ``(w, x, y, z) -> (x, y, z, w)``."""
    q = check_vectors(q_wxyz, "q_wxyz", dim=4)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def quat_align_sign(q_wxyz, reference_wxyz) -> np.ndarray:
    """Flip each quaternion's sign so that its dot product with ``reference`` is >= 0."""
    q = check_vectors(q_wxyz, "q_wxyz", dim=4)
    ref = check_vectors(reference_wxyz, "reference_wxyz", dim=4)
    d = np.sum(q * ref, axis=-1, keepdims=True)
    return np.where(d < 0, -q, q)


def _rotvec_to_quat(rotvec: np.ndarray) -> np.ndarray:
    theta2 = np.sum(rotvec * rotvec, axis=-1)
    theta = np.sqrt(theta2)
    small = theta2 < 1e-8
    safe = np.where(small, 1.0, theta)
    # sin(t/2) / t by its series below 1e-4 rad, where the quotient of two tiny numbers is inexact.
    k = np.where(small, 0.5 - theta2 / 48.0 + theta2 * theta2 / 3840.0, np.sin(0.5 * safe) / safe)
    return np.concatenate([np.cos(0.5 * theta)[..., None], rotvec * k[..., None]], axis=-1)


def rotvec_to_quat(rotvec) -> np.ndarray:
    """Unit quaternion (..., 4), scalar-first, of rotation vectors (..., 3) (axis * angle, radians).

    Not sign-canonicalised: for angles in [0, pi] ``w >= 0``; beyond pi, ``w < 0`` (same rotation).
    """
    return _rotvec_to_quat(check_vectors(rotvec, "rotvec"))


def _quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    # Use the w >= 0 representative so that the angle lies in [0, pi].
    q = q * np.where(q[..., :1] < 0, -1.0, 1.0)
    w = q[..., 0]
    xyz = q[..., 1:]
    s = np.linalg.norm(xyz, axis=-1)
    angle = 2.0 * np.arctan2(s, w)
    small = s < 1e-12
    # angle / s -> 2 / w as s -> 0; there w -> 1 (w >= 0 and |q| = 1)
    scale = np.where(small, 2.0 / np.where(small, w, 1.0), angle / np.where(small, 1.0, s))
    return xyz * scale[..., None]


def quat_to_rotvec(q_wxyz) -> np.ndarray:
    """Rotation vector (..., 3), angle in [0, pi], of (..., 4) scalar-first quaternions (normalised first).

    ``q`` and ``-q`` give the same rotation vector. Accurate near 0 and near pi.
    """
    return _quat_to_rotvec(_check_quat(q_wxyz, "q_wxyz"))


def quat_slerp(q0_wxyz, q1_wxyz, u) -> np.ndarray:
    """Shortest-path spherical interpolation of unit quaternions (..., 4) with weights ``u`` (...)
    in [0, 1] (0 gives ``q0``, 1 gives ``q1`` or ``-q1``); inputs are normalised first."""
    q0 = _check_quat(q0_wxyz, "q0_wxyz")
    q1 = _check_quat(q1_wxyz, "q1_wxyz")
    q0 = q0 / np.linalg.norm(q0, axis=-1, keepdims=True)
    q1 = q1 / np.linalg.norm(q1, axis=-1, keepdims=True)
    u = np.asarray(u, dtype=np.float64)
    d = np.sum(q0 * q1, axis=-1)
    q1 = np.where(d[..., None] < 0, -q1, q1)
    theta = np.arccos(np.clip(np.abs(d), 0.0, 1.0))
    sin_t = np.sin(theta)
    small = sin_t < 1e-9
    safe = np.where(small, 1.0, sin_t)
    # nlerp where the two are (nearly) equal: the slerp weights are 0/0 there
    w0 = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / safe)
    w1 = np.where(small, u, np.sin(u * theta) / safe)
    q = w0[..., None] * q0 + w1[..., None] * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def resample_quaternions(t, q_wxyz, t_new, window: float = 0.0) -> np.ndarray:
    """Orientations (N, ..., 4) sampled at increasing times ``t`` (N,), s, slerped at ``t_new`` (M,).

    window > 0 (s): each new sample is instead the mean orientation over ``t_new +- window / 2``
    (box filter: the slerped signal at the sample spacing, trapezoid weights, sign-aligned
    quaternions summed and normalised; the window is clipped to the samples' span). Why: taking
    every k-th sample of a faster sensor keeps all of its per-sample noise, averaging over the
    new sample period divides white noise by about the square root of the samples averaged
    (the anti-alias filter of a decimation).

    Times outside ``[t[0], t[-1]]`` raise ValueError (no extrapolation of orientations)."""
    t = np.asarray(t, dtype=np.float64)
    t_new = np.asarray(t_new, dtype=np.float64)
    q = _check_quat(q_wxyz, "q_wxyz")
    if t.ndim != 1 or t.shape[0] != q.shape[0] or t.shape[0] < 2:
        raise ValueError(f"t: expected (N,) times with N >= 2 matching q_wxyz {q.shape}, got {t.shape}")
    if not np.all(np.diff(t) > 0):
        raise ValueError("t: expected strictly increasing times")
    if t_new.ndim != 1 or not np.all(np.isfinite(t_new)):
        raise ValueError(f"t_new: expected (M,) finite times, got shape {t_new.shape}")
    eps = 1e-9 * max(1.0, abs(t[-1]))
    if t_new.size and (t_new.min() < t[0] - eps or t_new.max() > t[-1] + eps):
        raise ValueError(f"t_new: times [{t_new.min():.6g}, {t_new.max():.6g}] s reach outside the samples' "
                         f"[{t[0]:.6g}, {t[-1]:.6g}] s")
    if not (np.isfinite(window) and window >= 0):
        raise ValueError(f"window: expected a duration >= 0 s, got {window!r}")
    centre = _slerp_at(t, q, t_new)
    if window == 0 or t_new.size == 0:
        return centre
    half = 0.5 * float(window)
    n = int(np.ceil(half / float(np.median(np.diff(t))) - 1e-9))
    if n < 1:
        return centre
    offsets = np.linspace(-half, half, 2 * n + 1)
    w = np.ones(offsets.size)
    w[[0, -1]] = 0.5
    acc = np.zeros_like(centre)
    for dt, wk in zip(offsets, w):
        qk = _slerp_at(t, q, np.clip(t_new + dt, t[0], t[-1]))
        sign = np.where(np.sum(qk * centre, axis=-1, keepdims=True) < 0, -1.0, 1.0)
        acc += wk * sign * qk
    return acc / np.linalg.norm(acc, axis=-1, keepdims=True)


def _slerp_at(t: np.ndarray, q: np.ndarray, t_new: np.ndarray) -> np.ndarray:
    i1 = np.clip(np.searchsorted(t, t_new, side="right"), 1, t.size - 1)
    i0 = i1 - 1
    u = np.clip((t_new - t[i0]) / (t[i1] - t[i0]), 0.0, 1.0)
    u = u.reshape(u.shape + (1,) * (q.ndim - 2))
    return quat_slerp(q[i0], q[i1], np.broadcast_to(u, q[i0].shape[:-1]))
