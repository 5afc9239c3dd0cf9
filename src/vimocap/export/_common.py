"""Shared helpers of the exporters: the result argument, output paths, a uniform frame timeline."""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vimocap.results.format import TrackingResult, load_result

logger = logging.getLogger(__name__)

__all__ = ["as_result", "check_output_path", "check_increasing_times", "Timeline", "uniform_timeline", "UNIFORM_TOL"]

#: Frame intervals within this fraction of the median interval count as uniformly spaced.
UNIFORM_TOL = 0.01
#: Frame rate assumed for a result with a single frame and no frame rate of its own.
SINGLE_FRAME_RATE_HZ = 30.0


def as_result(result) -> TrackingResult:
    """A :class:`TrackingResult`, or a RESULT folder path loaded with :func:`load_result`.

    Raises ValueError for a missing folder and for a result without frames."""
    if isinstance(result, (str, os.PathLike)):
        p = Path(result)
        if not p.exists():
            raise ValueError(f"result: RESULT folder {str(p)!r} not found")
        result = load_result(p)
    if not isinstance(result, TrackingResult):
        raise ValueError(f"result: expected a TrackingResult or a RESULT folder path, got {type(result).__name__}")
    if result.frames < 1:
        where = f" ({result.folder})" if result.folder is not None else ""
        raise ValueError(f"result{where}: has no frames; nothing to export")
    if result.model is None:
        raise ValueError("result: has no body model; the exporters need one")
    return result


def check_output_path(path, name: str = "path") -> Path:
    """The output file path; ValueError (naming ``name``) when its folder does not exist or it names a folder."""
    if path is None or str(path) == "":
        raise ValueError(f"{name}: expected an output file path, got none")
    p = Path(path)
    folder = p.parent if str(p.parent) else Path(".")
    if not folder.is_dir():
        raise ValueError(f"{name}: output folder {str(folder)!r} does not exist (create it first)")
    if p.is_dir():
        raise ValueError(f"{name}: {str(p)!r} is a folder; expected a file name")
    return p


def check_increasing_times(times, what: str) -> np.ndarray:
    """``times`` (T,) s as float64 if they strictly increase; else ValueError naming the first
    duplicate or step back and ``what`` is refused (a table with two rows of one time, or time going
    back, is read wrong or refused by OpenSim and by spreadsheets' plots alike)."""
    t = np.asarray(times, dtype=np.float64)
    dt = np.diff(t)
    bad = np.flatnonzero(~(dt > 0))
    if bad.size:
        k = int(bad[0])
        kind = "a duplicate time" if dt[k] == 0 else "time going back" if dt[k] < 0 else "a time that is not a number"
        raise ValueError(f"result: arrays['times'] must increase; times[{k + 1}] = {t[k + 1]!r} after "
                         f"times[{k}] = {t[k]!r} ({kind}, {bad.size} such frame(s)): refusing to write {what}")
    return t


@dataclass(frozen=True, eq=False)
class Timeline:
    """Frames on a uniform timeline: ``times = t0 + arange(T) / rate_hz`` (s), ``poses`` (T, D)
    (the model's DoF order, metres / radians), ``joints`` (T, J, 3) in ``W``, metres.
    ``resampled``: True when the result's frames were not uniformly spaced and were resampled."""

    t0: float
    rate_hz: float
    poses: np.ndarray
    joints: np.ndarray
    resampled: bool

    @property
    def times(self) -> np.ndarray:
        return self.t0 + np.arange(self.poses.shape[0]) / self.rate_hz

    @property
    def frames(self) -> int:
        return int(self.poses.shape[0])


def _single_rate(result: TrackingResult) -> float:
    fps = result.fps
    return float(fps) if math.isfinite(fps) and fps > 0 else SINGLE_FRAME_RATE_HZ


def uniform_timeline(result: TrackingResult, tol: float = UNIFORM_TOL) -> Timeline:
    """The result's frames on a uniform timeline, for formats that store only a frame rate (BVH, C3D).

    Frames whose intervals are all within ``tol`` of the median interval are taken as they are,
    at the mean rate. Otherwise (dropped frames) the poses are resampled at the median rate
    (:func:`vimocap.body.resample`: slerp per joint), the joints recomputed by forward
    kinematics, and a warning is logged. A single frame gets ``result.fps`` (else 30 Hz).
    """
    from vimocap.body.fk import joint_positions
    from vimocap.body.trajectory import PoseTrajectory, resample

    times = np.asarray(result.times, dtype=np.float64)
    poses = np.asarray(result.poses)
    joints = np.asarray(result.arrays["joints"])
    T = times.shape[0]
    if T == 1:
        return Timeline(float(times[0]), _single_rate(result), poses, joints, False)
    dt = np.diff(times)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0))
        raise ValueError(f"result: arrays['times'] must increase; times[{k + 1}] = {times[k + 1]!r} "
                         f"<= times[{k}] = {times[k]!r}")
    med = float(np.median(dt))
    if float(np.max(np.abs(dt - med))) <= tol * med:
        rate = (T - 1) / float(times[-1] - times[0])
        return Timeline(float(times[0]), rate, poses, joints, False)
    rate = 1.0 / med
    traj = PoseTrajectory(poses, times - times[0], result.model.dof_names, False, "result")
    traj = resample(result.model, traj, rate)
    logger.warning("result frames are not uniformly spaced (intervals %.6g..%.6g s): resampled %d frames to %d "
                   "at %.6g Hz", float(dt.min()), float(dt.max()), T, traj.n_frames, rate)
    return Timeline(float(times[0]), rate, traj.poses, joint_positions(result.model, traj.poses), True)
