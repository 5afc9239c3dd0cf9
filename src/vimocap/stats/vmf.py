"""The von Mises-Fisher distribution on S^(d-1): exact sampling (Wood 1994) and density.

``f(x; mu, kappa) = C_d(kappa) exp(kappa mu^T x)`` for unit ``x, mu`` in R^d, with
``C_d(k) = k^(d/2-1) / ((2 pi)^(d/2) I_(d/2-1)(k))``. ``d = 3`` is the sphere S^2,
``d = 4`` the unit quaternions S^3 (sensor-orientation noise, docs/design.md §5).

Convention: ``d`` is the length of the vectors (the ambient dimension), not the
dimension of the sphere. Means need not be unit length: they are normalised (a zero
mean raises). A batch of means ``(..., d)`` broadcasts against a kappa ``(...)``.
Sampling is exact for every kappa in [0, 1e6] (and beyond): ``t = 1 - mu^T x`` is
sampled directly, so at kappa = 1e6 (angles ~ 1e-3 rad) it keeps full relative precision.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from vimocap._validate import as_float_array, as_rng, check_finite
from vimocap.stats import _vmf_kernels as K
from vimocap.stats._checks import broadcast_shapes_named, check_directions, check_kappa, check_size
from vimocap.stats.bessel import _log_norm_plus_kappa

__all__ = ["vmf_sample", "vmf_logpdf", "vmf_pdf"]

log = logging.getLogger(__name__)

# Wood's sampler accepts at least ~65 % of its candidates for every d and kappa, so the
# number of rounds is ~log(n) / log(3); running into this cap means something is broken.
_MAX_ROUNDS = 200
# Points given to the density may be off the sphere by rounding drift, not more.
_SPHERE_TOL = 1e-6


def vmf_sample(mean, kappa, size=None, rng=None) -> np.ndarray:
    """Exact samples of vMF(mean, kappa) on the unit sphere S^(d-1) in R^d.

    Parameters
    ----------
    mean : (..., d) array, d >= 2
        Mean direction(s); finite and non-zero, normalised here. A batch of means
        ``(...)`` draws independently around each (e.g. one per sensor).
    kappa : float or (...) array
        Concentration(s), finite and >= 0, broadcast against the batch of ``mean``.
        ``kappa = 0`` is the uniform distribution.
    size : None, int or tuple of int
        Number of draws per mean: the output is ``size + batch + (d,)`` where ``batch``
        is the broadcast of ``mean.shape[:-1]`` and ``kappa.shape``. ``None`` draws one
        per mean: ``batch + (d,)`` (so ``(d,)`` for a single mean). Example: means
        ``(n_sensors, 4)`` and ``size=n_particles`` give ``(n_particles, n_sensors, 4)``.
    rng : None, int seed, SeedSequence or numpy.random.Generator
        Random source; a Generator is advanced in place, a seed gives reproducible draws.

    Returns
    -------
    (size + batch + (d,)) float64 array of unit vectors.

    Notes
    -----
    ``w = mu^T x`` is drawn by the closed-form inverse CDF on S^2 and by Wood's (1994)
    rejection sampler otherwise (stable form of b, x0, c), then a uniform tangent
    direction is rotated from e1 to ``mu`` by a Householder reflection.
    """
    mu = check_directions(mean, "mean")
    k = check_kappa(kappa)
    d = mu.shape[-1]
    shape_size = check_size(size)
    gen = as_rng(rng)
    batch = broadcast_shapes_named({"mean": mu.shape[:-1], "kappa": k.shape})
    mu_m = np.ascontiguousarray(np.broadcast_to(mu, batch + (d,)).reshape(-1, d))
    k_m = np.ascontiguousarray(np.broadcast_to(k, batch).reshape(-1))
    n = math.prod(shape_size) * k_m.shape[0]
    return _sample_flat(mu_m, k_m, n, gen).reshape(shape_size + batch + (d,))


def _sample_flat(mu_m: np.ndarray, k_m: np.ndarray, n: int, gen: np.random.Generator,
                 use_numba: bool = True) -> np.ndarray:
    """n samples -> (n, d); sample ``i`` is drawn around ``mu_m[i % M]`` with ``k_m[i % M]``.

    Random numbers are drawn here, in the same order for both paths;
    ``use_numba=False`` runs the NumPy reference kernels instead of the numba ones.
    """
    d = mu_m.shape[1]
    if n == 0:
        return np.empty((0, d))
    M = k_m.shape[0]

    def per_sample():  # mean index of every sample, for the NumPy reference path only
        return np.arange(n) % M

    if d == 3:
        u = gen.random((n, 2))
        if use_numba:
            out = np.empty((n, 3))
            K.s2_sample_numba(u, k_m, mu_m, out)
            return out
        j = per_sample()
        return K.assemble_numpy(K.s2_t_numpy(u[:, 0], k_m[j]), K.s2_tangent_numpy(u[:, 1]), mu_m[j])
    t = _wood_t(K.WoodConstants(k_m, d), n, d, gen, use_numba)
    if d == 4:
        u = gen.random((n, 2))
        if use_numba:
            out = np.empty((n, 4))
            K.s3_assemble_numba(t, u, mu_m, out)
            return out
        return K.assemble_numpy(t, K.s3_tangent_numpy(u), mu_m[per_sample()])
    if d == 2:
        v = np.where(gen.random((n, 1)) < 0.5, -1.0, 1.0)
    else:
        v = _uniform_sphere(gen, n, d - 1)
    if use_numba:
        out = np.empty((n, d))
        K.assemble_numba(t, v, mu_m, out)
        return out
    return K.assemble_numpy(t, v, mu_m[per_sample()])


def _uniform_sphere(gen: np.random.Generator, n: int, m: int) -> np.ndarray:
    """(n, m) uniform unit vectors (normalised Gaussians; an all-zero draw has probability 0)."""
    g = gen.standard_normal((n, m))
    norm = np.linalg.norm(g, axis=-1, keepdims=True)
    zero = norm[:, 0] == 0
    if np.any(zero):
        g[zero] = 0.0
        g[zero, 0] = 1.0
        norm[zero] = 1.0
    return g / norm


def _wood_t(c: K.WoodConstants, n: int, d: int, gen: np.random.Generator, use_numba: bool) -> np.ndarray:
    """``t = 1 - mu^T x`` for n samples by Wood's rejection sampler (sample i uses mean i % M)."""
    M = c.kappa.shape[0]
    t = np.empty(n)
    idx = np.arange(n)
    half = 0.5 * (d - 1)
    for rounds in range(1, _MAX_ROUNDS + 1):
        m = idx.shape[0]
        acc = np.empty(m, dtype=np.bool_)
        if d == 4:
            u = gen.random((m, 3))
            if use_numba:
                K.s3_wood_numba(u, idx, c.kappa, c.b, c.c1, c.c2, c.log_c2, t, acc)
            else:
                j = idx % M
                tc, acc = K.s3_wood_numpy(u, c.kappa[j], c.b[j], c.c1[j], c.c2[j], c.log_c2[j])
                t[idx[acc]] = tc[acc]
        else:
            z = gen.beta(half, half, m)
            u = gen.random(m)
            if use_numba:
                K.wood_numba(z, u, idx, c.kappa, c.b, c.c1, c.log_c2, c.dm1, t, acc)
            else:
                j = idx % M
                tc, acc = K.wood_numpy(z, u, c.kappa[j], c.b[j], c.c1[j], c.log_c2[j], c.dm1)
                t[idx[acc]] = tc[acc]
        idx = idx[~acc]
        if idx.shape[0] == 0:
            log.debug("vmf: %d samples on S^%d in %d rejection rounds", n, d - 1, rounds)
            return t
    raise RuntimeError(f"vmf_sample: Wood rejection sampler did not finish after {_MAX_ROUNDS} rounds "
                       f"({idx.shape[0]} of {n} samples left); this is a bug")


def vmf_logpdf(x, mean, kappa) -> np.ndarray:
    """Log density of vMF(mean, kappa) at unit vectors ``x``, w.r.t. the surface measure.

    x: (..., d) points on S^(d-1) (norm within 1e-6 of 1; they are renormalised),
    mean: (..., d) finite non-zero (normalised here), kappa: (...) finite >= 0; all
    broadcast. Returns (...) float64. ``log C_d(kappa) - kappa (1 - mu^T x)`` is
    evaluated without overflow for large kappa (1e6 and beyond); ``kappa = 0`` gives
    ``-log(area(S^(d-1)))``.
    """
    xa = as_float_array(x, "x")
    if xa.ndim < 1:
        raise ValueError(f"x: expected shape (..., d), got {xa.shape}")
    check_finite(xa, "x")
    mu = check_directions(mean, "mean")
    k = check_kappa(kappa)
    d = mu.shape[-1]
    if xa.shape[-1] != d:
        raise ValueError(f"x: expected shape (..., {d}) to match mean, got {xa.shape}")
    norm = np.linalg.norm(xa, axis=-1, keepdims=True)
    off = np.abs(norm - 1.0) > _SPHERE_TOL
    if np.any(off):
        first = tuple(int(i) for i in np.argwhere(off[..., 0])[0])
        raise ValueError(f"x: expected unit vectors (|norm - 1| <= {_SPHERE_TOL:g}), "
                         f"got norm {float(norm[first][0]):.9g} at index {first}")
    xa = xa / norm
    broadcast_shapes_named({"x": xa.shape[:-1], "mean": mu.shape[:-1], "kappa": k.shape})
    # 1 - mu^T x = |x - mu|^2 / 2 for unit vectors: no cancellation when x is near mu.
    t = 0.5 * np.sum((xa - mu) ** 2, axis=-1)
    return _log_norm_plus_kappa(k, d) - k * t


def vmf_pdf(x, mean, kappa) -> np.ndarray:
    """Density of vMF(mean, kappa) at ``x``: ``exp(vmf_logpdf(x, mean, kappa))``; shapes as there."""
    return np.exp(vmf_logpdf(x, mean, kappa))
