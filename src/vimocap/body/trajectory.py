"""Pose trajectories: poses over time, resampling (slerp per joint) and looping.

Convention: ``times`` are seconds from the first frame (``times[0] = 0``), strictly increasing;
``poses`` (T, D) are pose vectors of one model, identified by ``dof_names``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from vimocap.body.fk import joint_rotation
from vimocap.body.joint_angles import joint_angles, joint_angles_sequence
from vimocap.body.model import BodyModel
from vimocap.geometry.quaternions import matrix_to_quat, quat_slerp, quat_to_matrix

logger = logging.getLogger(__name__)

__all__ = ["PoseTrajectory", "resample", "loop_to_duration"]


@dataclass(frozen=True, eq=False)
class PoseTrajectory:
    """A motion: poses (T, D) at times (T,) seconds, for the model whose DoFs are ``dof_names``.

    loop: the clip is cyclic (DeepMimic ``"Loop": "wrap"``): the last frame is the first frame's
    pose moved on by one cycle (root displacement and turn).
    source: where it came from (file name), for messages.
    """

    poses: np.ndarray
    times: np.ndarray
    dof_names: tuple[str, ...]
    loop: bool = False
    source: str = ""

    def __post_init__(self) -> None:
        poses = np.array(self.poses, dtype=np.float64)
        times = np.array(self.times, dtype=np.float64)
        names = tuple(self.dof_names)
        if poses.ndim != 2 or poses.shape[1] != len(names):
            raise ValueError(f"poses: expected shape (T, {len(names)}) (one column per DoF name), got {poses.shape}")
        if times.shape != (poses.shape[0],):
            raise ValueError(f"times: expected shape ({poses.shape[0]},) (one per pose), got {times.shape}")
        if not (np.all(np.isfinite(poses)) and np.all(np.isfinite(times))):
            raise ValueError("poses/times: expected finite values")
        if times.size and (times[0] != 0.0 or np.any(np.diff(times) <= 0)):
            raise ValueError(f"times: expected strictly increasing seconds starting at 0, got {times[:5].tolist()}...")
        poses.setflags(write=False)
        times.setflags(write=False)
        object.__setattr__(self, "poses", poses)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "dof_names", names)
        object.__setattr__(self, "loop", bool(self.loop))

    @property
    def n_frames(self) -> int:
        return int(self.poses.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return float(self.times[-1]) if self.times.size else 0.0

    @property
    def frame_rate(self) -> float:
        """Mean frames per second (nan for fewer than 2 frames)."""
        return (self.n_frames - 1) / self.duration if self.n_frames > 1 else math.nan

    def check_model(self, model: BodyModel) -> None:
        """Raise ValueError unless the trajectory's DoF names are the model's."""
        if tuple(model.dof_names) != self.dof_names:
            diff = sorted(set(model.dof_names) ^ set(self.dof_names))
            raise ValueError(
                f"trajectory {self.source!r}: its DoFs do not match model {model.name!r} "
                f"(D {len(self.dof_names)} vs {model.n_dofs}; differing names: {diff[:6]})"
            )


def _interpolate(model: BodyModel, poses: np.ndarray, times: np.ndarray, t_new: np.ndarray) -> np.ndarray:
    i1 = np.clip(np.searchsorted(times, t_new, side="right"), 1, len(times) - 1)
    i0 = i1 - 1
    u = np.clip((t_new - times[i0]) / (times[i1] - times[i0]), 0.0, 1.0)
    out = poses[i0] + u[:, None] * (poses[i1] - poses[i0])  # translations and hinges: linear
    for info in model.joints:
        if info.type == "hinge":
            continue
        rd = info.rotation_dofs
        q = matrix_to_quat(joint_rotation(model, poses, info.segment))
        R = quat_to_matrix(quat_slerp(q[i0], q[i1], u))
        # back to angles, on the branch nearest the linear blend (continuous, unwrapped like the input)
        out[:, rd] = joint_angles(model, info.segment, R, reference=out[:, rd])
    return out


def resample(model: BodyModel, traj: PoseTrajectory, rate_hz: float, duration: float | None = None) -> PoseTrajectory:
    """Resample to ``rate_hz`` frames per second (slerp of every 3-DoF joint's rotation, linear
    for hinges and root translation).

    duration: seconds to cover (default the trajectory's); longer than the clip needs a looping
    clip (it is extended by :func:`loop_to_duration` first). Frames at ``k / rate_hz`` for
    ``k = 0 .. floor(duration * rate_hz)``.
    """
    traj.check_model(model)
    rate = float(rate_hz)
    if not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"rate_hz: expected a positive frame rate, got {rate_hz!r}")
    if traj.n_frames < 2:
        raise ValueError(f"traj: expected at least 2 frames to resample, got {traj.n_frames}")
    dur = traj.duration if duration is None else float(duration)
    if not (math.isfinite(dur) and dur >= 0):
        raise ValueError(f"duration: expected a non-negative number of seconds, got {duration!r}")
    if dur > traj.duration + 1e-12:
        traj = loop_to_duration(model, traj, dur)
    n = int(math.floor(dur * rate + 1e-9)) + 1
    t_new = np.arange(n) / rate
    poses = _interpolate(model, traj.poses, traj.times, t_new)
    return PoseTrajectory(poses, t_new, traj.dof_names, traj.loop, traj.source)


def _heading(R: np.ndarray) -> np.ndarray:
    """Heading angle about world z of the x axis of rotations (..., 3, 3)."""
    return np.arctan2(R[..., 1, 0], R[..., 0, 0])


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def loop_to_duration(model: BodyModel, traj: PoseTrajectory, duration: float) -> PoseTrajectory:
    """Repeat a looping clip until it covers ``duration`` seconds.

    Each cycle starts where the previous one ended: the root is moved on by the horizontal
    displacement and the turn about world z between the first and the last frame (the
    DeepMimic convention for ``"wrap"`` clips), applied cumulatively. The first frame of each
    repetition is dropped (it coincides with the previous cycle's last frame).
    """
    traj.check_model(model)
    if not traj.loop:
        raise ValueError(f"traj: {traj.source or 'trajectory'} is not a looping clip (loop=False); cannot extend it")
    if traj.n_frames < 2:
        raise ValueError(f"traj: expected at least 2 frames to loop, got {traj.n_frames}")
    dur = float(duration)
    cycle = traj.duration
    n_cycles = max(1, int(math.ceil(dur / cycle - 1e-9)))
    root = model.joints[0]
    rdofs, tdofs = root.rotation_dofs, root.dofs[:3]
    R_root = joint_rotation(model, traj.poses, 0)
    p_root = traj.poses[:, tdofs] + root.centre
    dpsi = float(_heading(R_root[-1]) - _heading(R_root[0]))
    Rz = _rot_z(dpsi)
    # horizontal rigid motion taking frame 0's root to the last frame's: p -> Rz (p - a) + b
    a = p_root[0] * np.array([1.0, 1.0, 0.0])
    b = p_root[-1] * np.array([1.0, 1.0, 0.0])
    poses, times = [traj.poses], [traj.times]
    G_R, G_t = np.eye(3), np.zeros(3)  # cumulative transform p -> G_R p + G_t
    for c in range(1, n_cycles):
        G_R, G_t = Rz @ G_R, Rz @ (G_t - a) + b
        P = np.array(traj.poses[1:], copy=True)
        p_new = p_root[1:] @ G_R.T + G_t
        P[:, tdofs] = p_new - root.centre
        R_new = G_R @ R_root[1:]
        # root angles continuous across cycles (a turning clip keeps turning)
        P[:, rdofs] = joint_angles_sequence(model, 0, R_new, initial=poses[-1][-1, rdofs])
        poses.append(P)
        times.append(traj.times[1:] + c * cycle)
    P = np.concatenate(poses)
    t = np.concatenate(times)
    return PoseTrajectory(P, t, traj.dof_names, True, traj.source)
