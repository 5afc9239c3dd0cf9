"""``vimocap precompile``: :func:`vimocap.precompile.precompile_kernels`, the tracker's numba
kernels compiled now, side by side (once per install; the first calibration or tracking does it
otherwise)."""

from __future__ import annotations

from vimocap.precompile import SHAPES, cache_folder, precompile_kernels


def add_parser(sub) -> None:
    p = sub.add_parser(
        "precompile", help="compile the tracker's numba kernels now (once per install)",
        description="Compile the numba kernels of the calibration and the tracking into the cache, one worker "
                    "process per core. A fresh install otherwise compiles them on the first 'vimocap calibrate', "
                    "'track' or 'demo', one after another (minutes on 2 cores). Run it after installing, e.g. "
                    "while building a container image; kernels already compiled are skipped.")
    p.add_argument("--shape", choices=(*SHAPES, "all"), default="all",
                   help="the tracker body shape(s) to compile for (default all)")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core)")
    p.add_argument("--force", action="store_true", help="compile again even where the cache is marked done")
    p.set_defaults(func=run)


def run(args) -> int:
    shapes = SHAPES if args.shape == "all" else (args.shape,)
    rep = precompile_kernels(shapes, args.jobs, force=args.force, progress=True)
    if rep.skipped:
        print(f"nothing to compile: {rep.skipped}")
        return 0
    groups = ", ".join(f"{k} {v:.0f} s" for k, v in rep.groups.items())
    print(f"compiled in {rep.seconds:.0f} s into {cache_folder()} ({groups})")
    return 0
