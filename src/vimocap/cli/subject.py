"""``vimocap subject SESSION [--out FILE] [--use]``: :func:`vimocap.stages.subject.fit_session_subject`;
with ``--from RESULT``: :func:`vimocap.stages.subject.refit_session_subject`."""

from __future__ import annotations

import json

from vimocap.cli.tracking_options import add_tracking_options, tracking_config
from vimocap.stages.subject import REFIT_FILE, SUBJECT_FILE


def add_parser(sub) -> None:
    p = sub.add_parser(
        "subject", help="fit the subject's body once and save it as a body-model file",
        description="Fit the subject (size, joint centres and, with --shape mesh, the body surface's shape) to the "
                    "session's 2D keypoints and masks, as 'vimocap track --subject auto' does at the start of every "
                    "run, and write the model as a body-model TOML. With --use the session's [subject] model names "
                    "it, so later tracks (and other sessions of the same person that name the file) use it "
                    "instead of fitting again. The tracking options give the fit's shape, inputs and seed. With "
                    "--from RESULT the body surface is fitted again on that track's poses instead (a second pass: "
                    "the first fit sees the person only in poses fitted to the keypoints).")
    p.add_argument("session", help="session folder (with [sync] and keypoints in every camera: vimocap detect)")
    p.add_argument("--out", default=None, metavar="FILE",
                   help=f"model file to write, relative to the session folder unless absolute (default {SUBJECT_FILE}; "
                        f"with --from {REFIT_FILE})")
    p.add_argument("--use", action="store_true", help="name the file in the session's [subject] model")
    p.add_argument("--overwrite", action="store_true", help="replace an existing file at --out")
    p.add_argument("--from", dest="from_result", default=None, metavar="RESULT",
                   help="fit the body surface again on the poses of this RESULT of the session (tracked with "
                        "--shape mesh) instead of the keypoints' poses")
    p.add_argument("--frames", type=int, default=12,
                   help="with --from: the RESULT's frames the surface is fitted on, evenly spread (default 12)")
    p.add_argument("--json", action="store_true", help="print the fit as JSON")
    add_tracking_options(p, mode=False)
    p.set_defaults(func=run)


def run(args) -> int:
    from vimocap.body.humanoid import standing_height
    from vimocap.stages.subject import fit_session_subject, refit_session_subject

    if args.from_result is not None:
        rep = refit_session_subject(args.session, args.from_result, frames=args.frames, out=args.out, use=args.use,
                                    overwrite=args.overwrite)
    else:
        rep = fit_session_subject(args.session, tracking_config(args), out=args.out, use=args.use,
                                  overwrite=args.overwrite)
    if args.json:
        print(json.dumps({"model": str(rep.path), "used": rep.used, "height_m": standing_height(rep.model),
                          "details": rep.details}, indent=2, default=str))
        return 0
    named = "; the session's [subject] model names it" if rep.used else ""
    if rep.details.get("method") == "refit":
        d = rep.details
        print(f"subject surface fitted again on {len(d['frames'])} tracked poses: IoU {d['iou_fit_before']:.3f} -> "
              f"{d['iou_fit']:.3f}, offset {1e3 * d['surface_offset_m_before']:.0f} -> {1e3 * d['surface_offset_m']:.0f} mm, "
              f"height {standing_height(rep.model):.3f} m -> {rep.path}{named}")
        return 0
    print(f"subject fitted: height {standing_height(rep.model):.3f} m ({rep.details.get('shape', '')}) -> "
          f"{rep.path}{named}")
    return 0
