"""The tracker's typed state (vimocap.tracking.tracker.TrackerState): what it learns while it tracks
(the sensors' offsets, the heading), checkpointed as a table and restored so that a resumed
tracker goes on exactly as the uninterrupted one."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
import tomli_w
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from _tracker_configs import bare
from vimocap.body import default_humanoid
from vimocap.body.fk import forward_kinematics
from vimocap.geometry.rotations import exp_so3
from vimocap.manifold.split import split_for_sensors
from vimocap.tracking.start import on_floor
from vimocap.tracking.tracker import FrameInput, Tracker, TrackerState
from vimocap.vision.camera import Camera
from vimocap.vision.energy import FrameObservation
from vimocap.vision.render import project_capsules, render_silhouettes

MODEL = default_humanoid()
NAMES = ["imu_pelvis", "imu_l_shank", "imu_r_shank"]


@settings(max_examples=40, deadline=None)
@given(arrays(np.float64, (3, 3), elements=st.floats(-0.2, 0.2)), st.floats(-0.3, 0.3),
       st.dictionaries(st.sampled_from(["fk", "ik", "render_energy"]), st.floats(0, 1e4), max_size=3),
       st.booleans())
def test_the_state_round_trips_through_toml(offsets, heading, timings, learnt):
    state = TrackerState(offsets if learnt else None, heading, timings)
    back = TrackerState.from_table(tomllib.loads(tomli_w.dumps(state.to_table(NAMES))), NAMES)
    assert back.heading_offset == heading and back.timings == timings
    if learnt:
        np.testing.assert_array_equal(back.sensor_offsets, offsets)
    else:
        assert back.sensor_offsets is None


def test_a_state_names_its_sensors():
    state = TrackerState(np.zeros((3, 3)), 0.0, {})
    with pytest.raises(ValueError, match="4 names for 3 learnt"):
        state.to_table(NAMES + ["imu_chest"])  # one name too many: refused
    table = state.to_table(NAMES)
    with pytest.raises(ValueError, match=r"no learnt offset for the tracking sensor\(s\) \['imu_chest'\]"):
        TrackerState.from_table(table, NAMES[:2] + ["imu_chest"])


def _scene():
    K = np.array([[90.0, 0.0, 60.0], [0.0, 90.0, 45.0], [0.0, 0.0, 1.0]])
    cams = [Camera.look_at(f"c{k}", 120, 90, K, [3.5 * np.cos(a), 3.5 * np.sin(a), 1.2], [0.0, 0.0, 0.9])
            for k, a in enumerate(2 * np.pi * np.arange(3) / 3)]
    rng = np.random.default_rng(2)
    sens = [(n, n.removeprefix("imu_"), exp_so3(rng.normal(size=3) * 0.2)) for n in NAMES]
    X = np.repeat(on_floor(MODEL, MODEL.zero_pose())[None], 5, axis=0)
    X[:, MODEL.dof_index("r_knee_y")] = np.linspace(0.0, 0.6, 5)
    R, _ = forward_kinematics(MODEL, X)
    turned = exp_so3(np.array([0.0, 0.0, 0.05]))  # a strap turned 3 degrees: something to learn
    R_IS = np.stack([R[:, MODEL.segment_index(s)] @ R_BS @ turned for _, s, R_BS in sens], axis=1)
    masks = render_silhouettes(project_capsules(MODEL, cams, X))
    frames = [FrameInput(FrameObservation(masks[i]), R_IS[i]) for i in range(len(X))]
    return cams, split_for_sensors(MODEL, sens), X, frames


def test_a_restored_tracker_goes_on_as_the_uninterrupted_one():
    cams, split, X, frames = _scene()
    cfg = bare(mode="hybrid", annealing={"particles": 30, "layers": 2}, imu={"offset_rate": 0.5})
    whole = Tracker(MODEL, cams, cfg, split=split)
    rng = np.random.default_rng(7)
    x = X[0]
    for f in frames[:3]:
        x, _ = whole.step(x, f, rng)
    state = whole.state()
    assert state.sensor_offsets is not None and np.abs(state.sensor_offsets).max() > 0
    table = tomllib.loads(tomli_w.dumps(state.to_table(NAMES)))
    resumed = Tracker(MODEL, cams, cfg, split=split)
    resumed.restore(TrackerState.from_table(table, NAMES))
    fresh = Tracker(MODEL, cams, cfg, split=split)  # the same frames without the learnt state
    rng_state = rng.bit_generator.state
    outs = []
    for trk in (whole, resumed, fresh):
        r = np.random.default_rng()
        r.bit_generator.state = rng_state
        y = x
        for f in frames[3:]:
            y, e = trk.step(y, f, r)
        outs.append((y, e, trk.state()))
    np.testing.assert_array_equal(outs[0][0], outs[1][0])
    assert outs[0][1] == outs[1][1]
    np.testing.assert_array_equal(outs[0][2].sensor_offsets, outs[1][2].sensor_offsets)
    assert not np.array_equal(outs[0][2].sensor_offsets, outs[2][2].sensor_offsets)
