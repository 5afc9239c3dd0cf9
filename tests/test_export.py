"""Exporters of tracking results: BVH, OpenSim .mot, OpenSense .sto, C3D, CSV, NPZ; the export CLI."""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from vimocap.body import default_humanoid, joint_positions, load_bvh, model_from_toml, parse_bvh
from vimocap.body.bvh import bvh_local_rotations
from vimocap.cli import export as export_cli
from vimocap.export import (
    EXPORT_FORMATS,
    default_export_path,
    export_bvh,
    export_c3d,
    export_csv,
    export_mot,
    export_npz,
    export_result,
    export_sto,
    mot_poses,
    read_csv,
    read_mot,
    uniform_timeline,
)
from vimocap.geometry import euler_to_matrix, quat_to_matrix, rot_z
from vimocap.io import read_opensense_sto
from vimocap.results import build_result, load_result, save_result

HUMAN = default_humanoid()
SENSORS = [("pelvis_imu", "pelvis", "tracking"), ("femur_r_imu", "r_thigh", "tracking"),
           ("tibia_r_imu", "r_shank", "validation"), ("humerus_l_imu", "l_upper_arm", "tracking")]


def smooth_poses(T: int, seed: int = 0) -> np.ndarray:
    """A smooth upright motion within the model's limits (root moving forward at 1 m/s)."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / 50.0
    centre = np.clip(0.0, HUMAN.lower, HUMAN.upper)
    phase = rng.uniform(0, 2 * np.pi, HUMAN.n_dofs)
    x = np.clip(centre + 0.3 * np.sin(2 * np.pi * 0.8 * t[:, None] + phase), HUMAN.lower, HUMAN.upper)
    x[:, :3] = np.stack([1.0 * t, 0.1 * np.sin(t), 0.02 * np.sin(3 * t)], axis=1)
    return x


def make_result(poses, times, **kw):
    rng = np.random.default_rng(7)
    R_BS = euler_to_matrix(rng.uniform(-np.pi, np.pi, (len(SENSORS), 3)), "zxy")
    return build_result(HUMAN, poses, times, np.arange(len(times)), session="../session", mode="hybrid",
                        sensor_names=[s[0] for s in SENSORS], sensor_roles=[s[2] for s in SENSORS],
                        segments=[s[1] for s in SENSORS], R_BS=R_BS, R_WI=rot_z(0.3), **kw)


@pytest.fixture(scope="module")
def result():
    T = 60
    return make_result(smooth_poses(T), 2.5 + np.arange(T) / 50.0)


@pytest.fixture(scope="module")
def result_folder(result, tmp_path_factory):
    return save_result(result, tmp_path_factory.mktemp("res") / "walk_result")


# ----------------------------------------------------------------------------- BVH
@pytest.mark.parametrize("units, upm", [("cm", 100.0), ("m", 1.0)])
def test_bvh_round_trip_joint_positions(result, tmp_path, units, upm):
    path = export_bvh(result, tmp_path / "walk.bvh", units=units)
    traj, model = load_bvh(path, HUMAN, units_per_metre=upm)
    assert model is HUMAN and traj.n_frames == result.frames
    assert np.allclose(traj.times, np.arange(result.frames) / 50.0)
    assert np.abs(joint_positions(HUMAN, traj.poses) - result.arrays["joints"]).max() < 1e-6


def _blender_style_check(text: str) -> tuple[int, int]:
    """Check the line structure Blender's line-based importer relies on; returns (joints, channels)."""
    lines = [ln.split() for ln in text.splitlines() if ln.strip()]
    i, joints, channels = 0, 0, 0
    while lines[i][0] != "MOTION":
        word = lines[i][0].upper()
        if word in ("ROOT", "JOINT"):
            assert len(lines[i]) == 2 and lines[i + 1] == ["{"] and lines[i + 2][0] == "OFFSET"
            ch = lines[i + 3]
            assert ch[0] == "CHANNELS" and int(ch[1]) == len(ch) - 2
            rot = [c for c in ch[2:] if c.endswith("rotation")]
            assert sorted(rot) == ["Xrotation", "Yrotation", "Zrotation"]  # all three, or Blender misreads
            if word == "ROOT":
                assert ch[2:5] == ["Xposition", "Yposition", "Zposition"]
            joints += 1
            channels += int(ch[1])
            i += 4
        elif word == "END":
            assert lines[i][1] == "Site" and lines[i + 1] == ["{"] and lines[i + 2][0] == "OFFSET"
            assert lines[i + 3] == ["}"]
            i += 4
        else:
            assert lines[i] in (["HIERARCHY"], ["}"]), lines[i]
            i += 1
    assert lines[i + 1][0] == "Frames:" and lines[i + 2][:2] == ["Frame", "Time:"]
    frames = lines[i + 3:]
    assert len(frames) == int(lines[i + 1][1]) and all(len(f) == channels for f in frames)
    return joints, channels


def test_bvh_hierarchy_channels_and_y_up(result, tmp_path):
    path = export_bvh(result, tmp_path / "walk.bvh", rotation_order="zxy")
    text = path.read_text()
    joints, channels = _blender_style_check(text)
    assert joints == HUMAN.n_segments and channels == 6 + 3 * (HUMAN.n_segments - 1)
    assert "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation" in text
    assert text.count("CHANNELS 3 Zrotation Xrotation Yrotation") == HUMAN.n_segments - 1
    assert "Frame Time: 0.02\n" in text
    bvh = parse_bvh(text)
    assert bvh.joint_names[0] == "root" and set(bvh.joint_names) == set(HUMAN.joint_names)
    # forward kinematics in the file's own axes: Y is up (head above feet, in cm)
    L = bvh_local_rotations(bvh)
    R = np.empty_like(L)
    p = np.empty(L.shape[:2] + (3,))
    ends = {}
    for k, j in enumerate(bvh.joints):
        if j.parent < 0:
            R[:, k], p[:, k] = L[:, k], bvh.values[:, :3]
        else:
            R[:, k] = R[:, j.parent] @ L[:, k]
            p[:, k] = p[:, j.parent] + R[:, j.parent] @ j.offset
        ends[j.name] = [p[:, k] + R[:, k] @ e for e in j.end_sites]
    head = ends["neck"][0]
    feet = np.stack(ends["r_ankle"] + ends["l_ankle"])
    assert np.all(head[:, 1] > feet[:, :, 1].max(axis=0) + 100.0)  # > 1 m higher, in cm
    # the file's Y is the world's Z, its X the world's x, its Z the world's -y (Blender: Forward -Z, Up Y)
    root_W = result.arrays["joints"][:, 0] * 100.0
    assert np.allclose(p[:, 0], np.stack([root_W[:, 0], root_W[:, 2], -root_W[:, 1]], axis=1), atol=1e-5)


def test_bvh_non_uniform_frames_are_resampled(tmp_path, caplog):
    times = np.array([0.0, 0.02, 0.04, 0.08, 0.10, 0.12])  # one dropped frame
    res = make_result(smooth_poses(6), times)
    with caplog.at_level("WARNING"):
        path = export_bvh(res, tmp_path / "gap.bvh")
    assert "not uniformly spaced" in caplog.text
    traj, _ = load_bvh(path, HUMAN)
    assert traj.n_frames == 7 and np.allclose(traj.times[-1], 0.12)
    keep = [0, 1, 2, 4, 5, 6]
    assert np.abs(joint_positions(HUMAN, traj.poses[keep]) - res.arrays["joints"]).max() < 1e-6


def test_bvh_bad_options(result, tmp_path):
    with pytest.raises(ValueError, match="units: expected one of"):
        export_bvh(result, tmp_path / "a.bvh", units="inch")
    with pytest.raises(ValueError, match="rotation_order"):
        export_bvh(result, tmp_path / "a.bvh", rotation_order="xxz")


pose_rows = arrays(np.float64, (3, HUMAN.n_dofs), elements=st.floats(-3.0, 3.0, allow_nan=False))


@settings(max_examples=25)
@given(poses=pose_rows, order=st.sampled_from(["zxy", "xyz", "yzx", "zyx"]))
def test_bvh_and_mot_round_trip_random_poses(poses, order):
    res = make_result(poses, np.arange(3) / 30.0)
    with tempfile.TemporaryDirectory() as d:
        traj, _ = load_bvh(export_bvh(res, Path(d) / "r.bvh", rotation_order=order), HUMAN)
        assert np.abs(joint_positions(HUMAN, traj.poses) - res.arrays["joints"]).max() < 1e-6
        table = read_mot(export_mot(res, Path(d) / "r.mot"))
    assert np.abs(mot_poses(table, HUMAN) - poses).max() < 1e-12


# ----------------------------------------------------------------------------- OpenSim .mot
def test_mot_header_columns_and_units(result, tmp_path):
    path = export_mot(result, tmp_path / "walk.mot")
    lines = path.read_text().splitlines()
    end = lines.index("endheader")
    header = lines[:end]
    assert header[0] == "walk" and "inDegrees=yes" in header and "version=1" in header
    assert f"nRows={result.frames}" in header and f"nColumns={HUMAN.n_dofs + 1}" in header
    assert lines[end + 1].split("\t") == ["time", *HUMAN.dof_names]
    assert len(lines) == end + 2 + result.frames
    table = read_mot(path)
    assert table.in_degrees and table.names == HUMAN.dof_names
    assert np.array_equal(table.times, result.times)
    knee = HUMAN.dof_names.index("r_knee_y")
    assert np.allclose(table.column("r_knee_y"), np.rad2deg(result.poses[:, knee]), rtol=0, atol=1e-12)
    assert np.array_equal(table.column("root_tx"), result.poses[:, 0])  # metres, not converted
    assert np.abs(mot_poses(table, HUMAN) - result.poses).max() < 1e-12


def test_mot_truncated_file_raises(result, tmp_path):
    path = export_mot(result, tmp_path / "walk.mot")
    text = path.read_text()
    cut = tmp_path / "cut.mot"
    cut.write_text(text[: text.rindex("\n", 0, len(text) - 1) + 1])  # last line dropped
    with pytest.raises(ValueError, match=r"cut\.mot: header nRows=60 but the file has 59"):
        read_mot(cut)
    cut.write_text(text[:-10])
    with pytest.raises(ValueError, match=r"cut\.mot"):
        read_mot(cut)


# ----------------------------------------------------------------------------- OpenSense .sto
def _same_rotations(qa, qb, tol=1e-9):
    return np.abs(quat_to_matrix(qa) - quat_to_matrix(qb)).max() < tol


def test_sto_round_trip(result, tmp_path):
    path = export_sto(result, tmp_path / "walk.sto")
    table = read_opensense_sto(path)
    assert list(table) == [s[0] for s in SENSORS]
    q = result.arrays["q_IS_virtual_wxyz"]
    for i, name in enumerate(table):
        rec = table[name]
        assert np.array_equal(rec.t, result.times) and rec.rate_hz == pytest.approx(50.0)
        assert _same_rotations(rec.q_IS_wxyz, q[:, i])


def test_sto_world_frame_and_roles(result, tmp_path):
    table = read_opensense_sto(export_sto(result, tmp_path / "w.sto", frame="W", roles=["validation"]))
    assert list(table) == ["tibia_r_imu"]
    R_WS = result.arrays["R_WI"] @ quat_to_matrix(result.arrays["q_IS_virtual_wxyz"][:, 2])
    assert np.abs(quat_to_matrix(table["tibia_r_imu"].q_IS_wxyz) - R_WS).max() < 1e-9
    with pytest.raises(ValueError, match="frame: expected one of"):
        export_sto(result, tmp_path / "x.sto", frame="G")
    named = result.with_arrays(arrays={**result.arrays, "sensor_names": np.array(["pelvis", "b", "c_imu", "d"])})
    assert list(read_opensense_sto(export_sto(named, tmp_path / "n.sto"))) == ["pelvis_imu", "b_imu", "c_imu",
                                                                                 "d_imu"]
    assert list(read_opensense_sto(export_sto(named, tmp_path / "n.sto", suffix=""))) == ["pelvis", "b", "c_imu", "d"]
    with pytest.raises(ValueError, match="roles: no sensor"):
        export_sto(result, tmp_path / "x.sto", roles=["reference"])


# ----------------------------------------------------------------------------- C3D
def test_c3d_round_trip_with_ezc3d(result, tmp_path):
    import ezc3d

    path = export_c3d(result, tmp_path / "walk.c3d")
    c3d = ezc3d.c3d(str(path))
    point = c3d["parameters"]["POINT"]
    assert list(point["LABELS"]["value"]) == list(HUMAN.joint_position_names)
    assert list(point["UNITS"]["value"]) == ["mm"]
    assert float(point["RATE"]["value"][0]) == pytest.approx(50.0)
    pts = np.asarray(c3d["data"]["points"])
    assert pts.shape == (4, len(HUMAN.joint_position_names), result.frames)
    joints_mm = np.transpose(pts[:3], (2, 1, 0))
    assert np.abs(joints_mm - 1000.0 * result.arrays["joints"]).max() < 1e-3  # float32 in the file
    assert np.all(c3d["data"]["meta_points"]["residuals"] == 0)
    # the header's first frame carries the start time: (first_frame_1based - 1) / rate = times[0]
    assert c3d["header"]["points"]["first_frame"] / 50.0 == pytest.approx(result.times[0])


# ----------------------------------------------------------------------------- CSV / NPZ
def test_csv_joints_and_poses(result, tmp_path):
    names, values = read_csv(export_csv(result, tmp_path / "j.csv"))
    assert names[:4] == ["time", "root_x", "root_y", "root_z"] and len(names) == 1 + 3 * 20
    assert np.array_equal(values[:, 0], result.times)
    assert np.array_equal(values[:, 1:].reshape(result.frames, -1, 3), result.arrays["joints"])
    names, values = read_csv(export_csv(result, tmp_path / "p.csv", content="poses"))
    assert names == ["time", *HUMAN.dof_names] and np.array_equal(values[:, 1:], result.poses)
    with pytest.raises(ValueError, match="content: expected one of"):
        export_csv(result, tmp_path / "x.csv", content="angles")


def test_npz_holds_every_array_and_the_model(result, tmp_path):
    path = export_npz(result, tmp_path / "all.npz")
    with np.load(path, allow_pickle=False) as z:
        assert set(z.files) == set(result.arrays) | {"model_toml"}
        for k, v in result.arrays.items():
            np.testing.assert_array_equal(z[k], v, err_msg=k)  # NaN energies compare equal
        model = model_from_toml(str(z["model_toml"]))
    assert model.dof_names == HUMAN.dof_names


# ----------------------------------------------------------------------------- dispatch and bad input
def test_export_result_default_paths(result_folder):
    for fmt in EXPORT_FORMATS:
        path = export_result(result_folder, fmt)
        assert path == result_folder.resolve() / "export" / f"walk_result.{fmt}" and path.is_file()
    assert default_export_path(load_result(result_folder), "BVH").name == "walk_result.bvh"


def test_bad_input(result, result_folder, tmp_path):
    with pytest.raises(ValueError, match=r"format: expected one of \['bvh'.*got 'fbx'"):
        export_result(result, "fbx", tmp_path / "a.fbx")
    with pytest.raises(ValueError, match=r"RESULT folder '.*nowhere' not found"):
        export_result(tmp_path / "nowhere", "bvh", tmp_path / "a.bvh")
    with pytest.raises(ValueError, match=r"output folder '.*no_such_dir' does not exist"):
        export_result(result, "mot", tmp_path / "no_such_dir" / "a.mot")
    with pytest.raises(ValueError, match="is a folder"):
        export_result(result, "csv", tmp_path)
    with pytest.raises(ValueError, match=r"options: \['units'\] are not options of the mot export"):
        export_result(result, "mot", tmp_path / "a.mot", units="m")
    with pytest.raises(ValueError, match="path: required for a result that was not loaded"):
        export_result(result, "bvh")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match=r"result\.toml: result file not found"):
        export_result(empty, "bvh", tmp_path / "a.bvh")
    assert not list(tmp_path.glob("*.bvh")) and not list(tmp_path.glob(".*tmp"))


def test_single_frame_result(tmp_path):
    res = make_result(smooth_poses(1), [0.0])
    assert uniform_timeline(res).rate_hz == 30.0
    for fmt in EXPORT_FORMATS:
        assert export_result(res, fmt, tmp_path / f"one.{fmt}").is_file()
    traj, _ = load_bvh(tmp_path / "one.bvh", HUMAN)
    assert np.abs(joint_positions(HUMAN, traj.poses) - res.arrays["joints"]).max() < 1e-6


# ----------------------------------------------------------------------------- CLI
def _cli(argv):
    parser = argparse.ArgumentParser(prog="vimocap")
    export_cli.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["export", *argv])
    return args.func(args)


def test_cli_export(result_folder, tmp_path, capsys):
    assert _cli([str(result_folder), "--format", "bvh", "--bvh-units", "m", "--out", str(tmp_path / "x.bvh")]) == 0
    assert "wrote bvh" in capsys.readouterr().out
    traj, _ = load_bvh(tmp_path / "x.bvh", HUMAN, units_per_metre=1.0)
    assert np.abs(joint_positions(HUMAN, traj.poses) - load_result(result_folder).arrays["joints"]).max() < 1e-6
    assert _cli([str(result_folder), "--out", str(tmp_path / "x.mot")]) == 0  # format from the extension
    assert read_mot(tmp_path / "x.mot").names == HUMAN.dof_names
    assert _cli([str(result_folder), "--format", "csv", "--csv-content", "poses"]) == 0
    assert read_csv(result_folder / "export" / "walk_result.csv")[0][1:] == list(HUMAN.dof_names)
    with pytest.raises(ValueError, match="--format: required"):
        _cli([str(result_folder)])
    with pytest.raises(ValueError, match="format: expected one of"):
        _cli([str(result_folder), "--format", "fbx"])


def test_cli_main_exit_codes(result_folder, tmp_path, capsys, monkeypatch):
    from vimocap.cli import main

    if export_cli not in main._COMMANDS:  # until the lead registers it
        monkeypatch.setattr(main, "_COMMANDS", (*main._COMMANDS, export_cli))
    assert main.main(["export", str(result_folder), "--format", "c3d", "--out", str(tmp_path / "a.c3d")]) == 0
    assert main.main(["export", str(tmp_path / "missing"), "--format", "bvh"]) == 2
    assert "not found" in capsys.readouterr().err


# ----------------------------------------------------------------------------- a synthetic session
@pytest.fixture(scope="module")
def synth_session(tmp_path_factory):
    from vimocap.synth import SynthConfig, synthesize

    out = tmp_path_factory.mktemp("synth") / "s"
    synthesize(SynthConfig(body="capsules", motion="walk", duration=2.0, cameras=1, width=160, height=96, seed=5), out,
               progress=False)
    return out


def test_truth_result_sto_matches_the_sessions_imu_file(synth_session, tmp_path):
    """End to end: the virtual IMU file of the ground truth agrees with the session's own (noisy)
    OpenSense file, once the IMU clock offset is undone: same frame I, R_BS and quaternion order."""
    from vimocap.export.imu_import import slerp_resample
    from vimocap.results import truth_result

    res = truth_result(synth_session)
    virtual = read_opensense_sto(export_sto(res, tmp_path / "virtual.sto"))
    measured = read_opensense_sto(synth_session / "imu" / "orientations.sto")
    assert list(virtual) == list(measured)
    with np.load(synth_session / "ground_truth" / "truth.npz") as z:
        offset = float(z["imu_offset"])  # t_ref = t_imu + offset
    for name, rec in virtual.items():
        m = measured[name]
        t_imu = rec.t - offset
        ok = (t_imu >= m.t[0]) & (t_imu <= m.t[-1])
        assert ok.sum() > len(ok) / 2  # the IMUs start after the first camera frames
        R = quat_to_matrix(slerp_resample(m.t, m.q_IS_wxyz, t_imu[ok])).swapaxes(-1, -2) @ quat_to_matrix(
            rec.q_IS_wxyz[ok])
        err = np.degrees(np.arccos(np.clip((np.trace(R, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))
        assert np.median(err) < 3.5 and np.percentile(err, 95) < 7.0, name  # 2.5 deg RMS noise
    # and the BVH of the truth plays the session model's joints back
    traj, _ = load_bvh(export_bvh(res, tmp_path / "truth.bvh"), res.model)
    assert np.abs(joint_positions(res.model, traj.poses) - res.arrays["joints"]).max() < 1e-6


@pytest.mark.parametrize("fmt", ["mot", "csv"])
@pytest.mark.parametrize("k, dt, kind", [(10, 0.0, "a duplicate time"), (30, -0.01, "time going back")])
def test_mot_and_csv_refuse_duplicate_or_decreasing_times(fmt, k, dt, kind, tmp_path):
    times = 2.5 + np.arange(40) / 50.0
    times[k + 1:] += dt - 1 / 50.0
    res = make_result(smooth_poses(40), times)
    out = tmp_path / f"a.{fmt}"
    with pytest.raises(ValueError, match=rf"times\[{k + 1}\] = .* after times\[{k}\] = .*\({kind}, 1 such frame"):
        export_result(res, fmt, out)
    assert not out.exists() and not list(tmp_path.iterdir())
