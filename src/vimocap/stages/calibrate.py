"""``R_WI`` and ``R_BS`` of a synchronised session (``vimocap calibrate SESSION``; docs/design.md §3).

R_WI = Rz(heading) @ R_tilt^T:

- tilt from gravity: each tracking sensor's static accelerometer samples, turned into the IMU
  frame by its orientation (``R_IS a_S``), point up; the smallest rotation taking ``e_z`` of I
  onto their mean up (:func:`vimocap.calibration.imu_world.tilt_from_gravity`) — about zero for
  the usual Z-up IMU frames, a check that the IMU frame is level;
- heading from the keypoints (``heading="keypoints"``, and ``"auto"``, the default, where every
  camera has keypoints): each tracking sensor's segment axes (its two ends' keypoints, e.g. knee to ankle
  for a shank sensor, the hip line for the pelvis) triangulated in 80 frames spread over the
  session, against the same axes in ``I`` from the sensor (``R_IS R_BS^T``, nominal ``R_BS``);
  the heading about the vertical that turns the one onto the other, robust to left/right swaps
  (:func:`vimocap.calibration.imu_world.heading_from_directions`). A second or two, most of it
  reading and triangulating the keypoints; the residual is the sensors' disagreement (a strap
  turned on the skin, the keypoints' own joint definitions), reported per sensor;
- heading from the images (``heading="search"``, and ``"auto"`` where a camera has no keypoints): on frames spread over the session, a video-only first pose
  (:func:`vimocap.tracking.start.initial_pose`) gives what the tracking sensors leave open
  (translation, knees, trunk, arms); the tracking sensors give the rest (closed-form IK,
  :func:`vimocap.manifold.reconstruct`) for headings every 2 degrees and then 0.25 degrees, feet
  on the floor; the heading of the lowest summed image energy wins; then refined on two grids
  around it (4 then 1.5 degrees, each closed by a parabola) where every heading gets its own hybrid
  annealing fit of those open DoFs (the video-only poses' own errors otherwise bias the heading;
  the re-fitted poses do not). Residual: the spread (degrees) of
  the per-frame best headings, and the energy margin to the best heading more than 30 degrees
  away (an ambiguity warning when it is small).

R_BS: with ``result`` (a tracked RESULT), each sensor's ``R_BS`` is re-estimated as the chordal
mean of ``R_WB^T R_WI R_IS`` over the tracked frames (:func:`estimate_R_BS`), with its
residuals; validation sensors are left at their nominal ``R_BS`` unless ``include_validation``
(their error would then be fitted away, not measured). Without a result, ``R_BS`` stays nominal.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from vimocap._validate import check_choice
from vimocap.calibration.imu_world import estimate_R_BS, tilt_from_gravity
from vimocap.geometry.euler import rot_z
from vimocap.session.format import CalibrationResults
from vimocap.session.io import load_session, update_calibration

if TYPE_CHECKING:  # imported where used: the tracking stack is heavy to load
    from vimocap.manifold.split import ManifoldSplit

log = logging.getLogger(__name__)

__all__ = ["calibrate_session", "estimate_heading_by_tracking", "refine_heading_by_tracking", "HeadingEstimate",
           "HEADING_PASS_RATE", "HEADING_METHODS", "HEADING_DEFAULT", "keypoint_directions",
           "heading_by_keypoints"]


def _tilt(session):
    from vimocap.geometry.quaternions import quat_to_matrix
    from vimocap.session.inputs import read_sensor_recordings

    acc, R = [], []
    for e, rec in zip(session.imus, read_sensor_recordings(session)):
        if e.role != "tracking" or rec.acc is None or rec.q_IS_wxyz is None:
            continue
        # static: turning slower than 0.1 rad/s (the magnitude test alone passes mid-stride samples)
        still = np.ones(rec.t.shape, dtype=bool) if rec.gyr is None else np.linalg.norm(rec.gyr, axis=1) < 0.1
        acc.append(rec.acc[still])
        R.append(quat_to_matrix(rec.q_IS_wxyz[still]))
    if not acc:
        log.info("no accelerometer data: the IMU frame is taken as level")
        return np.eye(3), None
    if sum(a.shape[0] for a in acc) == 0:
        log.info("no static accelerometer samples: the IMU frame is taken as level")
        return np.eye(3), None
    fit = tilt_from_gravity(np.concatenate(acc), np.concatenate(R), static_tol=0.3)
    # fit.R_tilt takes e_z to the measured up in I; R_WI must take that up back to e_z of W
    return fit.R_tilt.T, fit


#: The pose prior of the heading search's fits: the Euler twist angles it was tuned with; the
#: tracker's swing-twist prior biases the heading these fits give (docs/benchmarks.md).
HEADING_PRIOR = "twist_euler"


def _search_config(mode: str, particles: int, layers: int, orientation_sigma_deg: float = 2.5):
    """The heading search's tracker: silhouettes alone, the Euler pose prior, no refinement, no
    motion priors, no learnt offsets (a fit per frame and heading, not a track)."""
    from vimocap.tracking.annealing import AnnealingConfig
    from vimocap.tracking.config import ImuHandlingConfig, PosePriorConfig, RefinementConfig, TrackerConfig, \
        TwistMotionConfig
    from vimocap.vision.energy import EnergyWeights

    return TrackerConfig(mode=mode, annealing=AnnealingConfig(particles=particles, layers=layers),
                         energy=EnergyWeights(silhouette=1.0, chamfer=0.0),
                         pose_prior=PosePriorConfig(weight=0.05, std=0.5, dofs=HEADING_PRIOR, centres_deg={}),
                         twist_motion=TwistMotionConfig(weight=0.0), refine=RefinementConfig(particles=0),
                         imu=ImuHandlingConfig(orientation_sigma_deg=orientation_sigma_deg, offset_rate=0.0))


#: How the heading search finds each frame's video-only pose.
VIDEO_STARTS = ("auto", "keypoints", "search")
#: How :func:`calibrate_session` finds the heading: auto (keypoints where every camera has them,
#: else search), search (the silhouettes over the IMU poses) or keypoints (segment axes).
HEADING_METHODS = ("auto", "search", "keypoints")
#: The heading method of :func:`calibrate_session`, ``vimocap calibrate`` and the pipeline: the
#: keypoints where every camera has them (seconds; the search takes tens of seconds and, over three
#: tracking seeds of the honest benchmark's sessions, tracked no better: docs/benchmarks.md), else
#: the search.
HEADING_DEFAULT = "auto"


def heading_by_keypoints(session, heading: str) -> bool:
    """Whether ``heading`` (:data:`HEADING_METHODS`) takes the keypoints' heading on ``session``
    (auto: two cameras or more, each naming keypoints), so no image kernel is needed for it."""
    check_choice(heading, "heading", HEADING_METHODS)
    return heading == "keypoints" or (heading == "auto" and len(session.cameras) >= 2
                                      and all(c.keypoints for c in session.cameras))


def keypoint_directions(inputs, tilt, *, frames: int = 80, min_length_m: float = 0.05):
    """Each tracking sensor's segment axes as the keypoints and the sensor see them.

    inputs: :class:`~vimocap.session.inputs.SessionInputs` with keypoints; tilt: (3, 3) ``R_tilt``.
    For every pair of matched keypoints fixed in a tracking sensor's segment and at least
    ``min_length_m`` apart on the model (a shank's knee and ankle, a forearm's elbow and hand, the
    pelvis's hips), in ``frames`` frames spread evenly over the session, where both triangulate:
    ``d_W`` the unit direction between the triangulated points (W) and ``u_I = R_tilt R_IS R_BS^T
    a_B`` the model's direction ``a_B`` in the segment frame carried by the sensor (nominal
    ``R_BS``). Returns ``(u_I (N, 3), d_W (N, 3), sensor (N,) names, frames used)``."""
    from vimocap.body.fk import forward_kinematics, joint_positions
    from vimocap.tracking.init import triangulate_keypoints
    from vimocap.vision.keypoints import keypoints_where

    model, mapping = inputs.model, inputs.keypoint_mapping
    if mapping is None or inputs.keypoint_tracks is None or inputs.R_IS is None:
        raise ValueError(f"{inputs.session.folder}: the heading from the keypoints needs keypoints in every camera "
                         "and the IMUs (run 'vimocap detect' first)")
    x0 = model.zero_pose()
    R0, _ = forward_kinematics(model, x0)
    P0 = mapping.model_points(joint_positions(model, x0))
    pairs = []  # (sensor column, keypoint a, keypoint b, a_B)
    for i in inputs.tracking:
        k = model.segment_index(inputs.sensor_segments[i])
        pts = keypoints_where(model, mapping, fixed_in=k)  # fixed in the sensor's segment
        for ia, a in enumerate(pts):
            for b in pts[ia + 1:]:
                v = P0[b] - P0[a]
                if np.linalg.norm(v) >= min_length_m:
                    pairs.append((int(i), a, b, R0[k].T @ (v / np.linalg.norm(v))))
    if not pairs:
        raise ValueError(f"{inputs.session.folder}: no two keypoints fixed in one tracking sensor's segment (sensors on "
                         f"{sorted({inputs.sensor_segments[i] for i in inputs.tracking})}); the heading needs the "
                         "image search")
    pick = np.unique(np.linspace(0, inputs.frames - 1, min(int(frames), inputs.frames)).round().astype(int))
    u: list[np.ndarray] = []
    d: list[np.ndarray] = []
    who: list[str] = []
    used = 0
    for t, obs in zip(pick, inputs.observations_at(pick)):
        if obs.keypoints is None:
            continue
        X = triangulate_keypoints(inputs.cameras, obs.keypoints)[0]
        n0 = len(d)
        for i, a, b, a_B in pairs:
            v = X[b] - X[a]
            if np.all(np.isfinite(v)) and np.linalg.norm(v) > 1e-6:
                d.append(v / np.linalg.norm(v))
                u.append(tilt @ inputs.R_IS[t, i] @ inputs.R_BS[i].T @ a_B)
                who.append(inputs.sensor_names[i])
        used += len(d) > n0
    return np.reshape(u, (-1, 3)), np.reshape(d, (-1, 3)), np.array(who, dtype=object), used


def _keypoint_heading(inputs, tilt) -> tuple[float, dict]:
    """The heading from :func:`keypoint_directions` and its details (per sensor, the heading its
    own axes give, degrees from the fit)."""
    from vimocap.calibration.imu_world import heading_from_directions

    u, d, who, used = keypoint_directions(inputs, tilt)
    if len(u) == 0:
        raise ValueError(f"{inputs.session.folder}: no frame triangulates a tracking sensor's segment axis from the "
                         "keypoints; the heading needs the image search")
    fit = heading_from_directions(u, d)
    per_sensor = {}
    for name in dict.fromkeys(who.tolist()):
        m = who == name
        try:
            h = heading_from_directions(u[m], d[m]).heading_rad
        except ValueError:  # a segment whose axes stayed vertical
            continue
        per_sensor[name] = math.degrees(math.remainder(h - fit.heading_rad, 2 * math.pi))
    details = {"heading_frames": int(used), "heading_samples": int(fit.n), "heading_spread_deg": fit.rms_deg,
               "heading_per_sensor_deg": per_sensor}
    return fit.heading_rad, details


def _video_poses(inputs, obs_by_frame: dict, rng, method: str = "search") -> dict:
    """Per frame, a video-only pose: the DoFs the tracking sensors do not give (translation,
    knees, trunk, arms) for the search. method: search (:func:`vimocap.tracking.start.initial_pose`)
    or keypoints (the least-squares fit to the frame's triangulated keypoints settled by 4
    video-only steps, :func:`vimocap.tracking.start.settle`; a frame that cannot be fitted is
    searched)."""
    from vimocap.tracking.start import initial_pose, settle
    from vimocap.tracking.subject import keypoint_pose
    from vimocap.tracking.tracker import FrameInput, Tracker

    tracker = Tracker(inputs.model, inputs.cameras, _search_config("video", 150, 6))
    out = {}
    for i, o in obs_by_frame.items():
        frame = FrameInput(o)
        if method == "keypoints" and o.keypoints is not None:
            try:
                out[i] = settle(tracker, frame, keypoint_pose(inputs, o.keypoints, rng=rng), rng, 4)[0]
                continue
            except ValueError as exc:
                log.info("heading search, frame %d: %s; its video pose by the search instead", i, exc)
        # without the arm grid, as the heading search was measured (docs/benchmarks.md); the grid moved
        # the heading of a test session
        out[i] = initial_pose(tracker, frame, rng, refine=4, arm_grid=False)
    return out


class _HeadingSearch(NamedTuple):
    """pick: frame indices; energies(headings, tilt) -> (frames, headings); starts: per frame the
    video-only pose (empty without video_start); obs: per frame its observation; split: the
    tracking sensors' active/passive split."""

    pick: np.ndarray
    energies: Callable
    starts: dict
    obs: dict
    split: ManifoldSplit


def _heading_search(inputs, frames: int, rng, video_start: str | None = None) -> _HeadingSearch:
    """The frames and the energy function of the heading search (see :class:`_HeadingSearch`)."""
    from vimocap.manifold.reconstruct import reconstruct
    from vimocap.manifold.split import split_for_sensors
    from vimocap.tracking.start import on_floor, silhouette_centre
    from vimocap.vision.energy import EnergyWeights, image_energy
    from vimocap.vision.render import project_capsules

    model = inputs.model
    split = split_for_sensors(model, inputs.tracking_sensors())
    T = inputs.frames
    pick = np.unique(np.linspace(0, T - 1, min(frames, T)).round().astype(int))
    obs_all = dict(zip(pick.tolist(), inputs.observations_at(pick)))
    weights = EnergyWeights(silhouette=1.0, chamfer=0.0)

    starts = {}
    if video_start is not None:
        starts = _video_poses(inputs, obs_all, rng, video_start)

    def energies(headings, tilt):
        E = np.zeros((len(pick), len(headings)))
        for r, i in enumerate(pick):
            obs = obs_all[i]
            if i in starts:
                x0 = starts[i].copy()  # translation, knees, trunk and arms as the images show them
            else:
                c = silhouette_centre(inputs.cameras, obs)
                x0 = model.zero_pose()
                x0[0], x0[1] = c[0], c[1]
            # every heading in one call: R_WI R_IS = (Rz(h) tilt R_IS) with R_WI = I, one set per pose
            R_WI = rot_z(np.asarray(headings, dtype=np.float64)) @ tilt  # (H, 3, 3)
            R_IS = R_WI[:, None] @ inputs.R_IS[i, inputs.tracking][None]  # (H, S, 3, 3)
            poses = reconstruct(split, np.repeat(x0[None], len(headings), axis=0), R_IS).poses
            E[r] = image_energy(project_capsules(model, inputs.cameras, on_floor(model, poses)), obs, weights)
        return E

    return _HeadingSearch(pick, energies, starts, obs_all, split)


def _quadratic_min(h: np.ndarray, E: np.ndarray) -> float:
    """Vertex of a least-squares parabola through the lowest grid point and its two neighbours
    on each side; the grid minimum where the fit is not convex or its vertex leaves that span."""
    k = int(np.argmin(E))
    lo, hi = max(0, k - 2), min(len(h), k + 3)
    if hi - lo >= 3:
        a, b, _ = np.polyfit(h[lo:hi] - h[k], E[lo:hi], 2)
        if a > 0:
            v = h[k] - b / (2 * a)
            if h[lo] <= v <= h[hi - 1]:
                return float(v)
    return float(h[k])


def _hybrid_energies(inputs, search: _HeadingSearch, tilt, headings, seed: int) -> np.ndarray:
    """(frames, headings) lowest image energies of hybrid annealing (the IMUs give the passive
    joints under ``R_WI = Rz(h) tilt``; translation, knees, trunk and arms are re-fitted from the
    video-only pose for each heading). The same random numbers per frame for every heading keep
    the curve smooth."""
    from vimocap.tracking.tracker import FrameInput, Tracker

    cfg = _search_config("hybrid", 200, 8, orientation_sigma_deg=0.0)
    E = np.zeros((len(search.pick), len(headings)))
    for j, h in enumerate(headings):
        tracker = Tracker(inputs.model, inputs.cameras, cfg, split=search.split, R_WI=rot_z(h) @ tilt)
        for r, i in enumerate(search.pick):
            frame = FrameInput(search.obs[i], inputs.R_IS[i, inputs.tracking])
            E[r, j] = tracker.step(search.starts[i], frame, np.random.default_rng([seed, r]))[1]
    return E


def calibrate_session(folder, *, result=None, frames: int = 30, include_validation: bool = False,
                      working_width: int = 160, video_frames: int = 8, refine: bool = True, seed: int = 0,
                      video_start: str = "search", heading: str = HEADING_DEFAULT, write: bool = True) -> CalibrationResults:
    """Estimate ``R_WI`` (and with ``result`` the ``R_BS``) of a synchronised session; with
    ``write`` store them in its ``[calibration]`` section (keeping a ``cameras`` entry).

    heading: how the heading is found (:data:`HEADING_METHODS`, the module docstring): search,
    keypoints (an error where the session has no keypoints or no tracking sensor's segment has
    two of them), or auto (the default: keypoints where every camera has them, else search). The
    options below are the search's.

    video_frames > 0: the heading search runs on that many frames, each with the DoFs that the
    tracking sensors leave open (translation, knees, trunk, arms) from a video-only first pose;
    0: on ``frames`` frames with those DoFs at the rest pose over the silhouettes' centre (cheaper,
    but biased where the knees are bent or the arms raised). refine (with video_frames > 0): the
    heading is then refined by hybrid annealing at each heading of a grid around it (the video
    poses' own errors bias the first search; the re-fitted poses do not). video_start: how each
    of those frames' video-only pose is found: keypoints (a fit to the triangulated keypoints,
    settled by a few video-only steps), search (the coarse search of the silhouettes, seconds a
    frame; the default: after the heading pass, over three seeds of the demo session, the keypoint
    start gave no better R_WI, docs/benchmarks.md) or auto (keypoints where every camera has them,
    else search)."""
    from vimocap.session.inputs import InputConfig, load_inputs

    session = load_session(folder)
    prev = session.calibration
    # the search starts from no R_WI and the nominal R_BS
    bare = session.with_calibration(None if prev is None or prev.cameras is None
                                    else CalibrationResults(cameras=prev.cameras))
    inputs = load_inputs(bare, InputConfig(working_width=working_width, edges="none"))
    if inputs.tracking.size == 0:
        raise ValueError(f"{session.folder}: no tracking IMUs: R_WI needs at least one")
    tilt, tilt_fit = _tilt(session)
    rng = np.random.default_rng(seed)
    check_choice(video_start, "video_start", VIDEO_STARTS)
    if heading_by_keypoints(session, heading):  # the one reading of auto, the pipeline's too
        h, found = _keypoint_heading(inputs, tilt)
        kp_details = {"heading_deg": math.degrees(h), "heading_method": "keypoints", **found,
                   "tilt_deg": 0.0 if tilt_fit is None else float(tilt_fit.tilt_deg),
                   "tilt_spread_deg": None if tilt_fit is None else float(tilt_fit.spread_deg)}
        method = "R_WI: tilt from gravity, heading from the tracking sensors' segment axes in the keypoints"
        return _finish(session, prev, rot_z(h) @ tilt, kp_details, method, result, include_validation, write)
    if video_start == "auto":
        from vimocap.stages.passes import has_keypoints

        video_start = "keypoints" if has_keypoints(inputs) else "search"
    if video_frames > 0:
        search = _heading_search(inputs, video_frames, rng, video_start=video_start)
    else:
        search = _heading_search(inputs, frames, rng)
    pick, energies = search.pick, search.energies
    coarse = np.deg2rad(np.arange(-180.0, 180.0, 2.0))
    Ec = energies(coarse, tilt)
    k = int(np.argmin(Ec.sum(axis=0)))
    fine = coarse[k] + np.deg2rad(np.arange(-2.0, 2.0001, 0.25))
    Ef = energies(fine, tilt)
    h = float(fine[int(np.argmin(Ef.sum(axis=0)))])
    per_frame = np.rad2deg(fine[np.argmin(Ef, axis=1)])
    refined = {}
    if refine and video_frames > 0:
        # two grids (4 then 1.5 degrees) of hybrid fits, each closed by a parabola through its minimum
        coarse_heading = h
        grid = h + np.deg2rad(np.arange(-16.0, 16.001, 4.0))
        Eh = _hybrid_energies(inputs, search, tilt, grid, seed)
        h1 = _quadratic_min(grid, Eh.sum(axis=0))
        grid2 = h1 + np.deg2rad(np.arange(-3.0, 3.001, 1.5))
        Eh2 = _hybrid_energies(inputs, search, tilt, grid2, seed)
        h = _quadratic_min(grid2, Eh2.sum(axis=0))
        per_frame = np.rad2deg(grid2[np.argmin(Eh2, axis=1)])
        refined = {"heading_first_search_deg": math.degrees(coarse_heading),
                   "heading_refined_energy": float(Eh2.sum(axis=0).min() / len(pick))}
    far = np.abs(np.angle(np.exp(1j * (coarse - h)))) > np.deg2rad(30)
    total = Ec.sum(axis=0) / len(pick)
    margin = float(total[far].min() - Ef.sum(axis=0).min() / len(pick))
    R_WI = rot_z(h) @ tilt
    details: dict[str, object] = {
        "heading_deg": math.degrees(h),
        "heading_method": "search",
        "heading_frames": len(pick),
        "heading_video_start": video_start if video_frames > 0 else "none",
        "heading_spread_deg": float(np.sqrt(np.mean((per_frame - math.degrees(h)) ** 2))),
        "heading_energy": float(Ef.sum(axis=0).min() / len(pick)),
        "heading_margin": margin,
        "tilt_deg": 0.0 if tilt_fit is None else float(tilt_fit.tilt_deg),
        "tilt_spread_deg": None if tilt_fit is None else float(tilt_fit.spread_deg),
        **refined,
    }
    if margin < 0.01:
        log.warning("R_WI heading is ambiguous: another heading >30 deg away is within %.3f in energy", margin)
    method = "R_WI: tilt from gravity, heading by silhouette search over IMU poses"
    if refined:
        method += ", refined by hybrid fits"
    return _finish(session, prev, R_WI, details, method, result, include_validation, write)


def _finish(session, prev, R_WI, details: dict, method: str, result, include_validation: bool,
            write: bool) -> CalibrationResults:
    """``R_BS`` from ``result`` where given, the calibration assembled, written (``write``) and logged."""
    R_BS = {}
    if result is not None:
        from vimocap.body.fk import forward_kinematics
        from vimocap.evaluate.result_eval import measured_orientations
        from vimocap.results.format import TrackingResult, load_result

        res = result if isinstance(result, TrackingResult) else load_result(result)
        names = [str(n) for n in res.arrays["sensor_names"]]
        chosen = [e for e in session.imus if e.name in names and (include_validation or e.role == "tracking")]
        meas, ok = measured_orientations(session, [e.name for e in chosen], res.times)
        Rw, _ = forward_kinematics(res.model, res.poses[ok])
        per_sensor = {}
        for k2, e in enumerate(chosen):
            fit = estimate_R_BS(Rw[:, res.model.segment_index(e.segment)], meas[ok, k2], R_WI)
            R_BS[e.name] = fit.R
            per_sensor[e.name] = {"rms_deg": float(fit.rms_deg), "median_deg": float(fit.median_deg)}
        details["R_BS_residuals"] = per_sensor
        details["R_BS_from"] = str(res.folder)
        method += "; R_BS from tracked frames"
    cal = CalibrationResults(R_WI=R_WI, R_BS=R_BS, cameras=None if prev is None else prev.cameras, method=method,
                             details=details)
    if write:
        update_calibration(session.folder, cal)
    log.info("R_WI heading %.2f deg (%s; spread %.2f deg over %d frames), tilt %.2f deg", details["heading_deg"],
             details["heading_method"], details["heading_spread_deg"], details["heading_frames"], details["tilt_deg"])
    return cal


#: Learning rate of the heading correction in :func:`refine_heading_by_tracking`'s pass.
HEADING_PASS_RATE = 0.3


class HeadingEstimate(NamedTuple):
    """The heading correction a tracking pass learnt: ``heading_rad`` (``R_WI <- Rz(h) R_WI``) over
    ``frames`` tracked frames."""

    heading_rad: float
    frames: int


def estimate_heading_by_tracking(folder, track) -> HeadingEstimate:
    """One hybrid tracking pass over a calibrated session (every second frame of
    ``track.inputs.step``) that learns a heading correction shared by all tracking sensors
    (``tracker.imu.heading_rate`` :data:`HEADING_PASS_RATE`; :meth:`vimocap.tracking.Tracker.step`),
    in memory: nothing is written. track: the :class:`~vimocap.stages.track.TrackConfig` to start
    from (its budget and inputs)."""
    import dataclasses

    from vimocap.stages.passes import PassClock, prepare_tracking, track_pass
    from vimocap.stages.track import TrackConfig

    if not isinstance(track, TrackConfig):
        raise ValueError(f"track: expected a TrackConfig, got {type(track).__name__}")
    tracker = dataclasses.replace(track.tracker, mode="hybrid",
                                  imu=dataclasses.replace(track.tracker.imu, heading_rate=HEADING_PASS_RATE))
    cfg = dataclasses.replace(track, tracker=tracker, passes=1, checkpoint_every=0,
                              inputs=dataclasses.replace(track.inputs, step=2 * track.inputs.step))
    setup = prepare_tracking(folder, cfg)
    poses: list = []
    track_pass(setup, enumerate(setup.inputs.observations()), np.random.default_rng(cfg.seed), poses, [],
               PassClock())
    return HeadingEstimate(float(setup.tracker.heading_offset), len(poses))


def refine_heading_by_tracking(folder, track, *, write: bool = True) -> CalibrationResults:
    """Refine the ``R_WI`` heading of a calibrated session by :func:`estimate_heading_by_tracking`:
    ``R_WI <- Rz(h) R_WI``. With ``write`` the session's ``[calibration]`` is updated
    (``details.heading_pass_deg``, the correction in degrees).

    Why: the heading search fits a few frames and sees the heading only through the bent limbs
    there, so its error is a bias that more frames of the same fits do not remove; one pass over
    the whole recording sees every frame's limbs."""
    session = load_session(folder)
    cal = session.calibration
    if cal is None or cal.R_WI is None:
        raise ValueError(f"{session.folder}: no [calibration] R_WI to refine: run 'vimocap calibrate' first")
    h, frames = estimate_heading_by_tracking(session.folder, track)
    details = dict(cal.details)
    details.update(heading_pass_deg=math.degrees(h), heading_pass_frames=frames)
    out = CalibrationResults(R_WI=rot_z(h) @ np.asarray(cal.R_WI), R_BS=dict(cal.R_BS), cameras=cal.cameras,
                             method=cal.method + f"; heading refined by a hybrid tracking pass ({frames} frames)",
                             details=details)
    if write:
        update_calibration(session.folder, out)
    log.info("R_WI heading refined by %.2f deg over %d tracked frames", math.degrees(h), frames)
    return out
