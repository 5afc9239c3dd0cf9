"""``vimocap batch SESSION... [--scheduler ADDRESS] [--workers N] [--out DIR]``: the whole pipeline
(:func:`vimocap.pipeline.process_session`) for many sessions on Dask
(:func:`vimocap.batch.run_batch`, docs/batch.md)."""

from __future__ import annotations

import json

from vimocap.cli.tracking_options import add_tracking_options, tracking_config
from vimocap.stages.calibrate import HEADING_DEFAULT, HEADING_METHODS
from vimocap.tracking.config import MODES


def add_parser(sub) -> None:
    p = sub.add_parser(
        "batch", help="sync, calibrate, track and evaluate many sessions on Dask (a local cluster or a scheduler)",
        description="Run the per-session pipeline (sync, calibrate, track each mode, evaluate) for many sessions, "
                    "one Dask task per session: on a local cluster of --workers processes, or on the Dask "
                    "scheduler at --scheduler (e.g. a Slurm cluster from dask-jobqueue; docs/batch.md). Session S "
                    "goes to OUT/<S's folder name>/, the per-session status, seconds, error and key numbers to "
                    "OUT/batch.json. Finished sessions are skipped and interrupted ones resumed; a failing session "
                    "does not stop the others. Exit code 1 when a session failed.")
    p.add_argument("sessions", nargs="+", metavar="SESSION", help="session folders (docs/session-format.md)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler address, e.g. tcp://host:8786 (default: start a local cluster)")
    p.add_argument("--workers", type=int, default=2, help="local cluster: worker processes (default 2)")
    p.add_argument("--threads", type=int, default=1,
                   help="numba / BLAS threads per worker (default 1; one task at a time per worker)")
    p.add_argument("--out", default="vimocap-batch", help="output folder (default ./vimocap-batch)")
    p.add_argument("--modes", nargs="+", choices=MODES, default=["hybrid"], help="tracking modes (default hybrid)")
    p.add_argument("--heading", choices=HEADING_METHODS, default=HEADING_DEFAULT,
                   help="how the calibration finds R_WI's heading: auto (the keypoints where every camera has them, "
                        "else the silhouette search), keypoints or search (vimocap calibrate --heading; default "
                        "%(default)s)")
    add_tracking_options(p, mode=False)
    p.add_argument("--retries", type=int, default=1,
                   help="Dask re-runs of a task that raised (default 1; a session's own error is reported, "
                        "not retried)")
    p.add_argument("--allowed-failures", type=int, default=3,
                   help="local cluster: re-runs of a session whose worker died (default 3)")
    p.add_argument("--json", action="store_true", help="print the batch (batch.json) as one JSON object")
    p.set_defaults(func=run)


def config_from_args(args):
    from vimocap.pipeline import PipelineConfig

    return PipelineConfig(modes=tuple(args.modes), track=tracking_config(args), heading=args.heading)


def _fmt(v, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def _line(rec: dict) -> str:
    parts = [f"{rec['name']}: {rec['status']}"]
    if rec["status"] != "skipped":
        parts.append(f"in {rec['seconds']:.1f} s")
    for mode, r in (rec.get("results") or {}).items():
        parts.append(f"[{mode}: {r.get('frames', '-')} frames, {_fmt(r.get('fps'), '.1f')} fps, "
                     f"MPJPE {_fmt(r.get('mpjpe_mm'), '.0f')} mm]")
    if rec.get("error"):
        parts.append(f"- {rec['error']}")
    return " ".join(parts)


def run(args) -> int:
    from vimocap.cli import require_extra

    require_extra("batch")  # before the output folder is made
    from vimocap.batch import BATCH_FILE, run_batch

    on_result = None if args.json else (lambda rec: print(_line(rec), flush=True))
    doc = run_batch(args.sessions, args.out, config_from_args(args), scheduler=args.scheduler,
                    workers=args.workers, threads=args.threads, retries=args.retries,
                    allowed_failures=args.allowed_failures, on_result=on_result)
    if args.json:
        print(json.dumps(doc))
    else:
        c = doc["counts"]
        print(f"{len(doc['sessions'])} sessions in {doc['seconds']:.1f} s: {c['ok']} ok, {c['skipped']} skipped, "
              f"{c['failed']} failed -> {doc['out']}/{BATCH_FILE}")
    return 1 if doc["counts"]["failed"] else 0
