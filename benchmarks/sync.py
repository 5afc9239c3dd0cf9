"""Benchmark: audio sync of cameras and clap sync of IMUs on real recordings; prints one JSON object.

Real speech (CMU ARCTIC from ../shared/data, LibriVox clips from Debian's pocketsphinx-testdata)
is turned into camera tracks with known sub-sample offsets (0 to 5 s), gains, white noise at
20/10/0 dB SNR, a room (RT60 0.4 s, DRR 0 to -8 dB) or hall (RT60 2 s, DRR -15 to -20 dB)
reverberation with an independent seeded RIR per camera, 44.1 and 48 kHz, and 50 ppm drift.
The same WAV files go to vimocap and to the PyPI peers (audalign, audio-offset-finder,
syncstart), run in their own virtual environment (audalign pins numpy 1.26) in the same run.

    python benchmarks/sync.py [--quick] [--seed 0]

The LibriVox clips are read from ``$VIMOCAP_BENCH_AUDIO`` (default ``~/.cache/vimocap-bench/audio``);
to fill it: ``apt-get download pocketsphinx-testdata && dpkg -x pocketsphinx-testdata_*.deb x &&
cp x/usr/share/pocketsphinx/test/data/librivox/*.wav ~/.cache/vimocap-bench/audio/``. Missing
clips are skipped (reported). Peers: ``$VIMOCAP_BENCH_PEERS_PY`` (default
``~/.cache/vimocap-bench/peers-venv/bin/python``) with the three packages pip-installed; a peer
that cannot be imported or run is reported as null with the reason.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import platform
import subprocess
import tempfile
import time
from fractions import Fraction
from pathlib import Path

import numpy as np
import soundfile as sf
from scipy.signal import butter, resample_poly, sosfilt

import vimocap
from vimocap.sync import (detect_accel_claps, detect_audio_claps, match_claps, sync_audio)
from vimocap.sync import simulate as sim

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("VIMOCAP_SHARED_DATA", REPO.parent / "shared" / "data"))
CACHE = Path(os.environ.get("VIMOCAP_BENCH_AUDIO", Path.home() / ".cache" / "vimocap-bench" / "audio"))
PEERS_PY = Path(os.environ.get("VIMOCAP_BENCH_PEERS_PY",
                               Path.home() / ".cache" / "vimocap-bench" / "peers-venv" / "bin" / "python"))
FS = 48000  # scene rate: sources are upsampled to it, RIRs and claps live at it
FAIL_MS = 10.0


# ----------------------------------------------------------------------------- sources
def load_speech() -> tuple[np.ndarray, list[str]]:
    files = [SHARED / "audio" / "arctic_a0007.wav"] + [Path(p) for p in sorted(glob.glob(str(CACHE / "*austen*.wav")))]
    parts, used = [], []
    for f in files:
        if not f.exists():
            continue
        x, fs = sf.read(f, always_2d=True)
        x = x.mean(axis=1)
        r = Fraction(FS, fs)
        x = resample_poly(x, r.numerator, r.denominator)
        parts += [x / (np.std(x) + 1e-12), np.zeros(int(0.3 * FS))]
        used.append(f.name)
    if not parts:
        raise SystemExit("no speech found (need ../shared/data/audio/arctic_a0007.wav)")
    return np.concatenate(parts), used


def long_speech(speech: np.ndarray, seconds: float, rng) -> np.ndarray:
    """Distinct versions of the speech (speeds 5 % or more apart, forwards and time-reversed: no two
    stretches correlate), random pauses and gains."""
    out, total = [], 0
    factors = [1.0, 0.8, 1.25, 0.86, 1.17, 0.92, 1.1, 0.75, 1.33, 0.7]
    k = 0
    while total < seconds * FS:
        f = Fraction(factors[(k // 2) % len(factors)]).limit_denominator(50)
        y = resample_poly(speech, f.denominator, f.numerator) * rng.uniform(0.5, 1.5)
        if k % 2:
            y = y[::-1]
        out += [y, np.zeros(int(rng.uniform(0.2, 1.0) * FS))]
        total += y.size + out[-1].size
        k += 1
    return np.concatenate(out)[: int(seconds * FS)]


def clap_sound(rng) -> np.ndarray:
    n = int(0.03 * FS)
    t = np.arange(n) / FS
    env = np.minimum(t / 0.0003, 1) * np.exp(-t / 0.004)
    return sosfilt(butter(2, [600, 8000], "band", fs=FS, output="sos"), rng.standard_normal(n) * env)


def add_claps(x: np.ndarray, times: list[float], level_db: float, rng, ref_power: float | None = None) -> np.ndarray:
    x = x.copy()
    p = np.mean(x**2) if ref_power is None else ref_power
    for tc in times:
        c = clap_sound(rng)
        c *= np.sqrt(p * 10 ** (level_db / 10) / np.mean(c[: int(0.01 * FS)] ** 2))
        i = int(round(tc * FS))
        x[i:i + c.size] += c[: max(0, min(c.size, x.size - i))]
    return x


# ----------------------------------------------------------------------------- pairs
ROOM = dict(rt60=0.4, drr=(-8.0, 0.0))
HALL = dict(rt60=2.0, drr=(-20.0, -15.0))


def make_pair(src, rng, *, snr, room, dur_range=(10.0, 20.0), drift=0.0, claps=0, rates=None):
    """(a, rate_a, b, rate_b, true offset of b, drift of b)."""
    dur_a = rng.uniform(*dur_range)
    off = rng.uniform(0.0, 5.0)
    dur_b = rng.uniform(max(dur_range[0], dur_a - off - 1.0), dur_a)
    start = rng.uniform(0.0, max(0.0, src.size / FS - dur_a - off - 1.0))
    s = src[int(start * FS):int((start + dur_a + off + 1.0) * FS)]
    if claps:
        lo, hi = off + 0.5, min(dur_a, off + dur_b) - 0.5
        s = add_claps(s, sorted(rng.uniform(lo, hi, claps)), 30.0, rng)
    rates = rates or [(48000, 44100), (44100, 48000), (48000, 48000), (44100, 44100)][rng.integers(4)]
    tracks = []
    for _k, (o, d, dur, r) in enumerate([(0.0, 0.0, dur_a, rates[0]), (off, drift, dur_b, rates[1])]):
        h = None
        if room is not None:
            h = sim.room_impulse_response(FS, rt60=room["rt60"], drr_db=rng.uniform(*room["drr"]), rng=rng)
        tracks.append(sim.camera_track(s, FS, rate=r, duration=dur, offset=o, drift=d, gain=rng.uniform(0.2, 1.0),
                                       snr_db=snr, rir=h, rng=rng))
    return tracks[0], rates[0], tracks[1], rates[1], off, drift


def write_pair(folder: Path, name: str, a, ra, b, rb):
    peak = max(np.max(np.abs(a)), np.max(np.abs(b)), 1e-9)
    fa, fb = folder / f"{name}_a.wav", folder / f"{name}_b.wav"
    sf.write(fa, a / peak * 0.9, ra, subtype="PCM_16")
    sf.write(fb, b / peak * 0.9, rb, subtype="PCM_16")
    return str(fa), str(fb)


def ours(fa: str, fb: str, **kw):
    t0 = time.perf_counter()
    res = sync_audio([fa, fb], **kw)
    return res, time.perf_counter() - t0


def summarise(errs_ms, times, extra=None):
    e = np.abs(np.asarray(errs_ms, float))
    out = {"pairs": int(e.size), "median_abs_error_ms": float(np.median(e)) if e.size else None,
           "p90_abs_error_ms": float(np.quantile(e, 0.9)) if e.size else None,
           "max_abs_error_ms": float(np.max(e)) if e.size else None,
           "failure_rate": float(np.mean(e > FAIL_MS)) if e.size else None,
           "median_s_per_pair": float(np.median(times)) if len(times) else None}
    if extra:
        out.update(extra)
    return out


# ----------------------------------------------------------------------------- peers
PEER_WORKER = r'''
import json, sys, time, warnings, traceback
warnings.filterwarnings("ignore")
jobs = json.load(open(sys.argv[1]))
tool = sys.argv[2]
sys.argv = sys.argv[:1]  # syncstart parses sys.argv when imported
out = {"tool": tool, "results": [], "error": None}
try:
    if tool == "audio-offset-finder":
        from audio_offset_finder.audio_offset_finder import find_offset_between_files
        def run(a, b):
            return float(find_offset_between_files(a, b)["time_offset"])
    elif tool == "syncstart":
        import syncstart
        def run(a, b):
            f, off = syncstart.file_offset(in1=a, in2=b, take=60, show=False, normalize=False, denoise=False,
                                           lowpass=0, crop=False, quiet=True, loglevel=32)
            return float(off) if f == a else -float(off)
    elif tool == "audalign":
        import audalign
        rec = audalign.CorrelationRecognizer()
        def run(a, b):
            r = audalign.align_files(a, b, recognizer=rec)
            import os
            return float(r[os.path.basename(a)]) - float(r[os.path.basename(b)])
    else:
        raise ValueError(tool)
except Exception as exc:
    out["error"] = f"import failed: {type(exc).__name__}: {exc}"
    print(json.dumps(out)); sys.exit(0)
for a, b in jobs:
    t = time.perf_counter()
    try:
        v = run(a, b)
        out["results"].append([v, time.perf_counter() - t, None])
    except Exception as exc:
        out["results"].append([None, time.perf_counter() - t, f"{type(exc).__name__}: {str(exc)[:200]}"])
print(json.dumps(out))
'''

PEERS = ("audalign", "audio-offset-finder", "syncstart")


def run_peers(jobs, truths, groups, tmp: Path, timeout: float):
    """Each peer on the same files; the sign of its output is calibrated on the first (clean) job."""
    out = {}
    if not PEERS_PY.exists():
        return {p: None for p in PEERS}, {p: f"peer environment not found at {PEERS_PY}" for p in PEERS}
    (tmp / "jobs.json").write_text(json.dumps(jobs))
    (tmp / "worker.py").write_text(PEER_WORKER)
    reasons = {}
    for tool in PEERS:
        try:
            pr = subprocess.run([str(PEERS_PY), str(tmp / "worker.py"), str(tmp / "jobs.json"), tool],
                                capture_output=True, text=True, timeout=timeout)
            res = json.loads(pr.stdout.strip().splitlines()[-1])
        except subprocess.TimeoutExpired:
            out[tool], reasons[tool] = None, f"timed out after {timeout:.0f} s"
            continue
        except (ValueError, IndexError) as exc:
            out[tool], reasons[tool] = None, f"no result ({exc}); stderr: {pr.stderr[-300:]}"
            continue
        if res["error"]:
            out[tool], reasons[tool] = None, res["error"]
            continue
        vals = res["results"]
        errs_run = [r[2] for r in vals if r[2]]
        if len(errs_run) == len(vals):
            out[tool], reasons[tool] = None, f"every run failed, e.g. {errs_run[0]}"
            continue
        v0 = vals[0][0]
        sign = 1.0 if v0 is None or abs(v0 - truths[0]) <= abs(-v0 - truths[0]) else -1.0
        per_group = {}
        for (v, dt, _err), truth, g in zip(vals, truths, groups):
            e = 1e3 * (sign * v - truth) if v is not None else 1e9
            per_group.setdefault(g, ([], []))
            per_group[g][0].append(e)
            per_group[g][1].append(dt)
        out[tool] = {g: summarise(e, t) for g, (e, t) in per_group.items()}
        out[tool]["sign_convention"] = "as ours" if sign > 0 else "opposite to ours (flipped)"
        if errs_run:
            out[tool]["runs_failed"] = len(errs_run)
            out[tool]["example_failure"] = errs_run[0]
    return out, reasons


# ----------------------------------------------------------------------------- IMU clap model
def accel_trace(rate, claps_imu, rng, duration):
    """Wrist accelerometer on the IMU clock: approach (~2.5 m/s), a 5 ms stop, 2nd-order anti-alias
    filter at 0.45 rate, +-16 g saturation, random sample phase, noise 0.05 m/s^2."""
    hi = 2000.0
    th = np.arange(int(duration * hi)) / hi
    a = np.zeros((th.size, 3))
    a[:, 2] = 9.81
    a[:, 0] += 1.5 * np.sin(2 * np.pi * 0.7 * th) + 0.8 * np.sin(2 * np.pi * 1.9 * th + 1.0)
    for tc in claps_imu:
        pre = (th > tc - 0.15) & (th < tc)
        a[pre, 1] += rng.uniform(18, 30) * np.sin(np.pi * (th[pre] - tc + 0.15) / 0.15)
        stop = rng.uniform(0.003, 0.007)
        hit = (th >= tc) & (th < tc + stop)
        a[hit, 1] -= rng.uniform(300, 600) * np.sin(np.pi * (th[hit] - tc) / stop)
    a = np.clip(sosfilt(butter(2, 0.45 * rate, fs=hi, output="sos"), a, axis=0), -157.0, 157.0)
    ts = np.arange(rng.uniform(0, 1 / rate), duration - 0.01, 1 / rate)
    return ts, a[np.round(ts * hi).astype(int)] + 0.05 * rng.standard_normal((ts.size, 3))


def imu_bench(rng, sessions: int, speech):
    out = {}
    for rate in (60.0, 100.0, 120.0):
        per_clap, offs = [], []
        for _ in range(sessions):
            dur = 30.0
            emit = np.sort(rng.uniform(2.0, dur - 3.0, 4))
            emit = emit[np.concatenate([[True], np.diff(emit) > 0.5])]
            off_true, drift_true = rng.uniform(-2, 2), 30e-6  # t_ref = t_imu + off + drift t_imu
            t_imu_claps = (emit - off_true) / (1 + drift_true)
            ts, acc = accel_trace(rate, t_imu_claps, rng, dur + 4.0)
            det_imu = detect_accel_claps(ts, acc)
            # the reference camera hears the claps 3 m away, in a room, over speech, at 20 dB SNR
            delay = 3.0 / 343.0
            start = rng.uniform(0, max(0.0, speech.size / FS - dur - 1))
            s = speech[int(start * FS):int((start + dur) * FS)]
            s = np.pad(s, (0, max(0, int(dur * FS) - s.size)))
            s = add_claps(s, list(emit), 30.0, rng, ref_power=np.mean(speech**2))
            h = sim.room_impulse_response(FS, rt60=0.4, drr_db=-4.0, rng=rng)
            cam = sim.camera_track(s, FS, rate=48000, duration=dur, offset=0.0, delay=delay, snr_db=20, rir=h, rng=rng)
            det_audio = detect_audio_claps(cam, 48000)
            res = match_claps(det_audio, det_imu, propagation_delay=delay)
            # per clap: the detected IMU time mapped with the TRUE clock, against the true contact
            for _, ti in res.pairs:
                per_clap.append(1e3 * (ti + off_true + drift_true * ti - emit[np.argmin(np.abs(emit - (ti + off_true)))]))
            t_mid = dur / 2
            offs.append(1e3 * ((t_mid + res.offset + 1e-6 * res.drift_ppm * t_mid)
                               - (t_mid + off_true + drift_true * t_mid)))
        pc = np.abs(per_clap)
        out[f"{int(rate)}Hz"] = {
            "sessions": sessions, "claps_matched": int(pc.size),
            "per_clap_median_abs_error_ms": float(np.median(pc)), "per_clap_max_abs_error_ms": float(np.max(pc)),
            "per_clap_mean_error_ms": float(np.mean(per_clap)),
            "offset_median_abs_error_ms": float(np.median(np.abs(offs))),
            "offset_max_abs_error_ms": float(np.max(np.abs(offs))),
            "sample_period_ms": 1e3 / rate, "sampling_limit_T_over_sqrt12_ms": 1e3 / rate / np.sqrt(12),
        }
    return out


# ----------------------------------------------------------------------------- main
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer pairs (6 instead of 30 per room cell)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-peers", action="store_true")
    args = ap.parse_args()
    q = args.quick
    # 30 room pairs per cell: the median |error| of ~0.003 ms is then known to about +-0.001 ms
    # (bootstrap 90 % range); with 6 pairs it moved by +-0.002 ms between seeds.
    n_room, n_hall, n_long, n_clap, n_prop, n_imu = (6, 3, 1, 4, 2, 2) if q else (30, 6, 2, 8, 4, 4)
    rng = np.random.default_rng(args.seed)
    load_start = round(os.getloadavg()[0], 2)
    speech, used = load_speech()
    out = {"benchmark": "audio sync (cameras) and clap sync (IMUs)", "sources": used,
           "source_seconds": round(speech.size / FS, 1), "failure_threshold_ms": FAIL_MS,
           "error": "|estimated - true| offset of the second camera at its t=0 (long: worst along the track)"}
    tmp = Path(tempfile.mkdtemp(prefix="vimocap-syncbench-"))
    jobs, truths, groups = [], [], []
    results = {}
    sync_audio([(speech[:FS * 4], FS), (speech[FS:FS * 5], FS)])  # warm-up

    def case(group, n, **kw):
        errs, times, drifts = [], [], []
        for k in range(n):
            a, ra, b, rb, off, _dr = make_pair(speech, rng, **kw)
            fa, fb = write_pair(tmp, f"{group}{k}", a, ra, b, rb)
            res, dt = ours(fa, fb)
            errs.append(1e3 * (res.offsets[fb] - off))
            times.append(dt)
            drifts.append(res.drift_ppm[fb])
            jobs.append([fa, fb])
            truths.append(off)
            groups.append(group)
        extra = {"drift_ppm_estimated_median": float(np.median(drifts))} if kw.get("drift") else None
        results[group] = summarise(errs, times, extra)

    case("room_20dB", n_room, snr=20, room=ROOM)
    case("room_10dB", n_room, snr=10, room=ROOM)
    case("room_0dB", n_room, snr=0, room=ROOM)
    case("room_20dB_drift50ppm", n_room, snr=20, room=ROOM, drift=50e-6)
    case("hall_claps_20dB", n_hall, snr=20, room=HALL, claps=3)
    case("hall_claps_10dB", n_hall, snr=10, room=HALL, claps=3)
    case("hall_speech_only_20dB", max(2, n_hall // 2), snr=20, room=HALL)

    # long recordings, 50 ppm: worst error anywhere along the second track
    errs, times = [], []
    long_src = long_speech(speech, 215.0, rng)
    for k in range(n_long):
        off = rng.uniform(0, 5)
        dur_a, dur_b = 205.0, 200.0 - off
        h = [sim.room_impulse_response(FS, rt60=0.4, drr_db=rng.uniform(-8, 0), rng=rng) for _ in range(2)]
        a = sim.camera_track(long_src, FS, rate=48000, duration=dur_a, offset=0.0, snr_db=20, rir=h[0], rng=rng)
        b = sim.camera_track(long_src, FS, rate=44100, duration=dur_b, offset=off, drift=50e-6, gain=0.5, snr_db=20,
                             rir=h[1], rng=rng)
        fa, fb = write_pair(tmp, f"long{k}", a, 48000, b, 44100)
        res, dt = ours(fa, fb)
        tt = np.linspace(0, dur_b, 401)
        err = res.to_reference(fb, tt) - (tt + off + 50e-6 * tt)
        errs.append(1e3 * float(np.max(np.abs(err))))
        times.append(dt)
    results["long_200s_drift50ppm_worst_along_track"] = summarise(errs, times, {"track_s": 200.0})

    # a single clap in 10 dB noise (room), nothing else
    errs, times = [], []
    for k in range(n_clap):
        off = rng.uniform(0, 3)
        n = int(12 * FS)
        noise_free = np.zeros(n)
        tc = rng.uniform(off + 1.0, 7.0)
        s = add_claps(noise_free, [tc], 0.0, rng, ref_power=1.0)  # clap power 1 over its first 10 ms
        tr = []
        for o, r in ((0.0, 48000), (off, 44100)):
            h = sim.room_impulse_response(FS, rt60=0.4, drr_db=rng.uniform(-8, 0), rng=rng)
            y = sim.camera_track(s, FS, rate=r, duration=8.0, offset=o, rir=h)
            tr.append(y + rng.standard_normal(y.size) * np.sqrt(0.1))  # noise 10 dB below the clap
        fa, fb = write_pair(tmp, f"clap{k}", tr[0], 48000, tr[1], 44100)
        res, dt = ours(fa, fb)
        errs.append(1e3 * (res.offsets[fb] - off))
        times.append(dt)
    results["single_clap_10dB_noise"] = summarise(errs, times)

    # sound propagation: 3 cameras and the source at known positions (room, 20 dB)
    errs, times = [], []
    for k in range(n_prop):
        cams = rng.uniform([-5, -5, 1], [5, 5, 3], (3, 3))
        srcpos = rng.uniform([-2, -2, 1], [2, 2, 2])
        delays = np.linalg.norm(cams - srcpos, axis=1) / 343.0
        clocks = np.array([0.0, rng.uniform(0, 4), rng.uniform(0, 4)])
        start = rng.uniform(0, max(0.0, speech.size / FS - 20))
        s = speech[int(start * FS):int((start + 19) * FS)]
        paths = []
        for c in range(3):
            h = sim.room_impulse_response(FS, rt60=0.4, drr_db=-4.0, rng=rng)
            y = sim.camera_track(s, FS, rate=48000, duration=14.0, offset=clocks[c], delay=delays[c], snr_db=20,
                                 rir=h, rng=rng)
            f = tmp / f"prop{k}_{c}.wav"
            sf.write(f, y / np.max(np.abs(y)) * 0.9, 48000, subtype="PCM_16")
            paths.append(str(f))
        t0 = time.perf_counter()
        res = sync_audio(paths, camera_positions=cams, source_position=srcpos, speed_of_sound_m_s=343.0)
        times.append(time.perf_counter() - t0)
        errs += [1e3 * (res.offsets[p] - clocks[c]) for c, p in enumerate(paths[1:], 1)]
    results["propagation_known_positions"] = summarise(errs, times, {"cameras": 3, "note": "error of clock offsets"})

    out["vimocap"] = results
    if args.no_peers:
        out["peers"] = {p: None for p in PEERS}
        out["peers_reason"] = {p: "--no-peers" for p in PEERS}
    else:
        # syncstart takes ~1.3 s a pair: the timeout grows with the number of pairs
        peers, reasons = run_peers(jobs, truths, groups, tmp, timeout=max(150 if q else 240, 4.0 * len(jobs)))
        out["peers"] = peers
        out["peers_reason"] = reasons
    out["imu_clap_sync"] = imu_bench(rng, n_imu, speech)
    out["env"] = {"vimocap": vimocap.__version__, "numpy": np.__version__, "python": platform.python_version(),
                  "cpu_count": os.cpu_count(), "load_average_1min_start": load_start,
                  "load_average_1min": round(os.getloadavg()[0], 2)}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
