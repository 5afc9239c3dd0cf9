"""The heading search's inputs and energies (issue #22's cheaper calibration): the observations of
picked frames only (``SessionInputs.observations_at``), every heading of a frame reconstructed
in one call, and ``on_floor`` on a batch of poses, each against the plain per-item reference."""

from __future__ import annotations

import numpy as np
import pytest
from _sessions import synced_synthetic_session
from hypothesis import given, settings
from hypothesis import strategies as st

from vimocap.body.humanoid import default_humanoid
from vimocap.geometry.euler import rot_z
from vimocap.session.inputs import InputConfig, load_inputs


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    from vimocap.synth import SynthConfig

    return synced_synthetic_session(SynthConfig(body="capsules", duration=2.0, cameras=4, width=160, height=96, fps=25.0, seed=5),
                                    tmp_path_factory.mktemp("heading") / "s")


def test_observations_at_gives_what_observations_gives_for_those_frames(session):
    inputs = load_inputs(session, InputConfig(working_width=80))
    every = list(inputs.observations())
    assert inputs.keypoint_tracks is not None  # the swap fix across the 4 views runs on both paths
    pick = [0, 3, 4, len(every) - 1]
    some = list(inputs.observations_at(pick))
    assert len(some) == len(pick)
    for i, o in zip(pick, some):
        assert np.array_equal(o.masks, every[i].masks)
        assert np.array_equal(o.edge_dt, every[i].edge_dt)
        assert np.array_equal(o.keypoints, every[i].keypoints, equal_nan=True)
    assert not np.array_equal(some[0].masks, some[-1].masks)  # the frames differ: the check can fail


@pytest.mark.parametrize("frames", [[3, 1], [2, 2], [-1, 0], [0, 10_000]])
def test_observations_at_refuses_frames_not_increasing_or_outside(session, frames):
    inputs = load_inputs(session, InputConfig(working_width=80))
    with pytest.raises(ValueError, match="frames: expected increasing frame indices"):
        inputs.observations_at(frames)


def test_one_call_for_every_heading_equals_one_call_per_heading(session):
    """R_WI R_IS with R_WI = Rz(h) tilt per heading equals R_IS pre-multiplied, R_WI = I."""
    from vimocap.manifold.reconstruct import reconstruct
    from vimocap.manifold.split import split_for_sensors

    inputs = load_inputs(session, InputConfig(working_width=80))
    split = split_for_sensors(inputs.model, inputs.tracking_sensors())
    rng = np.random.default_rng(0)
    x0 = inputs.model.zero_pose()
    x0[:3] = (0.2, -0.1, 0.9)
    x0[3:] = rng.normal(0.0, 0.2, x0.size - 3)
    tilt = rot_z(0.0) @ np.array([[1.0, 0, 0], [0, np.cos(0.02), -np.sin(0.02)], [0, np.sin(0.02), np.cos(0.02)]])
    headings = np.deg2rad(np.arange(-180.0, 180.0, 7.5))
    R_IS = inputs.R_IS[5, inputs.tracking]
    ref = np.array([reconstruct(split, x0[None], R_IS, R_WI=rot_z(h) @ tilt).poses[0] for h in headings])
    batch = reconstruct(split, np.repeat(x0[None], headings.size, axis=0),
                        (rot_z(headings) @ tilt)[:, None] @ R_IS[None]).poses
    assert np.abs(batch - ref).max() < 1e-9
    assert np.abs(ref[0] - ref[10]).max() > 1e-3  # the headings give different poses: the check can fail


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 6), st.floats(-0.5, 0.5), st.integers(0, 2**31 - 1))
def test_on_floor_of_a_batch_is_on_floor_of_each_pose(n, floor_z, seed):
    from vimocap.body.fk import joint_positions
    from vimocap.tracking.start import on_floor

    model = default_humanoid()
    rng = np.random.default_rng(seed)
    X = np.tile(model.zero_pose(), (n, 1))
    X[:, :3] = rng.uniform(-1.0, 1.0, (n, 3))
    X[:, 3:] = rng.normal(0.0, 0.3, (n, X.shape[1] - 3))
    batch = on_floor(model, X, floor_z)
    for k in range(n):
        one = on_floor(model, X[k], floor_z)
        assert np.allclose(batch[k], one, atol=1e-12, rtol=0.0)
        assert abs(joint_positions(model, one)[:, 2].min() - floor_z) < 1e-9
        assert np.array_equal(one[3:], X[k, 3:]) and np.array_equal(one[:2], X[k, :2])  # only z moves


def test_the_heading_search_starts_from_the_keypoints_where_asked_and_every_camera_has_them(session):
    import tomllib

    from vimocap.geometry.rotations import geodesic_angle
    from vimocap.stages.calibrate import calibrate_session

    truth = tomllib.loads((session / "ground_truth" / "truth.toml").read_text(encoding="utf-8"))
    errors = {}
    for method, expected in (("auto", "keypoints"), (None, "search")):
        kw = {} if method is None else {"video_start": method}  # None: the default
        cal = calibrate_session(session, heading="search", video_frames=3, refine=False, write=False, **kw)
        assert cal.details["heading_video_start"] == expected
        errors[method] = float(np.rad2deg(geodesic_angle(np.asarray(cal.R_WI), np.array(truth["R_WI"]))))
    # a tiny session (2 s, 160 x 96, 3 frames, no refinement): both near the truth, neither a flipped heading
    assert max(errors.values()) < 15.0, errors
    with pytest.raises(ValueError, match="video_start: expected one of"):
        calibrate_session(session, heading="search", video_start="truth", write=False)


def test_the_heading_from_the_keypoints_recovers_r_wi_and_names_what_it_lacks(session, tmp_path):
    """heading="keypoints": each tracking sensor's segment axes (the hips for the pelvis, knee to
    ankle, elbow to hand) between triangulated keypoints against the sensors' own; on this tiny
    session (2 s, 160 x 96 px, keypoints the truth plus 2 px noise, sensors with 2 deg mounting error
    and 2.5 deg noise, a segment a few pixels long) within 4 deg of the true R_WI (2.9 now); each
    sensor's own axes alone within 20 deg of the fit (6-12 now: the pooled fit is what counts)."""
    import shutil
    import tomllib

    from vimocap.geometry.rotations import geodesic_angle
    from vimocap.stages.calibrate import calibrate_session, keypoint_directions

    truth = np.array(tomllib.loads((session / "ground_truth" / "truth.toml").read_text(encoding="utf-8"))["R_WI"])
    cal = calibrate_session(session, heading="keypoints", write=False)
    d = cal.details
    assert d["heading_method"] == "keypoints" and "keypoints" in cal.method
    assert float(np.rad2deg(geodesic_angle(np.asarray(cal.R_WI), truth))) < 4.0
    assert set(d["heading_per_sensor_deg"]) == {"pelvis", "r_shank", "l_shank", "r_forearm", "l_forearm"}
    assert max(abs(v) for v in d["heading_per_sensor_deg"].values()) < 20.0
    assert d["heading_frames"] > 10 and d["heading_samples"] > 3 * d["heading_frames"]
    assert calibrate_session(session, heading="auto", write=False).details["heading_method"] == "keypoints"
    assert calibrate_session(session, write=False).details["heading_method"] == "keypoints"  # the default: auto
    # the directions themselves: the sensor's and the keypoints' agree under the true R_WI
    inputs = load_inputs(session, InputConfig(working_width=160, edges="none"))
    u, dW, who, used = keypoint_directions(inputs, np.eye(3))
    turned = u @ truth.T  # R_WI u: level I, so R_tilt is the identity here
    ang = np.rad2deg(np.arccos(np.clip(np.sum(turned * dW, axis=1), -1, 1)))
    # (short, noisy segments at this size: a wrong frame or a transposed R_BS would put the median near 90)
    assert np.median(ang) < 25.0 and used > 10 and set(who) == set(d["heading_per_sensor_deg"])
    # without keypoints: keypoints says so, auto searches the silhouettes
    bare = tmp_path / "s"
    shutil.copytree(session, bare)
    text = (bare / "session.toml").read_text(encoding="utf-8")
    (bare / "session.toml").write_text("\n".join(ln for ln in text.splitlines() if not ln.startswith("keypoints")),
                                       encoding="utf-8")
    with pytest.raises(ValueError, match="keypoints in every camera"):
        calibrate_session(bare, heading="keypoints", write=False)
    auto = calibrate_session(bare, heading="auto", video_frames=2, refine=False, write=False)
    assert auto.details["heading_method"] == "search"
    with pytest.raises(ValueError, match="heading: expected one of"):
        calibrate_session(session, heading="truth", write=False)
    # the pipeline and the CLIs take the same choice; auto needs no image kernel where keypoints are named
    from vimocap.pipeline import PipelineConfig
    from vimocap.session.io import load_session
    from vimocap.stages.calibrate import HEADING_DEFAULT, heading_by_keypoints

    assert heading_by_keypoints(load_session(session), "auto") and not heading_by_keypoints(load_session(bare), "auto")
    assert heading_by_keypoints(load_session(bare), "keypoints") and not heading_by_keypoints(load_session(session),
                                                                                               "search")
    assert PipelineConfig().heading == HEADING_DEFAULT
    with pytest.raises(ValueError, match="heading: expected one of"):
        PipelineConfig(heading="truth")
    import argparse

    from vimocap.cli import batch as batch_cli

    parser = argparse.ArgumentParser(prog="vimocap")
    batch_cli.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["batch", "s1", "--heading", "keypoints"])
    assert batch_cli.config_from_args(args).heading == "keypoints"
    assert batch_cli.config_from_args(parser.parse_args(["batch", "s1"])).heading == HEADING_DEFAULT
