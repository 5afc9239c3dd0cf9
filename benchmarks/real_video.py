"""Benchmark: video-only tracking of the real 4-camera Pose2Sim demo with one camera left out.

For each left-out camera (default: all four, in turn), with only the other three cameras:

1. observations at the working resolution (default 1/8: 135 x 240): the demo's MediaPipe person
   masks (largest blob only), edge distance maps of the masks, MediaPipe keypoints;
2. the image/calibration alignment of the 1080-px-wide videos against the 1088-px calibration,
   chosen by keypoint reprojection among the tracking cameras (logged; a left-out narrow camera
   keeps "left", the calibration's ``fov_video`` origin);
   detector left/right swaps are undone per frame by multi-view consistency in the tracking views;
   with ``--calibration refined`` (run as well by default: ``both``) the cameras' orientations
   are first refined from all four views' keypoints (:mod:`vimocap.calibration.refine`, a
   calibration step: cam03 as calibrated is 0.9 deg off the others); the left-out camera's
   *masks*, which the IoU compares with, are never used;
3. initialisation (:mod:`vimocap.tracking.init`): triangulated keypoints of the first frames,
   uniform scale of the default humanoid (median over frames 0, 3, 6, 9), least-squares pose of
   frame 0;
4. the subject's shape: the humanoid's trunk is filled (:func:`fill_torso`), then the capsule
   radii are scaled per segment group to maximise the silhouette IoU in the *tracking* cameras on
   a few frames whose pose is fitted to the triangulated keypoints (:func:`fit_capsule_radii`);
   the left-out camera is never used for any of this (nor for anything after);
5. video-only tracking (silhouette + chamfer + keypoints, annealed particle filter, then the
   per-limb refinement, `--refine-particles`, the tracker's default) of every frame;
5'. with ``--refit`` (``--shape mesh``): the surface fitted again on 12 of the tracked poses in the
   tracking cameras (as ``vimocap subject --from RESULT``) and the frames tracked again with it;
6. the silhouette IoU of the tracked model in the left-out camera (rendered at the working
   resolution against its mask resized to it) per frame: mean and min; the same for the
   tracking cameras; and the left-out IoU of the trajectory smoothed offline
   (``vimocap smooth``, ``--smooth-window`` seconds).

Prints one JSON object (``calibrations.given`` / ``calibrations.refined``: the runs and their
summary). ``python benchmarks/real_video.py [--left-out cam04] [--calibration both] [--frames 100]
[--scale 0.125] [--particles 100] [--layers 5] [--shape capsules|mesh]``; the data folder defaults to
``../shared/data/pose2sim_demo`` beside the repository (or ``$VIMOCAP_SHARED_DATA/pose2sim_demo``).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import time
from pathlib import Path

import numpy as np

from vimocap.body import default_humanoid, joint_positions
from vimocap.body.humanoid import standing_height
from vimocap.calibration.refine import refine_camera_rotations
from vimocap.results.smooth import SmoothConfig, smooth_poses
from vimocap.tracking import AnnealingConfig, FrameInput, Tracker, TrackerConfig
from vimocap.tracking.config import MotionPriorConfig, PosePriorConfig, RefinementConfig, TwistMotionConfig
from vimocap.tracking.init import (
    correct_left_right_swaps,
    fill_torso,
    fit_capsule_radii,
    fit_surface_shape,
    fit_pose_to_points,
    initialise_from_keypoints,
    silhouette_iou,
    surface_silhouette_iou,
    triangulate_keypoints,
)
from vimocap.vision.calib_io import read_qualisys_qca
from vimocap.vision.energy import EnergyWeights, FrameObservation
from vimocap.vision.keypoints import keypoint_mapping, read_mediapipe_json
from vimocap.vision.observations import ObservationConfig, choose_alignment, load_observations, working_cameras

log = logging.getLogger("real_video")
REPO = Path(__file__).resolve().parents[1]


def _default_data() -> Path:
    env = os.environ.get("VIMOCAP_SHARED_DATA")
    return (Path(env) if env else REPO.parent / "shared" / "data") / "pose2sim_demo"


def _subset(o: FrameObservation, idx: list[int]) -> FrameObservation:
    return FrameObservation(o.masks[idx], None if o.edge_dt is None else o.edge_dt[idx],
                            None if o.keypoints is None else o.keypoints[idx])


def _stats(a: np.ndarray) -> dict:
    return {"mean": round(float(np.mean(a)), 4), "min": round(float(np.min(a)), 4)}


def prepare(left_out: int, names, cams_cal, sizes, tracks, obs, mapping, model0, args, rng,
            calibration: str = "given") -> dict:
    """Steps 2-4 for one left-out camera: alignment, working cameras, init pose, subject model."""
    C = len(names)
    idx = [c for c in range(C) if c != left_out]
    t_start = time.perf_counter()
    # 2. alignment from the tracking cameras' keypoints only
    kp_full = [np.stack([tracks[c].at(f) for c in idx]) for f in obs.frames[: min(len(obs.frames), 30): 3]]
    align_t, scores = choose_alignment([cams_cal[c] for c in idx], [sizes[c] for c in idx], kp_full)
    if args.align != "auto":
        align_t = [args.align] * len(idx)
    align = ["left"] * C
    for j, c in enumerate(idx):
        align[c] = align_t[j]
    # the left-out camera's own data may not be used: it keeps "left" (the calibration's fov_video
    # starts at column 0, so the narrower video is taken as the sensor's first 1080 columns)
    wcams = working_cameras(cams_cal, sizes, obs.cameras[0].size, align)
    refinement = None
    if calibration == "refined":
        # a calibration step before any tracking: every camera's keypoints (never its masks)
        kp_all = []
        for o in obs.observations:
            fixed, _ = correct_left_right_swaps(wcams, o.keypoints, mapping.names)
            kp_all.append(fixed)
        refinement = refine_camera_rotations(wcams, np.stack(kp_all))
        wcams = list(refinement.cameras)
    tcams = [wcams[c] for c in idx]
    tobs = [_subset(o, idx) for o in obs.observations]
    px = args.scale  # full-resolution pixels -> working pixels
    # detector left/right confusions, from the tracking views only (MediaPipe swaps cam02 in frames 41-74)
    n_swapped = 0
    for k, o in enumerate(tobs):
        fixed, flips = correct_left_right_swaps(tcams, o.keypoints, mapping.names)
        n_swapped += int(flips.any())
        tobs[k] = FrameObservation(o.masks, o.edge_dt, fixed)
    # 3. initialisation from the tracking cameras
    init_frames = [k for k in (0, 3, 6, 9) if k < len(tobs)]
    init = initialise_from_keypoints(model0, tcams, [tobs[k].keypoints for k in init_frames], mapping,
                                     max_error_px=25.0 * px, rng=rng)
    # 4. the subject's shape, fitted in the tracking cameras only
    model = fill_torso(init.model)
    shape_frames = [k for k in range(0, len(tobs), max(1, len(tobs) // 4))][:4]
    poses = [init.pose]
    for k in shape_frames[1:]:
        X, _, used = triangulate_keypoints(tcams, tobs[k].keypoints, max_error_px=25.0 * px)
        poses.append(fit_pose_to_points(init.model, mapping, X, used.sum(axis=0) >= 2, fit_scale=False,
                                        scale=1.0, x0=poses[-1], headings=1, restarts=0, rng=rng).pose)
    factors = {}
    if args.shape == "mesh":
        # the body surface's shape and height from the tracking cameras' masks (issue #24)
        model, iou_fit = fit_surface_shape(standing_height(init.model), tcams, np.array(poses),
                                           [tobs[k] for k in shape_frames], fit_height=not args.keypoint_height)
        factors = {"surface_iou_fit": iou_fit, "height_m": standing_height(model), "offset_m": model.surface_offset}
    elif not args.no_radii:
        model, factors, _iou_fit = fit_capsule_radii(model, tcams, np.array(poses), [tobs[k] for k in shape_frames])
    return dict(refinement=refinement, n_swapped=n_swapped, idx=idx, align=align, scores=scores, wcams=wcams, tcams=tcams, tobs=tobs,
                init=init, model=model, factors=factors, seconds=time.perf_counter() - t_start)


def run_left_out(left_out: int, names, cams_cal, sizes, tracks, obs, mapping, model0, args, rng,
                 calibration: str = "given") -> dict:
    prep = prepare(left_out, names, cams_cal, sizes, tracks, obs, mapping, model0, args, rng, calibration)
    idx, align, scores, wcams, tcams, tobs, init, model, factors, t_prep = (
        prep[k] for k in ("idx", "align", "scores", "wcams", "tcams", "tobs", "init", "model", "factors", "seconds"))
    C, px = len(names), args.scale
    # 5. tracking
    # as measured before the configuration tree: no pose or twist-motion prior (the bare tracker)
    cfg = TrackerConfig(mode="video", shape=args.shape, annealing=AnnealingConfig(particles=args.particles, layers=args.layers),
                        energy=EnergyWeights(silhouette=1.0, chamfer=args.chamfer, keypoints=args.keypoints,
                                             chamfer_scale=10.0, keypoint_tau=args.keypoint_tau),
                        motion=MotionPriorConfig(std_translation=args.std_translation, std_root=args.std_root,
                                                 std_joint=args.std_joint, weight=args.prior_weight),
                        pose_prior=PosePriorConfig(weight=0.0), twist_motion=TwistMotionConfig(weight=0.0),
                        keypoint_prediction=args.keypoints > 0 and not args.no_prediction,
                        keypoint_max_error_px=25.0 * px,
                        refine=RefinementConfig(particles=args.refine_particles, layers=args.refine_layers))
    tracker = Tracker(model, tcams, cfg, keypoint_mapping=mapping if args.keypoints > 0 else None)
    frames = [FrameInput(o) for o in tobs]
    res = tracker.track(frames, init.pose, rng=rng)
    masks = np.stack([o.masks for o in obs.observations])  # (T, C, H, W)
    iou_fn = surface_silhouette_iou if args.shape == "mesh" else silhouette_iou
    refit = {}
    if args.refit and args.shape == "mesh":
        # 5'. the surface fitted again on 12 tracked poses in the tracking cameras (as `vimocap subject
        # --from RESULT`), then tracked again from the start with it
        sel = np.unique(np.linspace(0, res.poses.shape[0] - 1, 12).round().astype(np.int64))
        before = float(surface_silhouette_iou(model, tcams, res.poses[sel], masks[sel][:, idx]).mean())
        model2, iou2 = fit_surface_shape(standing_height(init.model), tcams, res.poses[sel], [tobs[k] for k in sel],
                                         fit_height=not args.keypoint_height)
        refit = {"iou_fit_before": round(before, 4), "iou_fit": round(float(iou2), 4),
                 "offset_m_before": round(model.surface_offset, 4), "offset_m": round(model2.surface_offset, 4),
                 "first_pass": {"iou_left_out": _stats(iou_fn(model, [wcams[left_out]], res.poses,
                                                              masks[:, [left_out]])[:, 0]),
                                "iou_tracking": _stats(iou_fn(model, tcams, res.poses, masks[:, idx]))}}
        model = model2
        tracker = Tracker(model, tcams, cfg, keypoint_mapping=mapping if args.keypoints > 0 else None)
        res = tracker.track(frames, init.pose, rng=rng)
    # 6. evaluation
    iou_out = iou_fn(model, [wcams[left_out]], res.poses, masks[:, [left_out]])[:, 0]
    iou_trk = iou_fn(model, tcams, res.poses, masks[:, idx])
    # the same trajectory smoothed offline (vimocap smooth), at the video's frame times
    smoothed = {}
    if args.smooth_window > 0 and res.poses.shape[0] > 2:
        sm = smooth_poses(model, res.poses, np.arange(res.poses.shape[0]) * args.step / (tracks[0].fps or 60.0),
                          SmoothConfig(window_s=args.smooth_window))
        smoothed = {"iou_left_out_smoothed": _stats(iou_fn(model, [wcams[left_out]], sm,
                                                                   masks[:, [left_out]])[:, 0]),
                    "smooth_window_s": args.smooth_window}
    jp = joint_positions(model, res.poses)
    # keypoint reprojection of the tracked model in the left-out camera (working px -> full-res px)
    pts = mapping.model_points(jp)
    kp_out = np.stack([o.keypoints[left_out] for o in obs.observations])
    d = np.linalg.norm(wcams[left_out].project(pts) - kp_out[..., :2], axis=-1) / px
    d = d[kp_out[..., 2] > 0]
    ref = prep["refinement"]
    out = {
        "left_out": names[left_out],
        "calibration": calibration,
        **({"orientation_corrections_deg": ref.corrections_deg,
            "keypoint_loo_error_working_px": {"before": ref.error_before_px, "after": ref.error_after_px}}
           if ref is not None else {}),
        "tracking_cameras": [names[c] for c in idx],
        "alignment": {names[c]: align[c] for c in range(C) if sizes[c] != cams_cal[c].size},
        "alignment_scores_px": {k: round(v, 3) for k, v in scores.items()},
        "shape": args.shape,
        "subject": {"scale": round(init.scale, 4), "height_m": round(init.height_m, 3),
                    "radius_factors": {g: round(f, 3) for g, f in factors.items()},
                    **({"surface_shape": [round(v, 3) for v in model.surface_shape]} if model.surface_shape else {})},
        "frames_with_left_right_swaps_corrected": prep["n_swapped"],
        "init_reprojection_px_median_working": round(float(np.nanmedian(init.reprojection_px)), 3),
        **({"refit": refit} if refit else {}),
        "iou_left_out": _stats(iou_out),
        "iou_tracking": {**_stats(iou_trk), "per_camera": {names[c]: _stats(iou_trk[:, j]) for j, c in enumerate(idx)}},
        "iou_left_out_per_frame": [round(float(v), 3) for v in iou_out],
        **smoothed,
        "keypoint_error_left_out_px_full_res": {"median": round(float(np.median(d)), 2),
                                                "p90": round(float(np.percentile(d, 90)), 2)},
        "fps": round(res.fps, 3),
        "track_seconds": round(res.seconds, 2),
        "prep_seconds": round(t_prep, 2),
        "timings_s": {k: round(v, 2) for k, v in res.timings.items()},
        "target_iou_left_out_0.7_met": bool(np.mean(iou_out) >= 0.7),
    }
    log.info("left out %s: IoU %.3f (min %.3f), tracking %.3f, %.2f fps", names[left_out], np.mean(iou_out),
             np.min(iou_out), np.mean(iou_trk), res.fps)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=_default_data())
    ap.add_argument("--left-out", default="all", help="camera name (cam01..cam04) or 'all'")
    ap.add_argument("--frames", type=int, default=100, help="first N frames")
    ap.add_argument("--step", type=int, default=1, help="track every STEP-th frame")
    ap.add_argument("--scale", type=float, default=0.125, help="working resolution / full resolution")
    ap.add_argument("--particles", type=int, default=100)
    ap.add_argument("--layers", type=int, default=5)
    ap.add_argument("--refine-particles", type=int, default=RefinementConfig.particles,
                    help="per-limb refinement particles after each frame (0: off; default %(default)s, the "
                         "tracker's)")
    ap.add_argument("--refine-layers", type=int, default=RefinementConfig.layers)
    ap.add_argument("--keypoints", type=float, default=0.5, help="weight of the keypoint term (0: off)")
    ap.add_argument("--keypoint-tau", type=float, default=4.0, help="keypoint robust scale, working pixels")
    ap.add_argument("--chamfer", type=float, default=0.3)
    ap.add_argument("--std-translation", type=float, default=0.01)
    ap.add_argument("--std-root", type=float, default=0.02)
    ap.add_argument("--std-joint", type=float, default=0.03)
    ap.add_argument("--prior-weight", type=float, default=0.0)
    ap.add_argument("--no-prediction", action="store_true", help="no keypoint prediction (random walk only)")
    ap.add_argument("--no-radii", action="store_true", help="keep the default capsule radii (trunk still filled)")
    ap.add_argument("--align", choices=("auto", "left", "center"), default="auto",
                    help="how the 1080-px videos sit in the 1088-px calibration (auto: by keypoint reprojection)")
    ap.add_argument("--smooth-window", type=float, default=0.2,
                    help="also measure the left-out IoU of the trajectory smoothed offline over this window, s "
                         "(vimocap smooth; default %(default)s; 0 off)")
    ap.add_argument("--calibration", choices=("given", "refined", "both"), default="both",
                    help="the cameras as calibrated, or their orientations first refined from every view's keypoints "
                         "(vimocap calibrate refine; the left-out camera's masks are never used); default both")
    ap.add_argument("--shape", choices=("capsules", "mesh"), default=TrackerConfig.shape,
                    help="the body the tracker draws: capsules (radii fitted) or mesh (the body surface, its shape "
                         "and height fitted; issue #24; default %(default)s)")
    ap.add_argument("--keypoint-height", action="store_true",
                    help="--shape mesh: keep the keypoints' height instead of fitting it to the masks")
    ap.add_argument("--refit", action="store_true",
                    help="with --shape mesh: fit the surface again on 12 tracked poses and track again (the rows "
                         "are the second pass; the first pass's IoU under 'refit')")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO, format="%(name)s: %(message)s")
    t0 = time.perf_counter()
    data = args.data
    names = ["cam01", "cam02", "cam03", "cam04"]
    cams_cal = {c.name: c for c in read_qualisys_qca(data / "calibration" / "Calib.qca.txt")}
    cams_cal = [cams_cal[n] for n in names]
    tracks = [read_mediapipe_json(data / "keypoints" / f"{n}.json") for n in names]
    sizes = [t.image_size for t in tracks]
    model0 = default_humanoid()
    mapping = keypoint_mapping("mediapipe_pose_33", model0)
    W, H = int(round(1080 * args.scale)), int(round(1920 * args.scale))
    frames = list(range(0, args.frames, args.step))
    obs = load_observations([data / "masks" / n for n in names], cams_cal, ObservationConfig((W, H)), frames=frames,
                            keypoints=tracks, mapping=mapping)
    t_load = time.perf_counter() - t0
    which = range(len(names)) if args.left_out == "all" else [names.index(args.left_out)]
    calibrations = ["given", "refined"] if args.calibration == "both" else [args.calibration]
    result = {
        "benchmark": "real_video",
        "data": str(data),
        "mode": "video",
        "cues": ["silhouette", "chamfer(mask edges)"] + (["keypoints(mediapipe)"] if args.keypoints > 0 else []),
        "working_size": [W, H],
        "frames": len(frames),
        "frame_step": args.step,
        "particles": args.particles,
        "layers": args.layers,
        "particles_x_layers": f"{args.particles}x{args.layers}",
        "refine_particles_x_layers": f"{args.refine_particles}x{args.refine_layers}",
        "target_iou_left_out": 0.7,
        "calibrations": {},
    }
    for calibration in calibrations:
        rng = np.random.default_rng(args.seed)
        runs = [run_left_out(c, names, cams_cal, sizes, tracks, obs, mapping, model0, args, rng, calibration)
                for c in which]
        iou_means = [r["iou_left_out"]["mean"] for r in runs]
        result["calibrations"][calibration] = {
            "runs": runs,
            "iou_left_out_mean_over_runs": round(float(np.mean(iou_means)), 4),
            "iou_left_out_min_over_runs": round(float(min(r["iou_left_out"]["min"] for r in runs)), 4),
            "iou_tracking_mean_over_runs": round(float(np.mean([r["iou_tracking"]["mean"] for r in runs])), 4),
            "fps_mean": round(float(np.mean([r["fps"] for r in runs])), 3),
            "target_met_all_runs": bool(all(m >= 0.7 for m in iou_means)),
        }
    result.update({
        "load_seconds": round(t_load, 2),
        "total_seconds": round(time.perf_counter() - t0, 2),
        "cpu": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
    })
    print(json.dumps(result))


if __name__ == "__main__":
    main()
