"""Benchmark: ``vimocap batch`` throughput with 1 and 2 local Dask workers; prints one JSON object.

A few short synthetic sessions (``vimocap synth``: walking subject, clap prelude, IMUs) go through
the whole pipeline (sync, calibration, hybrid tracking, evaluation) with
:func:`vimocap.batch.run_batch` on a fresh local cluster per worker count, each run on fresh
copies of the sessions (the pipeline writes ``[sync]`` / ``[calibration]`` into them). Reported
per worker count: the wall time (cluster start and stop included), sessions per minute, seconds
per session, and the mean seconds of one session's task on its worker.

    python benchmarks/batch.py                       # 4 sessions of 3 s, 320x180, 2 cameras
    python benchmarks/batch.py --seeds 1 2 --workers 1 2 --particles 40 --layers 3

The machine's load average is in the output: on a shared machine the figures move with it.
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

import vimocap
from vimocap.batch import run_batch
from vimocap.pipeline import PipelineConfig
from vimocap.synth import SynthConfig, synthesize
from vimocap.stages.track import FirstPoseConfig, TrackConfig
from vimocap.tracking.annealing import AnnealingConfig
from vimocap.tracking.config import TrackerConfig
from vimocap.session.inputs import InputConfig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 5],
                    help="one session per synth seed (default 1 2 3 5: seed 4 at the default size fails tracking, "
                         "'every particle has an infinite energy')")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="worker counts (default 1 2)")
    ap.add_argument("--duration", type=float, default=3.0, help="session seconds, clap prelude included (default 3)")
    ap.add_argument("--width", type=int, default=320, help="video width (default 320)")
    ap.add_argument("--height", type=int, default=180, help="video height (default 180)")
    ap.add_argument("--cameras", type=int, default=2, help="cameras per session (default 2)")
    ap.add_argument("--particles", type=int, default=40, help="particles per layer (default 40)")
    ap.add_argument("--layers", type=int, default=3, help="annealing layers (default 3)")
    ap.add_argument("--working-width", type=int, default=80, help="tracking image width (default 80)")
    ap.add_argument("--step", type=int, default=4, help="track every STEP-th frame (default 4)")
    ap.add_argument("--keep", default=None,
                    help="folder to keep the sessions and outputs in (default: a temporary one)")
    args = ap.parse_args()
    if any(w < 1 for w in args.workers):
        ap.error("--workers must be positive")

    config = PipelineConfig(
        modes=("hybrid",),
        track=TrackConfig(
            tracker=TrackerConfig(annealing=AnnealingConfig(particles=args.particles, layers=args.layers)),
            first_pose=FirstPoseConfig(refine=2),
            inputs=InputConfig(working_width=args.working_width, step=args.step),
        ),
    )
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="vimocap-bench-batch-"))
    root.mkdir(parents=True, exist_ok=True)
    try:
        t0 = time.perf_counter()
        sources = []
        (root / "sources").mkdir(exist_ok=True)
        for seed in args.seeds:
            folder = root / "sources" / f"walk{seed}"
            if not (folder / "session.toml").is_file():
                synthesize(SynthConfig(duration=args.duration, width=args.width, height=args.height,
                                       cameras=args.cameras, seed=seed), folder, overwrite=True, progress=False)
            sources.append(folder)
        synth_seconds = time.perf_counter() - t0

        runs = {}
        for w in args.workers:
            run_dir = root / f"workers-{w}"
            shutil.rmtree(run_dir, ignore_errors=True)
            sessions = []
            for s in sources:
                shutil.copytree(s, run_dir / "sessions" / s.name)
                sessions.append(run_dir / "sessions" / s.name)
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            doc = run_batch(sessions, run_dir / "out", config, workers=w)
            wall = time.perf_counter() - t0
            task = [r["seconds"] for r in doc["sessions"] if r["status"] == "ok"]
            runs[str(w)] = {
                "workers": w,
                "wall_seconds": round(wall, 2),
                "sessions_per_minute": round(60.0 * len(sessions) / wall, 3),
                "seconds_per_session": round(wall / len(sessions), 2),
                "task_seconds_mean": round(sum(task) / len(task), 2) if task else None,
                "counts": doc["counts"],
                "loadavg_1min_at_start": round(load, 2),
            }
        out = {
            "benchmark": "batch",
            "vimocap": vimocap.__version__,
            "dask": _dask_version(),
            "python": platform.python_version(),
            "cpu_count": os.cpu_count(),
            "sessions": len(sources),
            "seeds": args.seeds,
            "session": {"duration_s": args.duration, "size": [args.width, args.height], "cameras": args.cameras},
            "tracking": {"particles": args.particles, "layers": args.layers, "working_width": args.working_width,
                         "step": args.step},
            "synth_seconds": round(synth_seconds, 2),
            "runs": runs,
        }
        if "1" in runs and len(runs) > 1:
            base = runs["1"]["wall_seconds"]
            out["speedup_vs_1_worker"] = {k: round(base / r["wall_seconds"], 3) for k, r in runs.items()}
        print(json.dumps(out))
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)


def _dask_version() -> str:
    import dask
    import distributed

    return f"dask {dask.__version__}, distributed {distributed.__version__}"


if __name__ == "__main__":
    main()
