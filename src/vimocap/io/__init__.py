"""IMU file formats, orientation fusion and IMU-only knee angles.

Readers return :class:`ImuRecording` (SI units, sensor frame ``S``, orientations ``q_IS_wxyz``):

========================  ====================================  ==========================
format                    reader                                extension / content
========================  ====================================  ==========================
``"xsens_txt"``           :func:`read_xsens_txt`                ``.txt``, ``//`` header, MT names
``"opensense_sto"``       :func:`read_opensense_sto` (+ write)  ``.sto``, ``endheader``
``"movella_dot"``         :func:`read_movella_dot_csv`          ``.csv``, DOT ``SampleTimeFine``
``"c3d"``                 :func:`read_c3d_imu`                  ``.c3d``, byte 1 = 0x50
``"apdm_csv"``            :func:`read_apdm_csv`                 ``.csv``, ``Test Name:``/``Format=``
``"apdm_h5"``             :func:`read_apdm_h5` (needs h5py)     ``.h5``, HDF5 signature
========================  ====================================  ==========================

:func:`read_imu` picks the reader from ``format``, else the extension, else the content.
Every reader raises ValueError naming the file (and line) for malformed input; see
``docs/imu-formats.md`` for units and conventions.
"""

from __future__ import annotations

import os
from pathlib import Path

from vimocap.io._vendor import vendor_from_head
from vimocap.io.apdm import looks_like_apdm_csv, looks_like_hdf5, read_apdm_csv, read_apdm_h5
from vimocap.io.c3d_imu import c3d_imu_sensors, looks_like_c3d, read_c3d_imu
from vimocap.io.counters import Gap, counter_gaps, unwrap_counter
from vimocap.io.fusion import fuse_orientations, initial_orientation
from vimocap.io.imu_data import ImuRecording
from vimocap.io.knee import KneeAngles, align_recordings, knee_angles, stride_period
from vimocap.io.movella_dot import looks_like_movella_dot, read_movella_dot_csv
from vimocap.io.opensense_sto import looks_like_sto, read_opensense_sto, write_opensense_sto
from vimocap.io.xsens_txt import looks_like_xsens_txt, read_xsens_txt

__all__ = [
    "FORMATS",
    "MULTI_SENSOR_FORMATS",
    "Gap",
    "ImuRecording",
    "KneeAngles",
    "align_recordings",
    "c3d_imu_sensors",
    "counter_gaps",
    "detect_format",
    "fuse_orientations",
    "initial_orientation",
    "knee_angles",
    "read_apdm_csv",
    "read_apdm_h5",
    "read_c3d_imu",
    "read_imu",
    "read_movella_dot_csv",
    "read_opensense_sto",
    "read_xsens_txt",
    "stride_period",
    "unwrap_counter",
    "write_opensense_sto",
]

#: Format names accepted by :func:`read_imu`.
FORMATS = ("xsens_txt", "opensense_sto", "movella_dot", "c3d", "apdm_csv", "apdm_h5")
#: Formats whose files hold several sensors (``sensor=`` picks one).
MULTI_SENSOR_FORMATS = ("opensense_sto", "c3d", "apdm_csv", "apdm_h5")
_BY_SUFFIX = {".sto": "opensense_sto", ".c3d": "c3d", ".h5": "apdm_h5", ".hdf5": "apdm_h5"}


def detect_format(path: str | os.PathLike) -> str:
    """The format name of an IMU file, from its content (and, for ``.txt``/``.csv``, its extension).

    Raises ValueError naming the file when no supported format matches, FileNotFoundError when
    it does not exist.
    """
    p = Path(path)
    with p.open("rb") as fh:
        head = fh.read(8192)
    if not head.strip():
        raise ValueError(f"{path}: empty file")
    suffix = p.suffix.lower()
    if suffix in _BY_SUFFIX:
        return _BY_SUFFIX[suffix]
    text = head.decode("utf-8", errors="replace")
    if looks_like_sto(text):
        return "opensense_sto"
    if looks_like_hdf5(head):
        return "apdm_h5"
    if looks_like_apdm_csv(text):
        return "apdm_csv"
    if vendor_from_head(text) == "ambiguous":
        raise ValueError(f"{path}: a SampleTimeFine column without the column names or header lines that tell an "
                         "Xsens MT Manager export (10 kHz ticks, gyro in rad/s) from a Movella DOT one (microseconds, "
                         "deg/s): pass format='xsens_txt' or format='movella_dot'")
    if looks_like_movella_dot(text):
        return "movella_dot"
    if looks_like_xsens_txt(text):
        return "xsens_txt"
    if looks_like_c3d(head):
        return "c3d"
    raise ValueError(f"{path}: unknown IMU file format (supported: Xsens MT Manager .txt, OpenSense .sto, "
                     "Movella DOT .csv, C3D analog IMU channels, APDM .csv/.h5); pass format= if the content is one "
                     "of these")


def read_imu(path: str | os.PathLike, format: str | None = None, *, sensor: str | None = None,
             **options) -> ImuRecording:
    """Read one sensor's recording from any supported IMU file.

    format: one of :data:`FORMATS`, or None to detect it (:func:`detect_format`).
    sensor: for files holding several sensors (``.sto`` columns, C3D device prefixes, APDM
    sensors), which one;
    may be omitted when there is exactly one. options: passed to the reader (``rate_hz`` for
    Xsens text and APDM CSV, ``gyr_unit`` for Movella DOT).
    Raises ValueError for unknown formats, malformed files and ambiguous sensors.
    """
    if format is None:
        format = detect_format(path)
    elif format not in FORMATS:
        raise ValueError(f"format: expected one of {FORMATS}, got {format!r}")
    if format == "xsens_txt":
        return read_xsens_txt(path, **options)
    if format == "movella_dot":
        return read_movella_dot_csv(path, **options)
    if format == "c3d":
        return read_c3d_imu(path, sensor=sensor, **options)
    if format == "apdm_csv":
        table = read_apdm_csv(path, **options)
    elif format == "apdm_h5":
        table = read_apdm_h5(path, **options)
    else:
        table = read_opensense_sto(path, **options)
    if sensor is None:
        if len(table) != 1:
            raise ValueError(f"{path}: {len(table)} sensors {list(table)}: choose one with sensor=")
        return next(iter(table.values()))
    if sensor not in table:
        raise ValueError(f"{path}: no sensor {sensor!r}; the file has {list(table)}")
    return table[sensor]
