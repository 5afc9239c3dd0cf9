"""Shared timing helper of the benchmark scripts (run as ``python benchmarks/NAME.py``, so this
folder is on ``sys.path``)."""

from __future__ import annotations

import time

import numpy as np


def best_and_median_ms(fn, repeats: int) -> tuple[float, float]:
    """Best and median wall time (ms) of ``repeats`` calls of ``fn()``."""
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return 1e3 * float(np.min(ts)), 1e3 * float(np.median(ts))
