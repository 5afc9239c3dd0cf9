"""Paden-Kahan subproblems, batched over any leading dimensions.

Every axis passes through the origin (move the joint centre there first). Axes
are normalised; zero-length axes raise ``ValueError``. Each function returns a
named tuple with the solutions, their ``count`` and an ``is_ls`` flag: where no
exact solution exists the least-squares one is returned with ``is_ls`` set,
never an exception and never NaN in a solution slot. Slots past ``count`` hold NaN.

Convention: ``rot(k, theta)`` is the right-handed rotation by ``theta`` radians
about the unit axis ``k`` (``exp(theta * hat(k))``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from vimocap._validate import broadcast_batch, check_unit_axes, check_vectors

__all__ = [
    "Subproblem1Result",
    "Subproblem2Result",
    "Subproblem3Result",
    "Subproblem4Result",
    "subproblem1",
    "subproblem2",
    "subproblem3",
    "subproblem4",
    "EXACT_TOL",
]

#: Relative tolerance under which a residual counts as rounding, not as "no exact solution".
EXACT_TOL = 1e-10
#: Relative tolerance on the squared height of the SP2 intersection below which two
#: circles count as tangent (one solution). Clamping there moves the solution by at most
#: about half this value, so exact solutions keep an FK error below 1e-12.
TANGENT_TOL = 1e-13
#: SP2 heights below this (relative to unit vectors) merge two solutions into one: the
#: circles are tangent to rounding, as at the gimbal lock of a 3-DoF joint.
LOCK_TOL = 1e-12
#: Two axes closer to parallel than this (sine of their angle) cannot define SP2.
PARALLEL_TOL = 1e-9


class Subproblem1Result(NamedTuple):
    theta: np.ndarray  #: (...) radians
    #: (...) int, always 1
    count: np.ndarray  # type: ignore[assignment]  # shadows tuple.count; the name is public API
    is_ls: np.ndarray  #: (...) bool


class Subproblem2Result(NamedTuple):
    theta1: np.ndarray  #: (..., 2) radians, pairs with theta2
    theta2: np.ndarray  #: (..., 2)
    #: (...) int, 1 or 2
    count: np.ndarray  # type: ignore[assignment]  # shadows tuple.count; the name is public API
    is_ls: np.ndarray  #: (...) bool


class Subproblem3Result(NamedTuple):
    theta: np.ndarray  #: (..., 2)
    #: (...) int, 1 or 2
    count: np.ndarray  # type: ignore[assignment]  # shadows tuple.count; the name is public API
    is_ls: np.ndarray  #: (...) bool


Subproblem4Result = Subproblem3Result


def _dot(a, b):
    return np.sum(a * b, axis=-1)


def _norm(a):
    return np.linalg.norm(a, axis=-1)


def _scale(*vecs):
    return np.maximum(1.0, np.max(np.stack([_norm(v) for v in vecs], axis=0), axis=0))


def _sp1(k, p, q):
    """theta, is_ls for unit k; inputs already broadcast."""
    kp = _dot(k, p)
    kq = _dot(k, q)
    pp = p - k * kp[..., None]
    qq = q - k * kq[..., None]
    # atan2(0, 0) = 0: a point on the axis gives theta = 0, the least-squares choice as any other.
    theta = np.arctan2(_dot(k, np.cross(pp, qq)), _dot(pp, qq))
    tol = EXACT_TOL * _scale(p, q)
    is_ls = (np.abs(_norm(pp) - _norm(qq)) > tol) | (np.abs(kp - kq) > tol)
    return theta, is_ls


def subproblem1(k, p, q) -> Subproblem1Result:
    """Subproblem 1: the angle ``theta`` with ``rot(k, theta) p = q``.

    With ``p' = p - k k^T p`` and ``q' = q - k k^T q``::

        theta = atan2(k^T (p' x q'), p'^T q')

    solvable exactly when ``|p'| = |q'|`` and ``k^T p = k^T q``; otherwise ``theta``
    minimises ``|rot(k, theta) p - q|`` and ``is_ls`` is set. A point on the axis
    (``p' = 0``) gives ``theta = 0``.

    k, p, q: (..., 3), broadcast; k is normalised. Returns theta (...), count (...) = 1, is_ls (...).
    """
    k = check_unit_axes(k, "k")
    p = check_vectors(p, "p")
    q = check_vectors(q, "q")
    (k, p, q), batch = broadcast_batch((k, 1), (p, 1), (q, 1), names=("k", "p", "q"))
    theta, is_ls = _sp1(k, p, q)
    return Subproblem1Result(theta, np.ones(batch, dtype=np.int64), is_ls)


def _sp2_disc(k1, k2, c12, s, pz, r, a, q):
    """Squared SP2 height ``h^2``, from whichever circle is smaller.

    ``h^2 = r^2 - a^2`` on the circle of ``p`` about ``k2`` and ``= |q'|^2 - cv^2`` on the
    circle of ``q`` about ``k1`` (``q'`` orthogonal to ``k1``, ``cv`` the intersection's
    coordinate along ``v = (k2 - (k1^T k2) k1) / s``). Both are factored as
    ``(x - y)(x + y)``. When ``q`` nears the ``k1`` axis (gimbal lock of a 3-DoF joint),
    ``a`` comes from ``k1^T q ~ 1`` and the first form loses the tiny radius to rounding
    (an FK error ~1e-8); the second keeps it.
    """
    v = (k2 - c12[..., None] * k1) / s[..., None]
    n = np.cross(k1, k2) / s[..., None]
    qv, qn = _dot(q, v), _dot(q, n)
    rq = np.sqrt(qv * qv + qn * qn)
    cv = np.abs(pz * s - a * c12)
    aa = np.abs(a)
    return np.where(rq < r, (rq - cv) * (rq + cv), (r - aa) * (r + aa))


def subproblem2(k1, k2, p, q) -> Subproblem2Result:
    """Subproblem 2: angles with ``rot(k1, theta1) rot(k2, theta2) p = q`` for intersecting axes.

    Find ``c = rot(k2, theta2) p = rot(k1, -theta1) q``. In the orthonormal frame
    ``(k2, u, n)`` with ``u = (k1 - (k1^T k2) k2) / s``, ``n = (k1 x k2) / s``,
    ``s = |k1 x k2|``, the point is ``c = (k2^T p) k2 + a u + h m`` where ``m = k2 x u``::

        a = (k1^T q - (k1^T k2)(k2^T p)) / s
        h = +-sqrt((r - a)(r + a)),   r = |k2 x p|

    (the factored form of ``r^2 - a^2`` keeps precision near tangency, i.e. at gimbal
    lock in :func:`three_axis_ik`). ``h^2 > 0``: two solutions; ``h^2 = 0`` (tangent
    circles): one; ``h^2 < 0``: the circles do not meet and the least-squares pair (the
    closest points of the two circles, ``h = 0``, ``a`` clipped to ``+-r``) is returned with
    ``is_ls``. Then ``theta2 = SP1(k2, p -> c)`` and ``theta1 = -SP1(k1, q -> c)``.
    ``p`` and ``q`` of different lengths have no exact solution: both are normalised,
    the directions solved and ``is_ls`` set.

    k1, k2, p, q: (..., 3), broadcast; axes normalised; ``k1`` parallel to ``k2`` raises.
    Returns theta1, theta2 (..., 2) (pairs), count (...) 1 or 2, is_ls (...).
    """
    k1 = check_unit_axes(k1, "k1")
    k2 = check_unit_axes(k2, "k2")
    p = check_vectors(p, "p")
    q = check_vectors(q, "q")
    (k1, k2, p, q), batch = broadcast_batch((k1, 1), (k2, 1), (p, 1), (q, 1), names=("k1", "k2", "p", "q"))
    cr = np.cross(k1, k2)
    s = _norm(cr)
    if np.any(s < PARALLEL_TOL):
        raise ValueError("k1, k2: axes are parallel (|k1 x k2| < 1e-9); subproblem 2 needs distinct axes")
    np_, nq = _norm(p), _norm(q)
    len_ls = np.abs(np_ - nq) > EXACT_TOL * _scale(p, q)
    # Lengths cannot change under rotation: solve for directions; zero vectors stay zero.
    ph = p / np.where(np_ > 0, np_, 1.0)[..., None]
    qh = q / np.where(nq > 0, nq, 1.0)[..., None]
    c12 = _dot(k1, k2)
    u = (k1 - c12[..., None] * k2) / s[..., None]
    m = np.cross(k2, u)
    pz = _dot(k2, ph)
    pu, pm = _dot(ph, u), _dot(ph, m)
    r = np.sqrt(pu * pu + pm * pm)
    a = (_dot(k1, qh) - c12 * pz) / s
    disc = _sp2_disc(k1, k2, c12, s, pz, r, a, qh)
    meet = disc >= -TANGENT_TOL
    h = np.sqrt(np.maximum(disc, 0.0))
    a_c = np.where(meet, a, np.clip(a, -r, r))
    count = np.where(meet & (h > LOCK_TOL), 2, 1)
    th1 = np.full(batch + (2,), np.nan)
    th2 = np.full(batch + (2,), np.nan)
    for j, sign in enumerate((1.0, -1.0)):
        c = pz[..., None] * k2 + a_c[..., None] * u + (sign * h)[..., None] * m
        t2, _ = _sp1(k2, ph, c)
        t1, _ = _sp1(k1, qh, c)
        keep = j < count
        th2[..., j] = np.where(keep, t2, np.nan)
        th1[..., j] = np.where(keep, -t1, np.nan)
    is_ls = ~meet | len_ls
    return Subproblem2Result(th1, th2, count.astype(np.int64), is_ls)


def subproblem3(k, p, q, d) -> Subproblem3Result:
    """Subproblem 3 (cone and sphere): ``theta`` with ``|q - rot(k, theta) p| = d``.

    ``rot(k, theta) p`` sweeps a circle (a cone's rim); the solutions are where it meets
    the sphere of radius ``d`` about ``q``. With ``p', q'`` the components of ``p, q``
    orthogonal to ``k`` and ``d'^2 = d^2 - (k^T (p - q))^2``::

        theta = SP1(k, p -> q) +- acos((|p'|^2 + |q'|^2 - d'^2) / (2 |p'| |q'|))

    Example: a knee angle from a hip-ankle distance (``k`` the knee axis, ``p`` the ankle
    and ``q`` the hip relative to the knee centre). Where the sphere misses the circle,
    the least-squares ``theta`` (nearest or farthest point of the circle) is returned with
    ``is_ls``; where ``p'`` or ``q'`` vanish, every ``theta`` gives the same distance and
    ``theta = 0`` is returned (``is_ls`` if that distance is not ``d``).

    k, p, q: (..., 3); d: (...) metres, >= 0. Returns theta (..., 2), count, is_ls.
    """
    k = check_unit_axes(k, "k")
    p = check_vectors(p, "p")
    q = check_vectors(q, "q")
    d = np.asarray(d, dtype=np.float64)
    if not np.all(np.isfinite(d)) or np.any(d < 0):
        raise ValueError("d: expected finite distances >= 0")
    (k, p, q, d), _batch = broadcast_batch((k, 1), (p, 1), (q, 1), (d, 0), names=("k", "p", "q", "d"))
    kp, kq = _dot(k, p), _dot(k, q)
    pp = p - k * kp[..., None]
    qq = q - k * kq[..., None]
    npp, nqq = _norm(pp), _norm(qq)
    theta0 = np.arctan2(_dot(k, np.cross(pp, qq)), _dot(pp, qq))
    dz = kp - kq
    dprime2 = d * d - dz * dz
    denom = 2.0 * npp * nqq
    degenerate = denom <= (EXACT_TOL * _scale(p, q)) ** 2
    cosphi = (npp * npp + nqq * nqq - dprime2) / np.where(degenerate, 1.0, denom)
    tol = EXACT_TOL * _scale(p, q)
    # Out-of-range cosines by more than rounding mean no intersection.
    rel_tol = tol / np.maximum(np.where(degenerate, 1.0, npp * nqq), tol)
    out = np.abs(cosphi) > 1.0 + rel_tol
    th, count = _plus_minus(theta0, np.arccos(np.clip(cosphi, -1.0, 1.0)), out, degenerate)
    # With p' or q' zero the distance is the same for every theta.
    dist_deg = np.sqrt(dz * dz + npp * npp + nqq * nqq)
    is_ls = np.where(degenerate, np.abs(dist_deg - d) > tol, out)
    return Subproblem3Result(th, count, is_ls)


def subproblem4(k, p, h, d) -> Subproblem4Result:
    """Subproblem 4 (cone and plane): ``theta`` with ``h^T rot(k, theta) p = d``.

    With ``rot(k, theta) p = k k^T p + cos(theta) p' + sin(theta) (k x p)``::

        A cos(theta) + B sin(theta) = C,  A = h^T p',  B = h^T (k x p),  C = d - (h^T k)(k^T p)
        theta = atan2(B, A) +- acos(C / sqrt(A^2 + B^2))

    Where the plane misses the circle, the least-squares ``theta`` (the point of the
    circle nearest the plane) is returned with ``is_ls``; where ``A = B = 0`` the value
    does not depend on ``theta`` and ``theta = 0`` is returned.

    k, p, h: (..., 3) (k and h normalised); d: (...). Returns theta (..., 2), count, is_ls.
    """
    k = check_unit_axes(k, "k")
    h = check_unit_axes(h, "h")
    p = check_vectors(p, "p")
    d = np.asarray(d, dtype=np.float64)
    if not np.all(np.isfinite(d)):
        raise ValueError("d: expected finite values, found NaN or inf")
    (k, p, h, d), _batch = broadcast_batch((k, 1), (p, 1), (h, 1), (d, 0), names=("k", "p", "h", "d"))
    kp = _dot(k, p)
    pp = p - k * kp[..., None]
    A = _dot(h, pp)
    B = _dot(h, np.cross(k, p))
    C = d - _dot(h, k) * kp
    rho = np.hypot(A, B)
    tol = EXACT_TOL * np.maximum(1.0, np.maximum(_norm(p), np.abs(d)))
    degenerate = rho <= tol
    phi0 = np.arctan2(B, A)
    ratio = C / np.where(degenerate, 1.0, rho)
    out = ~degenerate & (np.abs(C) - rho > tol)
    th, count = _plus_minus(phi0, np.arccos(np.clip(ratio, -1.0, 1.0)), out, degenerate)
    is_ls = np.where(degenerate, np.abs(C) > tol, out)
    return Subproblem3Result(th, count, is_ls)


def _plus_minus(center, half, out, degenerate):
    """Solutions ``center +- half`` (..., 2), one where they coincide, miss or degenerate.

    A miss (``out``) keeps ``center + half`` with ``half`` clipped to 0 or pi: the nearest
    or farthest point of the circle. A degenerate circle gives theta = 0.
    """
    two = ~out & ~degenerate & (half > 0)
    th = np.empty(center.shape + (2,))
    th[..., 0] = np.where(degenerate, 0.0, center + half)
    th[..., 1] = np.where(two, center - half, np.nan)
    return _wrap(th), np.where(two, 2, 1).astype(np.int64)


def _wrap(theta):
    """Wrap to (-pi, pi], leaving NaN slots alone."""
    return np.where(np.isnan(theta), theta, np.pi - np.mod(np.pi - theta, 2.0 * np.pi))
