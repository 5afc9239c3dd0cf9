"""``vimocap demo [--out DIR] [--body human|capsules]``: the built-in synthetic session through sync,
detection, calibration, tracking (hybrid and video-only), evaluation and the report
(:func:`vimocap.demo.run_demo`)."""

from __future__ import annotations

import json


def add_parser(sub) -> None:
    from vimocap.demo import DemoConfig

    p = sub.add_parser(
        "demo", help="the end-to-end demo on a built-in synthetic session (a few minutes)",
        description="Generate the built-in synthetic session (a MakeHuman person walking, 4 unsynchronised cameras "
                    "with audio, 10 IMUs on the skin), synchronise, detect the person in the videos (MediaPipe: "
                    "pip install -e '.[detect]'), calibrate, fit the subject and track hybrid and video-only, "
                    "evaluate against the ground truth and write the report; prints a summary table. The tracker "
                    "gets only what a user would have (videos, calibration, IMU files, the subject's height).")
    p.add_argument("--out", default=None, help="output folder (new or empty; default: a new vimocap-demo-* folder)")
    from vimocap.body.mesh import BUNDLED_PERSONS, PERSON_NAMES
    from vimocap.demo import DEMO_BODIES

    base = DemoConfig()
    p.add_argument("--body", choices=DEMO_BODIES, default=base.body,
                   help="human: a MakeHuman person, the tracker given its pixels only (default); capsules: the "
                        "tracker's own capsule body with its true masks, keypoints and model given to the tracker "
                        "(no detector needed; its figures rest on ground truth)")
    p.add_argument("--person", type=int, choices=BUNDLED_PERSONS, default=base.person,
                   help="the rendered MakeHuman person, " + ", ".join(f"{k} {PERSON_NAMES[k]}" for k in BUNDLED_PERSONS)
                        + " (default %(default)s; left out of the shape space the subject is fitted in)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    from vimocap.cli.tracking_options import add_tracking_options

    add_tracking_options(p, base.track, mode=False)
    p.set_defaults(func=run)


def run(args) -> int:
    import dataclasses

    from vimocap.cli.tracking_options import tracking_config
    from vimocap.demo import DemoConfig, format_summary, run_demo

    base = DemoConfig()
    config = dataclasses.replace(base, body=args.body, person=args.person, track=tracking_config(args, base.track))
    summary = run_demo(args.out, config, progress=not args.no_progress)
    print(json.dumps(summary) if args.json else format_summary(summary))
    return 0
