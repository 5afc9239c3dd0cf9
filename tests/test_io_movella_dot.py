"""Movella DOT CSV exports: a realistic file written here, SampleTimeFine wrap at 2^32, deg/s gyro, gaps."""

from __future__ import annotations

import numpy as np
import pytest

from vimocap.geometry import geodesic_angle, matrix_to_quat, quat_to_matrix, rot_z
from vimocap.io import detect_format, read_imu, read_movella_dot_csv

RATE = 60
WRAP = 1 << 32
COLUMNS = ("PacketCounter,SampleTimeFine,Euler_X,Euler_Y,Euler_Z,Quat_W,Quat_X,Quat_Y,Quat_Z,"
           "Acc_X,Acc_Y,Acc_Z,Gyr_X,Gyr_Y,Gyr_Z,Mag_X,Mag_Y,Mag_Z,Status")
HEADER = (
    "DeviceTag:,DOT_R_shank\n"
    "FirmwareVersion:,2.4.0\n"
    "AppVersion:,2023.6.0\n"
    "SyncStatus:,Synced\n"
    "OutputRate:,60Hz\n"
    "FilterProfile:,General\n"
    "Measurement Mode:,Custom Mode 4\n"
    "StartTime:,2024-03-12 10:21:03 UTC+01:00\n"
)
N_HEADER = HEADER.count("\n") + 1  # + the column line


def dot_rows(n=61, stf0=WRAP - 10 * 16667 - 3, yaw_rate_deg=90.0, counter0=1000):
    """A sensor lying flat, turning about its z axis at ``yaw_rate_deg`` deg/s (DOT's gyro unit)."""
    rows = []
    for k in range(n):
        stf = (stf0 + round(k * 1e6 / RATE)) % WRAP  # microseconds, wraps at 2^32
        yaw = yaw_rate_deg * k / RATE
        q = matrix_to_quat(rot_z(np.deg2rad(yaw)))
        vals = [counter0 + k, stf, 0.0, 0.0, (yaw + 180) % 360 - 180, *q, 0.02, -0.01, 9.81,
                0.0, 0.0, yaw_rate_deg, 0.41 * np.cos(np.deg2rad(yaw)), -0.41 * np.sin(np.deg2rad(yaw)), -0.9, 0]
        rows.append(",".join(f"{v:.6f}" if isinstance(v, float) else str(v) for v in vals))
    return rows


def _write(tmp_path, rows, header=HEADER, columns=COLUMNS, name="dot.csv", trailing=""):
    p = tmp_path / name
    p.write_text(header + columns + trailing + "\n" + "".join(r + trailing + "\n" for r in rows))
    return p


def test_realistic_export(tmp_path):
    p = _write(tmp_path, dot_rows())
    assert detect_format(p) == "movella_dot"
    r = read_imu(p)
    assert r.name == "DOT_R_shank" and r.rate_hz == 60.0 and r.n_samples == 61
    assert r.metadata["header"]["FilterProfile"] == "General"
    # SampleTimeFine wraps at 2^32 after sample 10: time stays uniform
    np.testing.assert_allclose(np.diff(r.t), 1 / 60, atol=1e-6)
    assert r.t[-1] == pytest.approx(1.0, abs=1e-6)
    assert r.metadata["gaps"] == []
    assert r.counter[0] == 1000
    # gyro: 90 deg/s in the file -> pi/2 rad/s
    np.testing.assert_allclose(r.gyr[:, 2], np.pi / 2, atol=1e-6)
    assert np.median(np.linalg.norm(r.acc, axis=1)) == pytest.approx(9.81, abs=0.01)
    # ENU orientation agrees with the integrated gyro: +90 deg about z after 1 s
    R = quat_to_matrix(r.q_IS_wxyz)
    assert np.degrees(geodesic_angle(R[-1], rot_z(np.pi / 2))) < 1e-3
    np.testing.assert_allclose(np.linalg.norm(r.q_IS_wxyz, axis=1), 1.0, atol=1e-12)


def test_euler_only_export_matches_quaternions(tmp_path):
    full = read_movella_dot_csv(_write(tmp_path, dot_rows()))
    cols = COLUMNS.split(",")
    keep = [i for i, c in enumerate(cols) if not c.startswith("Quat_")]
    rows = [",".join(r.split(",")[i] for i in keep) for r in dot_rows()]
    euler = read_movella_dot_csv(_write(tmp_path, rows, columns=",".join(cols[i] for i in keep), name="e.csv"))
    ang = geodesic_angle(quat_to_matrix(euler.q_IS_wxyz), quat_to_matrix(full.q_IS_wxyz))
    assert np.degrees(ang).max() < 1e-3


def test_xsens_reader_refuses_a_dot_export(tmp_path):
    from vimocap.io import read_xsens_txt

    with pytest.raises(ValueError, match="looks like a Movella DOT export"):
        read_xsens_txt(_write(tmp_path, dot_rows(), header=""), rate_hz=60.0)
    with pytest.raises(ValueError, match="not an Xsens export"):
        read_xsens_txt(_write(tmp_path, dot_rows()), rate_hz=60.0)


def test_trailing_commas_and_rad_s_option(tmp_path):
    p = _write(tmp_path, dot_rows(), trailing=",")
    r = read_movella_dot_csv(p, gyr_unit="rad/s")
    np.testing.assert_allclose(r.gyr[:, 2], 90.0)
    with pytest.raises(ValueError, match="gyr_unit"):
        read_movella_dot_csv(p, gyr_unit="rpm")


def test_gaps_from_packet_counter_and_clock(tmp_path, caplog):
    rows = dot_rows()
    kept = rows[:5] + rows[8:]  # 3 packets lost
    with caplog.at_level("WARNING"):
        r = read_movella_dot_csv(_write(tmp_path, kept))
    assert r.metadata["gaps"] == [(5, 3)]
    assert r.t[5] - r.t[4] == pytest.approx(4 / 60, abs=1e-6)
    assert "gap" in caplog.text


def test_no_header_rate_from_the_clock(tmp_path):
    r = read_movella_dot_csv(_write(tmp_path, dot_rows(), header=""))
    assert r.rate_hz == pytest.approx(60.0, rel=1e-4)
    assert r.name == "dot"


@pytest.mark.parametrize("mutate, match", [
    (lambda rows: rows[:3] + [rows[2]] + rows[3:], r"line 13, column 'SampleTimeFine': counter repeats"),
    (lambda rows: rows[:3] + [rows[3].replace(",9.810000,", ",9.8.1,")] + rows[4:],
     r"line 13, column 'Acc_Z': expected a number, got '9.8.1'"),
    (lambda rows: rows[:3] + [rows[3].rsplit(",", 2)[0]] + rows[4:], r"line 13: expected 19 fields"),
    (lambda rows: rows[:3] + [rows[3].replace("0.000000,0.000000,90.000000", "0,0,inf")] + rows[4:],
     r"line 13, column 'Gyr_Z'"),
    (lambda rows: [], "no data lines"),
])
def test_malformed_names_file_and_line(tmp_path, mutate, match):
    with pytest.raises(ValueError, match=r"dot\.csv: " + match):
        read_movella_dot_csv(_write(tmp_path, mutate(dot_rows())))


def test_malformed_headers(tmp_path):
    with pytest.raises(ValueError, match="OutputRate='sixty'"):
        read_movella_dot_csv(_write(tmp_path, dot_rows(), header="OutputRate:,sixty\n"))
    with pytest.raises(ValueError, match="no column-name line"):
        read_movella_dot_csv(_write(tmp_path, dot_rows(), columns="Foo,Bar"))
    cols = COLUMNS.replace("Acc_Y", "Acc_Q")
    with pytest.raises(ValueError, match=r"line 9: incomplete column group"):
        read_movella_dot_csv(_write(tmp_path, dot_rows(), columns=cols))


@pytest.mark.parametrize("stamp_row", [
    lambda r: ",".join(r.split(",")[:2]),  # only PacketCounter,SampleTimeFine
    lambda r: ",".join(r.split(",")[:2] + [""] * 17),  # the data fields there but empty
])
def test_trailing_timestamp_only_rows_are_removed_and_counted(tmp_path, caplog, stamp_row):
    rows = dot_rows()
    extra = [stamp_row(r) for r in dot_rows(n=64)[61:]]  # three more packets with no data
    with caplog.at_level("WARNING"):
        r = read_movella_dot_csv(_write(tmp_path, rows + extra))
    assert r.n_samples == 61 and r.metadata["timestamp_only_rows"] == 3
    assert "3 trailing row(s) with only a timestamp" in caplog.text
    np.testing.assert_allclose(r.gyr[:, 2], np.pi / 2, atol=1e-6)
    # before the end such a row is damage, named by its line
    with pytest.raises(ValueError, match=r"dot\.csv: line 15: a row with only a timestamp before the end"):
        read_movella_dot_csv(_write(tmp_path, rows[:5] + [stamp_row(rows[5])] + rows[6:]))


def test_declared_rate_checked_against_sample_time_fine(tmp_path):
    # a "60 Hz" file whose clock steps 167 per sample: 10 kHz ticks (Xsens MTi), not DOT microseconds
    ticks = [",".join([r.split(",")[0], str(100_000 + round(k * 1e4 / RATE))] + r.split(",")[2:])
             for k, r in enumerate(dot_rows())]
    with pytest.raises(ValueError, match=r"dot\.csv: header OutputRate='60Hz' disagrees with the SampleTimeFine "
                                         r"column: .* 6000 Hz \(100 times the declared rate: .*10 kHz ticks"):
        read_movella_dot_csv(_write(tmp_path, ticks))
    # without the header it is not read as 6000 Hz either (the old reader said 5988 Hz, silently)
    with pytest.raises(ValueError, match=r"dot\.csv: no OutputRate header, .* 6000 Hz, above any DOT output rate"):
        read_movella_dot_csv(_write(tmp_path, ticks, header=""))
    # a 30 Hz clock under a 60 Hz header
    slow = [",".join([r.split(",")[0], str(100_000 + round(k * 1e6 / 30))] + r.split(",")[2:])
            for k, r in enumerate(dot_rows())]
    with pytest.raises(ValueError, match=r"OutputRate='60Hz' disagrees .* i\.e\. 30 Hz$"):
        read_movella_dot_csv(_write(tmp_path, slow))


def test_rate_from_the_clock_is_logged(tmp_path, caplog):
    with caplog.at_level("WARNING"):
        r = read_movella_dot_csv(_write(tmp_path, dot_rows(), header=""))
    assert r.rate_hz == pytest.approx(60.0, rel=1e-4)
    assert "rate 60 Hz taken from the SampleTimeFine clock" in caplog.text


def test_dot_reader_refuses_an_xsens_export(tmp_path):
    p = tmp_path / "mtm.csv"
    p.write_text("// Update Rate: 100.0Hz\nPacketCounter,SampleTimeFine,Quat_q0,Quat_q1,Quat_q2,Quat_q3\n"
                 "0,100,1,0,0,0\n1,200,1,0,0,0\n")
    with pytest.raises(ValueError, match=r"mtm\.csv: line 2: this looks like an Xsens MT Manager export"):
        read_movella_dot_csv(p)
    assert detect_format(p) == "xsens_txt"
