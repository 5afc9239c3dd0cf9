"""Tracking a whole session into a RESULT folder, with checkpoints (``vimocap track``).

:func:`track_session` reads the session (:mod:`vimocap.session.inputs`), fits the
subject's size and shape to its keypoints where the session names no body model
(:mod:`vimocap.tracking.subject`), finds the first pose (that fit, or a coarse search,
:mod:`vimocap.tracking.start`), tracks every frame and writes the RESULT
(:mod:`vimocap.results.format`). Every ``checkpoint_every`` frames it saves the frames so
far with ``complete = false`` and the random generator's state; a later call with the same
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

import dataclasses
import hashlib
import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vimocap._files import folder_lock, to_plain
from vimocap._validate import check_int
from vimocap.body.fk import joint_positions
from vimocap.geometry.euler import rot_z
from vimocap.manifold.split import split_for_sensors
from vimocap.results.build import build_result
from vimocap.results.format import (RESULT_FILE, TrackingResult, check_result_folder, load_result, save_result,
                                    session_reference)
from vimocap.results.smooth import average_poses
from vimocap.session.format import Session
from vimocap.session.io import load_session
from vimocap.session.inputs import InputConfig, SessionInputs, load_inputs
from vimocap.tracking.config import TrackerConfig, documented, from_table, to_table
from vimocap.tracking.start import initial_pose
from vimocap.tracking.subject import fit_subject, keypoint_pose
from vimocap.tracking.tracker import FrameInput, Tracker

log = logging.getLogger(__name__)

__all__ = ["TrackConfig", "FirstPoseConfig", "config_from_table", "track_session", "tracker_for", "INIT_METHODS",
           "SUBJECT_METHODS"]

#: First-pose methods of :class:`TrackConfig` and subject methods.
INIT_METHODS = ("auto", "search", "keypoints", "truth")
SUBJECT_METHODS = ("auto", "session", "keypoints")


@dataclass(frozen=True)
class FirstPoseConfig:
    """How the first frame's pose is found (and, with ``passes = 2``, the last frame's)."""

    method: str = documented("auto", "search (a coarse search of the images), keypoints (the least-squares fit to "
                                     "the triangulated keypoints), truth (a synthetic session's true pose) or auto "
                                     "(keypoints where the subject was fitted from them, else search)")
    refine: int = documented(4, "annealing passes on the first frame after the search")
    restarts: int = documented(2, "the search made this many times (independent random numbers), the best kept")

    def __post_init__(self) -> None:
        if self.method not in INIT_METHODS:
            raise ValueError(f"first_pose.method: expected one of {INIT_METHODS}, got {self.method!r}")
        check_int(self.refine, "first_pose.refine", 0)
        check_int(self.restarts, "first_pose.restarts", 1)


@dataclass(frozen=True)
class TrackConfig:
    """A session's tracking: the tracker's tree (:class:`~vimocap.tracking.config.TrackerConfig`)
    and the session-level options. Saved whole in every RESULT's ``[config]``; the same table given
    back (``vimocap track --config``) repeats the run bit for bit."""

    tracker: TrackerConfig = documented(doc="per-frame tracking", factory=TrackerConfig)
    inputs: InputConfig = documented(doc="how the session is read", factory=InputConfig)
    first_pose: FirstPoseConfig = documented(doc="the first pose", factory=FirstPoseConfig)
    subject: str = documented("auto", "the body model: session (its model file, else the default humanoid at "
                                      "[subject] height), keypoints (size, trunk and capsule radii fitted to the "
                                      "first frames) or auto (keypoints where the session names no model file and "
                                      "every camera has keypoints)")
    seed: int = documented(0, "random seed")
    checkpoint_every: int = documented(25, "frames between checkpoints (0: none)")
    passes: int = documented(1, "1: forward in time (the paper's filter); 2: offline, also backward from a search "
                                "of the last frame, each frame the mean of the two passes (twice the time)")

    def __post_init__(self) -> None:
        for name, cls in (("tracker", TrackerConfig), ("inputs", InputConfig), ("first_pose", FirstPoseConfig)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name}: expected a {cls.__name__}, got {type(getattr(self, name)).__name__}")
        check_int(self.seed, "seed", 0)
        check_int(self.checkpoint_every, "checkpoint_every", 0)
        if isinstance(self.passes, bool) or self.passes not in (1, 2):
            raise ValueError(f"passes: expected 1 (forward) or 2 (forward and backward), got {self.passes!r}")
        if self.subject not in SUBJECT_METHODS:
            raise ValueError(f"subject: expected one of {SUBJECT_METHODS}, got {self.subject!r}")

    @property
    def mode(self) -> str:
        return self.tracker.mode

    def with_mode(self, mode: str) -> TrackConfig:
        """The same configuration in another mode."""
        return dataclasses.replace(self, tracker=dataclasses.replace(self.tracker, mode=mode))

    def as_table(self) -> dict:
        """The whole tree as a TOML-ready table (what a RESULT records)."""
        return to_table(self)


def config_from_table(table: dict, base: TrackConfig | None = None) -> TrackConfig:
    """A :class:`TrackConfig` from a (partial) table, the rest from ``base`` (the defaults where
    None); ValueError naming the dotted path of an unknown key or a bad value."""
    return from_table(TrackConfig, table, base=base)


def tracker_for(inputs: SessionInputs, config: TrackConfig) -> Tracker:
    """The :class:`Tracker` of ``config`` for the session's cameras and tracking sensors."""
    split = None
    if config.mode in ("hybrid", "imu"):
        if inputs.R_IS is None or inputs.tracking.size == 0:
            raise ValueError(f"mode {config.mode!r}: the session has no tracking IMUs; use --mode video")
        split = split_for_sensors(inputs.model, inputs.tracking_sensors())
    mapping = inputs.keypoint_mapping if config.tracker.energy.keypoints > 0 else None
    return Tracker(inputs.model, inputs.cameras, config.tracker, split=split, R_WI=inputs.R_WI,
                   keypoint_mapping=mapping)


def _subject_method(inputs: SessionInputs, config: TrackConfig) -> str:
    if config.subject != "auto":
        return config.subject
    usable = inputs.keypoint_mapping is not None and len(inputs.cameras) >= 2
    return "keypoints" if usable and inputs.session.subject.model is None else "session"


def _use_model(inputs: SessionInputs, model) -> None:
    """Put ``model`` into ``inputs`` (the keypoint mapping follows the model's proportions)."""
    from vimocap.vision.keypoints import keypoint_mapping

    inputs.model = model
    if inputs.keypoint_mapping is not None:
        inputs.keypoint_mapping = keypoint_mapping(inputs.keypoint_mapping.format, model, feet=False)


def _keypoint_pose(inputs: SessionInputs, obs, rng, x0=None) -> np.ndarray:
    """The model's least-squares pose to one frame's triangulated keypoints (init ``keypoints``)."""
    if inputs.keypoint_mapping is None or obs.keypoints is None:
        raise ValueError(f"init: 'keypoints' needs 2D keypoints in every camera of {inputs.session.folder}")
    try:
        return keypoint_pose(inputs, obs.keypoints, x0=x0, rng=rng)
    except ValueError as exc:
        raise ValueError(f"init: 'keypoints': {exc} in the frame; use init 'search'") from exc


def _true_first_pose(inputs: SessionInputs, i: int = 0) -> np.ndarray:
    s = inputs.session
    if s.ground_truth is None:
        raise ValueError(f"init: 'truth' needs a synthetic session with [ground_truth]; {s.folder} has none")
    with np.load(s.path(s.ground_truth.arrays), allow_pickle=False) as z:
        return np.array(z["poses_ref"][inputs.frame_index[i]], dtype=np.float64)


def _search_start(poses: list, frame: FrameInput, config: TrackConfig, joint_dofs) -> tuple[np.ndarray, FrameInput]:
    """Where a frame's search starts, from the estimates before it in this pass (``poses``,
    at least one): the last one, its root moved on by ``config.tracker.motion.velocity`` of its last step; and the
    frame with the constant-velocity prediction of the limbs."""
    centre = np.array(poses[-1], dtype=np.float64)
    if len(poses) >= 2:
        # constant-velocity prediction: a runner moves 10+ cm and bends a knee by 0.3 rad
        # per frame at 25 fps, beyond the per-frame spread of the search
        last, before = np.asarray(poses[-1]), np.asarray(poses[-2])
        if config.tracker.refine.limb_prediction:
            frame = dataclasses.replace(frame, predicted=2.0 * last - before)
        if config.tracker.motion.velocity > 0:
            step = last - before
            if not config.tracker.motion.velocity_joints:
                step[joint_dofs] = 0.0
            centre += config.tracker.motion.velocity * step
    return centre, frame


#: Frames read at a time by the backward pass (observations are read forward; each chunk is
#: read, then tracked last frame first).
_BACKWARD_CHUNK = 50


def _rng_state(rng: np.random.Generator) -> str:
    return json.dumps(rng.bit_generator.state)


def _restore_rng(state: str) -> np.random.Generator:
    d = json.loads(state)
    bg = getattr(np.random, d["bit_generator"])()
    bg.state = d
    return np.random.Generator(bg)


def _detect_where_needed(session_folder, config: TrackConfig, progress: bool) -> None:
    """``vimocap detect`` first for the cameras that have neither masks nor keypoints (with
    ``masks="auto"`` and the images in use): what a session of raw videos needs."""
    if config.mode == "imu" or config.inputs.masks != "auto":
        return
    from vimocap.stages.detect import cameras_to_detect, detect_session
    from vimocap.session.io import load_session

    todo = cameras_to_detect(load_session(session_folder, check_calibration=False))
    if todo:
        log.warning("camera(s) %s have neither masks nor keypoints: detecting them first (vimocap detect %s)",
                    ", ".join(todo), session_folder)
        detect_session(session_folder, cameras=todo, progress=progress)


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
    _detect_where_needed(session_folder, config, progress)
    # read again: a detection adds the cameras' masks and keypoints (not their sync or calibration)
    inputs = load_inputs(session_folder, config.inputs)
    t_subject = time.perf_counter()
    subject_method = _subject_method(inputs, config)
    subject_details: dict = {"method": "session"}
    first_pose = None
    if subject_method == "keypoints":
        if prev is not None:  # resuming: the subject the run started with
            _use_model(inputs, prev.model)
            subject_details = dict(prev.details.get("subject", {"method": "keypoints"}))
        else:
            try:
                # its own random stream: the tracking's is the same with or without it
                fit = fit_subject(inputs, rng=np.random.default_rng([config.seed, 1]))
            except ValueError as exc:
                if config.subject != "auto":
                    raise
                log.warning("%s; tracking with the session's model and the coarse search instead", exc)
                subject_method = "session"
                subject_details = {"method": "session", "keypoints_fit_failed": str(exc)}
            else:
                _use_model(inputs, fit.model)
                first_pose, subject_details = fit.pose, fit.details
    t_subject = time.perf_counter() - t_subject
    init_method = config.first_pose.method if config.first_pose.method != "auto" else ("keypoints" if subject_method == "keypoints"
                                                              else "search")
    tracker = tracker_for(inputs, config)
    tracked_names = [inputs.sensor_names[k] for k in inputs.tracking]
    T = inputs.frames
    start = 0
    poses, energies = [], []
    seconds = 0.0  # tracking time per frame; the first pose's search is counted apart
    init_seconds = 0.0
    init_timings: dict = {}
    if prev is not None:
        start = prev.frames
        if start > T or not np.array_equal(prev.arrays["frame_index"], inputs.frame_index[:start]):
            raise ValueError(f"{out}: its frames do not match the session's; pass --overwrite")
        poses = list(prev.poses)
        energies = list(prev.arrays["energies"])
        seconds = prev.seconds
        init_seconds = float(prev.details.get("init_seconds", 0.0))
        init_timings.update(prev.details.get("init_timings", {}))
        rng = _restore_rng(prev.details["rng_state"])
        for k, v in prev.timings.items():
            tracker.timings[k] = float(v)
        if prev.details.get("sensor_offsets_rad") is not None:
            tracker.sensor_offsets = np.array([prev.details["sensor_offsets_rad"][n] for n in tracked_names],
                                              dtype=np.float64).reshape(-1, 3)
        tracker.heading_offset = float(prev.details.get("heading_offset_rad", 0.0))
        log.info("%s: resuming after frame %d of %d", out, start, T)
    else:
        rng = np.random.default_rng(config.seed)

    def frame_input(i: int, obs) -> FrameInput:
        return FrameInput(obs, None if inputs.R_IS is None else inputs.R_IS[i, inputs.tracking])

    extra_details: dict = {}

    def offsets() -> dict:
        # the learnt sensor offsets (TrackerConfig.offset_rate): in the details, so that a resumed
        # run goes on from them
        o, out = tracker.sensor_offsets, {}
        if o is not None and config.tracker.imu.offset_rate > 0:
            out["sensor_offsets_rad"] = {n: [float(v) for v in o[k]] for k, n in enumerate(tracked_names)}
            out["sensor_offsets_deg"] = {n: float(np.rad2deg(np.linalg.norm(o[k]))) for k, n in enumerate(tracked_names)}
        if config.tracker.imu.heading_rate > 0:
            out["heading_offset_rad"] = float(tracker.heading_offset)
            out["heading_offset_deg"] = float(np.rad2deg(tracker.heading_offset))
        return out

    def result_R_WI() -> np.ndarray:
        # the heading the tracker learnt (TrackerConfig.heading_rate) is the best R_WI known: the
        # virtual sensors, and so the validation error, are in it
        return rot_z(tracker.heading_offset) @ inputs.R_WI if config.tracker.imu.heading_rate > 0 else inputs.R_WI

    def snapshot(complete: bool) -> TrackingResult:
        n = len(poses)
        return build_result(inputs.model, np.array(poses).reshape(n, -1), inputs.frame_times[:n],
                            inputs.frame_index[:n], session=session_reference(session_folder, out), mode=config.mode,
                            sensor_names=inputs.sensor_names, sensor_roles=inputs.sensor_roles,
                            segments=inputs.sensor_segments, R_BS=inputs.R_BS, R_WI=result_R_WI(),
                            energies=np.array(energies), complete=complete, seconds=seconds, config=table,
                            timings=dict(tracker.timings),
                            details={"rng_state": _rng_state(rng), "frames_total": T, "init_seconds": init_seconds,
                                     "init_timings": dict(init_timings),
                                     "particles_x_layers": f"{config.tracker.annealing.particles}x{config.tracker.annealing.layers}",
                                     "working_size": list(inputs.cameras[0].size), "init_method": init_method,
                                     "subject": subject_details, "session_state": state, **offsets(),
                                     **extra_details})

    joint_dofs = inputs.model.dof_is_rotation  # the velocity start moves the root translation only
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=T * config.passes, initial=start, desc=f"track ({config.mode})", unit="frame")
    done_now = 0
    try:
        for i, obs in enumerate(inputs.observations(start), start=start):
            t0 = time.perf_counter()
            frame = frame_input(i, obs)
            if i == 0:
                if init_method == "truth":
                    x = _true_first_pose(inputs)
                elif init_method == "keypoints":
                    x = first_pose if first_pose is not None else _keypoint_pose(inputs, obs, rng)
                else:
                    x = initial_pose(tracker, frame, rng, refine=config.first_pose.refine, restarts=config.first_pose.restarts)
                init_seconds = time.perf_counter() - t0 + t_subject
                # the split of the per-frame tracking starts here; the search's own is kept apart
                init_timings.update(tracker.timings)
                for k in tracker.timings:
                    tracker.timings[k] = 0.0
                t0 = time.perf_counter()
            centre, frame = (x, frame) if i == 0 else _search_start(poses, frame, config, joint_dofs)
            x, e = tracker.step(centre, frame, rng)
            seconds += time.perf_counter() - t0
            poses.append(x)
            energies.append(e)
            done_now += 1
            if bar is not None:
                bar.update(1)
            if config.checkpoint_every and len(poses) % config.checkpoint_every == 0 and len(poses) < T:
                save_result(snapshot(False), out)
            if stop_after is not None and done_now >= stop_after and (len(poses) < T or config.passes == 2):
                save_result(snapshot(False), out)
                log.info("%s: stopped after %d frames (checkpoint written)", out, len(poses))
                return load_result(out)
        if config.passes == 2 and T:
            # the forward pass is kept as a checkpoint: an interrupted backward pass is run again
            save_result(snapshot(False), out)
            forward = np.array(poses, dtype=np.float64).reshape(T, -1)
            back: list = []
            combined = np.empty_like(forward)
            comb_e = np.empty(T)
            picked = [0, 0, 0]  # frames taken as the mean, the forward pass, the backward pass
            for stop in range(T, 0, -_BACKWARD_CHUNK):
                first = max(0, stop - _BACKWARD_CHUNK)
                chunk = list(inputs.observations(first, stop))
                for i in range(stop - 1, first - 1, -1):
                    if stop_after is not None and done_now >= stop_after:
                        log.info("%s: stopped in the backward pass (the forward pass is checkpointed)", out)
                        return load_result(out)
                    obs = chunk[i - first]
                    t0 = time.perf_counter()
                    frame = frame_input(i, obs)
                    if not back:
                        # the backward pass starts from its own search of the last frame, so that
                        # it does not inherit the forward pass's errors there
                        before = dict(tracker.timings)
                        if init_method == "truth":
                            xb = _true_first_pose(inputs, i)
                        elif init_method == "keypoints":
                            xb = _keypoint_pose(inputs, obs, rng, x0=forward[i])
                        else:
                            xb = initial_pose(tracker, frame, rng, refine=config.first_pose.refine,
                                              restarts=config.first_pose.restarts)
                        backward_init = time.perf_counter() - t0
                        init_seconds += backward_init
                        for k, v in tracker.timings.items():
                            init_timings[k] = init_timings.get(k, 0.0) + v - before.get(k, 0.0)
                            tracker.timings[k] = before.get(k, 0.0)
                        t0 = time.perf_counter()
                        centre = xb
                    else:
                        centre, frame = _search_start(back, frame, config, joint_dofs)
                    xb, _ = tracker.step(centre, frame, rng)
                    back.append(xb)
                    mean = average_poses(inputs.model, forward[i:i + 1], xb[None])[0]
                    e3 = tracker.pose_energy(obs, np.stack([mean, forward[i], xb]))
                    # the mean, unless one pass alone fits the images better by the candidate margin
                    # (where a pass has lost a limb, the mean of the two is wrong in both)
                    k = 0 if e3[0] <= (1.0 + config.tracker.refine.candidate_margin) * min(e3[1], e3[2]) else 1 + int(e3[2] < e3[1])
                    combined[i] = (mean, forward[i], xb)[k]
                    comb_e[i] = float(e3[k])
                    picked[k] += 1
                    seconds += time.perf_counter() - t0
                    done_now += 1
                    if bar is not None:
                        bar.update(1)
            backward = np.array(back[::-1])
            gap = np.linalg.norm(joint_positions(inputs.model, forward) - joint_positions(inputs.model, backward),
                                 axis=-1).mean(axis=1)
            extra_details.update(passes=2, backward_init_seconds=backward_init,
                                 frames_mean_forward_backward=picked,
                                 pass_difference_mm={"mean": float(1e3 * gap.mean()), "max": float(1e3 * gap.max())})
            poses, energies = list(combined), list(comb_e)
    finally:
        if bar is not None:
            bar.close()
    result = snapshot(True)
    save_result(result, out)
    log.info("%s: tracked %d frames in %.1f s (%.2f fps; first pose %.1f s)", out, T, seconds, result.fps,
             init_seconds)
    return load_result(out)
