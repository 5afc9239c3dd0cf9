"""Tracking a whole session into a RESULT folder, with checkpoints (``vimocap track``).

:func:`track_session` makes the session ready to track (:func:`vimocap.stages.passes.prepare_tracking`:
the inputs, the subject fitted to its keypoints where the session names no body model, the
tracker), tracks every frame (:func:`vimocap.stages.passes.track_pass`) and writes the RESULT
(:mod:`vimocap.results.format`). Every ``checkpoint_every`` frames it saves the frames so far with
``complete = false``, the random generator's state and the tracker's
(:class:`~vimocap.tracking.tracker.TrackerState`: learnt offsets and heading); a later call with the same
configuration resumes after the last saved frame, and the finished result equals an uninterrupted
run's (same poses, bit for bit). A different configuration on an unfinished RESULT is an error
(``overwrite=True`` starts afresh).

With ``passes = 2`` (offline) a backward pass follows: a coarse search of the last frame, then
every frame from the last to the first (the observations read forward in chunks of
``_BACKWARD_CHUNK`` frames, each chunk tracked last frame first); each frame's estimate is the
mean of the two passes (:func:`vimocap.results.smooth.average_poses`: along what the images do
not show, such as a straight arm's turn about itself, the two passes' errors are independent and
their mean halves the variance), or the pass that fits the images better than the mean by
``candidate_margin`` where the two disagree (a pass that lost a limb). The forward pass is saved
as the checkpoint before the backward one starts; an interrupted backward pass is run again from
its start, and the result again equals an uninterrupted run's.
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path

import numpy as np

from vimocap._files import folder_lock, to_plain
from vimocap.body.fk import joint_positions
from vimocap.geometry.euler import rot_z
from vimocap.results.build import build_result
from vimocap.results.format import (RESULT_FILE, TrackingResult, check_result_folder, load_result, save_result,
                                    session_reference)
from vimocap.results.smooth import average_poses
from vimocap.session.format import Session
from vimocap.session.io import load_session
from vimocap.stages.passes import PassClock, prepare_tracking, restore_rng, rng_state, track_pass
from vimocap.stages.track_config import INIT_METHODS, SUBJECT_METHODS, FirstPoseConfig, TrackConfig, config_from_table
from vimocap.tracking.tracker import TrackerState

log = logging.getLogger(__name__)

__all__ = ["TrackConfig", "FirstPoseConfig", "config_from_table", "track_session", "tracker_state_from",
           "tracker_state_details", "INIT_METHODS", "SUBJECT_METHODS"]

#: Frames read at a time by the backward pass (observations are read forward; each chunk is
#: read, then tracked last frame first).
_BACKWARD_CHUNK = 50

def tracker_state_from(result: TrackingResult, sensor_names) -> TrackerState:
    """The tracker's state an unfinished RESULT checkpointed (its details and timings)."""
    d = result.details
    return TrackerState.from_table({"sensor_offsets_rad": d.get("sensor_offsets_rad"),
                                    "heading_offset_rad": d.get("heading_offset_rad", 0.0),
                                    "timings": dict(result.timings)}, sensor_names)


def tracker_state_details(state: TrackerState, sensor_names, imu) -> dict:
    """What a RESULT's details keep of the tracker's state: the learnt sensor offsets (with
    ``imu.offset_rate > 0``, also in degrees) and heading (with ``imu.heading_rate > 0``), so that a
    resumed run goes on from them."""
    table = state.to_table(sensor_names)
    out: dict = {}
    if state.sensor_offsets is not None and imu.offset_rate > 0:
        out["sensor_offsets_rad"] = table["sensor_offsets_rad"]
        out["sensor_offsets_deg"] = {n: float(np.rad2deg(np.linalg.norm(v))) for n, v in
                                     table["sensor_offsets_rad"].items()}
    if imu.heading_rate > 0:
        out["heading_offset_rad"] = table["heading_offset_rad"]
        out["heading_offset_deg"] = float(np.rad2deg(state.heading_offset))
    return out


def _digest(value) -> str:
    return hashlib.sha256(json.dumps(to_plain(value), sort_keys=True).encode("utf-8")).hexdigest()[:16]


def session_state(session: Session) -> dict:
    """What a RESULT's frames depend on in the session besides the tracking configuration: a digest
    of each field of its ``[sync]`` and ``[calibration]`` tables and of each camera calibration
    file's bytes ({"sync": {field: digest}, "calibration": {...}, "calibration_files": {path: digest}})."""
    from vimocap.session.io import session_to_dict

    d = session_to_dict(session)
    files = {c.calibration for c in session.cameras}
    if session.calibration is not None and session.calibration.cameras is not None:
        files.add(session.calibration.cameras)
    digests = {}
    for rel in sorted(files):
        p = session.path(rel)
        digests[rel] = hashlib.sha256(p.read_bytes()).hexdigest()[:16] if p.is_file() else "missing"
    return {"sync": {k: _digest(v) for k, v in d.get("sync", {}).items()},
            "calibration": {k: _digest(v) for k, v in d.get("calibration", {}).items()},
            "calibration_files": digests}


def _session_changes(before: dict, now: dict) -> list[str]:
    """The fields of :func:`session_state` that differ, as ``[sync] camera_offsets`` or
    ``calibration file calibration/cameras.toml``."""
    out = []
    for part in ("sync", "calibration", "calibration_files"):
        a, b = dict(before.get(part, {})), dict(now.get(part, {}))
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                out.append(f"calibration file {k}" if part == "calibration_files" else f"[{part}] {k}")
    return out


def track_session(session_folder, out, config: TrackConfig = TrackConfig(), *, progress: bool = False,
                  overwrite: bool = False, stop_after: int | None = None) -> TrackingResult:
    """Track a session into the RESULT folder ``out`` (module docstring). ``stop_after``: stop
    (with a checkpoint) after that many frames of this call, as an interruption would.

    ``out`` must be a new or empty folder or a RESULT folder (:func:`vimocap.results.format.check_result_folder`:
    never the session folder, never a folder of other files, even with ``overwrite``); the run
    holds ``out/.vimocap.lock`` (a second run into ``out`` is refused while the first is alive).
    Resuming, or finding the result complete, is refused where the configuration or the session's
    ``[sync]``, ``[calibration]`` or camera calibration files changed since the result was started."""
    out = check_result_folder(out, session_folder)
    if not isinstance(config, TrackConfig):
        raise ValueError(f"config: expected a TrackConfig, got {type(config).__name__}")
    with folder_lock(out, "vimocap track"):
        return _track_locked(session_folder, out, config, progress=progress, overwrite=overwrite,
                             stop_after=stop_after)


def _track_locked(session_folder, out: Path, config: TrackConfig, *, progress: bool, overwrite: bool,
                  stop_after: int | None) -> TrackingResult:
    table = config.as_table()
    session = load_session(session_folder)
    state = session_state(session)
    prev = None
    if (out / RESULT_FILE).is_file() and not overwrite:
        prev = load_result(out)
        same = dict(prev.config) == table
        kept = prev.details.get("session_state")
        changes = _session_changes(kept, state) if kept is not None else []
        if kept is None:
            log.warning("%s: the result does not record the session's sync and calibration it was tracked with "
                        "(an older RESULT); they are taken to be unchanged", out)
        if prev.complete:
            if same and not changes:
                log.info("%s: already complete (%d frames); nothing to do", out, prev.frames)
                return prev
            if not same:
                raise ValueError(f"{out}: holds a finished result of another configuration; choose another --out or "
                                 f"pass --overwrite")
            raise ValueError(f"{out}: holds a finished result tracked before the session changed "
                             f"({', '.join(changes)}); pass --overwrite to track it again, or choose another --out")
        if not same:
            raise ValueError(f"{out}: holds an unfinished result of another configuration ({prev.config}); pass "
                             f"--overwrite to start afresh")
        if changes:
            raise ValueError(f"{out}: holds an unfinished result started before the session changed "
                             f"({', '.join(changes)}): resuming would mix frames of both; pass --overwrite to start "
                             f"afresh")
    setup = prepare_tracking(session_folder, config, progress=progress, resume=prev)
    inputs, tracker = setup.inputs, setup.tracker
    tracked_names = setup.tracked_names
    T = inputs.frames
    poses: list = []
    energies: list = []
    clock = PassClock()
    if prev is not None:
        if prev.frames > T or not np.array_equal(prev.arrays["frame_index"], inputs.frame_index[:prev.frames]):
            raise ValueError(f"{out}: its frames do not match the session's; pass --overwrite")
        poses, energies = list(prev.poses), list(prev.arrays["energies"])
        clock = PassClock(prev.seconds, float(prev.details.get("init_seconds", 0.0)),
                          dict(prev.details.get("init_timings", {})))
        rng = restore_rng(prev.details["rng_state"])
        tracker.restore(tracker_state_from(prev, tracked_names))
        log.info("%s: resuming after frame %d of %d", out, prev.frames, T)
    else:
        rng = np.random.default_rng(config.seed)
        clock.init_seconds = setup.subject_seconds
    start = len(poses)
    extra_details: dict = {}

    def result_R_WI() -> np.ndarray:
        # the heading the tracker learnt (imu.heading_rate) is the best R_WI known: the virtual
        # sensors, and so the validation error, are in it
        return rot_z(tracker.heading_offset) @ inputs.R_WI if config.tracker.imu.heading_rate > 0 else inputs.R_WI

    def snapshot(complete: bool) -> TrackingResult:
        n = len(poses)
        return build_result(inputs.model, np.array(poses).reshape(n, -1), inputs.frame_times[:n],
                            inputs.frame_index[:n], session=session_reference(session_folder, out), mode=config.mode,
                            sensor_names=inputs.sensor_names, sensor_roles=inputs.sensor_roles,
                            segments=inputs.sensor_segments, R_BS=inputs.R_BS, R_WI=result_R_WI(),
                            energies=np.array(energies), complete=complete, seconds=clock.seconds, config=table,
                            timings=dict(tracker.timings),
                            details={"rng_state": rng_state(rng), "frames_total": T, "init_seconds": clock.init_seconds,
                                     "init_timings": dict(clock.init_timings),
                                     "particles_x_layers": f"{config.tracker.annealing.particles}x"
                                                           f"{config.tracker.annealing.layers}",
                                     "working_size": list(inputs.cameras[0].size), "init_method": setup.init_method,
                                     "subject": setup.subject, "session_state": state,
                                     **tracker_state_details(tracker.state(), tracked_names, config.tracker.imu),
                                     **extra_details})

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=T * config.passes, initial=start, desc=f"track ({config.mode})", unit="frame")
    done_now = 0
    try:
        def forward_step(i, obs, x, e) -> bool:
            nonlocal done_now
            done_now += 1
            if bar is not None:
                bar.update(1)
            if config.checkpoint_every and len(poses) % config.checkpoint_every == 0 and len(poses) < T:
                save_result(snapshot(False), out)
            return stop_after is not None and done_now >= stop_after and (len(poses) < T or config.passes == 2)

        if not track_pass(setup, enumerate(inputs.observations(start), start=start), rng, poses, energies, clock,
                          on_frame=forward_step):
            save_result(snapshot(False), out)
            log.info("%s: stopped after %d frames (checkpoint written)", out, len(poses))
            return load_result(out)
        if config.passes == 2 and T:
            # the forward pass is kept as a checkpoint: an interrupted backward pass is run again
            save_result(snapshot(False), out)
            forward = np.array(poses, dtype=np.float64).reshape(T, -1)
            back: list = []
            back_e: list = []
            combined = np.empty_like(forward)
            comb_e = np.empty(T)
            picked = [0, 0, 0]  # frames taken as the mean, the forward pass, the backward pass
            margin = config.tracker.refine.candidate_margin

            def backward_frames():
                for stop in range(T, 0, -_BACKWARD_CHUNK):
                    first = max(0, stop - _BACKWARD_CHUNK)
                    chunk = list(inputs.observations(first, stop))
                    for i in range(stop - 1, first - 1, -1):
                        yield i, chunk[i - first]

            def backward_step(i, obs, xb, e) -> bool:
                nonlocal done_now
                mean = average_poses(inputs.model, forward[i:i + 1], xb[None])[0]
                e3 = tracker.pose_energy(obs, np.stack([mean, forward[i], xb]))
                # the mean, unless one pass alone fits the images better by the candidate margin
                # (where a pass has lost a limb, the mean of the two is wrong in both)
                k = 0 if e3[0] <= (1.0 + margin) * min(e3[1], e3[2]) else 1 + int(e3[2] < e3[1])
                combined[i] = (mean, forward[i], xb)[k]
                comb_e[i] = float(e3[k])
                picked[k] += 1
                done_now += 1
                if bar is not None:
                    bar.update(1)
                return stop_after is not None and done_now >= stop_after and i > 0

            before_init = clock.init_seconds
            # the backward pass starts from its own search of the last frame, so that it does not
            # inherit the forward pass's errors there
            if not track_pass(setup, backward_frames(), rng, back, back_e, clock, first_x0=lambda i: forward[i],
                              on_frame=backward_step):
                log.info("%s: stopped in the backward pass (the forward pass is checkpointed)", out)
                return load_result(out)
            backward = np.array(back[::-1])
            gap = np.linalg.norm(joint_positions(inputs.model, forward) - joint_positions(inputs.model, backward),
                                 axis=-1).mean(axis=1)
            extra_details.update(passes=2, backward_init_seconds=clock.init_seconds - before_init,
                                 frames_mean_forward_backward=picked,
                                 pass_difference_mm={"mean": float(1e3 * gap.mean()), "max": float(1e3 * gap.max())})
            poses[:], energies[:] = list(combined), list(comb_e)
    finally:
        if bar is not None:
            bar.close()
    result = snapshot(True)
    save_result(result, out)
    log.info("%s: tracked %d frames in %.1f s (%.2f fps; first pose %.1f s)", out, T, clock.seconds, result.fps,
             clock.init_seconds)
    return load_result(out)
