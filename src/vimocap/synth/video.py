"""Encoding a camera's frames and audio into one video file (PyAV).

Video: H.264 (``libx264``, ``yuv420p`` BT.601 limited range, constant quality ``crf``) in an ``.mp4``; where PyAV has
no libx264 the MPEG-4 part 2 encoder (``mpeg4``) is used instead and a warning is logged. Frame
``n`` has presentation time ``n / fps`` (pts ``n`` in a ``1 / fps`` time base).
Audio: AAC (FFmpeg's native encoder), mono, the given rate; sample ``i`` is at media time
``i / rate``, so the audio and the video share the camera's clock with frame 0 and audio
sample 0 both at ``t = 0`` (the encoder's priming samples are declared by the muxer's edit list;
decoders such as PyAV put the first decoded sample back at ``t = 0``). Audio is written
interleaved with the video.

The encoders run with fixed options, libx264 single-threaded and without adaptive quantisation,
macroblock tree and weighted P-frame analysis (with those, identical frames gave different bit
streams now and then, depending on the process's heap history), so the same frames and samples
give the same decoded frames and samples (the container bytes may differ in metadata only).
"""

from __future__ import annotations

import logging
import math
import os
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import cv2
import numpy as np

logger = logging.getLogger(__name__)

__all__ = ["video_codec", "VideoWriter", "AUDIO_CODEC"]

#: Audio codec of the written files.
AUDIO_CODEC = "aac"
_AUDIO_CHUNK = 1024  # AAC frame size
_PAD_ROWS = 4  # zero rows after the picture planes (encoders read a little past them)
# libx264's adaptive quantisation, macroblock tree and weighted P-frame analysis made the bit stream
# of identical frames differ between runs in a process whose heap had been used differently (an
# uninitialised read, it seems: a single-threaded encoder, identical input, and the difference
# only with other threads allocating memory); without them it is reproducible.
_X264_DETERMINISTIC = "aq-mode=0:mbtree=0:weightp=0"


def video_codec() -> str:
    """``"libx264"`` when PyAV can encode with it, else ``"mpeg4"`` (logged)."""
    if "libx264" in av.codecs_available:
        return "libx264"
    logger.warning("PyAV has no libx264 encoder: writing MPEG-4 part 2 video instead")
    return "mpeg4"


def _fps_fraction(fps: float) -> Fraction:
    return Fraction(fps).limit_denominator(1001)


class VideoWriter:
    """Write RGB frames (H, W, 3) uint8 and a mono audio track to ``path``.

    path: output file (``.mp4`` or ``.mkv``). width, height: even frame size. fps: frame rate.
    audio: (n,) float samples in [-1, 1] (None: no audio track); audio_rate: Hz.
    crf: x264 constant rate factor (lower = better). preset: x264 speed preset. threads: encoder
    threads (1 keeps the output independent of thread timing).
    Use as a context manager; :meth:`close` flushes the encoders and writes any audio left.
    """

    def __init__(self, path: str | os.PathLike, width: int, height: int, fps: float, audio: np.ndarray | None = None,
                 audio_rate: int = 48000, *, crf: int = 20, preset: str = "veryfast", threads: int = 1) -> None:
        if width % 2 or height % 2:
            raise ValueError(f"VideoWriter: frame size must be even for 4:2:0 video, got {width}x{height}")
        self.path = Path(path)
        self.width, self.height = int(width), int(height)
        self.rate = _fps_fraction(float(fps))
        self.codec = video_codec()
        # Any: PyAV's stubs tell stream kinds apart by codec-name literals, and ours are picked at run time
        self._container: Any = av.open(str(self.path), mode="w")
        try:
            vs = self._container.add_stream(self.codec, rate=self.rate)
            vs.width, vs.height = self.width, self.height
            vs.pix_fmt = "yuv420p"
            if self.codec == "libx264":
                vs.options = {"crf": str(int(crf)), "preset": preset, "threads": str(int(threads)),
                              "x264-params": _X264_DETERMINISTIC}
            else:
                vs.bit_rate = int(8e6 * (self.width * self.height) / (1920 * 1080)) + 500_000
            vs.codec_context.time_base = 1 / self.rate
            self._vs = vs
            self._as = None
            self._audio = None
            if audio is not None:
                a = np.ascontiguousarray(np.asarray(audio, dtype=np.float32).reshape(-1))
                if not np.all(np.isfinite(a)):
                    raise ValueError("audio: expected finite samples")
                self._audio = a
                self._audio_rate = int(audio_rate)
                st = self._container.add_stream(AUDIO_CODEC, rate=self._audio_rate)
                st.layout = "mono"
                st.bit_rate = 128_000
                self._as = st
            self._audio_pos = 0
            self._n = 0
        except BaseException:
            self._container.close()
            raise

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    @property
    def frames_written(self) -> int:
        return self._n

    def _write_audio_until(self, n_samples: int) -> None:
        if self._as is None or self._audio is None:
            return
        end = min(n_samples, len(self._audio))
        while self._audio_pos + _AUDIO_CHUNK <= end or (end == len(self._audio) and self._audio_pos < end):
            stop = min(self._audio_pos + _AUDIO_CHUNK, end)
            chunk = self._audio[self._audio_pos:stop]
            frame = av.AudioFrame.from_ndarray(chunk[None, :], format="flt", layout="mono")
            frame.sample_rate = self._audio_rate
            frame.pts = self._audio_pos
            frame.time_base = Fraction(1, self._audio_rate)
            for packet in self._as.encode(frame):
                self._container.mux(packet)
            self._audio_pos = stop

    def write(self, frame: np.ndarray) -> None:
        """Append one RGB frame (H, W, 3) uint8 at time ``frames_written / fps``."""
        f = np.asarray(frame)
        if f.shape != (self.height, self.width, 3) or f.dtype != np.uint8:
            raise ValueError(f"frame: expected ({self.height}, {self.width}, 3) uint8, got {f.shape} {f.dtype}")
        # OpenCV's RGB -> I420 is BT.601 limited range, like swscale's default, and cheaper than
        # handing PyAV an RGB frame to convert.
        # The planes sit in a zero-filled buffer with a few spare rows after them (cheap
        # insurance against SIMD code reading a little past the last row).
        h = self.height * 3 // 2
        buf = np.zeros((h + _PAD_ROWS, self.width), dtype=np.uint8)
        cv2.cvtColor(f, cv2.COLOR_RGB2YUV_I420, dst=buf[:h])
        vf = av.VideoFrame.from_numpy_buffer(buf[:h], format="yuv420p")
        vf.pts = self._n
        vf.time_base = 1 / self.rate
        for packet in self._vs.encode(vf):
            self._container.mux(packet)
        self._n += 1
        if self._as is not None:
            self._write_audio_until(int(math.floor(self._n / self.rate * self._audio_rate)))

    def close(self) -> None:
        if self._container is None:
            return
        try:
            for packet in self._vs.encode(None):
                self._container.mux(packet)
            if self._as is not None and self._audio is not None:
                self._write_audio_until(len(self._audio))
                for packet in self._as.encode(None):
                    self._container.mux(packet)
        finally:
            self._container.close()
            self._container = None
