"""``vimocap track SESSION --mode hybrid|video|imu --out RESULT``: :func:`vimocap.stages.track.track_session`."""

from __future__ import annotations

from vimocap.cli.tracking_options import add_tracking_options, tracking_config
from vimocap.stages.track import TrackConfig, track_session


def add_parser(sub) -> None:
    p = sub.add_parser(
        "track", help="track a session (hybrid: IMUs + video; video; imu) into a RESULT folder",
        description="Track the subject of a synchronised session frame by frame with annealed particles on the IMU "
                    "pose manifold (hybrid), over all DoFs (video), or from the IMU orientations alone (imu). "
                    "Writes RESULT/result.toml, result.npz (poses, joints, virtual sensor orientations) and "
                    "model.toml; checkpoints every --checkpoint-every frames and resumes an unfinished RESULT.")
    p.add_argument("session", help="session folder (with [sync]; see docs/session-format.md)")
    p.add_argument("--out", required=True, help="RESULT folder to write (resumed if unfinished)")
    add_tracking_options(p)
    p.add_argument("--overwrite", action="store_true", help="start afresh even if RESULT holds a result")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def config_from_args(args) -> TrackConfig:
    return tracking_config(args)


def run(args) -> int:
    from vimocap.precompile import wait_precompiled
    from vimocap.session.io import load_session

    config = config_from_args(args)
    load_session(args.session)  # a bad session is said before minutes of compiling
    wait_precompiled((config.tracker.shape,), progress=not args.no_progress)
    result = track_session(args.session, args.out, config, progress=not args.no_progress,
                           overwrite=args.overwrite)
    t = result.timings
    split = ", ".join(f"{k} {v:.1f} s" for k, v in t.items())
    print(f"tracked {result.frames} frames ({result.mode}) in {result.seconds:.1f} s = {result.fps:.2f} fps "
          f"[{split}] -> {result.folder}")
    return 0
