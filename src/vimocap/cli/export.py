"""``vimocap export``: write a tracking RESULT folder as BVH, OpenSim .mot, OpenSense .sto, C3D, CSV
or NPZ with :func:`vimocap.export.export_result` (docs/export.md)."""

from __future__ import annotations

import logging

from vimocap.export import (
    BVH_UNITS,
    CSV_CONTENTS,
    EXPORT_FORMATS,
    STO_FRAMES,
    as_result,
    export_result,
    format_from_suffix,
)

logger = logging.getLogger(__name__)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "export", help="export a tracking result (BVH, OpenSim .mot, OpenSense .sto, C3D, CSV, NPZ)",
        description="Export a RESULT folder of 'vimocap track': bvh (Y up, cm; Blender), mot (OpenSim joint "
                    "angles, degrees), sto (OpenSense virtual IMU orientations), c3d (joint positions as "
                    "markers, mm), csv (time + joint positions in m, or poses), npz (all arrays). "
                    "See docs/export.md.")
    p.add_argument("result", metavar="RESULT", help="the tracking RESULT folder")
    p.add_argument("--format", dest="fmt", default=None,
                   help=f"one of {', '.join(EXPORT_FORMATS)} (default: from --out's extension)")
    p.add_argument("--out", default=None,
                   help="output file (its folder must exist; default RESULT/export/<RESULT name>.<ext>)")
    p.add_argument("--bvh-units", choices=sorted(BVH_UNITS), default="cm", help="BVH length unit (default cm)")
    p.add_argument("--rotation-order", default="zxy",
                   help="BVH rotation channel order, a permutation of xyz (default zxy: Zrotation Xrotation "
                        "Yrotation)")
    p.add_argument("--sto-frame", choices=STO_FRAMES, default="I",
                   help="STO orientations in the IMU frame I (R_IS, default) or the world W (R_WS)")
    p.add_argument("--csv-content", choices=CSV_CONTENTS, default="joints",
                   help="CSV columns: joint positions in metres (default) or poses")
    p.set_defaults(func=run)


def run(args) -> int:
    fmt = args.fmt
    if fmt is None:
        fmt = format_from_suffix(args.out) if args.out else None
        if fmt is None:
            raise ValueError(f"--format: required (one of {', '.join(EXPORT_FORMATS)}) unless --out ends in one "
                             "of their extensions")
    fmt = str(fmt).lower()
    options = {"bvh": {"units": args.bvh_units, "rotation_order": args.rotation_order},
               "sto": {"frame": args.sto_frame}, "csv": {"content": args.csv_content}}.get(fmt, {})
    result = as_result(args.result)
    path = export_result(result, fmt, args.out, **options)
    extra = f", {args.bvh_units}, Y up" if fmt == "bvh" else ""
    print(f"wrote {fmt} {path}: {result.frames} frames of {len(result.arrays['joint_names'])} joints{extra}")
    return 0
