"""Benchmark: where one tracked frame's time goes (issue #22's profile of a hybrid frame).

Prepares SESSION as ``vimocap track`` does (``prepare_tracking``, the demo's settings:
``inputs.step = 2``), finds the first pose, then tracks the next ``--frames`` frames twice: once
plain (wall-clock per frame and the tracker's own split: fk, render_energy, ik, resampling) and
once under cProfile (the functions with the most own time, numba kernels by name). The
observations (masks and keypoints read from disk) are read before the clock starts, so the
figures are the tracker's alone; their reading is timed apart. ``first_pose_s`` includes the
kernels' compilation where the numba cache is cold. Prints one JSON object.

    python benchmarks/profile_frame.py SESSION --mode hybrid --frames 40 [--shape capsules|mesh]
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import json
import os
import pstats
import time
from pathlib import Path

import numpy as np

from vimocap.session.inputs import InputConfig
from vimocap.stages.passes import PassClock, prepare_tracking, track_pass
from vimocap.stages.track import TrackConfig
from vimocap.tracking.config import TrackerConfig


def _track(setup, frames, first, seed):
    """Track ``frames`` from the pose ``first`` of the frame before them; returns the seconds."""
    rng = np.random.default_rng(seed)
    poses, energies = [first], [0.0]
    clock = PassClock()
    track_pass(setup, frames, rng, poses, energies, clock)
    return clock.seconds


def _top(profile: cProfile.Profile, total: float, n: int) -> list[dict]:
    stats = pstats.Stats(profile)
    rows = []
    for (path, line, name), (_cc, ncalls, tottime, cumtime, _callers) in stats.stats.items():  # type: ignore[attr-defined]
        where = f"{Path(path).parent.name}/{Path(path).name}:{line}" if line else path
        rows.append({"function": name, "where": where, "calls": ncalls, "own_s": round(tottime, 3),
                     "own_share": round(tottime / total, 3), "cumulative_s": round(cumtime, 3)})
    rows.sort(key=lambda r: -r["own_s"])
    return rows[:n]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("session", type=Path)
    ap.add_argument("--mode", default="hybrid", choices=("hybrid", "video", "imu"))
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--step", type=int, default=2)
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--shape", default=TrackerConfig.shape, choices=("capsules", "mesh"),
                    help="the body the tracker draws (default %(default)s)")
    ap.add_argument("--particles", type=int, help="particles per layer (default: the tracker's)")
    ap.add_argument("--layers", type=int, help="annealing layers (default: the tracker's)")
    ap.add_argument("--refine-particles", type=int, help="particles of each limb's refinement (default: the tracker's)")
    ap.add_argument("--refine-layers", type=int, help="layers of each limb's refinement (default: the tracker's)")
    args = ap.parse_args()

    cfg = dataclasses.replace(TrackConfig(inputs=InputConfig(step=args.step)), seed=args.seed).with_mode(args.mode)
    tr = cfg.tracker
    ann = dataclasses.replace(tr.annealing, **{k: v for k, v in (("particles", args.particles),
                                                                 ("layers", args.layers)) if v is not None})
    ref = dataclasses.replace(tr.refine, **{k: v for k, v in (("particles", args.refine_particles),
                                                              ("layers", args.refine_layers)) if v is not None})
    cfg = dataclasses.replace(cfg, tracker=dataclasses.replace(tr, shape=args.shape, annealing=ann, refine=ref))
    setup = prepare_tracking(args.session, cfg)
    t0 = time.perf_counter()
    observations = list(setup.inputs.observations(0, args.frames + 1))
    read_s = time.perf_counter() - t0
    frames = list(enumerate(observations))
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    first = setup.first_pose(0, observations[0], setup.frame_input(0, observations[0]), rng)
    first_s = time.perf_counter() - t0

    # the kernels are compiled (or loaded from the cache) by the first pose; one warm-up frame more
    _track(setup, frames[1:2], first, args.seed)
    tracker = setup.tracker
    tracker.timings = {k: 0.0 for k in tracker.timings}
    load = os.getloadavg()[0]
    plain_s = _track(setup, frames[1:], first, args.seed)
    n = len(frames) - 1
    split = {k: round(1000 * v / n, 2) for k, v in tracker.timings.items()}
    split["other"] = round(1000 * plain_s / n - sum(split.values()), 2)

    profile = cProfile.Profile()
    profile.enable()
    profiled_s = _track(setup, frames[1:], first, args.seed)
    profile.disable()
    print(json.dumps({
        "session": str(args.session), "mode": args.mode, "frames": n, "step": args.step,
        "particles": cfg.tracker.annealing.particles, "layers": cfg.tracker.annealing.layers,
        "refine_particles": cfg.tracker.refine.particles, "refine_layers": cfg.tracker.refine.layers,
        "cameras": len(setup.inputs.cameras), "load_avg_start": round(load, 2),
        "first_pose_s": round(first_s, 2), "observations_ms_per_frame": round(1000 * read_s / (n + 1), 1),
        "ms_per_frame": round(1000 * plain_s / n, 1), "fps": round(n / plain_s, 2),
        "tracker_split_ms_per_frame": split,
        "profiled_ms_per_frame": round(1000 * profiled_s / n, 1),
        "top_own_time": _top(profile, profiled_s, args.top),
    }, indent=1))


if __name__ == "__main__":
    main()
