"""Per-frame tracking: hybrid (the paper), video-only and IMU-only (docs/design.md §6).

- ``hybrid``: particles sample only the active DoFs; each particle carries its own sensor
  orientations, drawn from the vMF noise model around the measurements (and resampled and
  diffused with the pose, bounded to 3 sigma), and gets its passive joints from
  :func:`vimocap.manifold.reconstruct`, so no particle leaves the IMU constraints by more than
  the sensor noise. Weighted by the image energy.
- ``video``: every DoF is sampled; image energy only.
- ``imu``: the passive joints come from the measured orientations alone (as OpenSense
  does); where there is video, the root translation is annealed against it.

Each mode is a strategy (:mod:`vimocap.tracking.modes`: the DoFs it samples, the particle layout,
the projection onto the sensors, what it learns); the per-limb refinement is its own part
(:mod:`vimocap.tracking.refinement`); what the tracker learns is a :class:`TrackerState`.

The energy is the weighted sum of :attr:`Tracker.terms`, one part per term
(:mod:`vimocap.tracking.energy_terms`: the image, the keypoints and the priors below; a registered
term is added by one entry of ``TrackerConfig.terms``).

The motion prior is a Gaussian random walk around the previous estimate (per-DoF spread
``TrackerConfig.motion.std_*``); the first frame starts from a known pose. With
``TrackerConfig.motion.weight > 0`` the energy also gets that prior as a term,
``weight * mean_d ((x_d - x_prev_d) / std_d)^2`` over the sampled DoFs, so the
annealing does not drift where the images are ambiguous.

Pose prior (``TrackerConfig.pose_prior.weight > 0``): the energy also gets
``weight * mean_j (wrap(tau_j - c_j) / std)^2`` over the sampled ball joints with a
bone (``dofs="twist"``), ``tau_j`` the twist of joint j about its bone in the swing-twist
split of its rotation (:func:`vimocap.tracking.twist_moves.twist_angles`) and ``c_j`` its centre
(``TrackerConfig.pose_prior.centres_deg``, 0 where not given); or ``mean_d (x_d / std)^2`` over
every sampled joint angle but the root's (``"all"``). The images leave some rotations nearly
free — the twist of a straight arm about its own axis, the head inside its small capsule — and
without a pull the annealing lets them wander; where the images do decide, a few hundredths of
energy do not move the estimate. An Euler angle would not do: for a raised arm, a half turn about
the bone reads as small changes spread over all three angles.

Twist motion prior (``TrackerConfig.twist_motion.weight > 0``): the energy also gets
``weight * mean_j g_j rho(d_j / s_j)`` over the sampled ball joints named in
``TrackerConfig.twist_motion.std_deg`` ({joint: s_j in degrees}): ``d_j`` the joint's turn about its
bone since the frame's reference pose (the previous estimate, or the keypoint prediction), the
twist of ``R_J,ref^T R_J`` (:func:`vimocap.tracking.twist_moves.twist_steps`, defined whatever the
swing, an arm raised overhead included); ``rho(z) = c^2 z^2 / (c^2 + z^2)``, quadratic for small
steps and at most ``c^2`` (``cap``), so a turn the images ask for (a twist move, a
fast dance turn) is never barred; ``g_j = max(cos(hinge), 0)^2`` of the hinge hanging off the
joint in the reference pose (the elbow under the shoulder, ``hinge``; 1 where
none): a bent elbow shows the upper arm's turn in the forearm. Where the images do not see a turn
about the bone (a sphere-chested trunk's turn about the vertical, a straight arm's turn about
itself) the estimate then keeps the last frame's twist instead of wandering with the diffusion.
The first frame's search has no previous frame and no motion prior
(:meth:`Tracker.without_motion_prior`).

Keypoints: where a frame's observation has 2D keypoints (``obs.keypoints``, (C, J, 3) in working
pixels), ``weights.keypoints > 0`` and the tracker was given the :class:`KeypointMapping` of those
J keypoints to model points, the energy adds ``weights.keypoints * keypoint_energy(...)``: the
model points (affine combinations of the joint positions, ``mapping.model_weights``) are
projected into every camera and compared robustly (:func:`vimocap.vision.energy.keypoint_energy`).

Keypoint prediction (``TrackerConfig.keypoint_prediction``, with keypoints and a mapping as
above): before annealing, the keypoints are triangulated in the tracker's cameras and the pose is
fitted to them by least squares from the previous estimate
(:func:`vimocap.tracking.init.fit_pose_to_points`, ridge towards the previous pose); the particles
are spread around that prediction instead of the previous estimate (and the motion-prior term is
centred on it). In video mode the prediction is kept when its energy is lower than the
annealing's estimate. A detector-driven proposal: the particle budget then refines, rather than
searches, the 34-DoF pose.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from vimocap._validate import as_rng
from vimocap.body.fk import forward_kinematics
from vimocap.body.model import BodyModel
from vimocap.manifold.reconstruct import reconstruct
from vimocap.manifold.split import ManifoldSplit
from vimocap.tracking.annealing import anneal
from vimocap.tracking.config import MODES, TrackerConfig
from vimocap.tracking.energy_terms import EnergyContext, EnergyTerm, ImageTerm, build_terms, weighted_sum
from vimocap.tracking.modes import MODE_CLASSES, TrackingMode
from vimocap.tracking.refinement import LimbRefinement, limb_groups
from vimocap.tracking.twist_moves import bone_axes, joint_quaternions, pack_twist_joints, twist_joints
from vimocap.vision.energy import FrameObservation
from vimocap.vision.keypoints import KeypointMapping

log = logging.getLogger(__name__)

__all__ = ["MODES", "TrackerConfig", "TrackerState", "FrameInput", "TrackResult", "Tracker", "limb_groups", "twist_dofs"]



@dataclass(frozen=True)
class FrameInput:
    """One frame: observations at the working resolution (or None) and the tracking sensors'
    orientations R_IS (S, 3, 3) in the split's sensor order (or None). predicted: (D,) a
    prediction of the frame's pose (constant velocity of every DoF), or None: each limb's
    refinement also tries the limb at its predicted angles (a fast arm swing outruns the
    per-frame spread of the search)."""

    obs: FrameObservation | None
    R_IS: np.ndarray | None = None
    predicted: np.ndarray | None = None


@dataclass
class TrackerState:
    """What a tracker learns while it tracks, to checkpoint and resume a track
    (:meth:`Tracker.state`, :meth:`Tracker.restore`). sensor_offsets: (S, 3) the tracking sensors'
    learnt orientation offsets (rotation vectors, sensor frame, rad) or None before the first hybrid
    frame; heading_offset: the learnt heading correction of ``R_WI``, rad; timings: seconds per
    stage so far."""

    sensor_offsets: np.ndarray | None = None
    heading_offset: float = 0.0
    timings: dict = field(default_factory=dict)

    def to_table(self, sensor_names: Sequence[str]) -> dict:
        """TOML-ready: the offsets by sensor name (rad), the heading (rad), the timings."""
        out: dict = {"heading_offset_rad": float(self.heading_offset),
                     "timings": {k: float(v) for k, v in self.timings.items()}}
        if self.sensor_offsets is not None:
            o = np.asarray(self.sensor_offsets, dtype=np.float64).reshape(-1, 3)
            if len(sensor_names) != o.shape[0]:
                raise ValueError(f"sensor_names: {len(sensor_names)} names for {o.shape[0]} learnt offsets")
            out["sensor_offsets_rad"] = {n: [float(v) for v in o[k]] for k, n in enumerate(sensor_names)}
        return out

    @classmethod
    def from_table(cls, table: dict, sensor_names: Sequence[str]) -> TrackerState:
        """The state of :meth:`to_table` (ValueError naming a sensor the table lacks)."""
        offsets = None
        if table.get("sensor_offsets_rad") is not None:
            rad = table["sensor_offsets_rad"]
            missing = [n for n in sensor_names if n not in rad]
            if missing:
                raise ValueError(f"sensor_offsets_rad: no learnt offset for the tracking sensor(s) {missing}")
            offsets = np.array([rad[n] for n in sensor_names], dtype=np.float64).reshape(-1, 3)
        return cls(offsets, float(table.get("heading_offset_rad", 0.0)),
                   {k: float(v) for k, v in dict(table.get("timings", {})).items()})


@dataclass
class TrackResult:
    """poses (T, D); energies (T,) of the estimates; timings: seconds per stage over all frames."""

    poses: np.ndarray
    energies: np.ndarray
    timings: dict
    frames: int
    seconds: float

    @property
    def fps(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("nan")


def twist_dofs(model: BodyModel, min_cos: float = 0.8) -> np.ndarray:
    """DoF indices of the ball joints' rotations about their own bone (the axis within
    ``acos(min_cos)`` of the direction from the joint to its child joints, or to the sites of its
    segment where it has none), at the rest pose. Silhouettes hardly see these rotations."""
    out = []
    for k, bone in bone_axes(model).items():
        j = model.joints[k]
        if k == 0 or j.rotation_dofs.size < 3:
            continue
        out += [int(d) for d in j.rotation_dofs if abs(float(model.dof_axis[d] @ bone)) >= min_cos]
    return np.array(sorted(out), dtype=np.int64)


class Tracker:
    """Tracks a body model through frames with the configured mode.

    cameras: the cameras at the working resolution of the observations. split: the
    active/passive split (hybrid and imu modes). R_WI: IMU frame to world. keypoint_mapping: how
    the observations' keypoints map to model points (needed for the keypoint term).
    """

    def __init__(self, model: BodyModel, cameras: Sequence, config: TrackerConfig, split: ManifoldSplit | None = None,
                 R_WI=None, *, keypoint_mapping: KeypointMapping | None = None):
        #: the mode's strategy (:mod:`vimocap.tracking.modes`)
        self.mode: TrackingMode = MODE_CLASSES[config.mode]()
        if self.mode.needs_imus and split is None:
            raise ValueError(f"split: mode {config.mode!r} needs the active/passive split of the tracking sensors")
        self.model = model
        self.cameras = list(cameras)
        self.config = config
        self.split = split
        self.R_WI = np.eye(3) if R_WI is None else np.asarray(R_WI, dtype=np.float64)
        D = model.n_dofs
        std = np.full(D, config.motion.std_joint)
        std[~model.dof_is_rotation] = config.motion.std_translation
        std[model.joints[0].rotation_dofs] = config.motion.std_root
        self.prior_std = std
        #: the DoFs the particles sample
        self.active = self.mode.sampled_dofs(model, split)
        self.twist_joints = twist_joints(model)
        act = set(self.active.tolist())
        #: the sampled ball joints (their twists are computed once per energy call for every term)
        self.sampled_twists = [tj for tj in self.twist_joints if set(tj.dofs.tolist()) <= act]
        self.twist_pack = pack_twist_joints(self.sampled_twists)
        #: False inside :meth:`without_motion_prior`
        self.motion_prior_on = True
        self.lower = np.where(np.isfinite(model.lower), model.lower, -np.inf)
        self.upper = np.where(np.isfinite(model.upper), model.upper, np.inf)
        self.timings = {"render_energy": 0.0, "ik": 0.0, "resampling": 0.0, "fk": 0.0}
        if keypoint_mapping is not None:
            if not isinstance(keypoint_mapping, KeypointMapping):
                raise ValueError(f"keypoint_mapping: expected a KeypointMapping, got {type(keypoint_mapping).__name__}")
            if tuple(keypoint_mapping.model_names) != tuple(model.joint_position_names):
                raise ValueError(f"keypoint_mapping: made for joint positions {keypoint_mapping.model_names}, but the "
                                 f"model has {model.joint_position_names}")
        self.keypoint_mapping = keypoint_mapping
        #: the energy's weighted terms, in summation order (:mod:`vimocap.tracking.energy_terms`)
        self.terms: list[EnergyTerm] = build_terms(self, config)
        #: (S, 3) the tracking sensors' learnt orientation offsets (rotation vectors, sensor
        #: frame, rad; :meth:`step`), or None before the first hybrid frame
        self.sensor_offsets: np.ndarray | None = None
        #: the learnt correction of the IMU frame's heading, rad (:meth:`step`): the tracking
        #: runs with ``R_WI <- Rz(heading_offset) @ R_WI``
        self.heading_offset: float = 0.0
        #: the per-limb refinement after each frame's annealing (:mod:`vimocap.tracking.refinement`)
        self.refinement = LimbRefinement(self)

    # ------------------------------------------------------------------ energy
    def energy(self, obs: FrameObservation, poses: np.ndarray, moving: np.ndarray | None = None,
                base=None, coarse: bool = False) -> np.ndarray:
        """Energies (P,) of poses (P, D): the weighted sum of :attr:`terms`. ``moving``: (S,)
        segment flags when the poses differ only in those segments' subtree (a limb's refinement;
        :func:`vimocap.vision.energy.image_energy_moving`), with ``base`` the held rest of the
        body already rendered (:meth:`moving_base`). ``coarse``: the image drawn with the body's
        coarser surface where it has one (:attr:`has_coarse_energy`; the first annealing layers)."""
        t0 = time.perf_counter()
        fk = forward_kinematics(self.model, poses)
        t1 = time.perf_counter()
        V = weighted_sum(self.terms, EnergyContext(self, obs, poses, fk, moving, base, coarse=coarse),
                         motion_prior=self.motion_prior_on)
        t2 = time.perf_counter()
        self.timings["fk"] += t1 - t0
        self.timings["render_energy"] += t2 - t1
        return V

    @property
    def has_coarse_energy(self) -> bool:
        """Whether ``energy(..., coarse=True)`` draws a coarser body (the mesh's coarser surface)."""
        image = self.term("image")
        return isinstance(image, ImageTerm) and image.surface is not None and image.surface.coarser is not None

    def term(self, name: str) -> EnergyTerm:
        """The energy term called ``name`` (KeyError naming the terms there are)."""
        for t in self.terms:
            if t.name == name:
                return t
        raise KeyError(f"no energy term {name!r}; the tracker has {[t.name for t in self.terms]}")

    def term_energy(self, name: str, poses: np.ndarray, obs: FrameObservation | None = None) -> np.ndarray:
        """(P,) term ``name`` of poses (P, D) before its weight (``obs`` where it reads the images)."""
        poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
        fk = forward_kinematics(self.model, poses)
        return self.term(name)(EnergyContext(self, obs, poses, fk))

    def pose_energy(self, obs: FrameObservation, poses: np.ndarray) -> np.ndarray:
        """Energies (P,) of poses (P, D) against one frame, as the tracker weighs them but without
        the motion-prior terms (which depend on the last frame): the image terms and the pose prior."""
        with self.without_motion_prior():
            return self.energy(obs, np.atleast_2d(np.asarray(poses, dtype=np.float64)))

    @contextlib.contextmanager
    def without_motion_prior(self):
        """A context in which the energy has no motion-prior terms (those with
        ``EnergyTerm.motion_prior``): the first frame's search, which has no previous frame."""
        was, self.motion_prior_on = self.motion_prior_on, False
        try:
            yield self
        finally:
            self.motion_prior_on = was

    def set_reference(self, centre: np.ndarray) -> None:
        """The pose (D,) the motion-prior terms of this frame's energy measure steps from."""
        q = self.joint_quats(centre[None])[0] if self.sampled_twists else None
        for t in self.terms:
            t.set_reference(self, centre, q)

    def joint_quats(self, poses: np.ndarray) -> np.ndarray:
        """(P, n, 4) rotations (w, x, y, z) of the sampled ball joints, :attr:`sampled_twists`."""
        return joint_quaternions(poses, self.sampled_twists, self.twist_pack)

    def moving_base(self, obs: FrameObservation, pose: np.ndarray, moving: np.ndarray):
        """The body of ``pose`` (D,) outside the ``moving`` (S,) segments, rendered once for a
        limb's annealing (by the image term, in its shape)."""
        t0 = time.perf_counter()
        pose = np.atleast_2d(np.asarray(pose, dtype=np.float64))
        image = self.term("image")
        assert isinstance(image, ImageTerm)  # the built-in term's name
        out = image.moving_base(EnergyContext(self, obs, pose, forward_kinematics(self.model, pose)), moving)
        self.timings["render_energy"] += time.perf_counter() - t0
        return out

    def _predict_from_keypoints(self, x_prev: np.ndarray, obs: FrameObservation, rng) -> np.ndarray | None:
        """Pose fitted to the keypoints triangulated in the tracker's cameras, from ``x_prev``; None when
        fewer than 6 matched points are seen by 2 views."""
        from vimocap.tracking.init import fit_pose_to_points, triangulate_keypoints

        X, _, used = triangulate_keypoints(self.cameras, obs.keypoints, min_confidence=1e-9,
                                           max_error_px=self.config.keypoint_max_error_px)
        ok = used.sum(axis=0) >= 2
        if ok.sum() < 6:
            return None
        t0 = time.perf_counter()
        assert self.keypoint_mapping is not None  # the prediction runs only with one
        fit = fit_pose_to_points(self.model, self.keypoint_mapping, X, ok, fit_scale=False, scale=1.0, headings=0,
                                 restarts=0, x0=x_prev, reference=x_prev, max_nfev=50, rng=rng)
        self.timings["keypoint_fit"] = self.timings.get("keypoint_fit", 0.0) + time.perf_counter() - t0
        return fit.pose

    def state(self) -> TrackerState:
        """A copy of what this tracker has learnt (:class:`TrackerState`)."""
        o = self.sensor_offsets
        return TrackerState(None if o is None else o.copy(), float(self.heading_offset), dict(self.timings))

    def restore(self, state: TrackerState) -> None:
        """Go on from ``state`` (a checkpoint's): the learnt offsets, heading and timings."""
        if state.sensor_offsets is not None:
            self.sensor_offsets = np.array(state.sensor_offsets, dtype=np.float64).reshape(-1, 3)
        self.heading_offset = float(state.heading_offset)
        for k, v in state.timings.items():
            self.timings[k] = float(v)

    def step(self, x_prev: np.ndarray, frame: FrameInput, rng) -> tuple[np.ndarray, float]:
        """One frame from the previous estimate; returns (pose (D,), energy).

        Hybrid mode: each particle carries, besides its pose, one orientation-noise hypothesis per
        tracking sensor, a rotation vector ``v_s`` with ``R_IS,particle = R_IS,measured exp(v_s)``,
        drawn from the vMF noise model (RMS angle ``orientation_sigma_deg``) and bounded to 3
        sigma per axis. The hypotheses are resampled and diffused with the active DoFs, so the
        image energy selects the sensor orientations within their noise along with the pose.

        With ``imu.offset_rate > 0`` the hypotheses are drawn around a learnt offset ``o_s`` instead
        of zero, and after the frame ``o_s <- o_s + offset_rate (v_s - o_s)`` with ``v_s`` the
        estimate's hypothesis (both bounded to 3 sigma per axis). Why: a strap turned against its
        nominal ``R_BS``, or an ``R_WI`` heading a degree off, is an error the sensor repeats every
        frame, while the images pull each frame's hypothesis only part of the way towards the
        truth; averaged over frames that pull finds the constant part (a bias estimate, as an
        inertial filter keeps for its gyroscopes). Likewise one heading hypothesis per particle,
        shared by all its sensors, ``R_WI <- Rz(h) R_WI`` (spread ``sigma``, drawn around the
        learnt ``heading_offset`` within 3 spreads, learnt at ``imu.heading_rate``, at most
        :data:`vimocap.tracking.modes.MAX_HEADING_OFFSET_DEG`): an ``R_WI`` heading a few degrees off turns every sensor
        alike, which the five together show far better than each alone (``imu.heading_rate > 0``;
        off by default: it corrects a heading error, but each frame's heading draws add noise
        where the heading is already right; the calibration's heading pass learns it in one
        pass before the tracking instead, docs/design.md §7). The offsets persist
        across calls (:attr:`sensor_offsets`, :attr:`heading_offset`).
        """
        rng = as_rng(rng)
        cfg = self.config
        mode = self.mode
        N = cfg.annealing.particles
        D = self.model.n_dofs
        mode.check_frame(frame)
        if frame.predicted is not None and np.shape(frame.predicted) != (D,):
            raise ValueError(f"frame.predicted: expected shape ({D},), got {np.shape(frame.predicted)}")
        layout = mode.layout(self, frame)
        KH = layout.extra
        project = mode.projection(self, frame, layout, x_prev)
        if frame.obs is None:
            # IMU only without video: the orientations alone
            pose, _ = project(x_prev[None], rng)
            return pose[0, :D], float("nan")
        x_pred = None
        if cfg.keypoint_prediction and frame.obs.keypoints is not None and self.keypoint_mapping is not None \
                and mode.keypoint_prediction:
            if frame.obs.keypoints.shape[1] != len(self.keypoint_mapping):
                raise ValueError(f"frame.obs.keypoints: {frame.obs.keypoints.shape[1]} keypoints per camera but the "
                                 f"keypoint mapping has {len(self.keypoint_mapping)}")
            x_pred = self._predict_from_keypoints(np.asarray(x_prev, dtype=np.float64), frame.obs, rng)
        centre = np.asarray(x_prev if x_pred is None else x_pred, dtype=np.float64)
        x0 = np.broadcast_to(centre, (N, D)).copy()
        x0[:, self.active] += rng.normal(size=(N, self.active.size)) * self.prior_std[self.active]
        x0, lower, upper, active = mode.extend(self, frame, layout, x0, self.lower, self.upper, self.active, rng)
        self.set_reference(centre)
        inner_before = self.timings["fk"] + self.timings["render_energy"] + self.timings["ik"]
        t0 = time.perf_counter()
        obs = frame.obs
        coarse = None
        if cfg.annealing.coarse_layers > 0 and self.has_coarse_energy:
            def coarse(x):
                return self.energy(obs, x[:, :D], coarse=True)
        res = anneal(lambda x: self.energy(obs, x[:, :D]), x0, cfg.annealing, rng, project=project,
                     lower=lower, upper=upper, active=active, coarse_energy=coarse)
        elapsed = time.perf_counter() - t0
        inner = self.timings["fk"] + self.timings["render_energy"] + self.timings["ik"] - inner_before
        # what is left of the annealing time: weighting, resampling and diffusion
        self.timings["resampling"] += elapsed - inner
        est = mode.learn(self, res.estimate if cfg.estimate == "mean" else res.best, layout)
        if mode.projects_estimate:
            est = project(est[None], rng)[0][0]
        noise = est[D:]
        est = est[:D]
        energy = float(self.energy(frame.obs, est[None])[0])
        if self.refinement.groups:
            def project_fixed(x, rng_):
                # the estimate's own sensor-noise hypotheses, held while one limb is refined
                out, feasible = project(np.concatenate([x, np.broadcast_to(noise, (x.shape[0], KH))], axis=1), rng_)
                return out[:, :D], feasible
            est, energy = self.refinement.refine(self, est, energy, frame.obs, rng,
                                                 project_fixed if mode.projects_estimate else None,
                                             predicted=frame.predicted)
        if x_pred is not None and mode.keeps_better_prediction:
            e_pred = float(self.energy(frame.obs, x_pred[None])[0])
            if e_pred < energy:
                est, energy = x_pred.copy(), e_pred
        return est, energy

    def search_limbs(self, x: np.ndarray, frame: FrameInput, rng, *, particles: int = 300,
                     layers: int = 6, hold: bool = True) -> tuple[np.ndarray, float]:
        """A global search of each limb group from anywhere within its joint limits, the rest of
        ``x`` held (the first frame: an arm tucked against the body is a local minimum that the
        diffusion does not leave); returns ``(pose, energy)``, never worse than ``x``. Needs
        ``refine.particles > 0`` (the groups). hold: the chest turns under the limbs hanging off
        it, which keep their world directions (:func:`vimocap.tracking.twist_moves.hold_children`),
        whatever ``refine_hold_children`` says: a trunk drawn anywhere would swing the arms off
        their silhouettes."""
        rng = as_rng(rng)
        x = np.asarray(x, dtype=np.float64)
        if frame.obs is None:
            raise ValueError("frame: the limb search needs image observations")
        project = None
        if self.mode.needs_imus:
            if frame.R_IS is None:
                raise ValueError("frame: mode 'hybrid' needs the tracking sensors' orientations R_IS")

            def project(p, rng_):
                t0 = time.perf_counter()
                res = reconstruct(self.split, p, frame.R_IS, R_WI=self.R_WI, reference=x)
                self.timings["ik"] += time.perf_counter() - t0
                return res.poses.reshape(-1, p.shape[1]), res.feasible.reshape(-1)
        e = float(self.energy(frame.obs, x[None])[0])
        return self.refinement.refine(self, x, e, frame.obs, rng, project, particles=particles, layers=layers,
                                      uniform=True, hold=hold)

    @property
    def limb_groups(self) -> list[np.ndarray]:
        """The DoFs of each refinement group, in refinement order (empty without refinement)."""
        return [g.dofs for g in self.refinement.groups]

    def track(self, frames: Iterable[FrameInput], x0: np.ndarray, rng=None, *, progress: bool = False,
              total: int | None = None) -> TrackResult:
        """Track every frame starting from the known pose ``x0`` (D,)."""
        rng = as_rng(rng)
        x = np.asarray(x0, dtype=np.float64).copy()
        if x.shape != (self.model.n_dofs,):
            raise ValueError(f"x0: expected shape ({self.model.n_dofs},), got {x.shape}")
        poses, energies = [], []
        it = frames
        if progress:
            from tqdm import tqdm

            it = tqdm(frames, total=total, desc=f"track ({self.config.mode})", unit="frame")
        t0 = time.perf_counter()
        for frame in it:
            x, e = self.step(x, frame, rng)
            poses.append(x.copy())
            energies.append(e)
        dt = time.perf_counter() - t0
        return TrackResult(np.array(poses), np.array(energies), dict(self.timings), len(poses), dt)

