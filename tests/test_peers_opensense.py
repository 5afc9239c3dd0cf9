"""The OpenSense peer (benchmarks/peers.py): the minimal OpenSim model built in W (Z up) from a
vimocap body model, fed exact virtual-sensor orientations, gives back the segment rotations."""

from __future__ import annotations

import sys
import tempfile
import types
from pathlib import Path

import numpy as np
import pytest

opensim = pytest.importorskip("opensim", reason="the opensim package (the bench extra: pip install -e '.[bench]') is not installed")

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import peers

from vimocap.body.fk import forward_kinematics, joint_positions
from vimocap.body.humanoid import default_humanoid
from vimocap.geometry import exp_so3
from vimocap.geometry.rotations import geodesic_angle
from vimocap.sensors import default_placement


def test_convention_opensim_model_in_w_recovers_sensed_segments():
    m = default_humanoid()
    pl = list(default_placement(m))
    rng = np.random.default_rng(3)
    T = 4
    poses = np.zeros((T, m.n_dofs))
    rot = m.dof_is_rotation
    poses[:, rot] = rng.uniform(-0.3, 0.3, size=(T, int(rot.sum())))
    poses[:, [m.dof_names.index("r_knee_y"), m.dof_names.index("l_knee_y")]] = 0.6
    poses[:, :3] = [0.1, 0.2, 1.0]
    R_WB, _ = forward_kinematics(m, poses)
    R_WI = exp_so3(np.array([0.0, 0.0, 0.3]))  # the IMU frame's heading differs from W's
    segs = [q.segment for q in pl]
    R_BS = np.array([q.R_BS for q in pl])
    R_IS = np.stack([R_WI.T @ R_WB[:, m.segment_index(s)] @ R_BS[i] for i, s in enumerate(segs)], axis=1)
    inp = types.SimpleNamespace(sensor_names=segs, sensor_segments=segs, R_BS=R_BS, R_IS=R_IS, R_WI=R_WI,
                                frame_times=np.arange(T) * 0.04)
    with tempfile.TemporaryDirectory() as tmp:
        R, P = peers.opensense_ik(m, inp, list(range(len(segs))), Path(tmp))
    err = np.rad2deg(geodesic_angle(R, R_WB))  # (T, S)
    sensed = [m.segment_index(s) for s in segs]
    assert err[:, sensed].max() < 0.1
    unsensed = [k for k in range(m.n_segments) if k not in sensed]
    assert err[:, unsensed].max() > 5.0  # no sensor: OpenSim leaves them at their default (the test can see it)
    J = peers.positions_from_segments(m, R, P)
    Jt = joint_positions(m, poses)
    names = list(m.joint_position_names)
    on_sensed = [names.index(n) for n in ("r_knee", "r_ankle", "l_knee", "l_ankle", "r_elbow", "r_hand", "chest")]

    def rr(X):
        return X - X[:, :1]

    assert 1000.0 * np.abs(rr(J)[:, on_sensed] - rr(Jt)[:, on_sensed]).max() < 1.0
