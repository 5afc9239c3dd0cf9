"""Benchmark: what a fresh install compiles after detection, and what `vimocap.precompile` leaves.

Copies SESSION (a detected session, e.g. ``vimocap demo --out D``'s ``D/session``) into
``--work`` and runs the demo's pipeline on it from its calibration (``process_session`` with
``recalibrate``: the heading search and pass, hybrid and video tracks, evaluation), recording every
numba compile numba reports (``numba:compile`` events, the outermost only) with its seconds and
the stage clock. With ``--precompile`` the kernel groups are compiled first, side by side
(:func:`vimocap.precompile.precompile_kernels`), and timed apart. Run it with an empty
``NUMBA_CACHE_DIR`` to see a fresh install; prints one JSON object.

    NUMBA_CACHE_DIR=$(mktemp -d) python benchmarks/compile_census.py D/session --work W [--precompile]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import time
from pathlib import Path

from numba.core import event

T0 = time.perf_counter()
COMPILES: list[dict] = []


class _Listener(event.Listener):
    def __init__(self) -> None:
        self.stack: list = []

    def on_start(self, ev) -> None:
        self.stack.append((ev.data["dispatcher"], time.perf_counter()))

    def on_end(self, ev) -> None:
        d = ev.data["dispatcher"]
        for i in range(len(self.stack) - 1, -1, -1):
            if self.stack[i][0] is d:
                _, t0 = self.stack.pop(i)
                if not self.stack:  # the outermost: its callees' compiles are inside its seconds
                    COMPILES.append({"kernel": f"{d.py_func.__module__}.{d.py_func.__qualname__}",
                                     "seconds": round(time.perf_counter() - t0, 2),
                                     "at_s": round(time.perf_counter() - T0, 1)})
                break


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("session", type=Path)
    ap.add_argument("--work", type=Path, required=True, help="a new folder for the copy and its results")
    ap.add_argument("--precompile", action="store_true", help="compile the kernel groups first, side by side")
    args = ap.parse_args()
    if args.work.exists():
        raise SystemExit(f"--work: {args.work} exists; give a new folder")
    shutil.copytree(args.session, args.work / "session")
    event.register("numba:compile", _Listener())

    from vimocap.demo import DemoConfig, _demo_pipeline
    from vimocap.pipeline import process_session
    from vimocap.precompile import cache_folder, precompile_kernels

    cfg = dataclasses.replace(_demo_pipeline(DemoConfig()), recalibrate=True)
    out: dict = {"numba_cache": str(cache_folder()), "precompile": None}
    if args.precompile:
        t = time.perf_counter()
        rep = precompile_kernels((cfg.track.tracker.shape,))
        out["precompile"] = {"seconds": round(time.perf_counter() - t, 1), "skipped": rep.skipped,
                             "groups_s": {k: round(v, 1) for k, v in rep.groups.items()}}
    before = len(COMPILES)
    t = time.perf_counter()
    summary = process_session(args.work / "session", args.work / "out", cfg)
    out["stages_s"] = {k: round(v["seconds"], 1) for k, v in summary["stages"].items() if v["ran"]}
    out["stages_total_s"] = round(time.perf_counter() - t, 1)
    out["compiled_in_stages"] = COMPILES[before:]
    out["compiled_in_stages_s"] = round(sum(c["seconds"] for c in COMPILES[before:]), 1)
    out["mpjpe_mm"] = {m: r.get("mesh", {}).get("mpjpe_mm") for m, r in summary["results"].items()}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
