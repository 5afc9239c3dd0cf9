"""The end-to-end demo (``vimocap demo``): a built-in synthetic session through the whole pipeline.

1. ``synth``: a walking subject from a real motion clip, 4 unsynchronised cameras with audio, 10
   IMUs (5 tracking, 5 validation), the camera calibration and the ground truth;
2. ``sync``: camera offsets from the audio, the IMU clock from the clap;
3. ``calibrate``: ``R_WI`` (tilt from gravity, heading from the images);
4. ``track``: hybrid (the paper) and video-only, the same particle budget;
5. ``evaluate`` and ``report``.

The summary compares each stage with the ground truth: sync errors (ms), the ``R_WI`` error
(degrees), validation errors (degrees), MPJPE (mm) and the tracking speed (frames/s).
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vimocap.pipeline import PipelineConfig, process_session
from vimocap.results.format import write_atomic_bytes
from vimocap.stages.track import TrackConfig
from vimocap.session.inputs import InputConfig

log = logging.getLogger(__name__)

__all__ = ["DemoConfig", "run_demo", "default_out_dir", "format_summary"]


@dataclass(frozen=True)
class DemoConfig:
    """The demo's session and tracking settings (sized to finish in a few minutes on 2 cores)."""

    motion: str = "walk"
    duration: float = 6.0
    width: int = 640
    height: int = 360
    seed: int = 0
    modes: tuple[str, ...] = ("hybrid", "video")
    track: TrackConfig = field(default_factory=lambda: TrackConfig(inputs=InputConfig(step=2)))


def default_out_dir(base=".") -> Path:
    """A new folder ``vimocap-demo-YYYYmmdd-HHMMSS`` (with a suffix if taken)."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    p = Path(base) / f"vimocap-demo-{stamp}"
    k = 1
    while p.exists():
        p = Path(base) / f"vimocap-demo-{stamp}-{k}"
        k += 1
    return p


def _truth_checks(session_dir: Path, summary: dict) -> dict:
    """Sync and calibration errors against the synthetic ground truth."""
    import tomllib

    from vimocap.geometry.rotations import geodesic_angle

    truth = tomllib.loads((session_dir / "ground_truth" / "truth.toml").read_text(encoding="utf-8"))
    sync = summary["sync"]
    cam_err = {k: 1e3 * abs(v - truth["camera_offsets"][k]) for k, v in sync["camera_offsets"].items()}
    out = {"camera_offset_error_ms": cam_err, "camera_offset_error_ms_max": max(cam_err.values()),
           "imu_offset_error_ms": 1e3 * abs(sync["imu_offset"] - truth["imu_offset"])}
    from vimocap.session.io import load_session

    cal = load_session(session_dir).calibration
    if cal is not None and cal.R_WI is not None:
        out["R_WI_error_deg"] = float(np.rad2deg(geodesic_angle(np.asarray(cal.R_WI), np.array(truth["R_WI"]))))
    return out


def run_demo(out=None, config: DemoConfig = DemoConfig(), *, progress: bool = True) -> dict:
    """Run the demo into ``out`` (default: a new folder in the current one); returns the summary
    (also written to ``<out>/demo.json``)."""
    from vimocap.synth import SynthConfig, synthesize

    out = default_out_dir() if out is None else Path(out)
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"--out: {out} exists and is not empty; give a new folder")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    session_dir = out / "session"
    synthesize(SynthConfig(motion=config.motion, duration=config.duration, width=config.width,
                           height=config.height, seed=config.seed), session_dir, progress=progress)
    t_synth = time.perf_counter() - t0
    summary = process_session(session_dir, out, PipelineConfig(modes=config.modes, track=config.track),
                              progress=progress)
    summary["stages"] = {"synth": {"seconds": t_synth, "ran": True}, **summary["stages"]}
    summary["truth_checks"] = _truth_checks(session_dir, summary)
    try:
        from vimocap.report import write_report

        compare = out / "result-video" if "video" in config.modes and config.modes[0] != "video" else None
        t1 = time.perf_counter()
        summary["report"] = str(write_report(out / f"result-{config.modes[0]}", compare=compare))
        summary["stages"]["report"] = {"seconds": time.perf_counter() - t1, "ran": True}
    except ImportError as exc:  # the report extra is optional
        log.warning("no report: %s", exc)
    summary["seconds_total"] = time.perf_counter() - t0
    write_atomic_bytes(out / "demo.json", json.dumps(summary, indent=1).encode("utf-8"))
    return summary


def _f(v, spec=".1f") -> str:
    return "n/a" if v is None else format(v, spec)


def format_summary(summary: dict) -> str:
    """The demo's summary table as text."""
    tc = summary["truth_checks"]
    lines = [f"vimocap demo: {summary['name']} in {summary['seconds_total']:.0f} s",
             f"  sync:        camera offsets within {_f(tc['camera_offset_error_ms_max'], '.3f')} ms of the truth, "
             f"IMU clock within {_f(tc['imu_offset_error_ms'], '.2f')} ms",
             f"  calibration: R_WI within {_f(tc.get('R_WI_error_deg'), '.2f')} deg of the truth"]
    cal = summary.get("calibration", {}).get("details", {})
    if cal:
        lines[-1] += f" (heading spread {_f(cal.get('heading_spread_deg'), '.2f')} deg)"
    lines.append(f"  {'mode':<8} {'frames':>6} {'fps':>6} {'valid. mean':>12} {'valid. median':>14} "
                 f"{'MPJPE':>9} {'PA-MPJPE':>9}")
    for mode, r in summary["results"].items():
        lines.append(f"  {mode:<8} {r['frames']:>6} {_f(r['fps'], '.2f'):>6} {_f(r['validation_deg_mean']):>8} deg "
                     f"{_f(r['validation_deg_median']):>10} deg {_f(r['mpjpe_mm']):>6} mm {_f(r['pa_mpjpe_mm']):>6} mm")
    if "report" in summary:
        lines.append(f"  report: {summary['report']}")
    lines.append("  stages: " + ", ".join(f"{k} {v['seconds']:.0f} s" for k, v in summary["stages"].items() if v["ran"]))
    return "\n".join(lines)
