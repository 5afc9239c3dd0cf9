"""Import IMU recordings from device files into one OpenSense orientation file (``vimocap import``).

Each file is read with the readers of :mod:`vimocap.io` (Xsens MT Manager ``.txt``, Movella DOT
``.csv``, OpenSense ``.sto`` -- every sensor column --, C3D analog IMU channels -- every device
prefix --, APDM ``.csv``/``.h5`` -- every sensor). A recording's own orientations ``q_IS_wxyz``
are used as they are; one without orientations (raw acc/gyr/mag: the Xsens walking files, C3D)
is fused with imufusion
(:func:`vimocap.io.fuse_orientations`) when ``fuse=True``, else it is an error.

Common time base: every recording keeps its own time stamps (no synchronisation: use ``vimocap
sync`` for that); the output covers the span all recordings share, ``t_k = t_start + k / rate``
with ``rate`` the lowest sensor rate unless given, and each sensor's orientation is interpolated
there by slerp (shortest path). Gaps in a recording (skipped counters, dropouts) are bridged by
that slerp like any other interval: each file with gaps is named in a warning with their count.

Convention: the quaternions are ``R_IS`` (scalar first) in each source's global frame: Xsens /
Movella orientations are ENU, fused ones NWU with a magnetometer (else the heading is arbitrary):
sensors from different sources do not share a heading.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vimocap.export._common import check_output_path
from vimocap.geometry.quaternions import resample_quaternions
from vimocap.io import (
    FORMATS,
    c3d_imu_sensors,
    detect_format,
    fuse_orientations,
    read_apdm_csv,
    read_apdm_h5,
    read_imu,
    read_opensense_sto,
)
from vimocap.io.imu_data import ImuRecording
from vimocap.io.opensense_sto import write_opensense_sto

logger = logging.getLogger(__name__)

__all__ = ["IMPORT_FORMATS", "ImportedSensor", "ImportSummary", "read_imu_files", "slerp_resample",
           "import_imu_files"]

#: ``format=`` values of :func:`import_imu_files`.
IMPORT_FORMATS = ("auto", *FORMATS)


@dataclass(frozen=True)
class ImportedSensor:
    """One sensor as read: name (the output column), source file, format, samples, rate_hz,
    t_start and duration_s (s, its own time stamps), orientation (``"file"`` or ``"fused"``)."""

    name: str
    source: str
    format: str
    samples: int
    rate_hz: float
    t_start: float
    duration_s: float
    orientation: str

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True)
class ImportSummary:
    """What :func:`import_imu_files` wrote: ``out``, the sensors, and the common time base
    (``samples``, ``rate_hz``, ``t_start``, ``duration_s``)."""

    out: str
    sensors: tuple[ImportedSensor, ...]
    samples: int
    rate_hz: float
    t_start: float
    duration_s: float

    def as_dict(self) -> dict:
        return {"out": self.out, "samples": self.samples, "rate_hz": self.rate_hz, "t_start": self.t_start,
                "duration_s": self.duration_s, "sensors": [s.as_dict() for s in self.sensors]}


def _named(path, exc: Exception) -> ValueError:
    msg = str(exc)
    return ValueError(msg if str(path) in msg else f"{path}: {msg}")


def _read_file(path: Path, fmt: str, input_rate_hz: float | None = None) -> list[tuple[str, ImuRecording]]:
    try:
        if not path.is_file():
            raise ValueError(f"{path}: IMU file not found")
        fmt = detect_format(path) if fmt == "auto" else fmt
        if input_rate_hz is not None and fmt != "xsens_txt":
            logger.warning("%s: input_rate_hz (--input-rate) applies to Xsens MT Manager files only; ignored for "
                           "this %s file, whose rate is in the file", path, fmt)
        if fmt == "opensense_sto":
            return [(fmt, r) for r in read_opensense_sto(path).values()]
        if fmt == "apdm_csv":
            return [(fmt, r) for r in read_apdm_csv(path).values()]
        if fmt == "apdm_h5":
            return [(fmt, r) for r in read_apdm_h5(path).values()]
        if fmt == "c3d":
            return [(fmt, read_imu(path, "c3d", sensor=s)) for s in c3d_imu_sensors(path)]
        if input_rate_hz is not None and fmt == "xsens_txt":
            return [(fmt, read_imu(path, fmt, rate_hz=float(input_rate_hz)))]
        return [(fmt, read_imu(path, fmt))]
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except ValueError as exc:
        raise _named(path, exc) from None


def _column_name(name: str, path: Path) -> str:
    col = re.sub(r"[\s,]+", "_", name.strip()) or path.stem
    return f"{col}_imu" if col.lower() == "time" else col


def read_imu_files(paths: Sequence[str | os.PathLike], *, format: str = "auto", fuse: bool = False,
                   gain: float = 0.5, input_rate_hz: float | None = None) -> list[tuple[ImuRecording, ImportedSensor]]:
    """Read every sensor of every file, with orientations (from the file or fused).

    format: one of :data:`IMPORT_FORMATS` for all files (``"auto"`` detects each). fuse: fuse
    orientations (imufusion, ``gain``) for recordings that have none. input_rate_hz: the sample
    rate (Hz) of Xsens MT Manager files whose header has none (ignored, with a warning, for
    others). Sensor names are made
    unique (``_2``, ``_3`` ... appended, logged). Raises ValueError naming the file for missing,
    unreadable, truncated or corrupted files, and for recordings without orientations when
    ``fuse`` is False.
    """
    if format not in IMPORT_FORMATS:
        raise ValueError(f"format: expected one of {list(IMPORT_FORMATS)}, got {format!r}")
    if not paths:
        raise ValueError("paths: expected at least one IMU file")
    out: list[tuple[ImuRecording, ImportedSensor]] = []
    used: set[str] = set()
    for raw in paths:
        path = Path(raw)
        for fmt, rec in _read_file(path, format, input_rate_hz):
            how = "file"
            if rec.q_IS_wxyz is None:
                if not fuse:
                    raise ValueError(f"{path}: sensor {rec.name!r} has no orientations (raw acc/gyr only): pass "
                                     "--fuse (fuse=True) to compute them with imufusion")
                try:
                    rec = rec.with_orientations(fuse_orientations(rec, gain=gain), fused="imufusion")
                except ValueError as exc:
                    raise _named(path, exc) from None
                how = "fused"
            name = base = _column_name(rec.name, path)
            k = 2
            while name in used:
                name, k = f"{base}_{k}", k + 1
            if name != base:
                logger.warning("%s: sensor name %r is taken; its column is %r", path, base, name)
            used.add(name)
            out.append((rec, ImportedSensor(name, str(path), fmt, rec.n_samples, rec.rate_hz, float(rec.t[0]),
                                            rec.duration, how)))
    kinds = {s.orientation for _, s in out}
    if len(kinds) > 1:
        logger.warning("orientations from files and fused ones are mixed: their global frames differ in heading")
    return out


def slerp_resample(t_src, q_src, t_new) -> np.ndarray:
    """Unit quaternions (N, 4) ``q_src`` at times ``t_src`` (N,) interpolated at ``t_new`` (M,) by
    shortest-path slerp (held at the ends); returns (M, 4), sign-continuous."""
    t_src = np.asarray(t_src, dtype=np.float64)
    q = np.array(q_src, dtype=np.float64)
    t_new = np.asarray(t_new, dtype=np.float64)
    if q.shape != (t_src.shape[0], 4):
        raise ValueError(f"q_src: expected shape ({t_src.shape[0]}, 4), got {q.shape}")
    if t_src.shape[0] == 1:
        return np.repeat(q, t_new.shape[0], axis=0)
    flip = np.cumprod(np.where(np.sum(q[1:] * q[:-1], axis=1) < 0, -1.0, 1.0))
    q[1:] *= flip[:, None]
    # held at the ends: clamp the times, then the shared slerp
    return resample_quaternions(t_src, q, np.clip(t_new, t_src[0], t_src[-1]))


def import_imu_files(paths: Sequence[str | os.PathLike], out: str | os.PathLike, *, format: str = "auto",
                     fuse: bool = False, rate_hz: float | None = None, gain: float = 0.5,
                     input_rate_hz: float | None = None) -> ImportSummary:
    """Read IMU files (:func:`read_imu_files`) and write all sensors' orientations to one OpenSense
    ``.sto`` at ``out`` on their common time base (see the module docstring); returns a summary.

    rate_hz: the output rate (default: the lowest sensor rate). input_rate_hz: see
    :func:`read_imu_files`. Raises ValueError naming the file
    for bad input, when the recordings share no time span, or when ``out``'s folder is missing.
    """
    out_path = check_output_path(out, name="out")
    recs = read_imu_files(paths, format=format, fuse=fuse, gain=gain, input_rate_hz=input_rate_hz)
    for r, s in recs:
        gaps = r.metadata.get("gaps") or []
        if gaps:
            logger.warning("%s [%s]: %d gap(s), %d sample(s) missing: slerp interpolates the orientation across "
                           "them in the output", s.source, s.name, len(gaps), sum(int(m) for _, m in gaps))
    rate = min(s.rate_hz for _, s in recs) if rate_hz is None else float(rate_hz)
    if not (np.isfinite(rate) and rate > 0):
        raise ValueError(f"rate_hz: expected a positive rate, got {rate_hz!r}")
    t0 = max(float(r.t[0]) for r, _ in recs)
    t1 = min(float(r.t[-1]) for r, _ in recs)
    if t1 < t0:
        spans = "; ".join(f"{s.source} [{s.name}]: {s.t_start:.6g}..{s.t_start + s.duration_s:.6g} s" for _, s in recs)
        raise ValueError(f"paths: the recordings share no time span ({spans}); synchronise them first")
    n = int(np.floor((t1 - t0) * rate + 1e-9)) + 1
    t = t0 + np.arange(n) / rate
    orientations = {s.name: slerp_resample(r.t, r.q_IS_wxyz, t) for r, s in recs}
    write_opensense_sto(out_path, t, orientations, data_rate_hz=rate)
    logger.info("wrote %s: %d sensors x %d samples at %.6g Hz", out_path, len(recs), n, rate)
    return ImportSummary(str(out_path), tuple(s for _, s in recs), n, rate, t0, float(t[-1] - t0))
