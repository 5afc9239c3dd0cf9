"""Claps: onsets in audio and spikes in accelerometers, matched to give the IMU clock offset.

A clap's time is where its signal crosses a threshold on the RISING edge, interpolated
linearly between the two samples around the crossing; the maximum of ``|a|`` comes late (the
spike's peak follows the contact by about a sample period) and is quantised to the sample period.

Convention: the IMU ``offset`` is the time to ADD to the IMUs' own timestamps to place them
on the reference (audio) timeline, ``t_ref = t_imu + offset + drift * t_imu``. The sound reaches
the microphone ``|x_mic - x_clap| / c`` after the contact; that delay is subtracted from the
audio onsets before matching.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter
from scipy.signal import butter, find_peaks, sosfiltfilt

from vimocap._validate import as_float_array, check_finite, check_positive

log = logging.getLogger(__name__)


def _rising_crossing(t: np.ndarray, y: np.ndarray, i_peak: int, level: float, max_back: int,
                     max_dt: float) -> float:
    """Time where ``y`` last crosses ``level`` upwards before ``i_peak`` (linear interpolation); NaN if none."""
    lo = max(0, i_peak - max_back)
    seg = y[lo:i_peak + 1]
    below = np.flatnonzero(seg < level)
    if below.size == 0:
        return float("nan")
    k = lo + int(below[-1])
    if k + 1 > i_peak or t[k + 1] - t[k] > max_dt:
        return float("nan")
    y0, y1 = y[k], y[k + 1]
    f = (level - y0) / (y1 - y0) if y1 != y0 else 0.0
    return float(t[k] + f * (t[k + 1] - t[k]))


def _events(t, m, *, height, min_separation, fraction, pre, max_dt):
    """Onset times of the spikes of ``m`` (>= 0) above ``height``."""
    dt = float(np.median(np.diff(t)))
    dist = max(1, int(round(min_separation / dt)))
    peaks, _ = find_peaks(m, height=height, distance=dist)
    out = []
    n_pre = max(2, int(round(pre / dt)))
    for p in peaks:
        base_seg = m[max(0, p - n_pre):max(1, p - max(1, int(round(0.01 / dt))))]
        base = float(np.median(base_seg)) if base_seg.size else 0.0
        level = base + fraction * (m[p] - base)
        tc = _rising_crossing(t, m, int(p), level, n_pre, max_dt)
        if np.isfinite(tc):
            out.append(tc)
        else:
            log.info("spike at t=%.3f s skipped: no clean rising edge (gap or starts the record)", t[p])
    return np.array(out)


def detect_audio_claps(samples, rate: float, *, t0: float = 0.0, band: tuple[float, float] = (1000.0, 8000.0),
                       threshold_db: float = 20.0, fraction: float = 0.1, min_separation: float = 0.2,
                       tau: float = 0.0002) -> np.ndarray:
    """Clap onset times (s, on the track's timeline ``t0 + i / rate``) in a mono track ``(n,)``.

    The track is band-passed to ``band`` Hz (claps are broadband; speech and hum are weaker
    there), its energy smoothed over ``tau`` s; a clap is a peak ``threshold_db`` above the
    median energy before it, timed where the energy crosses ``fraction`` of its rise.
    """
    x = as_float_array(samples, "samples")
    if x.ndim != 1:
        raise ValueError(f"samples: expected shape (n,), got {x.shape}")
    check_finite(x, "samples")
    rate = check_positive(rate, "rate")
    hi = min(band[1], 0.45 * rate)
    sos = butter(4, [band[0], hi], btype="band", fs=rate, output="sos")
    y = sosfiltfilt(sos, x)
    a = np.exp(-1.0 / (tau * rate))
    from scipy.signal import lfilter

    e = lfilter([1 - a], [1, -a], y * y)
    e = lfilter([1 - a], [1, -a], e[::-1])[::-1]
    if not np.any(e > 0):
        return np.zeros(0)
    floor = float(np.median(e))
    t = t0 + np.arange(x.shape[0]) / rate
    ev = _events(t, e, height=max(floor, 1e-30) * 10 ** (threshold_db / 10), min_separation=min_separation,
                 fraction=fraction, pre=0.05, max_dt=2.0 / rate)
    # a clap must stand out from what precedes it, not only from the track's median
    keep = []
    for tc in ev:
        i = int(round((tc - t0) * rate))
        before = e[max(0, i - int(0.05 * rate)):max(1, i - int(0.002 * rate))]
        after = e[i:i + int(0.01 * rate)]
        if after.size and before.size and np.max(after) >= 10 ** (threshold_db / 10) * max(np.median(before), 1e-30):
            keep.append(tc)
    return np.array(keep)


def detect_accel_claps(t, acc, *, threshold: float | None = None, k_sigma: float = 12.0, fraction: float = 0.3,
                       min_separation: float = 0.2, highpass_window: float = 0.3) -> np.ndarray:
    """Clap times (s, on the IMU clock) from accelerometer samples.

    ``t`` ``(n,)`` increasing timestamps, s (gaps allowed: a crossing across a gap is skipped);
    ``acc`` ``(n, 3)`` m/s² (or ``(n,)`` magnitudes). The signal is the magnitude of the
    acceleration minus its running median over ``highpass_window`` s (gravity and slow motion
    removed); a clap is a spike above ``threshold`` m/s² (default ``k_sigma`` robust standard
    deviations of that signal), timed where it crosses ``fraction`` of its height on the rising edge.
    """
    t = as_float_array(t, "t")
    a = as_float_array(acc, "acc")
    if t.ndim != 1 or t.shape[0] < 8:
        raise ValueError(f"t: expected shape (n,) with n >= 8, got {t.shape}")
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] != t.shape[0]:
        raise ValueError(f"acc: expected shape ({t.shape[0]}, 3) or ({t.shape[0]},), got {np.shape(acc)}")
    check_finite(t, "t")
    check_finite(a, "acc")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t: expected strictly increasing timestamps")
    dt = float(np.median(np.diff(t)))
    w = max(3, int(round(highpass_window / dt)) | 1)
    base = median_filter(a, size=(w, 1), mode="nearest")
    m = np.linalg.norm(a - base, axis=1)
    if threshold is None:
        sig = 1.4826 * float(np.median(np.abs(m - np.median(m))))
        threshold = float(np.median(m) + k_sigma * max(sig, 1e-12))
    return _events(t, m, height=threshold, min_separation=min_separation, fraction=fraction, pre=0.1,
                   max_dt=1.5 * dt)


def merge_imu_claps(per_imu: list, *, tolerance: float = 0.03) -> np.ndarray:
    """One time per clap from several IMUs on one clock: detections within ``tolerance`` s are averaged."""
    allt = np.sort(np.concatenate([np.asarray(x, dtype=np.float64).ravel() for x in per_imu]))
    if allt.size == 0:
        return allt
    groups = [[allt[0]]]
    for x in allt[1:]:
        if x - groups[-1][-1] <= tolerance:
            groups[-1].append(x)
        else:
            groups.append([x])
    return np.array([np.mean(g) for g in groups])


@dataclass(frozen=True)
class ClapSyncResult:
    """IMU clock on the reference timeline: ``t_ref = t_imu + offset + drift * t_imu``.

    ``offset`` s; ``drift_ppm`` (0 unless >= 3 claps spanning >= 10 s); ``pairs`` ``(m, 2)``:
    the matched (audio time minus propagation delay, IMU time); ``residuals`` ``(m,)`` s;
    ``rms`` s; ``n_audio``, ``n_imu``: claps found in each.
    """

    offset: float
    drift_ppm: float
    pairs: np.ndarray
    residuals: np.ndarray
    rms: float
    n_audio: int
    n_imu: int


def match_claps(audio_times, imu_times, *, propagation_delay=0.0, tolerance: float = 0.05,
                drift: bool = True, min_span: float = 10.0) -> ClapSyncResult:
    """Match audio clap onsets (reference timeline, s) with IMU clap times (IMU clock, s).

    ``propagation_delay``: s, scalar or one per audio clap (``|x_mic - x_clap| / c``), subtracted
    from the audio times. The offset that matches the most claps within ``tolerance`` s wins; then
    a least-squares fit (offset, and drift when ``drift`` and >= 3 claps span ``min_span`` s).
    Raises ``ValueError`` when no clap can be matched.
    """
    ta = as_float_array(audio_times, "audio_times").ravel() - np.asarray(propagation_delay, dtype=np.float64)
    ti = as_float_array(imu_times, "imu_times").ravel()
    if ta.size == 0 or ti.size == 0:
        raise ValueError(f"audio_times, imu_times: expected at least one clap in each, got {ta.size} and {ti.size}")
    best = None
    for c in (ta[:, None] - ti[None, :]).ravel():
        d = np.abs(ta[:, None] - (ti[None, :] + c))
        j = np.argmin(d, axis=1)
        ok = d[np.arange(ta.size), j] <= tolerance
        # one IMU clap per audio clap
        used: dict = {}  # IMU clap -> audio clap
        for i in np.flatnonzero(ok):
            if j[i] not in used or d[i, j[i]] < d[used[j[i]], j[i]]:
                used[j[i]] = i
        score = (len(used), -sum(d[i, jj] for jj, i in used.items()))
        if best is None or score > best[0]:
            best = (score, used)
    assert best is not None  # ta and ti are not empty
    used = best[1]
    if not used:
        raise ValueError("audio_times, imu_times: no clap matches within the tolerance")
    ia = np.array(sorted(used.values()))
    ii = np.array([k for k, _ in sorted(used.items(), key=lambda kv: kv[1])])
    pa, pi = ta[ia], ti[ii]
    span = float(np.ptp(pi)) if pi.size else 0.0
    if drift and pi.size >= 3 and span >= min_span:
        A = np.stack([np.ones_like(pi), pi], 1)
        (off, dr), *_ = np.linalg.lstsq(A, pa - pi, rcond=None)
    else:
        off, dr = float(np.mean(pa - pi)), 0.0
    res = pa - (pi + off + dr * pi)
    return ClapSyncResult(float(off), float(1e6 * dr), np.stack([pa, pi], 1), res,
                          float(np.sqrt(np.mean(res**2))), int(ta.size), int(ti.size))
