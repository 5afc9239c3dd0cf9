"""``vimocap calibrate SESSION`` (short for ``vimocap calibrate session SESSION``): ``R_WI`` and
``R_BS`` of a synchronised session, stored in its ``[calibration]`` section with their residuals
(:func:`vimocap.stages.calibrate.calibrate_session`)."""

from __future__ import annotations

import json

import numpy as np

from vimocap.cli.tracking_options import add_tracking_options, tracking_config
from vimocap.stages.calibrate import HEADING_DEFAULT, HEADING_METHODS


def add_subparser(csub) -> None:
    s = csub.add_parser(
        "session", help="R_WI (tilt from gravity, heading from the images) and R_BS (from a tracked RESULT)",
        description="Estimate the IMU-to-world rotation R_WI of a synchronised session: tilt from the tracking "
                    "sensors' static accelerometer samples, heading by a silhouette search over the poses the "
                    "tracking IMUs give; with --from-result, also each tracking sensor's R_BS from tracked frames. "
                    "Stored in the session's [calibration] section with their residuals.")
    s.add_argument("session", help="session folder (with [sync])")
    s.add_argument("--from-result", metavar="RESULT", help="estimate R_BS from this tracked RESULT")
    s.add_argument("--include-validation", action="store_true",
                   help="with --from-result, re-estimate the validation sensors' R_BS too (their error is then "
                        "fitted, not measured)")
    s.add_argument("--heading", choices=HEADING_METHODS, default=HEADING_DEFAULT,
                   help="how the heading is found: keypoints (each tracking sensor's segment axis between two "
                        "triangulated keypoints against the same axis from the sensor; a second or two), search (a "
                        "silhouette search over the poses the tracking IMUs give; tens of seconds) or auto "
                        "(keypoints where every camera has them, else search) (default %(default)s)")
    s.add_argument("--frames", type=int, default=30, help="frames for the heading search (default 30)")
    s.add_argument("--video-start", choices=("auto", "keypoints", "search"), default="search",
                   help="how the heading search finds its frames' video-only poses: search (a coarse search of the "
                        "silhouettes; default), keypoints (a fit to the triangulated 2D keypoints, faster) or auto "
                        "(keypoints where every camera has them)")
    s.add_argument("--heading-pass", action="store_true",
                   help="then refine the heading by one hybrid tracking pass at every second frame that learns a "
                        "heading correction shared by all tracking sensors (vimocap demo / batch do this)")
    add_tracking_options(s, mode=False)
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=run)


def rewrite_argv(argv: list[str]) -> list[str]:
    """``vimocap calibrate SESSION`` is short for ``vimocap calibrate session SESSION``."""
    if len(argv) >= 2 and argv[0] == "calibrate" and argv[1] not in ("cameras", "session", "refine") \
            and not argv[1].startswith("-"):
        return [argv[0], "session", *argv[1:]]
    return argv


def run(args) -> int:
    from vimocap.precompile import CALIBRATION_GROUPS, wait_precompiled
    from vimocap.session.io import load_session
    from vimocap.stages.calibrate import calibrate_session, heading_by_keypoints

    session = load_session(args.session)  # a bad session is said before minutes of compiling
    shapes = (tracking_config(args).tracker.shape,)
    if not heading_by_keypoints(session, args.heading):
        wait_precompiled(shapes, groups=CALIBRATION_GROUPS)  # the heading search's kernels only
    cal = calibrate_session(args.session, result=args.from_result, frames=args.frames,
                            include_validation=args.include_validation, video_start=args.video_start,
                            heading=args.heading)
    if args.heading_pass:
        from vimocap.stages.calibrate import refine_heading_by_tracking

        wait_precompiled(shapes)  # and the tracker's, for the heading pass
        cal = refine_heading_by_tracking(args.session, tracking_config(args))
    d = dict(cal.details)
    if args.json:
        print(json.dumps({"R_WI": np.asarray(cal.R_WI).tolist(), "R_BS": {k: np.asarray(v).tolist()
                          for k, v in cal.R_BS.items()}, "method": cal.method, "details": d}, indent=2))
        return 0
    print(f"session {args.session}: {cal.method}")
    if d.get("heading_method") == "keypoints":
        print(f"  R_WI heading {d['heading_deg']:+.2f} deg (robust spread {d['heading_spread_deg']:.2f} deg over "
              f"{d['heading_samples']} segment axes in {d['heading_frames']} frames), tilt {d['tilt_deg']:.2f} deg")
        for name, off in d.get("heading_per_sensor_deg", {}).items():
            print(f"    {name:<14} its own axes: {off:+.2f} deg from the fit")
    else:
        print(f"  R_WI heading {d['heading_deg']:+.2f} deg (per-frame spread {d['heading_spread_deg']:.2f} deg over "
              f"{d['heading_frames']} frames, energy margin {d['heading_margin']:.3f}), tilt {d['tilt_deg']:.2f} deg")
    if "heading_pass_deg" in d:
        print(f"  heading refined by {d['heading_pass_deg']:+.2f} deg over {d['heading_pass_frames']} tracked frames")
    for name, r in d.get("R_BS_residuals", {}).items():
        print(f"  R_BS {name:<14} residual RMS {r['rms_deg']:.2f} deg, median {r['median_deg']:.2f} deg")
    print("stored in the session's [calibration] section")
    return 0
