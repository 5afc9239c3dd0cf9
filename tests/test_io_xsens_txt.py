"""Xsens MT Manager text exports: the real recordings, counter wrap-around, gaps and errors."""

from __future__ import annotations

import numpy as np
import pytest

from vimocap.geometry import quat_to_matrix
from vimocap.io import read_imu, read_xsens_txt

HEADER = "// Start Time: 0\r\n// Sample rate: 100.0Hz\r\n// Scenario: 5.9\r\n// Firmware Version: 2.5.1\r\n"
COLUMNS = "Counter\tAcc_X\tAcc_Y\tAcc_Z\tGyr_X\tGyr_Y\tGyr_Z\tMag_X\tMag_Y\tMag_Z\t\r\n"


def _line(counter, acc=(0.0, 0.0, 9.81), gyr=(0.01, -0.02, 0.03), mag=(0.5, 0.0, -0.8)):
    vals = [*acc, *gyr, *mag]
    return f"{counter}\t" + "\t".join(f"{v:.6f}" for v in vals) + "\t\r\n"


def _write(tmp_path, body, name="x.txt", header=HEADER, columns=COLUMNS):
    p = tmp_path / name
    p.write_bytes((header + columns + body).encode())
    return p


def test_real_thigh_and_shank(shared_data):
    up = read_xsens_txt(shared_data / "imu" / "walking_xsens_upperLeg.txt")
    lo = read_xsens_txt(shared_data / "imu" / "walking_xsens_lowerLeg.txt")
    for r in (up, lo):
        assert r.n_samples == 3511
        assert r.rate_hz == 120.0
        assert r.counter[0] == 37328 and r.counter[-1] == 37328 + 3510
        assert r.metadata["gaps"] == []
        assert r.q_IS_wxyz is None  # no orientations in these files
        assert r.t[-1] == pytest.approx(3510 / 120)
        still = slice(0, 180)  # the first 1.5 s: standing
        assert np.median(np.linalg.norm(r.acc[still], axis=1)) == pytest.approx(9.81, abs=0.15)
        assert np.median(np.linalg.norm(r.gyr[still], axis=1)) < 0.05  # rad/s, not deg/s
        assert np.max(np.linalg.norm(r.gyr, axis=1)) < 15  # rad/s while walking
        assert 0.8 < np.median(np.linalg.norm(r.mag, axis=1)) < 1.3  # a.u. (1 = Xsens lab field)
        assert r.metadata["header"]["Firmware Version"] == "2.5.1"
    np.testing.assert_array_equal(up.counter, lo.counter)  # recorded together


def test_real_with_orientations_is_z_up(shared_data):
    r = read_xsens_txt(shared_data / "imu" / "data_xsens.txt")
    assert r.n_samples == 953 and r.rate_hz == 50.0
    assert r.counter[0] == 2552
    np.testing.assert_allclose(np.linalg.norm(r.q_IS_wxyz, axis=1), 1.0, atol=1e-12)
    # R_IS maps S to a Z-up I: the up direction seen in S (R_IS^T e_z) is where a resting
    # accelerometer points
    R = quat_to_matrix(r.q_IS_wxyz)
    up_S = R[:, 2, :]
    quiet = (np.linalg.norm(r.gyr, axis=1) < 0.3) & (np.abs(np.linalg.norm(r.acc, axis=1) - 9.81) < 0.3)
    assert quiet.sum() > 50
    cosang = np.sum(up_S[quiet] * r.acc[quiet], axis=1) / np.linalg.norm(r.acc[quiet], axis=1)
    assert np.median(np.degrees(np.arccos(np.clip(cosang, -1, 1)))) < 5.0


def test_read_imu_dispatches_xsens(shared_data):
    r = read_imu(shared_data / "imu" / "data_xsens.txt")
    assert r.metadata["format"] == "xsens_txt"


def test_counter_wrap_is_unwrapped(tmp_path):
    counters = [65532, 65533, 65534, 65535, 0, 1, 2, 3]
    p = _write(tmp_path, "".join(_line(c) for c in counters))
    r = read_xsens_txt(p)
    assert r.counter.tolist() == list(range(65532, 65540))
    np.testing.assert_allclose(np.diff(r.t), 0.01)
    assert r.metadata["gaps"] == []


def test_gaps_are_reported_and_keep_their_time(tmp_path, caplog):
    counters = [65534, 65535, 2, 3, 4, 10]  # 0, 1 missing across the wrap; 5..9 missing
    p = _write(tmp_path, "".join(_line(c) for c in counters))
    with caplog.at_level("WARNING"):
        r = read_xsens_txt(p)
    assert r.metadata["gaps"] == [(2, 2), (5, 5)]
    np.testing.assert_allclose(r.t, (np.array([0, 1, 4, 5, 6, 12])) / 100.0)
    assert "gap" in caplog.text


def test_counter_jumping_back_names_the_line(tmp_path):
    p = _write(tmp_path, "".join(_line(c) for c in [100, 101, 102, 50, 51]))
    with pytest.raises(ValueError, match=r"x\.txt: line 9, column 'Counter': counter jumps back"):
        read_xsens_txt(p)


def test_rate_from_argument_when_header_has_none(tmp_path):
    p = _write(tmp_path, "".join(_line(c) for c in range(5)), header="")
    with pytest.raises(ValueError, match="rate_hz"):
        read_xsens_txt(p)
    r = read_xsens_txt(p, rate_hz=40.0)
    assert r.rate_hz == 40.0 and r.t[-1] == pytest.approx(0.1)


def test_euler_columns_become_quaternions(tmp_path):
    cols = "PacketCounter\tRoll\tPitch\tYaw\n"
    p = _write(tmp_path, "0\t0.0\t0.0\t90.0\n1\t0\t0\t90\n", header="// Sample rate: 10Hz\n", columns=cols)
    r = read_xsens_txt(p)
    R = quat_to_matrix(r.q_IS_wxyz[0])
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)  # yaw +90 deg about z


def test_old_quaternion_column_names(tmp_path):
    cols = "Counter\tQuat_q0\tQuat_q1\tQuat_q2\tQuat_q3\n"
    p = _write(tmp_path, "0\t1\t0\t0\t0\n1\t0.7071068\t0\t0\t0.7071068\n", header="// Sample rate: 10Hz\n",
               columns=cols)
    r = read_xsens_txt(p)
    np.testing.assert_allclose(r.q_IS_wxyz[1], [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-7)


@pytest.mark.parametrize("body, match", [
    ("0\t1\t2\n", r"line 6: expected 10 fields"),
    (_line(0) + _line(1).replace("9.810000", "9.8x"), r"line 7, column 'Acc_Z': expected a number, got '9.8x'"),
    (_line(0) + _line(1).replace("9.810000", "nan"), r"line 7, column 'Acc_Z'"),
    (_line(0) + _line(1).replace("9.810000", "1e999"), r"line 7, column 'Acc_Z': number .* out of range"),
    (_line(0) + _line(1).replace("1\t", "1.5\t", 1), r"line 7, column 'Counter': expected an integer"),
    (_line(0) + "\r\n" + _line(1), r"line 7: empty line inside the data"),
    (_line(0) + _line(1).rstrip("\r\n"), r"line 7: the file ends inside this line"),
    ("", r"no data lines"),
])
def test_malformed_data_names_file_and_line(tmp_path, body, match):
    p = _write(tmp_path, body)
    with pytest.raises(ValueError, match=r"x\.txt.*" + match):
        read_xsens_txt(p)


@pytest.mark.parametrize("columns, match", [
    ("Counter\tAcc_X\tAcc_Y\n", "incomplete column group"),
    ("Counter\tAcc_X\tAcc_X\tAcc_Z\n", "column names: expected unique names, 'Acc_X' is given twice"),
    ("Counter\tFoo\tBar\n", "not an Xsens export"),
])
def test_bad_column_lines(tmp_path, columns, match):
    p = _write(tmp_path, "0\t1\t2\n", columns=columns)
    with pytest.raises(ValueError, match=r"x\.txt: line 5: .*" + match):
        read_xsens_txt(p)


def test_empty_file(tmp_path):
    p = tmp_path / "e.txt"
    p.write_bytes(b"")
    with pytest.raises(ValueError, match=r"e\.txt: empty file"):
        read_xsens_txt(p)
    p.write_bytes(b"// Sample rate: 100Hz\n")
    with pytest.raises(ValueError, match=r"e\.txt: no column-name line"):
        read_xsens_txt(p)


# --- MT Manager 2019-2022 exports: Mat[i][j] orientation, no rate line, any separator, dropouts ---

from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from vimocap.geometry import euler_to_matrix, geodesic_angle, matrix_to_euler, matrix_to_quat, rot_z  # noqa: E402
from vimocap.io import detect_format  # noqa: E402
from vimocap.io.xsens_txt import MAT_COLUMNS, xsens_mat_to_rotation  # noqa: E402

#: MT Manager lists the matrix column by column (Mat[1][1], Mat[2][1], Mat[3][1], Mat[1][2], ...).
MTM_MAT_ORDER = [f"Mat[{i}][{j}]" for j in (1, 2, 3) for i in (1, 2, 3)]
MTM_HEADER = "// Start Time: Unknown\n// Update Rate: 100.0Hz\n// Filter Profile: human (46.1)\n" \
             "// Option Flags: AHS Disabled, ICC Disabled\n// Firmware Version: 4.0.2\n"
MTM_HEADER_NO_RATE = "// Start Time: Unknown\n// Filter Profile: human (46.1)\n// Firmware Version: 4.0.2\n"
ORIENTATION_COLUMNS = {
    "quat": ["Quat_q0", "Quat_q1", "Quat_q2", "Quat_q3"],
    "mat": MTM_MAT_ORDER,
    "euler": ["Roll", "Pitch", "Yaw"],
}


def _orientation_values(kind, q):
    R = quat_to_matrix(q)
    if kind == "quat":
        return list(q)
    if kind == "mat":
        return [R[int(n[4]) - 1, int(n[7]) - 1] for n in MTM_MAT_ORDER]
    yaw, pitch, roll = np.degrees(matrix_to_euler(R, "zyx", intrinsic=True))
    return [roll, pitch, yaw]


def mtm_export(tmp_path, q, *, kinds=("quat",), sep="\t", rate=100.0, counter0=0, stf0=123456, header=MTM_HEADER,
               name="mtm.txt", dropouts=(), missing="NaN", counter=True, utc=True):
    """An MT Manager 2019+ style export of the orientations ``q`` (N, 4), 6 decimals as MT Manager writes.

    kinds: orientation encodings written side by side. dropouts: sample indices whose data fields
    are ``missing`` (the counter and clock stay). stf0: the first SampleTimeFine (10 kHz ticks).
    """
    cols = (["PacketCounter"] if counter else []) + ["SampleTimeFine"]
    cols += ["UTC_Nano", "UTC_Year"] if utc else []
    cols += ["Acc_X", "Acc_Y", "Acc_Z"] + [c for k in kinds for c in ORIENTATION_COLUMNS[k]]
    lines = [sep.join(cols)]
    for k, qk in enumerate(q):
        keys = ([(counter0 + k) % 65536] if counter else []) + [(stf0 + round(k * 1e4 / rate)) % (1 << 32)]
        keys += [0, 2021] if utc else []
        vals = [0.01, -0.02, 9.81] + [v for kind in kinds for v in _orientation_values(kind, qk)]
        text = [f"{v:.6f}" for v in vals] if k not in dropouts else [missing] * len(vals)
        lines.append(sep.join([str(x) for x in keys] + text))
    p = tmp_path / name
    p.write_text(header + "\n".join(lines) + "\n")
    return p


def _angles_deg(q1, q2):
    return np.degrees(geodesic_angle(quat_to_matrix(q1), quat_to_matrix(q2)))


def test_convention_xsens_mat_is_row_i_column_j_of_R_GS(tmp_path):
    # a sensor turned +90 deg about z: its x axis points along G's y, so R_GS[1, 0] = Mat[2][1] = 1
    R = rot_z(np.pi / 2)
    mat = {f"Mat[{i}][{j}]": R[i - 1, j - 1] for i in (1, 2, 3) for j in (1, 2, 3)}
    assert mat["Mat[2][1]"] == pytest.approx(1.0)
    np.testing.assert_allclose(xsens_mat_to_rotation([mat[c] for c in MAT_COLUMNS]), R, atol=1e-15)
    r = read_xsens_txt(mtm_export(tmp_path, np.repeat(matrix_to_quat(R)[None], 3, axis=0), kinds=("mat",)))
    np.testing.assert_allclose(quat_to_matrix(r.q_IS_wxyz[0]) @ [1, 0, 0], [0, 1, 0], atol=1e-6)
    assert r.metadata["orientation_columns"] == "Mat[i][j]"


def test_convention_xsens_mat_matches_opensims_reader(tmp_path):
    """OpenSim's own XsensDataReader (what OpenSense reads MT Manager files with) gives the same
    quaternions from a Mat-only file as this reader."""
    osim = pytest.importorskip("opensim", reason="the opensim package (pip install opensim; the bench extra) "
                                                 "is not installed")
    osim.Logger.removeFileSink()  # OpenSim would write opensim.log into the working directory
    q = matrix_to_quat(euler_to_matrix(np.deg2rad([[30.0, 20.0, 10.0], [-120.0, 45.0, 170.0]]), "zyx",
                                       intrinsic=True))
    p = mtm_export(tmp_path, q, kinds=("mat",), name="trial_00B421AF.txt", utc=False)
    settings = osim.XsensDataReaderSettings()
    settings.set_data_folder(str(tmp_path) + "/")
    settings.set_trial_prefix("trial")
    settings.append_ExperimentalSensors(osim.ExperimentalSensor("_00B421AF", "pelvis_imu"))
    reader = osim.XsensDataReader(settings)
    tables = reader.read(str(tmp_path) + "/")  # kept: the table is a view into it (freeing it crashes)
    table = reader.getOrientationsTable(tables)
    theirs = np.array([[table.getRowAtIndex(k).getElt(0, 0).get(i) for i in range(4)] for k in range(len(q))])
    ours = read_xsens_txt(p).q_IS_wxyz
    assert np.max(_angles_deg(ours, theirs)) < 1e-3


@st.composite
def _quaternions(draw, n=6):
    q = np.array([[draw(st.floats(-1, 1)) for _ in range(4)] for _ in range(n)])
    norm = np.linalg.norm(q, axis=1)
    return q[norm > 0.1] / norm[norm > 0.1, None]


@given(q=_quaternions(), sep=st.sampled_from(["\t", ",", ";", " "]))
def test_mat_and_euler_columns_agree_with_quaternions(tmp_path_factory, q, sep):
    if len(q) < 2:
        return
    tmp = tmp_path_factory.mktemp("mtm")
    both = read_xsens_txt(mtm_export(tmp, q, kinds=("quat", "mat", "euler"), sep=sep))
    assert both.metadata["orientation_columns"] == "Quat_*"
    for kind in ("mat", "euler"):
        only = read_xsens_txt(mtm_export(tmp, q, kinds=(kind,), sep=sep, name=f"{kind}.txt"))
        assert only.n_samples == len(q)
        # the same file's quaternion columns, and the rotation written
        assert np.max(_angles_deg(only.q_IS_wxyz, both.q_IS_wxyz)) < 0.1
        assert np.max(_angles_deg(only.q_IS_wxyz, q)) < 0.1
    np.testing.assert_allclose(both.acc, np.tile([0.01, -0.02, 9.81], (len(q), 1)))


def test_mat_columns_that_are_not_a_rotation_name_the_line(tmp_path):
    p = mtm_export(tmp_path, np.tile([1.0, 0, 0, 0], (4, 1)), kinds=("mat",))
    lines = p.read_text().splitlines()
    fields = lines[8].split("\t")
    fields[-1] = "-1.000000"  # Mat[3][3] = -1: a reflection
    lines[8] = "\t".join(fields)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"mtm\.txt: line 9, column 'Mat\[1\]\[1\]': .*not a rotation matrix"):
        read_xsens_txt(p)


@pytest.mark.parametrize("rate", [100.0, 60.0, 400.0])
def test_rate_from_sample_time_fine_when_the_header_has_none(tmp_path, caplog, rate):
    q = np.tile([1.0, 0, 0, 0], (50, 1))
    p = mtm_export(tmp_path, q, rate=rate, counter0=65520, stf0=(1 << 32) - 300, header=MTM_HEADER_NO_RATE)
    with caplog.at_level("WARNING"):
        r = read_xsens_txt(p)
    # 60 Hz in 10 kHz ticks steps by 166 or 167: the whole span gives the rate
    assert r.rate_hz == pytest.approx(rate, rel=1e-3)
    assert r.metadata["rate_source"] == "SampleTimeFine"
    assert "rate" in caplog.text and "SampleTimeFine" in caplog.text
    assert r.counter[-1] - r.counter[0] == 49  # the counter wrapped at 65535 and the clock at 2^32
    assert r.t[-1] == pytest.approx(49 / rate, rel=1e-3)


def test_header_rate_checked_against_sample_time_fine(tmp_path):
    q = np.tile([1.0, 0, 0, 0], (20, 1))
    assert read_xsens_txt(mtm_export(tmp_path, q, rate=100.0)).metadata["rate_source"] == "header"
    p = mtm_export(tmp_path, q, rate=60.0)  # the header says 100 Hz
    with pytest.raises(ValueError, match=r"mtm\.txt: line 2: the header's rate 100 Hz disagrees with the "
                                         r"SampleTimeFine column \(59\.99"):
        read_xsens_txt(p)
    assert read_xsens_txt(p, rate_hz=60.0).rate_hz == 60.0


def test_no_rate_anywhere_asks_for_input_rate(tmp_path):
    p = _write(tmp_path, "".join(_line(c) for c in range(5)), header="// Firmware Version: 4.0.2\n")
    with pytest.raises(ValueError, match=r"x\.txt: no '// Sample rate.*--input-rate"):
        read_xsens_txt(p)


@pytest.mark.parametrize("sep", ["\t", ",", ";", " "])
def test_separators_are_detected(tmp_path, sep):
    q = np.tile([np.sqrt(0.5), 0, 0, np.sqrt(0.5)], (5, 1))
    p = mtm_export(tmp_path, q, sep=sep)
    assert detect_format(p) == "xsens_txt"
    r = read_imu(p)
    assert r.metadata["format"] == "xsens_txt" and r.n_samples == 5
    assert r.metadata["delimiter"] == ("whitespace" if sep == " " else sep)
    np.testing.assert_allclose(r.q_IS_wxyz, q, atol=1e-6)


def test_space_export_with_aligned_columns(tmp_path):
    cols = "PacketCounter  Acc_X      Acc_Y      Acc_Z\n"
    body = "    0   0.010000  -0.020000   9.810000\n    1   0.010000  -0.020000   9.810000\n"
    p = _write(tmp_path, body, header="// Sample rate: 50Hz\n", columns=cols)
    r = read_xsens_txt(p)
    np.testing.assert_allclose(r.acc[1], [0.01, -0.02, 9.81])


def test_comma_export_with_sample_time_fine_is_xsens_not_dot(tmp_path):
    q = np.tile([1.0, 0, 0, 0], (5, 1))
    with_header = mtm_export(tmp_path, q, sep=",", name="a.csv")
    no_header = mtm_export(tmp_path, q, sep=",", name="b.csv", header="")  # Quat_q0, UTC_*: MT Manager names
    for p in (with_header, no_header):
        assert detect_format(p) == "xsens_txt"
        assert read_imu(p, rate_hz=100.0).metadata["format"] == "xsens_txt"
    ambiguous = tmp_path / "c.csv"
    ambiguous.write_text("PacketCounter,SampleTimeFine,Acc_X,Acc_Y,Acc_Z\n0,100,0,0,9.81\n1,200,0,0,9.81\n")
    with pytest.raises(ValueError, match=r"c\.csv: .*SampleTimeFine.*format='xsens_txt' or format='movella_dot'"):
        detect_format(ambiguous)
    assert read_imu(ambiguous, "xsens_txt").rate_hz == pytest.approx(100.0)


@given(data=st.data())
def test_nan_dropouts_are_gaps_counted_exactly(tmp_path_factory, data):
    n = 30
    dropped = sorted(data.draw(st.sets(st.integers(0, n - 1), max_size=n - 1), label="dropouts"))
    missing = data.draw(st.sampled_from(["NaN", "nan", "-nan", ""]), label="missing")
    counter = data.draw(st.booleans(), label="counter")
    sep = data.draw(st.sampled_from(["\t", ",", ";"]), label="sep")
    q = matrix_to_quat(rot_z(np.linspace(0, 1, n)))
    p = mtm_export(tmp_path_factory.mktemp("drop"), q, kinds=("quat", "mat"), dropouts=set(dropped),
                   missing=missing, counter=counter, sep=sep, counter0=65530)
    r = read_xsens_txt(p)
    kept = np.setdiff1d(np.arange(n), dropped)
    assert r.n_samples == len(kept)
    assert r.metadata["dropouts"] == len(dropped)
    inside = [k for k in dropped if kept[0] < k < kept[-1]]  # leading and trailing ones are no gaps
    assert sum(m for _, m in r.metadata["gaps"]) == len(inside)
    assert len(r.metadata["gaps"]) == len([k for k in inside if k - 1 not in inside])  # one gap per run
    np.testing.assert_allclose(r.t, (kept - kept[0]) / 100.0, atol=1e-12)  # every sample keeps its slot
    assert np.max(_angles_deg(r.q_IS_wxyz, q[kept])) < 1e-3  # nothing interpolated or shifted


def test_dropout_is_logged_and_a_partial_nan_line_is_damage(tmp_path, caplog):
    q = np.tile([1.0, 0, 0, 0], (6, 1))
    with caplog.at_level("WARNING"):
        r = read_xsens_txt(mtm_export(tmp_path, q, dropouts={2, 3}))
    assert r.metadata["gaps"] == [(2, 2)] and r.metadata["dropouts"] == 2
    assert "2 line(s) with every data field missing" in caplog.text and "not interpolated" in caplog.text
    p = mtm_export(tmp_path, q)
    lines = p.read_text().splitlines()
    lines[7] = lines[7].replace("9.810000", "NaN")
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"mtm\.txt: line 8, column 'Acc_Z': missing value \(NaN or empty\)"):
        read_xsens_txt(p)
    with pytest.raises(ValueError, match=r"every data line .* is a dropout"):
        read_xsens_txt(mtm_export(tmp_path, q, dropouts=set(range(6))))
