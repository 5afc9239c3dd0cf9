"""``vimocap calibrate``: camera calibration from the command line.

``vimocap calibrate cameras --images DIR_OR_GLOB [...] --board 4x7 --square 0.06 --out calib.toml``
calibrates the intrinsics of one camera per ``--images`` value (a folder, a quoted glob pattern or a
video file; several image files given by the shell form one camera), writes them in vimocap's
calibration TOML (each camera at the world origin, or placed by a scene survey with ``--survey
FILE``, :mod:`vimocap.calibration.survey`) and prints the RMS, the
per-image errors and the focal lengths and principal point. ``--reference FILE`` compares them with
another calibration (any format :func:`vimocap.vision.calib_io.read_calibration` reads).
``vimocap calibrate refine`` corrects a calibrated rig's orientations from keypoints
(:mod:`vimocap.cli.calibrate_refine`); ``vimocap calibrate SESSION`` the IMU frames.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np

from vimocap.calibration.cameras import (
    Checkerboard,
    IntrinsicsOptions,
    IntrinsicsResult,
    calibrate_intrinsics,
    collect_images,
    is_video,
    read_video_frames,
    view_reprojection_rms,
)
from vimocap.vision.calib_io import read_calibration, save_calibration
from vimocap.vision.camera import Camera

log = logging.getLogger(__name__)


def add_parser(sub) -> None:
    p = sub.add_parser("calibrate", help="calibrate cameras (checkerboards) or a session (R_WI, R_BS)")
    csub = p.add_subparsers(dest="calibrate_command", metavar="WHAT")
    csub.required = True
    c = csub.add_parser(
        "cameras",
        help="intrinsics from checkerboard images or videos, one camera per --images value",
        description="Calibrate camera intrinsics from checkerboard views and write vimocap's calibration TOML. "
                    "Each --images value is one camera: a folder of images, a quoted glob pattern, or a video "
                    "(one frame every --every seconds). Image files expanded by the shell form one camera.",
    )
    c.add_argument("--images", nargs="+", required=True, metavar="DIR_OR_GLOB",
                   help="a folder, a quoted glob pattern or a video per camera")
    c.add_argument("--board", required=True, metavar="COLSxROWS",
                   help="inner corners, columns x rows (e.g. 4x7; either order gives the same intrinsics)")
    c.add_argument("--square", type=float, required=True, metavar="M", help="square side in metres (e.g. 0.06)")
    c.add_argument("--out", required=True, metavar="FILE", help="output calibration (.toml, vimocap format)")
    c.add_argument("--names", nargs="+", metavar="NAME", help="camera names (default: folder or file names)")
    c.add_argument("--fps", type=float, default=None, help="frame rate to store with the cameras (Hz)")
    c.add_argument("--every", type=float, default=1.0, metavar="S", help="for videos: one frame every S seconds (1)")
    c.add_argument("--free-k3", action="store_true", help="fit k3 too (default: k3 = 0; few views do not determine it)")
    c.add_argument("--rational", action="store_true", help="fit the rational model k4..k6 as well")
    c.add_argument("--outlier-factor", type=float, default=2.0, metavar="F",
                   help="drop the worst view while its RMS > max(F x median, --outlier-floor) (default 2)")
    c.add_argument("--outlier-floor", type=float, default=0.5, metavar="PX", help="see --outlier-factor (default 0.5 px)")
    c.add_argument("--reference", metavar="FILE",
                   help="compare with this calibration (Qualisys .qca.txt, Pose2Sim/vimocap .toml, OpenCV .yml/.xml)")
    c.add_argument("--max-rms", type=float, default=None, metavar="PX", help="exit 1 if a camera's RMS exceeds this")
    c.add_argument("--survey", metavar="FILE", default=None,
                   help="place the cameras in the world: a scene survey (vimocap.survey TOML: marks of measured "
                        "position and their clicked pixels per camera; docs/calibration.md). Default: every camera at "
                        "the world origin (intrinsics only)")
    c.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    c.set_defaults(func=run)
    from vimocap.cli import calibrate_refine, calibrate_session

    calibrate_session.add_subparser(csub)
    calibrate_refine.add_subparser(csub)


# ---------------------------------------------------------------------------- inputs
def _camera_sources(values: list[str]) -> list[tuple[str, list[Path] | Path]]:
    """``[(default name, image files or a video path)]``, one per camera."""
    paths = [Path(v) for v in values]
    if len(values) > 1 and all(p.is_file() and not is_video(p) for p in paths):
        # The shell expanded a glob: these files are one camera.
        return [(paths[0].resolve().parent.name or "camera", sorted(paths))]
    out: list[tuple[str, list[Path] | Path]] = []
    for v, p in zip(values, paths):
        if p.is_file() and is_video(p):
            out.append((p.stem, p))
        else:
            files = collect_images(v)
            out.append((p.resolve().name if p.is_dir() else files[0].resolve().parent.name, files))
    return out


def _views(source: list[Path] | Path, every: float) -> list:
    if isinstance(source, Path):
        return list(read_video_frames(source, every_s=every))
    return source


# ---------------------------------------------------------------------------- reference
def _match(name: str, refs: list[Camera]) -> Camera | None:
    exact = [r for r in refs if r.name == name]
    if exact:
        return exact[0]
    sub = [r for r in refs if r.name in name or name in r.name]
    return sub[0] if len(sub) == 1 else None


def compare_with_reference(cam: Camera, ref: Camera, result: IntrinsicsResult | None = None,
                           board: Checkerboard | None = None) -> dict:
    """Focal lengths and principal point of ``cam`` against ``ref`` (rescaled to ``cam``'s image size if needed).

    With ``result`` and ``board``, also the RMS with which the reference intrinsics reproduce the
    views used (board poses re-fitted, intrinsics held): ``reference_rms_px``.
    """
    note = None
    if ref.size != cam.size:
        note = f"reference is {ref.width}x{ref.height}, rescaled to {cam.width}x{cam.height}"
        ref = ref.resized(cam.width, cam.height)
    ref_rms = None
    if result is not None and board is not None:
        per = view_reprojection_rms(ref, {n: result.corners[n] for n in result.used}, board)
        ref_rms = float(np.sqrt(np.mean(np.square(list(per.values())))))
    rows = {}
    for key, size in (("fx", None), ("fy", None), ("cx", cam.width), ("cy", cam.height)):
        ours, theirs = getattr(cam, key), getattr(ref, key)
        d = ours - theirs
        row = {"ours": ours, "reference": theirs, "diff_px": d, "diff_percent": 100.0 * d / theirs}
        if size is not None:
            row["diff_percent_of_image"] = 100.0 * d / size
        rows[key] = row
    return {"reference_name": ref.name, "note": note, "params": rows, "reference_rms_px": ref_rms}


# ---------------------------------------------------------------------------- run
def run(args) -> int:
    board = Checkerboard.parse(args.board, args.square)
    out = Path(args.out)
    if out.suffix.lower() != ".toml":
        raise ValueError(f"--out: expected a .toml file (vimocap calibration format), got {args.out!r}")
    sources = _camera_sources(args.images)
    if args.names is not None and len(args.names) != len(sources):
        raise ValueError(f"--names: expected {len(sources)} names (one per camera), got {len(args.names)}")
    opts = IntrinsicsOptions(fix_k3=not args.free_k3, rational_model=args.rational,
                             outlier_factor=args.outlier_factor, outlier_floor_px=args.outlier_floor)
    refs = read_calibration(args.reference) if args.reference else []
    survey = None
    if args.survey:
        from vimocap.calibration.survey import read_survey

        survey = read_survey(args.survey)  # read before the long part, so a bad file fails at once

    cameras: list[Camera] = []
    results: list[tuple[str, IntrinsicsResult, dict | None]] = []
    for i, (default_name, items) in enumerate(sources):
        name = args.names[i] if args.names else default_name
        views = _views(items, args.every)
        log.info("calibrating %s from %d views", name, len(views))
        res = calibrate_intrinsics(views, board, options=opts)
        cam = res.camera(name, fps=args.fps)
        cameras.append(cam)
        ref = _match(name, refs) if refs else None
        results.append((name, res, compare_with_reference(cam, ref, res, board) if ref is not None else None))
    placed: dict = {}
    if survey is not None:
        from vimocap.calibration.survey import extrinsics_from_survey

        poses = extrinsics_from_survey(cameras, survey)
        cameras = [poses[c.name].apply(c) for c in cameras]
        placed = {n: {"rms_px": float(e.rms_px), "marks": int(e.residuals_px.size)} for n, e in poses.items()}

    meta = {
        "source": "vimocap calibrate cameras",
        "board": f"{board.columns}x{board.rows}",
        "square_m": board.square,
        "extrinsics": (f"scene survey {args.survey}" if survey is not None
                       else "none: every camera is at the world origin"),
        "rms_px": {n: r.rms_px for n, r, _ in results},
        "images_used": {n: list(r.used) for n, r, _ in results},
        "images_dropped": {n: [d.name for d in r.dropped] for n, r, _ in results},
    }
    save_calibration(out, cameras, metadata=meta)
    ok = args.max_rms is None or all(r.rms_px <= args.max_rms for _, r, _ in results)

    if args.json:
        print(json.dumps({
            "ok": ok, "out": str(out), "board": meta["board"], "square_m": board.square,
            "cameras": [dict(name=n, **r.summary(), reference=c, extrinsics=placed.get(n)) for n, r, c in results],
        }, indent=2))
        return 0 if ok else 1
    for n, r, c in results:
        total = len(r.per_image_rms_px) + len(r.dropped) + len(r.undetected)
        print(f"{n}: {r.width}x{r.height}, board found in {total - len(r.undetected)} of {total} views, "
              f"{len(r.per_image_rms_px)} used, RMS {r.rms_px:.3f} px")
        print(f"  fx {r.K[0, 0]:.2f}  fy {r.K[1, 1]:.2f}  cx {r.K[0, 2]:.2f}  cy {r.K[1, 2]:.2f} px   "
              f"dist {', '.join(f'{d:.5f}' for d in r.dist)}")
        print("  per view RMS (px): " + ", ".join(f"{k} {v:.3f}" for k, v in r.per_image_rms_px.items()))
        for d in r.dropped:
            print(f"  dropped {d.name}: RMS {d.rms_px:.3f} px > {d.limit_px:.3f} px (round {d.round})")
        if r.undetected:
            print(f"  board not found in: {', '.join(r.undetected)}")
        if n in placed:
            print(f"  placed by the survey: {placed[n]['marks']} marks, RMS {placed[n]['rms_px']:.2f} px")
        if c is not None:
            print(f"  vs reference {c['reference_name']}" + (f" ({c['note']})" if c["note"] else "") + ":")
            for key, row in c["params"].items():
                extra = f", {row['diff_percent_of_image']:+.2f} % of image" if "diff_percent_of_image" in row else ""
                print(f"    {key}: {row['ours']:.2f} vs {row['reference']:.2f}  ({row['diff_px']:+.2f} px, "
                      f"{row['diff_percent']:+.2f} %{extra})")
            if c["reference_rms_px"] is not None:
                print(f"    the reference intrinsics reproduce the {len(r.used)} views used at RMS "
                      f"{c['reference_rms_px']:.3f} px (ours: {r.rms_px:.3f} px)")
    print(f"\nwrote {out} ({len(cameras)} camera{'s' if len(cameras) != 1 else ''})"
          + ("" if ok else f"; FAILED: RMS above {args.max_rms} px"))
    return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    """Standalone entry (``python -m vimocap.cli.calibrate cameras ...``) until ``vimocap`` registers the command."""
    parser = argparse.ArgumentParser(prog="vimocap")
    sub = parser.add_subparsers(dest="command")
    add_parser(sub)
    args = parser.parse_args(["calibrate", *(argv if argv is not None else sys.argv[1:])])
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:
        print(f"vimocap calibrate: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
