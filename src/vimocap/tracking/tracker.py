"""Per-frame tracking: hybrid (the paper), video-only and IMU-only (DESIGN.md section 6).

- ``hybrid``: particles sample only the active DoFs; each particle carries its own sensor
  orientations, drawn from the vMF noise model around the measurements (and resampled and
  diffused with the pose, bounded to 3 sigma), and gets its passive joints from
  :func:`vimocap.manifold.reconstruct`, so no particle leaves the IMU constraints by more than
  the sensor noise. Weighted by the image energy.
- ``video``: every DoF is sampled; image energy only.
- ``imu``: the passive joints come from the measured orientations alone (as OpenSense
  does); where there is video, the root translation is annealed against it.

The motion prior is a Gaussian random walk around the previous estimate (per-DoF spread
``TrackerConfig.prior_std_*``); the first frame starts from a known pose. With
``TrackerConfig.prior_weight > 0`` the energy also gets that prior as a term,
``prior_weight * mean_d ((x_d - x_prev_d) / prior_std_d)^2`` over the sampled DoFs, so the
annealing does not drift where the images are ambiguous.

Pose prior (``TrackerConfig.neutral_weight > 0``): the energy also gets
``neutral_weight * mean_j (wrap(tau_j - c_j) / neutral_std)^2`` over the sampled ball joints with a
bone (``neutral_dofs="twist"``), ``tau_j`` the twist of joint j about its bone in the swing-twist
split of its rotation (:func:`vimocap.tracking.twist_moves.twist_angles`) and ``c_j`` its centre
(``TrackerConfig.twist_centres``, 0 where not given); or ``mean_d (x_d / neutral_std)^2`` over
every sampled joint angle but the root's (``"all"``). The images leave some rotations nearly
free — the twist of a straight arm about its own axis, the head inside its small capsule — and
without a pull the annealing lets them wander; where the images do decide, a few hundredths of
energy do not move the estimate. An Euler angle would not do: for a raised arm, a half turn about
the bone reads as small changes spread over all three angles.

Twist motion prior (``TrackerConfig.twist_motion_weight > 0``): the energy also gets
``twist_motion_weight * mean_j g_j rho(d_j / s_j)`` over the sampled ball joints named in
``TrackerConfig.twist_motion_std`` (pairs (joint, s_j in rad)): ``d_j`` the joint's turn about its
bone since the frame's reference pose (the previous estimate, or the keypoint prediction), the
twist of ``R_J,ref^T R_J`` (:func:`vimocap.tracking.twist_moves.twist_steps`, defined whatever the
swing, an arm raised overhead included); ``rho(z) = c^2 z^2 / (c^2 + z^2)``, quadratic for small
steps and at most ``c^2`` (``twist_motion_cap``), so a turn the images ask for (a twist move, a
fast dance turn) is never barred; ``g_j = max(cos(hinge), 0)^2`` of the hinge hanging off the
joint in the reference pose (the elbow under the shoulder, ``twist_motion_hinge``; 1 where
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
from vimocap.geometry.euler import rot_z
from vimocap.geometry.rotations import exp_so3, log_so3
from vimocap.manifold.reconstruct import reconstruct
from vimocap.manifold.split import ManifoldSplit
from vimocap.stats.orientation_noise import sample_rotation_noise
from vimocap.tracking.annealing import AnnealingConfig, _reflect, anneal
from vimocap.tracking.twist_moves import (bone_axes, hold_children, joint_quaternions, pack_twist_joints,
                                         twist_about_bone, twist_from_quaternions, twist_joints, twist_steps,
                                         wrap_angle)
from vimocap.vision.energy import (EnergyWeights, FrameObservation, MovingBase, image_energy, image_energy_moving,
                                   keypoint_energy, moving_base)
from vimocap.vision.keypoints import KeypointMapping
from vimocap.vision.camera import project_to_cameras
from vimocap.vision.render import project_capsules

log = logging.getLogger(__name__)

__all__ = ["MODES", "TrackerConfig", "FrameInput", "TrackResult", "Tracker", "limb_groups", "twist_dofs"]

MODES = ("hybrid", "video", "imu")

#: The largest heading correction of ``R_WI`` the tracker learns (:meth:`Tracker.step`), degrees.
MAX_HEADING_OFFSET_DEG = 15.0


@dataclass(frozen=True)
class TrackerConfig:
    """mode: hybrid | video | imu. orientation_sigma_deg: the tracking sensors' RMS noise (vMF).
    prior_std_*: per-frame random-walk spread of translations (m), the root orientation and the
    other joints (rad). estimate: "mean" (weighted mean of the last layer) or "best".
    prior_weight: weight of the motion-prior energy term (0: none; see the module docstring).
    keypoint_prediction: predict each frame's pose from the keypoints (module docstring);
    keypoint_max_error_px: the triangulation's outlier threshold in working pixels.
    refine_particles, refine_layers, refine_spread: limb refinement after each frame's annealing
    (0 particles: off; see :func:`limb_groups`): a small annealing per limb over that limb's DoFs
    alone, started ``refine_spread`` prior spreads around the estimate, or from a jump
    (:meth:`Tracker._best_start`): twist_candidates turns of a ball joint about its bone
    (:mod:`vimocap.tracking.twist_moves`; the twist of a straight arm drifts unseen, and local
    diffusion does not bring it back when the elbow bends) and global_candidates draws anywhere
    within the limits (a limb lost for a few frames), taken where the energy falls by the
    fraction candidate_margin (0 candidates: off). refine_hold_children: while a spine joint (the
    chest) is refined, the ball joints hanging off it (neck, shoulders) counter-turn so that the
    limbs keep their world directions (:func:`vimocap.tracking.twist_moves.hold_children`): the
    chest is then judged by where it puts the shoulders and the head, not by dragging the arms
    off their silhouettes.
    neutral_weight, neutral_std, neutral_dofs, twist_centres: the pose prior (module docstring):
    weight, spread (rad), what it holds ("twist": each sampled ball joint's twist about its own
    bone, about its centre in ``twist_centres``, pairs (joint name, rad), 0 for the joints not
    named; "twist_euler": the Euler angles nearest each bone at rest (:func:`twist_dofs`), about 0,
    as before the swing-twist measure (the heading search keeps it); "all": every joint angle but
    the root's, about the rest pose). twist_motion_weight, twist_motion_std, twist_motion_hinge,
    twist_motion_cap: the twist motion prior (module docstring): weight; per joint its per-frame
    spread, pairs (joint name, rad), joints not named not held; whether a bent hinge below a joint
    frees its twist; the robust cap (in spreads).
    offset_rate: hybrid mode, how fast each tracking sensor's constant orientation offset is
    learnt from the images (see :meth:`Tracker.step`; 0: off, every frame's noise hypotheses
    are drawn around the measurement); heading_rate: likewise for one heading correction of
    ``R_WI`` shared by all sensors (0: off)."""

    mode: str = "hybrid"
    annealing: AnnealingConfig = field(default_factory=AnnealingConfig)
    weights: EnergyWeights = field(default_factory=EnergyWeights)
    orientation_sigma_deg: float = 2.5
    prior_std_translation: float = 0.03
    prior_std_root: float = 0.05
    prior_std_joint: float = 0.08
    estimate: str = "mean"
    prior_weight: float = 0.0
    keypoint_prediction: bool = False
    keypoint_max_error_px: float = 3.0
    neutral_weight: float = 0.0
    neutral_std: float = 0.5
    twist_motion_weight: float = 0.0
    twist_motion_std: tuple = ()
    twist_motion_hinge: bool = True
    twist_motion_cap: float = 2.0
    neutral_dofs: str = "twist"
    twist_centres: tuple = ()
    refine_particles: int = 0
    refine_layers: int = 4
    refine_spread: float = 2.0
    twist_candidates: int = 12
    global_candidates: int = 0
    refine_hold_children: bool = False
    candidate_margin: float = 0.05
    offset_rate: float = 0.0
    heading_rate: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode: expected one of {MODES}, got {self.mode!r}")
        if self.estimate not in ("mean", "best"):
            raise ValueError(f"estimate: expected 'mean' or 'best', got {self.estimate!r}")
        if self.orientation_sigma_deg < 0:
            raise ValueError(f"orientation_sigma_deg: expected >= 0, got {self.orientation_sigma_deg}")
        if not self.prior_weight >= 0:
            raise ValueError(f"prior_weight: expected >= 0, got {self.prior_weight}")
        if self.neutral_dofs not in ("twist", "twist_euler", "all"):
            raise ValueError(f"neutral_dofs: expected 'twist', 'twist_euler' or 'all', got {self.neutral_dofs!r}")
        try:
            centres = [(str(n), float(c)) for n, c in self.twist_centres]
        except (TypeError, ValueError):
            raise ValueError(f"twist_centres: expected pairs (joint name, radians), got {self.twist_centres!r}") from None
        if not all(np.isfinite(c) for _, c in centres):
            raise ValueError(f"twist_centres: expected finite angles, got {self.twist_centres!r}")
        object.__setattr__(self, "twist_centres", tuple(centres))
        if not (self.neutral_weight >= 0 and self.neutral_std > 0):
            raise ValueError(f"neutral_weight, neutral_std: expected >= 0 and > 0, got {self.neutral_weight}, "
                             f"{self.neutral_std}")
        off_or_ok = self.refine_particles == 0 or (self.refine_particles >= 2 and self.refine_layers >= 1)
        if self.refine_particles < 0 or not off_or_ok:
            raise ValueError(f"refine_particles, refine_layers: expected 0 (off) or >= 2 particles and >= 1 layer, got "
                             f"{self.refine_particles}, {self.refine_layers}")
        if not self.refine_spread > 0:
            raise ValueError(f"refine_spread: expected > 0, got {self.refine_spread}")
        for f in ("twist_candidates", "global_candidates"):
            v = getattr(self, f)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"{f}: expected a non-negative integer, got {v!r}")
        if not 0.0 <= self.candidate_margin < 1.0:
            raise ValueError(f"candidate_margin: expected a fraction in [0, 1), got {self.candidate_margin}")
        if not self.twist_motion_weight >= 0:
            raise ValueError(f"twist_motion_weight: expected >= 0, got {self.twist_motion_weight}")
        if not self.twist_motion_cap > 0:
            raise ValueError(f"twist_motion_cap: expected > 0, got {self.twist_motion_cap}")
        try:
            steps = [(str(n), float(c)) for n, c in self.twist_motion_std]
        except (TypeError, ValueError):
            raise ValueError(f"twist_motion_std: expected pairs (joint name, radians), got "
                             f"{self.twist_motion_std!r}") from None
        if not all(np.isfinite(c) and c > 0 for _, c in steps):
            raise ValueError(f"twist_motion_std: expected finite spreads > 0, got {self.twist_motion_std!r}")
        object.__setattr__(self, "twist_motion_std", tuple(steps))
        if not self.keypoint_max_error_px > 0:
            raise ValueError(f"keypoint_max_error_px: expected > 0, got {self.keypoint_max_error_px}")
        for f in ("offset_rate", "heading_rate"):
            r = getattr(self, f)
            if isinstance(r, bool) or not isinstance(r, (int, float, np.floating)) or not 0.0 <= r <= 1.0:
                raise ValueError(f"{f}: expected a fraction in [0, 1], got {r!r}")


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


def _subtree_segments(model: BodyModel, roots: set) -> set:
    """The segments of the subtrees rooted at the segments ``roots`` (themselves included)."""
    out, stack = set(), list(roots)
    while stack:
        sgm = stack.pop()
        if sgm in out:
            continue
        out.add(sgm)
        stack.extend(j.segment for j in model.joints if j.parent_segment == sgm)
    return out


def _limb_subtrees(model: BodyModel) -> list[tuple[np.ndarray, set]]:
    """The refinement groups, each as (its DoFs, the segments it moves): the root translation, each
    spine joint's own DoFs (3-DoF joints from the root that branch: the chest; its subtree follows
    rigidly), then every DoF of the subtree of each joint hanging off that trunk (neck, shoulders,
    hips)."""
    joints = model.joints
    n_kids = {j.segment: sum(1 for jj in joints if jj.parent_segment == j.segment) for j in joints}
    trunk = {joints[0].segment}
    seg = joints[0].segment
    while True:
        spine = [j for j in joints if j.parent_segment == seg and j.rotation_dofs.size >= 3 and n_kids[j.segment] >= 2]
        if len(spine) != 1:
            break
        seg = spine[0].segment
        trunk.add(seg)
    root = joints[0]
    out = [(np.array([int(d) for d in root.dofs if not model.dof_is_rotation[d]], dtype=np.int64),
            _subtree_segments(model, {root.segment}))]
    out += [(np.array(j.dofs, dtype=np.int64), _subtree_segments(model, {j.segment}))
            for j in joints[1:] if j.segment in trunk]
    for j in joints[1:]:
        if j.parent_segment not in trunk or j.segment in trunk:
            continue
        segs = _subtree_segments(model, {j.segment})
        dofs = sorted({int(d) for jj in joints if jj.segment in segs for d in jj.dofs})
        out.append((np.array(dofs, dtype=np.int64), segs))
    return out


def limb_groups(model: BodyModel, sampled: np.ndarray) -> list[np.ndarray]:
    """DoF groups for the per-limb refinement, in refinement order: the root translation, the
    spine joints (the chest), then for each joint hanging off the trunk (neck, shoulders, hips of
    the humanoid) the ``sampled`` DoFs of its whole subtree.

    Why: the image energy is nearly a sum over limbs, but the annealing weighs whole particles,
    so a particle with a good left arm and a bad right one is lost with both; per limb, with the
    rest held, the images decide each limb alone (the partitioned sampling of MacCormick and
    Isard, as a last stage of each frame's annealing)."""
    sampled = np.asarray(sampled, dtype=np.int64)
    groups = [np.intersect1d(dofs, sampled) for dofs, _ in _limb_subtrees(model)]
    return [g for g in groups if g.size]


class Tracker:
    """Tracks a body model through frames with the configured mode.

    cameras: the cameras at the working resolution of the observations. split: the
    active/passive split (hybrid and imu modes). R_WI: IMU frame to world. keypoint_mapping: how
    the observations' keypoints map to model points (needed for the keypoint term).
    """

    def __init__(self, model: BodyModel, cameras: Sequence, config: TrackerConfig, split: ManifoldSplit | None = None,
                 R_WI=None, *, keypoint_mapping: KeypointMapping | None = None):
        if config.mode in ("hybrid", "imu") and split is None:
            raise ValueError(f"split: mode {config.mode!r} needs the active/passive split of the tracking sensors")
        self.model = model
        self.cameras = list(cameras)
        self.config = config
        self.split = split
        self.R_WI = np.eye(3) if R_WI is None else np.asarray(R_WI, dtype=np.float64)
        D = model.n_dofs
        std = np.full(D, config.prior_std_joint)
        std[~model.dof_is_rotation] = config.prior_std_translation
        std[model.joints[0].rotation_dofs] = config.prior_std_root
        self.prior_std = std
        if config.mode == "hybrid":
            self.active = np.asarray(split.active_dofs)
        elif config.mode == "video":
            self.active = np.arange(D)
        else:
            self.active = np.flatnonzero(~model.dof_is_rotation)
        root = set(model.joints[0].dofs.tolist())
        self._neutral = np.zeros(0, dtype=np.int64)
        self._twist_prior: list = []
        self._twist_joints = twist_joints(model)
        act = set(self.active.tolist())
        # the sampled ball joints' twists, computed once per energy call for both twist terms
        self._active_twists = [tj for tj in self._twist_joints if set(tj.dofs.tolist()) <= act]
        self._twist_pack = pack_twist_joints(self._active_twists)
        self._twist_bones = self._twist_pack[2]
        steps = dict(config.twist_motion_std)
        self._motion_idx = np.array([k for k, tj in enumerate(self._active_twists) if tj.name in steps], dtype=np.int64)
        self._motion_std = np.array([steps[self._active_twists[k].name] for k in self._motion_idx])
        # the hinge hanging off each held joint (the elbow under the shoulder), -1 where none
        self._motion_hinge = np.full(self._motion_idx.size, -1, dtype=np.int64)
        if config.twist_motion_hinge:
            for i, k in enumerate(self._motion_idx):
                seg = model.joint(self._active_twists[k].name).segment
                hinges = [j.rotation_dofs[0] for j in model.joints
                          if j.parent_segment == seg and j.rotation_dofs.size == 1]
                if len(hinges) == 1:
                    self._motion_hinge[i] = hinges[0]
        self._motion_gain = np.ones(self._motion_idx.size)
        self._q_ref: np.ndarray | None = None
        self._motion_prior_on = True
        if config.neutral_dofs == "twist":
            centres = dict(config.twist_centres)
            self._twist_prior = [(tj, float(centres.get(tj.name, 0.0))) for tj in self._active_twists]
            self._twist_centres = np.array([c for _, c in self._twist_prior])
        else:
            held = set(twist_dofs(model).tolist()) if config.neutral_dofs == "twist_euler" else set(range(D))
            self._neutral = np.array([d for d in self.active if model.dof_is_rotation[d] and d not in root
                                      and d in held], dtype=np.int64)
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
        self._site_seg = np.array([model.segment_index(st.segment) for st in model.sites], dtype=np.int64)
        self._site_pos = np.array([st.position for st in model.sites]).reshape(-1, 3)
        self._x_prev: np.ndarray | None = None
        #: (S, 3) the tracking sensors' learnt orientation offsets (rotation vectors, sensor
        #: frame, rad; :meth:`step`), or None before the first hybrid frame
        self.sensor_offsets: np.ndarray | None = None
        #: the learnt correction of the IMU frame's heading, rad (:meth:`step`): the tracking
        #: runs with ``R_WI <- Rz(heading_offset) @ R_WI``
        self.heading_offset: float = 0.0
        # per-limb refinement groups, with the capsules each moves (None: all; the rest is drawn
        # once per group) and whether it runs through the hybrid projection (a leg under shank and
        # foot sensors holds passive DoFs; arms and head are on no IMU chain)
        self.limb_groups: list[np.ndarray] = []
        self._group_moving: list[np.ndarray | None] = []
        self._group_on_chain: list[bool] = []
        self._group_twists: list[list] = []
        self._group_holds: list = []  # (parent, children) for a chest-like group, else None
        if config.refine_particles and config.mode != "imu":
            chains = set()
            if split is not None and config.mode == "hybrid":
                chains = {int(d) for g in split.groups for a in (g.dofs, g.before, g.between1, g.between2, g.after)
                          for d in a}
            cap_seg = model.capsule_arrays()[0]
            for dofs, segs in _limb_subtrees(model):
                g = np.intersect1d(dofs, self.active)
                if not g.size:
                    continue
                mv = np.isin(cap_seg, sorted(segs))
                self.limb_groups.append(g)
                self._group_moving.append(None if mv.all() else mv)
                on_chain = bool(set(dofs.tolist()) & chains)
                self._group_on_chain.append(on_chain)
                # a twist move is made on the group's own DoFs; through the hybrid projection it
                # would be undone by the passive joints
                in_g = set(g.tolist())
                self._group_twists.append([] if on_chain else
                                          [tj for tj in self._twist_joints if set(tj.dofs.tolist()) <= in_g])
                self._group_holds.append(None if on_chain else self._held_children(g))

    # ------------------------------------------------------------------ energy
    def _energy(self, obs: FrameObservation, poses: np.ndarray, moving: np.ndarray | None = None,
                base: MovingBase | None = None) -> np.ndarray:
        """Energies (P,) of poses (P, D); ``moving``: (K,) capsule flags when the poses differ only
        in those capsules (:func:`vimocap.vision.energy.image_energy_moving`), with ``base`` the
        held capsules already rendered (:meth:`_moving_base`)."""
        t0 = time.perf_counter()
        fk = forward_kinematics(self.model, poses)
        t1 = time.perf_counter()
        proj = project_capsules(self.model, self.cameras, fk=fk)
        if moving is None:
            V = image_energy(proj, obs, self.config.weights)
        else:
            V = image_energy_moving(proj, obs, moving, self.config.weights, base=base)
        w = self.config.weights
        if obs.keypoints is not None and w.keypoints > 0 and self.keypoint_mapping is not None:
            V = V + w.keypoints * self._keypoint_energy(fk, obs.keypoints)
        cfg = self.config
        neutral = cfg.neutral_weight > 0 and (self._neutral.size or self._twist_prior)
        motion = (cfg.twist_motion_weight > 0 and self._motion_prior_on and self._q_ref is not None
                  and self._motion_idx.size)
        q = self._joint_quats(poses) if (neutral and self._twist_prior) or motion else None
        if neutral:
            V = V + cfg.neutral_weight * self._neutral_term(poses, q)
        if cfg.prior_weight > 0 and self._motion_prior_on and self._x_prev is not None:
            z = (poses[:, self.active] - self._x_prev[self.active]) / self.prior_std[self.active]
            V = V + cfg.prior_weight * np.mean(z * z, axis=1)
        if motion:
            V = V + cfg.twist_motion_weight * self._twist_motion_term(poses, q)
        t2 = time.perf_counter()
        self.timings["fk"] += t1 - t0
        self.timings["render_energy"] += t2 - t1
        return V

    def pose_energy(self, obs: FrameObservation, poses: np.ndarray) -> np.ndarray:
        """Energies (P,) of poses (P, D) against one frame, as the tracker weighs them but without
        the motion-prior terms (which depend on the last frame): the image terms and the pose prior."""
        with self.without_motion_prior():
            return self._energy(obs, np.atleast_2d(np.asarray(poses, dtype=np.float64)))

    @contextlib.contextmanager
    def without_motion_prior(self):
        """A context in which the energy has no motion-prior terms (``prior_weight``,
        ``twist_motion_weight``): the first frame's search, which has no previous frame."""
        was, self._motion_prior_on = self._motion_prior_on, False
        try:
            yield self
        finally:
            self._motion_prior_on = was

    def _set_reference(self, centre: np.ndarray) -> None:
        """The pose (D,) the motion-prior terms of this frame's energy measure steps from."""
        self._x_prev = centre
        self._q_ref = self._joint_quats(centre[None])[0] if self._active_twists else None
        h = self._motion_hinge
        self._motion_gain = np.where(h >= 0, np.maximum(np.cos(centre[np.maximum(h, 0)]), 0.0) ** 2, 1.0)

    def _joint_quats(self, poses: np.ndarray) -> np.ndarray:
        """(P, n, 4) rotations (w, x, y, z) of the sampled ball joints, ``_active_twists``."""
        return joint_quaternions(poses, self._active_twists, self._twist_pack)

    def _neutral_term(self, poses: np.ndarray, q: np.ndarray | None = None) -> np.ndarray:
        """(P,) the pose prior's mean squared deviation (module docstring), before its weight;
        ``q``: :meth:`_joint_quats` of ``poses`` where already computed."""
        if self._twist_prior:
            q = self._joint_quats(poses) if q is None else q
            z = wrap_angle(twist_from_quaternions(q, self._twist_bones) - self._twist_centres)
        else:
            z = poses[:, self._neutral]
        z = z / self.config.neutral_std
        return np.mean(z * z, axis=1)

    def _twist_motion_term(self, poses: np.ndarray, q: np.ndarray | None = None) -> np.ndarray:
        """(P,) the twist motion prior's robust mean squared step (module docstring), before its
        weight: each named joint's turn about its bone since the frame's reference pose
        (:func:`~vimocap.tracking.twist_moves.twist_steps`), over its spread."""
        q = self._joint_quats(poses) if q is None else q
        k = self._motion_idx
        z = twist_steps(q[:, k], self._q_ref[k], self._twist_bones[k]) / self._motion_std
        z2 = z * z
        c2 = self.config.twist_motion_cap ** 2
        return np.mean(self._motion_gain * (c2 * z2 / (c2 + z2)), axis=1)

    def _moving_base(self, obs: FrameObservation, pose: np.ndarray, moving: np.ndarray) -> MovingBase:
        """The capsules of ``pose`` (D,) outside ``moving``, rendered once for a limb's annealing."""
        t0 = time.perf_counter()
        proj = project_capsules(self.model, self.cameras, np.asarray(pose)[None])
        out = moving_base(proj, obs, moving, self.config.weights)
        self.timings["render_energy"] += time.perf_counter() - t0
        return out

    def _keypoint_energy(self, fk, keypoints: np.ndarray) -> np.ndarray:
        """(P,) keypoint term for FK results ((P, S, 3, 3), (P, S, 3)) against keypoints (C, J, 3)."""
        mapping = self.keypoint_mapping
        if keypoints.shape[1] != len(mapping):
            raise ValueError(f"obs.keypoints: {keypoints.shape[1]} keypoints per camera but the keypoint mapping has "
                             f"{len(mapping)} ({mapping.names})")
        R, p = fk
        sites = p[:, self._site_seg] + np.einsum("pkij,kj->pki", R[:, self._site_seg], self._site_pos)
        pts = mapping.model_points(np.concatenate([p, sites], axis=1))  # (P, J, 3)
        uv = project_to_cameras(self.cameras, pts)  # (P, C, J, 2)
        return keypoint_energy(uv, keypoints, self.config.weights.keypoint_tau)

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
        fit = fit_pose_to_points(self.model, self.keypoint_mapping, X, ok, fit_scale=False, scale=1.0, headings=0,
                                 restarts=0, x0=x_prev, reference=x_prev, max_nfev=50, rng=rng)
        self.timings["keypoint_fit"] = self.timings.get("keypoint_fit", 0.0) + time.perf_counter() - t0
        return fit.pose

    def step(self, x_prev: np.ndarray, frame: FrameInput, rng) -> tuple[np.ndarray, float]:
        """One frame from the previous estimate; returns (pose (D,), energy).

        Hybrid mode: each particle carries, besides its pose, one orientation-noise hypothesis per
        tracking sensor, a rotation vector ``v_s`` with ``R_IS,particle = R_IS,measured exp(v_s)``,
        drawn from the vMF noise model (RMS angle ``orientation_sigma_deg``) and bounded to 3
        sigma per axis. The hypotheses are resampled and diffused with the active DoFs, so the
        image energy selects the sensor orientations within their noise along with the pose.

        With ``offset_rate > 0`` the hypotheses are drawn around a learnt offset ``o_s`` instead
        of zero, and after the frame ``o_s <- o_s + offset_rate (v_s - o_s)`` with ``v_s`` the
        estimate's hypothesis (both bounded to 3 sigma per axis). Why: a strap turned against its
        nominal ``R_BS``, or an ``R_WI`` heading a degree off, is an error the sensor repeats every
        frame, while the images pull each frame's hypothesis only part of the way towards the
        truth; averaged over frames that pull finds the constant part (a bias estimate, as an
        inertial filter keeps for its gyroscopes). Likewise one heading hypothesis per particle,
        shared by all its sensors, ``R_WI <- Rz(h) R_WI`` (spread ``sigma``, drawn around the
        learnt ``heading_offset`` within 3 spreads, learnt at ``heading_rate``, at most
        :data:`MAX_HEADING_OFFSET_DEG`): an ``R_WI`` heading a few degrees off turns every sensor
        alike, which the five together show far better than each alone (``heading_rate > 0``;
        off by default: on the benchmark sessions it corrects most of a 6 deg heading error
        but adds a little noise where the heading was right). The offsets persist
        across calls (:attr:`sensor_offsets`, :attr:`heading_offset`).
        """
        rng = as_rng(rng)
        cfg = self.config
        N = cfg.annealing.particles
        D = self.model.n_dofs
        if cfg.mode in ("hybrid", "imu") and frame.R_IS is None:
            raise ValueError(f"frame: mode {cfg.mode!r} needs the tracking sensors' orientations R_IS")
        if cfg.mode in ("hybrid", "video") and frame.obs is None:
            raise ValueError(f"frame: mode {cfg.mode!r} needs image observations")
        if frame.predicted is not None and np.shape(frame.predicted) != (D,):
            raise ValueError(f"frame.predicted: expected shape ({D},), got {np.shape(frame.predicted)}")
        sigma = np.deg2rad(cfg.orientation_sigma_deg)
        noisy = cfg.mode == "hybrid" and sigma > 0
        S = 0 if frame.R_IS is None else frame.R_IS.shape[0]
        learn = noisy and cfg.offset_rate > 0
        turn = noisy and cfg.heading_rate > 0
        K = 3 * S if noisy else 0  # noise dimensions appended to the particle state
        KH = K + 1 if turn else K  # and the shared heading hypothesis

        def project(x, rng_):
            if cfg.mode == "video":
                return x, np.ones(x.shape[0], dtype=bool)
            t0 = time.perf_counter()
            if noisy:
                v = x[:, D:D + K].reshape(-1, S, 3)
                draws = frame.R_IS[None] @ exp_so3(v)
                if turn:
                    # Rz(h) R_WI as a turn of each draw in I: R_WI^T Rz(h) R_WI R_IS
                    draws = (self.R_WI.T @ rot_z(x[:, D + K]) @ self.R_WI)[:, None] @ draws
            else:
                draws = frame.R_IS
            res = reconstruct(self.split, x[:, :D], draws, R_WI=self.R_WI, reference=x_prev)
            self.timings["ik"] += time.perf_counter() - t0
            out = np.concatenate([res.poses.reshape(-1, D), x[:, D:]], axis=1) if KH else res.poses.reshape(-1, D)
            return out, res.feasible.reshape(-1)

        if frame.obs is None:
            # IMU only without video: the orientations alone
            pose, _ = project(x_prev[None], rng)
            return pose[0, :D], float("nan")
        x_pred = None
        if (cfg.keypoint_prediction and frame.obs.keypoints is not None and self.keypoint_mapping is not None
                and cfg.mode != "imu"):
            if frame.obs.keypoints.shape[1] != len(self.keypoint_mapping):
                raise ValueError(f"frame.obs.keypoints: {frame.obs.keypoints.shape[1]} keypoints per camera but the "
                                 f"keypoint mapping has {len(self.keypoint_mapping)}")
            x_pred = self._predict_from_keypoints(np.asarray(x_prev, dtype=np.float64), frame.obs, rng)
        centre = np.asarray(x_prev if x_pred is None else x_pred, dtype=np.float64)
        x0 = np.broadcast_to(centre, (N, D)).copy()
        x0[:, self.active] += rng.normal(size=(N, self.active.size)) * self.prior_std[self.active]
        lower, upper, active = self.lower, self.upper, self.active
        if K:
            bound = np.full(K, 3.0 * sigma / np.sqrt(3.0))
            if self.sensor_offsets is None or self.sensor_offsets.shape != (S, 3):
                self.sensor_offsets = np.zeros((S, 3))
            o: np.ndarray = self.sensor_offsets.reshape(K) if learn else np.zeros(K)
            draws = sample_rotation_noise(np.eye(3), sigma, size=(N, S), rng=rng)
            v0 = np.clip(o + log_so3(draws).reshape(N, K), o - bound, o + bound)
            x0 = np.concatenate([x0, v0], axis=1)
            lower, upper = np.concatenate([lower, o - bound]), np.concatenate([upper, o + bound])
            if turn:
                hb = 3.0 * sigma
                h0 = np.clip(self.heading_offset + rng.normal(size=(N, 1)) * sigma,
                             self.heading_offset - hb, self.heading_offset + hb)
                x0 = np.concatenate([x0, h0], axis=1)
                lower = np.concatenate([lower, [self.heading_offset - hb]])
                upper = np.concatenate([upper, [self.heading_offset + hb]])
            active = np.concatenate([active, D + np.arange(KH)])
        self._set_reference(centre)
        inner_before = self.timings["fk"] + self.timings["render_energy"] + self.timings["ik"]
        t0 = time.perf_counter()
        res = anneal(lambda x: self._energy(frame.obs, x[:, :D]), x0, cfg.annealing, rng, project=project,
                     lower=lower, upper=upper, active=active)
        elapsed = time.perf_counter() - t0
        inner = self.timings["fk"] + self.timings["render_energy"] + self.timings["ik"] - inner_before
        # what is left of the annealing time: weighting, resampling and diffusion
        self.timings["resampling"] += elapsed - inner
        est = res.estimate if cfg.estimate == "mean" else res.best
        if learn:
            o = self.sensor_offsets.reshape(K)
            self.sensor_offsets = np.clip(o + cfg.offset_rate * (est[D:D + K] - o), -bound, bound).reshape(S, 3)
        if turn:
            hmax = np.deg2rad(MAX_HEADING_OFFSET_DEG)
            self.heading_offset = float(np.clip(self.heading_offset + cfg.heading_rate * (est[D + K] - self.heading_offset),
                                                -hmax, hmax))
            # the frame's pose under the learnt heading, not its own draw: the heading is one
            # constant of the recording, and a per-frame draw would turn every limb by its noise
            est = est.copy()
            est[D + K] = self.heading_offset
        if cfg.mode != "video":
            est = project(est[None], rng)[0][0]
        noise = est[D:]
        est = est[:D]
        energy = float(self._energy(frame.obs, est[None])[0])
        if self.limb_groups:
            def project_fixed(x, rng_):
                # the estimate's own sensor-noise hypotheses, held while one limb is refined
                out, feasible = project(np.concatenate([x, np.broadcast_to(noise, (x.shape[0], KH))], axis=1), rng_)
                return out[:, :D], feasible
            est, energy = self._refine_limbs(est, energy, frame.obs, rng,
                                             None if cfg.mode == "video" else project_fixed,
                                             predicted=frame.predicted)
        if x_pred is not None and cfg.mode == "video":
            e_pred = float(self._energy(frame.obs, x_pred[None])[0])
            if e_pred < energy:
                est, energy = x_pred.copy(), e_pred
        return est, energy

    def _refine_limbs(self, est: np.ndarray, energy: float, obs: FrameObservation, rng, project=None, *,
                      particles: int | None = None, layers: int | None = None,
                      uniform: bool = False, hold: bool = False,
                      predicted: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """Per limb group, a small annealing over its DoFs with the rest of ``est`` held; a limb's
        result is kept where it lowers the energy (see :func:`limb_groups`). ``project``: the
        hybrid projection (D-dim particles), for groups on an IMU chain (a knee between a passive
        hip and a shank sensor). uniform: start the group's particles anywhere within its joint
        limits (the first frame's search) instead of ``refine_spread`` prior spreads around
        ``est``; its particles end round several poses, whose weighted mean may be none of them,
        so the best particle is tried too (the dance's raised arm: 49 -> 31 mm). hold: the
        chest's group holds its children's world directions even in the uniform search."""
        cfg = self.config
        ann = AnnealingConfig(particles=particles or cfg.refine_particles, layers=layers or cfg.refine_layers,
                              survival_rate=cfg.annealing.survival_rate, diffusion=cfg.annealing.diffusion,
                              diffusion_decay=cfg.annealing.diffusion_decay, min_std=cfg.annealing.min_std)
        t0 = time.perf_counter()
        inner_before = self.timings["fk"] + self.timings["render_energy"] + self.timings["ik"]
        # the uniform search holds the limbs where asked to; the per-frame refinement where configured
        hold = hold or (cfg.refine_hold_children and not uniform)
        for g, on_chain, mv, twists, held in zip(self.limb_groups, self._group_on_chain, self._group_moving,
                                                 self._group_twists, self._group_holds):
            # outside the group's subtree every particle holds est's pose: its capsules are drawn once
            base = None if mv is None else self._moving_base(obs, est, mv)
            centre = est if uniform else self._best_start(obs, est, g, twists, on_chain, mv, base, rng, predicted)
            x0 = np.broadcast_to(centre, (ann.particles, est.size)).copy()
            if uniform:
                lo = np.where(np.isfinite(self.lower[g]), self.lower[g], est[g] - np.pi)
                hi = np.where(np.isfinite(self.upper[g]), self.upper[g], est[g] + np.pi)
                if not self.model.dof_is_rotation[g].all():  # translations: around the estimate
                    lo = np.where(self.model.dof_is_rotation[g], lo, est[g] - 0.2)
                    hi = np.where(self.model.dof_is_rotation[g], hi, est[g] + 0.2)
                x0[1:, g] = rng.uniform(lo, hi, size=(ann.particles - 1, g.size))
            else:
                x0[1:, g] += rng.normal(size=(ann.particles - 1, g.size)) * (cfg.refine_spread * self.prior_std[g])
            x0 = _reflect(x0, self.lower, self.upper)
            if held is not None and hold:  # never on an IMU chain (see __init__)
                def pj(x, rng_, held=held, ref=centre):
                    # the trunk turns under the limbs: they keep their world directions
                    return hold_children(x, held[0], held[1], ref, self.lower, self.upper)
            else:
                pj = project if on_chain else None
            res = anneal(lambda x, mv=mv, base=base: self._energy(obs, x, mv, base), x0, ann, rng, project=pj,
                         lower=self.lower, upper=self.upper, active=g)
            # a uniform start may end round several poses: the best particle is tried as well
            cands = ([res.estimate] if cfg.estimate == "mean" else []) + (
                [res.best] if uniform or cfg.estimate != "mean" else [])
            for cand in cands:
                if pj is not None:
                    cand = pj(cand[None], rng)[0][0]
                e = float(self._energy(obs, cand[None])[0])
                if e < energy:
                    est, energy = cand, e
        inner = self.timings["fk"] + self.timings["render_energy"] + self.timings["ik"] - inner_before
        self.timings["resampling"] += time.perf_counter() - t0 - inner
        return est, energy

    @property
    def _group_held(self) -> list:
        """Per limb group, what its per-frame refinement holds (``refine_hold_children``), or None."""
        return [h if self.config.refine_hold_children else None for h in self._group_holds]

    def _held_children(self, g: np.ndarray):
        """(parent, children) when group ``g`` is one ball joint's own three DoFs (a spine joint:
        the chest) with sampled ball joints hanging off its segment (neck, shoulders); else None."""
        joints = {tj.name: tj for tj in self._twist_joints}
        parent = next((tj for tj in joints.values() if sorted(tj.dofs.tolist()) == sorted(g.tolist())), None)
        if parent is None:
            return None
        seg = self.model.joint(parent.name).segment
        act = set(self.active.tolist())
        kids = [joints[j.name] for j in self.model.joints if j.parent_segment == seg and j.name in joints
                and set(joints[j.name].dofs.tolist()) <= act]
        return (parent, kids) if kids else None

    def _best_start(self, obs: FrameObservation, est: np.ndarray, g: np.ndarray, twists, on_chain: bool, moving,
                    base, rng, predicted: np.ndarray | None = None) -> np.ndarray:
        """The start of one limb group's refinement: ``est``, or the best of its jumps where that
        lowers the energy by the fraction ``candidate_margin``: each ball joint of ``twists`` turned
        about its bone to ``twist_candidates`` evenly spaced angles, and ``global_candidates``
        draws of the group's DoFs anywhere within their limits (a limb lost behind the body is
        found again; off the IMU chains only, as the hybrid projection would undo the draws)."""
        cfg = self.config
        cands = [est[None]]
        if twists and cfg.twist_candidates >= 2:
            phi = np.linspace(-np.pi, np.pi, cfg.twist_candidates, endpoint=False)
            phi = phi[np.abs(phi) > 1e-12]
            for tj in twists:
                cands.append(twist_about_bone(np.broadcast_to(est, (phi.size, est.size)), tj, phi, self.lower,
                                              self.upper))
        if (cfg.global_candidates and not on_chain and self.model.dof_is_rotation[g].all()
                and np.isfinite(self.lower[g]).all() and np.isfinite(self.upper[g]).all()):
            x = np.broadcast_to(est, (cfg.global_candidates, est.size)).copy()
            x[:, g] = rng.uniform(self.lower[g], self.upper[g], size=(cfg.global_candidates, g.size))
            cands.append(x)
        if predicted is not None and not on_chain:
            p = est.copy()
            p[g] = np.clip(predicted[g], self.lower[g], self.upper[g])
            cands.append(p[None])
        if len(cands) == 1:
            return est
        X = np.concatenate(cands)
        E = self._energy(obs, X, moving, base)
        k = int(np.argmin(E))
        # a straight limb looks the same at every twist: pixel noise alone must not turn it
        return X[k] if E[k] < E[0] * (1.0 - cfg.candidate_margin) else est

    def search_limbs(self, x: np.ndarray, frame: FrameInput, rng, *, particles: int = 300,
                     layers: int = 6, hold: bool = True) -> tuple[np.ndarray, float]:
        """A global search of each limb group from anywhere within its joint limits, the rest of
        ``x`` held (the first frame: an arm tucked against the body is a local minimum that the
        diffusion does not leave); returns ``(pose, energy)``, never worse than ``x``. Needs
        ``refine_particles > 0`` (the groups). hold: the chest turns under the limbs hanging off
        it, which keep their world directions (:func:`vimocap.tracking.twist_moves.hold_children`),
        whatever ``refine_hold_children`` says: a trunk drawn anywhere would swing the arms off
        their silhouettes."""
        rng = as_rng(rng)
        x = np.asarray(x, dtype=np.float64)
        if frame.obs is None:
            raise ValueError("frame: the limb search needs image observations")
        project = None
        if self.config.mode == "hybrid":
            if frame.R_IS is None:
                raise ValueError("frame: mode 'hybrid' needs the tracking sensors' orientations R_IS")

            def project(p, rng_):
                t0 = time.perf_counter()
                res = reconstruct(self.split, p, frame.R_IS, R_WI=self.R_WI, reference=x)
                self.timings["ik"] += time.perf_counter() - t0
                return res.poses.reshape(-1, p.shape[1]), res.feasible.reshape(-1)
        e = float(self._energy(frame.obs, x[None])[0])
        return self._refine_limbs(x, e, frame.obs, rng, project, particles=particles, layers=layers, uniform=True,
                                  hold=hold)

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

