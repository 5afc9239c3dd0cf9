"""Readers of APDM (Opal, Mobility Lab / Motion Studio) exports: CSV, as OpenSense reads them, and HDF5.

CSV, two layouts (the two that OpenSim's ``APDMDataReader`` reads), comma-separated, every
sensor in one file:

* the older one::

      Test Name:,walk_01,,,...
      Sample Rate:,128.000000,Hz,,...
      Time,Lumbar/Acceleration/X,Lumbar/Acceleration/Y,...,Lumbar/Orientation/Scalar,.../X,.../Y,.../Z,...
      s,m/s^2,m/s^2,...
      0.000000,0.12,...

  per sensor ``<name>/Acceleration/X..Z`` (m/s^2), ``<name>/Angular Velocity/X..Z`` (rad/s;
  ``deg/s`` in the units line is converted), ``<name>/Magnetic Field/X..Z`` (kept in the unit of
  the units line, APDM's is uT), ``<name>/Orientation/Scalar, X, Y, Z``; the units line is checked.

* ``Format=7``: line 1 ``Format=7,`` then per sensor 14 fields ``I<k>,,,<name>,,,,,,,,,,``;
  line 2 the groups ``Time,Accelerometer,,,Gyroscope,,,Magnetometer,,,Barometer,Orientation,,,``
  (repeated); line 3 the axes ``,X,Y,Z,X,Y,Z,X,Y,Z,,S,X,Y,Z`` (repeated); then the data. The
  columns of a sensor are, from its ``I<k>`` field on: acc (3), gyro (3), mag (3), pressure (1,
  ignored), orientation (4). This layout has no rate line: times come from the Time column in
  seconds (a median step outside 0.5 ms..1 s raises: pass ``rate_hz=``).

HDF5 (APDM's documented file format, version 5; read with ``h5py``, the ``apdm`` extra):
``/Sensors/<id>/Accelerometer`` (N, 3) m/s^2, ``Gyroscope`` (N, 3) rad/s, ``Magnetometer`` (N, 3)
uT, ``Time`` (N,) microseconds (UTC epoch), ``Configuration`` attributes ``Label 0`` (the
sensor's name) and ``Sample Rate`` (Hz); ``/Processed/<id>/Orientation`` (N, 4) when present.

Convention: APDM's orientation is a scalar-first quaternion of the sensor's orientation in its
Z-up earth frame (sensor to earth), the direction of ``R_IS``, taken over unchanged (the
heading axes are APDM's; not checked). Time: from the file's own time stamps, ``t[0] = 0``; longer
steps than 1.5 sample periods are reported as gaps (kept, never interpolated). A line where every
field of one sensor is missing (empty or ``NaN``) is that sensor's dropout and becomes a gap; a
partly missing block raises ValueError naming the line and the column.
"""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path

import numpy as np

from vimocap.io._text import FILE_QUAT_TOL, normalise_quaternions, parse_numeric_rows, read_lines
from vimocap.io.counters import time_gaps
from vimocap.io.imu_data import ImuRecording

logger = logging.getLogger(__name__)

__all__ = ["read_apdm_csv", "read_apdm_h5", "looks_like_apdm_csv", "looks_like_hdf5", "HDF5_MAGIC"]

#: The first 8 bytes of every HDF5 file.
HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
_GROUPS = {
    "acc": ("/Acceleration/X", "/Acceleration/Y", "/Acceleration/Z"),
    "gyr": ("/Angular Velocity/X", "/Angular Velocity/Y", "/Angular Velocity/Z"),
    "mag": ("/Magnetic Field/X", "/Magnetic Field/Y", "/Magnetic Field/Z"),
    "quat": ("/Orientation/Scalar", "/Orientation/X", "/Orientation/Y", "/Orientation/Z"),
}
_ACC_UNITS = {"m/s^2", "m/s/s", "m/s²", "m/s2"}
_GYR_UNITS = {"rad/s": 1.0, "deg/s": np.pi / 180.0, "°/s": np.pi / 180.0, "dps": np.pi / 180.0}
_FORMAT7_WIDTH = 14  # acc 3, gyro 3, mag 3, barometer 1, orientation 4
_RATE_RE = re.compile(r"[0-9]+(?:\.[0-9]*)?")
#: Plausible sample periods (s) for a Time column read as seconds.
_STEP_RANGE = (5e-4, 1.0)


def looks_like_apdm_csv(head: str) -> bool:
    """Content sniffing for :func:`vimocap.io.read_imu`: APDM's first line and column labels."""
    first = head.split("\n", 1)[0].lstrip("\ufeff")
    if first.startswith("Format=") and "Accelerometer" in head:
        return True
    return first.startswith("Test Name:") and "/Orientation/Scalar" in head


def looks_like_hdf5(head: bytes) -> bool:
    return head.startswith(HDF5_MAGIC)


def _time_axis(path, time: np.ndarray, linenos, rate_hz: float | None, declared: float | None,
               what: str) -> tuple[np.ndarray, float]:
    """Seconds from 0 and the rate: ``rate_hz`` given -> the line index; else the time stamps,
    checked against ``declared`` (the header's rate) where there is one."""
    if rate_hz is not None:
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"{path}: rate_hz: expected a positive rate, got {rate_hz!r}")
        logger.warning("%s: rate_hz=%g given: times from the line index, the file's %s ignored", path, rate_hz, what)
        return np.arange(time.shape[0]) / float(rate_hz), float(rate_hz)
    dt = np.diff(time)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0)) + 1
        raise ValueError(f"{path}: line {linenos[k]}, column 'Time': time {time[k]!r} does not increase "
                         f"(previous {time[k - 1]!r})")
    t = time - time[0]
    if declared is not None:
        if len(t) >= 2:
            step = float(np.median(dt))
            if abs(step * declared - 1.0) > 0.02:
                raise ValueError(f"{path}: the Sample Rate {declared:g} Hz disagrees with the Time column "
                                 f"(median step {step:.6g} s, i.e. {1 / step:.6g} Hz)")
        return t, float(declared)
    if len(t) < 2:
        raise ValueError(f"{path}: a single sample and no sample rate: pass rate_hz=")
    step = float(np.median(dt))
    if not (_STEP_RANGE[0] <= step <= _STEP_RANGE[1]):
        raise ValueError(f"{path}: the {what} steps by a median {step:.6g}: not seconds at a plausible rate; pass "
                         "rate_hz=")
    logger.warning("%s: no sample-rate line: rate %.6g Hz from the %s read as seconds", path, 1 / step, what)
    return t, 1.0 / step


def _recording(path, name: str, t: np.ndarray, rate: float, arrays: dict, linenos, fmt: str, meta: dict,
               gyr_scale: float = 1.0) -> ImuRecording:
    q = None
    if arrays.get("quat") is not None:
        q = normalise_quaternions(arrays["quat"], path=path, linenos=linenos, column=f"{name}/Orientation/Scalar")
    gaps = time_gaps(t, rate)
    if gaps:
        logger.warning("%s [%s]: %d gap(s) in the time stamps, %d sample(s) missing (kept as gaps)", path, name,
                       len(gaps), sum(g.missing for g in gaps))
    gyr = arrays.get("gyr")
    return ImuRecording(
        name=name, t=t, acc=arrays.get("acc"), gyr=None if gyr is None else gyr * gyr_scale, mag=arrays.get("mag"),
        q_IS_wxyz=q, rate_hz=rate, source=str(path),
        metadata={"format": fmt, "gaps": [(g.index, g.missing) for g in gaps],
                  "orientation_frame": "APDM earth frame (Z up)" if q is not None else None, **meta},
    )


def _split_dropouts(path, name: str, block: np.ndarray, linenos, columns) -> np.ndarray:
    """Rows to keep for one sensor: a row whose every field is missing is a dropout; partly missing raises."""
    nan = np.isnan(block)
    dropout = np.all(nan, axis=1)
    partial = np.any(nan, axis=1) & ~dropout
    if np.any(partial):
        r = int(np.argmax(partial))
        raise ValueError(f"{path}: line {linenos[r]}, column {columns[int(np.argmax(nan[r]))]!r}: missing value "
                         f"(NaN or empty) while sensor {name!r} has other values on this line: damaged line")
    if np.all(dropout):
        raise ValueError(f"{path}: sensor {name!r} has no data on any line")
    if np.any(dropout):
        logger.warning("%s [%s]: %d line(s) with every field missing (dropout), first line %d: kept as gaps",
                       path, name, int(dropout.sum()), linenos[int(np.argmax(dropout))])
    return ~dropout


def read_apdm_csv(path: str | os.PathLike, *, rate_hz: float | None = None) -> dict[str, ImuRecording]:
    """Read an APDM CSV export (either layout): sensor name -> :class:`ImuRecording`, in file order.

    rate_hz: the sample rate, for files whose time stamps cannot be used (times then from the
    line index). Each recording has ``t`` (s from 0), ``acc`` m/s^2, ``gyr`` rad/s, ``mag`` (unit in
    ``metadata["mag_unit"]``), ``q_IS_wxyz`` and metadata ``format``, ``layout``, ``header``,
    ``gaps``, ``dropouts``. Raises ValueError naming the file, line and column for malformed content.
    """
    lines = read_lines(path)
    first = lines[0].lstrip("\ufeff")
    if first.startswith("Format="):
        return _read_format7(path, lines, rate_hz)
    if not first.startswith("Test Name:"):
        raise ValueError(f"{path}: line 1: expected 'Test Name:,...' or 'Format=7,...' (an APDM CSV export), got "
                         f"{first[:60]!r}")
    if len(lines) < 5:
        raise ValueError(f"{path}: expected 4 header lines (test name, sample rate, labels, units) and data")
    rate_fields = [f.strip() for f in lines[1].split(",")]
    if rate_fields[0] != "Sample Rate:" or len(rate_fields) < 2 or _RATE_RE.fullmatch(rate_fields[1]) is None:
        raise ValueError(f"{path}: line 2: expected 'Sample Rate:,<Hz>,Hz', got {lines[1][:60]!r}")
    declared = float(rate_fields[1])
    if declared <= 0:
        raise ValueError(f"{path}: line 2: sample rate must be positive, got {rate_fields[1]!r}")
    names = [n.strip() for n in lines[2].split(",")]
    while names and names[-1] == "":
        names.pop()
    units = [u.strip() for u in lines[3].split(",")]
    if not names or names[0] != "Time":
        raise ValueError(f"{path}: line 3: first column must be 'Time', got {names[0] if names else ''!r}")
    sensors: list[str] = []
    for n in names[1:]:
        m = re.fullmatch(r"(.+?)(/Acceleration/X|/Angular Velocity/X|/Magnetic Field/X|/Orientation/Scalar)", n)
        if m and m.group(1) not in sensors:
            sensors.append(m.group(1))
    if not sensors:
        raise ValueError(f"{path}: line 3: no '<sensor>/Acceleration/X', '/Angular Velocity/X', '/Magnetic Field/X' "
                         "or '/Orientation/Scalar' columns")
    cols: dict[str, dict[str, list[int]]] = {}
    for s in sensors:
        cols[s] = {}
        for key, labels in _GROUPS.items():
            present = [s + lab in names for lab in labels]
            if any(present) and not all(present):
                missing = [s + lab for lab, p in zip(labels, present) if not p]
                raise ValueError(f"{path}: line 3: sensor {s!r}: incomplete column group, missing {missing}")
            if all(present):
                cols[s][key] = [names.index(s + lab) for lab in labels]
    rows = [(k + 1, lines[k]) for k in range(4, len(lines)) if lines[k].strip(", ")]
    if not rows:
        raise ValueError(f"{path}: no data lines after the units line (line 4)")
    linenos = [r[0] for r in rows]
    use = [0] + [c for s in sensors for g in cols[s].values() for c in g]
    # an empty last field is a missing value unless the labels line itself ends in a comma
    data = parse_numeric_rows(path, rows, names, use, ",", missing=True,
                              trailing_delimiter=lines[2].rstrip().endswith(","))
    time = data[:, 0]
    if np.any(np.isnan(time)):
        r = int(np.argmax(np.isnan(time)))
        raise ValueError(f"{path}: line {linenos[r]}, column 'Time': missing value")
    t, rate = _time_axis(path, time, linenos, rate_hz, declared, "Time column")
    out: dict[str, ImuRecording] = {}
    col = 1
    header = {"Test Name": first.split(",", 1)[1].split(",")[0].strip() if "," in first else "",
              "Sample Rate": rate_fields[1]}
    for s in sensors:
        width = sum(len(g) for g in cols[s].values())
        block = data[:, col:col + width]
        keep = _split_dropouts(path, s, block, linenos, [names[c] for g in cols[s].values() for c in g])
        kept = [ln for ln, k in zip(linenos, keep) if k]
        arrays, j = {}, 0
        for key, g in cols[s].items():
            arrays[key] = block[keep, j:j + len(g)]
            j += len(g)
        col += width
        unit = {key: units[g[0]] if g[0] < len(units) else "" for key, g in cols[s].items()}
        if "acc" in unit and unit["acc"] not in _ACC_UNITS:
            raise ValueError(f"{path}: line 4, column {names[cols[s]['acc'][0]]!r}: unit {unit['acc']!r}, expected "
                             "m/s^2")
        scale = 1.0
        if "gyr" in unit:
            if unit["gyr"] not in _GYR_UNITS:
                raise ValueError(f"{path}: line 4, column {names[cols[s]['gyr'][0]]!r}: unit {unit['gyr']!r}, "
                                 f"expected one of {sorted(_GYR_UNITS)}")
            scale = _GYR_UNITS[unit["gyr"]]
        out[s] = _recording(path, s, t[keep] - t[keep][0], rate, arrays, kept, "apdm_csv",
                            {"layout": "Test Name", "header": header, "dropouts": int((~keep).sum()),
                             "mag_unit": unit.get("mag") or None, "gyr_unit_in_file": unit.get("gyr")},
                            gyr_scale=scale)
    return out


def _read_format7(path, lines: list[str], rate_hz: float | None) -> dict[str, ImuRecording]:
    if len(lines) < 4:
        raise ValueError(f"{path}: a Format=7 export needs 3 header lines and data")
    top = [f.strip() for f in lines[0].split(",")]
    groups = [f.strip() for f in lines[1].split(",")]
    if not groups or groups[0] != "Time":
        raise ValueError(f"{path}: line 2: expected 'Time,Accelerometer,...', got {lines[1][:60]!r}")
    starts = [k for k, f in enumerate(top) if re.fullmatch(r"I[0-9]+", f)]
    if not starts:
        raise ValueError(f"{path}: line 1: no sensor fields 'I<k>,,,<name>'")
    sensors = []
    for k in starts:
        name = top[k + 3] if k + 3 < len(top) else ""
        if not name:
            raise ValueError(f"{path}: line 1, field {k + 4}: sensor {top[k]} has no name")
        want = ["Accelerometer", "", "", "Gyroscope", "", "", "Magnetometer", "", "", "Barometer", "Orientation"]
        got = groups[k:k + len(want)]
        if got != want:
            raise ValueError(f"{path}: line 2: the columns of sensor {name!r} (from field {k + 1}) are {got}, "
                             f"expected {want}")
        sensors.append((name, k))
    ncols = max(len(groups), starts[-1] + _FORMAT7_WIDTH)
    names = ["Time"] + [f"col{k + 1}" for k in range(1, ncols)]
    for name, k in sensors:
        for j, lab in enumerate(("acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z", "mag_x", "mag_y", "mag_z",
                                 "pressure", "q_s", "q_x", "q_y", "q_z")):
            names[k + j] = f"{name}/{lab}"
    rows = [(k + 1, lines[k]) for k in range(3, len(lines)) if lines[k].strip(", ")]
    if not rows:
        raise ValueError(f"{path}: no data lines after the header (line 3)")
    linenos = [r[0] for r in rows]
    use = [0] + [k + j for _, k in sensors for j in (0, 1, 2, 3, 4, 5, 6, 7, 8, 10, 11, 12, 13)]
    data = parse_numeric_rows(path, rows, names[:ncols], use, ",", missing=True, trailing_delimiter=False)
    time = data[:, 0]
    if np.any(np.isnan(time)):
        r = int(np.argmax(np.isnan(time)))
        raise ValueError(f"{path}: line {linenos[r]}, column 'Time': missing value")
    t, rate = _time_axis(path, time, linenos, rate_hz, None, "Time column")
    out = {}
    for i, (name, k) in enumerate(sensors):
        block = data[:, 1 + 13 * i:1 + 13 * (i + 1)]
        cols = [names[k + j] for j in (0, 1, 2, 3, 4, 5, 6, 7, 8, 10, 11, 12, 13)]
        keep = _split_dropouts(path, name, block, linenos, cols)
        kept = [ln for ln, kk in zip(linenos, keep) if kk]
        b = block[keep]
        arrays = {"acc": b[:, 0:3], "gyr": b[:, 3:6], "mag": b[:, 6:9], "quat": b[:, 9:13]}
        out[name] = _recording(path, name, t[keep] - t[keep][0], rate, arrays, kept, "apdm_csv",
                               {"layout": "Format=7", "header": {"Format": top[0].partition("=")[2]},
                                "dropouts": int((~keep).sum()), "mag_unit": "uT", "gyr_unit_in_file": "rad/s"})
    return out


def read_apdm_h5(path: str | os.PathLike) -> dict[str, ImuRecording]:
    """Read an APDM HDF5 file (format version 5): sensor label -> :class:`ImuRecording`.

    Each recording has ``t`` (s from 0, from ``Time`` in microseconds), ``acc`` m/s^2, ``gyr``
    rad/s, ``mag`` uT, ``q_IS_wxyz`` from ``/Processed/<id>/Orientation`` (None without it),
    ``rate_hz`` from ``Sample Rate`` (checked against the time stamps) and metadata ``sensor_id``,
    ``gaps``. Raises ModuleNotFoundError naming the extra when h5py is missing, ValueError naming
    the file and the dataset for malformed content.
    """
    try:
        import h5py
    except ModuleNotFoundError:
        raise ModuleNotFoundError("reading APDM .h5 files needs h5py: pip install h5py (vimocap's apdm extra)") \
            from None
    p = Path(path)
    with p.open("rb") as fh:
        if not looks_like_hdf5(fh.read(8)):
            raise ValueError(f"{path}: not an HDF5 file (no HDF5 signature)")
    out: dict[str, ImuRecording] = {}
    try:
        f = h5py.File(p, "r")
    except OSError as exc:
        raise ValueError(f"{path}: cannot open as HDF5 ({exc})") from None
    with f:
        if "Sensors" not in f:
            raise ValueError(f"{path}: no /Sensors group: not an APDM file")
        for sid in f["Sensors"]:
            g = f["Sensors"][sid]
            where = f"{path}: /Sensors/{sid}"
            conf = g.get("Configuration")
            attrs = conf.attrs if conf is not None else {}
            label = attrs.get("Label 0", sid)
            label = (label.decode("utf-8", "replace") if isinstance(label, bytes) else str(label)).strip("\x00 ")
            arrays = {}
            for key, ds in (("acc", "Accelerometer"), ("gyr", "Gyroscope"), ("mag", "Magnetometer")):
                if ds in g:
                    arrays[key] = _dataset(where, g[ds], 3)
            if "Time" not in g:
                raise ValueError(f"{where}: no Time dataset")
            time_us = np.asarray(g["Time"][()], dtype=np.int64)
            if time_us.ndim != 1:
                raise ValueError(f"{where}/Time: expected shape (N,), got {time_us.shape}")
            proc = f.get("Processed")
            if proc is not None and sid in proc and "Orientation" in proc[sid]:
                q = _dataset(f"{path}: /Processed/{sid}", proc[sid]["Orientation"], 4)
                norm = np.linalg.norm(q, axis=1)
                bad = ~(np.abs(norm - 1) <= FILE_QUAT_TOL)
                if np.any(bad):
                    k = int(np.argmax(bad))
                    raise ValueError(f"{path}: /Processed/{sid}/Orientation: sample {k}: quaternion norm {norm[k]:.6g} "
                                     f"is not 1 (within {FILE_QUAT_TOL:g})")
                arrays["quat"] = q / norm[:, None]
            n = time_us.shape[0]
            for key, a in arrays.items():
                if a.shape[0] != n:
                    raise ValueError(f"{where}: {key} has {a.shape[0]} samples but Time has {n}")
            steps = np.diff(time_us)
            if np.any(steps <= 0):
                k = int(np.argmax(steps <= 0)) + 1
                raise ValueError(f"{where}/Time: sample {k}: time {int(time_us[k])} us does not increase")
            rate = attrs.get("Sample Rate")
            rate = float(np.asarray(rate).ravel()[0]) if rate is not None else None
            t = (time_us - time_us[0]) * 1e-6
            if rate is None:
                if n < 2:
                    raise ValueError(f"{where}: no 'Sample Rate' attribute and a single sample")
                rate = float(1e6 / np.median(steps))
                logger.warning("%s: no 'Sample Rate' attribute: %.6g Hz from the Time stamps", where, rate)
            elif n >= 2 and abs(np.median(steps) * 1e-6 * rate - 1) > 0.02:
                raise ValueError(f"{where}: 'Sample Rate' {rate:g} Hz disagrees with the Time stamps "
                                 f"(median step {np.median(steps):g} us)")
            rec = _recording(path, label, t, rate, arrays, list(range(n)), "apdm_h5",
                             {"sensor_id": str(sid), "mag_unit": "uT" if "mag" in arrays else None,
                              "t0_device_us": int(time_us[0])})
            if label in out:
                raise ValueError(f"{path}: two sensors are labelled {label!r}")
            out[label] = rec
    if not out:
        raise ValueError(f"{path}: /Sensors holds no sensor")
    return out


def _dataset(where: str, ds, width: int) -> np.ndarray:
    a = np.asarray(ds[()], dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != width:
        raise ValueError(f"{where}/{ds.name.rsplit('/', 1)[-1]}: expected shape (N, {width}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        k = int(np.argmax(~np.all(np.isfinite(a), axis=1)))
        raise ValueError(f"{where}/{ds.name.rsplit('/', 1)[-1]}: sample {k}: not a finite number")
    return a
