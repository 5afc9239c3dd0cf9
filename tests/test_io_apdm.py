"""APDM exports: the CSV layouts OpenSense reads (checked against OpenSim's own APDMDataReader where
the opensim package is installed) and APDM's HDF5 format (where h5py is installed), written here
from their documented layouts."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vimocap.geometry import geodesic_angle, matrix_to_quat, quat_to_matrix, rot_x, rot_z
from vimocap.io import detect_format, read_apdm_csv, read_apdm_h5, read_imu

RATE = 128.0
SENSORS = ("Lumbar", "Right Foot")


def _motion(n, k):
    """Sensor k turning about z at (k + 1) rad/s, tilted by k * 0.3 rad about x; gyro in rad/s."""
    t = np.arange(n) / RATE
    q = matrix_to_quat(rot_z((k + 1) * t) @ rot_x(np.full(n, 0.3 * k)))
    acc = np.tile([0.1 * k, 0.0, 9.81], (n, 1))
    gyr = np.tile([0.0, 0.0, k + 1.0], (n, 1))
    mag = np.tile([20.0, -3.0, -40.0], (n, 1))
    return t, acc, gyr, mag, q


def old_csv(tmp_path, n=40, *, gyr_unit="rad/s", name="apdm.csv", dropouts=None, rate_line=RATE, missing=""):
    """APDM's older CSV layout (Test Name / Sample Rate / labels / units), 6 decimals."""
    labels, units = ["Time"], ["s"]
    for s in SENSORS:
        for grp, unit in (("Acceleration", "m/s^2"), ("Angular Velocity", gyr_unit), ("Magnetic Field", "uT")):
            labels += [f"{s}/{grp}/{a}" for a in "XYZ"]
            units += [unit] * 3
        labels += [f"{s}/Orientation/{a}" for a in ("Scalar", "X", "Y", "Z")]
        units += ["n/a"] * 4
    lines = [f"Test Name:,walk_01{',' * (len(labels) - 2)}", f"Sample Rate:,{rate_line:f},Hz{',' * (len(labels) - 3)}",
             ",".join(labels), ",".join(units)]
    per = [_motion(n, k) for k in range(len(SENSORS))]
    scale = 180 / np.pi if gyr_unit == "deg/s" else 1.0
    for i in range(n):
        row = [f"{per[0][0][i]:.6f}"]
        for k, (_, acc, gyr, mag, q) in enumerate(per):
            vals = [*acc[i], *(gyr[i] * scale), *mag[i], *q[i]]
            drop = dropouts is not None and i in dropouts.get(SENSORS[k], ())
            row += [missing] * len(vals) if drop else [f"{v:.6f}" for v in vals]
        lines.append(",".join(row))
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p, per


def format7_csv(tmp_path, n=40, name="apdm7.csv"):
    top, groups, axes = ["Format=7"], ["Time"], [""]
    for k, s in enumerate(SENSORS):
        top += [f"I{k + 1}", "", "", s] + [""] * 10
        groups += ["Accelerometer", "", "", "Gyroscope", "", "", "Magnetometer", "", "", "Barometer", "Orientation",
                   "", "", ""]
        axes += ["X", "Y", "Z", "X", "Y", "Z", "X", "Y", "Z", "", "S", "X", "Y", "Z"]
    per = [_motion(n, k) for k in range(len(SENSORS))]
    lines = [",".join(top), ",".join(groups), ",".join(axes)]
    for i in range(n):
        row = [f"{per[0][0][i]:.6f}"]
        for _, acc, gyr, mag, q in per:
            row += [f"{v:.6f}" for v in (*acc[i], *gyr[i], *mag[i], 1013.25, *q[i])]
        lines.append(",".join(row))
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p, per


def _angles_deg(qa, qb):
    return np.degrees(geodesic_angle(quat_to_matrix(qa), quat_to_matrix(qb)))


@pytest.mark.parametrize("layout", ["old", "format7"])
def test_csv_layouts_read_every_sensor(tmp_path, layout):
    p, per = old_csv(tmp_path) if layout == "old" else format7_csv(tmp_path)
    assert detect_format(p) == "apdm_csv"
    table = read_apdm_csv(p)
    assert list(table) == list(SENSORS)
    for k, s in enumerate(SENSORS):
        r = table[s]
        t, acc, gyr, mag, q = per[k]
        assert r.rate_hz == pytest.approx(RATE, rel=1e-4) and r.n_samples == len(t)
        np.testing.assert_allclose(r.t, t, atol=2e-6)
        np.testing.assert_allclose(r.acc, acc, atol=1e-6)
        np.testing.assert_allclose(r.gyr, gyr, atol=1e-6)
        np.testing.assert_allclose(r.mag, mag, atol=1e-6)
        assert np.max(_angles_deg(r.q_IS_wxyz, q)) < 1e-3
        assert r.metadata["format"] == "apdm_csv" and r.metadata["gaps"] == []
    assert read_imu(p, sensor="Right Foot").name == "Right Foot"
    with pytest.raises(ValueError, match="2 sensors"):
        read_imu(p)


@pytest.mark.parametrize("layout", ["old", "format7"])
def test_csv_matches_opensims_apdm_reader(tmp_path, layout):
    osim = pytest.importorskip("opensim", reason="the opensim package (pip install opensim; the bench extra) "
                                                 "is not installed")
    osim.Logger.removeFileSink()  # OpenSim would write opensim.log into the working directory
    p, _ = old_csv(tmp_path) if layout == "old" else format7_csv(tmp_path)
    settings = osim.APDMDataReaderSettings()
    for s in SENSORS:
        settings.append_ExperimentalSensors(osim.ExperimentalSensor(s, s.replace(" ", "_") + "_imu"))
    reader = osim.APDMDataReader(settings)
    tables = reader.read(str(p))  # kept: the table is a view into it
    quats = reader.getOrientationsTable(tables)
    ours = read_apdm_csv(p)
    for k, s in enumerate(SENSORS):
        theirs = np.array([[quats.getRowAtIndex(i).getElt(0, k).get(c) for c in range(4)]
                           for i in range(quats.getNumRows())])
        assert np.max(_angles_deg(ours[s].q_IS_wxyz, theirs)) < 1e-6


def test_gyro_in_degrees_is_converted_and_units_are_checked(tmp_path):
    p, per = old_csv(tmp_path, gyr_unit="deg/s")
    r = read_apdm_csv(p)["Lumbar"]
    np.testing.assert_allclose(r.gyr, per[0][2], atol=1e-6)
    assert r.metadata["gyr_unit_in_file"] == "deg/s"
    p, _ = old_csv(tmp_path, gyr_unit="rpm", name="bad.csv")
    with pytest.raises(ValueError, match=r"bad\.csv: line 4, column 'Lumbar/Angular Velocity/X': unit 'rpm'"):
        read_apdm_csv(p)


def test_sample_rate_checked_against_the_time_column(tmp_path):
    p, _ = old_csv(tmp_path, rate_line=100.0)
    with pytest.raises(ValueError, match=r"apdm\.csv: the Sample Rate 100 Hz disagrees with the Time column"):
        read_apdm_csv(p)


@given(data=st.data())
def test_dropouts_per_sensor_are_gaps(tmp_path_factory, data):
    n = 30
    drops = {s: data.draw(st.sets(st.integers(1, n - 2), max_size=8), label=s) for s in SENSORS}
    missing = data.draw(st.sampled_from(["", "NaN"]), label="missing")
    p, per = old_csv(tmp_path_factory.mktemp("apdm"), n=n, dropouts=drops, missing=missing)
    table = read_apdm_csv(p)
    for k, s in enumerate(SENSORS):
        kept = np.setdiff1d(np.arange(n), sorted(drops[s]))
        r = table[s]
        assert r.n_samples == len(kept) and r.metadata["dropouts"] == len(drops[s])
        assert sum(m for _, m in r.metadata["gaps"]) == len(drops[s])
        np.testing.assert_allclose(r.t, per[k][0][kept], atol=2e-6)


def test_partial_dropout_is_damage(tmp_path):
    p, _ = old_csv(tmp_path)
    lines = p.read_text().splitlines()
    fields = lines[9].split(",")
    fields[2] = ""
    lines[9] = ",".join(fields)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"apdm\.csv: line 10, column 'Lumbar/Acceleration/Y': missing value"):
        read_apdm_csv(p)


def _write_h5(path, n=50, *, rate=RATE, with_orientation=True, quat_scale=1.0):
    h5py = pytest.importorskip("h5py", reason="h5py (pip install h5py; the apdm extra) is not installed")
    with h5py.File(path, "w") as f:
        f.attrs["FileFormatVersion"] = 5
        for k, (sid, label) in enumerate((("XI-000123", SENSORS[0]), ("XI-000456", SENSORS[1]))):
            t, acc, gyr, mag, q = _motion(n, k)
            g = f.create_group(f"Sensors/{sid}")
            g.create_dataset("Accelerometer", data=acc)
            g.create_dataset("Gyroscope", data=gyr)
            g.create_dataset("Magnetometer", data=mag)
            g.create_dataset("Time", data=(1_700_000_000_000_000 + np.round(t * 1e6)).astype(np.uint64))
            conf = g.create_group("Configuration")
            conf.attrs["Label 0"] = label.encode()
            if rate is not None:
                conf.attrs["Sample Rate"] = np.uint16(rate)
            if with_orientation:
                f.create_dataset(f"Processed/{sid}/Orientation", data=q * quat_scale)
    return path


def test_hdf5_reads_every_sensor(tmp_path):
    p = _write_h5(tmp_path / "walk.h5")
    assert detect_format(p) == "apdm_h5"
    table = read_apdm_h5(p)
    assert list(table) == list(SENSORS)
    for k, s in enumerate(SENSORS):
        t, _acc, gyr, _mag, q = _motion(50, k)
        r = table[s]
        assert r.rate_hz == RATE and r.metadata["sensor_id"].startswith("XI-")
        np.testing.assert_allclose(r.t, t, atol=1e-6)
        np.testing.assert_allclose(r.gyr, gyr)
        assert np.max(_angles_deg(r.q_IS_wxyz, q)) < 1e-6
    assert read_imu(p, sensor="Lumbar").metadata["format"] == "apdm_h5"


def test_hdf5_errors_name_the_dataset(tmp_path):
    p = _write_h5(tmp_path / "bad.h5", quat_scale=1.5)
    with pytest.raises(ValueError, match=r"bad\.h5: /Processed/XI-000123/Orientation: sample 0: quaternion norm"):
        read_apdm_h5(p)
    p = _write_h5(tmp_path / "rate.h5", rate=100)
    with pytest.raises(ValueError, match=r"rate\.h5: /Sensors/XI-000123: 'Sample Rate' 100 Hz disagrees"):
        read_apdm_h5(p)
    r = read_apdm_h5(_write_h5(tmp_path / "raw.h5", with_orientation=False))["Lumbar"]
    assert r.q_IS_wxyz is None and r.gyr is not None


def test_import_takes_every_apdm_sensor(tmp_path):
    from vimocap.export import import_imu_files
    from vimocap.io import read_opensense_sto

    p, per = old_csv(tmp_path)
    summary = import_imu_files([p], tmp_path / "o.sto")
    assert [s.name for s in summary.sensors] == ["Lumbar", "Right_Foot"]
    out = read_opensense_sto(tmp_path / "o.sto")
    assert np.max(_angles_deg(out["Right_Foot"].q_IS_wxyz, per[1][4])) < 1e-3


def test_h5_without_h5py_names_the_extra(tmp_path, monkeypatch):
    import builtins

    real = builtins.__import__

    def no_h5py(name, *args, **kw):
        if name == "h5py":
            raise ModuleNotFoundError("No module named 'h5py'")
        return real(name, *args, **kw)

    monkeypatch.setattr(builtins, "__import__", no_h5py)
    p = tmp_path / "x.h5"
    p.write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(100))
    with pytest.raises(ModuleNotFoundError, match="pip install h5py"):
        read_apdm_h5(p)
