"""``vimocap evaluate RESULT [--json]``: :func:`vimocap.evaluate.result_eval.evaluate_result`; the full
evaluation (with the per-frame series) is also written to ``RESULT/evaluation.json``."""

from __future__ import annotations

import json



def add_parser(sub) -> None:
    p = sub.add_parser(
        "evaluate", help="validation-sensor and ground-truth errors of a RESULT",
        description="Evaluate a tracked RESULT: the validation sensors' orientation error (geodesic angle, degrees: "
                    "mean, median, RMS, per sensor and per frame) and, where the session has ground truth, MPJPE "
                    "and PA-MPJPE (mm) and joint-angle errors; where the session has masks (and keypoints), the "
                    "tracked model's silhouette IoU (and keypoint error) per camera. Writes RESULT/evaluation.json.")
    p.add_argument("result", help="RESULT folder from 'vimocap track'")
    p.add_argument("--json", action="store_true", help="print one JSON object (without the per-frame series)")
    p.add_argument("--max-validation-deg", type=float, default=None,
                   help="exit 1 if the mean validation error exceeds this")
    p.add_argument("--max-mpjpe-mm", type=float, default=None, help="exit 1 if the MPJPE exceeds this")
    p.add_argument("--min-iou", type=float, default=None, help="exit 1 if the mean silhouette IoU is below this")
    p.add_argument("--images-session", metavar="SESSION", default=None,
                   help="measure the silhouette IoU / keypoint error in this session's cameras (the same recording "
                        "with a camera the tracking left out, same [sync] timeline)")
    p.add_argument("--no-images", action="store_true",
                   help="skip the silhouette IoU / keypoint error against the session's masks and keypoints")
    p.set_defaults(func=run)


def _fmt(v, unit: str, spec: str = ".2f") -> str:
    return "n/a" if v is None else f"{v:{spec}} {unit}"


def run(args) -> int:
    from vimocap.evaluate.result_eval import evaluate_result, write_evaluation

    images, images_session = not getattr(args, "no_images", False), getattr(args, "images_session", None)
    ev = evaluate_result(args.result, images=images, images_session=images_session)
    write_evaluation(args.result, ev, images=images, images_session=images_session)
    summary = {k: v for k, v in ev.items() if k != "per_frame"}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{args.result}: {ev['frames']} frames ({ev['mode']}), {_fmt(ev['fps'], 'fps')} "
              f"(first-pose search {_fmt(ev['init_seconds'], 's', '.1f')} apart)")
        print(f"  validation error  mean {_fmt(ev['validation_deg_mean'], 'deg')}, median "
              f"{_fmt(ev['validation_deg_median'], 'deg')}, RMS {_fmt(ev['validation_deg_rms'], 'deg')}")
        for name, s in ev.get("validation_per_sensor", {}).items():
            print(f"    {name:<14} mean {_fmt(s['mean'], 'deg')}, median {_fmt(s['median'], 'deg')}")
        print(f"  MPJPE {_fmt(ev['mpjpe_mm'], 'mm', '.1f')}, PA-MPJPE {_fmt(ev['pa_mpjpe_mm'], 'mm', '.1f')}, "
              f"joint angles {_fmt(ev['joint_angle_deg_mean'], 'deg')}")
        if ev.get("silhouette_iou_per_camera"):
            per = ", ".join(f"{k} {v:.3f}" for k, v in ev["silhouette_iou_per_camera"].items())
            print(f"  silhouette IoU {ev['silhouette_iou_mean']:.3f} ({per})")
        if ev.get("keypoint_error_px_per_camera"):
            per = ", ".join(f"{k} {v:.1f}" for k, v in ev["keypoint_error_px_per_camera"].items() if v is not None)
            print(f"  keypoint error (median) {_fmt(ev['keypoint_error_px_median'], 'px', '.1f')} ({per})")
    bad = False
    if args.max_validation_deg is not None and (ev["validation_deg_mean"] or 0.0) > args.max_validation_deg:
        bad = True
    if args.max_mpjpe_mm is not None and (ev["mpjpe_mm"] or 0.0) > args.max_mpjpe_mm:
        bad = True
    if args.min_iou is not None and ev.get("silhouette_iou_mean") is not None and ev["silhouette_iou_mean"] < args.min_iou:
        bad = True
    return 1 if bad else 0
