"""OpenSense / OpenSim orientation files (``*_orientations.sto``): read and write.

File format (what OpenSim's ``STOFileAdapterQuaternion`` and the OpenSense examples write)::

    DataRate=100.000000
    DataType=Quaternion
    version=3
    OpenSimVersion=4.5
    endheader
    time<TAB>pelvis_imu<TAB>femur_r_imu
    0.000000<TAB>0.9999,0.0100,0.0000,0.0000<TAB>0.7071,0.7071,0,0

Header ``key=value`` lines up to ``endheader`` (a line without ``=``, the old Storage file's
name, is kept as ``name``; ``nRows``/``nColumns`` are checked when present), then one TAB-separated
column-name line starting with ``time`` and one line per sample: the time in seconds and, per
sensor, one field holding the quaternion as four comma-separated numbers ``w,x,y,z``
(scalar first).

Convention: each quaternion is the sensor's orientation in the IMU world frame, ``R_IS``
(sensor to global), as the IMU reports it (Xsens: ENU/NWU, Z up); OpenSense itself rotates it into
OpenSim's Y-up ground with ``<sensor_to_opensim_rotations>`` (``-1.5707963 0 0`` for a Z-up
``I``). Times are kept as in the file (they need not start at 0).
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Mapping

import numpy as np

from vimocap._validate import check_unique_names
from vimocap.io._text import NUMBER, normalise_quaternions, numbers_to_array, read_lines, write_text_atomic
from vimocap.io.imu_data import ImuRecording

logger = logging.getLogger(__name__)

__all__ = ["read_opensense_sto", "write_opensense_sto", "looks_like_sto"]

_INT_KEYS = ("nRows", "nColumns", "version")


def looks_like_sto(head: str) -> bool:
    """Content sniffing for :func:`vimocap.io.read_imu`: an ``endheader`` line."""
    return any(line.strip().lower() == "endheader" for line in head.splitlines()[:50])


def _parse_header(path, lines: list[str]) -> tuple[dict[str, str], int]:
    if not any(line.strip().lower() == "endheader" for line in lines):
        raise ValueError(f"{path}: no 'endheader' line: not an OpenSim .sto file")
    header: dict[str, str] = {}
    for i, line in enumerate(lines):
        text = line.strip()
        if text.lower() == "endheader":
            return header, i
        if not text:
            continue
        if "=" in text:
            key, _, value = text.partition("=")
            header[key.strip()] = value.strip()
        elif i == 0:
            header["name"] = text
        else:
            raise ValueError(f"{path}: line {i + 1}: expected 'key=value' or 'endheader' in the header, "
                             f"got {text[:60]!r}")
    raise ValueError(f"{path}: no 'endheader' line: not an OpenSim .sto file")


def _header_number(path, header: dict[str, str], key: str, lines: list[str]) -> float | None:
    if key not in header:
        return None
    lineno = next(i + 1 for i, ln in enumerate(lines) if ln.strip().startswith(key))
    value = header[key]
    if re.fullmatch(NUMBER, value) is None or not np.isfinite(float(value)):
        raise ValueError(f"{path}: line {lineno}: header field {key}={value!r} is not a number")
    return float(value)


def read_opensense_sto(path: str | os.PathLike) -> dict[str, ImuRecording]:
    """Read an OpenSense orientation file: sensor name -> :class:`ImuRecording` (``q_IS_wxyz`` only).

    The dict keeps the file's column order. Each recording has ``t`` (N,) seconds from the
    ``time`` column, ``q_IS_wxyz`` (N, 4) normalised, ``rate_hz`` from ``DataRate`` (else the
    median time step) and ``metadata["header"]``. Raises ValueError naming the file and line for
    a missing ``endheader``, ``DataType`` other than ``Quaternion``, a bad column line, a wrong
    field count, a quaternion that is not four numbers or not unit length (within 0.01),
    non-increasing times, or a last line without a line ending (a file cut short).
    """
    lines = read_lines(path, require_final_newline=True)
    header, end = _parse_header(path, lines)
    dtype = header.get("DataType")
    if dtype is not None and dtype.lower() != "quaternion":
        raise ValueError(f"{path}: DataType={dtype!r}: not an orientation file (expected DataType=Quaternion)")
    rate = _header_number(path, header, "DataRate", lines)
    ints = {k: _header_number(path, header, k, lines) for k in _INT_KEYS}
    i = end + 1
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i >= len(lines):
        raise ValueError(f"{path}: no column-name line after 'endheader' (line {end + 1})")
    col_lineno = i + 1
    names = [n.strip() for n in lines[i].rstrip("\t").split("\t")]
    if names[0].lower() != "time":
        raise ValueError(f"{path}: line {col_lineno}: first column must be 'time', got {names[0]!r}")
    sensors = names[1:]
    if not sensors:
        raise ValueError(f"{path}: line {col_lineno}: no sensor columns after 'time'")
    check_unique_names(sensors, f"{path}: line {col_lineno}: sensor column names")
    last = len(lines)
    while last > i + 1 and not lines[last - 1].strip():
        last -= 1
    rows = [(k + 1, lines[k]) for k in range(i + 1, last)]
    if not rows:
        raise ValueError(f"{path}: no data lines after the column names (line {col_lineno})")
    ncols = len(names)
    flat: list[str] = []
    for lineno, line in rows:
        fields = line.split("\t")
        if len(fields) > 1 and fields[-1].strip() == "":
            fields.pop()
        if len(fields) != ncols:
            raise ValueError(f"{path}: line {lineno}: expected {ncols} TAB-separated fields (time + "
                             f"{len(sensors)} sensors), got {len(fields)}")
        flat.append(fields[0])
        for s, f in zip(sensors, fields[1:]):
            parts = f.split(",")
            if len(parts) != 4:
                raise ValueError(f"{path}: line {lineno}, column {s!r}: expected a quaternion 'w,x,y,z' "
                                 f"(4 comma-separated numbers), got {f[:60]!r}")
            flat.extend(parts)
    width = 1 + 4 * len(sensors)

    def where(j: int) -> tuple[int, str]:
        k = j % width
        return rows[j // width][0], "time" if k == 0 else sensors[(k - 1) // 4]

    data = numbers_to_array(path, flat, where).reshape(len(rows), width)
    linenos = [r[0] for r in rows]
    t = data[:, 0]
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0)) + 1
        raise ValueError(f"{path}: line {linenos[k]}, column 'time': time {float(t[k])!r} does not increase "
                         f"(previous {float(t[k - 1])!r})")
    if ints["nRows"] is not None and int(ints["nRows"]) != len(rows):
        raise ValueError(f"{path}: header nRows={int(ints['nRows'])} but the file has {len(rows)} data lines "
                         "(truncated or extended?)")
    if ints["nColumns"] is not None and int(ints["nColumns"]) != ncols:
        raise ValueError(f"{path}: header nColumns={int(ints['nColumns'])} but line {col_lineno} has {ncols} columns")
    if rate is None:
        if len(t) < 2:
            raise ValueError(f"{path}: no DataRate in the header and a single sample: the rate is unknown")
        rate = float(1.0 / np.median(dt))
    elif rate <= 0:
        raise ValueError(f"{path}: header DataRate={rate!r} must be positive")
    out: dict[str, ImuRecording] = {}
    for j, s in enumerate(sensors):
        q = normalise_quaternions(data[:, 1 + 4 * j:5 + 4 * j], path=path, linenos=linenos, column=s)
        out[s] = ImuRecording(name=s, t=t.copy(), q_IS_wxyz=q, rate_hz=rate, source=str(path),
                              metadata={"format": "opensense_sto", "header": dict(header)})
    return out


def _check_name(name) -> str:
    if not isinstance(name, str) or not name or name.strip() != name or any(c in name for c in "\t\n\r,"):
        raise ValueError(f"orientations: sensor name {name!r} must be a non-empty string without tabs, "
                         "commas, newlines or surrounding spaces")
    if name.lower() == "time":
        raise ValueError("orientations: a sensor may not be named 'time'")
    return name


def write_opensense_sto(path: str | os.PathLike, t, orientations: Mapping[str, np.ndarray], *,
                        data_rate_hz: float | None = None, opensim_version: str = "4.5") -> None:
    """Write sensor orientations as an OpenSense ``.sto`` file, atomically.

    t: (N,) seconds, finite, strictly increasing. orientations: sensor name (e.g. ``"femur_r_imu"``)
    -> (N, 4) quaternions ``q_IS_wxyz`` (normalised here; zero length raises), in column order.
    data_rate_hz: the ``DataRate`` header (default: 1 / median time step; required for N = 1).
    Numbers are written with 17 significant digits (``repr``), so reading back is exact.
    """
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1 or t.shape[0] < 1 or not np.all(np.isfinite(t)):
        raise ValueError(f"t: expected a finite (N,) array with N >= 1, got shape {t.shape}")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t: expected strictly increasing times")
    if not orientations:
        raise ValueError("orientations: expected at least one sensor")
    names = [_check_name(n) for n in orientations]
    qs = []
    for n in names:
        q = np.asarray(orientations[n], dtype=np.float64)
        if q.shape != (t.shape[0], 4) or not np.all(np.isfinite(q)):
            raise ValueError(f"orientations[{n!r}]: expected finite shape ({t.shape[0]}, 4), got {q.shape}")
        norm = np.linalg.norm(q, axis=1, keepdims=True)
        if np.any(norm < 1e-12):
            raise ValueError(f"orientations[{n!r}]: zero-length quaternion at sample {int(np.argmin(norm))}")
        qs.append(q / norm)
    if data_rate_hz is None:
        if t.shape[0] < 2:
            raise ValueError("data_rate_hz: required for a single sample")
        data_rate_hz = float(1.0 / np.median(np.diff(t)))
    if not (np.isfinite(data_rate_hz) and data_rate_hz > 0):
        raise ValueError(f"data_rate_hz: expected a positive rate, got {data_rate_hz!r}")
    if any(c in str(opensim_version) for c in "\n\r="):
        raise ValueError(f"opensim_version: {opensim_version!r} may not hold newlines or '='")
    out = [f"DataRate={data_rate_hz:.6f}", "DataType=Quaternion", "version=3",
           f"OpenSimVersion={opensim_version}", "endheader", "\t".join(["time", *names])]
    for k in range(t.shape[0]):
        cells = [repr(float(t[k]))]
        cells += [",".join(repr(float(v)) for v in q[k]) for q in qs]
        out.append("\t".join(cells))
    write_text_atomic(path, "\n".join(out) + "\n")
    logger.info("wrote %s: %d samples of %d sensors", path, t.shape[0], len(names))
