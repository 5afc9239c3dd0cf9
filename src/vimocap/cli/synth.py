"""``vimocap synth``: generate a synthetic capture session (videos with audio, masks, IMU files,
calibration and ground truth) with :func:`vimocap.synth.synthesize`."""

from __future__ import annotations

import logging

from vimocap.synth import SynthConfig, builtin_clip_names, synthesize
from vimocap.synth.generate import BODIES
from vimocap.synth.outdoor import OutdoorConfig
from vimocap.synth.skin_imus import SkinImuConfig

logger = logging.getLogger(__name__)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "synth", help="generate a synthetic session (4 cameras with audio, 10 IMUs, calibration, ground truth)",
        description="Generate a synthetic capture session folder: H.264+AAC videos of a rendered body, "
                    "ground-truth masks, Xsens/OpenSense IMU files, the camera calibration and the ground truth "
                    "(docs/session-format.md).")
    p.add_argument("--motion", default="walk",
                   help=f"built-in clip ({', '.join(builtin_clip_names())}) or a DeepMimic/BVH file; any human BVH "
                        "(CMU, Mixamo, Blender rigs) is retargeted onto the humanoid (default walk)")
    p.add_argument("--up", choices=("auto", "y", "z"), default="auto",
                   help="up axis of a BVH --motion file (default auto: from its rest skeleton)")
    p.add_argument("--out", required=True, help="session folder to create (must not exist or be empty)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--duration", type=float, default=10.0,
                   help="seconds of action, clap prelude included (default 10)")
    p.add_argument("--cameras", type=int, default=4, help="number of cameras (default 4)")
    p.add_argument("--width", type=int, default=960, help="image width, pixels (default 960)")
    p.add_argument("--height", type=int, default=540, help="image height, pixels (default 540)")
    p.add_argument("--fps", type=float, default=50.0, help="camera frame rate (default 50)")
    p.add_argument("--imu-rate", type=float, default=100.0, help="IMU sample rate, Hz (default 100)")
    p.add_argument("--orientation-noise", type=float, default=2.5,
                   help="IMU orientation noise, degrees RMS (default 2.5)")
    p.add_argument("--align-world", action="store_true", help="IMU frame aligned with the camera world (R_WI = I)")
    p.add_argument("--body", choices=BODIES, default=SynthConfig.body,
                   help="the rendered body: a MakeHuman person (masks, keypoints and the model only under "
                        "ground_truth/, IMUs on the skin) or the tracker's capsule model (its true masks, keypoints "
                        "and model named by the session: track it with --shape capsules) (default %(default)s)")
    p.add_argument("--person", type=int, default=1,
                   help="MakeHuman person 0..5 for --body human (0 F1_short_slim, 1 F2_average (default), 2 F3_heavy, "
                        "3 M1_heavy, 4 M2_average, 5 M3_tall_slim; 1 and 4 are bundled, the others need "
                        "../shared/data/human)")
    p.add_argument("--garment", choices=("none", "tights", "skirt"), default="none",
                   help="clothing of --body human: painted clothes (none, default), the body stocking, or "
                        "stocking and ankle-length skirt")
    p.add_argument("--motion-blur", type=int, default=1,
                   help="renders averaged per frame over half a frame period for --body human (default 1: none)")
    p.add_argument("--magnetic-disturbances", type=float, default=1.0,
                   help="skin IMUs (--body human): magnetic heading disturbances (5-20 deg, 2-5 s) per sensor "
                        "per minute (default 1; 0: none)")
    p.add_argument("--clock-drift", type=float, default=20.0,
                   help="skin IMUs (--body human): IMU clock drift, ppm (default 20)")
    p.add_argument("--scene", choices=("room", "outdoor"), default="room",
                   help="where: the cluttered room (default) or outdoors (--body human only: swaying trees, sun "
                        "and clouds, hard shadows, a passer-by)")
    p.add_argument("--no-passer-by", action="store_true", help="outdoors without the passer-by")
    p.add_argument("--overwrite", action="store_true", help="replace an existing session folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    config = SynthConfig(motion=args.motion, bvh_up=args.up, duration=args.duration, cameras=args.cameras, seed=args.seed,
                         width=args.width, height=args.height, fps=args.fps, imu_rate=args.imu_rate,
                         orientation_noise_deg=args.orientation_noise, align_world=args.align_world,
                         body=args.body, person=args.person, garment=args.garment, motion_blur=args.motion_blur,
                         skin_imu=SkinImuConfig(magnetic_rate_per_min=args.magnetic_disturbances,
                                                clock_drift_ppm=args.clock_drift),
                         setting=args.scene, outdoor=OutdoorConfig(passer_by=not args.no_passer_by))
    timings: dict = {}
    session = synthesize(config, args.out, overwrite=args.overwrite, progress=not args.no_progress, timings=timings)
    print(f"wrote session {session.name!r} to {session.folder}: {len(session.cameras)} cameras, "
          f"{len(session.imus)} IMUs, in {timings.get('total', 0.0):.1f} s")
    return 0
