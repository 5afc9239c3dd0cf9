"""OpenSense .sto orientation files: the OpenSim layout, write/read round trips, atomic writes, errors."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from vimocap.io import read_imu, read_opensense_sto, write_opensense_sto

# as OpenSim 4.x STOFileAdapter<Quaternion> writes it (OpenSense example files)
OPENSIM_STO = (
    "DataRate=100.000000\n"
    "DataType=Quaternion\n"
    "version=3\n"
    "OpenSimVersion=4.1-2019-11-06-1b0f26f\n"
    "endheader\n"
    "time\tpelvis_imu\tfemur_r_imu\n"
    "0\t0.999980,0.006283,0.000000,0.000000\t0.707107,0.707107,0.000000,0.000000\n"
    "0.01\t0.999920,0.012566,0.000000,0.000000\t0.707107,0.000000,0.707107,0.000000\n"
    "0.02\t0.999822,0.018848,0.000000,0.000000\t0.707107,0.000000,0.000000,0.707107\n"
)


def _write(tmp_path, text, name="o.sto"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_reads_the_opensim_layout(tmp_path):
    table = read_opensense_sto(_write(tmp_path, OPENSIM_STO))
    assert list(table) == ["pelvis_imu", "femur_r_imu"]
    femur = table["femur_r_imu"]
    assert femur.rate_hz == 100.0 and femur.n_samples == 3
    np.testing.assert_allclose(femur.t, [0, 0.01, 0.02])
    # scalar first: "0.707107,0.707107,0,0" is 90 degrees about x
    np.testing.assert_allclose(femur.q_IS_wxyz[0], [np.sqrt(0.5), np.sqrt(0.5), 0, 0], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(femur.q_IS_wxyz, axis=1), 1.0, atol=1e-12)
    assert femur.metadata["header"]["OpenSimVersion"].startswith("4.1")


def test_read_imu_selects_a_sensor(tmp_path):
    p = _write(tmp_path, OPENSIM_STO)
    assert read_imu(p, sensor="pelvis_imu").name == "pelvis_imu"
    with pytest.raises(ValueError, match=r"2 sensors .* sensor="):
        read_imu(p)
    with pytest.raises(ValueError, match="no sensor 'tibia_r_imu'"):
        read_imu(p, sensor="tibia_r_imu")


def test_writer_layout(tmp_path):
    p = tmp_path / "w.sto"
    q = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    write_opensense_sto(p, [0.0, 0.5], {"femur_r_imu": q}, opensim_version="4.5")
    lines = p.read_text().splitlines()
    assert lines[:6] == ["DataRate=2.000000", "DataType=Quaternion", "version=3", "OpenSimVersion=4.5",
                         "endheader", "time\tfemur_r_imu"]
    assert lines[6] == "0.0\t1.0,0.0,0.0,0.0"
    assert not [f for f in os.listdir(tmp_path) if f != "w.sto"]  # no temporary file left


def _unit_quats(n, rng):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


@given(n=st.integers(1, 40), n_sensors=st.integers(1, 4), seed=st.integers(0, 2**32 - 1),
       t0=st.floats(-1e3, 1e3), rate=st.floats(1.0, 2000.0))
def test_round_trip_is_exact(tmp_path_factory, n, n_sensors, seed, t0, rate):
    rng = np.random.default_rng(seed)
    t = t0 + np.arange(n) / rate
    orient = {f"imu_{k}": _unit_quats(n, rng) for k in range(n_sensors)}
    p = tmp_path_factory.mktemp("rt") / "r.sto"
    write_opensense_sto(p, t, orient, data_rate_hz=rate)
    back = read_opensense_sto(p)
    assert list(back) == list(orient)
    for name, q in orient.items():
        np.testing.assert_array_equal(back[name].t, t)
        np.testing.assert_allclose(back[name].q_IS_wxyz, q, rtol=0, atol=4e-16)
        assert back[name].rate_hz == pytest.approx(rate, rel=1e-6)


@given(q=arrays(np.float64, (3, 4), elements=st.floats(-10, 10)))
def test_writer_normalises_or_rejects(tmp_path_factory, q):
    p = tmp_path_factory.mktemp("n") / "n.sto"
    norms = np.linalg.norm(q, axis=1)
    if np.any(norms < 1e-12):
        with pytest.raises(ValueError, match="zero-length"):
            write_opensense_sto(p, [0, 1, 2], {"a": q})
        return
    write_opensense_sto(p, [0, 1, 2], {"a": q})
    np.testing.assert_allclose(read_opensense_sto(p)["a"].q_IS_wxyz, q / norms[:, None], atol=1e-14)


def test_fused_real_recording_round_trips(shared_data, tmp_path):
    from vimocap.io import fuse_orientations, read_xsens_txt

    r = read_xsens_txt(shared_data / "imu" / "walking_xsens_upperLeg.txt").select(slice(0, 600))
    q = fuse_orientations(r)
    p = tmp_path / "thigh_orientations.sto"
    write_opensense_sto(p, r.t, {"femur_r_imu": q}, data_rate_hz=r.rate_hz)
    back = read_imu(p)
    assert back.rate_hz == 120.0
    np.testing.assert_allclose(back.q_IS_wxyz, q, atol=4e-16)


def test_failed_write_keeps_the_old_file(tmp_path):
    p = tmp_path / "keep.sto"
    p.write_text(OPENSIM_STO)
    with pytest.raises(ValueError):
        write_opensense_sto(p, [0.0, 1.0], {"bad\tname": np.eye(4)[:2]})
    with pytest.raises(ValueError):
        write_opensense_sto(p, [0.0, 1.0], {"a": np.array([[1, 0, 0, 0], [np.nan, 0, 0, 0]])})
    assert p.read_text() == OPENSIM_STO
    assert os.listdir(tmp_path) == ["keep.sto"]


@pytest.mark.parametrize("kw, match", [
    (dict(t=[0.0, 0.0]), "strictly increasing"),
    (dict(orientations={}), "at least one sensor"),
    (dict(orientations={"time": np.eye(4)[:2]}), "may not be named 'time'"),
    (dict(orientations={"a,b": np.eye(4)[:2]}), "without tabs, commas"),
    (dict(orientations={"a": np.eye(4)[:3]}), r"shape \(2, 4\)"),
    (dict(data_rate_hz=-1.0), "data_rate_hz"),
])
def test_writer_rejects(tmp_path, kw, match):
    args = dict(t=[0.0, 0.1], orientations={"a": np.eye(4)[:2]})
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        write_opensense_sto(tmp_path / "x.sto", args.pop("t"), args.pop("orientations"), **args)


BODY = "time\ta\tb\n0\t1,0,0,0\t1,0,0,0\n0.01\t1,0,0,0\t1,0,0,0\n"


@pytest.mark.parametrize("text, match", [
    ("DataRate=100\n" + BODY, "no 'endheader' line"),
    ("DataRate=100\nDataType=Vec3\nendheader\n" + BODY, "DataType='Vec3'"),
    ("DataRate=1x0\nendheader\n" + BODY, r"line 1: header field DataRate='1x0' is not a number"),
    ("endheader\ntimes\ta\n0\t1,0,0,0\n", r"line 2: first column must be 'time'"),
    ("endheader\ntime\ta\ta\n0\t1,0,0,0\t1,0,0,0\n", r"line 2: sensor column names: expected unique names, 'a' is given twice"),
    ("endheader\n" + BODY + "0.02\t1,0,0,0\n", r"line 5: expected 3 TAB-separated fields"),
    ("endheader\n" + BODY + "0.02\t1,0,0\t1,0,0,0\n", r"line 5, column 'a': expected a quaternion 'w,x,y,z'"),
    ("endheader\n" + BODY + "0.02\t1,0,0,0\t1,0,x,0\n", r"line 5, column 'b': expected a number, got 'x'"),
    ("endheader\n" + BODY + "0.02\t1,0,0,0\t0.5,0,0,0\n", r"line 5, column 'b': quaternion norm 0.5"),
    ("endheader\n" + BODY + "0.01\t1,0,0,0\t1,0,0,0\n", r"line 5, column 'time': time 0.01 does not increase"),
    ("nRows=5\nendheader\n" + BODY, r"nRows=5 but the file has 2 data lines"),
    ("endheader\n" + BODY.splitlines()[0] + "\n", "no data lines"),
    ("endheader\ntime\ta\n0\t1,0,0,0\n", "single sample: the rate is unknown"),
    ("endheader\n" + BODY.rstrip("\n"), r"line 4: the file ends inside this line"),
])
def test_malformed_names_file_and_line(tmp_path, text, match):
    with pytest.raises(ValueError, match=r"o\.sto: .*" + match):
        read_opensense_sto(_write(tmp_path, text))
