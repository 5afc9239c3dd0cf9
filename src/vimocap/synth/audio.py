"""Synthetic camera audio: a shared scene soundtrack with a clap, heard by every camera with its
own clock offset, distance, room reverberation, gain and noise.

The scene's sound (:func:`scene_soundtrack`) is emitted from one point (a loudspeaker at the
clap position, so both the speech and the clap travel from the same place):

- the real speech recording ``arctic_a0007.wav`` (CMU ARCTIC, 4 s, shipped in
  ``vimocap/data/audio/``), resampled to the track rate and repeated with pauses of random
  length between the repetitions, over
- a shared ambient bed (pink-ish noise, the room's own sound), plus
- the clap at the known scene time ``clap_time``: a broadband noise burst with a 0.3 ms attack
  and an exponential decay (``clap_decay``), onset exactly at ``clap_time``.

Camera ``k`` (:func:`camera_track`) starts recording at scene time ``start_k`` (its sample 0)
and hears the source ``d_k / c`` later (``d_k`` the source-camera distance, ``c`` =
343 m/s): its sample ``i`` holds the source at scene time ``start_k + i / rate - d_k / c``
(fractional delays applied exactly, by a phase ramp in the frequency domain), convolved with its
own room impulse response (unit direct path, exponentially decaying noise tail, seeded RT60
and direct-to-reverberant ratio), attenuated as ``1 / d_k``, scaled by its own gain (the clap
peaks at 0.5-0.9 of full scale) and with its own noise (white + low rumble) at a random SNR.

So in camera k's own clock the clap's onset is at ``clap_time + d_k / c - start_k``.

Convention: seconds, metres, Hz; samples float32 in [-1, 1], mono.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import soundfile as sf
from scipy.fft import irfft, next_fast_len, rfft
from scipy.signal import lfilter, oaconvolve, resample_poly

from vimocap._validate import as_rng, check_int

logger = logging.getLogger(__name__)

__all__ = ["SPEED_OF_SOUND", "AudioConfig", "Soundtrack", "speech_recording", "scene_soundtrack",
           "room_impulse_response", "camera_track"]

#: Speed of sound used for the propagation delays, m/s.
SPEED_OF_SOUND = 343.0


def _pair(v, name: str, lo: float = -math.inf) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in v)
    except (TypeError, ValueError):
        raise ValueError(f"AudioConfig.{name}: expected a (min, max) pair, got {v!r}") from None
    if not (math.isfinite(a) and math.isfinite(b) and lo <= a <= b):
        raise ValueError(f"AudioConfig.{name}: expected finite min <= max (>= {lo}), got {v!r}")
    return a, b


@dataclass(frozen=True)
class AudioConfig:
    """Options of the synthetic audio.

    rate: sample rate of the tracks, Hz. speech_rms: speech RMS at 1 m from the source.
    ambient_rms: RMS of the shared ambient bed at 1 m. pause: range of the pause between speech
    repetitions, s. clap_peak: clap peak at 1 m. clap_decay: the clap's decay time constant, s.
    rt60: range of the room's reverberation time, s. drr_db: range of the direct-to-reverberant
    energy ratio, dB. clap_level: range of the clap peak in each recording (its gain), full scale.
    snr_db: range of each camera's speech-to-noise ratio, dB. speed_of_sound: m/s.
    """

    rate: int = 48000
    speech_rms: float = 0.3
    ambient_rms: float = 0.02
    pause: tuple[float, float] = (0.3, 1.2)
    clap_peak: float = 10.0
    clap_decay: float = 0.006
    rt60: tuple[float, float] = (0.25, 0.6)
    drr_db: tuple[float, float] = (0.0, 8.0)
    clap_level: tuple[float, float] = (0.5, 0.9)
    snr_db: tuple[float, float] = (18.0, 32.0)
    speed_of_sound: float = SPEED_OF_SOUND

    def __post_init__(self) -> None:
        check_int(self.rate, "AudioConfig.rate (Hz)", 8000, 192000)
        for f in ("speech_rms", "ambient_rms", "clap_peak", "clap_decay", "speed_of_sound"):
            v = getattr(self, f)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"AudioConfig.{f}: expected a non-negative number, got {v!r}")
        _pair(self.pause, "pause", 0.0)
        _pair(self.rt60, "rt60", 0.01)
        _pair(self.drr_db, "drr_db")
        _lo, hi = _pair(self.clap_level, "clap_level", 0.0)
        if hi > 1.0:
            raise ValueError(f"AudioConfig.clap_level: expected a range within (0, 1] of full scale, got {self.clap_level!r}")
        _pair(self.snr_db, "snr_db")
        if self.speed_of_sound <= 0:
            raise ValueError(f"AudioConfig.speed_of_sound: expected a positive speed, got {self.speed_of_sound!r}")


@dataclass(frozen=True)
class Soundtrack:
    """The emitted scene sound: ``samples`` (n,) float64 at ``rate`` Hz, sample ``i`` at scene
    time ``t0 + i / rate``; ``clap_time`` (scene s) and the speech repetitions' start times."""

    samples: np.ndarray
    rate: int
    t0: float
    clap_time: float
    speech_starts: tuple[float, ...]


def speech_recording(rate: int) -> np.ndarray:
    """The bundled speech (CMU ARCTIC a0007) resampled to ``rate`` Hz, float64 mono."""
    res = resources.files("vimocap").joinpath("data", "audio", "arctic_a0007.wav")
    path = Path(str(res))
    if not path.is_file():
        raise ValueError(f"speech: bundled recording {path} is missing from the package")
    x, sr = sf.read(str(path), dtype="float64", always_2d=False)
    if x.ndim == 2:
        x = x.mean(axis=1)
    if sr != rate:
        g = math.gcd(int(sr), int(rate))
        x = resample_poly(x, rate // g, int(sr) // g)
    return x


def _pink(gen: np.random.Generator, n: int) -> np.ndarray:
    """Unit-RMS pink-ish noise (Paul Kellet's economy filter on white noise)."""
    w = gen.standard_normal(n)
    b = [0.049922035, -0.095993537, 0.050612699, -0.004408786]
    a = [1.0, -2.494956002, 2.017265875, -0.522189400]
    y = lfilter(b, a, w)
    return y / (np.sqrt(np.mean(y * y)) + 1e-12)


def _clap(gen: np.random.Generator, rate: int, decay: float) -> np.ndarray:
    n = int(round(rate * min(12.0 * decay, 0.2))) + 1
    t = np.arange(n) / rate
    env = (1.0 - np.exp(-t / 3e-4)) * np.exp(-t / decay)
    burst = gen.standard_normal(n) * env
    burst[0] = 0.0
    return burst / np.abs(burst).max()


def scene_soundtrack(t_begin: float, t_end: float, clap_time: float, config: AudioConfig, rng=None) -> Soundtrack:
    """The emitted sound over scene times [t_begin, t_end] (see the module docstring)."""
    gen = as_rng(rng)
    rate = config.rate
    n = int(math.ceil((t_end - t_begin) * rate)) + 1
    out = config.ambient_rms * _pink(gen, n)
    speech = speech_recording(rate)
    speech = speech * (config.speech_rms / (np.sqrt(np.mean(speech * speech)) + 1e-12))
    starts = []
    t = t_begin + float(gen.uniform(0.0, 0.5))
    while t < t_end:
        i0 = int(round((t - t_begin) * rate))
        seg = speech[: max(0, min(len(speech), n - i0))]
        out[i0:i0 + len(seg)] += seg
        starts.append(t)
        t += len(speech) / rate + float(gen.uniform(*config.pause))
    # the clap, its onset on the sample at or just after clap_time; the fraction is a phase ramp
    pos = (clap_time - t_begin) * rate
    i0 = int(math.ceil(pos))
    clap = config.clap_peak * _clap(gen, rate, config.clap_decay)
    frac = i0 - pos  # the burst must start frac samples earlier than sample i0
    m = len(clap) + 64
    buf = np.zeros(m)
    buf[32:32 + len(clap)] = clap
    buf = _shift(buf, -frac)
    lo = i0 - 32
    a, b = max(lo, 0), min(lo + m, n)
    if b > a:
        out[a:b] += buf[a - lo:b - lo]
    return Soundtrack(out, rate, float(t_begin), float(clap_time), tuple(starts))


def _shift(x: np.ndarray, delay: float) -> np.ndarray:
    """``x`` delayed by ``delay`` samples (fractional, band-limited, circular over a padded length)."""
    if delay == 0:
        return x.copy()
    n = len(x)
    N = next_fast_len(n + 64)
    X = rfft(x, N)
    k = np.arange(len(X))
    X *= np.exp(-2j * np.pi * k * delay / N)
    return irfft(X, N)[:n]


def room_impulse_response(rate: int, rt60: float, drr_db: float, rng=None, gap: float = 0.003) -> np.ndarray:
    """Unit direct path at index 0 plus an exponentially decaying noise tail after ``gap`` s
    whose energy is ``10^(-drr_db / 10)``; length ``gap + 1.2 rt60``."""
    gen = as_rng(rng)
    n = int(rate * (gap + 1.2 * rt60))
    h = np.zeros(n)
    h[0] = 1.0
    i0 = max(1, int(round(gap * rate)))
    t = np.arange(n - i0) / rate
    tail = gen.standard_normal(n - i0) * np.exp(-6.907755 * t / rt60)
    e = float(np.sum(tail * tail))
    if e > 0:
        tail *= math.sqrt(10.0 ** (-drr_db / 10.0) / e)
    h[i0:] = tail
    return h


def camera_track(source: Soundtrack, start: float, n_samples: int, distance: float, config: AudioConfig,
                 rng=None) -> tuple[np.ndarray, dict]:
    """Camera audio (n_samples,) float32 whose sample 0 is at scene time ``start``, at
    ``distance`` metres from the source (see the module docstring).

    Returns the samples and a dict of what was drawn: ``delay`` (s), ``gain``, ``rt60``,
    ``drr_db``, ``snr_db``, ``clap_onset`` (s on this camera's clock).
    Draws from ``rng`` in a fixed order: RT60, DRR, the RIR, clap level, SNR, the noise.
    """
    gen = as_rng(rng)
    rate = source.rate
    if rate != config.rate:
        raise ValueError(f"source: rate {rate} Hz differs from AudioConfig.rate {config.rate}")
    rt60 = float(gen.uniform(*config.rt60))
    drr = float(gen.uniform(*config.drr_db))
    h = room_impulse_response(rate, rt60, drr, gen)
    delay = float(distance) / config.speed_of_sound
    pos = (start - delay - source.t0) * rate  # source index of camera sample 0
    base = int(math.floor(pos)) - len(h)  # the reverberation needs the source before the segment
    frac = pos - math.floor(pos)
    m = n_samples + len(h) + 2
    seg = np.zeros(m)
    a, b = max(base, 0), min(base + m, len(source.samples))
    if b > a:
        seg[a - base:b - base] = source.samples[a:b]
    if a - base > 0 or base + m > len(source.samples):
        logger.debug("camera_track: the recording reaches outside the soundtrack; padded with silence")
    seg = _shift(seg, -frac)  # sample j now holds the source at index base + j + frac
    wet = oaconvolve(seg, h)[len(h):len(h) + n_samples]
    wet /= max(float(distance), 0.5)
    clap_i = (source.clap_time + delay - start) * rate
    lo = int(max(0, math.floor(clap_i) - 5))
    hi = int(min(n_samples, lo + int(0.05 * rate)))
    peak = float(np.abs(wet[lo:hi]).max()) if hi > lo else float(np.abs(wet).max())
    level = float(gen.uniform(*config.clap_level))
    gain = level / max(peak, 1e-9)
    y = wet * gain
    snr = float(gen.uniform(*config.snr_db))
    speech_rms = config.speech_rms / max(float(distance), 0.5) * gain
    noise_rms = speech_rms * 10.0 ** (-snr / 20.0)
    white = gen.standard_normal(n_samples)
    rumble = lfilter([0.01], [1.0, -0.99], gen.standard_normal(n_samples))
    rumble /= np.sqrt(np.mean(rumble * rumble)) + 1e-12
    y += noise_rms * (0.8 * white + 0.6 * rumble)
    clipped = int(np.count_nonzero(np.abs(y) > 1.0))
    if clipped:
        logger.info("camera_track: %d samples clipped at full scale", clipped)
    y = np.clip(y, -1.0, 1.0).astype(np.float32)
    info = {"delay": delay, "gain": gain, "rt60": rt60, "drr_db": drr, "snr_db": snr,
            "clap_onset": source.clap_time + delay - start, "distance": float(distance)}
    return y, info
