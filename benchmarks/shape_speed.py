"""Benchmark: the body surface's time per frame against the capsules', side by side in one process
(issue #24's "at most 1.5x the capsule model's time per frame at the same particle budget").

Prepares SESSION twice as ``vimocap track`` does (``prepare_tracking``), once per shape, with the
same budget and settings, each finding its own first pose (and, where the configuration asks,
fitting its own subject). Then it tracks the same ``--frames`` frames with each tracker in
``--rounds`` rounds, the order alternating (capsules, mesh, mesh, capsules, ...), so that a
machine that speeds up or slows down during the run weighs on both alike; within a round the two
blocks run back to back. Each block is timed by the wall clock and by the process's CPU time
(all threads: what the two cores were asked to do, which another job's load moves less than it
moves the wall clock). The figure to read is the median over the rounds of mesh / capsules per
round. The observations are read before any clock starts. Prints one JSON object.

    python benchmarks/shape_speed.py SESSION [--mode hybrid] [--frames 24] [--rounds 4] \
        [--particles 100 --layers 4 --refine-particles 40 --refine-layers 3] [--exclude F2_average]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np

from vimocap.session.inputs import InputConfig
from vimocap.stages.passes import PassClock, prepare_tracking, track_pass
from vimocap.stages.track import TrackConfig

SHAPES = ("capsules", "mesh")


def _config(args, shape: str) -> TrackConfig:
    cfg = dataclasses.replace(TrackConfig(inputs=InputConfig(step=args.step)), seed=args.seed).with_mode(args.mode)
    tr = cfg.tracker
    ann = dataclasses.replace(tr.annealing, **{k: v for k, v in (("particles", args.particles),
                                                                 ("layers", args.layers),
                                                                 ("coarse_layers", args.coarse_layers)) if v is not None})
    ref = dataclasses.replace(tr.refine, **{k: v for k, v in (("particles", args.refine_particles),
                                                              ("layers", args.refine_layers)) if v is not None})
    exclude = tuple(args.exclude) if shape == "mesh" else ()
    return dataclasses.replace(cfg, tracker=dataclasses.replace(tr, shape=shape, annealing=ann, refine=ref),
                               shape_space_exclude=exclude)


def _block(setup, frames, first, seed) -> tuple[float, float]:
    """Track ``frames`` from ``first``; returns (wall s, process CPU s)."""
    rng = np.random.default_rng(seed)
    poses, energies = [first], [0.0]
    w0, c0 = time.perf_counter(), time.process_time()
    track_pass(setup, frames, rng, poses, energies, PassClock())
    return time.perf_counter() - w0, time.process_time() - c0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("session", type=Path)
    ap.add_argument("--mode", default="hybrid", choices=("hybrid", "video"))
    ap.add_argument("--frames", type=int, default=24, help="frames tracked per block (default %(default)s)")
    ap.add_argument("--rounds", type=int, default=4, help="rounds of one block per shape (default %(default)s)")
    ap.add_argument("--step", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--particles", type=int, help="particles per layer (default: the tracker's)")
    ap.add_argument("--layers", type=int, help="annealing layers (default: the tracker's)")
    ap.add_argument("--coarse-layers", type=int, help="the mesh's first layers on its coarser surface (default: the tracker's)")
    ap.add_argument("--refine-particles", type=int, help="particles of each limb's refinement (default: the tracker's)")
    ap.add_argument("--refine-layers", type=int, help="layers of each limb's refinement (default: the tracker's)")
    ap.add_argument("--exclude", nargs="*", default=[],
                    help="MakeHuman persons left out of the mesh's shape space (the benchmark's rendered person)")
    args = ap.parse_args()
    if args.frames < 1 or args.rounds < 1:
        ap.error("--frames and --rounds: expected >= 1")

    setups, firsts, prepare_s = {}, {}, {}
    observations = None
    for shape in SHAPES:
        t0 = time.perf_counter()
        setups[shape] = setup = prepare_tracking(args.session, _config(args, shape))
        if observations is None:
            observations = list(setup.inputs.observations(0, args.frames + 1))
        obs0 = observations[0]
        firsts[shape] = setup.first_pose(0, obs0, setup.frame_input(0, obs0), np.random.default_rng(args.seed))
        prepare_s[shape] = time.perf_counter() - t0
        # the kernels are compiled (or loaded from the cache) by the first pose; one warm-up frame more
        _block(setup, list(enumerate(observations))[1:2], firsts[shape], args.seed)
    frames = list(enumerate(observations))[1:]
    n = len(frames)

    load_start = os.getloadavg()
    rounds = []
    for r in range(args.rounds):
        order = SHAPES if r % 2 == 0 else SHAPES[::-1]
        row = {}
        for shape in order:
            wall, cpu = _block(setups[shape], frames, firsts[shape], args.seed)
            row[shape] = {"wall_ms_per_frame": 1e3 * wall / n, "cpu_ms_per_frame": 1e3 * cpu / n}
        row["mesh_over_capsules_wall"] = row["mesh"]["wall_ms_per_frame"] / row["capsules"]["wall_ms_per_frame"]
        row["mesh_over_capsules_cpu"] = row["mesh"]["cpu_ms_per_frame"] / row["capsules"]["cpu_ms_per_frame"]
        row["first"] = order[0]
        rounds.append(row)

    def med(key, shape=None):
        vals = [(r[shape][key] if shape else r[key]) for r in rounds]
        return round(float(np.median(vals)), 3)

    tr = setups["mesh"].tracker.config
    print(json.dumps({
        "session": str(args.session), "mode": args.mode, "frames": n, "rounds": args.rounds, "step": args.step,
        "particles_x_layers": f"{tr.annealing.particles}x{tr.annealing.layers}",
        "coarse_layers": tr.annealing.coarse_layers,
        "refine_particles_x_layers": f"{tr.refine.particles}x{tr.refine.layers}",
        "cameras": len(setups["mesh"].inputs.cameras), "cpus": os.cpu_count(),
        "numba_threads": os.environ.get("NUMBA_NUM_THREADS"),
        "load_avg_start": load_start, "load_avg_end": os.getloadavg(), "date": time.strftime("%Y-%m-%d %H:%M"),
        "prepare_s": {k: round(v, 2) for k, v in prepare_s.items()},
        "median": {
            "capsules_wall_ms_per_frame": med("wall_ms_per_frame", "capsules"),
            "mesh_wall_ms_per_frame": med("wall_ms_per_frame", "mesh"),
            "capsules_cpu_ms_per_frame": med("cpu_ms_per_frame", "capsules"),
            "mesh_cpu_ms_per_frame": med("cpu_ms_per_frame", "mesh"),
            "mesh_over_capsules_wall": med("mesh_over_capsules_wall"),
            "mesh_over_capsules_cpu": med("mesh_over_capsules_cpu"),
        },
        "rounds_detail": rounds,
    }, indent=1))


if __name__ == "__main__":
    main()
