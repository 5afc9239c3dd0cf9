"""``vimocap sync audio FILE...``: camera offsets from their audio tracks.

With ``--json`` prints one JSON object ``{"reference": FILE1, "offsets": {FILE: s}, "confidence":
{FILE: PSR}, "drift_ppm": {...}, ...}`` keyed by the paths as given; otherwise a table.
Offsets: the time to ADD to a file's own timestamps to place them on FILE1's timeline.
(``vimocap sync SESSION`` will call :func:`vimocap.sync.sync_audio` on the session's videos.)
"""

from __future__ import annotations

import json


def add_parser(sub) -> None:
    p = sub.add_parser("sync", help="synchronise recordings (cameras by audio)")
    what = p.add_subparsers(dest="sync_what", metavar="WHAT")
    what.required = True
    a = what.add_parser("audio", help="offsets of video/audio files from their sound (first file = reference)")
    a.add_argument("files", nargs="+", metavar="FILE", help="video files (audio via PyAV) or audio recorder files")
    a.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    a.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="common analysis sample rate (default: the lowest of the files')")
    a.add_argument("--max-offset", type=float, default=None, metavar="S", help="largest |offset| searched, s")
    a.add_argument("--no-drift", action="store_true", help="do not estimate clock drift")
    a.add_argument("--band", type=float, nargs=2, default=(100.0, 8000.0), metavar=("LO", "HI"),
                   help="frequency band used, Hz (default 100 8000)")
    a.add_argument("--reject-tol", type=float, default=1e-3, metavar="S",
                   help="pairs disagreeing with the others by more are rejected (default 0.001 s)")
    a.set_defaults(func=run)
    ss = what.add_parser("session", help="synchronise a session folder and store the offsets in it "
                                          "(also: vimocap sync SESSION)")
    ss.add_argument("session", metavar="SESSION", help="session folder (with session.toml)")
    ss.add_argument("--source", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"),
                    help="sound source position in the world frame, metres: removes the propagation delays")
    ss.add_argument("--clap-sensors", nargs="+", default=None, metavar="IMU",
                    help="IMUs that see the clap (default: those on the arms / hands)")
    ss.add_argument("--json", action="store_true", help="print the stored [sync] section as JSON")
    ss.set_defaults(func=run_session)


def rewrite_argv(argv: list[str]) -> list[str]:
    """``vimocap sync SESSION`` is short for ``vimocap sync session SESSION``."""
    if len(argv) >= 2 and argv[0] == "sync" and argv[1] not in ("audio", "session") and not argv[1].startswith("-"):
        return [argv[0], "session", *argv[1:]]
    return argv


def run_session(args) -> int:
    from vimocap.stages.sync import sync_session

    res = sync_session(args.session, source_position=args.source, clap_sensors=args.clap_sensors)
    if args.json:
        print(json.dumps({"reference": res.reference, "camera_offsets": dict(res.camera_offsets),
                          "imu_offset": res.imu_offset, "camera_drifts": dict(res.camera_drifts),
                          "method": res.method, "details": dict(res.details)}, indent=2))
        return 0
    print(f"session {args.session}: reference camera {res.reference} ({res.method})")
    for n, o in res.camera_offsets.items():
        print(f"  {n:<12} offset {o:+.6f} s")
    print(f"  {'IMU clock':<12} offset {res.imu_offset:+.6f} s  (clap residual RMS {res.details['clap_rms_s'] * 1e3:.2f} ms)")
    print("stored in the session's [sync] section")
    return 0


def run(args) -> int:
    from vimocap.sync import PairOptions, sync_audio

    if len(args.files) < 2:
        raise ValueError(f"FILE: expected at least 2 files, got {len(args.files)}")
    if args.rate is not None and args.rate <= 0:
        raise ValueError(f"--rate: expected a positive rate in Hz, got {args.rate}")
    lo, hi = args.band
    if not 0 < lo < hi:
        raise ValueError(f"--band: expected 0 < LO < HI, got {lo} {hi}")
    opt = PairOptions(band=(lo, hi))
    res = sync_audio(args.files, rate=args.rate, max_offset=args.max_offset, drift=not args.no_drift,
                     options=opt, reject_tol=args.reject_tol)
    if args.json:
        print(json.dumps(res.to_dict(), indent=2))
        return 0
    w = max(len(n) for n in res.names)
    head = f"{'file':<{w}}  {'offset (s)':>13}  {'drift (ppm)':>11}  {'confidence':>10}  {'x chance':>8}"
    print(f"reference: {res.reference}   (offset: add to a file's timestamps to get {res.reference}'s time)")
    print(head)
    print("-" * len(head))
    for n in res.names:
        print(f"{n:<{w}}  {res.offsets[n]:>13.6f}  {res.drift_ppm[n]:>11.2f}  {res.confidence[n]:>10.1f}  "
              f"{res.significance.get(n, float('nan')):>8.1f}")
    print("(confidence: the peak-to-sidelobe ratio; x chance: it over what decorrelated copies of the tracks "
          "reach, about 1 for unrelated sound)")
    if res.rejected:
        print("rejected pairs (inconsistent with the others): " + ", ".join(f"{a} / {b}" for a, b in res.rejected))
    return 0
