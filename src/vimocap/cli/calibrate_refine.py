"""``vimocap calibrate refine CALIB --keypoints FILE ... --out REFINED.toml``: the cameras'
orientations refined from the subject's 2D keypoints (:func:`vimocap.calibration.refine.
refine_camera_rotations`), written as a new vimocap calibration (the input is never changed).

Keypoint files (MediaPipe JSON, COCO-17 results JSON or an OpenPose folder, one per camera) are
matched to the calibration's cameras by name: the file's stem (``cam03.json`` -> ``cam03``) or
``--names``. Videos narrower than the calibrated sensor (the Pose2Sim demo's 1080-px cam01/cam02
against a 1088-px calibration) are placed on it by ``--align`` (``auto``: by keypoint
reprojection). Detector left/right swaps are undone per frame by multi-view agreement first.
The files' frame numbers are taken as the same instants (synchronised videos, as the demo's).

``vimocap calibrate refine SESSION`` takes the session's cameras (its current calibration) and
their keypoint files, writes the refined calibration into the session (default
``calibration/refined.toml``) and names it in ``[calibration] cameras``, which
:func:`vimocap.session.io.load_cameras` then uses (R_WI, R_BS and the rest are kept).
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
                    "other cameras' triangulation (one camera at a time, the correction that lowers the rig's error "
                    "most first; robust to detector "
                    "outliers); centres and intrinsics are kept. Writes a new vimocap calibration TOML with the "
                    "corrections and the keypoint errors before and after in its [metadata].")
    s.add_argument("calibration", metavar="CALIB_OR_SESSION",
                   help="the calibration (Qualisys .qca.txt, Pose2Sim/vimocap .toml, OpenCV .yml/.xml), or a session "
                        "folder (its cameras' calibration and keypoint files; the refined calibration is written "
                        "into it and named by [calibration] cameras)")
    s.add_argument("--keypoints", nargs="+", metavar="FILE",
                   help="one keypoint file (or OpenPose folder) per camera, at least 3 (not with a session)")
    s.add_argument("--names", nargs="+", metavar="NAME", help="camera names of the keypoint files (default: file stems)")
    s.add_argument("--out", metavar="FILE",
                   help="the refined calibration (.toml, vimocap format); with a session, a path inside it "
                        "(default calibration/refined.toml)")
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


def _tracks(cams: list, names: list[str], paths: list[Path]) -> list:
    from vimocap.vision.keypoints import read_keypoints

    by_name = {c.name: i for i, c in enumerate(cams)}
    if len(paths) < 3:
        raise ValueError(f"--keypoints: expected at least 3 cameras' keypoints, got {len(paths)}")
    for p, n in zip(paths, names):
        if n not in by_name:
            raise ValueError(f"--keypoints: {p} is for camera {n!r}, which the calibration does not have "
                             f"(cameras: {', '.join(by_name)}; use --names)")
    if len(set(names)) != len(names):
        raise ValueError(f"--keypoints: two files for one camera ({', '.join(names)})")
    tracks = [read_keypoints(p) for p in paths]
    formats = {t.format for t in tracks}
    if len(formats) != 1:
        raise ValueError(f"--keypoints: expected one keypoint format for all cameras, got {sorted(formats)}")
    return tracks


def _refine(cams: list, names: list[str], tracks: list, frame_numbers: np.ndarray, args) -> tuple[list, dict]:
    """The cameras ``cams`` with those named refined from their keypoint ``tracks`` at
    ``frame_numbers`` (F, C): each row the frame of every camera taken at one instant."""
    from vimocap.body import default_humanoid
    from vimocap.calibration.refine import refine_camera_rotations
    from vimocap.tracking.init import correct_left_right_swaps
    from vimocap.vision.keypoints import keypoint_mapping
    from vimocap.vision.observations import choose_alignment, fit_camera_to_image

    by_name = {c.name: i for i, c in enumerate(cams)}
    idx = [by_name[n] for n in names]
    sel = [cams[i] for i in idx]
    sizes = [t.image_size or sel[j].size for j, t in enumerate(tracks)]
    if len(frame_numbers) == 0:
        raise ValueError("--keypoints: the files hold no frames")
    raw = [np.stack([t.at(int(f[c])) for c, t in enumerate(tracks)]) for f in frame_numbers]  # (C, L, 3) each
    if args.align == "auto":
        align, _ = choose_alignment(sel, sizes, raw[:: max(1, len(raw) // 10)], min_confidence=args.min_confidence)
    else:
        align = [args.align] * len(sel)
    fitted = [fit_camera_to_image(c, sizes[j], align[j]) for j, c in enumerate(sel)]
    mapping = keypoint_mapping(tracks[0].format, default_humanoid())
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
        "keypoints": {n: t.source for n, t in zip(names, tracks)},
        "frames": len(frame_numbers),
        "alignment": {n: a for n, a, c, s in zip(names, align, sel, sizes) if tuple(s) != c.size},
        "corrections_deg": ref.corrections_deg,
        "keypoint_error_before_px": ref.error_before_px,
        "keypoint_error_after_px": ref.error_after_px,
        "rejected": list(ref.rejected),
    }
    return refined, report


def _print(report: dict, what: str, out: Path) -> None:
    names = list(report["corrections_deg"])
    print(f"{what}: {len(names)} cameras refined from {report['frames']} frames of keypoints")
    for n in names:
        flag = "  REFUSED (above --max-correction; recalibrate it)" if n in report["rejected"] else ""
        print(f"  {n}: turned {report['corrections_deg'][n]:.3f} deg, keypoints vs the other views (median) "
              f"{report['keypoint_error_before_px'][n]:.1f} -> {report['keypoint_error_after_px'][n]:.1f} px{flag}")
    print(f"wrote {out}")


def _run_session(args, folder: Path) -> int:
    """``vimocap calibrate refine SESSION``: the session's cameras and keypoint files; the refined
    calibration is written into the session and named by ``[calibration] cameras``."""
    import dataclasses

    from vimocap.session.format import CalibrationResults
    from vimocap.session.io import load_cameras, load_session, update_calibration
    from vimocap.session.inputs import InputConfig, load_inputs
    from vimocap.vision.calib_io import save_calibration

    if args.keypoints or args.names:
        raise ValueError("--keypoints / --names: a session names its cameras' keypoint files itself")
    session = load_session(folder)
    assert session.folder is not None  # load_session sets it
    missing = [c.name for c in session.cameras if c.keypoints is None]
    if missing:
        raise ValueError(f"{folder}: cameras {missing} have no 'keypoints' file in session.toml")
    rel = Path(args.out) if args.out else Path("calibration") / "refined.toml"
    if rel.is_absolute() or ".." in rel.parts or rel.suffix.lower() != ".toml":
        raise ValueError(f"--out: expected a .toml path inside the session folder, got {args.out!r}")
    out = session.folder / rel
    current = session.calibration.cameras if session.calibration is not None else None
    if out.exists() and not args.overwrite and (current is None or Path(current) != rel):
        raise ValueError(f"--out: {out} exists (pass --overwrite to replace it)")
    cams = load_cameras(session)  # the current calibration ([calibration] cameras, else the entries' files)
    names = [c.name for c in session.cameras]
    tracks = _tracks(cams, names, [session.path(c.keypoints) for c in session.cameras if c.keypoints is not None])
    # the cameras' frames at the same instants, from [sync] (cameras are not genlocked: each view
    # contributes its nearest frame)
    inputs = load_inputs(session, InputConfig(step=args.step, need_imus=False, keypoints=False, edges="none"))
    refined, report = _refine(cams, names, tracks, inputs.camera_frames, args)
    report["input"] = str(current) if current else "the cameras' calibration files"
    out.parent.mkdir(parents=True, exist_ok=True)  # a session of raw videos has no calibration/ folder yet
    save_calibration(out, refined, metadata=report)
    cal = session.calibration if session.calibration is not None else CalibrationResults()
    update_calibration(session.folder, dataclasses.replace(cal, cameras=rel.as_posix()))
    if args.json:
        print(json.dumps({"out": str(out), "session": str(session.folder), **report}, indent=2))
    else:
        _print(report, f"session {session.folder}", out)
        print(f"[calibration] cameras = {rel.as_posix()!r} in {session.folder / 'session.toml'}")
    return 0


def run(args) -> int:
    from vimocap.vision.calib_io import read_calibration, save_calibration

    src = Path(args.calibration)
    if (src / "session.toml").is_file():
        return _run_session(args, src)
    if not args.keypoints or not args.out:
        raise ValueError("--keypoints and --out are needed with a calibration file (a session folder names its own)")
    out = Path(args.out)
    if out.suffix.lower() != ".toml":
        raise ValueError(f"--out: expected a .toml file (vimocap calibration format), got {args.out!r}")
    if out.resolve() == src.resolve():
        raise ValueError(f"--out: {out} is the input calibration; write the refined one to a new file")
    if out.exists() and not args.overwrite:
        raise ValueError(f"--out: {out} exists (pass --overwrite to replace it)")
    cams = read_calibration(src)
    paths = [Path(p) for p in args.keypoints]
    names = list(args.names) if args.names else [_name_of(p) for p in paths]
    if len(names) != len(paths):
        raise ValueError(f"--names: expected {len(paths)} names (one per keypoint file), got {len(names)}")
    if args.step < 1:
        raise ValueError(f"--step: expected an integer >= 1, got {args.step}")
    tracks = _tracks(cams, names, paths)
    # the files' frame numbers are taken as the same instants in every camera (synchronised videos;
    # for cameras with clock offsets use the session form, which follows [sync])
    frames = sorted(set().union(*(set(t.frames.tolist()) for t in tracks)))[:: args.step]
    refined, report = _refine(cams, names, tracks, np.array([[f] * len(tracks) for f in frames]), args)
    report = {"source": report.pop("source"), "input": str(src), **report}
    save_calibration(out, refined, metadata=report)
    if args.json:
        print(json.dumps({"out": str(out), **report}, indent=2))
        return 0
    _print(report, str(src), out)
    return 0
