"""Read, validate and write a session folder's ``session.toml`` (format: ``docs/session-format.md``).

- :func:`load_session` parses the TOML, validates every field and checks that every referenced
  file exists (and that each camera is in its calibration file); errors are ``ValueError``
  naming the file, the table and the field, e.g.
  ``.../session.toml: cameras[1] ('cam1'): field 'video': file 'videos/cam1.mp4' not found``.
- :func:`save_session` writes ``session.toml`` atomically (a temporary file beside it, then
  ``os.replace``), never a file it could not read back.
- :func:`update_section`, :func:`update_sync`, :func:`update_calibration` replace one results
  section in place, atomically, keeping everything else byte for byte in meaning.

Unknown keys are errors (they are usually typos), except inside the free-form ``metadata``
and ``details`` tables.
"""

from __future__ import annotations

import functools
import logging
import math
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from vimocap._files import write_atomic_text
from vimocap._validate import check_choice, check_int

from vimocap.session import _toml
from vimocap.session.format import (
    FORMAT_NAME,
    FORMAT_VERSION,
    SESSION_FILE,
    CalibrationResults,
    CameraEntry,
    GroundTruthFiles,
    ImuEntry,
    ImuFiles,
    Rates,
    Session,
    Subject,
    SyncResults,
)

logger = logging.getLogger(__name__)

__all__ = [
    "load_session",
    "save_session",
    "session_to_dict",
    "session_from_dict",
    "session_to_toml",
    "update_section",
    "update_sync",
    "update_calibration",
    "check_files",
    "load_cameras",
    "load_subject_model",
    "RESULT_SECTIONS",
    "update_cameras",
    "update_subject_model",
]

#: Sections that later stages replace with :func:`update_section`.
RESULT_SECTIONS = ("sync", "calibration", "metadata")

_TOP_KEYS = {"format", "version", "name", "subject", "rates", "imu", "cameras", "imus", "sync", "calibration",
             "ground_truth", "metadata"}
_CAMERA_KEYS = {"name", "video", "calibration", "fps", "masks", "keypoints"}
_IMU_KEYS = {"name", "segment", "data", "role", "format", "R_BS", "position_B", "column"}
_SUBJECT_KEYS = {"height", "model"}
_RATES_KEYS = {"imu_hz", "camera_fps", "audio_hz"}
_IMU_FILES_KEYS = {"orientations", "raw"}
_SYNC_KEYS = {"reference", "camera_offsets", "imu_offset", "camera_drifts", "method", "details"}
_CALIB_KEYS = {"R_WI", "R_BS", "cameras", "method", "details"}
_GT_KEYS = {"summary", "arrays"}

_HEADER = (
    "# vimocap session (docs/session-format.md). Paths are relative to this folder.\n"
    "# Units: seconds, metres, radians. Offsets: t_ref = t_k + offset_k. R_WI @ R_IS = R_WB @ R_BS.\n"
)


# ============================================================================ helpers
def _folder(folder) -> Path:
    try:
        p = Path(os.fspath(folder))
    except TypeError:
        raise ValueError(f"folder: expected a folder path, got {type(folder).__name__}") from None
    if p.name == SESSION_FILE and p.is_file():
        p = p.parent
    return p


def _table(doc: Mapping, key: str, where: str, allowed: set[str], *, required: bool = False) -> dict | None:
    if key not in doc:
        if required:
            raise ValueError(f"{where}: missing table [{key}]")
        return None
    t = doc[key]
    if not isinstance(t, dict):
        raise ValueError(f"{where}: field '{key}': expected a table, got {type(t).__name__} {t!r}")
    _check_keys(t, allowed, f"{where}: [{key}]")
    return t


def _check_keys(t: Mapping, allowed: set[str], where: str) -> None:
    unknown = sorted(set(t) - allowed)
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {unknown}; expected some of {sorted(allowed)}")


def _construct(cls, where: str, **kwargs):
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    except TypeError as exc:  # a required field missing
        raise ValueError(f"{where}: {exc}") from None


def _require(t: Mapping, key: str, where: str):
    if key not in t:
        raise ValueError(f"{where}: missing field '{key}'")
    return t[key]


def _entries(doc: Mapping, key: str, where: str) -> list[dict]:
    items = doc.get(key, [])
    if not isinstance(items, list) or not all(isinstance(t, dict) for t in items):
        raise ValueError(f"{where}: field '{key}': expected an array of tables ([[{key}]]), got {items!r}")
    return items


def _plain(value, where: str):
    """numpy / Path values -> TOML-writable plain data; None entries are dropped from tables."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v, f"{where}.{k}") for k, v in value.items() if v is not None}
    if isinstance(value, np.ndarray):
        return _plain(value.tolist(), where)
    if isinstance(value, (list, tuple)):
        if any(v is None for v in value):
            raise ValueError(f"{where}: TOML has no null; got None inside an array")
        return [_plain(v, where) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if math.isnan(v):
            raise ValueError(f"{where}: NaN cannot be stored; leave the entry out instead")
        return v
    if isinstance(value, os.PathLike):
        return Path(value).as_posix()
    if isinstance(value, str):
        return value
    raise ValueError(f"{where}: cannot store a {type(value).__name__} in TOML")


def _write_atomic(path: Path, text: str) -> None:
    write_atomic_text(path, text)


def _read_doc(path: Path) -> dict:
    if not path.is_file():
        raise ValueError(f"{path}: session file not found (a session folder holds a {SESSION_FILE})")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not UTF-8 text ({exc})") from None
    fmt = doc.get("format")
    if fmt != FORMAT_NAME:
        raise ValueError(f"{path}: field 'format': expected {FORMAT_NAME!r}, got {fmt!r}")
    version = doc.get("version")
    check_int(version, f"{path}: field 'version'", 1, FORMAT_VERSION)
    return doc


# ============================================================================ dict <-> Session
def session_from_dict(doc: Mapping, source: str = "<session>", folder: Path | None = None) -> Session:
    """Build a :class:`Session` from the parsed TOML (no file checks; see :func:`check_files`)."""
    where = str(source)
    if not isinstance(doc, Mapping):
        raise ValueError(f"{where}: expected a table, got {type(doc).__name__}")
    _check_keys(doc, _TOP_KEYS, where)
    name = doc.get("name", "")
    if not isinstance(name, str):
        raise ValueError(f"{where}: field 'name': expected a string, got {name!r}")

    t = _table(doc, "subject", where, _SUBJECT_KEYS) or {}
    subject = _construct(Subject, f"{where}: [subject]", **t)
    t = _table(doc, "rates", where, _RATES_KEYS) or {}
    rates = _construct(Rates, f"{where}: [rates]", **t)
    t = _table(doc, "imu", where, _IMU_FILES_KEYS) or {}
    imu_files = _construct(ImuFiles, f"{where}: [imu]", **t)

    cameras = []
    for i, t in enumerate(_entries(doc, "cameras", where)):
        w = f"{where}: cameras[{i}]" + (f" ({t['name']!r})" if isinstance(t.get("name"), str) else "")
        _check_keys(t, _CAMERA_KEYS, w)
        for k in ("name", "video", "calibration", "fps"):
            _require(t, k, w)
        cameras.append(_construct(CameraEntry, w, **t))
    imus = []
    for i, t in enumerate(_entries(doc, "imus", where)):
        w = f"{where}: imus[{i}]" + (f" ({t['name']!r})" if isinstance(t.get("name"), str) else "")
        _check_keys(t, _IMU_KEYS, w)
        for k in ("name", "segment", "data"):
            _require(t, k, w)
        imus.append(_construct(ImuEntry, w, **t))

    sync = None
    tab = _table(doc, "sync", where, _SYNC_KEYS)
    if tab is not None:
        _require(tab, "reference", f"{where}: [sync]")
        _require(tab, "camera_offsets", f"{where}: [sync]")
        sync = _construct(SyncResults, f"{where}: [sync]", **tab)
    calibration = None
    tab = _table(doc, "calibration", where, _CALIB_KEYS)
    if tab is not None:
        calibration = _construct(CalibrationResults, f"{where}: [calibration]", **tab)
    gt = None
    tab = _table(doc, "ground_truth", where, _GT_KEYS)
    if tab is not None:
        _require(tab, "summary", f"{where}: [ground_truth]")
        _require(tab, "arrays", f"{where}: [ground_truth]")
        gt = _construct(GroundTruthFiles, f"{where}: [ground_truth]", **tab)
    meta = doc.get("metadata", {})
    if not isinstance(meta, dict):
        raise ValueError(f"{where}: field 'metadata': expected a table, got {meta!r}")
    return _construct(Session, where, name=name, cameras=tuple(cameras), imus=tuple(imus), rates=rates,
                      subject=subject, imu_files=imu_files, sync=sync, calibration=calibration, ground_truth=gt,
                      metadata=meta, folder=folder)


def _sync_dict(s: SyncResults) -> dict:
    d: dict[str, Any] = {"reference": s.reference, "camera_offsets": dict(s.camera_offsets)}
    if s.imu_offset is not None:
        d["imu_offset"] = s.imu_offset
    if s.camera_drifts:
        d["camera_drifts"] = dict(s.camera_drifts)
    if s.method:
        d["method"] = s.method
    if s.details:
        d["details"] = dict(s.details)
    return d


def _calibration_dict(c: CalibrationResults) -> dict:
    d: dict[str, Any] = {}
    if c.method:
        d["method"] = c.method
    if c.R_WI is not None:
        d["R_WI"] = c.R_WI
    if c.R_BS:
        d["R_BS"] = dict(c.R_BS)
    if c.cameras is not None:
        d["cameras"] = c.cameras
    if c.details:
        d["details"] = dict(c.details)
    return d


def session_to_dict(session: Session) -> dict:
    """Plain data in the ``session.toml`` layout (None fields left out)."""
    if not isinstance(session, Session):
        raise ValueError(f"session: expected a Session, got {type(session).__name__}")
    d: dict[str, Any] = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "name": session.name}
    d["subject"] = {"height": session.subject.height, "model": session.subject.model}
    d["rates"] = {"imu_hz": session.rates.imu_hz, "camera_fps": session.rates.camera_fps,
                  "audio_hz": session.rates.audio_hz}
    d["imu"] = {"orientations": session.imu_files.orientations, "raw": session.imu_files.raw}
    d["cameras"] = [{"name": c.name, "video": c.video, "calibration": c.calibration, "fps": c.fps, "masks": c.masks,
                     "keypoints": c.keypoints} for c in session.cameras]
    d["imus"] = [{"name": i.name, "segment": i.segment, "role": i.role, "data": i.data, "format": i.format,
                  "column": i.column, "R_BS": i.R_BS, "position_B": i.position_B} for i in session.imus]
    if session.sync is not None:
        d["sync"] = _sync_dict(session.sync)
    if session.calibration is not None:
        d["calibration"] = _calibration_dict(session.calibration)
    if session.ground_truth is not None:
        d["ground_truth"] = {"summary": session.ground_truth.summary, "arrays": session.ground_truth.arrays}
    if session.metadata:
        d["metadata"] = dict(session.metadata)
    d = _plain(d, "session")
    for k in ("subject", "rates", "imu"):
        if not d[k]:
            del d[k]
    if not d["imus"]:
        del d["imus"]
    return d


def session_to_toml(session: Session) -> str:
    """The ``session.toml`` text of a session (checked to parse back to an equal session)."""
    d = session_to_dict(session)
    text = _HEADER + _toml.dumps(d)
    back = tomllib.loads(text)
    if back != d:
        raise ValueError("session: the written TOML does not read back to the same values (a value TOML cannot hold?)")
    session_from_dict(back, "<written session>")
    return text


# ============================================================================ files
def _exists(session: Session, rel: str, where: str, *, folder: bool = False) -> Path:
    p = session.path(rel)
    ok = p.is_dir() if folder else p.is_file()
    if not ok:
        kind = "folder" if folder else "file"
        if p.exists():
            raise ValueError(f"{where}: {rel!r} is not a {kind} ({p})")
        raise ValueError(f"{where}: {kind} {rel!r} not found ({p})")
    return p


def check_files(session: Session, source: str = "", *, check_calibration: bool = True) -> None:
    """Check that every file the session references exists (ValueError naming the first
    missing one, its table and field), that every IMU's segment is a segment of the subject's
    model (the default humanoid if none is named) and, with ``check_calibration``, that each
    camera's calibration file reads and holds a camera of that name."""
    where = source or (str(session.folder / SESSION_FILE) if session.folder is not None else "<session>")
    if session.subject.model is not None:
        _exists(session, session.subject.model, f"{where}: [subject] field 'model'")
    for f in ("orientations", "raw"):
        v = getattr(session.imu_files, f)
        if v is not None:
            _exists(session, v, f"{where}: [imu] field '{f}'")
    _check_imu_files(session, where)
    for i, c in enumerate(session.cameras):
        w = f"{where}: cameras[{i}] ({c.name!r})"
        _exists(session, c.video, f"{w}: field 'video'")
        _exists(session, c.calibration, f"{w}: field 'calibration'")
        if c.masks is not None:
            _exists(session, c.masks, f"{w}: field 'masks'", folder=True)
        if c.keypoints is not None:
            _exists(session, c.keypoints, f"{w}: field 'keypoints'", folder=session.path(c.keypoints).is_dir())
    for i, e in enumerate(session.imus):
        _exists(session, e.data, f"{where}: imus[{i}] ({e.name!r}): field 'data'")
    if session.calibration is not None and session.calibration.cameras is not None:
        _exists(session, session.calibration.cameras, f"{where}: [calibration] field 'cameras'")
    if session.ground_truth is not None:
        _exists(session, session.ground_truth.summary, f"{where}: [ground_truth] field 'summary'")
        _exists(session, session.ground_truth.arrays, f"{where}: [ground_truth] field 'arrays'")
    if check_calibration:
        _calibrated_cameras(session, where)
    if session.imus:
        model = load_subject_model(session)
        for i, e in enumerate(session.imus):
            if e.segment not in model.segment_names:
                src = f"model {session.subject.model!r}" if session.subject.model else "the default humanoid"
                raise ValueError(f"{where}: imus[{i}] ({e.name!r}): field 'segment': {e.segment!r} is not a segment of "
                                 f"{src} (segments: {', '.join(model.segment_names)})")


@functools.lru_cache(maxsize=16)
def _imu_file_columns(path: str, kind: str, mtime_ns: int, size: int) -> tuple[str, ...]:
    """The sensor columns of an ``[imu]`` file that parses (ValueError naming the file, line and
    column where not): the ``.sto``'s sensors (:func:`vimocap.io.read_opensense_sto`), or the raw
    CSV's header after ``time``, its rows numbers and its times increasing. Cached by the file's
    size and modification time: sessions are loaded by every stage."""
    if kind == "orientations":
        from vimocap.io.opensense_sto import read_opensense_sto

        return tuple(read_opensense_sto(path))
    from vimocap.io._text import read_lines

    lines = [ln for ln in read_lines(path) if ln.strip()]
    if not lines:
        raise ValueError(f"{path}: empty; expected a header 'time,<sensor>_acc_x,...' and rows")
    header = [h.strip() for h in lines[0].split(",")]
    if header[0] != "time":
        raise ValueError(f"{path}: line 1: expected the first column 'time', got {header[0]!r}")
    try:  # the fast path; the loop below names the first bad line
        rows = np.loadtxt(lines[1:], delimiter=",", ndmin=2)
        if rows.shape[1] == len(header) and np.all(np.isfinite(rows)) and np.all(np.diff(rows[:, 0]) > 0):
            return tuple(header[1:])
    except ValueError:
        pass
    t_prev = -np.inf
    for i, line in enumerate(lines[1:], start=2):
        fields = line.split(",")
        if len(fields) != len(header):
            raise ValueError(f"{path}: line {i}: expected {len(header)} fields, got {len(fields)}")
        try:
            row = [float(x) for x in fields]
        except ValueError:
            raise ValueError(f"{path}: line {i}: a field is not a number ({line[:60]!r})") from None
        if not all(np.isfinite(row)) or not row[0] > t_prev:
            raise ValueError(f"{path}: line {i}: expected finite numbers and a time after the last row's, got "
                             f"time {row[0]!r} after {t_prev!r}")
        t_prev = row[0]
    return tuple(header[1:])


def _check_imu_files(session: Session, where: str) -> None:
    """The ``[imu]`` files parse and hold every sensor of the session: ``orientations`` a column
    ``<name>_imu`` (or ``<name>``), ``raw`` the six columns ``<name>_acc_x..z``, ``<name>_gyr_x..z``.
    ValueError naming the field, the file and what is wrong (they are never read silently wrong)."""
    for kind in ("orientations", "raw"):
        rel = getattr(session.imu_files, kind)
        if rel is None:
            continue
        p = session.path(rel)
        st = p.stat()
        try:
            cols = set(_imu_file_columns(str(p), kind, st.st_mtime_ns, st.st_size))
        except ValueError as exc:
            raise ValueError(f"{where}: [imu] field '{kind}': {exc}") from None
        if kind == "orientations":
            missing = [n for n in session.imu_names if f"{n}_imu" not in cols and n not in cols]
        else:
            missing = [n for n in session.imu_names
                       if not all(f"{n}_{q}_{a}" in cols for q in ("acc", "gyr") for a in "xyz")]
        if missing:
            raise ValueError(f"{where}: [imu] field '{kind}': {rel!r} has no "
                             f"{'orientation column' if kind == 'orientations' else 'acc/gyr columns'} for sensors "
                             f"{missing} (it has {sorted(cols)[:12]})")


def _calibrated_cameras(session: Session, where: str) -> dict[str, Any]:
    # any calibration format vimocap reads (vimocap TOML, Pose2Sim TOML, Qualisys .qca.txt, OpenCV)
    from vimocap.vision.calib_io import read_calibration

    by_file: dict[str, dict] = {}
    out = {}
    for i, c in enumerate(session.cameras):
        if c.calibration not in by_file:
            by_file[c.calibration] = {cam.name: cam for cam in read_calibration(session.path(c.calibration))}
        cams = by_file[c.calibration]
        if c.name not in cams:
            raise ValueError(f"{where}: cameras[{i}] ({c.name!r}): field 'calibration': {c.calibration!r} has no "
                             f"camera named {c.name!r} (it has {sorted(cams)})")
        out[c.name] = cams[c.name]
    return out


def load_cameras(session: Session) -> list:
    """The calibrated :class:`~vimocap.vision.Camera` of every entry, in session order (the
    ``[calibration]`` section's ``cameras`` file, when present, replaces the entries' files)."""
    if session.calibration is not None and session.calibration.cameras is not None:
        from vimocap.vision.calib_io import load_calibration

        path = session.path(session.calibration.cameras)
        cams = {c.name: c for c in load_calibration(path)}
        missing = [n for n in session.camera_names if n not in cams]
        if missing:
            raise ValueError(f"{path}: [calibration] cameras file has no camera(s) {missing}")
        return [cams[n] for n in session.camera_names]
    cams = _calibrated_cameras(session, str(session.path(SESSION_FILE)))
    return [cams[n] for n in session.camera_names]


def load_subject_model(session: Session):
    """The subject's :class:`~vimocap.body.BodyModel`: the named model file, else the default humanoid
    scaled to ``[subject] height`` (where given)."""
    from vimocap.body import default_humanoid, load_model, scale_to_height

    if session.subject.model is None:
        model = default_humanoid()
        return model if session.subject.height is None else scale_to_height(model, session.subject.height)
    return load_model(session.path(session.subject.model))


# ============================================================================ public I/O
def load_session(folder, *, check_calibration: bool = True) -> Session:
    """Read and validate ``<folder>/session.toml`` (``folder`` may also be the file itself).

    Checks the format, every field (types, shapes, rotations, units), unique names, that the
    results sections refer to known cameras/sensors, that every referenced file exists and that
    the IMUs' segments are in the subject's model; with ``check_calibration`` also that each
    camera is in its calibration file.
    Raises ValueError naming the file, table and field.
    """
    root = _folder(folder)
    path = root / SESSION_FILE
    if not root.is_dir():
        raise ValueError(f"folder: session folder {str(root)!r} not found")
    doc = _read_doc(path)
    session = session_from_dict(doc, str(path), folder=root)
    check_files(session, str(path), check_calibration=check_calibration)
    logger.debug("loaded session %s: %d cameras, %d IMUs", path, len(session.cameras), len(session.imus))
    return session


def save_session(session: Session, folder=None) -> Path:
    """Write ``session.toml`` into ``folder`` (default: ``session.folder``) atomically; returns
    its path. The folder must exist; the files it references are not checked (write them
    first and call :func:`load_session` to validate the whole folder)."""
    if not isinstance(session, Session):
        raise ValueError(f"session: expected a Session, got {type(session).__name__}")
    if folder is None:
        if session.folder is None:
            raise ValueError("folder: the session has no folder; pass one")
        folder = session.folder
    root = _folder(folder)
    if not root.is_dir():
        raise ValueError(f"folder: {str(root)!r} does not exist (create it and write the data files first)")
    path = root / SESSION_FILE
    _write_atomic(path, session_to_toml(session))
    logger.info("wrote %s", path)
    return path


def update_section(folder, section: str, table: Mapping[str, Any] | None) -> Session:
    """Replace (or with ``table=None`` remove) one results section of ``<folder>/session.toml``
    atomically and return the updated, validated session.

    section: one of :data:`RESULT_SECTIONS`. Everything else in the file is kept. The new
    content is validated (field types, known cameras/sensors, files) before the file is
    replaced; on error the file is left as it was.
    """
    check_choice(section, "section", RESULT_SECTIONS)
    root = _folder(folder)
    path = root / SESSION_FILE
    doc = _read_doc(path)
    if table is None:
        doc.pop(section, None)
    else:
        if not isinstance(table, Mapping):
            raise ValueError(f"table: expected a mapping for [{section}], got {type(table).__name__}")
        doc[section] = _plain(dict(table), section)
    session = session_from_dict(doc, f"{path} (updated [{section}])", folder=root)
    check_files(session, f"{path} (updated [{section}])", check_calibration=False)
    _write_atomic(path, session_to_toml(session))
    logger.info("updated [%s] of %s", section, path)
    return session


def update_subject_model(folder, model: str | None) -> Session:
    """Name ``model`` (a body-model TOML, path relative to the session folder; None: none) in the
    ``[subject]`` table of ``<folder>/session.toml``, atomically, keeping the height and
    everything else; returns the updated, validated session (the file must exist and load as a
    model whose segments hold the IMUs). On error the file is left as it was."""
    root = _folder(folder)
    path = root / SESSION_FILE
    doc = _read_doc(path)
    subject = dict(doc.get("subject", {}) or {})
    if model is None:
        subject.pop("model", None)
    else:
        if not isinstance(model, str) or not model:
            raise ValueError(f"model: expected a path relative to the session folder, got {model!r}")
        subject["model"] = model
    doc["subject"] = subject
    session = session_from_dict(doc, f"{path} (updated [subject])", folder=root)
    check_files(session, f"{path} (updated [subject])", check_calibration=False)
    _write_atomic(path, session_to_toml(session))
    logger.info("updated [subject] of %s: model %s", path, model)
    return session


def update_cameras(folder, fields: Mapping[str, Mapping[str, Any]], metadata: Mapping[str, Any] | None = None) -> Session:
    """Set fields of camera entries (e.g. ``{"cam01": {"masks": "masks/cam01", "keypoints": ...}}``)
    and merge ``metadata`` into ``[metadata]`` (one level deep: a table merges into the table of the
    same key), atomically; returns the updated, validated session (on error the file is kept)."""
    root = _folder(folder)
    path = root / SESSION_FILE
    doc = _read_doc(path)
    cams = {c.get("name"): c for c in doc.get("cameras", []) if isinstance(c, dict)}
    for name, values in fields.items():
        if name not in cams:
            raise ValueError(f"{path}: no camera named {name!r} (it has {sorted(map(str, cams))})")
        for key, value in values.items():
            if value is None:
                cams[name].pop(key, None)
            else:
                cams[name][key] = _plain(value, f"cameras ({name!r}).{key}")
    if metadata:
        meta = dict(doc.get("metadata", {}))
        for key, value in _plain(dict(metadata), "metadata").items():
            if isinstance(value, dict) and isinstance(meta.get(key), dict):
                meta[key] = {**meta[key], **value}
            else:
                meta[key] = value
        doc["metadata"] = meta
    session = session_from_dict(doc, f"{path} (updated cameras)", folder=root)
    check_files(session, f"{path} (updated cameras)", check_calibration=False)
    _write_atomic(path, session_to_toml(session))
    logger.info("updated the camera entries %s of %s", sorted(fields), path)
    return session


def update_sync(folder, sync: SyncResults | None) -> Session:
    """Write the ``[sync]`` section (see :class:`SyncResults`) atomically."""
    if sync is not None and not isinstance(sync, SyncResults):
        raise ValueError(f"sync: expected a SyncResults or None, got {type(sync).__name__}")
    return update_section(folder, "sync", None if sync is None else _sync_dict(sync))


def update_calibration(folder, calibration: CalibrationResults | None) -> Session:
    """Write the ``[calibration]`` section (see :class:`CalibrationResults`) atomically."""
    if calibration is not None and not isinstance(calibration, CalibrationResults):
        raise ValueError(f"calibration: expected a CalibrationResults or None, got {type(calibration).__name__}")
    return update_section(folder, "calibration", None if calibration is None else _calibration_dict(calibration))
