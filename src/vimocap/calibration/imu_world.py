"""The IMU world ``R_WI`` and the sensor offsets ``R_BS``: least squares on SO(3), pure array functions.

Sensor ``s`` on segment ``k`` satisfies (docs/design.md §3)

    R_WB_k(t) @ R_BS = R_WI @ R_IS(t)

with ``R_WB`` from the body model (a calibration pose or tracked frames), ``R_IS`` the sensor's
orientation and the two unknown constant rotations ``R_WI`` (IMU global frame -> camera world) and
``R_BS`` (sensor -> segment). The functions here solve for them:

- :func:`estimate_R_WI`: ``R_BS`` known. Every pair gives ``R_WI ~ R_WB R_BS R_IS^T``; the least-squares
  solution of ``sum ||R_WB R_BS - R_WI R_IS||_F^2`` is the chordal L2 mean of those estimates (Wahba's
  problem, solved with an SVD). With ``tilt`` given (from :func:`tilt_from_gravity`, or the identity when
  both frames are level by construction) only the heading about the vertical is estimated.
- :func:`estimate_R_BS`: ``R_WI`` known. ``R_BS = R_WB^T R_WI R_IS`` averaged on SO(3) over frames
  (chordal L2 mean with projection), per sensor.
- :func:`estimate_R_WI_and_R_BS`: both unknown, the ``AX = YB`` form (``A = R_WB``, ``X = R_BS``,
  ``Y = R_WI``, ``B = R_IS``). Relative motions eliminate ``X``: ``A_u A_t^T Y = Y B_u B_t^T``, so the
  rotation vectors satisfy ``log(A_u A_t^T) = Y log(B_u B_t^T)`` and ``Y`` is initialised in closed form
  by Wahba on those axis pairs (Park & Martin 1994). Then ``X`` and ``Y`` are refined by alternating the
  two exact chordal least-squares steps above, which decreases ``sum ||A X - Y B||_F^2`` monotonically.
  ``Y`` is determined only if the segments rotate about at least two different axes; a single frame or
  rotation about one axis raises ValueError.
- :func:`tilt_from_gravity`: the world's true "up" from static accelerometer samples whose sensor
  orientation in ``W`` is known; ``R_WI = R_tilt @ Rz(heading)``.
- :func:`heading_from_directions`: the rotation about the vertical that best turns directions
  known in a level ``I`` (a segment's axis from its sensor) onto the same directions measured in
  ``W`` (that axis between two triangulated keypoints), robust to outliers; closed form per
  reweighting step.

Residuals are geodesic angles in degrees (reports); the rotations themselves are matrices.

Convention: ``I`` and ``W`` are both Z-up frames (docs/design.md §1), so for a level camera
world ``R_WI`` is a pure rotation about z; a static accelerometer reads ``+g`` along "up".
Leading axis 0 of every per-frame array is time (frames); any further leading axes (e.g. sensors)
broadcast.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from vimocap._validate import as_float_array, check_finite, check_int, check_matrices, check_number, check_vectors
from vimocap.geometry import geodesic_angle, log_so3, rot_z

__all__ = [
    "RotationFit",
    "TiltFit",
    "HandEyeFit",
    "GRAVITY",
    "wahba",
    "rotation_mean",
    "tilt_from_gravity",
    "estimate_R_WI",
    "estimate_R_BS",
    "estimate_R_WI_and_R_BS",
    "HeadingFit",
    "heading_from_directions",
]

log = logging.getLogger(__name__)

#: Standard gravity, m/s^2 (docs/design.md §1: g = (0, 0, -9.81) in W and I).
GRAVITY = 9.81
#: A rank-2 scatter of rotation axes below this ratio s2 / s1 does not determine a rotation.
_MIN_CONDITION = 1e-3
#: Alternation stops when neither rotation moves by more than this (radians).
_ALT_TOL = 1e-12


@dataclass(frozen=True)
class RotationFit:
    """A rotation estimated by least squares on SO(3).

    R: (3, 3), or (..., 3, 3) for per-sensor results. residuals_deg: per input pair, the geodesic angle
    between the two sides of the equation after the fit. rms_deg / median_deg / max_deg: over frames
    (arrays for per-sensor results). singular_values: of the Wahba matrix divided by the total weight
    (all near 1 for consistent data; small ones mean the data barely determine some axis).
    n: pairs used. heading_rad: rotation about z, for a heading-only fit (else None).
    """

    R: np.ndarray
    residuals_deg: np.ndarray
    rms_deg: float | np.ndarray
    median_deg: float | np.ndarray
    max_deg: float | np.ndarray
    singular_values: np.ndarray
    n: int
    heading_rad: float | None = None


@dataclass(frozen=True)
class TiltFit:
    """The world's up direction measured by static accelerometers.

    R_tilt (3, 3): the smallest rotation taking ``e_z`` (up in ``I``) to ``up_W``; ``R_WI = R_tilt @ Rz(psi)``.
    up_W (3,): unit mean specific-force direction in ``W``. tilt_deg: angle between ``up_W`` and the
    world's z axis. spread_deg: RMS angle of the samples about ``up_W``. n_used / n_rejected:
    samples within / outside the static tolerance.
    """

    R_tilt: np.ndarray
    up_W: np.ndarray
    tilt_deg: float
    spread_deg: float
    n_used: int
    n_rejected: int


@dataclass(frozen=True)
class HeadingFit:
    """A rotation about the vertical fitted to direction pairs (:func:`heading_from_directions`).

    heading_rad: ``h`` of ``Rz(h)``. residuals_deg (N,): per pair the angle about z between the
    measured direction and the turned one (signed, degrees; NaN where a pair has no horizontal
    part). rms_deg / median_deg: robust spread, the RMS and median of ``|residual|`` weighted by
    the final weights. weights (N,): the final robust weights times the pairs' own. n: pairs with
    a horizontal part. iterations: reweighting steps run.
    """

    heading_rad: float
    residuals_deg: np.ndarray
    rms_deg: float
    median_deg: float
    weights: np.ndarray
    n: int
    iterations: int


@dataclass(frozen=True)
class HandEyeFit:
    """Joint estimate of ``R_WI`` and per-sensor ``R_BS`` (the ``AX = YB`` problem).

    R_WI (3, 3); R_BS (S, 3, 3); residuals_deg (T, S): angle between ``R_WB R_BS`` and ``R_WI R_IS``;
    rms_deg: over all; rms_deg_per_sensor (S,); condition: ``s2 / s1`` of the rotation-axis scatter
    (how well the motions determine ``R_WI``; 0 = rotation about one axis only); iterations of the
    alternation; n_pairs: relative motions used for the initial closed form.
    """

    R_WI: np.ndarray
    R_BS: np.ndarray
    residuals_deg: np.ndarray
    rms_deg: float
    rms_deg_per_sensor: np.ndarray
    condition: float
    iterations: int
    n_pairs: int


# ============================================================================ helpers
def _svd_rotation(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """argmax_R tr(R^T M) over SO(3) (the nearest rotation to M), and M's singular values."""
    U, s, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    d = np.where(d == 0, 1.0, d)
    U = U.copy()
    U[..., :, 2] *= d[..., None]
    return U @ Vt, s


def _weights(weights, batch: tuple[int, ...], name: str = "weights") -> np.ndarray:
    if weights is None:
        return np.ones(batch)
    w = as_float_array(weights, name)
    check_finite(w, name)
    try:
        w = np.broadcast_to(w, batch)
    except ValueError:
        raise ValueError(f"{name}: shape {w.shape} does not broadcast to the pairs' batch {batch}") from None
    if np.any(w < 0) or not np.any(w > 0):
        raise ValueError(f"{name}: expected non-negative weights, not all zero")
    return w


def _rot(x, name: str) -> np.ndarray:
    return check_matrices(x, name)


def _stats(res_deg: np.ndarray, axis=None):
    rms = np.sqrt(np.mean(res_deg**2, axis=axis))
    med = np.median(res_deg, axis=axis)
    mx = np.max(res_deg, axis=axis)
    if axis is None:
        return float(rms), float(med), float(mx)
    return rms, med, mx


def _angle_deg(R1, R2) -> np.ndarray:
    return np.rad2deg(geodesic_angle(R1, R2))


# ============================================================================ generic solvers
def wahba(v_from, v_to, weights=None) -> RotationFit:
    """Rotation ``R`` minimising ``sum w_i ||v_to_i - R v_from_i||^2`` (Wahba / Kabsch, SVD).

    v_from, v_to: (..., 3) vector pairs (not necessarily unit; longer vectors weigh more).
    Raises ValueError if the vectors do not span at least two directions (a single direction, or
    all parallel: the rotation about that direction is undetermined). residuals_deg are the angles
    between ``v_to`` and ``R v_from``.
    """
    a = check_vectors(v_from, "v_from")
    b = check_vectors(v_to, "v_to")
    try:
        a, b = np.broadcast_arrays(a, b)
    except ValueError:
        raise ValueError(f"v_from and v_to: shapes {a.shape} and {b.shape} do not broadcast") from None
    a = a.reshape(-1, 3)
    b = b.reshape(-1, 3)
    w = _weights(None if weights is None else np.ravel(weights), (a.shape[0],))
    M = np.einsum("n,ni,nj->ij", w, b, a)
    R, s = _svd_rotation(M)
    if s[0] <= 0 or s[1] <= _MIN_CONDITION * s[0]:
        raise ValueError(f"wahba: the {a.shape[0]} vector pairs span fewer than two directions (singular values "
                         f"{np.round(s, 6).tolist()}); a rotation needs at least two non-parallel vectors")
    ra = a @ R.T
    cosang = np.einsum("ni,ni->n", ra, b) / np.maximum(np.linalg.norm(ra, axis=1) * np.linalg.norm(b, axis=1), 1e-300)
    res = np.rad2deg(np.arccos(np.clip(cosang, -1.0, 1.0)))
    rms, med, mx = _stats(res)
    return RotationFit(R, res, rms, med, mx, s / max(s[0], 1e-300), a.shape[0])


def _heading_terms(u: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pair ``(|u_h||d_h| sin, |u_h||d_h| cos)`` of the angle about z from ``u`` to ``d``."""
    return u[:, 0] * d[:, 1] - u[:, 1] * d[:, 0], u[:, 0] * d[:, 0] + u[:, 1] * d[:, 1]


def heading_from_directions(u_I, d_W, weights=None, *, scale_deg: float = 10.0, max_iter: int = 50,
                            tol_deg: float = 1e-6, min_horizontal: float = 0.05) -> HeadingFit:
    """The heading ``h`` that best turns directions ``u_I`` onto ``d_W``: ``d_W ~ Rz(h) u_I``.

    u_I, d_W: (..., 3) the same directions in a level frame (``R_tilt`` applied) and in ``W``;
    their lengths are ignored (each pair is normalised). Only the horizontal parts carry the
    heading: a pair weighs ``|u_h| |d_h|`` of the unit vectors (a vertical shank, nothing), pairs
    below ``min_horizontal`` of that are left out. weights: optional (...,) non-negative.

    Solved by iteratively reweighted least squares of the angle residuals about z with Cauchy
    weights of scale ``scale_deg`` (a few pairs turned by a left/right swap of the detector do
    not pull it), each step in closed form ``h = atan2(sum w s, sum w c)`` from the unweighted
    fit, until ``h`` moves less than ``tol_deg``. Raises ValueError where no pair has a
    horizontal part.

    Convention: ``R_WI = Rz(h) @ R_tilt`` (:mod:`vimocap.stages.calibrate`), so ``u_I`` is
    ``R_tilt @ v_I``.
    """
    u = check_vectors(u_I, "u_I")
    d = check_vectors(d_W, "d_W")
    if u.shape != d.shape:
        raise ValueError(f"u_I and d_W: expected the same shape, got {u.shape} and {d.shape}")
    u = u.reshape(-1, 3)
    d = d.reshape(-1, 3)
    w0 = _weights(None if weights is None else np.ravel(weights), (u.shape[0],))
    check_number(scale_deg, "scale_deg", 0.0, low_open=True)
    nu, nd = np.linalg.norm(u, axis=1), np.linalg.norm(d, axis=1)
    ok = (nu > 0) & (nd > 0)
    uu = np.where(ok[:, None], u / np.where(ok, nu, 1.0)[:, None], 0.0)
    dd = np.where(ok[:, None], d / np.where(ok, nd, 1.0)[:, None], 0.0)
    sn, cs = _heading_terms(uu, dd)
    horiz = np.hypot(sn, cs)
    use = ok & (horiz >= min_horizontal) & (w0 > 0)
    if not np.any(use):
        raise ValueError(f"heading_from_directions: none of the {u.shape[0]} direction pairs has a horizontal part "
                         f"(|u_h||d_h| >= {min_horizontal}); the heading is not determined")
    w_pair = np.where(use, w0, 0.0)
    scale = math.radians(scale_deg)

    def residuals(h_: float) -> np.ndarray:  # each pair's angle about z after turning by h_
        return np.arctan2(sn * math.cos(h_) - cs * math.sin(h_), cs * math.cos(h_) + sn * math.sin(h_))

    w = w_pair.copy()
    h = math.atan2(float(np.sum(w * sn)), float(np.sum(w * cs)))
    iterations = 0
    while iterations < max_iter:
        iterations += 1
        w = w_pair / (1.0 + (residuals(h) / scale) ** 2)
        h_new = math.atan2(float(np.sum(w * sn)), float(np.sum(w * cs)))
        step = abs(math.remainder(h_new - h, 2 * math.pi))
        h = h_new
        if step < math.radians(tol_deg):
            break
    res = np.where(use, np.rad2deg(residuals(h)), np.nan)
    a = np.abs(res[use])
    wu = w[use] / np.sum(w[use])
    rms = float(np.sqrt(np.sum(wu * a**2)))
    order = np.argsort(a)
    med = float(a[order][np.searchsorted(np.cumsum(wu[order]), 0.5)])
    return HeadingFit(float(h), res, rms, med, w, int(np.count_nonzero(use)), iterations)


def rotation_mean(R, weights=None, axis: int = 0) -> RotationFit:
    """Chordal L2 mean of rotations along ``axis`` (default 0, frames): ``project_to_so3(sum w R)``.

    R: (N, ..., 3, 3) -> mean (..., 3, 3). residuals_deg (N, ...): angle of each rotation to the mean.
    This minimises ``sum w ||R_i - R_mean||_F^2``; for small spreads it is the geodesic mean to
    second order. Raises ValueError for an empty set.
    """
    Rs = _rot(R, "R")
    if Rs.ndim < 3:
        raise ValueError(f"R: expected (N, ..., 3, 3) with a frame axis, got {Rs.shape}")
    ax = axis % (Rs.ndim - 2)
    w = np.moveaxis(_weights(weights, Rs.shape[:-2]), ax, 0)
    Rs = np.moveaxis(Rs, ax, 0)
    if Rs.shape[0] == 0:
        raise ValueError("R: expected at least one rotation to average, got none")
    M = np.sum(w[..., None, None] * Rs, axis=0)
    Rm, s = _svd_rotation(M)
    res = _angle_deg(Rm[None], Rs)
    rms, med, mx = _stats(res, axis=0) if Rs.ndim > 3 else _stats(res)
    sv = s / np.maximum(np.sum(w, axis=0)[..., None], 1e-300)
    return RotationFit(Rm, np.moveaxis(res, 0, ax), rms, med, mx, sv, int(Rs.shape[0]))


# ============================================================================ gravity tilt
def _min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit ``a`` to unit ``b`` (Rodrigues)."""
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    s = float(np.linalg.norm(v))
    if s < 1e-15:
        if c > 0:
            return np.eye(3)
        # Half turn about any axis perpendicular to a.
        p = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        p /= np.linalg.norm(p)
        return 2.0 * np.outer(p, p) - np.eye(3)
    k = v / s
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * Kx + (1 - c) * (Kx @ Kx)


def tilt_from_gravity(acc_S, R_WS=None, *, static_tol: float = 0.5) -> TiltFit:
    """Tilt of the IMU frame relative to the world from static accelerometer samples.

    acc_S: (N, 3) specific force in the sensor frame (m/s^2), sensor at rest: ``acc_S ~ R_WS^T up_W * g``.
    R_WS: (N, 3, 3) or (3, 3) sensor orientation in ``W`` for those samples (e.g. ``R_WB @ R_BS`` from
    a calibration pose, or the identity for a sensor laid on the board that defines ``W``, axes aligned).
    static_tol: samples whose magnitude differs from ``g`` by more than this (m/s^2) are not static
    and are left out.

    Returns :class:`TiltFit`: ``R_tilt`` maps ``e_z`` (up in ``I``) onto the measured up in ``W``, so
    ``R_WI = R_tilt @ Rz(heading)``; the heading is not observable from gravity (use
    :func:`estimate_R_WI` with ``tilt=fit.R_tilt``). Raises ValueError if no sample is static.
    """
    a = check_vectors(acc_S, "acc_S").reshape(-1, 3)
    if a.shape[0] == 0:
        raise ValueError("acc_S: expected at least one sample, got none")
    if R_WS is None:
        R = np.broadcast_to(np.eye(3), (a.shape[0], 3, 3))
    else:
        R = _rot(R_WS, "R_WS")
        try:
            R = np.broadcast_to(R, (a.shape[0], 3, 3))
        except ValueError:
            raise ValueError(f"R_WS: expected (3, 3) or ({a.shape[0]}, 3, 3) for {a.shape[0]} samples, got {R.shape}") from None
    mag = np.linalg.norm(a, axis=1)
    static = np.abs(mag - GRAVITY) <= static_tol
    if not static.any():
        raise ValueError(f"acc_S: no static sample (|acc| within {static_tol} m/s^2 of {GRAVITY}); magnitudes range "
                         f"{mag.min():.3f}..{mag.max():.3f} m/s^2 (units must be m/s^2)")
    u = np.einsum("nij,nj->ni", R[static], a[static] / mag[static, None])
    m = u.mean(axis=0)
    up = m / np.linalg.norm(m)
    spread = np.rad2deg(np.arccos(np.clip(u @ up, -1.0, 1.0)))
    tilt = math.degrees(math.acos(float(np.clip(up[2], -1.0, 1.0))))
    n_rej = int((~static).sum())
    if n_rej:
        log.info("tilt_from_gravity: %d of %d samples are not static and were left out", n_rej, a.shape[0])
    return TiltFit(_min_rotation(np.array([0.0, 0.0, 1.0]), up), up, tilt, float(np.sqrt(np.mean(spread**2))),
                   int(static.sum()), n_rej)


# ============================================================================ R_WI, R_BS
def estimate_R_WI(R_WB, R_BS, R_IS, *, weights=None, tilt=None) -> RotationFit:
    """``R_WI`` from frames of known pose: least squares of ``R_WB @ R_BS = R_WI @ R_IS`` on SO(3).

    R_WB: (..., 3, 3) segment orientations in W (from the body model); R_BS: sensor offsets, broadcast
    against R_WB (e.g. (S, 3, 3) with R_WB (T, S, 3, 3)); R_IS: (..., 3, 3) sensor orientations in I,
    same batch. weights: optional, broadcast to the batch. All pairs share one ``R_WI``.

    tilt: ``None`` estimates the full rotation (the chordal mean of ``R_WB R_BS R_IS^T``). A (3, 3)
    rotation (``TiltFit.R_tilt``, or ``np.eye(3)`` when W and I are both level) estimates only the
    heading: ``R_WI = tilt @ Rz(psi)``, ``psi = atan2(N10 - N01, N00 + N11)`` with
    ``N = tilt^T sum w R_WS R_IS^T``. Raises ValueError where the heading is not determined.

    One frame determines ``R_WI`` exactly, but then the residuals are zero by construction and say
    nothing about the noise; a warning is logged. Use many frames.
    """
    A = _rot(R_WB, "R_WB")
    X = _rot(R_BS, "R_BS")
    B = _rot(R_IS, "R_IS")
    try:
        A_WS = A @ X
        A_WS, B = np.broadcast_arrays(A_WS, B)
    except ValueError:
        raise ValueError(f"R_WB {A.shape}, R_BS {X.shape}, R_IS {B.shape}: batch dimensions do not broadcast") from None
    batch = A_WS.shape[:-2]
    w = _weights(weights, batch)
    n = int(np.count_nonzero(w))
    if n == 1:
        log.warning("estimate_R_WI: a single pair determines R_WI exactly; its residual (0) says nothing about the noise")
    M = np.einsum("n,nij,nkj->ik", w.reshape(-1), A_WS.reshape(-1, 3, 3), B.reshape(-1, 3, 3))
    wsum = float(np.sum(w))
    heading = None
    if tilt is None:
        R, s = _svd_rotation(M)
    else:
        Rt = _rot(tilt, "tilt")
        if Rt.shape != (3, 3):
            raise ValueError(f"tilt: expected (3, 3), got {Rt.shape}")
        N = Rt.T @ M
        c, sn = N[0, 0] + N[1, 1], N[1, 0] - N[0, 1]
        if math.hypot(c, sn) <= 1e-6 * wsum:
            raise ValueError("estimate_R_WI: the heading is not determined by these frames (the horizontal parts of "
                             "R_WB R_BS R_IS^T cancel); check the tilt and the sensor data")
        heading = math.atan2(sn, c)
        R = Rt @ rot_z(heading)
        s = np.linalg.svd(M, compute_uv=False)
    res = _angle_deg(A_WS, R @ B)
    rms, med, mx = _stats(res[w > 0])
    return RotationFit(R, res, rms, med, mx, s / max(wsum, 1e-300), n, heading)


def estimate_R_BS(R_WB, R_IS, R_WI=None, *, weights=None) -> RotationFit:
    """``R_BS`` per sensor from a calibration pose or tracked frames: chordal mean over frames.

    R_WB: (T, ..., 3, 3) segment orientations in W of each sensor's segment; R_IS: (T, ..., 3, 3);
    R_WI: (3, 3), default identity (frames aligned by construction). Every frame gives
    ``R_BS = R_WB^T R_WI R_IS``; the result is their chordal L2 mean over axis 0 (frames), shape
    (..., 3, 3), with residuals_deg (T, ...) and rms/median/max per sensor.
    """
    A = _rot(R_WB, "R_WB")
    B = _rot(R_IS, "R_IS")
    Y = np.eye(3) if R_WI is None else _rot(R_WI, "R_WI")
    if Y.shape != (3, 3):
        raise ValueError(f"R_WI: expected (3, 3), got {Y.shape}")
    try:
        A, B = np.broadcast_arrays(A, B)
    except ValueError:
        raise ValueError(f"R_WB {A.shape} and R_IS {B.shape}: batch dimensions do not broadcast") from None
    if A.ndim < 3:
        A, B = A[None], B[None]
    est = np.swapaxes(A, -1, -2) @ Y @ B
    return rotation_mean(est, weights=weights, axis=0)


def _relative_pairs(T: int) -> tuple[np.ndarray, np.ndarray]:
    """Frame pairs (t, u) for relative motions: each frame with frames a third and two thirds of the
    sequence away (long baselines rotate more, so noise matters less), without duplicates."""
    if T < 2:
        return np.zeros(0, int), np.zeros(0, int)
    t = np.arange(T)
    pairs = set()
    for h in {max(1, T // 3), max(1, (2 * T) // 3), 1}:
        for a, b in zip(t.tolist(), ((t + h) % T).tolist()):
            if a != b:
                pairs.add((min(a, b), max(a, b)))
    p = np.array(sorted(pairs))
    return p[:, 0], p[:, 1]


def estimate_R_WI_and_R_BS(R_WB, R_IS, *, weights=None, max_iter: int = 100,
                           min_condition: float = 0.02) -> HandEyeFit:
    """Joint ``R_WI`` and per-sensor ``R_BS`` from tracked frames (``AX = YB``; see the module docstring).

    R_WB: (T, S, 3, 3) orientation in W of each sensor's segment per frame; R_IS: (T, S, 3, 3)
    (a (T, 3, 3) input means one sensor). weights: optional (T, S).
    min_condition: the ratio of the second to the first singular value of the rotation-axis scatter
    below which ``R_WI`` counts as undetermined (motion about a single axis) and ValueError is raised.
    Needs T >= 2 frames with rotations about at least two different axes across the sensors.
    """
    check_int(max_iter, "max_iter", 1)
    A = _rot(R_WB, "R_WB")
    B = _rot(R_IS, "R_IS")
    if A.ndim == 3:
        A = A[:, None]
    if B.ndim == 3:
        B = B[:, None]
    if A.ndim != 4 or A.shape != B.shape:
        raise ValueError(f"R_WB and R_IS: expected the same shape (T, S, 3, 3), got {R_WB.shape if hasattr(R_WB, 'shape') else A.shape} "
                         f"and {B.shape}")
    T, S = A.shape[:2]
    w = _weights(weights, (T, S))
    if T < 2:
        raise ValueError(f"estimate_R_WI_and_R_BS: got {T} frame; with R_BS unknown, R_WI needs at least two frames "
                         "with different orientations (rotations about two different axes)")
    t_idx, u_idx = _relative_pairs(T)
    # Axis pairs: log(A_u A_t^T) = R_WI log(B_u B_t^T), per sensor.
    alpha = log_so3(A[u_idx] @ np.swapaxes(A[t_idx], -1, -2)).reshape(-1, 3)
    beta = log_so3(B[u_idx] @ np.swapaxes(B[t_idx], -1, -2)).reshape(-1, 3)
    wp = np.minimum(w[u_idx], w[t_idx]).reshape(-1)
    M = np.einsum("n,ni,nj->ij", wp, alpha, beta)
    Y, s = _svd_rotation(M)
    condition = float(s[1] / s[0]) if s[0] > 0 else 0.0
    if condition < min_condition:
        raise ValueError(f"estimate_R_WI_and_R_BS: the segments rotate about (nearly) one axis only (axis scatter "
                         f"s2/s1 = {condition:.2g} < {min_condition:g}); R_WI is not determined. Use frames that turn "
                         "the segments about at least two different axes")
    # Alternate the two exact chordal least-squares steps.
    X = None
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 -- the count is reported after the loop
        X_new, _ = _svd_rotation(np.einsum("ts,tsji,jk,tskl->sil", w, A, Y, B))  # R_BS = mean A^T Y B
        Y_new, _ = _svd_rotation(np.einsum("ts,tsij,sjk,tslk->il", w, A, X_new, B))  # R_WI = mean A X B^T
        dY = float(geodesic_angle(Y, Y_new))
        dX = 0.0 if X is None else float(np.max(geodesic_angle(X, X_new)))
        X, Y = X_new, Y_new
        if dY < _ALT_TOL and dX < _ALT_TOL:
            break
    assert X is not None  # max_iter >= 1
    res = _angle_deg(A @ X[None], Y @ B)
    mask = w > 0
    rms = float(np.sqrt(np.mean(res[mask] ** 2)))
    per = np.sqrt(np.sum(np.where(mask, res**2, 0.0), axis=0) / np.maximum(mask.sum(axis=0), 1))
    return HandEyeFit(Y, X, res, rms, per, condition, it, int(alpha.shape[0]))
