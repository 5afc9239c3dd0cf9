"""One session end to end: sync, detect, calibrate, track (one or more modes), evaluate.

:func:`process_session` is what ``vimocap demo`` and ``vimocap batch`` run per session. Each
stage is skipped when its output is already there (a ``[sync]`` / ``[calibration]`` section, the
cameras' masks, a complete RESULT), so a re-run resumes where an interrupted one stopped; a
RESULT left unfinished is resumed from its checkpoint.

Order: the audio sync first (the detector's cross-camera checks need the cameras' offsets), then
the detection of the cameras that name neither masks nor keypoints (``vimocap detect``), then the clap placed at the
subject's silhouettes and the cameras re-synchronised without the sound's propagation delay.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

from vimocap.precompile import CALIBRATION_GROUPS, start_precompile, wait_precompiled
from vimocap._validate import check_choice
from vimocap.results.format import RESULT_FILE, load_result, write_atomic_bytes
from vimocap.stages.calibrate import HEADING_DEFAULT, HEADING_METHODS, heading_by_keypoints
from vimocap.stages.detect import DetectConfig, cameras_to_detect, detect_session
from vimocap.stages.track import TrackConfig, track_session

log = logging.getLogger(__name__)

__all__ = ["PipelineConfig", "process_session", "SUMMARY_FILE"]

SUMMARY_FILE = "summary.json"


@dataclass(frozen=True)
class PipelineConfig:
    """modes: tracking modes to run, each into ``<out>/result-<mode>``. track: the tracking
    configuration (its ``mode`` is replaced per run). resync / recalibrate: redo those stages even
    when the session has them. calibrate: estimate R_WI (False: keep the session's / identity).
    source_from_video: place the clap at the subject (silhouettes) and re-synchronise without the
    sound's propagation delay (:mod:`vimocap.stages.source`). heading: how the calibration
    finds R_WI's heading (:data:`vimocap.stages.calibrate.HEADING_METHODS`: auto, keypoints
    or search). heading_pass: after that, refine ``R_WI``'s heading by one hybrid tracking
    pass at every second frame (:func:`vimocap.stages.calibrate.refine_heading_by_tracking`; only when the
    calibration stage runs and the session has tracking IMUs). detect: how person masks and
    keypoints are detected in the cameras that name neither
    (:func:`vimocap.stages.detect.detect_session`; the default detector is MediaPipe where
    installed, else background subtraction; None: no detection stage, the tracking stage then
    detects such cameras itself, after the calibration). no_truth_inputs: refuse, before tracking, a session that names any of
    its ground truth as an input (:func:`vimocap.session.truth_inputs.truth_inputs`; a benchmark's
    or the demo's guarantee that the tracker sees only what a user would have)."""

    modes: tuple[str, ...] = ("hybrid",)
    track: TrackConfig = field(default_factory=TrackConfig)
    resync: bool = False
    recalibrate: bool = False
    calibrate: bool = True
    source_from_video: bool = True
    heading: str = HEADING_DEFAULT
    heading_pass: bool = True
    detect: DetectConfig | None = field(default_factory=DetectConfig)
    no_truth_inputs: bool = False

    def __post_init__(self) -> None:
        from vimocap.tracking.tracker import MODES

        modes = tuple(self.modes)
        if not modes or any(m not in MODES for m in modes):
            raise ValueError(f"modes: expected one or more of {MODES}, got {self.modes!r}")
        object.__setattr__(self, "modes", modes)
        check_choice(self.heading, "heading", HEADING_METHODS)
        if self.detect is not None and not isinstance(self.detect, DetectConfig):
            raise ValueError(f"detect: expected a DetectConfig or None, got {type(self.detect).__name__}")


def process_session(session_folder, out, config: PipelineConfig = PipelineConfig(), *,
                    progress: bool = False) -> dict:
    """Run the stages on one session; returns (and writes to ``<out>/summary.json``) a summary:
    per stage its seconds and results, per mode the evaluation without the per-frame series."""
    from vimocap.stages.calibrate import calibrate_session
    from vimocap.evaluate.result_eval import evaluate_result, write_evaluation
    from vimocap.session.io import load_session
    from vimocap.stages.sync import sync_session

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    session = load_session(session_folder)
    shapes = (config.track.tracker.shape,)
    start_precompile(shapes)  # compiles beside sync and detection on a fresh install; else nothing
    summary: dict = {"session": str(Path(session_folder).resolve()), "name": session.name, "stages": {}}
    t0 = time.perf_counter()
    run_sync = session.sync is None or config.resync
    sync = session.sync if session.sync is not None and not config.resync else sync_session(session_folder)
    summary["stages"]["sync"] = {"seconds": time.perf_counter() - t0, "ran": run_sync}
    if config.detect is not None:
        undetected = cameras_to_detect(session)
        td = time.perf_counter()
        summary["stages"]["detect"] = {"seconds": 0.0, "ran": bool(undetected)}
        if undetected:
            log.info("detecting %s (no masks or keypoints)", ", ".join(undetected))
            rep = detect_session(session_folder, config.detect, cameras=undetected, progress=progress)
            summary["detection"] = {"detector": rep.detector, "version": rep.version, "cameras": undetected}
            summary["stages"]["detect"]["seconds"] = time.perf_counter() - td
    if run_sync and config.source_from_video:
        from vimocap.stages.source import sound_source_from_video

        ts = time.perf_counter()
        # the first pass paired the frames; the second removes the propagation delay
        source = sound_source_from_video(session_folder)
        sync = sync_session(session_folder, source_position=source)
        summary["sound_source_W"] = source.tolist()
        summary["stages"]["sync"]["seconds"] += time.perf_counter() - ts
    summary["sync"] = {"reference": sync.reference, "camera_offsets": dict(sync.camera_offsets),
                       "imu_offset": sync.imu_offset}
    if config.no_truth_inputs:
        from vimocap.session.truth_inputs import check_no_truth_inputs

        check_no_truth_inputs(session_folder, detected=True)
    t1 = time.perf_counter()
    session = load_session(session_folder)
    cal = session.calibration
    if config.calibrate and (cal is None or cal.R_WI is None or config.recalibrate):
        if not heading_by_keypoints(session, config.heading):
            # the heading search starts while the tracker's own kernels still compile; the
            # keypoints' heading needs none of them
            wait_precompiled(shapes, groups=CALIBRATION_GROUPS, progress=progress)
        cal = calibrate_session(session_folder, heading=config.heading)
        if config.heading_pass and any(e.role == "tracking" for e in session.imus):
            from vimocap.stages.calibrate import refine_heading_by_tracking

            wait_precompiled(shapes, progress=progress)
            cal = refine_heading_by_tracking(session_folder, config.track)
        summary["stages"]["calibrate"] = {"seconds": time.perf_counter() - t1, "ran": True}
    else:
        summary["stages"]["calibrate"] = {"seconds": 0.0, "ran": False}
    if cal is not None:
        summary["calibration"] = {"method": cal.method, "details": dict(cal.details)}
    summary["results"] = {}
    wait_precompiled(shapes, progress=progress)  # at once where the calibration waited already
    for mode in config.modes:
        t2 = time.perf_counter()
        rdir = out / f"result-{mode}"
        tc = config.track.with_mode(mode)
        track_session(session_folder, rdir, tc, progress=progress)
        ev = evaluate_result(rdir)
        write_evaluation(rdir, ev)
        summary["results"][mode] = {k: v for k, v in ev.items() if k != "per_frame"}
        summary["results"][mode]["folder"] = str(rdir)
        summary["stages"][f"track-{mode}"] = {"seconds": time.perf_counter() - t2, "ran": True}
    summary["seconds"] = time.perf_counter() - t0
    write_atomic_bytes(out / SUMMARY_FILE, json.dumps(summary, indent=1).encode("utf-8"))
    return summary


def finished(out, modes) -> bool:
    """Whether ``out`` holds a summary and a complete RESULT for every mode."""
    out = Path(out)
    if not (out / SUMMARY_FILE).is_file():
        return False
    for m in modes:
        r = out / f"result-{m}"
        if not (r / RESULT_FILE).is_file() or not load_result(r).complete:
            return False
    return True
