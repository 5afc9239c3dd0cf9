"""A session made ready to track, and the pass over its frames that every tracking run shares:
the forward and backward passes of ``vimocap track`` (:mod:`vimocap.stages.track`) and the
heading pass of ``vimocap calibrate`` (:func:`vimocap.stages.calibrate.estimate_heading_by_tracking`).

:func:`prepare_tracking` reads the session (:mod:`vimocap.session.inputs`; detecting masks and
keypoints first where a camera has neither), fits the subject where the configuration asks
(:mod:`vimocap.tracking.subject`) and builds the :class:`~vimocap.tracking.tracker.Tracker`;
:func:`track_pass` tracks frames in the order given, each frame's search started from the pass's
last estimates (:func:`search_start`), the pass's first frame from its first pose
(:meth:`TrackingSetup.first_pose`).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from vimocap.manifold.split import split_for_sensors
from vimocap.session.inputs import SessionInputs, load_inputs
from vimocap.stages.track_config import TrackConfig
from vimocap.tracking.start import initial_pose, settle
from vimocap.tracking.subject import fit_subject, keypoint_pose
from vimocap.tracking.tracker import FrameInput, Tracker
from vimocap.vision.energy import FrameObservation

log = logging.getLogger(__name__)

__all__ = ["TrackingSetup", "PassClock", "prepare_tracking", "track_pass", "tracker_for", "search_start",
           "fit_configured_subject",
           "rng_state", "restore_rng"]


def tracker_for(inputs: SessionInputs, config: TrackConfig) -> Tracker:
    """The :class:`Tracker` of ``config`` for the session's cameras and tracking sensors."""
    split = None
    if config.mode in ("hybrid", "imu"):
        if inputs.R_IS is None or inputs.tracking.size == 0:
            raise ValueError(f"mode {config.mode!r}: the session has no tracking IMUs; use --mode video")
        split = split_for_sensors(inputs.model, inputs.tracking_sensors())
    # the keypoints serve the keypoint term and the chain jumps' check (refine.chain_keypoint_px)
    uses = config.tracker.energy.keypoints > 0 or config.tracker.refine.chain_keypoint_px > 0
    mapping = inputs.keypoint_mapping if uses else None
    return Tracker(inputs.model, inputs.cameras, config.tracker, split=split, R_WI=inputs.R_WI,
                   keypoint_mapping=mapping)


def _subject_method(inputs: SessionInputs, config: TrackConfig) -> str:
    if config.subject != "auto":
        return config.subject
    return "keypoints" if has_keypoints(inputs) and inputs.session.subject.model is None else "session"


def has_keypoints(inputs: SessionInputs) -> bool:
    """Every camera of the session has 2D keypoints, and there are two cameras or more."""
    return inputs.keypoint_mapping is not None and len(inputs.cameras) >= 2


def fit_configured_subject(inputs: SessionInputs, config: TrackConfig):
    """The subject fit (:func:`vimocap.tracking.subject.fit_subject`) a track with ``config``
    makes: its shape, shape space and its own random stream (``[seed, 1]``: the tracking's is the
    same with or without the fit); ``vimocap subject`` makes the same one."""
    return fit_subject(inputs, shape=config.tracker.shape, rng=np.random.default_rng([config.seed, 1]),
                       shape_space_exclude=config.shape_space_exclude)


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


def search_start(poses: list, frame: FrameInput, config: TrackConfig, joint_dofs) -> tuple[np.ndarray, FrameInput]:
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


def rng_state(rng: np.random.Generator) -> str:
    return json.dumps(rng.bit_generator.state)


def restore_rng(state: str) -> np.random.Generator:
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


@dataclass
class TrackingSetup:
    """A session ready to track. inputs: the session's tracker inputs (the model the subject fit
    gave, where it ran); tracker: the configured tracker; init_method: how a pass's first pose is
    found (search, keypoints or truth); subject: what the subject fit did (the RESULT's
    ``details.subject``); fitted_pose: the fit's pose of frame 0 (or None); subject_seconds: its
    time."""

    inputs: SessionInputs
    tracker: Tracker
    config: TrackConfig
    init_method: str
    subject: dict
    fitted_pose: np.ndarray | None = None
    subject_seconds: float = 0.0

    @property
    def tracked_names(self) -> list[str]:
        return [self.inputs.sensor_names[k] for k in self.inputs.tracking]

    def frame_input(self, i: int, obs: FrameObservation) -> FrameInput:
        """Frame ``i``'s tracker input: its observation and the tracking sensors' orientations."""
        R_IS = self.inputs.R_IS
        return FrameInput(obs, None if R_IS is None else R_IS[i, self.inputs.tracking])

    def first_pose(self, i: int, obs: FrameObservation, frame: FrameInput, rng, x0=None) -> np.ndarray:
        """A pass's first pose at frame ``i`` (the first frame forward, the last backward): the
        synthetic truth, the keypoint fit (the subject fit's own pose at frame 0 of the forward
        pass; ``x0``: where the fit starts, the forward estimate for the backward pass) settled by
        ``first_pose.refine`` tracker steps (:func:`~vimocap.tracking.start.settle`), or the coarse
        search. With ``first_pose.method = "auto"``, a frame whose keypoints cannot be fitted goes
        to the search, and ``init_method`` becomes ``search``."""
        cfg = self.config.first_pose
        if self.init_method == "truth":
            return _true_first_pose(self.inputs, i)
        if self.init_method == "keypoints":
            if x0 is None and i == 0 and self.fitted_pose is not None:
                x = self.fitted_pose
            else:
                try:
                    x = _keypoint_pose(self.inputs, obs, rng, x0=x0)
                except ValueError as exc:
                    if cfg.method != "auto":
                        raise
                    # auto: the search, here and for the other pass's first pose (the RESULT says so)
                    log.warning("%s; the first pose by the coarse search instead", exc)
                    self.init_method = "search"
                    return initial_pose(self.tracker, frame, rng, refine=cfg.refine, restarts=cfg.restarts)
            # the fit knows only the keypoints: a few steps bring in the silhouettes (and the IMUs)
            return settle(self.tracker, frame, x, rng, cfg.refine)[0] if cfg.refine > 0 else x
        return initial_pose(self.tracker, frame, rng, refine=cfg.refine, restarts=cfg.restarts)


def prepare_tracking(session_folder, config: TrackConfig, *, progress: bool = False, resume=None) -> TrackingSetup:
    """The session ready to track with ``config`` (module docstring). ``resume``: the unfinished
    RESULT being resumed (its subject is reused rather than fitted again)."""
    _detect_where_needed(session_folder, config, progress)
    # read after the detection: it adds the cameras' masks and keypoints (not their sync or calibration)
    inputs = load_inputs(session_folder, config.inputs)
    t0 = time.perf_counter()
    method = _subject_method(inputs, config)
    subject: dict = {"method": "session"}
    fitted = None
    if method == "keypoints":
        if resume is not None:  # resuming: the subject the run started with
            _use_model(inputs, resume.model)
            subject = dict(resume.details.get("subject", {"method": "keypoints"}))
        else:
            try:
                fit = fit_configured_subject(inputs, config)
            except ValueError as exc:
                if config.subject != "auto":
                    raise
                log.warning("%s; tracking with the session's model and the coarse search instead", exc)
                method = "session"
                subject = {"method": "session", "keypoints_fit_failed": str(exc)}
            else:
                _use_model(inputs, fit.model)
                fitted, subject = fit.pose, fit.details
    seconds = time.perf_counter() - t0
    init = config.first_pose.method
    # auto: the keypoint fit wherever every camera has keypoints (a fraction of a second), the coarse
    # search of the silhouettes (seconds) only without them
    init_method = init if init != "auto" else ("keypoints" if has_keypoints(inputs) else "search")
    return TrackingSetup(inputs, tracker_for(inputs, config), config, init_method, subject, fitted, seconds)


@dataclass
class PassClock:
    """Time spent by passes: seconds (tracking, per frame), init_seconds (first poses and the
    subject fit) and init_timings (the tracker's split of the first poses' time, seconds)."""

    seconds: float = 0.0
    init_seconds: float = 0.0
    init_timings: dict = field(default_factory=dict)


def track_pass(setup: TrackingSetup, frames: Iterable[tuple[int, FrameObservation]], rng, poses: list,
               energies: list, clock: PassClock, *, first_x0: Callable[[int], np.ndarray] | None = None,
               on_frame: Callable[[int, FrameObservation, np.ndarray, float], bool] | None = None) -> bool:
    """Track ``frames`` ((index, observation), in the order given) and append each estimate (D,)
    and its energy to ``poses`` and ``energies`` (the pass so far: a resumed pass goes on from
    them). Where ``poses`` is empty the frame starts from :meth:`TrackingSetup.first_pose`
    (``first_x0(i)``: where its keypoint fit starts), its time and the tracker's split of it
    counted apart in ``clock``. ``on_frame(i, obs, x, e)`` after each frame returns True to stop
    the pass; returns whether the pass went through all its frames."""
    tracker = setup.tracker
    joint_dofs = setup.inputs.model.dof_is_rotation  # the velocity start moves the root translation only
    for i, obs in frames:
        t0 = time.perf_counter()
        frame = setup.frame_input(i, obs)
        if not poses:
            before = dict(tracker.timings)
            centre = setup.first_pose(i, obs, frame, rng, None if first_x0 is None else first_x0(i))
            clock.init_seconds += time.perf_counter() - t0
            # the split of the per-frame tracking starts here; the search's own is kept apart
            for k, v in tracker.timings.items():
                clock.init_timings[k] = clock.init_timings.get(k, 0.0) + v - before.get(k, 0.0)
                tracker.timings[k] = before.get(k, 0.0)
            t0 = time.perf_counter()
        else:
            centre, frame = search_start(poses, frame, setup.config, joint_dofs)
        x, e = tracker.step(centre, frame, rng)
        clock.seconds += time.perf_counter() - t0
        poses.append(x)
        energies.append(e)
        if on_frame is not None and on_frame(i, obs, x, e):
            return False
    return True
