"""GCC of many windows of one track against the other at once (batched FFTs, one weighting).

Track ``b`` is cut into windows; each window is correlated with the stretch of ``a`` where it is
predicted to be, plus a search ``margin`` either side. All windows go through one 2-D FFT call
and share one spectral weighting, estimated from all windows together (the whole overlap's
spectra, so a quiet window does not get a loud window's weight). Peaks are refined to a
fraction of a sample by Newton's method on the band-limited correlation, all rows at once
(:func:`vimocap.sync.gcc.newton_refine_batch`). The windows' correlations, each shifted by its
prediction, add up to the correlation of the whole stretch they cover (the same as one GCC of
the whole overlap, without the cost of its long FFTs): :meth:`WindowedGCC.sum_peak`.

Convention (as :func:`vimocap.sync.gcc.correlate`): window ``k`` of ``b`` starting at sample ``s``
satisfies ``b[s + n] ~ a[s + n + lag_k]``; lags are in samples of the given rate.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.fft import irfft, next_fast_len, rfft
from scipy.ndimage import uniform_filter1d

from vimocap._validate import check_choice
from vimocap.sync.gcc import WEIGHTINGS, _ml_weight, band_mask, newton_refine_batch

log = logging.getLogger(__name__)


def _raised_cosine(n: int) -> np.ndarray:
    return np.sin(0.5 * np.pi * (np.arange(n) + 0.5) / n) ** 2


def peak_to_sidelobe(vals: np.ndarray, i: np.ndarray, ex: int) -> np.ndarray:
    """Row-wise peak-to-sidelobe ratio of ``vals`` ``(K, L)`` at peaks ``i`` ``(K,)``, leaving out ``+-ex`` lags.

    The peak's height above the mean of the rest, in standard deviations of the rest; 0 where
    fewer than 9 lags remain, 1e6 where the rest is constant.
    """
    vals = np.atleast_2d(vals)
    K, L = vals.shape
    i = np.asarray(i).reshape(K)
    side = np.abs(np.arange(L)[None, :] - i[:, None]) > ex
    cnt = side.sum(axis=1)
    s1 = np.where(side, vals, 0.0).sum(axis=1)
    s2 = np.where(side, vals * vals, 0.0).sum(axis=1)
    mean = s1 / np.maximum(cnt, 1)
    sd = np.sqrt(np.maximum(s2 / np.maximum(cnt, 1) - mean * mean, 0.0))
    peak = vals[np.arange(K), i]
    with np.errstate(divide="ignore", invalid="ignore"):
        psr = np.where(sd > 0, (peak - mean) / sd, 1e6)
    psr = np.where(cnt > 8, psr, 0.0)
    return np.maximum(np.nan_to_num(psr, nan=0.0, posinf=1e6), 0.0)


class WindowedGCC:
    """Weighted cross-spectra of the windows ``b_windows`` ``(K, n)`` of track ``b`` against track ``a``.

    ``starts`` ``(K,)``: each window's first sample in ``b``; ``pred`` ``(K,)``: its predicted lag,
    samples; ``margin`` (samples): lags searched either side of the prediction (index ``margin``
    of a correlation is the prediction). ``weighting``, ``beta``, ``band`` (Hz), ``smooth_hz``: as
    :func:`vimocap.sync.gcc.correlate` (``"ml"``: the coherence is estimated around the summed
    correlation's SCOT peak). ``exclude`` (s): half-width left out of the sidelobe statistics.
    ``fade_len``: raised-cosine fade of each window's ends, samples.
    """

    def __init__(self, a: np.ndarray, b_windows: np.ndarray, starts, pred, margin: int, rate: float, *,
                 weighting: str = "scot", beta: float = 1.0, band: tuple[float, float] = (100.0, 8000.0),
                 smooth_hz: float = 30.0, exclude: float = 0.001, fade_len: int = 0, single: bool = False):
        check_choice(weighting, "weighting", WEIGHTINGS)
        wins = np.array(b_windows, dtype=np.float64, copy=True)
        if wins.ndim != 2 or wins.shape[0] == 0 or wins.shape[1] < 2:
            raise ValueError(f"b_windows: expected shape (K, n) with K >= 1 and n >= 2, got {wins.shape}")
        K, n = wins.shape
        starts = np.asarray(starts, dtype=np.int64).reshape(K)
        pred = np.asarray(pred, dtype=np.float64).reshape(K)
        margin = int(margin)
        if margin < 1:
            raise ValueError(f"margin: expected at least 1 sample, got {margin}")
        if not np.all(np.isfinite(pred)):
            raise ValueError("pred: expected finite predicted lags")
        nf = int(min(fade_len, n // 2))
        if nf > 0:
            ramp = _raised_cosine(nf)
            wins[:, :nf] *= ramp
            wins[:, -nf:] *= ramp[::-1]
        self.l0 = np.floor(pred).astype(np.int64)
        self.frac = pred - self.l0
        self.pred = pred
        seg_len = n + 2 * margin + 1
        a = np.asarray(a, dtype=np.float64)
        na = a.shape[0]
        first = starts + self.l0 - margin
        segs = np.zeros((K, seg_len))
        for k in range(K):
            lo, hi = max(first[k], 0), min(first[k] + seg_len, na)
            if hi > lo:
                segs[k, lo - first[k]:hi - first[k]] = a[lo:hi]
        mf = min(margin, seg_len // 2)
        ramp = _raised_cosine(mf)
        segs[:, :mf] *= ramp
        segs[:, -mf:] *= ramp[::-1]
        nfft = next_fast_len(seg_len, real=True)  # lags 0 .. 2 margin: circular = linear
        mask = band_mask(nfft, rate, band[0], min(band[1], 0.49 * rate))
        # only the bins up to the band's top (and the smoothing's reach beyond it) are kept
        nz = np.flatnonzero(mask)
        reach = 4 * max(1, int(round(smooth_hz * nfft / rate)))
        kcut = mask.shape[0] if nz.size == 0 else min(mask.shape[0], int(nz[-1]) + 1 + reach)
        mask = mask[:kcut]
        if single:
            segs, wins = segs.astype(np.float32), wins.astype(np.float32)
        A = rfft(segs, nfft, axis=1)[:, :kcut]
        del segs
        B = rfft(wins, nfft, axis=1)[:, :kcut]
        del wins
        paa = np.einsum("kf,kf->f", A.real, A.real) + np.einsum("kf,kf->f", A.imag, A.imag)
        pbb = np.einsum("kf,kf->f", B.real, B.real) + np.einsum("kf,kf->f", B.imag, B.imag)
        A *= np.conj(B)
        del B
        R = A
        nb = R.shape[1]
        self._kk = np.arange(nb)
        # shift each window's correlation so its predicted lag sits at index `margin`
        if np.all(self.frac == self.frac[0]):
            R *= np.exp(2j * np.pi * self.frac[0] * self._kk / nfft)[None, :]
        else:
            R *= np.exp(2j * np.pi * np.outer(self.frac, self._kk) / nfft)
        Rs = R.sum(axis=0)
        self.W = _weights(Rs, paa, pbb, nfft, rate, mask, weighting, beta, smooth_hz, margin).astype(R.real.dtype)
        self.R = R
        self.Gs = self.W * Rs
        self.nfft, self.margin, self.rate, self.K, self.n = nfft, margin, rate, K, n
        self.ex = int(np.ceil(exclude * rate))
        self._rs: np.ndarray | None = None  # the summed correlation, made on first use
        self._parts = (Rs, paa, pbb, mask, beta, smooth_hz)

    def sum_correlation(self, weighting: str | None = None) -> np.ndarray:
        """``(2 margin + 1,)`` the summed, aligned correlation at residual lags ``-margin .. margin``.

        ``weighting``: another weighting of the same spectra (default: the one given).
        """
        if weighting is not None:
            check_choice(weighting, "weighting", WEIGHTINGS)
            Rs, paa, pbb, mask, beta, smooth_hz = self._parts
            W = _weights(Rs, paa, pbb, self.nfft, self.rate, mask, weighting, beta, smooth_hz, self.margin)
            return irfft(W * Rs, self.nfft)[: 2 * self.margin + 1]
        return self._summed()[: 2 * self.margin + 1]

    def _summed(self) -> np.ndarray:
        if self._rs is None:
            self._rs = irfft(self.Gs, self.nfft)
        return self._rs

    def sum_peak(self, index: int | None = None) -> tuple[float, float]:
        """(residual lag, samples, relative to the predictions; PSR) of the summed correlation.

        ``index``: refine the peak at this index of :meth:`sum_correlation` instead of its maximum.
        (NaN, 0) when the correlation is zero.
        """
        v = self.sum_correlation()
        if not np.any(v != 0):
            return float("nan"), 0.0
        i = int(np.argmax(v)) if index is None else int(index)
        rs = self._summed()
        rot = self.Gs * np.exp(2j * np.pi * self._kk * (i / self.nfft))
        d = newton_refine_batch(rot[None, :], self.nfft, [rs[(i - 1) % self.nfft]], [rs[i]], [rs[i + 1]])[0]
        psr = float(peak_to_sidelobe(v[None, :], np.array([i]), self.ex)[0])
        return float(i + d - self.margin), psr

    def window_peaks(self, around: int | None = None, half_width: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(lags ``(K,)`` samples, PSR ``(K,)``) of each window's own peak within its search range.

        ``around``/``half_width``: look for the peaks only within ``half_width`` lags of index
        ``around`` of :meth:`sum_correlation` (the PSR is still over the whole range).
        NaN lag and PSR 0 where a window's correlation is zero.
        """
        G = self.R * self.W
        r = irfft(G, self.nfft, axis=1)
        v = r[:, : 2 * self.margin + 1]
        if around is None or half_width is None:
            i = np.argmax(v, axis=1)
        else:
            lo = int(np.clip(around - half_width, 0, 2 * self.margin))
            hi = int(np.clip(around + half_width + 1, lo + 1, 2 * self.margin + 1))
            i = lo + np.argmax(v[:, lo:hi], axis=1)
        rows = np.arange(self.K)
        G *= np.exp(2j * np.pi * np.outer(i, self._kk) / self.nfft)
        d = newton_refine_batch(G, self.nfft, r[rows, (i - 1) % self.nfft], r[rows, i], r[rows, i + 1])
        psr = peak_to_sidelobe(v, i, self.ex)
        zero = ~np.any(v != 0, axis=1)
        lags = self.pred + (i + d - self.margin)
        lags[zero] = np.nan
        psr[zero] = 0.0
        return lags, psr


def _weights(Rs, paa, pbb, nfft, rate, mask, weighting, beta, smooth_hz, margin):
    """One spectral weighting ``(nfft // 2 + 1,)`` for all windows, from their summed spectra.

    ``Rs``: the aligned sum of the cross-spectra (lag ``margin`` = the predictions);
    ``paa``/``pbb``: the summed auto-spectra.
    """
    if weighting == "none":
        return mask
    if weighting == "phat":
        mag = np.abs(Rs)
        return mask / (mag + 1e-12 * np.max(mag, initial=0.0) + 1e-300) ** beta
    if weighting == "scot":
        nbin = max(1, int(round(smooth_hz * nfft / rate)))
        den = np.sqrt(uniform_filter1d(paa, nbin, mode="nearest") * uniform_filter1d(pbb, nbin, mode="nearest"))
        inband = den[mask > 0]
        floor = 1e-6 * (np.median(inband) if inband.size else 0.0) + 1e-300
        return mask / (den + floor) ** beta
    # "ml": coherence around the first (SCOT-weighted) peak of the aligned sum
    nbin = max(3, int(round(smooth_hz * nfft / rate)))
    W0 = _weights(Rs, paa, pbb, nfft, rate, mask, "scot", 1.0, smooth_hz, margin)
    r0 = irfft(W0 * Rs, nfft)[: 2 * margin + 1]
    m1 = float(np.argmax(r0)) if np.any(r0 != 0) else float(margin)
    saa = uniform_filter1d(paa, nbin, mode="nearest")
    sbb = uniform_filter1d(pbb, nbin, mode="nearest")
    return _ml_weight(Rs, saa, sbb, mask, nfft, m1, nbin)
