"""``vimocap calibrate refine CALIB --keypoints FILE ... --out REFINED.toml``: the cameras'
orientations refined from the subject's 2D keypoints (:func:`vimocap.calibration.refine.
refine_camera_rotations`), written as a new vimocap calibration (the input is never changed).

Keypoint files (MediaPipe JSON, COCO-17 results JSON or an OpenPose folder, one per camera) are
matched to the calibration's cameras by name: the file's stem (``cam03.json`` -> ``cam03``) or
``--names``. Videos narrower than the calibrated sensor (the Pose2Sim demo's 1080-px cam01/cam02
against a 1088-px calibration) are placed on it by ``--align`` (``auto``: by keypoint
reprojection). Detector left/right swaps are undone per frame by multi-view agreement first.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)


def add_subparser(csub) -> None:
    s = csub.add_parser(
        "refine", help="refine the cameras' orientations from 2D keypoints of the subject (a new calibration file)",
        description="Correct each camera's orientation about its centre so that its keypoints agree with the "
                    "other cameras' triangulation (the camera that disagrees most first, robust to detector "
                    "outliers); centres and intrinsics are kept. Writes a new vimocap calibration TOML with the "
                    "corrections and the keypoint errors before and after in its [metadata].")
    s.add_argument("calibration", metavar="CALIB",
                   help="the calibration (Qualisys .qca.txt, Pose2Sim/vimocap .toml, OpenCV .yml/.xml)")
    s.add_argument("--keypoints", nargs="+", required=True, metavar="FILE",
                   help="one keypoint file (or OpenPose folder) per camera, at least 3")
    s.add_argument("--names", nargs="+", metavar="NAME", help="camera names of the keypoint files (default: file stems)")
    s.add_argument("--out", required=True, metavar="FILE", help="the refined calibration (.toml, vimocap format)")
    s.add_argument("--align", choices=("auto", "left", "center"), default="auto",
                   help="where a video narrower than its calibration sits on the sensor (default auto)")
    s.add_argument("--step", type=int, default=1, help="use every STEP-th frame (default 1)")
    s.add_argument("--min-confidence", type=float, default=0.5, help="keypoints below this are missing (0.5)")
    s.add_argument("--max-correction", type=float, default=3.0, metavar="DEG",
                   help="refuse a camera's correction above this, degrees (default 3: recalibrate instead)")
    s.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=run)


def _name_of(path: Path) -> str:
    name = path.name if path.is_dir() else path.name.split(".")[0]
    return name


def run(args) -> int:
    from vimocap.body import default_humanoid
    from vimocap.calibration.refine import refine_camera_rotations
    from vimocap.tracking.init import correct_left_right_swaps
    from vimocap.vision.calib_io import read_calibration, save_calibration
    from vimocap.vision.keypoints import keypoint_mapping, read_keypoints
    from vimocap.vision.observations import choose_alignment, fit_camera_to_image

    src = Path(args.calibration)
    out = Path(args.out)
    if out.suffix.lower() != ".toml":
        raise ValueError(f"--out: expected a .toml file (vimocap calibration format), got {args.out!r}")
    if out.resolve() == src.resolve():
        raise ValueError(f"--out: {out} is the input calibration; write the refined one to a new file")
    if out.exists() and not args.overwrite:
        raise ValueError(f"--out: {out} exists (pass --overwrite to replace it)")
    if args.step < 1:
        raise ValueError(f"--step: expected an integer >= 1, got {args.step}")
    cams = read_calibration(src)
    by_name = {c.name: i for i, c in enumerate(cams)}
    paths = [Path(p) for p in args.keypoints]
    names = list(args.names) if args.names else [_name_of(p) for p in paths]
    if len(names) != len(paths):
        raise ValueError(f"--names: expected {len(paths)} names (one per keypoint file), got {len(names)}")
    if len(paths) < 3:
        raise ValueError(f"--keypoints: expected at least 3 cameras' keypoints, got {len(paths)}")
    for p, n in zip(paths, names):
        if n not in by_name:
            raise ValueError(f"--keypoints: {p} is for camera {n!r}, which {src} does not have "
                             f"(cameras: {', '.join(by_name)}; use --names)")
    if len(set(names)) != len(names):
        raise ValueError(f"--keypoints: two files for one camera ({', '.join(names)})")
    tracks = [read_keypoints(p) for p in paths]
    formats = {t.format for t in tracks}
    if len(formats) != 1:
        raise ValueError(f"--keypoints: expected one keypoint format for all cameras, got {sorted(formats)}")
    idx = [by_name[n] for n in names]
    sel = [cams[i] for i in idx]
    sizes = [t.image_size or sel[j].size for j, t in enumerate(tracks)]
    frames = sorted(set().union(*(set(t.frames.tolist()) for t in tracks)))[:: args.step]
    if not frames:
        raise ValueError("--keypoints: the files hold no frames")
    raw = [np.stack([t.at(f) for t in tracks]) for f in frames]  # (C, L, 3) per frame
    if args.align == "auto":
        align, _ = choose_alignment(sel, sizes, raw[:: max(1, len(raw) // 10)], min_confidence=args.min_confidence)
    else:
        align = [args.align] * len(sel)
    fitted = [fit_camera_to_image(c, sizes[j], align[j]) for j, c in enumerate(sel)]
    mapping = keypoint_mapping(formats.pop(), default_humanoid())
    kp = np.stack([correct_left_right_swaps(fitted, mapping.apply(k), mapping.names,
                                            min_confidence=args.min_confidence)[0] for k in raw])
    ref = refine_camera_rotations(fitted, kp, min_confidence=args.min_confidence,
                                  max_correction_deg=args.max_correction)
    refined = list(cams)
    for j, i in enumerate(idx):
        R = ref.corrections[j] @ cams[i].R_CW
        refined[i] = cams[i].with_pose(R, -R @ cams[i].center_W)
    report = {
        "source": "vimocap calibrate refine",
        "input": str(src),
        "keypoints": {n: str(p) for n, p in zip(names, paths)},
        "frames": len(frames),
        "alignment": {n: a for n, a, c, s in zip(names, align, sel, sizes) if tuple(s) != c.size},
        "corrections_deg": ref.corrections_deg,
        "keypoint_error_before_px": ref.error_before_px,
        "keypoint_error_after_px": ref.error_after_px,
        "rejected": list(ref.rejected),
    }
    save_calibration(out, refined, metadata=report)
    if args.json:
        print(json.dumps({"out": str(out), **report}, indent=2))
        return 0
    print(f"{src}: {len(sel)} cameras refined from {len(frames)} frames of keypoints")
    for n in names:
        flag = "  REFUSED (above --max-correction; recalibrate it)" if n in ref.rejected else ""
        print(f"  {n}: turned {ref.corrections_deg[n]:.3f} deg, keypoints vs the other views (median) "
              f"{ref.error_before_px[n]:.1f} -> {ref.error_after_px[n]:.1f} px{flag}")
    print(f"wrote {out}")
    return 0
