"""The end-to-end demo (``vimocap demo``): a built-in synthetic session through the whole pipeline.

1. ``synth``: a MakeHuman person walking (a real motion-capture clip), 4 unsynchronised cameras
   with audio, 10 IMUs on the skin (5 tracking, 5 validation), the camera calibration; the ground
   truth under ``ground_truth/``, which the session names for the evaluation only;
2. ``sync``: camera offsets from the audio, the IMU clock from the clap;
3. ``detect``: person masks and 2D keypoints from the rendered videos (MediaPipe, ``vimocap detect``);
4. ``calibrate``: ``R_WI`` (tilt from gravity, heading from the images);
5. ``track``: hybrid (the paper) and video-only, the same particle budget, each fitting the
   subject's body surface to the detected keypoints and masks (the rendered person left out of the
   shape space it is fitted in);
6. ``evaluate`` (against the rendered body's own joints) and ``report``.

The tracker sees what a user would have -- videos, calibration, IMU files and the subject's
height -- and the pipeline refuses the session if it names any ground truth
(:mod:`vimocap.session.truth_inputs`). Two things are still a synthetic session's: the cameras'
calibration is the renderer's, exact, and the tracker's surface comes from the same MakeHuman
family as the rendered person (another person's shapes).

``body="capsules"`` runs the old self-rendered session instead: the tracker's own capsule body,
whose true masks, keypoints and body model the session hands to the tracker. Its figures rest on
ground truth reaching the tracker and say so in the summary; it needs no detector.

The summary compares each stage with the ground truth: sync errors (ms), the ``R_WI`` error
(degrees), validation errors (degrees), MPJPE (mm) and the tracking speed (frames/s).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vimocap._validate import check_choice
from vimocap.pipeline import PipelineConfig, process_session
from vimocap.precompile import start_precompile
from vimocap.results.format import write_atomic_bytes
from vimocap.session.inputs import InputConfig
from vimocap.stages.detect import DetectConfig
from vimocap.stages.track import TrackConfig
from vimocap.tracking.annealing import AnnealingConfig
from vimocap.tracking.config import RefinementConfig, TrackerConfig

log = logging.getLogger(__name__)

__all__ = ["DemoConfig", "DEMO_BODIES", "run_demo", "default_out_dir", "format_summary"]

#: The demo's bodies: ``human`` (the honest path) and ``capsules`` (the tracker's own body, truth inputs).
DEMO_BODIES = ("human", "capsules")


def _demo_track() -> TrackConfig:
    # the honest benchmark's budget (docs/benchmarks.md): 100 particles x 4 layers, limbs 40 x 3,
    # every second frame of the 50 fps cameras, the subject's skinned surface
    return TrackConfig(tracker=TrackerConfig(shape="mesh", annealing=AnnealingConfig(particles=100, layers=4),
                                             refine=RefinementConfig(particles=40, layers=3)),
                       inputs=InputConfig(step=2))


@dataclass(frozen=True)
class DemoConfig:
    """The demo's session and tracking settings (sized to finish in a few minutes on 2 cores).

    motion, duration (s), cameras, width, height (pixels), fps (frames/s), seed, max_offset (s,
    how long before the scene a camera may start recording): the synthetic session. body: ``"human"`` (a MakeHuman person,
    the tracker given its pixels only) or ``"capsules"`` (the tracker's own body, its true masks,
    keypoints and model given to the tracker). person: the rendered MakeHuman person
    (:data:`vimocap.body.mesh.PERSON_NAMES`; always left out of the subject's shape space).
    modes: tracking modes, the first also the report's. track: the tracking configuration
    (``body="capsules"`` tracks with capsules whatever its shape). detect: the detector
    (``body="human"`` only)."""

    motion: str = "walk"
    duration: float = 4.0
    cameras: int = 4
    width: int = 640
    height: int = 360
    fps: float = 50.0
    seed: int = 0
    max_offset: float = 1.0
    body: str = "human"
    person: int = 1
    modes: tuple[str, ...] = ("hybrid", "video")
    track: TrackConfig = field(default_factory=_demo_track)
    detect: DetectConfig = field(default_factory=lambda: DetectConfig(detector="mediapipe"))

    def __post_init__(self) -> None:
        check_choice(self.body, "body", DEMO_BODIES)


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


def _demo_pipeline(config: DemoConfig) -> PipelineConfig:
    """The pipeline of ``config``: on the human body, the detector and the truth-inputs check,
    the rendered person left out of the subject's shape space; on capsules, the capsule shape."""
    from vimocap.body.mesh import PERSON_NAMES

    track = config.track
    if config.body == "human":
        exclude = tuple(dict.fromkeys((*track.shape_space_exclude, PERSON_NAMES[config.person])))
        track = dataclasses.replace(track, shape_space_exclude=exclude)
        return PipelineConfig(modes=config.modes, track=track, detect=config.detect, no_truth_inputs=True)
    track = dataclasses.replace(track, tracker=dataclasses.replace(track.tracker, shape="capsules"))
    return PipelineConfig(modes=config.modes, track=track, detect=None)


def _inputs_note(config: DemoConfig, pipeline: PipelineConfig) -> dict:
    """What reached the tracker, for the summary."""
    if config.body == "capsules":
        return {"honest": False, "text": "the tracker's own capsule body rendered; its true masks, keypoints and "
                                         "body model given to the tracker: figures on ground truth, not a result"}
    return {"honest": True, "excluded_from_shape_space": list(pipeline.track.shape_space_exclude),
            "text": "videos, calibration (the renderer's, exact), IMU files and the subject's height; masks and "
                    f"keypoints detected ({config.detect.detector}); the subject fitted with the rendered person "
                    "left out of the shape space; ground truth read by the evaluation only"}


def run_demo(out=None, config: DemoConfig = DemoConfig(), *, progress: bool = True) -> dict:
    """Run the demo into ``out`` (default: a new folder in the current one); returns the summary
    (also written to ``<out>/demo.json``). On the human body, DetectorUnavailable (naming the
    extra to install) before anything is written where MediaPipe is not installed."""
    from vimocap.synth import SynthConfig, synthesize

    pipeline = _demo_pipeline(config)
    if pipeline.detect is not None and pipeline.detect.detector != "background":
        from vimocap.stages.detect import resolve_detector

        from vimocap.perception.mediapipe_pose import DetectorUnavailable

        try:
            resolve_detector(pipeline.detect.detector)  # a missing detector is said before any work
        except DetectorUnavailable as exc:
            raise DetectorUnavailable(f"{exc}; or run the self-rendered demo without a detector: vimocap demo "
                                      f"--body capsules (its figures rest on ground truth)") from None
    out = default_out_dir() if out is None else Path(out)
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"--out: {out} exists and is not empty; give a new folder")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    start_precompile((pipeline.track.tracker.shape,))  # beside synthesis and detection, on a fresh install
    session_dir = out / "session"
    synthesize(SynthConfig(motion=config.motion, duration=config.duration, cameras=config.cameras,
                           width=config.width, height=config.height, fps=config.fps, seed=config.seed,
                           max_offset=config.max_offset,
                           body=config.body, person=config.person), session_dir, progress=progress)
    if pipeline.no_truth_inputs:
        from vimocap.session.truth_inputs import check_no_truth_inputs

        check_no_truth_inputs(session_dir)  # before detection: no masks or keypoints named at all
    t_synth = time.perf_counter() - t0
    summary = process_session(session_dir, out, pipeline, progress=progress)
    summary["stages"] = {"synth": {"seconds": t_synth, "ran": True}, **summary["stages"]}
    summary["body"] = config.body
    summary["inputs"] = _inputs_note(config, pipeline)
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


def _scores(r: dict) -> tuple:
    """(MPJPE, PA-MPJPE) of a mode: against the rendered body's rig on the human body."""
    m = r.get("mesh")
    return (m["mpjpe_mm"], m["pa_mpjpe_mm"]) if m else (r["mpjpe_mm"], r["pa_mpjpe_mm"])


def format_summary(summary: dict) -> str:
    """The demo's summary table as text."""
    tc = summary["truth_checks"]
    inputs = summary.get("inputs", {})
    lines = [f"vimocap demo: {summary['name']} in {summary['seconds_total']:.0f} s",
             f"  inputs:      {inputs.get('text', 'n/a')}",
             f"  sync:        camera offsets within {_f(tc['camera_offset_error_ms_max'], '.3f')} ms of the truth, "
             f"IMU clock within {_f(tc['imu_offset_error_ms'], '.2f')} ms",
             f"  calibration: R_WI within {_f(tc.get('R_WI_error_deg'), '.2f')} deg of the truth"]
    cal = summary.get("calibration", {}).get("details", {})
    if cal:
        lines[-1] += f" (heading spread {_f(cal.get('heading_spread_deg'), '.2f')} deg)"
    lines.append(f"  {'mode':<8} {'frames':>6} {'fps':>6} {'valid. mean':>12} {'valid. median':>14} "
                 f"{'MPJPE':>9} {'PA-MPJPE':>9}")
    for mode, r in summary["results"].items():
        m, pa = _scores(r)
        lines.append(f"  {mode:<8} {r['frames']:>6} {_f(r['fps'], '.2f'):>6} {_f(r['validation_deg_mean']):>8} deg "
                     f"{_f(r['validation_deg_median']):>10} deg {_f(m):>6} mm {_f(pa):>6} mm")
    meshes = {mode: r["mesh"] for mode, r in summary["results"].items() if r.get("mesh")}
    if meshes:
        any_m = next(iter(meshes.values()))
        lines.append(f"  MPJPE over the {len(any_m['joints'])} joints shared with the rendered body's rig; the joint "
                     f"definitions alone set {_f(any_m.get('scaled_floor_mpjpe_mm'))} mm (the clip's skeleton, "
                     f"scaled to the person); with each joint's constant offset removed: "
                     + ", ".join(f"{mode} {_f(m['offset_free_mpjpe_mm'])} mm" for mode, m in meshes.items()))
        ious = {mode: r.get("silhouette_iou_mean") for mode, r in summary["results"].items()}
        lines.append("  silhouette IoU against the detector's masks: "
                     + ", ".join(f"{mode} {_f(v, '.3f')}" for mode, v in ious.items()))
    if "report" in summary:
        lines.append(f"  report: {summary['report']}")
    lines.append("  stages: " + ", ".join(f"{k} {v['seconds']:.0f} s" for k, v in summary["stages"].items() if v["ran"]))
    return "\n".join(lines)
