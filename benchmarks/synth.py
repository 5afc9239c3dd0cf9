"""Benchmark: generate a synthetic session (default: 10 s, 4 cameras at 960x540, 50 fps, walk).

Runs :func:`vimocap.synth.synthesize` once after a short warm-up session (numba compilation /
cache load, not timed), into a temporary folder, and prints one JSON object with the wall time,
the per-stage times, the frame count, the per-frame cost, the output size and the machine's load.
With ``--check-determinism`` it generates the session a second time and reports whether the
decoded frames and audio are identical.

    python benchmarks/synth.py [--duration 10] [--cameras 4] [--width 960 --height 540] [--fps 50]
                               [--body capsules|human] [--garment none|tights|skirt] [--motion-blur 1]
                               [--scene room|outdoor]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path

import av
import numpy as np

import vimocap
from vimocap.synth import SynthConfig, synthesize


def _size(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def _decoded(path: Path):
    with av.open(str(path)) as c:
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    with av.open(str(path)) as c:
        audio = np.concatenate([f.to_ndarray().reshape(-1) for f in c.decode(audio=0)])
    return frames, audio


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--motion", default="walk")
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--cameras", type=int, default=4)
    ap.add_argument("--width", type=int, default=960)
    ap.add_argument("--height", type=int, default=540)
    ap.add_argument("--fps", type=float, default=50.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--body", choices=("capsules", "human"), default=SynthConfig.body)
    ap.add_argument("--garment", choices=("none", "tights", "skirt"), default="none")
    ap.add_argument("--motion-blur", type=int, default=1)
    ap.add_argument("--scene", choices=("room", "outdoor"), default="room")
    ap.add_argument("--check-determinism", action="store_true")
    args = ap.parse_args()

    root = Path(tempfile.mkdtemp(prefix="vimocap-bench-synth-"))
    try:
        synthesize(SynthConfig(duration=2.0, cameras=1, width=160, height=96, fps=25.0, max_offset=0.3,
                               body=args.body), root / "warm", progress=False)
        cfg = SynthConfig(motion=args.motion, duration=args.duration, cameras=args.cameras, width=args.width,
                          height=args.height, fps=args.fps, seed=args.seed, body=args.body, garment=args.garment,
                          motion_blur=args.motion_blur, setting=args.scene)
        load0 = os.getloadavg()
        timings: dict = {}
        t0 = time.perf_counter()
        session = synthesize(cfg, root / "session", progress=False, timings=timings)
        wall = time.perf_counter() - t0
        load1 = os.getloadavg()
        gt = np.load(session.path(session.ground_truth.arrays))
        frames = sum(len(gt[f"frame_times_{c}"]) for c in session.camera_names)
        out = {
            "benchmark": "synth",
            "config": {"motion": args.motion, "duration_s": args.duration, "cameras": args.cameras,
                       "width": args.width, "height": args.height, "fps": args.fps, "seed": args.seed,
                       "body": args.body, "garment": args.garment, "motion_blur": args.motion_blur,
                       "scene": args.scene},
            "wall_s": round(wall, 2),
            "target_s": 120.0,
            "stages_s": {k: round(v, 2) for k, v in timings.items()},
            "frames": int(frames),
            "ms_per_frame": round(1000 * timings["render_encode"] / frames, 2),
            "imu_samples": int(len(gt["imu_times"])),
            "output_mb": round(_size(session.folder) / 2 ** 20, 1),
            "loadavg_before_after": [round(load0[0], 2), round(load1[0], 2)],
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "pyav": av.__version__,
            "vimocap": vimocap.__version__,
        }
        if args.check_determinism:
            again = synthesize(cfg, root / "again", progress=False)
            same = True
            for name in session.camera_names:
                f1, a1 = _decoded(session.path(session.camera(name).video))
                f2, a2 = _decoded(again.path(again.camera(name).video))
                same &= len(f1) == len(f2) and all(np.array_equal(x, y) for x, y in zip(f1, f2))
                same &= bool(np.array_equal(a1, a2))
            out["deterministic_decoded_frames_and_audio"] = bool(same)
        print(json.dumps(out, indent=2))
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
