"""Reading audio tracks from video files (PyAV) or recorder files (soundfile).

Every track is returned mono (channels averaged) as float64 with the time of its
first sample on the file's own media timeline. For a video file that time is the
audio frames' presentation timestamp (``pts * time_base``) — the same clock as the
video frames' timestamps — not zero: AAC encoders add priming samples and muxers
shift the first packet, so counting samples from zero would be off by 10 to 50 ms.
Samples are placed by the timestamps of the decoded frames; a gap between frames is
filled with zeros and an overlap is overwritten by the later frame.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np
from scipy.signal import resample_poly

from vimocap._validate import as_float_array, check_finite, check_positive

log = logging.getLogger(__name__)

#: Extensions read with soundfile first (PyAV is the fallback for anything it cannot read).
_SOUNDFILE_EXT = {".wav", ".flac", ".ogg", ".oga", ".aiff", ".aif", ".au", ".caf", ".w64", ".rf64"}


@dataclass(frozen=True)
class AudioTrack:
    """A mono audio track on its file's own timeline.

    Attributes
    ----------
    samples : (n,) float64
        Mono samples (the mean of the channels), in the file's own scale (PCM files: -1..1).
    rate : float
        Sample rate, Hz.
    t0 : float
        Time of ``samples[0]`` on the file's own media timeline, s (sample ``i`` is at
        ``t0 + i / rate``). Zero for recorder files and arrays.
    name : str
        The path as given, or a label for an array.
    channels : int
        Channel count of the source before the mono mix.
    """

    samples: np.ndarray
    rate: float
    t0: float = 0.0
    name: str = "<array>"
    channels: int = 1

    @property
    def duration(self) -> float:
        """Length of the track, s."""
        return self.samples.shape[0] / self.rate


def as_track(samples, rate, *, t0: float = 0.0, name: str = "<array>") -> AudioTrack:
    """Build an :class:`AudioTrack` from an array.

    ``samples`` is ``(n,)`` mono or ``(n, channels)`` (channels mixed to mono); ``rate`` in Hz;
    ``t0`` the time of the first sample on the source's own timeline, s.
    """
    arr = as_float_array(samples, f"{name}: samples")
    if arr.ndim == 2:
        channels = arr.shape[1]
        arr = arr.mean(axis=1)
    elif arr.ndim == 1:
        channels = 1
    else:
        raise ValueError(f"{name}: samples: expected shape (n,) or (n, channels), got {arr.shape}")
    if arr.shape[0] < 2:
        raise ValueError(f"{name}: samples: expected at least 2 samples, got {arr.shape[0]}")
    check_finite(arr, f"{name}: samples")
    rate = check_positive(rate, f"{name}: rate")
    t0 = float(t0)
    if not np.isfinite(t0):
        raise ValueError(f"{name}: t0: expected a finite time in s, got {t0!r}")
    return AudioTrack(np.ascontiguousarray(arr), rate, t0, name, channels)


def read_audio(path, *, stream: int = 0) -> AudioTrack:
    """Read the audio of a video or recorder file as a mono :class:`AudioTrack`.

    Recorder formats (WAV, FLAC, OGG, ...) are read with soundfile (``t0 = 0``); any other
    container (MP4, MOV, MKV, ...) with PyAV, timing the samples by the decoded frames'
    ``pts * time_base``. ``stream`` picks the audio stream of a container with several.

    Raises ``ValueError`` naming the file when it is missing, unreadable, or has no audio stream.
    """
    p = Path(path)
    name = str(path)
    if not p.is_file():
        raise ValueError(f"{name}: no such file")
    if p.suffix.lower() in _SOUNDFILE_EXT:
        track = _read_soundfile(p, name)
        if track is not None:
            return track
    return _read_pyav(p, name, stream)


def _read_soundfile(p: Path, name: str) -> AudioTrack | None:
    import soundfile as sf

    try:
        data, rate = sf.read(str(p), dtype="float64", always_2d=True)
    except sf.LibsndfileError as exc:
        log.debug("soundfile could not read %s (%s); trying PyAV", name, exc)
        return None
    if data.shape[0] < 2:
        raise ValueError(f"{name}: expected an audio track of at least 2 samples, got {data.shape[0]}")
    return AudioTrack(np.ascontiguousarray(data.mean(axis=1)), float(rate), 0.0, name, data.shape[1])


def _frame_to_mono(frame) -> np.ndarray:
    """(samples,) float64 mono mix of one decoded PyAV audio frame."""
    arr = frame.to_ndarray()
    n_ch = len(frame.layout.channels)
    if frame.format.is_planar:
        arr = arr.reshape(n_ch, -1)
    else:
        arr = arr.reshape(-1, n_ch).T
    arr = arr.astype(np.float64)
    kind = frame.format.name.rstrip("p")
    scale = {"u8": 128.0, "s16": 32768.0, "s32": 2147483648.0, "s64": 9.223372036854776e18}.get(kind)
    if kind == "u8":
        arr = arr - 128.0
    if scale is not None:
        arr = arr / scale
    return arr.mean(axis=0)


def _read_pyav(p: Path, name: str, stream: int) -> AudioTrack:
    import av

    try:
        container = av.open(str(p))
    except (av.FFmpegError, OSError) as exc:
        raise ValueError(f"{name}: cannot open as a media file ({exc})") from None
    with container:
        streams = list(container.streams.audio)
        if not streams:
            kinds = ", ".join(s.type for s in container.streams) or "none"
            raise ValueError(f"{name}: expected a file with an audio stream, found no audio stream (streams: {kinds})")
        if not 0 <= stream < len(streams):
            raise ValueError(f"{name}: stream: expected an audio stream index in 0..{len(streams) - 1}, got {stream}")
        st = streams[stream]
        rate = float(st.rate or st.codec_context.sample_rate)
        channels = st.codec_context.channels
        chunks: list[tuple[float | None, np.ndarray]] = []
        try:
            for frame in container.decode(st):
                t = None if frame.pts is None or frame.time_base is None else float(frame.pts * frame.time_base)
                chunks.append((t, _frame_to_mono(frame)))
                if frame.sample_rate and float(frame.sample_rate) != rate:
                    raise ValueError(f"{name}: sample rate changes inside the stream ({rate} -> {frame.sample_rate} Hz)")
        except av.FFmpegError as exc:
            raise ValueError(f"{name}: audio decoding failed ({exc})") from None
    if not chunks:
        raise ValueError(f"{name}: the audio stream holds no decodable samples")
    return _assemble(chunks, rate, name, channels)


def _assemble(chunks, rate: float, name: str, channels: int) -> AudioTrack:
    """Place decoded chunks on one sample grid by their timestamps."""
    # Frames without a pts continue where the previous one ended.
    starts = []
    t_next = 0.0
    for t, x in chunks:
        t = t_next if t is None else t
        starts.append(t)
        t_next = t + x.shape[0] / rate
    t0 = starts[0]
    idx = [int(round((t - t0) * rate)) for t in starts]
    n = max(i + x.shape[0] for i, (_, x) in zip(idx, chunks))
    out = np.zeros(n)
    gaps = 0
    end = 0
    for i, (_, x) in zip(idx, chunks):
        if i < 0:  # a frame stamped before the first one: drop what precedes t0
            x = x[-i:]
            i = 0
        if i > end:
            gaps += i - end
        out[i:i + x.shape[0]] = x
        end = max(end, i + x.shape[0])
    if gaps:
        log.info("%s: %d samples (%.3f s) of gaps between audio frames filled with zeros", name, gaps, gaps / rate)
    if out.shape[0] < 2:
        raise ValueError(f"{name}: expected an audio track of at least 2 samples, got {out.shape[0]}")
    return AudioTrack(out, rate, float(t0), name, channels)


def resample(track: AudioTrack, rate: float) -> AudioTrack:
    """Resample a track to ``rate`` Hz with ``scipy.signal.resample_poly`` (keeps ``t0``).

    The polyphase filter is centred, so sample ``i`` of the result is still at ``t0 + i / rate``.
    """
    rate = check_positive(rate, "rate")
    if rate == track.rate:
        return track
    ratio = Fraction(rate / track.rate).limit_denominator(10_000)
    if abs(float(ratio) - rate / track.rate) > 1e-9 * rate / track.rate:
        raise ValueError(f"{track.name}: rate: cannot resample {track.rate} Hz to {rate} Hz with a rational "
                         "ratio of denominator <= 10000")
    y = resample_poly(track.samples, ratio.numerator, ratio.denominator)
    return AudioTrack(y, rate, track.t0, track.name, track.channels)
