"""The fast paths of the audio sync (batched window GCC, batched Newton, prepared tracks, decimation,
drift consensus) against the plain references they replace."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.fft import irfft, next_fast_len
from scipy.signal import lfilter

from vimocap.sync import PairOptions, as_track, correlate, fade, pair_offset, resample, sync_audio
from vimocap.sync import simulate as sim
from vimocap.sync.gcc import _newton_refine, newton_refine_batch, weighted_cross_spectrum
from vimocap.sync.pairwise import _consensus_line, _fine, prepare_track
from vimocap.sync.windowed import WindowedGCC

RATE = 16000


def _source(seconds: float, seed: int, rate: int = RATE) -> np.ndarray:
    """Speech-like: bursts of coloured noise with pauses (deterministic per seed)."""
    rng = np.random.default_rng(seed)
    n = int(seconds * rate)
    x = lfilter([1.0], [1.0, -0.9], rng.standard_normal(n))
    env = np.repeat(rng.uniform(0, 1, n // (rate // 10) + 1) > 0.35, rate // 10)[:n].astype(float)
    return x * env


def _pair(offset: float, *, seconds: float = 8.0, snr=20.0, seed: int = 0, rate: int = RATE, room=None,
          drift: float = 0.0):
    src = _source(seconds + offset + 1.0, seed, rate)
    rng = np.random.default_rng(seed + 7)
    out = []
    for k, (o, d) in enumerate([(0.0, 0.0), (offset, drift)]):
        h = None if room is None else sim.room_impulse_response(rate, rt60=room[0], drr_db=room[1], rng=rng)
        out.append(sim.camera_track(src, rate, rate=rate, duration=seconds, offset=o, drift=d, snr_db=snr, rir=h,
                                    gain=0.5 + k, rng=rng))
    return out


# ----------------------------------------------------------------------------- Newton
def _dense_max(G: np.ndarray, nfft: int) -> float:
    """Reference: the maximum of the band-limited correlation near lag 0, by brute force on a fine grid."""
    k = np.arange(G.shape[0])
    c = np.where((k == 0) | ((nfft % 2 == 0) & (k == nfft // 2)), 1.0, 2.0) * G
    taus = np.linspace(-1.0, 1.0, 20001)
    vals = np.array([np.sum((c * np.exp(2j * np.pi * k * t / nfft)).real) for t in taus])
    i = int(np.argmax(vals))
    return float(taus[i])


def test_newton_batch_matches_single_rows_and_brute_force():
    rng = np.random.default_rng(1)
    nfft = 4096
    k = np.arange(nfft // 2 + 1)
    rows, refs = [], []
    for frac in (-0.4, -0.1, 0.0, 0.23, 0.49):
        # a band-limited peak at lag `frac` samples, plus a little noise
        G = np.exp(-2j * np.pi * k * frac / nfft) * ((k > 20) & (k < 1500))
        G = G + 0.05 * (rng.standard_normal(G.shape) + 1j * rng.standard_normal(G.shape)) * (G != 0)
        rows.append(G)
        refs.append(_dense_max(G, nfft))
    G = np.array(rows)
    r = irfft(G, nfft, axis=1)
    tau = newton_refine_batch(G, nfft, r[:, -1], r[:, 0], r[:, 1], blocks=8192)
    single = [_newton_refine(g, nfft, rr[-1], rr[0], rr[1]) for g, rr in zip(G, r)]
    np.testing.assert_allclose(tau, single, atol=1e-9)
    np.testing.assert_allclose(tau, refs, atol=2e-4)  # the grid step is 1e-4
    # fewer blocks: the same maximum to well under 1e-3 sample
    np.testing.assert_allclose(newton_refine_batch(G, nfft, r[:, -1], r[:, 0], r[:, 1], blocks=2048), tau, atol=1e-4)


# ----------------------------------------------------------------------------- windowed GCC
def test_single_window_matches_correlate():
    """One window: the batched path is correlate() on the same faded segment and window."""
    a, b = _pair(1.2345, snr=20, seed=2)
    s, n, margin = 4000, 40000, 800
    lag_pred = 1.2345 * RATE + 37.3  # prediction 37 samples off
    g = WindowedGCC(a, b[s:s + n][None, :], [s], [lag_pred], margin, RATE, weighting="scot", beta=1.0,
                    band=(100.0, 7200.0), fade_len=80)
    lags, psr = g.window_peaks()
    # the plain reference: the same segment of a and the same faded window, one correlate() call
    l0 = int(np.floor(lag_pred))
    seg = a[s + l0 - margin: s + l0 + n + margin + 1].copy()
    ramp = np.sin(0.5 * np.pi * (np.arange(margin) + 0.5) / margin) ** 2
    seg[:margin] *= ramp
    seg[-margin:] *= ramp[::-1]
    win = fade(b[s:s + n], 80)
    frac = lag_pred - l0
    p = correlate(seg, win, RATE, lag_range=(0.0, (2 * margin + 1) / RATE), weighting="scot", beta=1.0,
                  band=(100.0, 7200.0), smooth_hz=30.0)
    ref = p.lag_samples + l0 - margin
    assert lags[0] == pytest.approx(ref, abs=1e-3)
    assert abs(lags[0] - 1.2345 * RATE) < 0.05
    assert abs(frac) < 1  # (the prediction's fraction is only a rotation)
    res, sum_psr = g.sum_peak()
    assert lag_pred + res == pytest.approx(lags[0], abs=1e-3)
    assert sum_psr > 8 and psr[0] > 8


def test_window_sum_matches_whole_overlap_correlation_and_single_precision():
    a, b = _pair(0.7391, seconds=10.0, snr=10, seed=3, room=(0.3, -4.0))
    ov = b.shape[0] - int(0.8 * RATE)
    n_win = ov // 5
    starts = np.arange(5) * n_win
    wins = np.stack([b[s:s + n_win] for s in starts])
    pred = np.full(5, 0.7391 * RATE - 120.0)  # the coarse lag 7.5 ms off
    kw = dict(weighting="scot", beta=1.0, band=(100.0, 7200.0), fade_len=80)
    g64 = WindowedGCC(a, wins, starts, pred, 1000, RATE, **kw)
    g32 = WindowedGCC(a, wins, starts, pred, 1000, RATE, single=True, **kw)
    r64, _ = g64.sum_peak()
    r32, _ = g32.sum_peak()
    assert r64 == pytest.approx(r32, abs=1e-3)
    np.testing.assert_allclose(g64.window_peaks()[0], g32.window_peaks()[0], atol=1e-3)
    # the plain reference: one GCC of the whole stretch the windows cover
    nfft = next_fast_len(a.shape[0] + n_win * 5, real=True)
    G = weighted_cross_spectrum(fade(a, 800), fade(b[: n_win * 5], 80), RATE, nfft, weighting="scot", beta=1.0,
                                band=(100.0, 7200.0))
    p = correlate(fade(a, 800), fade(b[: n_win * 5], 80), RATE, lag_range=(0.70, 0.78), weighting="scot", beta=1.0,
                  band=(100.0, 7200.0))
    assert G.shape[0] == nfft // 2 + 1
    assert pred[0] + r64 == pytest.approx(p.lag_samples, abs=0.1)
    assert abs(pred[0] + r64 - 0.7391 * RATE) < 0.25  # reverberation biases both by as much


def test_windowed_gcc_rejects_bad_input():
    a = np.random.default_rng(0).standard_normal(1000)
    with pytest.raises(ValueError, match="margin"):
        WindowedGCC(a, a[None, :200], [0], [0.0], 0, RATE)
    with pytest.raises(ValueError, match="weighting"):
        WindowedGCC(a, a[None, :200], [0], [0.0], 10, RATE, weighting="gauss")
    with pytest.raises(ValueError, match="b_windows"):
        WindowedGCC(a, a[:200], [0], [0.0], 10, RATE)
    g = WindowedGCC(a, a[None, :200], [0], [0.0], 10, RATE)
    with pytest.raises(ValueError, match="weighting"):
        g.sum_correlation("gauss")


# ----------------------------------------------------------------------------- the pipeline's fast paths
def test_fine_search_recovers_a_coarse_lag_tens_of_ms_off():
    """The fine stage searches +-60 ms: a coarse peak on a reflection 35 ms away is corrected."""
    a, b = _pair(1.5, snr=20, seed=4)
    pa, pb = prepare_track(as_track(a, RATE)), prepare_track(as_track(b, RATE))
    for wrong in (-0.035, 0.035):
        off, drift, _, _ = _fine(pa, pb, "plain", 1.5 + wrong, 4.0, PairOptions())
        assert off == pytest.approx(1.5, abs=2e-6)
        assert drift == 0.0
    # the old 20 ms search would not reach it
    off, _, _, _ = _fine(pa, pb, "plain", 1.535, 4.0, PairOptions(search=0.02))
    assert abs(off - 1.5) > 1e-3


def test_prepared_direct_resampling_matches_two_stage_reference():
    """sync_audio resamples each track straight to the analysis rate; the reference resamples to the
    common rate first (audio_io.resample) and lets pair_offset decimate."""
    src = _source(10.0, 5, 48000)
    a = sim.camera_track(src, 48000, rate=44100, duration=8.0, offset=0.0, snr_db=20, rng=1)
    b = sim.camera_track(src, 48000, rate=48000, duration=8.0, offset=1.23456, snr_db=20, rng=2)
    res = sync_audio([(a, 44100), (b, 48000)], drift=False)
    ref = pair_offset(resample(as_track(a, 44100), 44100), resample(as_track(b, 48000), 44100),
                      PairOptions(drift=False))
    assert res.rate == 44100
    assert res.offsets["track1"] == pytest.approx(ref.offset, abs=2e-6)
    assert res.offsets["track1"] == pytest.approx(1.23456, abs=5e-6)
    pa = prepare_track(as_track(b, 48000), rate=44100)
    assert pa.rate == 22050 and pa.common_rate == 44100 and pa.coarse_rate == 7350
    assert pa.samples.shape[0] == pytest.approx(8.0 * 22050, abs=2)


def test_decimated_analysis_matches_full_rate():
    src = _source(10.0, 6, 44100)
    a = sim.camera_track(src, 44100, rate=44100, duration=8.0, offset=0.0, snr_db=10, rng=3)
    b = sim.camera_track(src, 44100, rate=44100, duration=8.0, offset=0.98765, snr_db=10, rng=4)
    fast = pair_offset(as_track(a, 44100), as_track(b, 44100))
    full = pair_offset(as_track(a, 44100), as_track(b, 44100), PairOptions(decimate=False))
    assert fast.offset == pytest.approx(full.offset, abs=5e-6)  # a fifth of a sample at 44.1 kHz
    assert fast.offset == pytest.approx(0.98765, abs=5e-6)


def test_tie_weighting_option():
    a, b = _pair(0.5, snr=10, seed=8, room=(0.4, -6.0))
    with_tie = pair_offset(as_track(a, RATE), as_track(b, RATE))
    without = pair_offset(as_track(a, RATE), as_track(b, RATE), PairOptions(tie_weighting=None))
    assert with_tie.offset == pytest.approx(0.5, abs=2e-5)
    assert without.offset == pytest.approx(0.5, abs=2e-5)
    with pytest.raises(ValueError, match="tie_weighting"):
        pair_offset(as_track(a, RATE), as_track(b, RATE), PairOptions(tie_weighting="gauss"))
    with pytest.raises(ValueError, match="window"):
        pair_offset(as_track(a, RATE), as_track(b, RATE), PairOptions(window=0.0))
    with pytest.raises(ValueError, match="rate"):
        prepare_track(as_track(a, RATE), rate=-1.0)


# ----------------------------------------------------------------------------- drift
def test_consensus_line_ignores_windows_on_reflections():
    rng = np.random.default_rng(9)
    t = np.linspace(1.0, 15.0, 12)
    y = 2.0 + 50e-6 * t + 2e-6 * rng.standard_normal(t.shape)
    y[[2, 5, 9]] += np.array([1.4e-3, -3.1e-3, 1.4e-3])  # the same reflections in three windows
    w = np.ones_like(t)
    c0, c1, s1, resid, keep = _consensus_line(t, y, w, tol=5e-5, max_slope=4e-4)
    assert c1 == pytest.approx(50e-6, abs=1e-6)
    assert c0 == pytest.approx(2.0, abs=1e-5)
    assert keep.sum() == 9 and not keep[[2, 5, 9]].any()
    assert s1 < 1e-6 and resid < 1e-5
    # a plain least-squares line through all of them is far off: the consensus is what makes it right
    A = np.stack([np.ones_like(t), t], 1)
    assert abs(np.linalg.lstsq(A, y, rcond=None)[0][1] - 50e-6) > 5e-6
    assert _consensus_line(t[:2], y[:2], w[:2], tol=5e-5, max_slope=4e-4) is None


def test_drift_on_a_short_overlap_and_no_false_drift():
    """50 ppm over 10 s (a 0.5 ms walk) is found; at 0 dB without drift none is reported."""
    a, b = _pair(0.6, seconds=10.0, snr=20, seed=10, drift=50e-6)
    r = pair_offset(as_track(a, RATE), as_track(b, RATE))
    assert r.drift_ppm == pytest.approx(50.0, abs=3.0)
    assert r.offset == pytest.approx(0.6, abs=2e-5)
    for seed in (11, 12, 13):
        a, b = _pair(0.6, seconds=10.0, snr=0, seed=seed)
        r = pair_offset(as_track(a, RATE), as_track(b, RATE))
        assert r.drift == 0.0
        assert r.offset == pytest.approx(0.6, abs=3e-5)


def test_claps_in_a_hall_use_the_onsets():
    rate = 16000
    rng = np.random.default_rng(14)
    src = 0.3 * _source(12.0, 14, rate)
    n = int(0.02 * rate)
    env = np.exp(-np.arange(n) / (0.003 * rate))
    for tc in (3.0, 6.5, 9.0):
        i = int(tc * rate)
        src[i:i + n] += 30.0 * rng.standard_normal(n) * env  # claps far louder than the speech
    tracks = []
    for o in (0.0, 1.111):
        h = sim.room_impulse_response(rate, rt60=2.0, drr_db=-18.0, rng=rng)
        tracks.append(sim.camera_track(src, rate, rate=rate, duration=10.0, offset=o, snr_db=20, rir=h, rng=rng))
    r = pair_offset(as_track(tracks[0], rate), as_track(tracks[1], rate))
    assert r.method == "onsets"
    assert r.offset == pytest.approx(1.111, abs=1e-5)
    assert r.significance > 1.5  # the claps: well above what one clap lined up by chance reaches
    # the plain tracks' peak is the hall's reverberation: no higher than chance, so no match (it
    # used to be taken, at a wrong offset)
    plain = pair_offset(as_track(tracks[0], rate), as_track(tracks[1], rate), PairOptions(emphasis="off"))
    assert not plain.ok or abs(plain.offset - 1.111) > 1e-4
