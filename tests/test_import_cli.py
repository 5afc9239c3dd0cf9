"""``vimocap import``: IMU files merged into one OpenSense .sto on a common time base."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vimocap.cli import importer as import_cli
from vimocap.export import import_imu_files
from vimocap.export.imu_import import read_imu_files, slerp_resample
from vimocap.geometry import matrix_to_quat, quat_to_matrix, rot_z
from vimocap.io import read_opensense_sto, write_opensense_sto


def _rot_z_quats(angles) -> np.ndarray:
    return matrix_to_quat(rot_z(np.asarray(angles)))


def _write_spin(path, t, rate_rad_s, names=("a_imu",)):
    """An .sto of sensors turning about z at constant rates (slerp is then exact)."""
    write_opensense_sto(path, t, {n: _rot_z_quats((k + 1) * rate_rad_s * t) for k, n in enumerate(names)})
    return path


def _same(qa, qb, tol=1e-9):
    return np.abs(quat_to_matrix(qa) - quat_to_matrix(qb)).max() < tol


def _cli(argv):
    parser = argparse.ArgumentParser(prog="vimocap")
    import_cli.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["import", *argv])
    return args.func(args)


# ----------------------------------------------------------------------------- synthetic files
def test_common_time_base_and_slerp(tmp_path):
    a = _write_spin(tmp_path / "a.sto", np.arange(0, 201) / 100.0, 0.5, names=("pelvis_imu", "femur_r_imu"))
    b = _write_spin(tmp_path / "b.sto", 0.3 + np.arange(0, 101) / 60.0, 0.5, names=("tibia_r_imu",))
    out = tmp_path / "all.sto"
    summary = import_imu_files([a, b], out)
    assert summary.rate_hz == 60.0 and summary.t_start == pytest.approx(0.3)
    table = read_opensense_sto(out)
    assert list(table) == ["pelvis_imu", "femur_r_imu", "tibia_r_imu"]
    t = table["pelvis_imu"].t
    assert t[0] == pytest.approx(0.3) and np.allclose(np.diff(t), 1 / 60.0)
    assert t[-1] == pytest.approx(0.3 + 100 / 60.0)  # b ends first: the shared span is b's
    assert summary.samples == len(t) == 101
    assert _same(table["pelvis_imu"].q_IS_wxyz, _rot_z_quats(0.5 * t))
    assert _same(table["femur_r_imu"].q_IS_wxyz, _rot_z_quats(1.0 * t))
    assert _same(table["tibia_r_imu"].q_IS_wxyz, _rot_z_quats(0.5 * t))
    assert [s.orientation for s in summary.sensors] == ["file"] * 3


def test_rate_option_and_duplicate_names(tmp_path, caplog):
    a = _write_spin(tmp_path / "a.sto", np.arange(0, 101) / 100.0, 1.0)
    (tmp_path / "sub").mkdir()
    b = _write_spin(tmp_path / "sub" / "a.sto", np.arange(0, 101) / 100.0, 1.0)
    with caplog.at_level("WARNING"):
        summary = import_imu_files([a, b], tmp_path / "o.sto", rate_hz=25.0)
    assert [s.name for s in summary.sensors] == ["a_imu", "a_imu_2"] and "is taken" in caplog.text
    assert summary.samples == 26 and read_opensense_sto(tmp_path / "o.sto")["a_imu_2"].rate_hz == 25.0


def test_no_common_span_and_bad_arguments(tmp_path):
    a = _write_spin(tmp_path / "a.sto", np.arange(0, 11) / 10.0, 1.0)
    b = _write_spin(tmp_path / "b.sto", 5.0 + np.arange(0, 11) / 10.0, 1.0)
    with pytest.raises(ValueError, match=r"share no time span .*a\.sto.*b\.sto"):
        import_imu_files([a, b], tmp_path / "o.sto")
    with pytest.raises(ValueError, match=r"out: output folder '.*missing' does not exist"):
        import_imu_files([a], tmp_path / "missing" / "o.sto")
    with pytest.raises(ValueError, match=r"format: expected one of \['auto'"):
        import_imu_files([a], tmp_path / "o.sto", format="fbx")
    with pytest.raises(ValueError, match=r"nope\.txt: IMU file not found"):
        import_imu_files([tmp_path / "nope.txt"], tmp_path / "o.sto")
    with pytest.raises(ValueError, match="rate_hz: expected a positive rate"):
        import_imu_files([a], tmp_path / "o.sto", rate_hz=-1.0)
    assert not (tmp_path / "o.sto").exists()


def test_corrupted_sto_names_the_file(tmp_path):
    a = _write_spin(tmp_path / "a.sto", np.arange(0, 11) / 10.0, 1.0)
    text = a.read_text()
    bad = tmp_path / "bad.sto"
    bad.write_text(text[:-7])  # cut inside the last number
    with pytest.raises(ValueError, match=r"bad\.sto"):
        import_imu_files([a, bad], tmp_path / "o.sto")
    bad.write_text(text.replace("0.1\t", "0.1x\t", 1))
    with pytest.raises(ValueError, match=r"bad\.sto: line \d+"):
        import_imu_files([bad], tmp_path / "o.sto")
    bad.write_bytes(b"")
    with pytest.raises(ValueError, match=r"bad\.sto: empty file"):
        import_imu_files([bad], tmp_path / "o.sto")


@settings(max_examples=40)
@given(n=st.integers(2, 30), seed=st.integers(0, 2**31 - 1))
def test_slerp_resample_properties(n, seed):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.01, 0.1, n))
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[1:] = np.where(rng.random((n - 1, 1)) < 0.5, q[1:], -q[1:])
    back = slerp_resample(t, q, t)
    assert _same(back, q, 1e-9)  # through the samples
    mid = slerp_resample(t, q, (t[:-1] + t[1:]) / 2)
    assert np.allclose(np.linalg.norm(mid, axis=1), 1.0)
    # halfway in angle between neighbours (shortest path)
    R0, R1, Rm = quat_to_matrix(q[:-1]), quat_to_matrix(q[1:]), quat_to_matrix(mid)

    def ang(A, B):
        return np.arccos(np.clip((np.trace(A.swapaxes(-1, -2) @ B, axis1=-2, axis2=-1) - 1) / 2, -1, 1))

    assert np.allclose(ang(R0, Rm), ang(R0, R1) / 2, atol=1e-6)
    ends = slerp_resample(t, q, [t[0] - 1.0, t[-1] + 1.0])  # held at the ends
    assert _same(ends, q[[0, -1]], 1e-9)


# ----------------------------------------------------------------------------- real recordings
def test_real_xsens_with_orientations(shared_data, tmp_path, capsys):
    src = shared_data / "imu" / "data_xsens.txt"
    out = tmp_path / "xsens.sto"
    assert _cli([str(src), "--out", str(out)]) == 0
    line = capsys.readouterr().out.splitlines()
    assert line[0].startswith("data_xsens: 953 samples at 50 Hz, 19.040 s (orientations from the file")
    assert line[-1].startswith(f"wrote {out}: 1 sensors x 953 samples at 50 Hz")
    rec = read_opensense_sto(out)["data_xsens"]
    from vimocap.io import read_xsens_txt

    orig = read_xsens_txt(src)
    assert np.allclose(rec.t, orig.t) and _same(rec.q_IS_wxyz, orig.q_IS_wxyz, 1e-12)


def test_real_raw_files_need_fuse(shared_data, tmp_path, capsys):
    files = [str(shared_data / "imu" / f"walking_xsens_{p}Leg.txt") for p in ("upper", "lower")]
    with pytest.raises(ValueError, match=r"walking_xsens_upperLeg\.txt: sensor .* has no orientations.*--fuse"):
        _cli([*files, "--out", str(tmp_path / "legs.sto")])
    assert _cli([*files, str(shared_data / "imu" / "LeftFoot-marche01.c3d"), "--fuse", "--json",
                 "--out", str(tmp_path / "legs.sto")]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [s["name"] for s in doc["sensors"]] == ["walking_xsens_upperLeg", "walking_xsens_lowerLeg",
                                                   "LeftFoot-marche01"]
    assert [s["orientation"] for s in doc["sensors"]] == ["fused"] * 3
    assert [s["rate_hz"] for s in doc["sensors"]] == [120.0, 120.0, 1200.0]
    assert doc["sensors"][0]["samples"] == 3511 and doc["rate_hz"] == 120.0
    assert doc["duration_s"] == pytest.approx(13.539, abs=0.01)  # the foot recording is the shortest
    table = read_opensense_sto(tmp_path / "legs.sto")
    assert list(table) == [s["name"] for s in doc["sensors"]] and len(table["LeftFoot-marche01"].t) == doc["samples"]
    # fused with a magnetometer: z is up, so a sensor's specific force at rest points along +z of I
    foot = read_imu_files([shared_data / "imu" / "LeftFoot-marche01.c3d"], fuse=True)[0][0]
    up = np.einsum("nij,nj->ni", quat_to_matrix(foot.q_IS_wxyz[-1000:]), foot.acc[-1000:])
    assert np.median(up[:, 2] / np.linalg.norm(up, axis=1)) > 0.99


def test_real_truncated_and_corrupted_xsens(shared_data, tmp_path):
    data = (shared_data / "imu" / "data_xsens.txt").read_bytes()
    cut = tmp_path / "cut_xsens.txt"
    cut.write_bytes(data[: len(data) // 2])  # cut mid-line, no final newline
    with pytest.raises(ValueError, match=r"cut_xsens\.txt"):
        import_imu_files([cut], tmp_path / "o.sto")
    bad = tmp_path / "bad_xsens.txt"
    lines = data.split(b"\n")
    lines[20] = lines[20].replace(b"\t", b"\tzz", 1)
    bad.write_bytes(b"\n".join(lines))
    with pytest.raises(ValueError, match=r"bad_xsens\.txt: line 21"):
        _cli([str(bad), "--out", str(tmp_path / "o.sto")])
    c3d = tmp_path / "cut.c3d"
    c3d.write_bytes((shared_data / "imu" / "LeftFoot-marche01.c3d").read_bytes()[:20000])
    with pytest.raises(ValueError, match=r"cut\.c3d"):
        import_imu_files([c3d], tmp_path / "o.sto", fuse=True)
    assert not (tmp_path / "o.sto").exists()


def test_cli_main_exit_code(tmp_path, capsys, monkeypatch):
    from vimocap.cli import main

    if import_cli not in main._COMMANDS:  # until the lead registers it
        monkeypatch.setattr(main, "_COMMANDS", (*main._COMMANDS, import_cli))
    a = _write_spin(tmp_path / "a.sto", np.arange(0, 11) / 10.0, 1.0)
    assert main.main(["import", str(a), "--out", str(tmp_path / "o.sto")]) == 0
    assert main.main(["import", str(tmp_path / "nope.sto"), "--out", str(tmp_path / "o.sto")]) == 2
    assert "nope.sto: IMU file not found" in capsys.readouterr().err


def test_mat_only_mt_manager_files_import_without_fuse(tmp_path, caplog, capsys):
    """MT Manager 2019+ files with only Mat[i][j] orientation columns: the orientations are read
    (no --fuse); without a rate line or clock column --input-rate gives the rate; gaps are named."""
    from test_io_xsens_txt import MTM_HEADER_NO_RATE, mtm_export

    q = _rot_z_quats(np.linspace(0.0, 1.0, 101))
    clock = mtm_export(tmp_path, q, kinds=("mat",), header=MTM_HEADER_NO_RATE, name="pelvis.txt", dropouts={40})
    out = tmp_path / "o.sto"
    with caplog.at_level("WARNING"):
        summary = import_imu_files([clock], out)
    assert summary.rate_hz == pytest.approx(100.0) and summary.sensors[0].orientation == "file"
    assert "pelvis.txt [pelvis]: 1 gap(s), 1 sample(s) missing: slerp interpolates" in caplog.text
    got = read_opensense_sto(out)["pelvis"]
    assert _same(got.q_IS_wxyz, _rot_z_quats(got.t), tol=1e-5)  # z turns 1 rad over 1 s
    # no rate line and no SampleTimeFine: the error names --input-rate, which then reads it
    lines = clock.read_text().splitlines()
    bare = tmp_path / "bare.txt"
    bare.write_text("\n".join(["\t".join(ln.split("\t")[:1] + ln.split("\t")[4:]) for ln in lines[3:]]) + "\n")
    with pytest.raises(ValueError, match=r"bare\.txt: .*--input-rate"):
        _cli([str(bare), "--out", str(out)])
    assert _cli([str(bare), "--out", str(out), "--input-rate", "100"]) == 0
    assert "bare: 100 samples at 100 Hz" in capsys.readouterr().out
