"""Reader of Movella (Xsens) DOT CSV exports (Movella DOT app / Data Exporter, one file per sensor).

File format: optional metadata lines ``Key:,Value`` (``DeviceTag:,...``, ``FirmwareVersion:,...``,
``OutputRate:,60Hz``, ``FilterProfile:,General``, ...), one comma-separated column-name line
starting with ``PacketCounter`` (or holding ``SampleTimeFine``), then one line per sample (an
extra trailing comma is accepted). Recognised columns (others, e.g. ``FreeAcc_*``, ``dq_*``,
``Status``, are checked for count and otherwise ignored):

=================================  ============================================================
``SampleTimeFine`` (required)      device clock, **microseconds**, 32 bits: wraps at 2^32 (about
                                   71.6 min after power-on); unwrapped here
``PacketCounter``                  packet counter, 32 bits, unwrapped; skipped values are gaps
``Quat_W, Quat_X, Quat_Y, Quat_Z`` orientation ``R_LS`` (sensor S to DOT's local earth frame L,
                                   **ENU**: x east, y north, z up), scalar first
``Euler_X, Euler_Y, Euler_Z``      roll, pitch, yaw in **degrees**, ``R_LS = Rz(yaw) Ry(pitch)
                                   Rx(roll)`` (used only when there are no Quat columns)
``Acc_X, Acc_Y, Acc_Z``            specific force, m/s^2, S
``Gyr_X, Gyr_Y, Gyr_Z``            angular velocity, **degrees/s** in DOT exports (converted to
                                   rad/s here; ``gyr_unit="rad/s"`` for files already in rad/s)
``Mag_X, Mag_Y, Mag_Z``            magnetic field, a.u. (1 = the field at Xsens' lab, ~40 uT), S
=================================  ============================================================

Time: ``t = (SampleTimeFine - SampleTimeFine[0]) * 1e-6`` after unwrapping; the rate is the
header's ``OutputRate``, checked against the clock (its mean microsecond step per packet: a
disagreement of more than 2% raises ValueError; a clock 100 times too fast is the 10 kHz ticks of
an Xsens MTi export, named in the message), else the clock's rate (with a warning; a rate above
any DOT output rate raises). Steps longer than 1.5 sample periods and ``PacketCounter`` jumps are
reported in ``metadata["gaps"]`` (kept as gaps, never interpolated).

Trailing rows: DOT logs may end with rows that hold only ``PacketCounter``/``SampleTimeFine``
(the recording stopped between the clock and the data); these are removed, counted in
``metadata["timestamp_only_rows"]`` and logged. Such a row before the end is damage (ValueError).
"""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path

import numpy as np

from vimocap._validate import check_choice, check_unique_names
from vimocap.geometry.euler import euler_to_matrix
from vimocap.geometry.quaternions import matrix_to_quat
from vimocap.io._text import as_integers, find_group, normalise_quaternions, parse_numeric_rows, read_lines
from vimocap.io._vendor import sample_time_fine_vendor, vendor_from_head
from vimocap.io.counters import DOT_TIME_WRAP, CounterError, counter_gaps, time_gaps, unwrap_counter
from vimocap.io.imu_data import ImuRecording

logger = logging.getLogger(__name__)

__all__ = ["read_movella_dot_csv", "looks_like_movella_dot"]

#: SampleTimeFine ticks per second (1 MHz clock).
DOT_TICKS_PER_S = 1_000_000
_RATE_RE = re.compile(r"([0-9]+(?:\.[0-9]*)?)\s*hz", re.I)
_GROUPS = {
    "acc": ("Acc_X", "Acc_Y", "Acc_Z"),
    "gyr": ("Gyr_X", "Gyr_Y", "Gyr_Z"),
    "mag": ("Mag_X", "Mag_Y", "Mag_Z"),
    "quat": ("Quat_W", "Quat_X", "Quat_Y", "Quat_Z"),
    "euler": ("Euler_X", "Euler_Y", "Euler_Z"),
}
_GYR_UNITS = {"deg/s": np.pi / 180.0, "rad/s": 1.0}
ORIENTATION_FRAME_NOTE = "Movella DOT local earth frame L: ENU (x east, y north, z up)"
#: A declared OutputRate and the SampleTimeFine clock may disagree by this fraction.
RATE_TOL = 0.02
#: No DOT output rate is higher (its fastest recording mode is 800 Hz).
DOT_MAX_RATE_HZ = 1000.0


def looks_like_movella_dot(head: str) -> bool:
    """Content sniffing for :func:`vimocap.io.read_imu`: a ``SampleTimeFine`` column with DOT's
    metadata lines or column names (:func:`vimocap.io._vendor.vendor_from_head`)."""
    return vendor_from_head(head) == "movella_dot"


def _timestamp_only(line: str, delim: str, key_cols: list[int]) -> bool:
    fields = line.split(delim)
    return all(f.strip() == "" for k, f in enumerate(fields) if k not in key_cols)


def _is_column_line(line: str) -> bool:
    first = line.split(",")[0].split(";")[0].strip()
    return first == "PacketCounter" or "SampleTimeFine" in line.split(",") or "SampleTimeFine" in line.split(";")


def read_movella_dot_csv(path: str | os.PathLike, *, gyr_unit: str = "deg/s", name: str | None = None) -> ImuRecording:
    """Read one Movella DOT CSV export.

    gyr_unit: the unit of the ``Gyr_*`` columns, ``"deg/s"`` (DOT exports) or ``"rad/s"``.
    name: sensor name (default: the ``DeviceTag`` header, else the file stem).
    Returns an :class:`ImuRecording` with ``acc`` (m/s^2), ``gyr`` (rad/s), ``mag`` (a.u.),
    ``q_IS_wxyz`` (ENU, from Quat or Euler columns), ``counter`` (unwrapped PacketCounter, else
    None) and metadata ``header``, ``columns``, ``gaps`` [(index, missing)], ``t0_device_us``
    (the first SampleTimeFine), ``timestamp_only_rows`` (trailing rows removed),
    ``orientation_frame``, ``gyr_unit_in_file``.
    Raises ValueError naming the file and line for malformed content, an OutputRate that the
    clock contradicts and an Xsens MT Manager export.
    """
    check_choice(gyr_unit, "gyr_unit", sorted(_GYR_UNITS))
    lines = read_lines(path, require_final_newline=True)
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and not _is_column_line(lines[i]):
        text = lines[i].strip()
        if text:
            key, _, value = text.partition(",")
            header[key.strip().rstrip(":").strip()] = value.strip().strip(",").strip()
        i += 1
        if i > 200:
            break
    if i >= len(lines) or not _is_column_line(lines[i]):
        raise ValueError(f"{path}: no column-name line with PacketCounter/SampleTimeFine: not a Movella DOT export")
    col_lineno = i + 1
    delim = "," if "," in lines[i] else ";"
    names = [n.strip() for n in lines[i].split(delim)]
    if names and names[-1] == "":
        names.pop()
    check_unique_names(names, f"{path}: line {col_lineno}: column names")
    if "SampleTimeFine" not in names:
        raise ValueError(f"{path}: line {col_lineno}: no SampleTimeFine column (the DOT's clock, in microseconds)")
    if sample_time_fine_vendor(names, lines[:i]) == "xsens_txt":
        raise ValueError(f"{path}: line {col_lineno}: this looks like an Xsens MT Manager export (MT Manager "
                         "column names or '//' header; SampleTimeFine in 10 kHz ticks, gyro in rad/s): read it "
                         "with read_xsens_txt")
    groups = {k: find_group(path, names, g, col_lineno) for k, g in _GROUPS.items()}
    if all(v is None for v in groups.values()):
        raise ValueError(f"{path}: line {col_lineno}: no Quat_*, Euler_*, Acc_*, Gyr_* or Mag_* columns")

    last = len(lines)
    while last > i + 1 and not lines[last - 1].strip():
        last -= 1
    rows = []
    for k in range(i + 1, last):
        if not lines[k].strip():
            raise ValueError(f"{path}: line {k + 1}: empty line inside the data")
        rows.append((k + 1, lines[k]))
    stf_col = names.index("SampleTimeFine")
    pc_col = names.index("PacketCounter") if "PacketCounter" in names else None
    key_cols = [stf_col] + ([pc_col] if pc_col is not None else [])
    n_stamp = 0
    while rows and _timestamp_only(rows[-1][1], delim, key_cols):
        rows.pop()
        n_stamp += 1
    if n_stamp:
        logger.warning("%s: %d trailing row(s) with only a timestamp (no data) removed (lines %d-%d)",
                       path, n_stamp, last - n_stamp + 1, last)
    for lineno, line in rows:
        if _timestamp_only(line, delim, key_cols):
            raise ValueError(f"{path}: line {lineno}: a row with only a timestamp before the end of the data "
                             "(only trailing ones are a stopped recording): damaged file")
    if not rows:
        raise ValueError(f"{path}: no data lines after the column names (line {col_lineno})")
    linenos = [r[0] for r in rows]

    use = [stf_col] + ([pc_col] if pc_col is not None else [])
    order = [g for g in ("acc", "gyr", "mag", "quat", "euler") if groups[g] and not (g == "euler" and groups["quat"])]
    for g in order:
        use += groups[g] or []
    data = parse_numeric_rows(path, rows, names, use, delim)

    def unwrap(col: int, column: str) -> np.ndarray:
        raw = as_integers(data[:, col], path=path, linenos=linenos, column=column)
        try:
            return unwrap_counter(raw, DOT_TIME_WRAP)
        except CounterError as exc:
            raise ValueError(f"{path}: line {linenos[exc.index]}, column {column!r}: {exc}") from None

    stf = unwrap(0, "SampleTimeFine")
    counter = unwrap(1, "PacketCounter") if pc_col is not None else None
    t = (stf - stf[0]) / DOT_TICKS_PER_S
    col = 2 if pc_col is not None else 1
    arrays: dict[str, np.ndarray] = {}
    for g in order:
        w = len(_GROUPS[g])
        arrays[g] = data[:, col:col + w]
        col += w

    # the clock's rate: packets per second over the whole file where a PacketCounter counts them
    # (exact for rounded microsecond steps; lost packets do not lower it), else the median step
    clock_rate = None
    if len(t) >= 2:
        if counter is not None:
            clock_rate = float(DOT_TICKS_PER_S * (counter[-1] - counter[0]) / (stf[-1] - stf[0]))
        else:
            clock_rate = float(DOT_TICKS_PER_S / np.median(np.diff(stf)))
    if "OutputRate" in header:
        m = _RATE_RE.fullmatch(header["OutputRate"].replace(" ", ""))
        if m is None or float(m.group(1)) <= 0:
            raise ValueError(f"{path}: header OutputRate={header['OutputRate']!r}: expected e.g. '60Hz'")
        rate = float(m.group(1))
        if clock_rate is not None and abs(clock_rate - rate) > RATE_TOL * rate:
            hint = (" (100 times the declared rate: SampleTimeFine counts 10 kHz ticks, as an Xsens MTi export "
                    "does: read it with read_xsens_txt)" if abs(clock_rate / rate / 100 - 1) < RATE_TOL else "")
            raise ValueError(f"{path}: header OutputRate={header['OutputRate']!r} disagrees with the SampleTimeFine "
                             f"column: its mean step is {DOT_TICKS_PER_S / clock_rate:.6g} us, i.e. "
                             f"{clock_rate:.6g} Hz{hint}")
    elif clock_rate is not None:
        rate = clock_rate
        if rate > DOT_MAX_RATE_HZ:
            raise ValueError(f"{path}: no OutputRate header, and the SampleTimeFine steps "
                             f"({DOT_TICKS_PER_S / rate:.6g} us) mean {rate:.6g} Hz, above any DOT output rate: "
                             f"if the clock counts 10 kHz ticks ({rate / 100:.6g} Hz), this is an Xsens MTi "
                             "export: read it with read_xsens_txt")
        logger.warning("%s: no OutputRate header: rate %.6g Hz taken from the SampleTimeFine clock", path, rate)
    else:
        raise ValueError(f"{path}: no OutputRate header and a single sample: the rate is unknown")

    gaps = counter_gaps(counter) if counter is not None else time_gaps(t, rate)
    if counter is not None:
        # a PacketCounter that runs on while the clock jumps (or the other way) is still a gap
        seen = {g.index for g in gaps}
        gaps += [g for g in time_gaps(t, rate) if g.index not in seen]
        gaps.sort(key=lambda g: g.index)
    if gaps:
        logger.warning("%s: %d gap(s), %d sample(s) missing (first before line %d)",
                       path, len(gaps), sum(g.missing for g in gaps), linenos[gaps[0].index])

    q = None
    if "quat" in arrays:
        q = normalise_quaternions(arrays["quat"], path=path, linenos=linenos, column="Quat_W")
    elif "euler" in arrays:
        rpy = np.deg2rad(arrays["euler"])
        q = matrix_to_quat(euler_to_matrix(rpy[:, ::-1], "zyx", intrinsic=True))
    gyr = arrays["gyr"] * _GYR_UNITS[gyr_unit] if "gyr" in arrays else None
    meta = {
        "format": "movella_dot",
        "header": header,
        "columns": names,
        "gaps": [(g.index, g.missing) for g in gaps],
        "t0_device_us": int(stf[0]),
        "timestamp_only_rows": n_stamp,
        "gyr_unit_in_file": gyr_unit if gyr is not None else None,
        "mag_unit": "a.u." if "mag" in arrays else None,
        "orientation_frame": ORIENTATION_FRAME_NOTE if q is not None else None,
    }
    default_name = header.get("DeviceTag") or Path(path).stem
    return ImuRecording(
        name=name if name is not None else default_name, t=t, acc=arrays.get("acc"), gyr=gyr, mag=arrays.get("mag"),
        q_IS_wxyz=q, counter=counter, rate_hz=rate, source=str(path), metadata=meta,
    )
