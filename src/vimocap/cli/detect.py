"""``vimocap detect SESSION``: :func:`vimocap.stages.detect.detect_session`, person masks and
2D keypoints of every camera from its video, written into the session and named in its session.toml."""

from __future__ import annotations

from vimocap.stages.detect import DETECTORS, DetectConfig, detect_session


def add_parser(sub) -> None:
    d = DetectConfig()
    p = sub.add_parser(
        "detect", help="person masks and 2D keypoints of every camera, from the raw videos (MediaPipe or "
                       "background subtraction)",
        description="Run a person detector over every camera's video: masks/<camera>/NNNNNN.png and "
                    "keypoints/<camera>.json in the session folder, named in session.toml with their provenance. "
                    "Cameras run in parallel; a camera already done is skipped, an interrupted one resumes. With "
                    "[sync] and 3+ cameras, a view whose detector is on someone else is detected again where the "
                    "others see the subject, and left/right swaps are undone.")
    p.add_argument("session", help="session folder (videos and calibration; see docs/session-format.md)")
    p.add_argument("--cameras", nargs="+", metavar="NAME", default=None, help="only these cameras (default all)")
    p.add_argument("--detector", choices=DETECTORS, default=d.detector,
                   help="mediapipe (masks + keypoints; pip install -e '.[detect]'), background (masks only, static "
                        "cameras), or auto: mediapipe where installed, else background (default %(default)s)")
    p.add_argument("--mask-threshold", type=float, default=d.mask_threshold,
                   help="person probability above which a pixel is the person (default %(default)s)")
    p.add_argument("--imu-disagreement-deg", type=float, default=d.imu_disagreement_deg, metavar="DEG",
                   help="with synchronised IMUs: frames whose triangulated limbs' inclinations differ from the "
                        "IMU-posed segments' by more than this (median, degrees) are someone else in every view and "
                        "are detected again (default %(default)s)")
    p.add_argument("--no-imu-check", action="store_true", help="do not check the subject against the IMUs")
    p.add_argument("--no-find-missed", action="store_true",
                   help="do not look for the subject in a crop where a view found nobody but the others see them")
    p.add_argument("--workers", type=int, default=None, help="processes (default: the machine's cores)")
    p.add_argument("--overwrite", action="store_true",
                   help="detect cameras again, replacing the masks / keypoints their entries name")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args) -> int:
    cfg = DetectConfig(detector=args.detector, mask_threshold=args.mask_threshold, workers=args.workers,
                       imu_disagreement_deg=None if args.no_imu_check else args.imu_disagreement_deg,
                       find_missed=not args.no_find_missed)
    rep = detect_session(args.session, cfg, cameras=args.cameras, overwrite=args.overwrite,
                         progress=not args.no_progress)
    for c in rep.cameras:
        if c.skipped:
            print(f"{c.name}: already detected ({c.frames} frames), skipped")
            continue
        extra = ""
        if c.swapped_frames or c.redetected_frames or c.dropped_frames:
            extra = (f"; left/right swaps undone in {len(c.swapped_frames)}, re-detected {len(c.redetected_frames)}, "
                     f"keypoints dropped in {len(c.dropped_frames)} frames")
        if c.found_frames:
            extra += f"; nobody in the whole frame but found in a crop where the others see them in {len(c.found_frames)}"
        if c.imu_rejected_frames:
            extra += (f"; someone else by the IMUs in {len(c.imu_rejected_frames)} frames, the subject found again in "
                      f"{len(c.imu_redetected_frames)}")
        print(f"{c.name}: {c.detected}/{c.frames} frames with a person{extra} -> {c.masks}"
              f"{', ' + c.keypoints if c.keypoints else ''}")
    print(f"detected with {rep.detector} {rep.version} in {rep.seconds:.1f} s ({rep.fps:.1f} frames/s)")
    return 0
