"""The tracking modes as strategies (docs/design.md §6.2): what a particle holds, which DoFs are
sampled, how a particle is projected onto what the sensors say, and what is learnt after a frame.

- :class:`HybridMode` (the paper): the active DoFs are sampled, the passive ones come from the
  tracking sensors by inverse kinematics (:func:`vimocap.manifold.reconstruct`); each particle
  also carries its sensors' orientation-noise hypotheses (vMF) and, where learnt, one heading
  correction of ``R_WI``; after a frame the sensors' constant offsets and the heading are learnt.
- :class:`VideoMode`: every DoF is sampled, the images alone decide.
- :class:`ImuMode`: the joint angles come from the sensors alone (as OpenSense does); only the
  root translation is annealed against the video, where there is one.

A new mode is one subclass of :class:`TrackingMode` in :data:`MODE_CLASSES` (and its name in
:data:`vimocap.tracking.config.MODES`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from vimocap.geometry.euler import rot_z
from vimocap.geometry.rotations import exp_so3, log_so3
from vimocap.manifold.reconstruct import reconstruct
from vimocap.stats.orientation_noise import sample_rotation_noise

__all__ = ["ParticleLayout", "TrackingMode", "HybridMode", "VideoMode", "ImuMode", "MODE_CLASSES",
           "MAX_HEADING_OFFSET_DEG"]

#: The largest heading correction of ``R_WI`` the hybrid mode learns, degrees.
MAX_HEADING_OFFSET_DEG = 15.0

Projection = Callable[[np.ndarray, object], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class ParticleLayout:
    """The columns of a particle (N, width): the pose (``dofs`` columns, the model's DoF order),
    then with ``noise`` one rotation vector per tracking sensor (3 ``sensors`` columns, sensor
    frame, rad: ``R_IS,particle = R_IS,measured exp(v_s)``), then with ``heading`` one heading
    correction of ``R_WI`` (rad)."""

    dofs: int
    sensors: int = 0
    noise: bool = False
    heading: bool = False

    @property
    def noise_width(self) -> int:
        return 3 * self.sensors if self.noise else 0

    @property
    def extra(self) -> int:
        """Columns after the pose."""
        return self.noise_width + (1 if self.heading else 0)

    @property
    def width(self) -> int:
        return self.dofs + self.extra

    @property
    def heading_column(self) -> int:
        return self.dofs + self.noise_width

    def noise_of(self, x: np.ndarray) -> np.ndarray:
        """(N, S, 3) the noise rotation vectors of particles x (N, width)."""
        return x[:, self.dofs:self.dofs + self.noise_width].reshape(-1, self.sensors, 3)


class TrackingMode:
    """A tracking mode: the strategy the :class:`~vimocap.tracking.tracker.Tracker` follows per
    frame. needs_imus / needs_images: what a frame must hold; projects_estimate: the annealing's
    estimate is projected once more (the passive joints of the estimate's own draws); refines: the
    per-limb refinement runs; keypoint_prediction: the keypoint prediction may replace the start;
    keeps_better_prediction: the prediction is kept where its energy is lower than the estimate's."""

    name: ClassVar[str]
    needs_imus: ClassVar[bool] = False
    needs_images: ClassVar[bool] = True
    projects_estimate: ClassVar[bool] = True
    refines: ClassVar[bool] = True
    keypoint_prediction: ClassVar[bool] = True
    keeps_better_prediction: ClassVar[bool] = False

    def sampled_dofs(self, model, split) -> np.ndarray:
        """The DoFs the particles sample."""
        raise NotImplementedError

    def check_frame(self, frame) -> None:
        if self.needs_imus and frame.R_IS is None:
            raise ValueError(f"frame: mode {self.name!r} needs the tracking sensors' orientations R_IS")
        if self.needs_images and frame.obs is None:
            raise ValueError(f"frame: mode {self.name!r} needs image observations")

    def layout(self, tracker, frame) -> ParticleLayout:
        return ParticleLayout(tracker.model.n_dofs)

    def projection(self, tracker, frame, layout: ParticleLayout, x_prev: np.ndarray) -> Projection:
        """(x (N, width), rng) -> (projected x, (N,) feasible)."""
        return lambda x, rng_: (x, np.ones(x.shape[0], dtype=bool))

    def extend(self, tracker, frame, layout: ParticleLayout, x0, lower, upper, active, rng):
        """The layout's extra columns added to the initial particles x0 (N, D) and the bounds;
        returns (x0, lower, upper, active)."""
        return x0, lower, upper, active

    def learn(self, tracker, est: np.ndarray, layout: ParticleLayout) -> np.ndarray:
        """After the frame's annealing: what the mode learns from the estimate (width,); returns
        the estimate to project."""
        return est


class VideoMode(TrackingMode):
    name = "video"
    projects_estimate = False
    keeps_better_prediction = True

    def sampled_dofs(self, model, split) -> np.ndarray:
        return np.arange(model.n_dofs)


class ImuMode(TrackingMode):
    name = "imu"
    needs_imus = True
    needs_images = False
    refines = False
    keypoint_prediction = False

    def sampled_dofs(self, model, split) -> np.ndarray:
        return np.flatnonzero(~model.dof_is_rotation)

    def projection(self, tracker, frame, layout, x_prev) -> Projection:
        return _reconstruction(tracker, frame, layout, x_prev)


class HybridMode(TrackingMode):
    name = "hybrid"
    needs_imus = True

    def sampled_dofs(self, model, split) -> np.ndarray:
        return np.asarray(split.active_dofs)

    def layout(self, tracker, frame) -> ParticleLayout:
        imu = tracker.config.imu
        S = 0 if frame.R_IS is None else frame.R_IS.shape[0]
        noisy = np.deg2rad(imu.orientation_sigma_deg) > 0 and S > 0
        return ParticleLayout(tracker.model.n_dofs, S, noisy, noisy and imu.heading_rate > 0)

    def projection(self, tracker, frame, layout, x_prev) -> Projection:
        return _reconstruction(tracker, frame, layout, x_prev)

    def extend(self, tracker, frame, layout, x0, lower, upper, active, rng):
        if not layout.noise_width:
            return x0, lower, upper, active
        imu = tracker.config.imu
        sigma = np.deg2rad(imu.orientation_sigma_deg)
        N, S, K = x0.shape[0], layout.sensors, layout.noise_width
        bound = _noise_bound(layout, sigma)
        if tracker.sensor_offsets is None or tracker.sensor_offsets.shape != (S, 3):
            tracker.sensor_offsets = np.zeros((S, 3))
        o = tracker.sensor_offsets.reshape(K) if imu.offset_rate > 0 else np.zeros(K)
        draws = sample_rotation_noise(np.eye(3), sigma, size=(N, S), rng=rng)
        v0 = np.clip(o + log_so3(draws).reshape(N, K), o - bound, o + bound)
        x0 = np.concatenate([x0, v0], axis=1)
        lower, upper = np.concatenate([lower, o - bound]), np.concatenate([upper, o + bound])
        if layout.heading:
            hb = 3.0 * sigma
            h = tracker.heading_offset
            h0 = np.clip(h + rng.normal(size=(N, 1)) * sigma, h - hb, h + hb)
            x0 = np.concatenate([x0, h0], axis=1)
            lower = np.concatenate([lower, [h - hb]])
            upper = np.concatenate([upper, [h + hb]])
        return x0, lower, upper, np.concatenate([active, layout.dofs + np.arange(layout.extra)])

    def learn(self, tracker, est, layout) -> np.ndarray:
        imu = tracker.config.imu
        D, K, S = layout.dofs, layout.noise_width, layout.sensors
        if K and imu.offset_rate > 0:
            bound = _noise_bound(layout, np.deg2rad(imu.orientation_sigma_deg))
            o = tracker.sensor_offsets.reshape(K)
            tracker.sensor_offsets = np.clip(o + imu.offset_rate * (est[D:D + K] - o), -bound, bound).reshape(S, 3)
        if layout.heading:
            hmax = np.deg2rad(MAX_HEADING_OFFSET_DEG)
            h = tracker.heading_offset
            tracker.heading_offset = float(np.clip(h + imu.heading_rate * (est[layout.heading_column] - h),
                                                   -hmax, hmax))
            # the frame's pose under the learnt heading, not its own draw: the heading is one
            # constant of the recording, and a per-frame draw would turn every limb by its noise
            est = est.copy()
            est[layout.heading_column] = tracker.heading_offset
        return est


def _noise_bound(layout: ParticleLayout, sigma: float) -> np.ndarray:
    """(3 S,) the per-axis bound of the noise hypotheses: 3 sigma of the RMS angle spread over 3 axes."""
    return np.full(layout.noise_width, 3.0 * sigma / np.sqrt(3.0))


def _reconstruction(tracker, frame, layout: ParticleLayout, x_prev) -> Projection:
    """The projection onto the sensors' constraints: the passive joints by inverse kinematics of
    each particle's own sensor orientations (the measurement turned by its noise and heading)."""
    D = layout.dofs

    def project(x, rng_):
        t0 = time.perf_counter()
        if layout.noise:
            draws = frame.R_IS[None] @ exp_so3(layout.noise_of(x))
            if layout.heading:
                # Rz(h) R_WI as a turn of each draw in I: R_WI^T Rz(h) R_WI R_IS
                R_WI = tracker.R_WI
                draws = (R_WI.T @ rot_z(x[:, layout.heading_column]) @ R_WI)[:, None] @ draws
        else:
            draws = frame.R_IS
        res = reconstruct(tracker.split, x[:, :D], draws, R_WI=tracker.R_WI, reference=x_prev)
        tracker.timings["ik"] += time.perf_counter() - t0
        poses = res.poses.reshape(-1, D)
        out = np.concatenate([poses, x[:, D:]], axis=1) if layout.extra else poses
        return out, res.feasible.reshape(-1)

    return project


#: The modes by name.
MODE_CLASSES: dict[str, type[TrackingMode]] = {"hybrid": HybridMode, "video": VideoMode, "imu": ImuMode}
