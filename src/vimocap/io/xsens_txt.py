"""Reader of Xsens MT Manager text exports (``*.txt``, one file per sensor).

File format: optional ``//`` header lines (``// Sample rate: 120.0Hz``, ``// Start Time: 0``,
``// Firmware Version: ...``; MT Manager 2019-2022 writes ``// Update Rate: 100.0Hz`` or no rate
line at all), one column-name line, then one line per sample, separated by tabs (the default),
commas, semicolons or spaces (runs of spaces: aligned columns); lines may start with spaces and
end with one extra delimiter. Recognised columns (others, e.g. Latitude/Longitude/Altitude,
``UTC_*``, ``StatusWord``, are checked for count and otherwise ignored):

==========================  ===========================================================
``Counter``/``PacketCounter``  sample counter, 16 bits, wraps at 65535 -> 0 (unwrapped here;
                            skipped values are reported as gaps and keep their time slot)
``SampleTimeFine``          the device clock in **10 kHz ticks** (100 us), 32 bits (unwrapped);
                            gives the rate when the header has none, else is checked against it
``Acc_X, Acc_Y, Acc_Z``     specific force, m/s^2, sensor frame S
``Gyr_X, Gyr_Y, Gyr_Z``     angular velocity, rad/s, S
``Mag_X, Mag_Y, Mag_Z``     magnetic field, arbitrary units (1 = the field at Xsens' lab, ~40 uT), S
``Quat_w..z`` / ``Quat_q0..q3``  orientation ``R_GS`` (S to Xsens' local earth frame G), scalar first
``Mat[i][j]`` (i, j = 1..3)  orientation matrix ``R_GS``: ``Mat[i][j]`` is row i, column j
                            (MT Manager lists them column by column: ``Mat[1][1], Mat[2][1],
                            Mat[3][1], Mat[1][2]``...; read by name, so the order is free).
                            Used when there are no quaternion columns
``Roll, Pitch, Yaw``        orientation in degrees, ``R_GS = Rz(yaw) Ry(pitch) Rx(roll)`` (used
                            only when there are no quaternion or matrix columns)
==========================  ===========================================================

Convention: Xsens' orientation maps sensor to global coordinates (``v_G = R_GS v_S``), the same
direction as vimocap's ``R_IS``, so quaternions are taken over unchanged. ``G`` is ENU (x east,
y north, z up) by default in MT Manager, NWU on older MT SDK versions, NED only if configured:
this reader cannot tell which from the file, so it records ``metadata["orientation_frame"]`` and
checks nothing; a NED file would not be Z-up (rotate it by ``diag(1, -1, -1)``).

Time: ``t = (counter - counter[0]) / rate`` with the rate from ``rate_hz=``, else the header
(``// Sample rate`` / ``// Update Rate``), else the ``SampleTimeFine`` column (with a warning);
a file without a counter column uses the line index.

Dropouts: MT Manager writes ``NaN`` (or leaves the fields empty) on a line where the sensor
dropped out. Such a line -- every data field missing, the counter present -- is removed and
its sample becomes a gap that keeps its time slot, exactly like a skipped counter value:
counted in ``metadata["dropouts"]`` and in ``metadata["gaps"]``, logged as a warning, never
interpolated. A line with only *some* fields missing is damaged and raises ValueError.
"""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path

import numpy as np

from vimocap._validate import check_unique_names
from vimocap.geometry.euler import euler_to_matrix
from vimocap.geometry.quaternions import matrix_to_quat, quat_to_matrix
from vimocap.geometry.rotations import geodesic_angle, project_to_so3
from vimocap.io._text import (
    WHITESPACE,
    as_integers,
    find_group,
    normalise_quaternions,
    parse_numeric_rows,
    read_lines,
    split_fields,
)
from vimocap.io._vendor import sample_time_fine_vendor, vendor_from_head
from vimocap.io.counters import DOT_TIME_WRAP, XSENS_COUNTER_WRAP, CounterError, counter_gaps, unwrap_counter
from vimocap.io.imu_data import ImuRecording

logger = logging.getLogger(__name__)

__all__ = ["read_xsens_txt", "looks_like_xsens_txt", "xsens_mat_to_rotation", "MAT_COLUMNS", "XSENS_TICKS_PER_S",
           "MAT_ORTHO_TOL"]

_RATE_RE = re.compile(r"(?:sample|update|output)\s*rate\s*:\s*(" + r"[0-9]+(?:\.[0-9]*)?" + r")\s*hz", re.I)
_COUNTER_NAMES = ("Counter", "PacketCounter")
_HEADER_WORDS = ("Sample rate", "Update Rate", "Scenario", "Firmware", "Filter Profile")
_VECTOR_GROUPS = {
    "acc": ("Acc_X", "Acc_Y", "Acc_Z"),
    "gyr": ("Gyr_X", "Gyr_Y", "Gyr_Z"),
    "mag": ("Mag_X", "Mag_Y", "Mag_Z"),
}
_QUAT_GROUPS = (("Quat_w", "Quat_x", "Quat_y", "Quat_z"), ("Quat_q0", "Quat_q1", "Quat_q2", "Quat_q3"))
_EULER_GROUP = ("Roll", "Pitch", "Yaw")
#: The orientation matrix columns in the order :func:`xsens_mat_to_rotation` takes them (row by row).
MAT_COLUMNS = tuple(f"Mat[{i}][{j}]" for i in (1, 2, 3) for j in (1, 2, 3))
#: MT Manager's ``SampleTimeFine``: 10 kHz ticks (MTi family reference manual), 32 bits.
XSENS_TICKS_PER_S = 10_000
#: A matrix read from a file may be this far from orthonormal (``max |R R^T - I|``, rounding in
#: the export); further is corruption.
MAT_ORTHO_TOL = 0.01
#: Relative disagreement allowed between a declared rate and the one the clock column gives.
RATE_TOL = 0.01
ORIENTATION_FRAME_NOTE = "Xsens local earth frame G: ENU by default (NWU on old MT SDK, NED if configured)"


def looks_like_xsens_txt(head: str) -> bool:
    """Content sniffing for :func:`vimocap.io.read_imu`: a ``//`` header or an Xsens column line."""
    if head.lstrip().startswith("//") and any(w in head for w in _HEADER_WORDS):
        return True
    if vendor_from_head(head) == "xsens_txt":
        return True
    return bool(re.search(r"(?m)^\s*(Packet)?Counter[\t,; ].*(Acc_X|Gyr_X|Quat_|Mat\[1\]\[1\]|Roll)", head))


def _delimiter(path, header: str, lineno: int) -> str:
    for d in ("\t", ",", ";"):
        if d in header:
            return d
    if " " in header.strip():
        return WHITESPACE
    raise ValueError(f"{path}: line {lineno}: column-name line has no tab, comma, semicolon or space: "
                     f"{header[:80]!r}")


def xsens_mat_to_rotation(mat) -> np.ndarray:
    """Xsens orientation-matrix columns -> rotation matrices ``R_GS``.

    mat: (..., 9) the values of :data:`MAT_COLUMNS` (``Mat[1][1], Mat[1][2], ..., Mat[3][3]``,
    row by row). Returns (..., 3, 3) with ``R[i - 1, j - 1] = Mat[i][j]``: Xsens defines the
    output matrix as ``R_GS`` (sensor S to the local earth frame G, ``v_G = R_GS v_S``) with
    ``Mat[i][j]`` its row i, column j, so its columns are the sensor axes in G. Pinned by
    ``test_convention_xsens_mat_*`` against the quaternion columns of the same rotation.
    """
    mat = np.asarray(mat, dtype=np.float64)
    if mat.shape[-1:] != (9,):
        raise ValueError(f"mat: expected shape (..., 9), got {mat.shape}")
    return mat.reshape(mat.shape[:-1] + (3, 3))


def _mat_quaternions(path, values: np.ndarray, linenos) -> np.ndarray:
    R = xsens_mat_to_rotation(values)
    err = np.max(np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)), axis=(-2, -1))
    bad = ~(err <= MAT_ORTHO_TOL) | ~(np.linalg.det(R) > 0)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise ValueError(f"{path}: line {linenos[i]}, column 'Mat[1][1]': the Mat[i][j] columns are not a rotation "
                         f"matrix (max |R R^T - I| = {err[i]:.3g}, det = {np.linalg.det(R[i]):.3g}; "
                         f"within {MAT_ORTHO_TOL:g} of orthonormal and det > 0 expected)")
    return matrix_to_quat(project_to_so3(R))


def _unwrap(path, values: np.ndarray, linenos, column: str, modulus: int) -> np.ndarray:
    raw = as_integers(values, path=path, linenos=linenos, column=column)
    try:
        return unwrap_counter(raw, modulus)
    except CounterError as exc:
        raise ValueError(f"{path}: line {linenos[exc.index]}, column {column!r}: {exc}") from None


def _clock_rate(stf: np.ndarray, counter: np.ndarray | None) -> float | None:
    """Samples per second from the unwrapped 10 kHz clock over the whole file (counter steps, where
    there is a counter, so that skipped samples do not lower it); None for a single sample."""
    if stf.shape[0] < 2:
        return None
    samples = float(counter[-1] - counter[0]) if counter is not None else float(stf.shape[0] - 1)
    return samples * XSENS_TICKS_PER_S / float(stf[-1] - stf[0])


def read_xsens_txt(path: str | os.PathLike, rate_hz: float | None = None, name: str | None = None) -> ImuRecording:
    """Read one Xsens MT Manager text export.

    path: the ``.txt`` file. rate_hz: sample rate (Hz); overrides the header and the clock if
    given (logged when they disagree). name: sensor name (default: the file stem).
    Returns an :class:`ImuRecording` with ``acc`` (m/s^2), ``gyr`` (rad/s), ``mag`` (a.u.),
    ``q_IS_wxyz`` (from the quaternion, else the matrix, else the Euler columns; else None), the
    unwrapped counter and metadata: ``header`` (the ``//`` fields), ``columns``, ``delimiter``,
    ``gaps`` ([(index, missing)], dropouts included), ``dropouts`` (lines removed), ``rate_source``
    (``"argument"``, ``"header"`` or ``"SampleTimeFine"``), ``orientation_columns``, ``mag_unit``,
    ``orientation_frame``.
    Raises ValueError naming the file and line for any malformed content, a header rate that the
    ``SampleTimeFine`` column contradicts, and a file with no rate at all.
    """
    lines = read_lines(path, require_final_newline=True)
    header: dict[str, str] = {}
    rate_header = None
    rate_lineno = None
    i = 0
    while i < len(lines) and (lines[i].lstrip().startswith("//") or not lines[i].strip()):
        text = lines[i].strip().lstrip("/").strip()
        if ":" in text:
            key, _, value = text.partition(":")
            header[key.strip()] = value.strip()
        m = _RATE_RE.search(text)
        if m:
            rate_header, rate_lineno = float(m.group(1)), i + 1
        i += 1
    if i >= len(lines):
        raise ValueError(f"{path}: no column-name line after the header")
    col_lineno = i + 1
    delim = _delimiter(path, lines[i], col_lineno)
    names = [n.strip(" \r") for n in split_fields(lines[i].strip(" "), delim)]
    if names and names[-1] == "":
        names.pop()
    check_unique_names(names, f"{path}: line {col_lineno}: column names")
    try:
        float(names[0])
    except ValueError:
        pass
    else:
        raise ValueError(f"{path}: line {col_lineno}: expected a column-name line, got numbers")

    if "SampleTimeFine" in names and sample_time_fine_vendor(names, lines[:i]) == "movella_dot":
        raise ValueError(f"{path}: line {col_lineno}: this looks like a Movella DOT export (SampleTimeFine in "
                         "microseconds, DOT column names, gyro in deg/s): read it with read_movella_dot_csv")
    counter_col = next((names.index(c) for c in _COUNTER_NAMES if c in names), None)
    stf_col = names.index("SampleTimeFine") if "SampleTimeFine" in names else None
    groups = {k: find_group(path, names, g, col_lineno) for k, g in _VECTOR_GROUPS.items()}
    quat_cols = next((c for c in (find_group(path, names, g, col_lineno) for g in _QUAT_GROUPS) if c), None)
    mat_cols = find_group(path, names, MAT_COLUMNS, col_lineno)
    euler_cols = find_group(path, names, _EULER_GROUP, col_lineno)
    if all(v is None for v in groups.values()) and quat_cols is None and mat_cols is None and euler_cols is None:
        raise ValueError(f"{path}: line {col_lineno}: no Acc_*, Gyr_*, Mag_*, Quat_*, Mat[i][j] or Roll/Pitch/Yaw "
                         f"columns (got {names[:8]}{'...' if len(names) > 8 else ''}): not an Xsens export")

    last = len(lines)
    while last > i + 1 and not lines[last - 1].strip():
        last -= 1
    rows = []
    for k in range(i + 1, last):
        if not lines[k].strip(" \t"):
            raise ValueError(f"{path}: line {k + 1}: empty line inside the data")
        rows.append((k + 1, lines[k].strip(" ")))
    if not rows:
        raise ValueError(f"{path}: no data lines after the column names (line {col_lineno})")
    linenos = [r[0] for r in rows]

    # the orientation read: quaternions, else the matrix, else Euler angles; the matrix is also
    # read beside quaternions to check that the two agree
    orient = ("quat", quat_cols) if quat_cols else ("mat", mat_cols) if mat_cols else \
        ("euler", euler_cols) if euler_cols else (None, None)
    keys = [c for c in (counter_col, stf_col) if c is not None]
    blocks = [(k, g) for k, g in groups.items() if g]
    if orient[0] is not None:
        blocks.append(orient)
    if orient[0] == "quat" and mat_cols:
        blocks.append(("mat_check", mat_cols))
    use = keys + [c for _, g in blocks for c in g]
    trailing = delim != WHITESPACE and lines[col_lineno - 1].rstrip(" ").endswith(delim)
    data = parse_numeric_rows(path, rows, names, use, delim, missing=True, trailing_delimiter=trailing)

    values = data[:, len(keys):]
    nan = np.isnan(values)
    dropout = np.all(nan, axis=1)
    partial = np.any(nan, axis=1) & ~dropout
    if np.any(partial):
        r = int(np.argmax(partial))
        column = names[use[len(keys) + int(np.argmax(nan[r]))]]
        raise ValueError(f"{path}: line {linenos[r]}, column {column!r}: missing value (NaN or empty) on a line "
                         "that has other values: a sensor dropout leaves every data field of its line missing, "
                         "so this line is damaged")
    if np.all(dropout):
        raise ValueError(f"{path}: every data line (lines {linenos[0]}-{linenos[-1]}) is a dropout (NaN or empty): "
                         "no samples")
    counter = stf = None
    if counter_col is not None:
        counter = _unwrap(path, data[:, keys.index(counter_col)], linenos, names[counter_col], XSENS_COUNTER_WRAP)
    if stf_col is not None:
        stf = _unwrap(path, data[:, keys.index(stf_col)], linenos, "SampleTimeFine", DOT_TIME_WRAP)

    col = 0
    arrays: dict[str, np.ndarray] = {}
    for key, g in blocks:
        arrays[key] = values[:, col:col + len(g)]
        col += len(g)
    keep = ~dropout
    kept_linenos = [ln for ln, k in zip(linenos, keep) if k]
    q = None
    if orient[0] == "quat" and quat_cols:
        q = normalise_quaternions(arrays["quat"][keep], path=path, linenos=kept_linenos, column=names[quat_cols[0]])
    elif orient[0] == "mat":
        q = _mat_quaternions(path, arrays["mat"][keep], kept_linenos)
    elif orient[0] == "euler":
        rpy = np.deg2rad(arrays["euler"][keep])
        q = matrix_to_quat(euler_to_matrix(rpy[:, ::-1], "zyx", intrinsic=True))
    if "mat_check" in arrays:
        q_mat = _mat_quaternions(path, arrays["mat_check"][keep], kept_linenos)
        worst = float(np.degrees(np.max(geodesic_angle(quat_to_matrix(q_mat), quat_to_matrix(q)))))
        if worst > 0.1:
            logger.warning("%s: the Mat[i][j] columns differ from the quaternion columns by up to %.3g deg "
                           "(quaternions used)", path, worst)

    clock_rate = _clock_rate(stf, counter) if stf is not None else None
    if rate_hz is not None:
        rate, rate_source = rate_hz, "argument"
        if not (np.isfinite(rate) and rate > 0):
            raise ValueError(f"{path}: sample rate must be positive, got {rate!r}")
        for what, other in (("the header's sample rate", rate_header), ("the SampleTimeFine clock", clock_rate)):
            if other is not None and abs(rate_hz - other) > 1e-9 * other:
                logger.warning("%s: rate_hz=%g overrides %s %.6g Hz", path, rate_hz, what, other)
    elif rate_header is not None:
        rate, rate_source = rate_header, "header"
        if not (np.isfinite(rate) and rate > 0):
            raise ValueError(f"{path}: line {rate_lineno}: sample rate must be positive, got {rate!r}")
        if clock_rate is not None and abs(clock_rate - rate) > RATE_TOL * rate:
            raise ValueError(f"{path}: line {rate_lineno}: the header's rate {rate:g} Hz disagrees with the "
                             f"SampleTimeFine column ({clock_rate:.6g} Hz from its 10 kHz ticks): pass rate_hz= "
                             "(vimocap import --input-rate) to choose")
    elif clock_rate is not None:
        rate, rate_source = clock_rate, "SampleTimeFine"
        logger.warning("%s: no sample-rate header line: rate %.6g Hz taken from the SampleTimeFine column "
                       "(10 kHz ticks)", path, rate)
    else:
        raise ValueError(f"{path}: no '// Sample rate: ...Hz' header line and no SampleTimeFine column: pass "
                         "rate_hz= (vimocap import --input-rate)")
    rate = float(rate)

    if counter is not None:
        t = (counter - counter[0]) / rate
        slots = counter
    else:
        t = np.arange(len(rows)) / rate
        slots = np.arange(len(rows))
        logger.info("%s: no Counter column: times from the line index", path)
    t = t[keep] - t[keep][0]  # from 0 at the first sample with data
    gaps = counter_gaps(slots[keep])
    n_drop = int(np.sum(dropout))
    if n_drop:
        logger.warning("%s: %d line(s) with every data field missing (NaN or empty: sensor dropout), first line %d: "
                       "removed, kept as gaps in the time axis (not interpolated)", path, n_drop,
                       linenos[int(np.argmax(dropout))])
    if gaps:
        logger.warning("%s: %d gap(s) in the samples, %d sample(s) missing (first before line %d)",
                       path, len(gaps), sum(g.missing for g in gaps), kept_linenos[gaps[0].index])

    meta = {
        "format": "xsens_txt",
        "header": header,
        "columns": names,
        "delimiter": "whitespace" if delim == WHITESPACE else delim,
        "gaps": [(g.index, g.missing) for g in gaps],
        "dropouts": n_drop,
        "rate_source": rate_source,
        "orientation_columns": {"quat": "Quat_*", "mat": "Mat[i][j]", "euler": "Roll/Pitch/Yaw"}.get(orient[0] or ""),
        "mag_unit": "a.u." if groups["mag"] else None,
        "orientation_frame": ORIENTATION_FRAME_NOTE if q is not None else None,
    }
    if stf is not None:
        meta["t0_device_ticks"] = int(stf[0])
    return ImuRecording(
        name=name if name is not None else Path(path).stem, t=t, acc=_kept(arrays, "acc", keep),
        gyr=_kept(arrays, "gyr", keep), mag=_kept(arrays, "mag", keep), q_IS_wxyz=q,
        counter=None if counter is None else counter[keep], rate_hz=rate, source=str(path), metadata=meta,
    )


def _kept(arrays: dict[str, np.ndarray], key: str, keep: np.ndarray) -> np.ndarray | None:
    return arrays[key][keep] if key in arrays else None
