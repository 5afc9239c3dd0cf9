"""The offset and clock drift between two audio tracks.

Three stages:

1. Coarse: GCC at a low rate (``coarse_rate``) over every lag, of the plain tracks and of their
   onset-emphasised versions (:mod:`vimocap.sync.emphasis`); the representation with the higher
   peak-to-sidelobe ratio (PSR) is kept (the onsets win in a reverberant hall, with claps).
   Tracks longer than ``chunk`` s are searched chunk by chunk, so clock drift does not smear the peak.
2. Fine, windowed: the overlap is cut into windows of about ``window`` s, all correlated at once
   at the analysis rate (:mod:`vimocap.sync.windowed`: one batched FFT, one weighting from the
   whole overlap's spectra), searched within ``search`` s of the coarse lag (a coarse peak on a
   reflection can be tens of ms off) and refined to a fraction of a sample by Newton's method.
   The sum of the windows' correlations (= one GCC over the whole overlap) gives the offset; its
   integer peak is picked on the sum of two normalised weightings (``fine_weighting`` and
   ``tie_weighting``: a room's reverberation makes peaks nearly as high as the direct path's, at
   lags that differ between weightings). With onsets, the fine stage correlates the high-passed
   tracks times the square of their coarse onset weight.
3. Drift: the windows' own peaks; the line through most of them (exhaustive RANSAC: windows whose
   peak is a reflection agree with no line), significant by a Student t test at 98 % (two-sided). Where
   the drift smears a window's peak by more than a fifth of a sample, each window is re-sampled by
   the drift (cubic spline) and measured again within 0.5 ms of the line; the line's intercept is
   then the offset.

The analysis rate is the track's rate divided by the largest integer that keeps ``band`` below
0.4 of it (44.1 / 48 kHz with the default 8 kHz band: 22.05 / 24 kHz); the coarse rate the
analysis rate divided by the integer nearest ``analysis / coarse_rate``. Each track's decimated
and onset-emphasised versions are computed once (:func:`prepare_track`) and shared by its pairs.

Convention: the result maps the second track's timeline onto the first's,
``t_a = t_b + offset + drift * t_b`` (file timelines, s, including each track's ``t0``): a track
``b`` that started recording 2 s after ``a`` has ``offset = +2``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache

import numpy as np
from scipy.ndimage import map_coordinates, spline_filter1d
from scipy.signal import butter, firwin, kaiserord, resample_poly, sosfiltfilt
from scipy.special import stdtrit

from vimocap._validate import check_choice
from vimocap.sync.audio_io import AudioTrack
from vimocap.sync.emphasis import onset_weight
from vimocap.sync.gcc import WEIGHTINGS, correlate, fade
from vimocap.sync.windowed import WindowedGCC

log = logging.getLogger(__name__)

_SINGLE = True  # single-precision FFTs in the fine stage (lags agree with double to ~1e-5 sample)


@dataclass(frozen=True)
class PairOptions:
    """Settings of :func:`pair_offset` (units: s, Hz, ppm).

    ``band``: frequencies used (Hz); ``weighting``/``beta``: see :mod:`vimocap.sync.gcc`;
    ``emphasis``: ``"auto"`` (pick by PSR), ``"off"`` (plain tracks) or ``"on"`` (onsets only);
    ``max_offset``: largest ``|offset|`` searched (s; None: any lag where the tracks overlap);
    ``drift``: estimate a linear clock drift; ``max_drift_ppm``: the largest one expected;
    ``coarse_rate``: rate of the coarse search; ``chunk``: longest piece searched at once (s);
    ``fade``: fade length at the tracks' ends (s); ``min_psr``: a pair or window below it is no match;
    ``search``: half-width (s) of the fine search around the coarse lag (reverberation can
    make the coarse peak a reflection tens of ms off); ``fine_weighting``: the weighting of the
    fine stage (see :mod:`vimocap.sync.gcc`); ``min_window_psr``: a drift window below it is left
    out (its PSR is over the short fine search range, so lower); ``window``: the fine stage's
    window length (s; at most ``max_windows`` windows, spread over a longer overlap);
    ``decimate``: analyse at a lower rate where ``band`` allows (see the module doc);
    ``tie_weighting``: a second weighting whose normalised correlation is added to the fine
    stage's for picking its integer peak (reverberation peaks differ between weightings; None: off).
    ``min_significance``: a pair whose coarse PSR is below this multiple of the best PSR of
    decorrelated copies (:func:`null_psr`) is no match (unrelated sound, noise, dither);
    ``warn_significance``: a file synchronised by pairs below this multiple is flagged (a warning
    from :func:`vimocap.sync.sync_audio`: in a reverberant hall such offsets can be tens of ms off).
    """

    band: tuple[float, float] = (100.0, 8000.0)
    weighting: str = "scot"
    beta: float = 1.0
    emphasis: str = "auto"
    max_offset: float | None = None
    drift: bool = True
    max_drift_ppm: float = 200.0
    coarse_rate: float = 8000.0
    chunk: float = 30.0
    fade: float = 0.05
    min_psr: float = 8.0
    search: float = 0.06
    fine_weighting: str = "scot"
    min_window_psr: float = 3.0
    window: float = 2.0
    max_windows: int = 48
    decimate: bool = True
    tie_weighting: str | None = "phat"
    min_significance: float = 1.5
    warn_significance: float = 3.0


@dataclass(frozen=True)
class PairResult:
    """Offset of track ``b`` on track ``a``'s timeline (see the module's convention).

    ``offset`` s and ``drift`` (dimensionless; ``drift_ppm`` = 1e6 * drift) of
    ``t_a = t_b + offset + drift * t_b``; ``confidence``: PSR of the coarse detection (0: no
    match, e.g. silence; NaN offset then); ``method``: ``"plain"`` or ``"onsets"``;
    ``n_windows``: windows that agreed in the drift fit (0: drift not estimated);
    ``residual``: RMS of the windows' lags about the fitted line, s (NaN without windows).
    ``null_psr``: the best PSR of the same search on decorrelated copies (:func:`null_psr`: what
    chance alone reaches with these two tracks); ``significance``: the PSR over it, of the
    representation (plain or onsets) that supports the offset best (about 1 for unrelated sounds,
    noise or dither; a real match is several times higher). Both NaN where not computed.
    """

    offset: float
    drift: float
    confidence: float
    method: str
    n_windows: int = 0
    residual: float = float("nan")
    null_psr: float = float("nan")
    significance: float = float("nan")

    @property
    def drift_ppm(self) -> float:
        return 1e6 * self.drift

    @property
    def ok(self) -> bool:
        return bool(np.isfinite(self.offset))


def _coarse(a: np.ndarray, b: np.ndarray, rate: float, opt: PairOptions) -> tuple[float, float, float]:
    """Best coarse lag over b's chunks: (lag at the chunk's centre s, PSR, chunk centre in b s)."""
    nb = b.shape[0]
    n_chunk = int(opt.chunk * rate)
    if nb <= 1.5 * n_chunk:
        starts = [0]
        n_chunk = nb
    else:
        k = min(int(np.ceil(nb / n_chunk)), 4)
        starts = [int(s) for s in np.linspace(0, nb - n_chunk, k)]
    lag_range = None if opt.max_offset is None else (-opt.max_offset, opt.max_offset)
    nf = max(1, int(opt.fade * rate))
    fa = fade(a, nf)
    found = []
    for s in starts:
        seg = fade(b[s:s + n_chunk], nf)
        # chunk[n] = b[s + n] ~ a[s + n + L]: the chunk's lag is L + s / rate
        rng = None if lag_range is None else (lag_range[0] + s / rate, lag_range[1] + s / rate)
        try:
            p = correlate(fa, seg, rate, lag_range=rng, weighting=opt.weighting, beta=opt.beta,
                          band=(opt.band[0], min(opt.band[1], 0.45 * rate)), exclude=0.005,
                          refine=False, single=True)
        except ValueError:
            continue
        if np.isfinite(p.lag):
            found.append((p.lag - s / rate, p.psr, (s + 0.5 * seg.shape[0]) / rate))
    if not found:
        return (float("nan"), 0.0, 0.0)
    # chunks that agree (within the drift a long track can have) outvote one loud false match
    tol = 0.01 + opt.max_drift_ppm * 1e-6 * nb / rate
    support = [sum(q[1] for q in found if abs(q[0] - f[0]) <= tol) for f in found]
    top = max(support)
    return max((f for f, sup in zip(found, support) if sup == top), key=lambda f: f[1])


#: Segment counts of the decorrelated copies of :func:`null_psr` (each segment time-reversed).
NULL_SEGMENTS = (1, 2, 3)


def _reversed_segments(x: np.ndarray, k: int) -> np.ndarray:
    """``x`` cut into ``k`` equal segments, each time-reversed in place: the same spectrum, level and
    envelope statistics, but no alignment with any other recording (real sound is not a palindrome)."""
    cuts = np.linspace(0, x.shape[0], k + 1).astype(np.int64)
    return np.concatenate([x[cuts[i]:cuts[i + 1]][::-1] for i in range(k)])


def null_psr(a: np.ndarray, b: np.ndarray, rate: float, opt: PairOptions) -> float:
    """The best PSR that the coarse search (:func:`_coarse`) of ``a`` against decorrelated copies of
    ``b`` reaches (``b`` with its segments time-reversed, :data:`NULL_SEGMENTS`): the peak height
    that chance alone gives these two tracks. A PSR of white noise against white noise is about 6
    over a few seconds, but bursty sounds (speech, steps) or a single loud event line up by
    chance far higher: a fixed PSR threshold cannot tell, the ratio to this null can."""
    return float(max(_coarse(a, _reversed_segments(b, k), rate, opt)[1] for k in NULL_SEGMENTS))


#: Coarse lags of the two representations within this (s) support the same offset.
_SAME_LAG = 0.002


def _significance(pa, pb, coarse: dict, method: str, opt: PairOptions) -> tuple[float, float]:
    """(null PSR, significance) of the coarse peak: its PSR over :func:`null_psr` in the chosen
    representation, or in the other one where that finds the same lag and stands out more. (A few
    loud claps make the onsets' null high, as one clap lines up with another by chance, while the
    plain tracks' noise-like waveform of the same claps has a low null; speech the other way round.)"""
    best = (float("nan"), -np.inf)
    lag0 = coarse[method][0]
    for m in sorted(coarse, key=lambda k: k != method):  # the chosen one first
        lag, psr, _ = coarse[m]
        if m != method and not (abs(lag - lag0) <= _SAME_LAG and psr >= opt.min_psr):
            continue
        ya, yb = (pa.coarse, pb.coarse) if m == "plain" else (pa.coarse_onsets(), pb.coarse_onsets())
        null = null_psr(ya, yb, pa.coarse_rate, opt)
        sig = psr / null if null > 0 else np.inf
        if sig > best[1]:
            best = (null, sig)
        if sig >= opt.min_significance:
            break  # enough: the other representation is not searched
    return float(best[0]), float(best[1])


def _final_line(t, y, w, keep):
    """Weighted least-squares line through the kept points: (c0, c1, sigma_c1, residual rms, keep),
    or None with fewer than 3 of them."""
    if keep.sum() < 3:
        return None
    tw, yw, ww = t[keep], y[keep], w[keep]
    A = np.stack([np.ones_like(tw), tw], 1)
    sw = np.sqrt(ww)
    c, *_ = np.linalg.lstsq(A * sw[:, None], yw * sw, rcond=None)
    res = yw - (c[0] + c[1] * tw)
    dof = max(int(keep.sum()) - 2, 1)
    s2 = float(np.sum(ww * res**2) / dof / np.mean(ww))
    tm = np.average(tw, weights=ww)
    sxx = float(np.sum(ww * (tw - tm) ** 2) / np.mean(ww))
    sig1 = np.sqrt(s2 / sxx) if sxx > 0 else np.inf
    return float(c[0]), float(c[1]), float(sig1), float(np.sqrt(np.mean(res**2))), keep


def _fit_line(t, y, w, floor: float):
    """Robust weighted line y = c0 + c1 t: (c0, c1, sigma_c1, residual rms, kept mask)."""
    keep = np.ones(t.shape[0], bool)
    for _ in range(10):
        if keep.sum() < 3:
            break
        tw, yw, ww = t[keep], y[keep], w[keep]
        A = np.stack([np.ones_like(tw), tw], 1)
        sw = np.sqrt(ww)
        c, *_ = np.linalg.lstsq(A * sw[:, None], yw * sw, rcond=None)
        res = y - (c[0] + c[1] * t)
        mad = 1.4826 * np.median(np.abs(res[keep] - np.median(res[keep])))
        thr = max(5.0 * mad, floor)
        new = np.abs(res) <= thr
        if np.array_equal(new, keep):
            break
        keep = new
    return _final_line(t, y, w, keep)


class PreparedTrack:
    """A track's versions used by :func:`pair_offset`, computed once and shared by its pairs.

    Build with :func:`prepare_track`. ``track``: the track as given; ``common_rate``: the rate the
    pair is defined at (Hz; the track's own unless resampled); ``rate``: the analysis rate (Hz);
    ``samples``: the track at it; ``coarse_rate`` and ``coarse``: the coarse version; the
    onset-emphasised versions are computed on first use.
    """

    def __init__(self, track: AudioTrack, opt: PairOptions, rate: float | None = None):
        self.track = track
        common = float(track.rate if rate is None else rate)
        self.common_rate = common
        self.band_hi = min(opt.band[1], 0.45 * common)
        q = max(1, int(common // (2.5 * self.band_hi))) if opt.decimate else 1
        self.rate = common / q
        self.samples = _resample_to(track, self.rate, self.band_hi)
        qc = max(1, int(round(self.rate / opt.coarse_rate))) if opt.coarse_rate < self.rate else 1
        self.coarse_rate = self.rate / qc
        self.coarse = _decimate(self.samples, qc, self.rate)
        self._opt = opt
        self._cache: dict[str, np.ndarray] = {}
        self.silent = not np.any(track.samples != track.samples[0])

    @property
    def band(self) -> tuple[float, float]:
        return (self._opt.band[0], min(self.band_hi, 0.45 * self.rate))

    @property
    def coarse_band(self) -> tuple[float, float]:
        return (self._opt.band[0], min(self.band_hi, 0.45 * self.coarse_rate))

    def coarse_onsets(self) -> np.ndarray:
        """The coarse track's onsets (:func:`vimocap.sync.emphasis.emphasise_onsets` of its band)."""
        if "coarse_onsets" not in self._cache:
            x = _bandpass(self.coarse, self.coarse_rate, self.coarse_band)
            w = onset_weight(x, self.coarse_rate)
            self._cache["coarse_weight"] = w
            self._cache["coarse_onsets"] = x * w * w
        return self._cache["coarse_onsets"]

    def fine(self, method: str) -> np.ndarray:
        """The analysis-rate track (``"plain"``) or its onsets (``"onsets"``): the high-passed track
        times the square of the coarse track's onset weight, interpolated (the weight is an
        envelope: the coarse rate resolves it; the fine stage's band mask does the low-pass)."""
        if method == "plain":
            return self.samples
        if "onsets" not in self._cache:
            self.coarse_onsets()
            w = self._cache["coarse_weight"]
            q = self.rate / self.coarse_rate
            wf = np.interp(np.arange(self.samples.shape[0]), q * np.arange(w.shape[0]), w)
            sos = butter(2, self._opt.band[0], btype="high", fs=self.rate, output="sos")
            self._cache["onsets"] = sosfiltfilt(sos, self.samples) * wf * wf
        return self._cache["onsets"]


def prepare_track(track: AudioTrack, options: PairOptions | None = None, *, rate: float | None = None) -> PreparedTrack:
    """The decimated (and, on demand, onset-emphasised) versions of ``track`` for :func:`pair_offset`.

    ``rate``: the common rate of the pairs (Hz, default the track's): the track is resampled
    straight to the analysis rate derived from it (one polyphase filter instead of two).
    """
    opt = options or PairOptions()
    _check_options(opt)
    if rate is not None and not (np.isfinite(rate) and rate > 0):
        raise ValueError(f"rate: expected a positive rate in Hz, got {rate!r}")
    return PreparedTrack(track, opt, rate)


def _check_options(opt: PairOptions) -> None:
    if opt.emphasis not in ("auto", "off", "on"):
        raise ValueError(f"emphasis: expected 'auto', 'off' or 'on', got {opt.emphasis!r}")
    for name in ("weighting", "fine_weighting", "tie_weighting"):
        if name == "tie_weighting" and opt.tie_weighting is None:
            continue
        check_choice(getattr(opt, name), name, WEIGHTINGS)
    for name in ("window", "coarse_rate", "chunk", "search"):
        v = getattr(opt, name)
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name}: expected a positive number, got {v!r}")
    if int(opt.max_windows) < 1:
        raise ValueError(f"max_windows: expected at least 1, got {opt.max_windows!r}")


@lru_cache(maxsize=32)
def _lowpass(up: int, down: int, rate_in: float, pass_hz: float, stop_hz: float, atten_db: float) -> np.ndarray:
    """Kaiser-window FIR for ``resample_poly(x, up, down)``: flat to ``pass_hz``, ``atten_db`` down
    from ``stop_hz`` (Hz at the output; odd length: zero phase). The default filter of
    ``resample_poly`` is several times longer than a band that ends well below the new Nyquist needs."""
    fs_up = rate_in * up
    cutoff = 0.5 * (pass_hz + stop_hz)
    width = 2.0 * (stop_hz - pass_hz) / fs_up
    n, beta = kaiserord(atten_db, width)
    n = max(3, n | 1)
    return firwin(n, 2.0 * cutoff / fs_up, window=("kaiser", beta)) * up


def _resample_to(track: AudioTrack, rate: float, band_hi: float) -> np.ndarray:
    """``track``'s samples at ``rate`` Hz (polyphase, zero-phase: sample ``i`` stays at ``i / rate``),
    flat up to ``band_hi`` Hz and free of aliases below it."""
    if rate == track.rate:
        return track.samples
    ratio = Fraction(rate / track.rate).limit_denominator(10_000)
    if abs(float(ratio) - rate / track.rate) > 1e-9 * rate / track.rate:
        raise ValueError(f"{track.name}: rate: cannot resample {track.rate} Hz to {rate} Hz with a rational "
                         "ratio of denominator <= 10000")
    up, down = ratio.numerator, ratio.denominator
    out_nyq = 0.5 * min(rate, track.rate)
    if band_hi < 0.9 * out_nyq:
        h = _lowpass(up, down, float(track.rate), band_hi, 2 * out_nyq - band_hi, 60.0)
        return resample_poly(track.samples, up, down, window=h)
    return resample_poly(track.samples, up, down)


def _decimate(x: np.ndarray, q: int, rate: float) -> np.ndarray:
    """``x`` (at ``rate`` Hz) low-passed and kept every ``q``-th sample (zero-phase: sample ``i`` is at
    input ``q * i``); for the coarse search: flat to 0.4 of the new rate, 40 dB of alias rejection."""
    if q == 1:
        return x
    new = rate / q
    return resample_poly(x, 1, q, window=_lowpass(1, q, float(rate), 0.4 * new, 0.6 * new, 40.0))


def _window_layout(ov0: int, ov1: int, rate: float, opt: PairOptions, min_windows: int = 1) -> tuple[np.ndarray, int]:
    """Window starts (b's samples) and length: ``window`` s tiles over ``[ov0, ov1)`` (at least
    ``min_windows`` of them, at most ``max_windows``: spread evenly, at most twice ``window`` long,
    over a longer overlap)."""
    n_ov = ov1 - ov0
    target = max(1, int(round(opt.window * rate)))
    k = int(min(int(opt.max_windows), max(1, min_windows, round(n_ov / target)), max(1, n_ov // 2)))
    n_win = n_ov // k
    if k == int(opt.max_windows):
        n_win = min(n_win, 2 * target)
    starts = np.round(np.linspace(ov0, ov1 - n_win, k)).astype(np.int64) if k > 1 else np.array([ov0], np.int64)
    return starts, int(n_win)


def _cut(y: np.ndarray, starts: np.ndarray, n: int) -> np.ndarray:
    idx = starts[:, None] + np.arange(n)[None, :]
    return y[idx]


def _warped(spline: np.ndarray, starts: np.ndarray, n: int, drift: float) -> np.ndarray:
    """Windows re-sampled about their centres by ``1 / (1 + drift)`` (cubic spline coefficients ``spline``)."""
    c = starts[:, None] + 0.5 * n
    pos = c + (np.arange(n)[None, :] + starts[:, None] - c) / (1.0 + drift)
    return map_coordinates(spline, [pos.ravel()], order=3, mode="constant", prefilter=False).reshape(starts.shape[0], n)


def pair_offset(a: AudioTrack | PreparedTrack, b: AudioTrack | PreparedTrack,
                options: PairOptions | None = None) -> PairResult:
    """Offset and drift of track ``b`` on ``a``'s timeline (same rate; see the module's convention).

    A pair with no reliable match (silence, unrelated sounds, no overlap) has ``confidence``
    below ``options.min_psr`` and NaN offset; it never returns a random offset as a match.
    ``a``/``b`` may also be :class:`PreparedTrack` (from :func:`prepare_track` with the same options).
    """
    opt = options or PairOptions()
    _check_options(opt)
    ta = a.track if isinstance(a, PreparedTrack) else a
    tb = b.track if isinstance(b, PreparedTrack) else b
    ra = a.common_rate if isinstance(a, PreparedTrack) else a.rate
    rb = b.common_rate if isinstance(b, PreparedTrack) else b.rate
    if ra != rb:
        raise ValueError(f"{tb.name}: rate: expected the same rate as {ta.name} ({ra} Hz), got {rb} Hz; "
                         "resample first")
    if _silent(ta) or _silent(tb):
        log.info("%s / %s: a track is constant (silent): no match", ta.name, tb.name)
        return PairResult(float("nan"), 0.0, 0.0, "none")
    pa = a if isinstance(a, PreparedTrack) else PreparedTrack(a, opt)
    pb = b if isinstance(b, PreparedTrack) else PreparedTrack(b, opt)
    return _pair(pa, pb, opt)


def _silent(t: AudioTrack) -> bool:
    return not np.any(t.samples != t.samples[0])


def _pair(pa: PreparedTrack, pb: PreparedTrack, opt: PairOptions) -> PairResult:
    a, b = pa.track, pb.track
    crate = pa.coarse_rate
    coarse = {}
    if opt.emphasis in ("auto", "off"):
        coarse["plain"] = _coarse(pa.coarse, pb.coarse, crate, opt)
    if opt.emphasis in ("auto", "on"):
        coarse["onsets"] = _coarse(pa.coarse_onsets(), pb.coarse_onsets(), crate, opt)
    method = max(coarse, key=lambda k: coarse[k][1])
    if method == "onsets" and "plain" in coarse:
        # The plain tracks carry more of the signal: keep them unless the onsets clearly win
        # (a hall, where the plain peak is a reflection and lands elsewhere).
        (lp, pp, _), (lo_, po, _) = coarse["plain"], coarse["onsets"]
        if pp >= 0.5 * po and abs(lp - lo_) < 0.001:
            method = "plain"
    lag_c, psr_c, t_c = coarse[method]
    log.debug("%s / %s: coarse %s", a.name, b.name, {k: (round(v[0], 5), round(v[1], 1)) for k, v in coarse.items()})
    if not np.isfinite(lag_c) or psr_c < opt.min_psr:
        return PairResult(float("nan"), 0.0, float(psr_c), method)
    null, signif = _significance(pa, pb, coarse, method, opt)
    if not signif >= opt.min_significance:
        log.info("%s / %s: the best peak (PSR %.1f at %.4f s) is no higher than decorrelated copies reach "
                 "(PSR %.1f): no match", a.name, b.name, psr_c, lag_c, null)
        return PairResult(float("nan"), 0.0, float(psr_c), method, null_psr=null, significance=signif)
    fine = _fine(pa, pb, method, lag_c, t_c, opt)
    if fine is None:
        return PairResult(float("nan"), 0.0, float(psr_c), method, null_psr=null, significance=signif)
    offset_rel, drift, n_used, residual = fine
    # relative (sample-index) time -> file timelines: t_a = a.t0 + t_rel_a, t_b = b.t0 + t_rel_b
    # t_rel_a = t_rel_b (1 + drift) + offset_rel  =>  t_a = t_b (1 + drift) + a.t0 - b.t0 (1 + drift) + offset_rel
    offset = a.t0 - b.t0 * (1.0 + drift) + offset_rel
    return PairResult(float(offset), float(drift), float(psr_c), method, n_used, residual, null, signif)


def _fine(pa: PreparedTrack, pb: PreparedTrack, method: str, lag_c: float, t_c: float, opt: PairOptions):
    """Stages 2 and 3 (module doc): (offset_rel s, drift, windows used, residual s) or None (no overlap)."""
    rate = pa.rate
    ya, yb = pa.fine(method), pb.fine(method)
    na, nb = ya.shape[0], yb.shape[0]
    # Overlap of b with a (b's sample indices) at the coarse lag.
    ov0 = max(0, int(np.ceil(-lag_c * rate)))
    ov1 = min(nb, int(np.floor(na - 1 - lag_c * rate)))
    overlap = (ov1 - ov0) / rate
    if overlap < 0.25:
        return None
    drift_max = opt.max_drift_ppm * 1e-6
    margin = int(np.ceil((opt.search + drift_max * max(abs(t_c - ov0 / rate), abs(ov1 / rate - t_c))) * rate))
    try_drift = opt.drift and overlap >= 6.0
    starts, n_win = _window_layout(ov0, ov1, rate, opt, min_windows=6 if try_drift else 1)
    tc = (starts + 0.5 * n_win) / rate
    kw: dict = dict(weighting=opt.fine_weighting, beta=opt.beta, band=pa.band, smooth_hz=30.0,
              fade_len=max(1, int(0.005 * rate)), exclude=min(0.001, 0.5 * margin / rate), single=_SINGLE)
    pred = np.full(starts.shape[0], lag_c * rate)
    g1 = WindowedGCC(ya, _cut(yb, starts, n_win), starts, pred, margin, rate, **kw)
    v = g1.sum_correlation()
    if not np.any(v != 0):
        return None
    i = int(np.argmax(v))
    if opt.tie_weighting is not None and opt.tie_weighting != opt.fine_weighting:
        # Reverberation leaves peaks nearly as high as the direct path's, at lags set by the two
        # rooms' responses; a second weighting of the same spectra puts them elsewhere (PHAT
        # whitens every bin, SCOT only the smoothed spectrum), the direct path stays: the integer
        # peak is picked on the sum of both normalised correlations, then refined on the first.
        v2 = g1.sum_correlation(opt.tie_weighting)
        if v[i] > 0 and np.max(v2) > 0:
            j = int(np.argmax(v / v[i] + v2 / np.max(v2)))
            near = max(1, int(round(0.00025 * rate)))
            lo, hi = max(j - near, 0), min(j + near + 1, v.shape[0])
            i_new = lo + int(np.argmax(v[lo:hi]))
            if i_new != i:
                log.debug("%s / %s: %s + %s moves the fine peak by %.3f ms", pa.track.name, pb.track.name,
                          opt.fine_weighting, opt.tie_weighting, 1e3 * (i_new - i) / rate)
            i = i_new
    res0, _ = g1.sum_peak(i)
    offset_rel = (lag_c * rate + res0) / rate
    drift, n_used, residual = 0.0, 0, float("nan")
    if try_drift and starts.shape[0] >= 3:
        # each window's own peak over the whole search range, and near the summed peak (within the
        # walk the largest drift makes over the overlap): the line more windows agree with
        walk = int(np.ceil((drift_max * 0.5 * overlap + 0.001) * rate))
        best = None
        for around in (None, i):
            lags, psr = g1.window_peaks(around=around, half_width=walk)
            ok = np.isfinite(lags) & (psr >= opt.min_window_psr)
            w = np.minimum(psr, 1e3) ** 2
            line = _consensus_line(tc[ok], lags[ok] / rate, w[ok], tol=5e-5, max_slope=2 * drift_max)
            if line is not None and (best is None or w[ok][line[4]].sum() > best[0]):
                best = (w[ok][line[4]].sum(), line, ok, w)
        need = 3 if method == "plain" else 4
        if best is not None:
            _, line, ok, w = best
            c0, c1, s1, resid, keep = line
            inl = np.flatnonzero(ok)[keep]
            n_keep = inl.shape[0]
            if abs(c1) * n_win > 0.2:  # smear above a fifth of a sample: re-sample windows by the drift
                spline = spline_filter1d(yb, order=3, mode="mirror")
                m2 = int(np.ceil(0.0005 * rate)) + 2
                kw2 = dict(kw, exclude=0.5 * m2 / rate)
                g2 = WindowedGCC(ya, _warped(spline, starts[inl], n_win, c1), starts[inl], (c0 + c1 * tc[inl]) * rate,
                                 m2, rate, **kw2)
                lags2, _ = g2.window_peaks()
                ok2 = np.isfinite(lags2)
                fit2 = (_fit_line(tc[inl][ok2], lags2[ok2] / rate, w[inl][ok2], 20e-6) if ok2.sum() >= 3 else None)
                if fit2 is not None:
                    c0, c1, s1, resid, keep2 = fit2
                    n_keep = int(keep2.sum())
            dof = n_keep - 2
            t_crit = float(stdtrit(dof, 0.99)) if dof >= 1 else np.inf
            # significant, and walking more than 2 us over the overlap (below that it changes nothing)
            if abs(c1) > t_crit * s1 and abs(c1) * overlap > 2e-6 and abs(c1) <= drift_max and n_keep >= need:
                drift, offset_rel, n_used, residual = c1, c0, n_keep, resid
                log.debug("%s / %s: drift %.3f ppm (+- %.3f) from %d windows", pa.track.name, pb.track.name,
                          c1 * 1e6, s1 * 1e6, n_used)
    return offset_rel, drift, n_used, residual


def _consensus_line(t, y, w, *, tol: float, max_slope: float):
    """The line ``y = c0 + c1 t`` through most (weight ``w``) of the points within ``tol``, then fitted
    to them: (c0, c1, sigma_c1, residual rms, inlier mask) or None (fewer than 3 points agree).

    Every line through two points with ``|slope| <= max_slope`` is a candidate (RANSAC, exhaustive):
    windows whose peak is a reflection agree with no line of the others.
    """
    t, y, w = (np.asarray(v, dtype=np.float64) for v in (t, y, w))
    n = t.shape[0]
    if n < 3:
        return None
    i, j = np.triu_indices(n, 1)
    dt = t[j] - t[i]
    good = dt > 0
    i, j, dt = i[good], j[good], dt[good]
    slope = (y[j] - y[i]) / dt
    good = np.abs(slope) <= max_slope
    if not np.any(good):
        return None
    i, slope = i[good], slope[good]
    c0 = y[i] - slope * t[i]
    inl = np.abs(y[None, :] - (c0[:, None] + slope[:, None] * t[None, :])) <= tol
    score = inl @ w + 1e-9 * inl.sum(axis=1)
    keep = inl[int(np.argmax(score))]
    for _ in range(3):
        if keep.sum() < 3:
            return None
        A = np.stack([np.ones(int(keep.sum())), t[keep]], 1)
        sw = np.sqrt(w[keep])
        c, *_ = np.linalg.lstsq(A * sw[:, None], y[keep] * sw, rcond=None)
        new = np.abs(y - (c[0] + c[1] * t)) <= tol
        if np.array_equal(new, keep):
            break
        keep = new
    return _final_line(t, y, w, keep)


def _bandpass(x: np.ndarray, rate: float, band: tuple[float, float]) -> np.ndarray:
    """Zero-phase 4th-order Butterworth band-pass (a high-pass where the band reaches 0.44 of the rate:
    the track is already low-passed there)."""
    hi = min(band[1], 0.45 * rate)
    if hi >= 0.44 * rate:
        sos = butter(4, band[0], btype="high", fs=rate, output="sos")
    else:
        sos = butter(4, [band[0], hi], btype="band", fs=rate, output="sos")
    return sosfiltfilt(sos, x)
