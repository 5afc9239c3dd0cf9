"""Benchmark: 1e6 vMF samples on S^3 (quaternions), vimocap against scipy, same run.

Prints one JSON object: for each kappa, the best-of-``repeats`` wall time per call of
``vimocap.stats.vmf_sample`` and ``scipy.stats.vonmises_fisher(mu, kappa).rvs``, after a
warm-up (numba compilation / cache load, page faults), and the speed ratio scipy / vimocap.

    python benchmarks/vmf.py [--n 1000000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np
import scipy
from scipy.stats import vonmises_fisher

import vimocap
from vimocap.stats import vmf_sample


def _best(fn, repeats: int) -> float:
    best = float("inf")
    for r in range(repeats):
        t0 = time.perf_counter()
        fn(r)
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    mu = np.array([0.5, 0.5, 0.5, 0.5])
    results = []
    for kappa in (10.0, 1e3, 1e5):
        dist = vonmises_fisher(mu, kappa)
        vmf_sample(mu, kappa, args.n, rng=0)  # warm-up
        dist.rvs(args.n, random_state=0)
        t_ours = _best(lambda r, kappa=kappa: vmf_sample(mu, kappa, args.n, rng=r + 1), args.repeats)
        t_scipy = _best(lambda r, dist=dist: dist.rvs(args.n, random_state=r + 1), args.repeats)
        results.append(
            {
                "kappa": kappa,
                "vimocap_s": round(t_ours, 4),
                "scipy_s": round(t_scipy, 4),
                "speedup_scipy_over_vimocap": round(t_scipy / t_ours, 2),
            }
        )
    out = {
        "benchmark": "vmf_sample S^3",
        "n_samples": args.n,
        "repeats": args.repeats,
        "timing": "best of repeats, seconds per call, after one warm-up call",
        "results": results,
        "env": {
            "vimocap": vimocap.__version__,
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "python": platform.python_version(),
            "cpu_count": os.cpu_count(),
            "NUMBA_NUM_THREADS": os.environ.get("NUMBA_NUM_THREADS"),
        },
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
