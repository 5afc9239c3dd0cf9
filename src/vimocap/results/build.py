"""Building a :class:`~vimocap.results.TrackingResult` from poses: joint positions and the virtual
sensor orientations of every session sensor (``R_IS = R_WI^T R_WB(pose) R_BS``)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from vimocap.body.fk import forward_kinematics, joint_positions
from vimocap.body.model import BodyModel
from vimocap.geometry.quaternions import matrix_to_quat
from vimocap.results.format import TrackingResult

__all__ = ["virtual_sensor_orientations", "build_result", "truth_result"]


def virtual_sensor_orientations(model: BodyModel, poses, segments: Sequence[str], R_BS, R_WI=None) -> np.ndarray:
    """(T, n, 3, 3) ``R_IS`` of sensors on ``segments`` (n,) with ``R_BS`` (n, 3, 3) for poses (T, D).

    Convention: ``R_WI @ R_IS = R_WB @ R_BS``; ``R_WI`` None is the identity."""
    R_BS = np.asarray(R_BS, dtype=np.float64).reshape(-1, 3, 3)
    if R_BS.shape[0] != len(segments):
        raise ValueError(f"R_BS: expected {len(segments)} rotations (one per segment), got {R_BS.shape[0]}")
    R_WI = np.eye(3) if R_WI is None else np.asarray(R_WI, dtype=np.float64)
    R, _ = forward_kinematics(model, np.atleast_2d(poses))
    idx = [model.segment_index(s) for s in segments]
    return np.einsum("ji,tnjk,nkl->tnil", R_WI, R[:, idx], R_BS)


def build_result(model: BodyModel, poses, times, frame_index, *, session: str, mode: str, sensor_names: Sequence[str],
                 sensor_roles: Sequence[str], segments: Sequence[str], R_BS, R_WI=None, energies=None,
                 complete: bool = True, seconds: float = 0.0, config: Mapping | None = None,
                 timings: Mapping | None = None, details: Mapping | None = None) -> TrackingResult:
    """A result for poses (T, D) at ``times`` (T,) with the virtual orientations of every sensor."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, model.n_dofs)
    T = poses.shape[0]
    R_WI = np.eye(3) if R_WI is None else np.asarray(R_WI, dtype=np.float64)
    R_BS = np.asarray(R_BS, dtype=np.float64).reshape(-1, 3, 3)
    if T:
        R_IS = virtual_sensor_orientations(model, poses, segments, R_BS, R_WI)
        q = matrix_to_quat(R_IS)
        joints = joint_positions(model, poses)
    else:
        q = np.zeros((0, len(segments), 4))
        joints = np.zeros((0, len(model.joint_position_names), 3))
    arrays = {
        "times": np.asarray(times, dtype=np.float64),
        "frame_index": np.asarray(frame_index, dtype=np.int64),
        "poses": poses,
        "dof_names": np.array(model.dof_names, dtype=str),
        "energies": np.full(T, np.nan) if energies is None else np.asarray(energies, dtype=np.float64),
        "joint_names": np.array(model.joint_position_names, dtype=str),
        "joints": joints,
        "sensor_names": np.array(list(sensor_names), dtype=str),
        "sensor_roles": np.array(list(sensor_roles), dtype=str),
        "q_IS_virtual_wxyz": q,
        "R_WI": R_WI,
        "R_BS": R_BS,
    }
    return TrackingResult(session=session, mode=mode, model=model, arrays=arrays, complete=complete, seconds=seconds,
                          config=config or {}, timings=timings or {}, details=details or {})


def truth_result(session_folder, *, mode: str = "hybrid") -> TrackingResult:
    """The ground truth of a synthetic session as a result (the reference camera's frames, true
    ``R_WI`` and ``R_BS``): an oracle for tests, exporters and reports."""
    from vimocap.session.io import load_session, load_subject_model

    session = load_session(session_folder)
    assert session.folder is not None  # load_session sets it
    if session.ground_truth is None:
        raise ValueError(f"{session.folder}: the session has no [ground_truth] (only synthetic sessions do)")
    model = load_subject_model(session)
    with np.load(session.path(session.ground_truth.arrays), allow_pickle=False) as z:
        poses, times = z["poses_ref"], z["frame_times_ref"]
        names = [str(n) for n in z["sensor_names"]]
        R_BS, R_WI = z["R_BS"], z["R_WI"]
    entries = [session.imu(n) for n in names]
    return build_result(model, poses, times, np.arange(len(times)), session=str(Path(session.folder).resolve()),
                        mode=mode, sensor_names=names, sensor_roles=[e.role for e in entries],
                        segments=[e.segment for e in entries], R_BS=R_BS, R_WI=R_WI,
                        details={"source": "ground truth"})
