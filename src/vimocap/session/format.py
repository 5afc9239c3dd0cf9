"""The session folder's description: typed, validated dataclasses (no file access here).

A *session* is one capture: K camera videos (with audio), a set of body-worn IMUs on one
shared clock, the camera calibration, the subject, and the results later stages add (the time
synchronisation, the IMU calibration). It lives in a folder with a ``session.toml`` that
references every file by a path relative to the folder (see ``docs/session-format.md``);
:mod:`vimocap.session.io` reads and writes it.

Conventions: seconds, metres, radians; ``R_BS`` maps sensor to segment coordinates
(``R_WI @ R_IS = R_WB @ R_BS``, docs/design.md §3). Time offsets follow the sync convention
``t_ref = t_k + offset_k`` (+ ``drift_k * t_k``): a clock whose sample 0 happened 2 s after
the reference clock's sample 0 has offset ``+2.0``.

Every constructor validates its fields and raises ``ValueError`` naming the field, the
expected and the actual value; :mod:`vimocap.session.io` prefixes the file and the table.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from vimocap._validate import check_choice
from vimocap.geometry.rotations import is_rotation_matrix, project_to_so3
from vimocap.sensors.placement import ROLES, ImuPlacement

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "SESSION_FILE",
    "IMU_FORMATS",
    "Subject",
    "Rates",
    "CameraEntry",
    "ImuEntry",
    "ImuFiles",
    "SyncResults",
    "CalibrationResults",
    "GroundTruthFiles",
    "Session",
]

#: ``format`` value of a ``session.toml``.
FORMAT_NAME = "vimocap.session"
#: Newest ``version`` of the session format this module reads and writes.
FORMAT_VERSION = 1
#: The description file's name inside a session folder.
SESSION_FILE = "session.toml"
#: IMU data file formats an :class:`ImuEntry` may name (the readers of :mod:`vimocap.io`).
IMU_FORMATS = ("xsens_txt", "opensense_sto", "movella_dot", "c3d")

# R_BS / R_WI closer than this to a rotation are projected onto SO(3) (decimals in hand-written
# files); further off is an error.
_ROTATION_TOL = 1e-6


# ============================================================================ field checks
def _name(value, where: str) -> str:
    if not isinstance(value, str) or not value.strip() or value != value.strip():
        raise ValueError(f"{where}: expected a non-empty name without surrounding spaces, got {value!r}")
    if any(c in value for c in "\t\n\r/\\"):
        raise ValueError(f"{where}: a name may not contain tabs, newlines or slashes, got {value!r}")
    return value


def _relpath(value, where: str) -> str:
    """A file path as stored: a non-empty string, POSIX separators (relative to the session folder)."""
    if isinstance(value, os.PathLike):
        value = os.fspath(value)
    if not isinstance(value, str) or not value.strip():
        raise ValueError(f"{where}: expected a file path (string, relative to the session folder), got {value!r}")
    if "\\" in value:
        raise ValueError(f"{where}: use '/' as the path separator, got {value!r}")
    return str(PurePosixPath(value))


def _positive(value, where: str, *, optional: bool = False) -> float | None:
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{where}: expected a positive number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{where}: expected a positive finite number, got {value!r}")
    return v


def _finite(value, where: str, *, optional: bool = False) -> float | None:
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{where}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{where}: expected a finite number, got {value!r}")
    return v


def _array(value, shape: tuple[int, ...], where: str) -> np.ndarray:
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: expected numbers of shape {shape}, got {value!r}") from None
    if a.shape != shape:
        raise ValueError(f"{where}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{where}: expected finite numbers, got {a.tolist()}")
    a.setflags(write=False)
    return a


def _rotation(value, where: str) -> np.ndarray:
    R = np.array(_array(value, (3, 3), where))
    if not bool(is_rotation_matrix(R, tol=_ROTATION_TOL)):
        err = float(np.abs(R.T @ R - np.eye(3)).max())
        raise ValueError(f"{where}: expected a rotation matrix (R^T R = I, det +1 within {_ROTATION_TOL:g}), "
                         f"got max |R^T R - I| = {err:.3g}, det = {np.linalg.det(R):.6g}")
    if not bool(is_rotation_matrix(R, tol=1e-13)):
        R = project_to_so3(R)
    R.setflags(write=False)
    return R


def _plain_mapping(value, where: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ValueError(f"{where}: expected a table (mapping), got {type(value).__name__}")
    for k in value:
        if not isinstance(k, str):
            raise ValueError(f"{where}: keys must be strings, got {k!r}")
    return dict(value)


def _set(obj, name: str, value) -> None:
    object.__setattr__(obj, name, value)


# ============================================================================ tables
@dataclass(frozen=True)
class Subject:
    """The person captured.

    height: standing height, metres (None: unknown).
    model: body model file (vimocap body-model TOML, :func:`vimocap.body.load_model`), path
        relative to the session folder (None: the default humanoid).
    """

    height: float | None = None
    model: str | None = None

    def __post_init__(self) -> None:
        h = _positive(self.height, "subject.height", optional=True)
        if h is not None and not 0.3 <= h <= 3.0:
            raise ValueError(f"subject.height: expected a body height in metres in [0.3, 3.0], got {self.height!r}")
        _set(self, "height", h)
        _set(self, "model", None if self.model is None else _relpath(self.model, "subject.model"))


@dataclass(frozen=True)
class Rates:
    """Nominal rates of the session's streams (each camera's own rate is in its entry).

    imu_hz: the IMUs' sample rate, Hz. camera_fps: nominal video frame rate, frames/s.
    audio_hz: sample rate of the cameras' audio tracks, Hz. None: unknown / not applicable.
    """

    imu_hz: float | None = None
    camera_fps: float | None = None
    audio_hz: float | None = None

    def __post_init__(self) -> None:
        for f in ("imu_hz", "camera_fps", "audio_hz"):
            _set(self, f, _positive(getattr(self, f), f"rates.{f}", optional=True))


@dataclass(frozen=True)
class CameraEntry:
    """One camera: its video (with its audio track) and where its calibration is.

    name: unique camera name; also its name in the calibration file.
    video: video file (with audio), relative path.
    calibration: camera calibration file holding a camera of this name (vimocap calibration
        TOML, :func:`vimocap.vision.load_calibration`), relative path.
    fps: the video's frame rate, frames/s.
    masks: optional folder of ground-truth or precomputed person masks, one 8-bit PNG per
        decoded frame (``000000.png``, ...; 0 background, 255 person).
    keypoints: optional 2D keypoints of the person (a file or folder that
        :func:`vimocap.vision.keypoints.read_keypoints` reads: COCO-17 / MMPose JSON, MediaPipe
        JSON, an OpenPose folder), frame numbers = decoded frames, pixels of the video.

    The camera's time offset is not part of the entry: it is unknown until the cameras are
    synchronised (audio cross-correlation), and then lives in :class:`SyncResults`.
    """

    name: str
    video: str
    calibration: str
    fps: float
    masks: str | None = None
    keypoints: str | None = None

    def __post_init__(self) -> None:
        _name(self.name, "camera.name")
        where = f"camera {self.name!r}"
        _set(self, "video", _relpath(self.video, f"{where}: field 'video'"))
        _set(self, "calibration", _relpath(self.calibration, f"{where}: field 'calibration'"))
        _set(self, "fps", _positive(self.fps, f"{where}: field 'fps'"))
        _set(self, "masks", None if self.masks is None else _relpath(self.masks, f"{where}: field 'masks'"))
        _set(self, "keypoints", None if self.keypoints is None else _relpath(self.keypoints, f"{where}: field 'keypoints'"))


@dataclass(frozen=True, eq=False)
class ImuEntry:
    """One body-worn sensor.

    name: unique sensor name. segment: the body segment it is strapped to.
    data: its data file (relative path) in ``format`` (one of :data:`IMU_FORMATS`).
    role: ``"tracking"`` (used by the tracker) or ``"validation"`` (held out for evaluation).
    R_BS: (3, 3) nominal sensor-to-segment rotation (from the placement protocol), or None if
        unknown. position_B: (3,) sensor origin in the segment frame, metres, or None.
    column: for files holding several sensors (``.sto``, C3D), the sensor's column/label
        (None: the name).
    """

    name: str
    segment: str
    data: str
    role: str = "tracking"
    format: str = "xsens_txt"
    R_BS: np.ndarray | None = None
    position_B: np.ndarray | None = None
    column: str | None = None

    def __post_init__(self) -> None:
        _name(self.name, "imu.name")
        where = f"imu {self.name!r}"
        _name(self.segment, f"{where}: field 'segment'")
        _set(self, "data", _relpath(self.data, f"{where}: field 'data'"))
        check_choice(self.role, f"{where}: field 'role'", ROLES)
        check_choice(self.format, f"{where}: field 'format'", IMU_FORMATS)
        if self.R_BS is not None:
            _set(self, "R_BS", _rotation(self.R_BS, f"{where}: field 'R_BS'"))
        if self.position_B is not None:
            _set(self, "position_B", _array(self.position_B, (3,), f"{where}: field 'position_B'"))
        if self.column is not None:
            _name(self.column, f"{where}: field 'column'")

    def __eq__(self, other) -> bool:
        if not isinstance(other, ImuEntry):
            return NotImplemented
        same = lambda a, b: (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))  # noqa: E731
        return (self.name, self.segment, self.data, self.role, self.format, self.column) == \
            (other.name, other.segment, other.data, other.role, other.format, other.column) and \
            same(self.R_BS, other.R_BS) and same(self.position_B, other.position_B)

    __hash__ = None  # type: ignore[assignment]  # mutable-looking arrays: not hashable (mypy flags the idiom)

    def placement(self) -> ImuPlacement:
        """The nominal :class:`~vimocap.sensors.ImuPlacement` (ValueError if R_BS or position_B is unknown)."""
        if self.R_BS is None or self.position_B is None:
            missing = [f for f in ("R_BS", "position_B") if getattr(self, f) is None]
            raise ValueError(f"imu {self.name!r}: no nominal placement: {', '.join(missing)} unknown")
        return ImuPlacement(self.name, self.segment, self.R_BS, self.position_B, self.role)


@dataclass(frozen=True)
class ImuFiles:
    """Files holding all sensors at once (optional; the per-sensor files are in the entries).

    orientations: OpenSense ``.sto`` of every sensor's ``q_IS_wxyz`` (column ``<name>_imu``).
    raw: CSV of every sensor's accelerometer and gyroscope (``time,<name>_acc_x,...``).
    """

    orientations: str | None = None
    raw: str | None = None

    def __post_init__(self) -> None:
        for f in ("orientations", "raw"):
            v = getattr(self, f)
            _set(self, f, None if v is None else _relpath(v, f"imu.{f}"))


@dataclass(frozen=True)
class SyncResults:
    """The time synchronisation (written by the sync stage).

    reference: the camera whose clock is the session timeline (its offset is 0).
    camera_offsets: camera name -> offset ``o_k`` (s) with ``t_ref = t_k + o_k (+ d_k t_k)``,
        ``t_k`` the time on camera k's own media timeline. Every camera needs one.
    imu_offset: offset of the IMUs' shared clock, ``t_ref = t_imu + imu_offset`` (s), None if
        not synchronised yet.
    camera_drifts: optional camera name -> clock drift ``d_k`` (s/s, dimensionless).
    method: free text (e.g. ``"gcc-phat audio + clap"``). details: free-form table (residuals...).
    """

    reference: str
    camera_offsets: Mapping[str, float]
    imu_offset: float | None = None
    camera_drifts: Mapping[str, float] = field(default_factory=dict)
    method: str = ""
    details: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _name(self.reference, "sync.reference")
        offs = _plain_mapping(self.camera_offsets, "sync.camera_offsets")
        _set(self, "camera_offsets", {k: _finite(v, f"sync.camera_offsets.{k}") for k, v in offs.items()})
        if self.reference not in self.camera_offsets:
            raise ValueError(f"sync.camera_offsets: expected an offset for the reference camera "
                             f"{self.reference!r}, got {sorted(self.camera_offsets)}")
        drifts = _plain_mapping(self.camera_drifts, "sync.camera_drifts")
        _set(self, "camera_drifts", {k: _finite(v, f"sync.camera_drifts.{k}") for k, v in drifts.items()})
        _set(self, "imu_offset", _finite(self.imu_offset, "sync.imu_offset", optional=True))
        if not isinstance(self.method, str):
            raise ValueError(f"sync.method: expected a string, got {self.method!r}")
        _set(self, "details", _plain_mapping(self.details, "sync.details"))


@dataclass(frozen=True, eq=False)
class CalibrationResults:
    """Calibration results (written by the calibration stage).

    R_WI: (3, 3) rotation IMU global frame -> camera world, or None.
    R_BS: sensor name -> (3, 3) estimated sensor-to-segment rotation (overrides the entry's
        nominal ``R_BS``).
    cameras: an updated camera calibration file (relative path), or None.
    method: free text. details: free-form table (residuals in degrees, ...).
    """

    R_WI: np.ndarray | None = None
    R_BS: Mapping[str, np.ndarray] = field(default_factory=dict)
    cameras: str | None = None
    method: str = ""
    details: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.R_WI is not None:
            _set(self, "R_WI", _rotation(self.R_WI, "calibration.R_WI"))
        rbs = _plain_mapping(self.R_BS, "calibration.R_BS")
        _set(self, "R_BS", {k: _rotation(v, f"calibration.R_BS.{k}") for k, v in rbs.items()})
        _set(self, "cameras", None if self.cameras is None else _relpath(self.cameras, "calibration.cameras"))
        if not isinstance(self.method, str):
            raise ValueError(f"calibration.method: expected a string, got {self.method!r}")
        _set(self, "details", _plain_mapping(self.details, "calibration.details"))

    def __eq__(self, other) -> bool:
        if not isinstance(other, CalibrationResults):
            return NotImplemented
        same_R = (self.R_WI is None and other.R_WI is None) or (
            self.R_WI is not None and other.R_WI is not None and np.array_equal(self.R_WI, other.R_WI))
        return (same_R and self.R_BS.keys() == other.R_BS.keys()
                and all(np.array_equal(self.R_BS[k], other.R_BS[k]) for k in self.R_BS)
                and (self.cameras, self.method, dict(self.details)) == (other.cameras, other.method, dict(other.details)))

    __hash__ = None  # type: ignore[assignment]  # not hashable (mypy flags the idiom)


@dataclass(frozen=True)
class GroundTruthFiles:
    """Ground truth of a synthetic session (:mod:`vimocap.synth`): ``summary`` (TOML) and
    ``arrays`` (``.npz``), relative paths; see ``docs/session-format.md`` for their content."""

    summary: str
    arrays: str

    def __post_init__(self) -> None:
        _set(self, "summary", _relpath(self.summary, "ground_truth.summary"))
        _set(self, "arrays", _relpath(self.arrays, "ground_truth.arrays"))


# ============================================================================ the session
@dataclass(frozen=True, eq=False)
class Session:
    """A whole session (see the module docstring).

    name: free-form session name. cameras, imus: the entries (unique names).
    rates, subject, imu_files: see the classes. sync, calibration: results of later stages, or
    None. ground_truth: synthetic sessions only. metadata: free-form table (generator, seed, ...).
    folder: the folder it was loaded from (not stored in the file); paths resolve against it.
    """

    name: str
    cameras: tuple[CameraEntry, ...]
    imus: tuple[ImuEntry, ...] = ()
    rates: Rates = field(default_factory=Rates)
    subject: Subject = field(default_factory=Subject)
    imu_files: ImuFiles = field(default_factory=ImuFiles)
    sync: SyncResults | None = None
    calibration: CalibrationResults | None = None
    ground_truth: GroundTruthFiles | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)
    folder: Path | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):
            raise ValueError(f"name: expected a string, got {self.name!r}")
        cams = self._entries("cameras", CameraEntry)
        imus = self._entries("imus", ImuEntry)
        if not cams:
            raise ValueError("cameras: expected at least one camera entry, got none")
        for what, typ in (("rates", Rates), ("subject", Subject), ("imu_files", ImuFiles)):
            if not isinstance(getattr(self, what), typ):
                raise ValueError(f"{what}: expected a {typ.__name__}, got {type(getattr(self, what)).__name__}")
        for what, opt_typ in (("sync", SyncResults), ("calibration", CalibrationResults),
                              ("ground_truth", GroundTruthFiles)):
            v = getattr(self, what)
            if v is not None and not isinstance(v, opt_typ):
                raise ValueError(f"{what}: expected a {opt_typ.__name__} or None, got {type(v).__name__}")
        cam_names = [c.name for c in cams]
        imu_names = [i.name for i in imus]
        if self.sync is not None:
            unknown = sorted(set(self.sync.camera_offsets) - set(cam_names))
            if unknown:
                raise ValueError(f"sync.camera_offsets: unknown cameras {unknown}; the session has {cam_names}")
            missing = sorted(set(cam_names) - set(self.sync.camera_offsets))
            if missing:
                raise ValueError(f"sync.camera_offsets: no offset for cameras {missing}")
            unknown = sorted(set(self.sync.camera_drifts) - set(cam_names))
            if unknown:
                raise ValueError(f"sync.camera_drifts: unknown cameras {unknown}; the session has {cam_names}")
        if self.calibration is not None:
            unknown = sorted(set(self.calibration.R_BS) - set(imu_names))
            if unknown:
                raise ValueError(f"calibration.R_BS: unknown sensors {unknown}; the session has {imu_names}")
        _set(self, "metadata", _plain_mapping(self.metadata, "metadata"))
        if self.folder is not None:
            _set(self, "folder", Path(self.folder))

    def _entries(self, what: str, typ) -> tuple:
        items = getattr(self, what)
        if isinstance(items, (str, bytes, Mapping)) or not isinstance(items, Sequence):
            raise ValueError(f"{what}: expected a sequence of {typ.__name__}, got {type(items).__name__}")
        items = tuple(items)
        for i, e in enumerate(items):
            if not isinstance(e, typ):
                raise ValueError(f"{what}[{i}]: expected a {typ.__name__}, got {type(e).__name__}")
        names = [e.name for e in items]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"{what}: expected unique names, got duplicates {dup}")
        _set(self, what, items)
        return items

    def __eq__(self, other) -> bool:
        if not isinstance(other, Session):
            return NotImplemented
        return all(getattr(self, f.name) == getattr(other, f.name)
                   for f in dataclasses.fields(self) if f.name != "folder")

    __hash__ = None  # type: ignore[assignment]  # not hashable (mypy flags the idiom)

    # ------------------------------------------------------------------ lookups
    @property
    def camera_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.cameras)

    @property
    def imu_names(self) -> tuple[str, ...]:
        return tuple(i.name for i in self.imus)

    def camera(self, name: str) -> CameraEntry:
        for c in self.cameras:
            if c.name == name:
                return c
        raise ValueError(f"camera: unknown camera {name!r}; the session has {list(self.camera_names)}")

    def imu(self, name: str) -> ImuEntry:
        for i in self.imus:
            if i.name == name:
                return i
        raise ValueError(f"imu: unknown sensor {name!r}; the session has {list(self.imu_names)}")

    def imus_with_role(self, role: str) -> tuple[ImuEntry, ...]:
        """The entries with ``role`` (``"tracking"`` or ``"validation"``), in session order."""
        check_choice(role, "role", ROLES)
        return tuple(i for i in self.imus if i.role == role)

    def path(self, relative: str) -> Path:
        """A stored path resolved against the session folder (absolute paths stay as they are)."""
        p = Path(relative)
        if p.is_absolute() or self.folder is None:
            return p
        return self.folder / p

    def camera_offset(self, name: str) -> float | None:
        """Camera ``name``'s offset to the session timeline (s), None until synchronised."""
        self.camera(name)
        return None if self.sync is None else self.sync.camera_offsets[name]

    def R_BS(self, name: str) -> np.ndarray | None:
        """The best known ``R_BS`` of sensor ``name``: the calibration result, else the nominal one."""
        entry = self.imu(name)
        if self.calibration is not None and name in self.calibration.R_BS:
            return self.calibration.R_BS[name]
        return entry.R_BS

    def with_sync(self, sync: SyncResults | None) -> Session:
        return dataclasses.replace(self, sync=sync)

    def with_calibration(self, calibration: CalibrationResults | None) -> Session:
        return dataclasses.replace(self, calibration=calibration)
