"""``vimocap view``: write a tracking result as a rerun recording (``.rrd``) to scrub through in the
rerun viewer (:func:`vimocap.view.write_recording`); no screen is needed to write it."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

logger = logging.getLogger(__name__)

#: Default output, inside the RESULT folder.
DEFAULT_NAME = "view.rrd"


def add_parser(sub) -> None:
    p = sub.add_parser(
        "view", help="write a tracking result as a rerun recording (.rrd: cameras, images, skeleton, body, IMUs)",
        description="Write a RESULT folder (vimocap track) as a rerun .rrd recording on a timeline of the frame "
                    "times: the cameras and their images, the skeleton, the body capsules and the virtual IMU "
                    "frames. Open it with 'rerun FILE.rrd'. Needs rerun-sdk: pip install 'vimocap[view]'.")
    p.add_argument("result", metavar="RESULT", help="result folder (holds result.toml)")
    p.add_argument("--out", default=None, help=f"recording to write, .rrd (default RESULT/{DEFAULT_NAME})")
    p.add_argument("--images", action=argparse.BooleanOptionalAction, default=True,
                   help="add the decoded, downscaled camera frames (default: yes)")
    p.add_argument("--every", type=int, default=1, help="keep every N-th tracked frame (default 1)")
    p.add_argument("--image-width", type=int, default=320, help="width of the stored images, pixels (default 320)")
    p.set_defaults(func=run)


def run(args) -> int:
    from vimocap.cli import require_extra

    require_extra("view")
    from vimocap.results import load_result
    from vimocap.view import ViewConfig, write_recording

    config = ViewConfig(images=args.images, every=args.every, image_width=args.image_width)
    result = load_result(args.result)
    assert result.folder is not None  # load_result sets it
    out = Path(args.out) if args.out else Path(result.folder) / DEFAULT_NAME
    try:
        path = write_recording(result, out, config)
    except ImportError as exc:
        raise ValueError(str(exc)) from None
    frames = len(range(0, result.frames, config.every))
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB, {frames} frames); open it with: rerun {path}")
    return 0
