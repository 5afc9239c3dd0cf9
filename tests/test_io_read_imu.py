"""read_imu / detect_format: dispatch on extension and content, clear errors for unknown formats."""

from __future__ import annotations

import shutil

import pytest

from vimocap.io import FORMATS, detect_format, read_imu


@pytest.mark.parametrize("name, fmt", [
    ("walking_xsens_upperLeg.txt", "xsens_txt"),
    ("data_xsens.txt", "xsens_txt"),
    ("LeftFoot-marche01.c3d", "c3d"),
])
def test_real_files_are_detected(shared_data, name, fmt):
    assert detect_format(shared_data / "imu" / name) == fmt


def test_content_wins_over_a_wrong_extension(shared_data, tmp_path):
    p = tmp_path / "thigh.log"
    shutil.copy(shared_data / "imu" / "walking_xsens_upperLeg.txt", p)
    assert detect_format(p) == "xsens_txt"
    assert read_imu(p).n_samples == 3511
    q = tmp_path / "orient.txt"
    q.write_text("DataRate=10\nendheader\ntime\ta\n0\t1,0,0,0\n0.1\t1,0,0,0\n")
    assert detect_format(q) == "opensense_sto" and read_imu(q).name == "a"


def test_explicit_format(shared_data, tmp_path):
    r = read_imu(shared_data / "imu" / "data_xsens.txt", format="xsens_txt", rate_hz=50.0)
    assert r.rate_hz == 50.0
    with pytest.raises(ValueError, match=r"format: expected one of"):
        read_imu(shared_data / "imu" / "data_xsens.txt", format="vicon")
    assert set(FORMATS) == {"xsens_txt", "opensense_sto", "movella_dot", "c3d", "apdm_csv", "apdm_h5"}


def test_unknown_format_is_a_clear_error(tmp_path):
    p = tmp_path / "notes.txt"
    p.write_text("hello\nworld\n")
    with pytest.raises(ValueError, match=r"notes\.txt: unknown IMU file format \(supported: Xsens"):
        read_imu(p)
    e = tmp_path / "empty.csv"
    e.write_bytes(b"")
    with pytest.raises(ValueError, match=r"empty\.csv: empty file"):
        read_imu(e)
    with pytest.raises(FileNotFoundError):
        read_imu(tmp_path / "missing.txt")


def test_a_text_file_named_c3d_is_rejected(tmp_path):
    p = tmp_path / "x.c3d"
    p.write_text("Counter\tAcc_X\tAcc_Y\tAcc_Z\n" * 200)
    with pytest.raises(ValueError, match=r"x\.c3d: .*not a C3D file"):
        read_imu(p)
