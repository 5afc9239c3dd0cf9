"""``vimocap report``: one self-contained HTML page about a tracking result (summary, synchronisation,
calibration, validation and joint errors, joint angles, the model drawn onto camera frames), with
an optional second result to compare (:func:`vimocap.report.write_report`)."""

from __future__ import annotations

import logging
from pathlib import Path

logger = logging.getLogger(__name__)

#: Default output, inside the RESULT folder.
DEFAULT_NAME = "report.html"


def add_parser(sub) -> None:
    p = sub.add_parser(
        "report", help="write an HTML report of a tracking result (plots, errors, overlays; optional comparison)",
        description="Write one self-contained HTML file about a RESULT folder (vimocap track): summary table, "
                    "synchronisation, calibration, validation-sensor error over time, joint position and "
                    "joint-angle errors, joint angles over time (with the ground truth on synthetic sessions) and "
                    "the tracked model drawn onto a few camera frames. --compare adds a second result "
                    "(e.g. video-only against hybrid) to the summary and the plots. See docs/report.md.")
    p.add_argument("result", metavar="RESULT", help="result folder (holds result.toml)")
    p.add_argument("--out", default=None, metavar="FILE.html", help=f"report to write (default RESULT/{DEFAULT_NAME})")
    p.add_argument("--compare", default=None, metavar="OTHER_RESULT", help="a second result folder to compare with")
    p.add_argument("--overlay-frames", type=int, default=3, metavar="N",
                   help="frames per camera with the model drawn on (default 3; 0: none)")
    p.add_argument("--overlay-width", type=int, default=320, metavar="W",
                   help="width of each overlay frame, pixels (default 320)")
    p.add_argument("--no-audio", action="store_true", help="skip the audio cross-correlation plot")
    p.set_defaults(func=run)


def run(args) -> int:
    from vimocap.report import ReportConfig, write_report

    config = ReportConfig(overlay_frames=args.overlay_frames, overlay_width=args.overlay_width,
                          audio=not args.no_audio)
    out = Path(args.out) if args.out else None
    try:
        path = write_report(args.result, out=out, compare=args.compare, config=config)
    except ImportError as exc:
        raise ValueError(f"the report needs matplotlib ({exc}); install it with pip install matplotlib") from None
    print(f"wrote report {path} ({path.stat().st_size / 1000.0:.0f} kB)")
    return 0
