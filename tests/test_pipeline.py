"""The session pipeline: inputs from a session, R_WI calibration, checkpointed tracking, evaluation."""

from __future__ import annotations

import dataclasses
import json
import shutil
import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vimocap.body.fk import joint_positions
from vimocap.cli.main import main
from vimocap.geometry import geodesic_angle
from vimocap.geometry.quaternions import quat_slerp, quat_to_matrix, resample_quaternions, rotvec_to_quat
from vimocap.pipeline import PipelineConfig, finished, process_session
from vimocap.results import load_result, save_result, truth_result
from vimocap.results.build import virtual_sensor_orientations
from vimocap.stages.track import FirstPoseConfig, TrackConfig, track_session
from vimocap.tracking.annealing import AnnealingConfig
from vimocap.tracking.config import TrackerConfig
from vimocap.session.inputs import InputConfig, load_inputs

# the session renders the capsule model, so the tracker draws capsules
TINY = TrackConfig(
    tracker=TrackerConfig(shape="capsules", annealing=AnnealingConfig(particles=40, layers=3)),
    first_pose=FirstPoseConfig(refine=2),
    checkpoint_every=3,
    inputs=InputConfig(working_width=80, step=4),
)


@pytest.fixture(scope="module")
def processed(tmp_path_factory):
    """A small synthetic session run through sync, calibration, hybrid tracking and evaluation."""
    from vimocap.synth import SynthConfig, synthesize

    root = tmp_path_factory.mktemp("pipeline")
    session = root / "session"
    synthesize(SynthConfig(body="capsules", duration=3.0, cameras=3, width=320, height=180, seed=3), session, progress=False)
    summary = process_session(session, root / "out", PipelineConfig(modes=("hybrid",), track=TINY))
    truth = tomllib.loads((session / "ground_truth" / "truth.toml").read_text())
    return session, root / "out", summary, truth


# ---------------------------------------------------------------------------- slerp
@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=6, max_size=6), st.floats(0, 1))
def test_quat_slerp_matches_the_geodesic(v, u):
    q0, q1 = rotvec_to_quat(np.array(v[:3])), rotvec_to_quat(np.array(v[3:]))
    q = quat_slerp(q0, q1, u)
    R0, R1, R = quat_to_matrix(q0), quat_to_matrix(q1), quat_to_matrix(q)
    total = float(geodesic_angle(R0, R1))
    # on the shortest geodesic: the angles to both ends add up and split as u : 1 - u
    assert float(geodesic_angle(R0, R)) == pytest.approx(u * total, abs=1e-7)
    assert float(geodesic_angle(R, R1)) == pytest.approx((1 - u) * total, abs=1e-7)


def test_resample_quaternions_against_scipy():
    from scipy.spatial.transform import Rotation, Slerp

    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.005, 0.02, 40))
    q = rotvec_to_quat(np.cumsum(rng.normal(scale=0.1, size=(40, 3)), axis=0))
    t_new = np.sort(rng.uniform(t[0], t[-1], 100))
    ours = quat_to_matrix(resample_quaternions(t, q, t_new))
    ref = Slerp(t, Rotation.from_quat(q[:, [1, 2, 3, 0]]))(t_new).as_matrix()
    assert np.abs(ours - ref).max() < 1e-10
    with pytest.raises(ValueError, match="outside"):
        resample_quaternions(t, q, [t[-1] + 0.1])


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.0, 6.0), st.sampled_from([0.02, 0.04, 0.05, 0.1]))
def test_windowed_resample_keeps_a_steady_turn_exactly(seed, rate, window):
    # about one fixed axis at a steady rate, the samples of a symmetric window sum to a
    # quaternion along the centre's: the mean is the slerp at the frame time
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    t = np.arange(300) / 100.0
    q = rotvec_to_quat(rate * t[:, None] * axis)
    t_new = rng.uniform(0.5, 2.4, 20)
    got = quat_to_matrix(resample_quaternions(t, q, t_new, window))
    want = quat_to_matrix(resample_quaternions(t, q, t_new))
    assert np.rad2deg(geodesic_angle(got, want)).max() < 1e-6


def test_windowed_resample_divides_white_noise():
    from vimocap.stats import sample_rotation_noise

    # 100 Hz with 2.5 deg white noise, averaged over 40 ms (trapezoid weights 1/2, 1, 1, 1, 1/2):
    # RMS reduced by sqrt(3.5) / 4 = 0.468; about 2,000 frames give the ratio within a few percent
    rng = np.random.default_rng(3)
    t = np.arange(20000) / 100.0
    R_true = np.broadcast_to(np.eye(3), (t.size, 3, 3))
    noisy = sample_rotation_noise(R_true, np.deg2rad(2.5), rng=rng)
    from vimocap.geometry.quaternions import matrix_to_quat

    q = matrix_to_quat(noisy)
    t_new = np.arange(1, 1991) * 0.1 + 0.3
    plain = resample_quaternions(t, q, t_new)
    mean = resample_quaternions(t, q, t_new, window=0.04)
    rms = lambda x: float(np.sqrt(np.mean(geodesic_angle(quat_to_matrix(x), np.eye(3)) ** 2)))  # noqa: E731
    assert rms(plain) == pytest.approx(np.deg2rad(2.5), rel=0.05)
    assert rms(mean) / rms(plain) == pytest.approx(np.sqrt(3.5) / 4.0, rel=0.06)
    # window 0 is the plain slerp, bit for bit; a bad window is named
    assert np.array_equal(resample_quaternions(t, q, t_new, 0.0), plain)
    for bad in (-0.01, float("nan")):
        with pytest.raises(ValueError, match="window"):
            resample_quaternions(t, q, t_new, bad)


# ---------------------------------------------------------------------------- inputs and stages
def test_inputs_pair_frames_and_imus_on_the_reference_clock(processed):
    session, _, _, _truth = processed
    inputs = load_inputs(session, InputConfig(working_width=80))
    with np.load(session / "ground_truth" / "truth.npz") as z:
        names = [str(n) for n in z["camera_names"]]
        for c, name in enumerate(names):
            shown = z[f"frame_times_{name}"][inputs.camera_frames[:, c]]
            assert np.abs(shown - inputs.frame_times).max() <= 0.5 / 50 + 2e-3  # nearest frame (+ sync error)
        virt = virtual_sensor_orientations(inputs.model, z["poses_ref"][inputs.frame_index], inputs.sensor_segments,
                                           z["R_BS"], z["R_WI"])
    err = np.rad2deg(geodesic_angle(virt, inputs.R_IS))
    assert np.median(err) < 4.0  # 2.5 deg vMF noise and a little drift


def test_sync_and_calibration_agree_with_the_truth(processed):
    _, _, summary, truth = processed
    for cam, off in summary["sync"]["camera_offsets"].items():
        assert abs(off - truth["camera_offsets"][cam]) < 3e-3
    assert abs(summary["sync"]["imu_offset"] - truth["imu_offset"]) < 10e-3
    from vimocap.session import load_session

    cal = load_session(summary["session"]).calibration
    assert float(np.rad2deg(geodesic_angle(np.asarray(cal.R_WI), np.array(truth["R_WI"])))) < 6.0
    assert cal.details["heading_frames"] > 0
    # the heading search was refined by a hybrid tracking pass
    assert cal.details["heading_pass_frames"] > 0 and "tracking pass" in cal.method


def test_a_heading_turned_off_is_turned_back_by_a_tracking_pass(processed, tmp_path):
    """refine_heading_by_tracking: the session's R_WI turned 8 deg about the vertical; one
    hybrid pass learning the shared heading correction turns it back by more than 2 deg (the
    right way), writes it into [calibration] and keeps the rest of the section."""
    from vimocap.stages.calibrate import refine_heading_by_tracking
    from vimocap.geometry.euler import rot_z
    from vimocap.session import load_session
    from vimocap.session.format import CalibrationResults
    from vimocap.session.io import update_calibration

    session = tmp_path / "session"
    shutil.copytree(processed[0], session)
    truth = np.array(processed[3]["R_WI"])
    cal = load_session(session).calibration
    heading = lambda R: float(np.rad2deg(np.arctan2((R @ truth.T)[1, 0], (R @ truth.T)[0, 0])))  # noqa: E731
    turned = rot_z(np.deg2rad(8.0)) @ truth
    update_calibration(session, CalibrationResults(R_WI=turned, method=cal.method, details=dict(cal.details)))
    before = heading(turned)
    track = TrackConfig(
        tracker=TrackerConfig(shape="capsules", annealing=AnnealingConfig(particles=60, layers=3)),
        first_pose=FirstPoseConfig(refine=2),
        inputs=InputConfig(working_width=120, step=2),
    )
    out = refine_heading_by_tracking(session, track)
    after = heading(np.asarray(load_session(session).calibration.R_WI))
    assert after == pytest.approx(heading(np.asarray(out.R_WI)))
    assert before - after > 2.0 and after > -3.0, (before, after)
    assert out.details["heading_pass_deg"] == pytest.approx(after - before, abs=1e-9)
    assert out.details["heading_frames"] == cal.details["heading_frames"]
    with pytest.raises(ValueError, match="TrackConfig"):
        refine_heading_by_tracking(session, "fast")


def test_calibrate_cli_heading_pass(processed, tmp_path, capsys):
    session = tmp_path / "session"
    shutil.copytree(processed[0], session)
    assert main(["calibrate", str(session), "--frames", "6", "--heading-pass", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert "tracking pass" in out["method"] and out["details"]["heading_pass_frames"] > 0
    assert abs(out["details"]["heading_pass_deg"]) < 15.0


def test_hybrid_track_is_close_to_the_truth_and_evaluated(processed):
    _, out, summary, _ = processed
    res = summary["results"]["hybrid"]
    assert res["frames"] > 5 and res["fps"] > 0
    # Procrustes minimises the squared error, not the mean distance: PA-MPJPE may exceed MPJPE a little
    assert res["mpjpe_mm"] < 120.0 and 0 < res["pa_mpjpe_mm"] <= 1.25 * res["mpjpe_mm"]
    assert res["validation_deg_mean"] is not None and res["validation_per_sensor"]
    assert finished(out, ("hybrid",)) and not finished(out, ("hybrid", "video"))
    r = load_result(out / "result-hybrid")
    assert r.complete and r.arrays["q_IS_virtual_wxyz"].shape == (r.frames, 10, 4)


def test_truth_result_has_zero_joint_error_and_noise_level_validation_error(processed, tmp_path):
    session = processed[0]
    from vimocap.evaluate.result_eval import evaluate_result

    save_result(truth_result(session), tmp_path / "truth")
    ev = evaluate_result(tmp_path / "truth")
    assert ev["mpjpe_mm"] == pytest.approx(0.0, abs=1e-9)
    assert 0.5 < ev["validation_deg_mean"] < 6.0  # vMF noise + drift, nothing else


def test_two_passes_average_a_backward_pass_and_resume_exactly(processed, tmp_path):
    """passes=2: after the forward pass a backward one from its own search of the last frame;
    each frame is the mean of the two (the forward pass alone is the passes=1 result). A run
    stopped in the backward pass keeps the forward pass as its checkpoint and, resumed, ends
    bit for bit where an uninterrupted run does."""
    from vimocap.results.smooth import average_poses

    session = processed[0]
    two = dataclasses.replace(TINY, passes=2)
    one = track_session(session, tmp_path / "one", TINY)
    full = track_session(session, tmp_path / "full", two)
    assert full.complete and full.frames == one.frames and full.config["passes"] == 2
    assert full.details["passes"] == 2 and full.details["pass_difference_mm"]["mean"] > 0
    # the combined estimate lies between the forward pass (= the one-pass result) and a backward one
    model = full.model
    fwd_j = joint_positions(model, one.poses)
    comb_j = joint_positions(model, full.poses)
    gap = np.linalg.norm(comb_j - fwd_j, axis=-1).mean(axis=1)
    assert 0 < 1e3 * gap.mean() < full.details["pass_difference_mm"]["mean"]
    assert np.all(np.isfinite(full.arrays["energies"]))
    assert full.details["backward_init_seconds"] > 0
    assert full.details["init_seconds"] > full.details["backward_init_seconds"]
    # interrupted in the backward pass: the checkpoint is the forward pass
    part = track_session(session, tmp_path / "part", two, stop_after=one.frames + 2)
    assert not part.complete and part.frames == one.frames
    np.testing.assert_array_equal(part.poses, one.poses)
    done = track_session(session, tmp_path / "part", two)
    assert done.complete
    np.testing.assert_array_equal(done.poses, full.poses)
    # averaging a pass with itself changes nothing
    np.testing.assert_allclose(average_poses(model, one.poses, one.poses), one.poses, atol=1e-9)
    with pytest.raises(ValueError, match="passes"):
        dataclasses.replace(TINY, passes=3)


def test_resumed_track_equals_an_uninterrupted_one(processed, tmp_path):
    session = processed[0]
    full = track_session(session, tmp_path / "full", TINY)
    part = track_session(session, tmp_path / "part", TINY, stop_after=4)
    assert not part.complete and part.frames == 4
    done = track_session(session, tmp_path / "part", TINY)
    assert done.complete and done.frames == full.frames
    np.testing.assert_array_equal(done.poses, full.poses)
    # the first pose's search is timed apart from the per-frame tracking, and kept on resuming
    assert full.details["init_seconds"] > 0 and full.seconds > 0
    assert done.details["init_seconds"] == part.details["init_seconds"] > 0
    # the time split covers the per-frame tracking only; the search's split is kept apart
    assert sum(full.timings.values()) <= full.seconds
    assert sum(full.details["init_timings"].values()) <= full.details["init_seconds"]
    assert dict(done.details["init_timings"]) == dict(part.details["init_timings"])
    # the same configuration again does nothing; another one is refused
    assert track_session(session, tmp_path / "part", TINY).frames == full.frames
    with pytest.raises(ValueError, match="another configuration"):
        track_session(
            session,
            tmp_path / "part",
            TrackConfig(tracker=TrackerConfig(annealing=AnnealingConfig(particles=41, layers=3)), inputs=TINY.inputs),
        )


def test_track_cli_needs_a_synchronised_session(processed, tmp_path, capsys):
    session = tmp_path / "s"
    shutil.copytree(processed[0], session)
    text = (session / "session.toml").read_text()
    (session / "session.toml").write_text(text[: text.index("[sync]")])
    assert main(["track", str(session), "--out", str(tmp_path / "r"), "--no-progress"]) == 2
    assert "vimocap sync" in capsys.readouterr().err
    assert not (tmp_path / "r" / "result.toml").exists()


def test_evaluate_cli_json_has_the_keys(processed, capsys):
    out = processed[1]
    assert main(["evaluate", str(out / "result-hybrid"), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    for k in ("frames", "fps", "init_seconds", "validation_deg_mean", "validation_deg_median", "mpjpe_mm",
              "pa_mpjpe_mm"):
        assert k in d
    assert d["init_seconds"] > 0 and d["fps"] > 0
    assert (out / "result-hybrid" / "evaluation.json").is_file()
    assert main(["evaluate", str(out / "result-hybrid"), "--max-mpjpe-mm", "0.001"]) == 1


def test_result_files_are_validated(processed, tmp_path):
    r = load_result(processed[1] / "result-hybrid")
    save_result(r, tmp_path / "copy")
    back = load_result(tmp_path / "copy")
    np.testing.assert_array_equal(back.poses, r.poses)
    (tmp_path / "copy" / "result.npz").write_bytes(b"PK\x03\x04 not really")
    with pytest.raises(ValueError, match=r"result\.npz"):
        load_result(tmp_path / "copy")
    with pytest.raises(ValueError, match="dimension D"):
        r.with_arrays(arrays={**r.arrays, "poses": r.poses[:, :5]})
    with pytest.raises(ValueError, match="result file not found"):
        load_result(tmp_path / "nowhere")


def test_calibrate_session_cli_shorthand_writes_R_WI(processed, tmp_path, capsys):
    session = tmp_path / "s"
    shutil.copytree(processed[0], session)
    assert main(["calibrate", str(session), "--json", "--frames", "6"]) == 0
    d = json.loads(capsys.readouterr().out)
    R = np.array(d["R_WI"])
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert float(np.rad2deg(geodesic_angle(R, np.array(processed[3]["R_WI"])))) < 8.0
    from vimocap.session import load_session

    assert np.allclose(load_session(session).calibration.R_WI, R)


def test_sound_source_from_video_is_near_the_clap(processed):
    from vimocap.stages.source import sound_source_from_video

    p = sound_source_from_video(processed[0])
    assert np.linalg.norm(p - np.array(processed[3]["clap"]["position_W"])) < 0.6


def test_result_with_arrays_of_another_checkpoint_is_refused(processed, tmp_path):
    r = load_result(processed[1] / "result-hybrid")
    save_result(r, tmp_path / "a")
    per_frame = ("times", "frame_index", "poses", "energies", "joints", "q_IS_virtual_wxyz")
    short = r.with_arrays(arrays={k: (v[:2] if k in per_frame else v) for k, v in r.arrays.items()})
    save_result(short, tmp_path / "b")
    shutil.copy(tmp_path / "b" / "result.npz", tmp_path / "a" / "result.npz")  # npz renamed, toml not yet
    with pytest.raises(ValueError, match="interrupted write"):
        load_result(tmp_path / "a")


def test_track_and_batch_cli_take_passes(capsys):
    """--passes 2 reaches the tracking configuration of both commands; other values are refused."""
    from vimocap.cli import batch as batch_cli
    from vimocap.cli import track as track_cli
    from vimocap.cli.main import build_parser

    parser = build_parser()
    args = parser.parse_args(["track", "S", "--out", "R", "--passes", "2"])
    assert track_cli.config_from_args(args).passes == 2
    assert track_cli.config_from_args(parser.parse_args(["track", "S", "--out", "R"])).passes == 1
    args = parser.parse_args(["batch", "S1", "--out", "D", "--passes", "2"])
    assert batch_cli.config_from_args(args).track.passes == 2
    with pytest.raises(SystemExit):
        parser.parse_args(["track", "S", "--out", "R", "--passes", "3"])
    assert "--passes" in capsys.readouterr().err
