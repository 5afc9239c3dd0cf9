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
from vimocap.body.fk import joint_positions
from vimocap.geometry.euler import rot_z
from vimocap.manifold.split import split_for_sensors
from vimocap.results.build import build_result
from vimocap.results.format import (RESULT_FILE, TrackingResult, check_result_folder, load_result, save_result,
                                    session_reference)
from vimocap.results.smooth import average_poses
from vimocap.session.format import Session
from vimocap.session.io import load_session
from vimocap.tracking.annealing import AnnealingConfig
from vimocap.session.inputs import InputConfig, SessionInputs, load_inputs
from vimocap.tracking.start import initial_pose
from vimocap.tracking.subject import fit_subject, keypoint_pose
from vimocap.tracking.tracker import MODES, FrameInput, Tracker, TrackerConfig
from vimocap.vision.energy import EnergyWeights

log = logging.getLogger(__name__)

__all__ = ["TrackConfig", "track_session", "tracker_for", "INIT_METHODS", "SUBJECT_METHODS"]

#: First-pose methods of :class:`TrackConfig` and subject methods.
INIT_METHODS = ("auto", "search", "keypoints", "truth")
SUBJECT_METHODS = ("auto", "session", "keypoints")


#: Centres of the twist prior (degrees about the bone, :func:`vimocap.tracking.twist_moves.twist_angles`):
#: a relaxed arm hangs internally rotated, the elbow bending towards the body rather than
#: straight forward; about 25 degrees (in the six DeepMimic clips the median twist of the
#: shoulders is +23..+51 (left) and -6..-64 (right) degrees). Joints not named: 0.
RELAXED_ARM_TWIST_DEG = {"l_shoulder": 25.0, "r_shoulder": -25.0}

#: Per-frame spreads of the twist motion prior (degrees a frame, :class:`TrackConfig`): the chest's
#: turn about the vertical, which a sphere-chested model shows only through where it puts the
#: shoulders; the shoulders' turn about the upper arm, unseen while the elbow is straight.
TWIST_MOTION_STD_DEG = {"chest": 2.6, "neck": 5.7, "l_shoulder": 5.7, "r_shoulder": 5.7}


@dataclass(frozen=True)
class TrackConfig:
    """mode: hybrid | video | imu. particles x layers: the annealing budget per frame.
    inputs: the session reading options. seed: random seed. checkpoint_every: frames between
    checkpoints (0: none). init: "search" (the coarse search of :mod:`vimocap.tracking.start`),
    "keypoints" (the least-squares fit to the first frame's triangulated keypoints), "truth" (a
    synthetic session's true first pose: a known first pose) or "auto" (keypoints where the
    subject was fitted from them, else search). subject: "session" (the session's model: its
    file, else the default humanoid at ``[subject] height``), "keypoints" (size, trunk and
    capsule radii fitted to the first frames' keypoints and masks,
    :func:`vimocap.tracking.subject.fit_subject`) or "auto" (keypoints where the session names no
    model file and every camera has keypoints, else session). init_refine: annealing
    passes on the first frame after the search; init_restarts: the search made this many
    times (independent random numbers), the lowest image energy kept. keypoints, keypoint_tau: weight of the 2D
    keypoint term (0: silhouettes only; used where every camera has keypoints) and its robust
    scale in working pixels. velocity: each frame's search starts from the last pose with its root
    moved on by this fraction of its last step (0: a random walk); velocity_joints: the joint
    angles too, not only the root position. refine_particles x refine_layers: the per-limb refinement
    after each frame's annealing (root translation, chest, then each limb alone; 0: off) and the
    uniform limb search of the first frame; twist_centres_deg: the twist prior's centres
    ({joint name: degrees}, :data:`RELAXED_ARM_TWIST_DEG`); twist_motion_weight,
    twist_motion_std_deg: the twist motion prior's weight and per-frame spreads ({joint name:
    degrees}, :data:`TWIST_MOTION_STD_DEG`; :mod:`vimocap.tracking.tracker`); twist_candidates,
    global_candidates, candidate_margin:
    the jumps tried before a limb's refinement (turns about its bone, draws within its limits),
    taken where they lower the energy by that fraction (:meth:`~vimocap.tracking.Tracker._best_start`);
    refine_hold_children: the limbs keep their directions while the chest is refined;
    limb_prediction: each limb's refinement also tries the limb at the angles of a
    constant-velocity prediction from the last two frames (:class:`~vimocap.tracking.FrameInput`).
    passes: 1 (forward in time, the paper's filter) or 2 (offline: then backward from a first-pose
    search of the last frame, each frame's estimate the mean of the two passes, or the better pass
    alone where it fits the images better than the mean by ``candidate_margin``; twice the time).
    The other fields go to :class:`~vimocap.tracking.TrackerConfig`."""

    mode: str = "hybrid"
    particles: int = 150
    layers: int = 6
    inputs: InputConfig = field(default_factory=InputConfig)
    seed: int = 0
    checkpoint_every: int = 25
    init_refine: int = 4
    init_restarts: int = 2
    init: str = "auto"
    subject: str = "auto"
    orientation_sigma_deg: float = 2.5
    silhouette: float = 1.0
    chamfer: float = 0.3
    prior_weight: float = 0.0
    neutral_weight: float = 0.02
    neutral_std: float = 1.0
    twist_motion_weight: float = 0.02
    twist_motion_std_deg: dict = field(default_factory=lambda: dict(TWIST_MOTION_STD_DEG))
    twist_centres_deg: dict = field(default_factory=lambda: dict(RELAXED_ARM_TWIST_DEG))
    keypoints: float = 0.0
    keypoint_tau: float = 3.0
    velocity: float = 0.5
    velocity_joints: bool = True
    refine_particles: int = 60
    refine_layers: int = 4
    twist_candidates: int = 12
    global_candidates: int = 0
    candidate_margin: float = 0.05
    refine_hold_children: bool = False
    limb_prediction: bool = True
    passes: int = 1
    offset_rate: float = 0.1
    heading_rate: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode: expected one of {MODES}, got {self.mode!r}")
        if isinstance(self.init_restarts, bool) or not isinstance(self.init_restarts, int) or self.init_restarts < 1:
            raise ValueError(f"init_restarts: expected a positive integer, got {self.init_restarts!r}")
        for f in ("particles", "layers", "seed", "checkpoint_every", "init_refine", "refine_particles",
                  "refine_layers", "twist_candidates", "global_candidates"):
            v = getattr(self, f)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"{f}: expected a non-negative integer, got {v!r}")
        if not isinstance(self.twist_centres_deg, dict) or not all(
                isinstance(k, str) and isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
                for k, v in self.twist_centres_deg.items()):
            raise ValueError(f"twist_centres_deg: expected {{joint name: degrees}}, got {self.twist_centres_deg!r}")
        steps = self.twist_motion_std_deg
        if not isinstance(steps, dict) or not all(
                isinstance(k, str) and isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
                and v > 0 for k, v in steps.items()):
            raise ValueError(f"twist_motion_std_deg: expected {{joint name: degrees > 0}}, got {steps!r}")
        for f in ("refine_hold_children", "limb_prediction"):
            if not isinstance(getattr(self, f), bool):
                raise ValueError(f"{f}: expected True or False, got {getattr(self, f)!r}")
        if isinstance(self.passes, bool) or self.passes not in (1, 2):
            raise ValueError(f"passes: expected 1 (forward) or 2 (forward and backward), got {self.passes!r}")
        if self.init not in INIT_METHODS:
            raise ValueError(f"init: expected one of {INIT_METHODS}, got {self.init!r}")
        if self.subject not in SUBJECT_METHODS:
            raise ValueError(f"subject: expected one of {SUBJECT_METHODS}, got {self.subject!r}")
        if not isinstance(self.inputs, InputConfig):
            raise ValueError(f"inputs: expected an InputConfig, got {type(self.inputs).__name__}")
        self.tracker_config()  # validates the rest

    def tracker_config(self) -> TrackerConfig:
        return TrackerConfig(mode=self.mode, annealing=AnnealingConfig(particles=self.particles, layers=self.layers),
                             weights=EnergyWeights(silhouette=self.silhouette, chamfer=self.chamfer,
                                                   keypoints=self.keypoints, keypoint_tau=self.keypoint_tau),
                             orientation_sigma_deg=self.orientation_sigma_deg, prior_weight=self.prior_weight,
                             neutral_weight=self.neutral_weight, neutral_std=self.neutral_std,
                             twist_motion_weight=self.twist_motion_weight,
                             twist_motion_std=tuple((k, float(np.deg2rad(v)))
                                                    for k, v in self.twist_motion_std_deg.items()),
                             twist_centres=tuple((k, float(np.deg2rad(v))) for k, v in self.twist_centres_deg.items()),
                             refine_particles=self.refine_particles, refine_layers=self.refine_layers,
                             twist_candidates=self.twist_candidates, global_candidates=self.global_candidates,
                             candidate_margin=self.candidate_margin,
                             refine_hold_children=self.refine_hold_children, offset_rate=self.offset_rate,
                             heading_rate=self.heading_rate)

    def as_table(self) -> dict:
        d = dataclasses.asdict(self)
        d["inputs"] = {k: v for k, v in d["inputs"].items() if v is not None}
        return d


def tracker_for(inputs: SessionInputs, config: TrackConfig) -> Tracker:
    """The :class:`Tracker` of ``config`` for the session's cameras and tracking sensors."""
    split = None
    if config.mode in ("hybrid", "imu"):
        if inputs.R_IS is None or inputs.tracking.size == 0:
            raise ValueError(f"mode {config.mode!r}: the session has no tracking IMUs; use --mode video")
        split = split_for_sensors(inputs.model, inputs.tracking_sensors())
    mapping = inputs.keypoint_mapping if config.keypoints > 0 else None
    return Tracker(inputs.model, inputs.cameras, config.tracker_config(), split=split, R_WI=inputs.R_WI,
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
    at least one): the last one, its root moved on by ``config.velocity`` of its last step; and the
    frame with the constant-velocity prediction of the limbs."""
    centre = np.array(poses[-1], dtype=np.float64)
    if len(poses) >= 2:
        # constant-velocity prediction: a runner moves 10+ cm and bends a knee by 0.3 rad
        # per frame at 25 fps, beyond the per-frame spread of the search
        last, before = np.asarray(poses[-1]), np.asarray(poses[-2])
        if config.limb_prediction:
            frame = dataclasses.replace(frame, predicted=2.0 * last - before)
        if config.velocity > 0:
            step = last - before
            if not config.velocity_joints:
                step[joint_dofs] = 0.0
            centre += config.velocity * step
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
    init_method = config.init if config.init != "auto" else ("keypoints" if subject_method == "keypoints"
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
        o = tracker.sensor_offsets
        out: dict = {}
        if o is not None and config.offset_rate > 0:
            out["sensor_offsets_rad"] = {n: [float(v) for v in o[k]] for k, n in enumerate(tracked_names)}
            out["sensor_offsets_deg"] = {n: float(np.rad2deg(np.linalg.norm(o[k]))) for k, n in enumerate(tracked_names)}
        if config.heading_rate > 0:
            out["heading_offset_rad"] = float(tracker.heading_offset)
            out["heading_offset_deg"] = float(np.rad2deg(tracker.heading_offset))
        return out

    def result_R_WI() -> np.ndarray:
        # the heading the tracker learnt (TrackerConfig.heading_rate) is the best R_WI known: the
        # virtual sensors, and so the validation error, are in it
        return rot_z(tracker.heading_offset) @ inputs.R_WI if config.heading_rate > 0 else inputs.R_WI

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
                                     "particles_x_layers": f"{config.particles}x{config.layers}",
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
                    x = initial_pose(tracker, frame, rng, refine=config.init_refine, restarts=config.init_restarts)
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
                            xb = initial_pose(tracker, frame, rng, refine=config.init_refine,
                                              restarts=config.init_restarts)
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
                    which = 0 if e3[0] <= (1.0 + config.candidate_margin) * min(e3[1], e3[2]) else 1 + int(e3[2] < e3[1])
                    combined[i] = (mean, forward[i], xb)[which]
                    comb_e[i] = float(e3[which])
                    picked[which] += 1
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
