"""Audio offsets between two tracks: sign convention, edge cases, sub-sample recovery."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import lfilter

from vimocap.sync import PairOptions, as_track, correlate, fade, pair_offset, sync_audio
from vimocap.sync import simulate as sim

RATE = 16000


def _source(seconds: float, rng) -> np.ndarray:
    """Speech-like source: bursts of coloured noise with pauses (deterministic per seed)."""
    rng = np.random.default_rng(rng)
    n = int(seconds * RATE)
    x = lfilter([1.0], [1.0, -0.9], rng.standard_normal(n))
    env = np.repeat(rng.uniform(0, 1, n // 1600 + 1) > 0.35, 1600)[:n].astype(float)
    return x * env


def _cams(src, offsets, *, rates=None, gains=None, snr=None, dur=None, rng=0, drifts=None):
    rates = rates or [RATE] * len(offsets)
    gains = gains or [1.0] * len(offsets)
    drifts = drifts or [0.0] * len(offsets)
    out = []
    for k, (o, r, g, d) in enumerate(zip(offsets, rates, gains, drifts)):
        length = (dur if dur is not None else src.shape[0] / RATE - max(offsets)) 
        out.append((sim.camera_track(src, RATE, rate=r, duration=length, offset=o, gain=g, snr_db=snr,
                                     drift=d, rng=rng + 1000 + k), r))
    return out


def test_convention_sync_offset_sign():
    """A file that started recording 2 s AFTER the first has offset +2.0 (time to ADD to its timestamps)."""
    src = _source(8.0, 1)
    first = src[: 6 * RATE]
    later = src[2 * RATE: 8 * RATE]  # started 2 s after `first`
    res = sync_audio([(first, RATE), (later, RATE)], names=["first", "later"])
    assert res.reference == "first"
    assert res.offsets["first"] == 0.0
    assert res.offsets["later"] == pytest.approx(2.0, abs=1e-5)
    # the event at later's own t=1 s happens at first's t=3 s
    assert res.to_reference("later", 1.0) == pytest.approx(3.0, abs=1e-5)
    # and the pairwise GCC lag has the same sign
    p = correlate(fade(first, 800), fade(later, 800), RATE)
    assert p.lag == pytest.approx(2.0, abs=1e-4)


def test_silence_is_no_match_not_a_random_offset():
    src = _source(5.0, 2)
    silent = np.zeros(4 * RATE)
    r = pair_offset(as_track(src, RATE), as_track(silent, RATE))
    assert r.confidence == 0.0 and np.isnan(r.offset)
    with pytest.raises(ValueError, match=r"track1.*silent"):
        sync_audio([(src, RATE), (silent, RATE)])
    res = sync_audio([(src, RATE), (silent, RATE)], strict=False)
    assert np.isnan(res.offsets["track1"]) and res.confidence["track1"] == 0.0


def test_unrelated_noise_is_no_match():
    rng = np.random.default_rng(3)
    a, b = rng.standard_normal(4 * RATE), rng.standard_normal(4 * RATE)
    r = pair_offset(as_track(a, RATE), as_track(b, RATE))
    assert not r.ok or r.confidence < PairOptions().min_psr


def test_clipping():
    src = _source(8.0, 4)
    (a, _), (b, _) = _cams(src, [0.0, 1.23456], gains=[1.0, 30.0], dur=6.0)
    b = np.clip(b, -1.0, 1.0)  # heavily clipped camera
    assert np.mean(np.abs(b) >= 1.0) > 0.2
    res = sync_audio([(a, RATE), (b, RATE)])
    assert res.offsets["track1"] == pytest.approx(1.23456, abs=2e-5)


def test_track_shorter_than_offset():
    """The second camera starts 3 s after the first and records only 1.5 s."""
    src = _source(6.0, 5)
    a = sim.camera_track(src, RATE, rate=RATE, duration=6.0, offset=0.0)
    b = sim.camera_track(src, RATE, rate=RATE, duration=1.5, offset=3.0)
    res = sync_audio([(a, RATE), (b, RATE)])
    assert res.offsets["track1"] == pytest.approx(3.0, abs=2e-5)


def test_mono_and_stereo_arrays():
    src = _source(7.0, 6)
    (a, _), (b, _) = _cams(src, [0.0, 0.5], dur=5.0)
    stereo = np.stack([b, 0.5 * b], axis=1)
    res = sync_audio([(a, RATE), (stereo, RATE)])
    assert res.offsets["track1"] == pytest.approx(0.5, abs=2e-5)


def test_mismatched_rates_441_and_48k():
    src = _source(8.0, 7)
    cams = _cams(src, [0.0, 1.0101], rates=[44100, 48000], snr=20, dur=6.0)
    res = sync_audio(cams)
    assert res.rate == 44100
    assert res.offsets["track1"] == pytest.approx(1.0101, abs=2e-5)


def test_fade_prevents_edge_click_match():
    """Whitened abrupt starts/ends must not win: tracks that start/end abruptly on loud sound."""
    src = _source(10.0, 8)
    src = src + 0.3 * np.sin(2 * np.pi * 220 * np.arange(src.shape[0]) / RATE)  # never silent
    a = src[: 7 * RATE]
    b = src[int(2.5 * RATE): int(9.5 * RATE)]
    res = sync_audio([(a, RATE), (b, RATE)])
    assert res.offsets["track1"] == pytest.approx(2.5, abs=2e-5)


def test_real_speech_arctic(shared_data):
    import soundfile as sf

    x, fs = sf.read(shared_data / "audio" / "arctic_a0007.wav")
    src = np.concatenate([np.zeros(fs), x, np.zeros(fs)])
    cams = [(sim.camera_track(src, fs, rate=r, duration=4.0, offset=o, gain=g, snr_db=10, rng=k), r)
            for k, (o, r, g) in enumerate([(0.0, 48000, 1.0), (1.2345678, 44100, 0.2)])]
    res = sync_audio(cams)
    assert res.offsets["track1"] == pytest.approx(1.2345678, abs=2e-5)


@settings(max_examples=15, deadline=None)
@given(offset=st.floats(0.0, 2.0), gain=st.floats(0.05, 20.0), seed=st.integers(0, 2**16))
def test_property_subsample_offset_recovery(offset, gain, seed):
    src = _source(6.0, seed)
    a = sim.camera_track(src, RATE, rate=RATE, duration=3.5, offset=0.0, snr_db=20, rng=seed + 100)
    b = sim.camera_track(src, RATE, rate=RATE, duration=3.5, offset=offset, gain=gain, snr_db=20, rng=seed + 200)
    r = pair_offset(as_track(a, RATE), as_track(b, RATE), PairOptions(drift=False))
    assert r.ok
    assert abs(r.offset - offset) < 0.05 / RATE  # a twentieth of a sample


def test_drift_is_estimated():
    src = _source(26.0, 9)
    cams = _cams(src, [0.0, 0.8], dur=25.0, drifts=[0.0, 80e-6], snr=20)
    res = sync_audio(cams)
    assert res.drift_ppm["track1"] == pytest.approx(80.0, abs=1.0)
    assert res.offsets["track1"] == pytest.approx(0.8, abs=3e-5)
    # right at the end of the track too
    t_end = 24.0
    true_end = t_end + 0.8 + 80e-6 * t_end
    assert res.to_reference("track1", t_end) == pytest.approx(true_end, abs=3e-5)


@pytest.mark.parametrize("kind", ["unrelated speech-like", "white noise", "dither"])
def test_unrelated_sound_noise_and_dither_are_refused_for_every_seed(kind):
    """Two recordings of different sounds: the best peak is no higher than the peaks of decorrelated
    (time-reversed) copies, so no offset is stored, whatever the seed (on main: 10 of 10 of the
    speech-like pairs were accepted at a PSR of 9-15, each with a wrong offset)."""
    accepted = []
    for seed in range(10):
        rng = np.random.default_rng(seed)
        n = 6 * RATE
        if kind == "unrelated speech-like":
            a, b = _source(6.0, 100 * seed), _source(6.0, 100 * seed + 1)
        elif kind == "white noise":
            a, b = rng.standard_normal(n), rng.standard_normal(n)
        else:  # one or two LSB of 16-bit audio: a camera that records nothing
            a, b = (np.round(rng.uniform(-1.5, 1.5, n)) / 32768 for _ in range(2))
        r = pair_offset(as_track(a, RATE), as_track(b, RATE))
        if r.ok:
            accepted.append((seed, r.offset, r.confidence))
        else:
            with pytest.raises(ValueError, match="track1: cannot be synchronised to track0"):
                sync_audio([(a, RATE), (b, RATE)])
    assert accepted == []


def test_a_real_match_stands_far_above_its_decorrelated_copies():
    src = _source(8.0, 11)
    (a, _), (b, _) = _cams(src, [0.0, 1.3], dur=6.0, snr=10)
    r = pair_offset(as_track(a, RATE), as_track(b, RATE))
    assert r.ok and r.offset == pytest.approx(1.3, abs=2e-5)
    assert r.null_psr > 0 and r.significance > 5
    res = sync_audio([(a, RATE), (b, RATE)])
    assert res.significance["track1"] == pytest.approx(r.significance)
    assert res.to_dict()["significance"]["track1"] == pytest.approx(r.significance)


def test_a_match_barely_above_chance_is_flagged(shared_data, caplog):
    """Speech in a hall (RT60 2 s, DRR -18 dB): the peak stands only about twice above the
    decorrelated copies', and the offset is 4 ms off: accepted, but with a warning naming the file."""
    import logging

    import soundfile as sf

    x, fs = sf.read(shared_data / "audio" / "arctic_a0007.wav")
    speech = np.concatenate([x, np.zeros(fs // 2), x, np.zeros(fs // 3), x])
    rng = np.random.default_rng(0)
    off = float(rng.uniform(0.2, 2.0))
    tracks = [(sim.camera_track(speech, fs, rate=fs, duration=8.0, offset=o, snr_db=10, rng=rng,
                                rir=sim.room_impulse_response(fs, rt60=2.0, drr_db=-18, rng=rng)), fs)
              for o in (0.0, off)]
    with caplog.at_level(logging.WARNING):
        res = sync_audio(tracks)
    assert 1.5 <= res.significance["track1"] < 3.0
    assert any(r.getMessage().startswith("track1: its audio match with the others stands only") for r in caplog.records)
