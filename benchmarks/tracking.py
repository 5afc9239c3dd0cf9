"""Benchmark: hybrid vs video-only tracking on synthetic sessions made from each real motion clip.

For every clip (default: the DeepMimic humanoid clips in ../shared/data/motions, else the
built-in ones): a synthetic session (4 cameras, 5 tracking IMUs with 2.5 deg RMS noise, 5
validation IMUs; ``vimocap.synth``), then the whole pipeline (``vimocap.pipeline``): audio/clap
sync with the clap placed from the silhouettes, R_WI by the heading search, tracking in each
mode with the same particle budget, evaluation against the ground truth. Prints one JSON object:
per clip and mode MPJPE, PA-MPJPE, validation error (mean/median), frames over 100 mm, fps (the
per-frame tracking; the first pose's coarse search is timed apart as init_seconds) and the time
split (render+energy, IK, resampling, FK), plus the hybrid/video ratios; and the same for each
result smoothed offline (``<mode>_smoothed``: ``vimocap smooth``, LOESS over ``--smooth-window``
seconds; the fps stays the tracker's).

``python benchmarks/tracking.py [--clips walk run] [--duration 5] [--particles 150] [--layers 6]
[--refine-particles 60] [--refine-layers 4] [--chain-candidates 8] [--chain-keypoint-px 0] [--keypoints 0] [--twist-motion 0.02] [--offset-rate 0.1]
[--imu-window S] [--step 2] [--working-width 200]
[--smooth-window 0.4] [--passes 1] [--out DIR]
[--body human|capsules] [--person 1] [--garment none|tights|skirt] [--scene room|outdoor] [--cameras 4] [--resume]
[--shapes mesh capsules] [--calibration exact|user] [--heading search|keypoints|auto]``

``--calibration user`` (issue #20's calibrated variant): before anything else the session's exact
calibration is replaced by one a user would make (:func:`calibrate_like_a_user`: intrinsics by
``vimocap calibrate cameras`` from rendered hand-held checkerboard views, extrinsics from a clicked
survey of measured marks); its errors against the exact one are reported under
``session.calibration``.

``--shapes`` (issue #24): track each session once per body shape the tracker draws
(``tracker.shape``; results under ``DIR/<clip>/<shape>/`` when more than one), in one run. With
``mesh`` on a ``--body human`` session the rendered person is left out of the body shape space
the subject's surface is fitted in (``shape_space_exclude``), so the tracker cannot pick the
rendered body's own shape; each row then also gives the tracked silhouette's IoU against the
detector's masks (``silhouette_iou``, :func:`vimocap.evaluate.image_eval.image_agreement`).

``--body human`` (issue #20): the session is a rendered MakeHuman person (``docs/synth-human.md``)
and names only videos, calibration, IMU files and ``[subject] height``; before anything else the
script checks that no mask, keypoint or model file of the ground truth is named by the session,
runs ``vimocap detect`` (MediaPipe: masks and keypoints from the pixels, timed as
``detect_seconds``, not in the fps), and the tracker fits the subject itself (``--subject auto``;
its first pose from the detected keypoints, never ``init=truth``). Each mode is then also scored
against the *mesh rig's* joints (``mesh``: :mod:`vimocap.evaluate.mesh_eval`: MPJPE over the
common joints with its floor and the floor of the clip skeleton scaled to the person,
``scaled_floor_*``, offset-free MPJPE, PA-MPJPE, frames over 150 mm, lower-limb flexion RMSE)
beside the usual evaluation (``mpjpe_mm`` there is against the clip's skeleton joints).
``--subject-refit`` (``mesh``): a second pass, the subject's surface fitted again on the hybrid
track's poses (``vimocap subject --from RESULT``: the detector's masks and the tracked poses) and
every mode tracked again with it into ``DIR/<clip>/refit/`` (the row's ``refit``); the session names
that model during the second pass only.
The peers on the same sessions: ``benchmarks/peers.py --from DIR``.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import platform
import tempfile
import time
from pathlib import Path

from vimocap._files import write_atomic_text
from vimocap.body.mesh import PERSON_NAMES
from vimocap.evaluate.image_eval import image_agreement
from vimocap.evaluate.mesh_eval import LIMB_JOINTS, score_result_against_mesh
from vimocap.evaluate.result_eval import evaluate_result
from vimocap.pipeline import PipelineConfig, process_session
from vimocap.results.smooth import SmoothConfig, smooth_result_folder
from vimocap.synth import SynthConfig, builtin_clip_names, synthesize
from vimocap.stages.track import TrackConfig
from vimocap.tracking.annealing import AnnealingConfig
from vimocap.tracking.config import (ImuHandlingConfig, MotionPriorConfig, RefinementConfig, TrackerConfig,
                                     TwistMotionConfig)
from vimocap.vision.energy import EnergyWeights
from vimocap.session.inputs import InputConfig
from vimocap.session.truth_inputs import check_no_truth_inputs
from vimocap.stages.calibrate import HEADING_DEFAULT, HEADING_METHODS

REPO = Path(__file__).resolve().parents[1]
#: the configuration tree's defaults, shown by the options
_DEFAULT = TrackConfig()


def _clips(names) -> list[str]:
    if names:
        return list(names)
    shared = Path(os.environ.get("VIMOCAP_SHARED_DATA", REPO.parent / "shared" / "data")) / "motions"
    found = sorted(str(p) for p in shared.glob("humanoid3d_*.txt")) if shared.is_dir() else []
    return found or list(builtin_clip_names())


def calibrate_like_a_user(sdir, seed: int = 0) -> dict:
    """Replace the session's exact calibration by one made as a user makes it (issue #20's
    calibrated variant), with ``vimocap calibrate cameras``: the intrinsics from 12 rendered views
    of a hand-held 7 x 10 board per camera, the extrinsics from a scene survey of 12 marks of
    measured position clicked in each camera (``--survey``; 1 px clicks, 5 mm tape error,
    :func:`vimocap.synth.checkerboard.scene_point_survey`). The renderer's calibration moves to
    ``ground_truth/cameras_exact.toml``, which the session does not name. Returns the
    calibration's errors against it, per camera."""
    import contextlib
    import io
    import shutil

    import numpy as np

    from vimocap.calibration import write_survey
    from vimocap.cli.main import main as vimocap_main
    from vimocap.geometry.rotations import geodesic_angle
    from vimocap.session.io import load_session
    from vimocap.synth.checkerboard import scene_point_survey, write_calibration_views
    from vimocap.vision import load_calibration

    sdir = Path(sdir)
    session = load_session(sdir)
    files = {c.calibration for c in session.cameras}
    fps = {c.fps for c in session.cameras}
    if len(files) != 1 or len(fps) != 1:
        raise ValueError(f"{sdir}: expected one calibration file and one frame rate for every camera")
    calib = session.path(files.pop())
    exact_path = sdir / "ground_truth" / "cameras_exact.toml"
    shutil.move(calib, exact_path)
    exact = load_calibration(exact_path)
    rng = np.random.default_rng(seed)
    views = sdir / "calibration" / "views"
    write_calibration_views(exact, views, rng=rng)
    survey = scene_point_survey(exact, rng=rng)
    survey_path = write_survey(sdir / "calibration" / "survey.toml", survey)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = vimocap_main(["calibrate", "cameras", "--images", *(str(views / c.name) for c in exact),
                           "--board", "7x10", "--square", "0.05", "--survey", str(survey_path),
                           "--fps", str(fps.pop()), "--out", str(calib), "--json"])
    if rc != 0:
        raise RuntimeError(f"vimocap calibrate cameras failed ({rc}): {out.getvalue()[-2000:]}")
    report = {c["name"]: c for c in json.loads(out.getvalue())["cameras"]}
    errors = {}
    for true, cam in zip(exact, load_calibration(calib)):
        errors[true.name] = {"rotation_deg": float(np.rad2deg(geodesic_angle(cam.R_CW, true.R_CW))),
                             "centre_mm": float(1e3 * np.linalg.norm(cam.center_W - true.center_W)),
                             "fx_rel": float(cam.fx / true.fx - 1.0), "k1": [float(cam.dist[0]), float(true.dist[0])],
                             "board_rms_px": report[true.name]["rms_px"],
                             "survey_marks": report[true.name]["extrinsics"]["marks"],
                             "survey_rms_px": report[true.name]["extrinsics"]["rms_px"]}
    return {"method": "user", "cameras": errors}


def _check_resumed_body(sdir, args) -> None:
    """A resumed session must be the one these options render: the subject's shape space leaves
    out ``--person`` (the rendered person), so a session of another person would be tracked with
    its own body shape available to the fit; and its seed must be ``--session-seed``, which the
    report states. ValueError naming the file and both values."""
    import tomllib

    path = Path(sdir) / "ground_truth" / "truth.toml"
    truth = tomllib.loads(path.read_text(encoding="utf-8"))
    body = truth.get("body", {})
    seed = truth.get("config", {}).get("seed")
    if seed is not None and seed != args.session_seed:
        raise ValueError(f"--resume: {path} [config] seed is {seed!r}, but the options ask for --session-seed "
                         f"{args.session_seed}; give the session's seed or render the sessions again")
    rendered = (body.get("kind"), body.get("person"), body.get("garment") or "none")
    wanted = ("human", args.person, args.garment)
    if rendered != wanted:
        raise ValueError(f"--resume: {path} [body] renders kind {rendered[0]!r}, person {rendered[1]!r}, garment "
                         f"{rendered[2]!r}, but the options ask for person {args.person} and garment "
                         f"{args.garment!r}; give the session's --person and --garment (the subject's "
                         "shape space must leave out the rendered person)")


def prepare_session(clip, sdir, args) -> dict:
    """Synthesize ``clip`` into ``sdir`` with the body options of ``args``; in the human case check
    that no truth is named and run the detection. Returns facts for the report."""
    human = args.body == "human"
    if args.resume and (Path(sdir) / "session.toml").is_file():
        info = {"resumed": True, "body": args.body}
        if human:
            _check_resumed_body(sdir, args)
            info["truth_inputs"] = check_no_truth_inputs(sdir, detected=True)
            info.update(person=args.person, garment=args.garment, scene=args.scene)
        return info
    t0 = time.perf_counter()
    synthesize(SynthConfig(motion=clip, duration=args.duration, width=args.width, height=args.width * 9 // 16,
                           seed=args.session_seed, cameras=args.cameras, body=args.body, person=args.person,
                           garment=args.garment, setting=args.scene), sdir, progress=False, overwrite=True)
    info = {"synth_seconds": time.perf_counter() - t0, "body": args.body}
    if args.calibration == "user":
        info["calibration"] = calibrate_like_a_user(sdir)
    if human:
        from vimocap.stages.detect import detect_session
        from vimocap.stages.sync import sync_session

        info["truth_inputs"] = check_no_truth_inputs(sdir)
        # the documented order (docs/synth-human.md): sync (audio), so that detect can check the
        # cameras' keypoints against each other; the pipeline then re-syncs with the clap placed
        # from the detected silhouettes (PipelineConfig(resync=True))
        sync_session(sdir)
        t1 = time.perf_counter()
        detect_session(sdir, progress=False)
        info["detect_seconds"] = time.perf_counter() - t1
        info["truth_inputs_after_detect"] = check_no_truth_inputs(sdir, detected=True)
        info.update(person=args.person, garment=args.garment, scene=args.scene)
    return info


@contextlib.contextmanager
def _session_text_kept(sdir):
    """Whatever the block does to ``sdir``'s session.toml (the second pass names the refit body
    model there), the file is as it was afterwards, so that the session names no model when it is
    resumed and its truth-input check sees it as the user's again."""
    path = Path(sdir) / "session.toml"
    text = path.read_text(encoding="utf-8")
    try:
        yield
    finally:
        if path.read_text(encoding="utf-8") != text:
            write_atomic_text(path, text)


def _refit_and_track(sdir, out_dir, track, args, info) -> dict:
    """The second pass (``--subject-refit``): the subject's surface fitted again on the hybrid (or
    first) RESULT's poses, ``vimocap subject --from RESULT`` (detector masks and tracked poses, no
    truth), every mode tracked again with it into ``out_dir / "refit"`` and scored; the session
    names the refit model only during that pass."""
    from vimocap.stages.subject import REFIT_FILE, refit_session_subject

    first = out_dir / ("result-hybrid" if "hybrid" in args.modes else f"result-{args.modes[0]}")
    with _session_text_kept(sdir):
        rep = refit_session_subject(sdir, first, out=REFIT_FILE, use=True, overwrite=True)
        row = _track_and_score(sdir, out_dir / "refit", track, args, {**info, "resumed": True})
    row["subject"] = rep.details
    return row


def _track_and_score(sdir, out_dir, track, args, info) -> dict:
    """Track the session in every mode with ``track`` into ``out_dir`` and score the results."""
    s = process_session(sdir, out_dir, PipelineConfig(modes=tuple(args.modes), track=track, heading=args.heading,
                                                      resync=args.body == "human" and not info.get("resumed")))
    keys = ("frames", "fps", "init_seconds", "mpjpe_mm", "pa_mpjpe_mm", "mpjpe_mm_max", "frames_over_100mm",
            "validation_deg_mean", "validation_deg_median", "timings")
    row: dict = {}
    for mode, r in s["results"].items():
        row[mode] = {k: r.get(k) for k in keys}
        if args.body == "human":
            row[mode]["validation_per_sensor_deg_mean"] = {k: v["mean"] for k, v in
                                                           (r.get("validation_per_sensor") or {}).items()}
            row[mode]["mesh"] = score_result_against_mesh(out_dir / f"result-{mode}")
            row[mode]["mesh_limbs"] = score_result_against_mesh(out_dir / f"result-{mode}", subset=LIMB_JOINTS)
            agree = image_agreement(out_dir / f"result-{mode}")
            row[mode]["silhouette_iou"] = None if agree is None else agree["silhouette_iou"]["mean"]
    if args.smooth_window > 0:
        for mode in list(s["results"]):
            out = smooth_result_folder(out_dir / f"result-{mode}", out_dir / f"result-{mode}-smoothed",
                                       SmoothConfig(window_s=args.smooth_window), overwrite=True)
            ev = evaluate_result(out.folder)
            row[f"{mode}_smoothed"] = {k: ev.get(k) for k in keys}
            if args.body == "human":
                row[f"{mode}_smoothed"]["mesh"] = score_result_against_mesh(out.folder)
    for suffix in ("", "_smoothed"):
        if f"hybrid{suffix}" in row and f"video{suffix}" in row:
            h, v = row[f"hybrid{suffix}"], row[f"video{suffix}"]
            row[f"video_over_hybrid{suffix}"] = {"mpjpe": v["mpjpe_mm"] / h["mpjpe_mm"],
                                                 "validation": v["validation_deg_mean"] / h["validation_deg_mean"]}
            if "mesh" in h and "mesh" in v:
                row[f"video_over_hybrid{suffix}"]["mpjpe_mesh"] = v["mesh"]["mpjpe_mm"] / h["mesh"]["mpjpe_mm"]
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", nargs="*", help="clip names or DeepMimic files (default: every real clip)")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--width", type=int, default=640, help="video width (default 640)")
    ap.add_argument("--working-width", type=int, default=InputConfig.working_width)
    ap.add_argument("--particles", type=int, default=_DEFAULT.tracker.annealing.particles)
    ap.add_argument("--layers", type=int, default=_DEFAULT.tracker.annealing.layers)
    ap.add_argument("--coarse-layers", type=int, default=_DEFAULT.tracker.annealing.coarse_layers,
                    help="--shapes mesh: the first annealing layers weighed with the coarser surface (default %(default)s)")
    ap.add_argument("--subject-refit", action="store_true",
                    help="--shapes mesh: after the tracks, fit the subject's surface again on the hybrid track's "
                         "poses (vimocap subject --from RESULT) and track every mode again with it into "
                         "<clip>/refit (each shape's row 'refit')")
    ap.add_argument("--refine-particles", type=int, default=_DEFAULT.tracker.refine.particles)
    ap.add_argument("--refine-layers", type=int, default=_DEFAULT.tracker.refine.layers)
    ap.add_argument("--chain-candidates", type=int, default=_DEFAULT.tracker.refine.chain_candidates,
                    help="hybrid: angles of each IMU chain's hinge tried before its limb's refinement "
                         "(default %(default)s; 0 off)")
    ap.add_argument("--chain-keypoint-px", type=float, default=_DEFAULT.tracker.refine.chain_keypoint_px,
                    help="hybrid: a chain jump is also taken where the hinge's limb's keypoints lie this many "
                         "working pixels closer (default %(default)s; 0 off)")
    ap.add_argument(
        "--keypoints",
        type=float,
        default=_DEFAULT.tracker.energy.keypoints,
        help="weight of the 2D keypoint term (the sessions' COCO-17 detections; default %(default)s: silhouettes only)",
    )
    ap.add_argument("--keypoint-tau", type=float, default=_DEFAULT.tracker.energy.keypoint_tau,
                    help="the keypoint term's robust scale, working pixels (default %(default)s)")
    ap.add_argument("--keypoint-prediction", action="store_true",
                    help="predict each frame's pose from its triangulated keypoints first (TrackerConfig.keypoint_prediction)")
    ap.add_argument("--std-joint", type=float, default=_DEFAULT.tracker.motion.std_joint,
                    help="the motion prior's per-frame joint-angle spread, rad (default %(default)s)")
    ap.add_argument("--twist-motion", type=float, default=_DEFAULT.tracker.twist_motion.weight,
                    help="weight of the twist motion prior (default %(default)s; 0 off)")
    ap.add_argument("--passes", type=int, choices=(1, 2), default=_DEFAULT.passes,
                    help="tracking passes (2: forward and backward, averaged; default %(default)s)")
    ap.add_argument("--offset-rate", type=float, default=_DEFAULT.tracker.imu.offset_rate,
                    help="hybrid: learning rate of the tracking sensors' constant offsets (default %(default)s; 0 off)")
    ap.add_argument("--imu-window", type=float, default=None,
                    help="IMU orientations averaged over this window, s (default: one tracked frame; 0: slerp alone)")
    ap.add_argument("--step", type=int, default=2, help="track every STEP-th frame (default 2: 25 fps of 50)")
    ap.add_argument("--modes", nargs="+", default=["hybrid", "video"])
    ap.add_argument("--smooth-window", type=float, default=SmoothConfig.window_s,
                    help="also evaluate each result smoothed offline over this window, s (default %(default)s; 0 off)")
    ap.add_argument(
        "--body",
        choices=("capsules", "human"),
        default=SynthConfig.body,
        help="human (a MakeHuman person; the tracker gets pixels only) or capsules (the tracker's own body) "
             "(default %(default)s)",
    )
    ap.add_argument("--person", type=int, default=1, help="--body human: MakeHuman person 0-5 (default 1, F2_average)")
    ap.add_argument("--garment", choices=("none", "tights", "skirt"), default="none")
    ap.add_argument("--scene", choices=("room", "outdoor"), default="room")
    ap.add_argument("--calibration", choices=("exact", "user"), default="exact",
                    help="exact: the renderer's calibration; user: intrinsics by vimocap calibrate cameras from rendered "
                         "checkerboard views, extrinsics from a clicked survey of measured marks (default exact)")
    ap.add_argument("--cameras", type=int, default=4)
    ap.add_argument("--heading", choices=HEADING_METHODS, default=HEADING_DEFAULT,
                    help="how the calibration finds R_WI's heading (PipelineConfig.heading; default %(default)s)")
    ap.add_argument("--resume", action="store_true",
                    help="keep a session already under --out (and its detection, sync, calibration, RESULTs)")
    ap.add_argument("--shapes", nargs="+", choices=("capsules", "mesh"), default=[TrackerConfig.shape],
                    help="body shapes the tracker draws, each tracked in the same run (default %(default)s)")
    ap.add_argument("--track-seed", type=int, default=_DEFAULT.seed,
                    help="the tracker's random seed (TrackConfig.seed; default %(default)s)")
    ap.add_argument("--session-seed", type=int, default=0,
                    help="the sessions' random seed (SynthConfig.seed: the rig, the room, the sensors' noise, "
                         "bias, mounting and magnetic disturbances; default %(default)s, the tables' sessions)")
    ap.add_argument("--out", default=None, help="keep the sessions and results here (default: a temporary folder)")
    args = ap.parse_args()
    root = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="vimocap-bench-tracking-"))
    track = TrackConfig(
        tracker=TrackerConfig(
            annealing=AnnealingConfig(particles=args.particles, layers=args.layers, coarse_layers=args.coarse_layers),
            refine=RefinementConfig(particles=args.refine_particles, layers=args.refine_layers,
                                    chain_candidates=args.chain_candidates,
                                    chain_keypoint_px=args.chain_keypoint_px),
            energy=EnergyWeights(keypoints=args.keypoints, keypoint_tau=args.keypoint_tau),
            twist_motion=TwistMotionConfig(weight=args.twist_motion),
            imu=ImuHandlingConfig(offset_rate=args.offset_rate),
            motion=MotionPriorConfig(std_joint=args.std_joint),
            keypoint_prediction=args.keypoint_prediction,
        ),
        passes=args.passes,
        inputs=InputConfig(working_width=args.working_width, step=args.step, imu_window=args.imu_window),
        seed=args.track_seed,
    )
    report = {
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "load_avg_start": os.getloadavg()},
        "body": args.body,
        "shapes": args.shapes,
        "person": args.person,
        "garment": args.garment,
        "scene": args.scene,
        "calibration": args.calibration,
        "cameras": args.cameras,
        "duration_s": args.duration,
        "date": time.strftime("%Y-%m-%d"),
        "particles_x_layers": f"{args.particles}x{args.layers}",
        "coarse_layers": args.coarse_layers,
        "refine_particles_x_layers": f"{args.refine_particles}x{args.refine_layers}",
        "chain_candidates": args.chain_candidates,
        "chain_keypoint_px": args.chain_keypoint_px,
        "heading": args.heading,
        "track_seed": args.track_seed,
        "session_seed": args.session_seed,
        "keypoints": args.keypoints,
        "twist_motion_weight": args.twist_motion,
        "passes": args.passes,
        "offset_rate": args.offset_rate,
        "imu_window_s": args.imu_window,
        "velocity_joints": track.tracker.motion.velocity_joints,
        "working_width": args.working_width,
        "step": args.step,
        "smooth_window_s": args.smooth_window,
        "clips": {},
    }
    for clip in _clips(args.clips):
        name = Path(clip).stem
        sdir = root / name / "session"
        sdir.parent.mkdir(parents=True, exist_ok=True)
        info = prepare_session(clip, sdir, args)
        row = {"session": info}
        for shape in args.shapes:
            out_dir = root / name if len(args.shapes) == 1 else root / name / shape
            exclude = (PERSON_NAMES[args.person],) if shape == "mesh" and args.body == "human" else ()
            cfg = dataclasses.replace(track, tracker=dataclasses.replace(track.tracker, shape=shape),
                                      shape_space_exclude=exclude)
            srow = _track_and_score(sdir, out_dir, cfg, args, info)
            if args.subject_refit and shape == "mesh":
                srow["refit"] = _refit_and_track(sdir, out_dir, cfg, args, info)
            if len(args.shapes) == 1:
                row.update(srow)
            else:
                row[shape] = srow
        if len(args.shapes) > 1 and "capsules" in args.shapes and "mesh" in args.shapes:
            for mode in args.modes:
                c, m = row["capsules"].get(mode), row["mesh"].get(mode)
                if c and m and c.get("mesh") and m.get("mesh"):
                    row[f"mesh_over_capsules_{mode}"] = {"mpjpe_mesh": m["mesh"]["mpjpe_mm"] / c["mesh"]["mpjpe_mm"],
                                                         "seconds_per_frame": c["fps"] / m["fps"]}
        report["clips"][name] = row
        print(json.dumps({name: row}), flush=True)
    report["machine"]["load_avg_end"] = os.getloadavg()
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
