"""Generalised cross-correlation (GCC) of two tracks with a sub-sample peak.

The correlation is computed with ``scipy.fft`` (zero-padded, so it is linear, not
circular), weighted in frequency, band-limited, searched over a lag range, and its
peak refined to a fraction of a sample by Newton's method on the band-limited
correlation itself (evaluated exactly from the weighted cross-spectrum: no parabola
bias). The confidence is the peak-to-sidelobe ratio (PSR).

Convention: the lag ``L`` (s) of ``correlate(a, b, rate)`` is such that ``b[n] ≈ a[n + L * rate]``:
sample ``n`` of ``b`` shows what ``a`` shows ``L`` seconds after its own sample ``n``.
A ``b`` that starts recording 2 s after ``a`` has ``L = +2``.

Weightings (``weighting=``):

- ``"scot"`` (default): smoothed coherence transform ``1 / (S_aa S_bb)^(beta/2)`` with the
  auto-spectra smoothed over ``smooth_hz``. It whitens like PHAT but its normaliser does not
  depend on the (noisy, reverberant) phase of one bin, which keeps it unbiased in reverberation
  and stable in noise; ``beta < 1`` (PHAT-beta style) keeps a little of the signal's own
  spectral shape, which helps at low SNR.
- ``"phat"``: ``1 / |S_ab|^beta`` per bin (``beta = 1`` is classic GCC-PHAT).
- ``"ml"``: the maximum-likelihood (Hannan-Thomson) weighting ``|g|^2 / ((1 - |g|^2) |S_ab|)``
  with the coherence ``g`` estimated by smoothing the cross-spectrum over ``smooth_hz`` after
  removing the phase of a lag ``center`` known to within ``1 / (4 smooth_hz)``: bins where one
  track is mostly noise (or the reverberation of different rooms) get little weight. It needs the
  lag roughly (the fine stage, after the coarse search); the peak is found twice, the second time
  with the coherence re-estimated around the first peak over ``4 * smooth_hz``.
- ``"none"``: plain cross-correlation.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.fft import irfft, next_fast_len, rfft
from scipy.ndimage import uniform_filter1d

log = logging.getLogger(__name__)

WEIGHTINGS = ("scot", "phat", "ml", "none")


@dataclass(frozen=True)
class Peak:
    """A correlation peak.

    ``lag`` (s, see the module's convention), ``psr`` peak-to-sidelobe ratio (the peak's
    height above the mean of the correlation away from it, in standard deviations of that
    remainder; 0 when there is no peak: silence), ``lag_samples`` the same lag in samples.
    """

    lag: float
    psr: float
    lag_samples: float


def fade(x: np.ndarray, n_fade: int) -> np.ndarray:
    """Raised-cosine fade-in and fade-out of ``n_fade`` samples at both ends (a copy).

    Whitening turns an abrupt start or end into a broadband click that correlates with the
    other track's click; fading the ends removes it.
    """
    y = np.array(x, dtype=np.float64, copy=True)
    n_fade = int(min(n_fade, y.shape[0] // 2))
    if n_fade > 0:
        w = np.sin(0.5 * np.pi * (np.arange(n_fade) + 0.5) / n_fade) ** 2
        y[:n_fade] *= w
        y[-n_fade:] *= w[::-1]
    return y


def band_mask(nfft: int, rate: float, fmin: float, fmax: float) -> np.ndarray:
    """(nfft // 2 + 1,) weights: 1 inside ``[fmin, fmax]`` Hz, raised-cosine edges a sixth of an octave wide."""
    f = np.arange(nfft // 2 + 1) * rate / nfft
    m = np.zeros_like(f)
    lo_in, hi_in = fmin * 2 ** (1 / 6), fmax * 2 ** (-1 / 6)
    inside = (f >= lo_in) & (f <= hi_in)
    m[inside] = 1.0
    lo = (f >= fmin) & (f < lo_in)
    if np.any(lo):
        m[lo] = 0.5 - 0.5 * np.cos(np.pi * np.log(f[lo] / fmin) / np.log(lo_in / fmin))
    hi = (f > hi_in) & (f <= fmax)
    if np.any(hi):
        m[hi] = 0.5 + 0.5 * np.cos(np.pi * np.log(f[hi] / hi_in) / np.log(fmax / hi_in))
    return m


def _ml_weight(R, saa, sbb, mask, nfft, center, nbin):
    """ML weights (zero outside the band); only the band's bins are computed."""
    nz = np.flatnonzero(mask)
    W = np.zeros(R.shape[0])
    if nz.size == 0:
        return W
    k0, k1 = int(nz[0]), int(nz[-1]) + 1
    k = np.arange(k0, k1)
    rot = R[k0:k1] * np.exp(2j * np.pi * k * (center / nfft))
    cr = uniform_filter1d(rot.real, nbin, mode="nearest")
    ci = uniform_filter1d(rot.imag, nbin, mode="nearest")
    sab2 = cr * cr + ci * ci
    g2 = np.clip(sab2 / (saa[k0:k1] * sbb[k0:k1] + 1e-300), 0.0, 0.99)
    W[k0:k1] = mask[k0:k1] * g2 / ((1.0 - g2) * (np.sqrt(sab2) + 1e-300))
    return W


def weighted_cross_spectrum(a: np.ndarray, b: np.ndarray, rate: float, nfft: int, *, weighting: str = "scot",
                            beta: float = 0.8, band: tuple[float, float] = (100.0, 8000.0),
                            smooth_hz: float = 30.0, center: float = 0.0, _parts: bool = False):
    """Weighted, band-limited cross-spectrum ``W * A * conj(B)`` on the rfft bins of size ``nfft``.

    ``center``: the expected lag in samples (``"ml"`` only).
    """
    A = rfft(a, nfft)
    B = rfft(b, nfft)
    R = A * np.conj(B)
    mask = band_mask(nfft, rate, band[0], min(band[1], 0.49 * rate))
    if weighting == "ml":
        nbin = max(3, int(round(smooth_hz * nfft / rate)))
        saa = uniform_filter1d(A.real**2 + A.imag**2, nbin, mode="nearest")
        sbb = uniform_filter1d(B.real**2 + B.imag**2, nbin, mode="nearest")
        W = _ml_weight(R, saa, sbb, mask, nfft, center, nbin)
        return (W * R, (R, mask, nbin, A.real**2 + A.imag**2, B.real**2 + B.imag**2)) if _parts else W * R
    if weighting == "none":
        W = mask
    elif weighting == "phat":
        mag = np.abs(R)
        W = mask / (mag + 1e-12 * np.max(mag, initial=0.0) + 1e-300) ** beta
    elif weighting == "scot":
        nbin = max(1, int(round(smooth_hz * nfft / rate)))
        saa = uniform_filter1d(A.real**2 + A.imag**2, nbin, mode="nearest")
        sbb = uniform_filter1d(B.real**2 + B.imag**2, nbin, mode="nearest")
        den = np.sqrt(saa * sbb)
        inband = den[mask > 0]
        floor = 1e-6 * (np.median(inband) if inband.size else 0.0) + 1e-300
        W = mask / (den + floor) ** beta
    else:
        raise ValueError(f"weighting: expected one of {WEIGHTINGS}, got {weighting!r}")
    return W.astype(R.real.dtype, copy=False) * R


def _newton_refine(G: np.ndarray, nfft: int, ym: float, y0: float, yp: float, iters: int = 8,
                   blocks: int = 8192) -> float:
    """Sub-sample maximum, in samples, of the band-limited correlation whose peak is near lag 0.

    ``G`` is the weighted cross-spectrum already rotated so the integer peak is at lag 0;
    ``ym, y0, yp`` the sampled correlation at lags -1, 0, +1 (for the parabolic start).
    The correlation ``r(tau) = sum_k c_k Re(G_k exp(i w_k tau))`` and its derivatives are
    evaluated from the spectrum itself; adjacent bins are summed into ``blocks`` groups first
    (within ``|tau| <= 1`` sample a group's phases differ by under ``pi / blocks``, which
    changes the maximum by far less than 1e-6 sample).
    """
    tau = newton_refine_batch(np.asarray(G)[None, :], nfft, np.array([ym]), np.array([y0]), np.array([yp]),
                              iters=iters, blocks=blocks)
    return float(tau[0])


def newton_refine_batch(G: np.ndarray, nfft: int, ym, y0, yp, *, iters: int = 8, blocks: int = 4096) -> np.ndarray:
    """:func:`_newton_refine` for each row of ``G`` ``(K, nfft // 2 + 1)``: ``(K,)`` sub-sample maxima, samples.

    ``ym, y0, yp``: ``(K,)`` correlation values at lags -1, 0, +1 of each row's integer peak.
    """
    G = np.asarray(G)
    K, nb = G.shape
    cw = np.full(nb, 2.0)
    cw[0] = 1.0
    if nfft % 2 == 0 and nb == nfft // 2 + 1:
        cw[-1] = 1.0
    c = G * cw
    k = np.arange(nb, dtype=np.float64)
    q = max(1, nb // blocks)
    n = (nb // q) * q
    cb = c[:, :n].reshape(K, -1, q).sum(axis=2)
    kb = k[:n].reshape(-1, q).mean(axis=1)
    if n < nb:
        cb = np.concatenate([cb, c[:, n:].sum(axis=1, keepdims=True)], axis=1)
        kb = np.append(kb, k[n:].mean())
    keep = np.any(cb != 0, axis=0)
    cb = cb[:, keep].astype(np.complex128)
    w = 2.0 * np.pi * kb[keep] / nfft
    tau = np.zeros(K)
    if cb.shape[1] == 0:
        return tau
    ym, y0, yp = (np.asarray(v, dtype=np.float64).reshape(K) for v in (ym, y0, yp))
    den = ym - 2 * y0 + yp
    ok = den < 0
    tau[ok] = 0.5 * (ym[ok] - yp[ok]) / den[ok]
    tau = np.clip(tau, -0.5, 0.5)
    active = np.ones(K, bool)
    w2 = w * w
    for _ in range(iters):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        e = cb[idx] * np.exp(1j * w[None, :] * tau[idx, None])
        d1 = -(e.imag @ w)
        d2 = -(e.real @ w2)
        good = d2 < 0
        step = np.zeros(idx.size)
        step[good] = np.clip(-d1[good] / d2[good], -0.25, 0.25)
        tau[idx] += step
        active[idx] = good & (np.abs(step) >= 1e-7)
    return np.clip(tau, -1.0, 1.0)


def correlate(a, b, rate: float, *, lag_range: tuple[float, float] | None = None, weighting: str = "scot",
              beta: float = 0.8, band: tuple[float, float] = (100.0, 8000.0), smooth_hz: float = 30.0,
              exclude: float = 0.005, refine: bool = True, center: float | None = None,
              single: bool = False) -> Peak:
    """GCC peak of ``b`` against ``a`` (both ``(n,)`` at ``rate`` Hz); lag convention in the module doc.

    ``lag_range`` (s): the lags searched, ``(lo, hi)``; default every lag where the tracks overlap.
    ``exclude`` (s): half-width around the peak left out of the sidelobe statistics.
    ``center`` (s): the expected lag, for ``weighting="ml"`` (default: the middle of ``lag_range``).
    ``refine``: refine the peak to a fraction of a sample (else the integer peak).
    ``single``: single-precision FFTs (faster; for a coarse search: lags to about 1e-3 sample).
    The inputs are used as given: fade their ends first (:func:`fade`).
    """
    dt = np.float32 if single else np.float64
    a = np.asarray(a, dtype=dt)
    b = np.asarray(b, dtype=dt)
    na, nb = a.shape[0], b.shape[0]
    if lag_range is None:
        lo, hi = -(nb - 1), na - 1
    else:
        lo = max(int(np.floor(lag_range[0] * rate)), -(nb - 1))
        hi = min(int(np.ceil(lag_range[1] * rate)), na - 1)
        if hi < lo:
            raise ValueError(f"lag_range: expected a range overlapping the tracks' lags, got {lag_range} s")
    if lo >= 0 and hi <= na - nb:
        nfft = next_fast_len(na, real=True)  # every searched lag fits: circular = linear there
    else:
        nfft = next_fast_len(na + nb, real=True)
    lags = np.arange(lo, hi + 1)
    if weighting == "ml":
        c0 = 0.5 * (lo + hi) if center is None else center * rate
        G, (R, mask, nbin, paa, pbb) = weighted_cross_spectrum(a, b, rate, nfft, weighting="ml", band=band,
                                                     smooth_hz=smooth_hz, center=c0, _parts=True)
        r = irfft(G, nfft)
        vals = r[lags % nfft]
        if np.any(vals != 0):
            m1 = float(lags[int(np.argmax(vals))])
            nb2 = 4 * nbin
            A2 = uniform_filter1d(paa, nb2, mode="nearest")
            B2 = uniform_filter1d(pbb, nb2, mode="nearest")
            G = _ml_weight(R, A2, B2, mask, nfft, m1, nb2) * R
    else:
        G = weighted_cross_spectrum(a, b, rate, nfft, weighting=weighting, beta=beta, band=band, smooth_hz=smooth_hz)
    r = irfft(G, nfft)
    vals = r[lags % nfft]
    if not np.any(vals != 0):
        return Peak(float("nan"), 0.0, float("nan"))
    i = int(np.argmax(vals))
    m0 = int(lags[i])
    ex = int(np.ceil(exclude * rate))
    side = np.concatenate([vals[: max(i - ex, 0)], vals[i + ex + 1:]])
    psr = 0.0
    if side.size > 8:
        sd = float(np.std(side))
        psr = float((vals[i] - np.mean(side)) / sd) if sd > 0 else float("inf")
    if not np.isfinite(psr):
        psr = 1e6
    tau = float(m0)
    if refine:
        rot = G * np.exp(2j * np.pi * np.arange(G.shape[0]) * (m0 / nfft))
        tau = m0 + _newton_refine(rot, nfft, r[(m0 - 1) % nfft], r[m0 % nfft], r[(m0 + 1) % nfft])
    return Peak(tau / rate, max(psr, 0.0), tau)
