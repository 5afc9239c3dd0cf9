"""``vimocap import``: read IMU files (Xsens .txt, Movella DOT .csv, OpenSense .sto, C3D, APDM .csv/.h5) and write all
sensors' orientations into one OpenSense .sto with :func:`vimocap.export.import_imu_files`."""

from __future__ import annotations

import json
import logging

from vimocap.export import IMPORT_FORMATS, import_imu_files

logger = logging.getLogger(__name__)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "import", help="merge IMU files into one OpenSense orientation .sto",
        description="Read IMU recordings (Xsens MT Manager .txt, Movella DOT .csv, OpenSense .sto, C3D analog "
                    "IMU channels, APDM .csv/.h5) and write every sensor's orientation into one OpenSense .sto on the time span "
                    "they share (slerp onto a common time base; no synchronisation). Files without "
                    "orientations need --fuse (imufusion). See docs/export.md.")
    p.add_argument("files", nargs="+", metavar="FILE", help="IMU files")
    p.add_argument("--out", required=True, help="output .sto file (its folder must exist)")
    p.add_argument("--format", dest="fmt", default="auto",
                   help=f"file format for all files: {', '.join(IMPORT_FORMATS)} (default auto: detect each)")
    p.add_argument("--fuse", action="store_true",
                   help="fuse orientations from acc/gyr(/mag) with imufusion for files that have none")
    p.add_argument("--gain", type=float, default=0.5, help="imufusion filter gain for --fuse (default 0.5)")
    p.add_argument("--rate", type=float, default=None, help="output rate, Hz (default: the lowest sensor rate)")
    p.add_argument("--input-rate", type=float, default=None, dest="input_rate",
                   help="sample rate, Hz, of Xsens MT Manager files whose header has no rate line and that have no "
                        "SampleTimeFine column (overrides both where they exist)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    summary = import_imu_files(args.files, args.out, format=args.fmt, fuse=args.fuse, rate_hz=args.rate,
                               gain=args.gain, input_rate_hz=args.input_rate)
    if args.json:
        print(json.dumps(summary.as_dict()))
        return 0
    for s in summary.sensors:
        print(f"{s.name}: {s.samples} samples at {s.rate_hz:g} Hz, {s.duration_s:.3f} s "
              f"(orientations {'fused' if s.orientation == 'fused' else 'from the file'}; {s.format} {s.source})")
    print(f"wrote {summary.out}: {len(summary.sensors)} sensors x {summary.samples} samples at "
          f"{summary.rate_hz:g} Hz, {summary.t_start:.3f}..{summary.t_start + summary.duration_s:.3f} s")
    return 0
