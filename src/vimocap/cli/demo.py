"""``vimocap demo [--out DIR]``: the built-in synthetic session through sync, calibration, tracking
(hybrid and video-only), evaluation and the report (:func:`vimocap.demo.run_demo`)."""

from __future__ import annotations

import json


def add_parser(sub) -> None:
    p = sub.add_parser(
        "demo", help="the end-to-end demo on a built-in synthetic session (a few minutes)",
        description="Generate the built-in synthetic session (a walking subject, 4 unsynchronised cameras with "
                    "audio, 10 IMUs), synchronise, calibrate, track hybrid and video-only, evaluate against the "
                    "ground truth and write the report; prints a summary table.")
    p.add_argument("--out", default=None, help="output folder (new or empty; default: a new vimocap-demo-* folder)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    from vimocap.cli.tracking_options import add_tracking_options
    from vimocap.demo import DemoConfig

    add_tracking_options(p, DemoConfig().track, mode=False)
    p.set_defaults(func=run)


def run(args) -> int:
    import dataclasses

    from vimocap.cli.tracking_options import tracking_config
    from vimocap.demo import DemoConfig, format_summary, run_demo

    base = DemoConfig()
    config = dataclasses.replace(base, track=tracking_config(args, base.track))
    summary = run_demo(args.out, config, progress=not args.no_progress)
    print(json.dumps(summary) if args.json else format_summary(summary))
    return 0
