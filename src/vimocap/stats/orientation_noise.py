"""Orientation noise as a von Mises-Fisher distribution on the unit quaternions S^3.

A noisy orientation is ``q ~ vMF(q_mean, kappa)`` on S^3, sign-aligned with ``q_mean``
(docs/design.md §5). Its error angle is the rotation angle of ``q_mean^-1 * q``,
``theta = 2 arccos(|w|)`` with ``w = q_mean^T q``, in [0, pi]. The noise is isotropic:
S^3 is bi-invariant, so ``q_mean^-1 * q`` and ``q * q_mean^-1`` are both vMF around the
identity, and "body-frame" and "world-frame" noise are the same distribution.

Convention: quaternions are scalar-first ``(w, x, y, z)``; ``sigma`` is the RMS of
``theta`` in radians (not a per-axis standard deviation). For small sigma,
``kappa ~ 12 / sigma^2``: for large kappa ``1 - w ~ Gamma(3/2, 1/kappa)`` and
``theta^2 ~ 8 (1 - w)``, so ``E[theta^2] ~ 12 / kappa`` (more precisely
``12 / kappa + 2 / kappa^2``, i.e. ``kappa ~ 12 / sigma^2 + 1/6``, within 0.1 % of the exact
value for sigma <= 1 rad). The exact relation is computed here by quadrature.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy import integrate, optimize

from vimocap._validate import as_float_array, check_finite
from vimocap.geometry import is_rotation_matrix, matrix_to_quat, quat_align_sign, quat_to_matrix
from vimocap.stats._checks import broadcast_shapes_named, check_directions, check_kappa
from vimocap.stats.vmf import vmf_sample

__all__ = [
    "RMS_ANGLE_UNIFORM",
    "rms_angle_from_kappa",
    "kappa_from_rms_angle",
    "quat_align_to_mean",
    "sample_rotation_noise",
]

#: RMS rotation angle (rad) of uniformly random rotations (kappa = 0): sqrt(pi^2/3 + 2) ~ 2.30.
RMS_ANGLE_UNIFORM = math.sqrt(math.pi**2 / 3.0 + 2.0)

_QUAD = dict(epsabs=0.0, epsrel=1e-12, limit=200)
# e^-80 ~ 1e-35: the density beyond kappa (1 - w) = 80 does not matter.
_S_MAX = 80.0
# Tolerance on R^T R = I for rotation matrices given as the mean.
_ROTATION_TOL = 1e-6


def _theta_sq(t: float) -> float:
    """Squared rotation angle for ``t = 1 - w``: ``theta = 2 arccos|1 - t|``, written via
    ``arccos(1 - t) = 2 arcsin(sqrt(t / 2))`` so small angles keep full precision."""
    half = 2.0 * math.asin(math.sqrt(0.5 * min(t, 2.0)))
    theta = 2.0 * half if t <= 1.0 else 2.0 * (math.pi - half)
    return theta * theta


def _alg_quad(f, a: float, b: float, alpha: float, beta: float) -> float:
    """``int_a^b f(x) (x - a)^alpha (b - x)^beta dx`` (QAWS handles the sqrt endpoints)."""
    return integrate.quad(f, a, b, weight="alg", wvar=(alpha, beta), **_QUAD)[0]


@functools.lru_cache(maxsize=4096)
def _mean_sq_angle(kappa: float) -> float:
    """E[theta^2] under the density of w on S^3, ``~ exp(kappa w) sqrt(1 - w^2)``."""
    if kappa == 0.0:
        return math.pi**2 / 3.0 + 2.0
    if kappa < 1.0:
        # In t = 1 - w on [0, 2]: exp(-kappa t) sqrt(t) sqrt(2 - t); split where theta folds (t = 1).
        def lo(t, sq):
            return math.exp(-kappa * t) * math.sqrt(2.0 - t) * (_theta_sq(t) if sq else 1.0)

        def hi(t, sq):
            return math.exp(-kappa * t) * math.sqrt(t) * (_theta_sq(t) if sq else 1.0)

        num, den = (
            _alg_quad(functools.partial(lo, sq=sq), 0.0, 1.0, 0.5, 0.0)
            + _alg_quad(functools.partial(hi, sq=sq), 1.0, 2.0, 0.0, 0.5)
            for sq in (True, False)
        )
        return num / den

    # In s = kappa t, so the width of the peak is O(1) for any kappa (constant factors cancel).
    def lo_s(s, sq):
        t = s / kappa
        return math.exp(-s) * math.sqrt(2.0 - t) * (_theta_sq(t) if sq else 1.0)

    def hi_s(s, sq):
        t = s / kappa
        return math.exp(-s) * math.sqrt(t) * (_theta_sq(t) if sq else 1.0)

    s1 = min(kappa, _S_MAX)
    num = _alg_quad(lambda s: lo_s(s, True), 0.0, s1, 0.5, 0.0)
    den = _alg_quad(lambda s: lo_s(s, False), 0.0, s1, 0.5, 0.0)
    if kappa < _S_MAX:
        num += _alg_quad(lambda s: hi_s(s, True), kappa, 2.0 * kappa, 0.0, 0.5)
        den += _alg_quad(lambda s: hi_s(s, False), kappa, 2.0 * kappa, 0.0, 0.5)
    return num / den


def rms_angle_from_kappa(kappa) -> np.ndarray:
    """RMS rotation angle (rad) of ``q_mean^-1 * q`` for ``q ~ vMF(q_mean, kappa)`` on S^3.

    kappa: (...) finite, >= 0. Returns (...) in (0, RMS_ANGLE_UNIFORM]; decreasing in kappa,
    ``~ sqrt(12 / kappa)`` for large kappa. Exact (1-D adaptive quadrature over ``w``).
    """
    k = check_kappa(kappa)
    flat = np.array([math.sqrt(_mean_sq_angle(float(v))) for v in k.reshape(-1)])
    return flat.reshape(k.shape)


@functools.lru_cache(maxsize=4096)
def _kappa_from_rms(sigma: float) -> float:
    if sigma >= RMS_ANGLE_UNIFORM:
        return 0.0

    def f(u):
        return math.sqrt(_mean_sq_angle(math.exp(u))) - sigma

    guess = math.log(12.0 / (sigma * sigma))
    hi = guess + 0.7
    while f(hi) > 0.0:
        hi += 1.4
    lo = guess - 0.7
    while f(lo) < 0.0:
        lo -= 1.4
        if lo < math.log(1e-30):
            # sigma is within rounding of the uniform limit.
            return 0.0
    return math.exp(optimize.brentq(f, lo, hi, xtol=1e-14, rtol=1e-15, maxiter=200))


def kappa_from_rms_angle(sigma_rad) -> np.ndarray:
    """The S^3 concentration kappa whose RMS rotation angle is ``sigma_rad``.

    sigma_rad: (...) radians, in (0, RMS_ANGLE_UNIFORM] (~2.30 rad; the uniform limit gives
    kappa = 0). Returns (...) kappa. Monotone inversion of :func:`rms_angle_from_kappa` with a
    bracketing root finder in ``log kappa``; ``kappa ~ 12 / sigma^2`` for small sigma
    (e.g. 2 deg -> ~9.85e3, 10 deg -> ~394).
    """
    s = _check_sigma(sigma_rad, allow_zero=False)
    flat = np.array([_kappa_from_rms(float(v)) for v in s.reshape(-1)])
    return flat.reshape(s.shape)


def _check_sigma(sigma_rad, *, allow_zero: bool) -> np.ndarray:
    s = as_float_array(sigma_rad, "sigma_rad")
    check_finite(s, "sigma_rad")
    low_bad = (s < 0) if allow_zero else (s <= 0)
    bad = low_bad | (s > RMS_ANGLE_UNIFORM)
    if np.any(bad):
        lower = "[0" if allow_zero else "(0"
        raise ValueError(f"sigma_rad: expected RMS angles in {lower}, {RMS_ANGLE_UNIFORM:.6f}] rad "
                         f"(the upper end is uniform noise), got {s[bad].flat[0]!r}")
    return s


def quat_align_to_mean(q_wxyz, mean_wxyz) -> np.ndarray:
    """Flip the sign of each quaternion into the hemisphere of the mean (``q . mean >= 0``).

    q_wxyz: (..., 4), mean_wxyz: (..., 4), broadcast; both finite and non-zero. Returns the
    broadcast (..., 4) array; norms are kept (q and -q are the same rotation).
    """
    q = as_float_array(q_wxyz, "q_wxyz")
    if q.ndim < 1 or q.shape[-1] != 4:
        raise ValueError(f"q_wxyz: expected shape (..., 4), got {q.shape}")
    check_finite(q, "q_wxyz")
    mean = check_directions(mean_wxyz, "mean_wxyz")
    if mean.shape[-1] != 4:
        raise ValueError(f"mean_wxyz: expected shape (..., 4), got {mean.shape}")
    broadcast_shapes_named({"q_wxyz": q.shape[:-1], "mean_wxyz": mean.shape[:-1]})
    return quat_align_sign(q, mean)


def sample_rotation_noise(mean, sigma_rad, size=None, rng=None, *, as_matrix: bool | None = None) -> np.ndarray:
    """Noisy orientations drawn from vMF on S^3 around a mean orientation.

    Parameters
    ----------
    mean : (..., 3, 3) rotation matrices or (..., 4) quaternions (w, x, y, z)
        The mean orientation(s), e.g. measured ``R_WS`` per sensor. Quaternions are
        normalised; matrices must be rotations to 1e-6.
    sigma_rad : float or (...) array
        RMS rotation angle of the noise in radians, in [0, RMS_ANGLE_UNIFORM], broadcast
        against the batch of ``mean``; 0 returns the mean exactly.
    size : None, int or tuple
        Draws per mean: output batch is ``size + batch`` (see :func:`vimocap.stats.vmf_sample`).
    rng : None, seed or numpy.random.Generator
    as_matrix : bool or None
        Return matrices ``(..., 3, 3)`` (True) or quaternions ``(..., 4)`` (False);
        None returns the representation of ``mean``.

    Returns
    -------
    ``size + batch + (3, 3)`` or ``size + batch + (4,)``. Quaternions are unit and lie in the
    hemisphere of the mean quaternion (``matrix_to_quat(mean)``, ``w >= 0``, for matrix input).
    """
    a = as_float_array(mean, "mean")
    if a.ndim >= 2 and a.shape[-2:] == (3, 3):
        check_finite(a, "mean")
        ok = is_rotation_matrix(a, tol=_ROTATION_TOL)
        if not np.all(ok):
            first = tuple(int(i) for i in np.argwhere(~ok)[0]) if a.ndim > 2 else ()
            raise ValueError(f"mean: expected rotation matrices (R^T R = I, det R = 1, to {_ROTATION_TOL:g}), "
                             f"got a non-rotation at index {first}")
        q_mean = matrix_to_quat(a)
        matrix_in = True
    elif a.ndim >= 1 and a.shape[-1] == 4:
        q_mean = check_directions(a, "mean")
        matrix_in = False
    else:
        raise ValueError(f"mean: expected (..., 3, 3) rotation matrices or (..., 4) quaternions (w, x, y, z), "
                         f"got shape {a.shape}")
    s = _check_sigma(sigma_rad, allow_zero=True)
    broadcast_shapes_named({"mean": q_mean.shape[:-1], "sigma_rad": s.shape})
    exact = s == 0
    kappa = np.zeros(s.shape)
    if np.any(~exact):
        kappa[~exact] = kappa_from_rms_angle(s[~exact])
    q = vmf_sample(q_mean, kappa, size, rng)
    if np.any(exact):
        q = np.where(exact[..., None], q_mean, q)
    q = quat_align_sign(q, q_mean)
    want_matrix = matrix_in if as_matrix is None else bool(as_matrix)
    return quat_to_matrix(q) if want_matrix else q
