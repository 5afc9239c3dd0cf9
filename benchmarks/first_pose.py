"""Benchmark: the first pose from the keypoints against the coarse search, whole tracks (issue #22).

For each mode, first-pose method and seed, tracks SESSION (a synchronised and calibrated synthetic
session, e.g. the demo's) at the demo's settings (``inputs.step = 2``) into OUT/<mode>-<method>-<seed>
and prints one JSON line: the track's seconds, its first pose's seconds (``init_seconds``), MPJPE
and the mean validation error. ``--mode``, ``--init`` and ``--seeds`` take comma-separated lists.

    python benchmarks/first_pose.py SESSION OUT --modes hybrid,video --init keypoints,search --seeds 0,1,2
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

from vimocap.evaluate.result_eval import evaluate_result
from vimocap.session.inputs import InputConfig
from vimocap.stages.track import TrackConfig, track_session
from vimocap.stages.track_config import FirstPoseConfig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("session", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--modes", default="hybrid,video")
    ap.add_argument("--init", default="keypoints,search")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--step", type=int, default=2)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for mode in args.modes.split(","):
        for init in args.init.split(","):
            for seed in (int(s) for s in args.seeds.split(",")):
                cfg = dataclasses.replace(TrackConfig(inputs=InputConfig(step=args.step)), seed=seed,
                                          first_pose=FirstPoseConfig(method=init)).with_mode(mode)
                out = args.out / f"{mode}-{init}-{seed}"
                load = os.getloadavg()[0]
                t0 = time.perf_counter()
                res = track_session(args.session, out, cfg, overwrite=True)
                ev = evaluate_result(out, images=False)
                print(json.dumps({"mode": mode, "init": init, "seed": seed,
                                  "seconds": round(time.perf_counter() - t0, 1),
                                  "init_seconds": round(res.details["init_seconds"], 2),
                                  "mpjpe_mm": round(ev["mpjpe_mm"], 1),
                                  "validation_deg_mean": round(ev["validation_deg_mean"], 2),
                                  "load_avg_start": round(load, 1)}), flush=True)


if __name__ == "__main__":
    main()
