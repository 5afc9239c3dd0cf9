"""Forward-kinematics benchmark: numba kernel vs the NumPy reference on the default humanoid.

Prints JSON: for N = 1, 1000, 100000 poses of the 34-DoF model, the best and median wall time
(ms) of ``forward_kinematics`` (numba, one thread) and ``forward_kinematics_reference`` (NumPy),
and the speed-up. ``numba_out_*`` reuses preallocated output arrays (``out=``): a fresh ~1 MB
output per call costs page faults, which on a small VM are as expensive as the kinematics.
Run: ``python benchmarks/fk.py [--repeats R]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform

import numpy as np

from vimocap.body import default_humanoid, forward_kinematics, forward_kinematics_reference
from _timing import best_and_median_ms


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=0, help="repeats per size (default: scaled to the size)")
    args = ap.parse_args()
    model = default_humanoid()
    rng = np.random.default_rng(0)
    forward_kinematics(model, model.zero_pose((2,)))  # compile / load the numba cache
    out = {"model": model.name, "n_dofs": model.n_dofs, "n_segments": model.n_segments,
           "machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
           "numba_threads": os.environ.get("NUMBA_NUM_THREADS"), "results": []}
    for n in (1, 1000, 100000):
        x = rng.uniform(-1.5, 1.5, size=(n, model.n_dofs))
        reps = args.repeats or {1: 2000, 1000: 300, 100000: 10}[n]
        nb_best, nb_med = best_and_median_ms(lambda x=x: forward_kinematics(model, x), reps)
        buf = (np.empty((n, model.n_segments, 3, 3)), np.empty((n, model.n_segments, 3)))
        out_best, out_med = best_and_median_ms(lambda x=x, buf=buf: forward_kinematics(model, x, out=buf), reps)
        ref_reps = max(1, min(reps, {1: 200, 1000: 10, 100000: 1}[n]))
        np_best, np_med = best_and_median_ms(lambda x=x: forward_kinematics_reference(model, x), ref_reps)
        R1, p1 = forward_kinematics(model, x[:100])
        R2, p2 = forward_kinematics_reference(model, x[:100])
        out["results"].append({
            "n_poses": n,
            "numba_ms_best": round(nb_best, 4), "numba_ms_median": round(nb_med, 4),
            "numba_out_ms_best": round(out_best, 4), "numba_out_ms_median": round(out_med, 4),
            "numpy_reference_ms_best": round(np_best, 3), "numpy_reference_ms_median": round(np_med, 3),
            "speedup_best": round(np_best / nb_best, 1),
            "numba_out_us_per_pose_best": round(1e3 * out_best / n, 4),
            "max_abs_diff": float(max(np.abs(R1 - R2).max(), np.abs(p1 - p2).max())),
        })
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
