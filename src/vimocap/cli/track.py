"""``vimocap track SESSION --mode hybrid|video|imu --out RESULT``: :func:`vimocap.stages.track.track_session`."""

from __future__ import annotations

from vimocap.stages.track import INIT_METHODS, SUBJECT_METHODS, TrackConfig, track_session
from vimocap.session.inputs import InputConfig
from vimocap.tracking.tracker import MODES


def add_parser(sub) -> None:
    p = sub.add_parser(
        "track", help="track a session (hybrid: IMUs + video; video; imu) into a RESULT folder",
        description="Track the subject of a synchronised session frame by frame with annealed particles on the IMU "
                    "pose manifold (hybrid), over all DoFs (video), or from the IMU orientations alone (imu). "
                    "Writes RESULT/result.toml, result.npz (poses, joints, virtual sensor orientations) and "
                    "model.toml; checkpoints every --checkpoint-every frames and resumes an unfinished RESULT.")
    p.add_argument("session", help="session folder (with [sync]; see docs/session-format.md)")
    p.add_argument("--mode", choices=MODES, default="hybrid", help="tracking mode (default hybrid)")
    p.add_argument("--out", required=True, help="RESULT folder to write (resumed if unfinished)")
    p.add_argument("--particles", type=int, default=TrackConfig.particles, help="particles per layer (default %(default)s)")
    p.add_argument("--layers", type=int, default=TrackConfig.layers, help="annealing layers (default %(default)s)")
    p.add_argument("--refine-particles", type=int, default=TrackConfig.refine_particles,
                   help="particles of the per-limb refinement after each frame (default %(default)s; 0 off)")
    p.add_argument("--refine-layers", type=int, default=TrackConfig.refine_layers,
                   help="layers of the per-limb refinement (default %(default)s)")
    p.add_argument("--width", type=int, default=InputConfig.working_width,
                   help="working image width, pixels (default %(default)s)")
    p.add_argument("--step", type=int, default=1, help="track every STEP-th reference frame (default 1)")
    p.add_argument("--start", type=float, default=None, help="first time to track, s on the reference clock")
    p.add_argument("--end", type=float, default=None, help="last time to track, s on the reference clock")
    p.add_argument("--masks", choices=("auto", "files", "background"), default="auto",
                   help="person masks: the session's mask folders (files), background subtraction, or auto")
    p.add_argument("--keypoints", type=float, default=0.0, metavar="WEIGHT",
                   help="weight of the 2D keypoint term where the cameras have keypoints (default 0: silhouettes only)")
    p.add_argument("--twist-motion", type=float, default=TrackConfig.twist_motion_weight, metavar="WEIGHT",
                   help="weight of the twist motion prior: the chest's and a straight arm's unseen turns about "
                        "their bones held from frame to frame (default %(default)s; 0 off)")
    p.add_argument("--passes", type=int, choices=(1, 2), default=TrackConfig.passes,
                   help="1: forward in time (default); 2: offline, also backward from a search of the last frame, "
                        "each frame the mean of the two passes (twice the time; the MPJPE ~10-20 %% lower on the "
                        "benchmark sessions)")
    p.add_argument("--offset-rate", type=float, default=TrackConfig.offset_rate, metavar="RATE",
                   help="hybrid: how fast each tracking sensor's constant orientation offset (a strap turned "
                        "against its R_BS, R_WI a little off) is learnt from the images, per frame (default "
                        "%(default)s; 0 off)")
    p.add_argument("--heading-rate", type=float, default=TrackConfig.heading_rate, metavar="RATE",
                   help="hybrid: how fast one heading correction of R_WI shared by all sensors is learnt from the "
                        "images, per frame (default %(default)s: off; try 0.1 where the heading search is unsure); "
                        "the result's R_WI includes it")
    p.add_argument("--imu-window", type=float, default=None, metavar="SECONDS",
                   help="IMU orientations averaged over this window around each tracked frame (default: one "
                        "tracked-frame period; 0: the orientation at the frame time alone)")
    p.add_argument("--subject", choices=SUBJECT_METHODS, default=TrackConfig.subject,
                   help="the body model: the session's (its model file, else the default humanoid at [subject] "
                        "height), fitted to the first frames' keypoints and masks (size, trunk, capsule radii), or "
                        "auto: fitted where the session names no model file and every camera has keypoints")
    p.add_argument("--init", choices=tuple(m for m in INIT_METHODS if m != "truth"), default=TrackConfig.init,
                   help="the first pose: a coarse search of the images, the least-squares fit to the first frame's "
                        "triangulated keypoints, or auto: keypoints where the subject was fitted from them")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--init-restarts", type=int, default=TrackConfig.init_restarts,
                   help="the first pose's coarse search made this many times, the best fit kept (default %(default)s)")
    p.add_argument("--checkpoint-every", type=int, default=TrackConfig.checkpoint_every,
                   help="frames between checkpoints (default %(default)s; 0 none)")
    p.add_argument("--overwrite", action="store_true", help="start afresh even if RESULT holds a result")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def config_from_args(args) -> TrackConfig:
    return TrackConfig(mode=args.mode, particles=args.particles, layers=args.layers, seed=args.seed,
                       refine_particles=args.refine_particles, refine_layers=args.refine_layers,
                       keypoints=args.keypoints, subject=getattr(args, "subject", TrackConfig.subject),
                       init=getattr(args, "init", TrackConfig.init),
                       checkpoint_every=args.checkpoint_every, init_restarts=args.init_restarts,
                       twist_motion_weight=args.twist_motion, passes=getattr(args, "passes", TrackConfig.passes),
                       offset_rate=getattr(args, "offset_rate", TrackConfig.offset_rate),
                       heading_rate=getattr(args, "heading_rate", TrackConfig.heading_rate),
                       inputs=InputConfig(working_width=args.width, step=args.step, start=args.start, end=args.end,
                                          masks=args.masks, imu_window=getattr(args, "imu_window", None)))


def run(args) -> int:
    result = track_session(args.session, args.out, config_from_args(args), progress=not args.no_progress,
                           overwrite=args.overwrite)
    t = result.timings
    split = ", ".join(f"{k} {v:.1f} s" for k, v in t.items())
    print(f"tracked {result.frames} frames ({result.mode}) in {result.seconds:.1f} s = {result.fps:.2f} fps "
          f"[{split}] -> {result.folder}")
    return 0
