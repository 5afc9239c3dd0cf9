"""``vimocap smooth RESULT --out SMOOTHED``: :func:`vimocap.results.smooth.smooth_result_folder`, the
offline LOESS smoothing of a tracked trajectory into a new RESULT folder (the raw one is kept)."""

from __future__ import annotations

from vimocap.results.smooth import SmoothConfig, smooth_result_folder


def add_parser(sub) -> None:
    d = SmoothConfig()
    p = sub.add_parser(
        "smooth", help="smooth a tracking result offline (LOESS in time) into a new RESULT folder",
        description="Smooth a RESULT of 'vimocap track' offline: each frame becomes a local polynomial fit over "
                    "its neighbours in time (LOESS, tricube weights), the joints' rotations fitted as quaternions "
                    "and turned back into angles by the closed-form IK; the virtual sensor orientations are "
                    "recomputed. Writes a new RESULT folder that 'vimocap evaluate', 'report' and 'export' read "
                    "like any other. The session folder must exist (the sensors' segments are read there).")
    p.add_argument("result", metavar="RESULT", help="the tracking RESULT folder")
    p.add_argument("--out", required=True, help="the new RESULT folder for the smoothed result")
    p.add_argument("--window", type=float, default=d.window_s,
                   help=f"full width of the tricube window, seconds (default {d.window_s}: 9 frames of weight at "
                        "25 fps; longer windows round off fast motion)")
    p.add_argument("--degree", type=int, default=d.degree,
                   help=f"degree of the local polynomial in time, 0..3 (default {d.degree})")
    p.add_argument("--overwrite", action="store_true", help="replace a result already in --out")
    p.set_defaults(func=run)


def run(args) -> int:
    cfg = SmoothConfig(window_s=args.window, degree=args.degree)
    res = smooth_result_folder(args.result, args.out, cfg, overwrite=args.overwrite)
    print(f"wrote {res.folder}: {res.frames} frames ({res.mode}) smoothed, LOESS window {cfg.window_s:g} s, "
          f"degree {cfg.degree}")
    return 0
