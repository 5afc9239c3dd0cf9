"""Reading camera audio: recorder files, videos with and without an audio stream."""

from __future__ import annotations

import av
import numpy as np
import pytest
import soundfile as sf

from vimocap.sync import read_audio, sync_audio


def _noise_bursts(rate, seconds, seed):
    rng = np.random.default_rng(seed)
    n = int(rate * seconds)
    env = np.repeat(rng.uniform(0, 1, n // 800 + 1) > 0.5, 800)[:n]
    return (0.3 * rng.standard_normal(n) * env).astype(np.float32)


def _write_video(path, audio=None, rate=48000, codec="aac", seconds=1.0):
    with av.open(str(path), "w") as out:
        v = out.add_stream("mpeg4", rate=25)
        v.width, v.height, v.pix_fmt = 64, 48, "yuv420p"
        a = None
        if audio is not None:
            a = out.add_stream(codec, rate=rate)
            a.layout = "mono"
        for i in range(int(25 * seconds)):
            img = np.full((48, 64, 3), (i * 7) % 255, np.uint8)
            for pkt in v.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                out.mux(pkt)
        for pkt in v.encode():
            out.mux(pkt)
        if a is not None:
            fmt = a.codec_context.format.name
            n = 1024
            for s in range(0, audio.shape[0], n):
                chunk = audio[s:s + n]
                frame = av.AudioFrame.from_ndarray(chunk[None, :].astype(np.float32), format=fmt, layout="mono")
                frame.sample_rate = rate
                frame.pts = s
                for pkt in a.encode(frame):
                    out.mux(pkt)
            for pkt in a.encode():
                out.mux(pkt)


def test_missing_file(tmp_path):
    with pytest.raises(ValueError, match=r"nope\.wav: no such file"):
        read_audio(tmp_path / "nope.wav")


def test_video_without_audio_stream(tmp_path):
    path = tmp_path / "silent_cam.mp4"
    _write_video(path)
    with pytest.raises(ValueError, match=r"silent_cam\.mp4.*no audio stream"):
        read_audio(path)


def test_video_with_aac_audio_is_timed_by_pts(tmp_path):
    rate = 48000
    x = _noise_bursts(rate, 2.0, 0)
    path = tmp_path / "cam.mp4"
    _write_video(path, x, rate, "aac", seconds=2.0)
    tr = read_audio(path)
    assert tr.rate == rate and tr.channels == 1
    # the decoded samples, placed at t0 + i / rate, line up with the original at t = i / rate
    res = sync_audio([(x.astype(np.float64), rate), tr], names=["original", "decoded"], drift=False)
    assert abs(res.offsets["decoded"]) < 2e-5  # AAC priming handled by the timestamps


def test_stereo_wav_and_mismatched_rates(tmp_path):
    rate_a, rate_b = 44100, 48000
    from vimocap.sync import simulate as sim

    src = _noise_bursts(16000, 6.0, 1).astype(np.float64)
    a = sim.camera_track(src, 16000, rate=rate_a, duration=4.0, offset=0.0)
    b = sim.camera_track(src, 16000, rate=rate_b, duration=4.0, offset=0.75)
    sf.write(tmp_path / "a.wav", a * 0.5, rate_a)
    sf.write(tmp_path / "b.flac", np.stack([b, -0.2 * b], 1) * 0.5, rate_b)
    ta = read_audio(tmp_path / "b.flac")
    assert ta.channels == 2 and ta.samples.ndim == 1
    res = sync_audio([tmp_path / "a.wav", tmp_path / "b.flac"])
    assert res.offsets[str(tmp_path / "b.flac")] == pytest.approx(0.75, abs=5e-5)
