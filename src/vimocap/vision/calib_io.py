"""Camera calibration files: read and write them as lists of :class:`~vimocap.vision.camera.Camera`.

Formats (see ``docs/calibration.md``):

- **vimocap TOML** (:func:`save_calibration`, :func:`load_calibration`): the project's own format,
  ``format = "vimocap.calibration"``, ``version = 1``, an optional ``[metadata]`` table and one
  ``[[cameras]]`` table per camera with ``name``, ``width``, ``height``, ``K`` (3x3), ``dist``,
  ``R_CW`` (3x3), ``t_CW`` (3, metres) and optionally ``fps``. Floats are written exactly (repr), so
  a save/load round trip is lossless.
- **Pose2Sim** ``Calib.toml`` (:func:`read_pose2sim_toml`, :func:`write_pose2sim_toml`): one table
  per camera with ``name``, ``size = [w, h]``, ``matrix``, ``distortions``, ``rotation`` (Rodrigues
  vector of ``R_CW``), ``translation`` (``t_CW``, metres), ``fisheye``; plus ``[metadata]``.
- **OpenCV FileStorage** YAML/XML/JSON (:func:`read_opencv_calibration`,
  :func:`write_opencv_calibration`), written and read through ``cv2.FileStorage``; the format follows
  the file extension. Layout: ``camera_count`` and maps ``camera_0``, ``camera_1``, ... with ``name``,
  ``image_width``, ``image_height``, ``camera_matrix``, ``distortion_coefficients``, ``R_CW``,
  ``t_CW`` and optionally ``fps``. A single-camera file as written by OpenCV's calibration sample
  (top-level ``camera_matrix``, ``distortion_coefficients``, ``image_width``, ``image_height``) is
  read too, as one camera at the world origin.
- **Qualisys** ``.qca.txt`` (:func:`read_qualisys_qca`, read only): XML, camera pose given in the
  world (position in mm), intrinsics in sub-pixel units. Converted to the OpenCV world-to-camera
  convention here, by :func:`qualisys_pose_to_opencv` and :func:`qualisys_intrinsics_to_opencv`.

Every writer writes a temporary file in the target folder and renames it over the target, so a
crash never leaves a half-written calibration. Every reader raises ``ValueError`` naming the file
and the field for a malformed file.

Convention: all formats here use ``x_C = R_CW @ x_W + t_CW`` with C the OpenCV camera frame
(x right, y down, z forward) and lengths in metres, except Qualisys (converted on reading).
"""

from __future__ import annotations

import logging
import math
import os
import tempfile
import tomllib
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import tomli_w

from vimocap._validate import check_int
from vimocap.vision.camera import Camera, intrinsic_matrix

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "QUALISYS_SUBPIXELS",
    "save_calibration",
    "load_calibration",
    "load_calibration_metadata",
    "read_calibration",
    "read_pose2sim_toml",
    "write_pose2sim_toml",
    "read_opencv_calibration",
    "write_opencv_calibration",
    "read_qualisys_qca",
    "qualisys_pose_to_opencv",
    "opencv_pose_to_qualisys",
    "qualisys_intrinsics_to_opencv",
]

log = logging.getLogger(__name__)

#: ``format`` value of a vimocap calibration TOML.
FORMAT_NAME = "vimocap.calibration"
#: Newest version of the vimocap calibration TOML this module reads and writes.
FORMAT_VERSION = 1
#: Qualisys stores image coordinates in sub-pixels: 64 per pixel (``sensorMaxU = 64 * (width - 1)``).
QUALISYS_SUBPIXELS = 64

_HEADER = (
    "# vimocap camera calibration.\n"
    "# x_C = R_CW @ x_W + t_CW (metres); C is OpenCV (x right, y down, z forward); W is right-handed, Z up.\n"
    "# K in pixels (top-left pixel centre at (0, 0)); dist = (k1, k2, p1, p2, k3[, k4, k5, k6]).\n"
)
# Qualisys camera frame -> OpenCV camera frame: Qualisys cameras look along their -z with y up.
_R_CQ = np.diag([1.0, -1.0, -1.0])


# ============================================================================ small helpers
def _where(path: Path, *parts: str) -> str:
    return f"{path}: " + " ".join(p for p in parts if p)


def _as_path(path) -> Path:
    try:
        return Path(os.fspath(path))
    except TypeError:
        raise ValueError(f"path: expected a file path, got {type(path).__name__}") from None


def _atomic_write(path: Path, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path`` (same extension), then rename it to ``path``."""
    path = _as_path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"{path}: cannot write: folder {parent} does not exist")
    # The extension is kept: cv2.FileStorage picks YAML/XML/JSON from it.
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".tmp" + "".join(path.suffixes[-1:]), dir=parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        # mkstemp makes the file private (0600); give it the mode a plain open() would have.
        os.chmod(tmp, path.stat().st_mode & 0o777 if path.exists() else 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _float(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{where}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{where}: expected a finite number, got {value!r}")
    return v


def _array(value, shape: tuple[int, ...] | None, where: str, *, lengths: tuple[int, ...] | None = None) -> np.ndarray:
    """Nested lists of numbers -> float array of the given shape (or 1-D with one of ``lengths``)."""
    def bad() -> ValueError:
        want = "x".join(map(str, shape)) + " array" if shape else f"list of {' or '.join(map(str, lengths or ()))} numbers"
        return ValueError(f"{where}: expected a {want}, got {value!r}")

    def flat(v):
        if isinstance(v, (list, tuple)):
            return [flat(x) for x in v]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise bad()
        return float(v)

    try:
        arr = np.array(flat(value), dtype=np.float64)
    except ValueError:  # ragged nesting
        raise bad() from None
    if shape is not None and arr.shape != shape:
        raise bad()
    if lengths is not None and (arr.ndim != 1 or arr.size not in lengths):
        raise bad()
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{where}: expected finite numbers, got {value!r}")
    return arr


def _get(table: Mapping[str, Any], key: str, where: str):
    if key not in table:
        raise ValueError(f"{where} field '{key}': missing")
    return table[key]


def _camera(where: str, **kwargs) -> Camera:
    """Build a Camera, prefixing its validation errors (which name the field) with the file and camera."""
    try:
        return Camera(**kwargs)
    except ValueError as exc:
        raise ValueError(f"{where} field {exc}") from None


def _check_cameras(cameras: Iterable[Camera], what: str) -> list[Camera]:
    cams = list(cameras)
    if not cams:
        raise ValueError(f"{what}: expected at least one camera, got none")
    for i, c in enumerate(cams):
        if not isinstance(c, Camera):
            raise ValueError(f"{what}: cameras[{i}] expected a Camera, got {type(c).__name__}")
    names = [c.name for c in cams]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"{what}: camera names must be unique, repeated: {dup}")
    return cams


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None


def _unique_names(path: Path, cams: list[Camera]) -> list[Camera]:
    names = [c.name for c in cams]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"{path}: field 'name': camera names must be unique, repeated: {dup}")
    if not cams:
        raise ValueError(f"{path}: no cameras found")
    return cams


# ============================================================================ vimocap TOML
def _toml_floats(values) -> str:
    # repr() round-trips a float exactly; TOML needs a decimal point or exponent, which repr gives.
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


def _toml_matrix(M: np.ndarray) -> str:
    return "[\n" + "".join(f"    {_toml_floats(row)},\n" for row in M) + "]"


def _camera_to_toml(c: Camera) -> str:
    """One ``[[cameras]]`` table, matrices one row per line (tomli_w would put every number on its own line)."""
    lines = [
        "[[cameras]]",
        tomli_w.dumps({"name": c.name}).strip(),
        f"width = {c.width}",
        f"height = {c.height}",
    ]
    if c.fps is not None:
        lines.append(f"fps = {float(c.fps)!r}")
    lines += [
        f"K = {_toml_matrix(c.K)}",
        f"dist = {_toml_floats(c.dist)}",
        f"R_CW = {_toml_matrix(c.R_CW)}",
        f"t_CW = {_toml_floats(c.t_CW)}",
    ]
    return "\n".join(lines) + "\n"


def _plain(value, where: str):
    """Metadata -> TOML-able plain Python values (numpy scalars/arrays converted; None rejected)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): _plain(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if value is None:
        raise ValueError(f"{where}: TOML has no null; leave the entry out instead of None")
    if isinstance(value, Path):
        return str(value)
    return value


def save_calibration(path, cameras: Sequence[Camera], *, metadata: Mapping[str, Any] | None = None) -> Path:
    """Write ``cameras`` to ``path`` in vimocap's calibration TOML (atomically). Returns the path.

    ``metadata``: optional free-form table (e.g. source, RMS per camera), stored as ``[metadata]``.
    """
    path = _as_path(path)
    cams = _check_cameras(cameras, "save_calibration")
    parts = [_HEADER + tomli_w.dumps({"format": FORMAT_NAME, "version": FORMAT_VERSION})]
    if metadata:
        parts.append(tomli_w.dumps({"metadata": _plain(dict(metadata), "metadata")}))
    parts += [_camera_to_toml(c) for c in cams]
    text = "\n".join(parts)
    tomllib.loads(text)  # never write a file we could not read back

    def write(tmp: Path) -> None:
        tmp.write_text(text, encoding="utf-8")

    return _atomic_write(path, write)


def _load_vimocap_doc(path: Path) -> dict:
    doc = _read_toml(path)
    fmt = doc.get("format")
    if fmt != FORMAT_NAME:
        hint = " (a Pose2Sim Calib.toml? use read_pose2sim_toml or read_calibration)" if fmt is None else ""
        raise ValueError(f"{path}: field 'format': expected {FORMAT_NAME!r}, got {fmt!r}{hint}")
    version = doc.get("version")
    check_int(version, f"{path}: field 'version'", 1, FORMAT_VERSION)
    return doc


def load_calibration(path) -> list[Camera]:
    """Read a vimocap calibration TOML written by :func:`save_calibration` -> cameras in file order."""
    path = _as_path(path)
    doc = _load_vimocap_doc(path)
    tables = doc.get("cameras")
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        raise ValueError(f"{path}: field 'cameras': expected a non-empty array of tables ([[cameras]]), got {tables!r}")
    cams = []
    for i, t in enumerate(tables):
        where = _where(path, f"cameras[{i}]")
        name = _get(t, "name", where)
        if not isinstance(name, str):
            raise ValueError(f"{where} field 'name': expected a string, got {name!r}")
        where = _where(path, f"cameras[{i}] ({name!r})")
        size = {}
        for key in ("width", "height"):
            v = _get(t, key, where)
            check_int(v, f"{where} field '{key}' (pixels)")
            size[key] = v
        fps = t.get("fps")
        cams.append(_camera(
            where,
            name=name,
            width=size["width"],
            height=size["height"],
            K=_array(_get(t, "K", where), (3, 3), f"{where} field 'K'"),
            dist=_array(_get(t, "dist", where), None, f"{where} field 'dist'", lengths=(4, 5, 8)),
            R_CW=_array(_get(t, "R_CW", where), (3, 3), f"{where} field 'R_CW'"),
            t_CW=_array(_get(t, "t_CW", where), (3,), f"{where} field 't_CW'"),
            fps=None if fps is None else _float(fps, f"{where} field 'fps'"),
        ))
    return _unique_names(path, cams)


def load_calibration_metadata(path) -> dict[str, Any]:
    """The ``[metadata]`` table of a vimocap calibration TOML (empty dict if it has none)."""
    path = _as_path(path)
    meta = _load_vimocap_doc(path).get("metadata", {})
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: field 'metadata': expected a table, got {meta!r}")
    return meta


# ============================================================================ Pose2Sim TOML
def read_pose2sim_toml(path, *, fps: float | None = None) -> list[Camera]:
    """Read a Pose2Sim ``Calib.toml`` -> cameras in file order (``fps`` is not in the file: pass it).

    ``rotation`` is the Rodrigues vector of ``R_CW`` and ``translation`` is ``t_CW`` in metres (OpenCV's
    rvec/tvec). Fisheye cameras are rejected (a different lens model).
    """
    path = _as_path(path)
    doc = _read_toml(path)
    cams = []
    for key, t in doc.items():
        if key == "metadata" or not isinstance(t, dict):
            continue
        where = _where(path, f"[{key}]")
        name = t.get("name", key)
        if not isinstance(name, str):
            raise ValueError(f"{where} field 'name': expected a string, got {name!r}")
        if t.get("fisheye", False) not in (False, 0):
            raise ValueError(f"{where} field 'fisheye': fisheye cameras are not supported (OpenCV pinhole model only), "
                             f"got {t.get('fisheye')!r}")
        size = _array(_get(t, "size", where), (2,), f"{where} field 'size'")
        if not all(float(s).is_integer() and s > 0 for s in size):
            raise ValueError(f"{where} field 'size': expected positive whole numbers of pixels [w, h], got {t['size']!r}")
        rvec = _array(_get(t, "rotation", where), (3,), f"{where} field 'rotation'")
        cams.append(_camera(
            where,
            name=name,
            width=int(size[0]),
            height=int(size[1]),
            K=_array(_get(t, "matrix", where), (3, 3), f"{where} field 'matrix'"),
            dist=_array(_get(t, "distortions", where), None, f"{where} field 'distortions'", lengths=(4, 5, 8)),
            R_CW=cv2.Rodrigues(rvec)[0],
            t_CW=_array(_get(t, "translation", where), (3,), f"{where} field 'translation'"),
            fps=fps,
        ))
    return _unique_names(path, cams)


def write_pose2sim_toml(path, cameras: Sequence[Camera], *, error: float = 0.0) -> Path:
    """Write ``cameras`` as a Pose2Sim ``Calib.toml`` (atomically); ``error`` goes to ``[metadata]``.

    Distortion is written with 4 coefficients (k1, k2, p1, p2) as Pose2Sim does, or with all of them
    if ``k3`` or the rational terms are non-zero (Pose2Sim passes them to OpenCV, which accepts 5 or 8).
    Camera names become the table names; ``fps`` is not part of the format and is dropped.
    """
    path = _as_path(path)
    cams = _check_cameras(cameras, "write_pose2sim_toml")
    if any(c.name == "metadata" for c in cams):
        raise ValueError("write_pose2sim_toml: a camera may not be named 'metadata' (Pose2Sim's reserved table)")
    doc: dict[str, Any] = {}
    for c in cams:
        d = c.dist.tolist()
        while len(d) > 4 and d[-1] == 0.0:
            d.pop()
        if len(d) in (6, 7):
            d += [0.0] * (8 - len(d))
        doc[c.name] = {
            "name": c.name,
            "size": [float(c.width), float(c.height)],
            "matrix": c.K.tolist(),
            "distortions": d,
            "rotation": c.rvec.tolist(),
            "translation": c.t_CW.tolist(),
            "fisheye": False,
        }
    doc["metadata"] = {"adjusted": False, "error": float(error)}
    text = tomli_w.dumps(doc)
    return _atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


# ============================================================================ OpenCV FileStorage
def write_opencv_calibration(path, cameras: Sequence[Camera]) -> Path:
    """Write ``cameras`` with ``cv2.FileStorage`` (YAML ``.yml``/``.yaml``, XML ``.xml`` or ``.json``), atomically."""
    path = _as_path(path)
    cams = _check_cameras(cameras, "write_opencv_calibration")
    if path.suffix.lower() not in (".yml", ".yaml", ".xml", ".json"):
        raise ValueError(f"{path}: expected extension .yml, .yaml, .xml or .json (cv2.FileStorage chooses the format "
                         f"from it), got {path.suffix!r}")

    def write(tmp: Path) -> None:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        if not fs.isOpened():
            raise ValueError(f"{path}: cv2.FileStorage could not open {tmp} for writing")
        try:
            fs.write("camera_count", len(cams))
            for i, c in enumerate(cams):
                fs.startWriteStruct(f"camera_{i}", cv2.FileNode_MAP)
                fs.write("name", c.name)
                fs.write("image_width", c.width)
                fs.write("image_height", c.height)
                fs.write("camera_matrix", np.ascontiguousarray(c.K))
                fs.write("distortion_coefficients", np.ascontiguousarray(c.dist.reshape(1, -1)))
                fs.write("R_CW", np.ascontiguousarray(c.R_CW))
                fs.write("t_CW", np.ascontiguousarray(c.t_CW.reshape(3, 1)))
                if c.fps is not None:
                    fs.write("fps", float(c.fps))
                fs.endWriteStruct()
        finally:
            fs.release()

    return _atomic_write(path, write)


def _fs_node(parent, key: str, where: str, *, required: bool = True):
    node = parent.getNode(key)
    if node is None or node.empty() or node.isNone():
        if required:
            raise ValueError(f"{where} field '{key}': missing")
        return None
    return node


def _fs_mat(parent, key: str, where: str, shape: tuple[int, ...] | None = None, lengths=None, required=True):
    node = _fs_node(parent, key, where, required=required)
    if node is None:
        return None
    m = node.mat()
    if m is None:
        raise ValueError(f"{where} field '{key}': expected an OpenCV matrix (!!opencv-matrix), got a {node.type()} node")
    m = np.asarray(m, dtype=np.float64)
    if shape is not None:
        if m.size != int(np.prod(shape)):
            raise ValueError(f"{where} field '{key}': expected a {'x'.join(map(str, shape))} matrix, got {m.shape}")
        m = m.reshape(shape)
    if lengths is not None:
        m = m.reshape(-1)
        if m.size not in lengths:
            raise ValueError(f"{where} field '{key}': expected {' or '.join(map(str, lengths))} values, got {m.size}")
    if not np.all(np.isfinite(m)):
        raise ValueError(f"{where} field '{key}': expected finite numbers")
    return m


def _fs_int(parent, key: str, where: str) -> int:
    node = _fs_node(parent, key, where)
    if not (node.isInt() or node.isReal()):
        raise ValueError(f"{where} field '{key}': expected a number, got a node of type {node.type()}")
    v = node.real()
    if not float(v).is_integer():
        raise ValueError(f"{where} field '{key}': expected an integer, got {v!r}")
    return int(v)


def read_opencv_calibration(path, *, fps: float | None = None) -> list[Camera]:
    """Read an OpenCV FileStorage calibration (YAML/XML/JSON) -> cameras.

    Reads the layout of :func:`write_opencv_calibration`, or a single-camera file of OpenCV's
    calibration sample (``camera_matrix``, ``distortion_coefficients``, ``image_width``,
    ``image_height``), which gives one camera named after the file at the world origin. ``fps``
    applies where the file has none.
    """
    path = _as_path(path)
    if not path.is_file():
        raise ValueError(f"{path}: cannot read: no such file")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:
        # A parse error surfaces as cv2.error, or as SystemError wrapping it from the constructor.
        cause = exc.__cause__ or exc.__context__ or exc
        detail = str(cause).strip().splitlines()[-1] if str(cause).strip() else type(cause).__name__
        raise ValueError(f"{path}: not a readable OpenCV FileStorage file: {detail}") from None
    if not fs.isOpened():
        raise ValueError(f"{path}: not a readable OpenCV FileStorage file")
    try:
        root = fs.root()
        cams = []
        count_node = _fs_node(root, "camera_count", str(path), required=False)
        if count_node is None:
            if _fs_node(root, "camera_matrix", str(path), required=False) is None:
                raise ValueError(f"{path}: field 'camera_count': missing (and no top-level 'camera_matrix' either)")
            where = f"{path}:"
            cams.append(_camera(
                where,
                name=path.name.split(".")[0],
                width=_fs_int(root, "image_width", where),
                height=_fs_int(root, "image_height", where),
                K=_fs_mat(root, "camera_matrix", where, (3, 3)),
                dist=_fs_mat(root, "distortion_coefficients", where, lengths=(0, 4, 5, 8)),
                fps=fps,
            ))
        else:
            n = _fs_int(root, "camera_count", f"{path}:")
            if n < 1:
                raise ValueError(f"{path}: field 'camera_count': expected at least 1, got {n}")
            for i in range(n):
                node = _fs_node(root, f"camera_{i}", f"{path}:")
                if not node.isMap():
                    raise ValueError(f"{path}: field 'camera_{i}': expected a map")
                where = f"{path}: camera_{i}"
                name_node = _fs_node(node, "name", where)
                if not name_node.isString():
                    raise ValueError(f"{where} field 'name': expected a string")
                fps_node = _fs_node(node, "fps", where, required=False)
                cams.append(_camera(
                    f"{where} ({name_node.string()!r})",
                    name=name_node.string(),
                    width=_fs_int(node, "image_width", where),
                    height=_fs_int(node, "image_height", where),
                    K=_fs_mat(node, "camera_matrix", where, (3, 3)),
                    dist=_fs_mat(node, "distortion_coefficients", where, lengths=(0, 4, 5, 8)),
                    R_CW=_fs_mat(node, "R_CW", where, (3, 3)),
                    t_CW=_fs_mat(node, "t_CW", where, (3,)),
                    fps=fps_node.real() if fps_node is not None else fps,
                ))
    finally:
        fs.release()
    return _unique_names(path, cams)


# ============================================================================ Qualisys .qca.txt
def qualisys_pose_to_opencv(rotation, position_mm) -> tuple[np.ndarray, np.ndarray]:
    """Qualisys camera pose -> OpenCV world-to-camera ``(R_CW, t_CW)``.

    rotation: (3, 3) the ``transform`` attributes as written, ``rotation[i, j] = r{i+1}{j+1}``;
    position_mm: (3,) the attributes ``x, y, z``: the camera centre in the world, millimetres.

    Convention: Qualisys gives the camera pose *in the world*. Row ``i`` of ``rotation`` is axis
    ``i`` of the Qualisys camera frame ``Q`` written in ``W`` (so ``rotation = R_QW``), and ``Q`` has
    x right, y up and z backwards (the camera looks along ``-z_Q``). OpenCV's frame is ``C = diag(1,
    -1, -1) Q``, hence ``R_CW = diag(1, -1, -1) @ rotation`` and ``t_CW = -R_CW @ position_mm / 1000``.
    (Checked on the Pose2Sim demo: the cameras look at the capture volume, image "down" is world
    -Z, and person masks back-project to consistent 3D points; see tests/test_calib_io.py.)
    """
    M = np.asarray(rotation, dtype=np.float64)
    c = np.asarray(position_mm, dtype=np.float64)
    if M.shape != (3, 3) or c.shape != (3,):
        raise ValueError(f"qualisys_pose_to_opencv: expected rotation (3, 3) and position_mm (3,), got {M.shape}, {c.shape}")
    R_CW = _R_CQ @ M
    return R_CW, -R_CW @ (c / 1000.0)


def opencv_pose_to_qualisys(R_CW, t_CW) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`qualisys_pose_to_opencv`: ``(R_CW, t_CW)`` -> ``(rotation, position_mm)``."""
    R = np.asarray(R_CW, dtype=np.float64)
    t = np.asarray(t_CW, dtype=np.float64)
    if R.shape != (3, 3) or t.shape != (3,):
        raise ValueError(f"opencv_pose_to_qualisys: expected R_CW (3, 3) and t_CW (3,), got {R.shape}, {t.shape}")
    return _R_CQ @ R, (-R.T @ t) * 1000.0


def qualisys_intrinsics_to_opencv(focal_u: float, focal_v: float, center_u: float, center_v: float, *,
                                  left: float = 0.0, top: float = 0.0,
                                  subpixels: int = QUALISYS_SUBPIXELS) -> np.ndarray:
    """Qualisys ``<intrinsic>`` focal lengths and centre point (sub-pixels) -> OpenCV ``K`` (pixels).

    ``fx = focalLengthU / 64``, ``cx = centerPointU / 64 - left`` (``left``/``top`` of ``fov_video``: the
    video window's offset on the sensor), likewise for v. The pixel grids agree (pixel centres at
    integer coordinates, ``sensorMaxU = 64 * (width - 1)``), so no half-pixel shift is applied.
    """
    s = float(subpixels)
    return intrinsic_matrix(focal_u / s, focal_v / s, center_u / s - left, center_v / s - top)


def _xml_float(elem: ET.Element, attr: str, where: str) -> float:
    raw = elem.get(attr)
    if raw is None:
        raise ValueError(f"{where} <{elem.tag}> field '{attr}': missing")
    try:
        v = float(raw)
    except ValueError:
        raise ValueError(f"{where} <{elem.tag}> field '{attr}': expected a number, got {raw!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{where} <{elem.tag}> field '{attr}': expected a finite number, got {raw!r}")
    return v


def _xml_child(elem: ET.Element, tag: str, where: str) -> ET.Element:
    child = elem.find(tag)
    if child is None:
        raise ValueError(f"{where} field <{tag}>: missing")
    return child


def read_qualisys_qca(path, *, fps: float | None = None) -> list[Camera]:
    """Read a Qualisys ``.qca.txt`` calibration (XML) -> cameras in file order, OpenCV convention, metres.

    Per ``<camera>``: name = ``serial``; image size from ``<fov_video>`` (``right - left + 1`` by
    ``bottom - top + 1``); ``K`` from ``<intrinsic>`` by :func:`qualisys_intrinsics_to_opencv`;
    distortion ``(k1, k2, p1, p2, k3) = (radialDistortion1, radialDistortion2, tangentalDistortion1,
    tangentalDistortion2, radialDistortion3)`` taken as they are; pose from ``<transform>`` by
    :func:`qualisys_pose_to_opencv`.

    Convention: the distortion coefficients are already in OpenCV's normalised units. (Pose2Sim's
    converter divides them by 64 as well, which all but removes the distortion: a checkerboard
    calibration of the same cameras agrees with the coefficients as they are, and the Qualisys
    intrinsics fit the board images better without the division; docs/benchmarks.md.)
    """
    path = _as_path(path)
    try:
        root = ET.parse(path).getroot()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except ET.ParseError as exc:
        raise ValueError(f"{path}: not valid XML: {exc}") from None
    if root.tag != "calibration":
        raise ValueError(f"{path}: field <calibration>: expected it as the root element, got <{root.tag}>")
    cams_elem = _xml_child(root, "cameras", f"{path}:")
    cams = []
    for i, cam in enumerate(cams_elem.findall("camera")):
        serial = cam.get("serial")
        if not serial:
            raise ValueError(f"{path}: <camera> {i} field 'serial': missing (used as the camera name)")
        where = f"{path}: <camera serial={serial!r}>"
        fov = _xml_child(cam, "fov_video", where)
        left, top, right, bottom = (_xml_float(fov, a, where) for a in ("left", "top", "right", "bottom"))
        width, height = right - left + 1, bottom - top + 1
        if width <= 0 or height <= 0 or not width.is_integer() or not height.is_integer():
            raise ValueError(f"{where} <fov_video>: expected right > left and bottom > top in whole pixels, got "
                             f"left={left:g} right={right:g} top={top:g} bottom={bottom:g}")
        intr = _xml_child(cam, "intrinsic", where)
        skew = float(intr.get("skew", "0") or 0)
        if skew != 0.0:
            raise ValueError(f"{where} <intrinsic> field 'skew': non-zero skew is not supported by OpenCV's model, got {skew!r}")
        K = qualisys_intrinsics_to_opencv(
            _xml_float(intr, "focalLengthU", where), _xml_float(intr, "focalLengthV", where),
            _xml_float(intr, "centerPointU", where), _xml_float(intr, "centerPointV", where), left=left, top=top)
        dist = np.array([
            _xml_float(intr, "radialDistortion1", where),
            _xml_float(intr, "radialDistortion2", where),
            _xml_float(intr, "tangentalDistortion1", where),
            _xml_float(intr, "tangentalDistortion2", where),
            _xml_float(intr, "radialDistortion3", where) if intr.get("radialDistortion3") is not None else 0.0,
        ])
        tr = _xml_child(cam, "transform", where)
        M = np.array([[_xml_float(tr, f"r{a}{b}", where) for b in "123"] for a in "123"])
        pos = np.array([_xml_float(tr, k, where) for k in "xyz"])
        R_CW, t_CW = qualisys_pose_to_opencv(M, pos)
        cams.append(_camera(f"{where} <transform>/<intrinsic>", name=serial, width=int(width), height=int(height),
                            K=K, dist=dist, R_CW=R_CW, t_CW=t_CW, fps=fps))
    if not cams:
        raise ValueError(f"{path}: field <cameras>: no <camera> elements")
    return _unique_names(path, cams)


# ============================================================================ any format
def read_calibration(path, *, fps: float | None = None) -> list[Camera]:
    """Read a calibration in any supported format, chosen by extension and content.

    ``*.qca.txt`` or XML with a ``<calibration>`` root: Qualisys; ``*.toml``: vimocap if it has
    ``format = "vimocap.calibration"``, else Pose2Sim; ``*.yml``/``*.yaml``/``*.xml``/``*.json``:
    OpenCV FileStorage. ``fps`` applies to formats that do not store it.
    """
    path = _as_path(path)
    name = path.name.lower()
    if not path.is_file():
        raise ValueError(f"{path}: cannot read: no such file")
    if name.endswith(".qca.txt"):
        return read_qualisys_qca(path, fps=fps)
    if name.endswith(".toml"):
        if _read_toml(path).get("format") == FORMAT_NAME:
            cams = load_calibration(path)
            if fps is not None:
                cams = [c if c.fps is not None else Camera(c.name, c.width, c.height, c.K, c.dist, c.R_CW, c.t_CW, fps)
                        for c in cams]
            return cams
        return read_pose2sim_toml(path, fps=fps)
    if name.endswith(".xml"):
        with open(path, "rb") as fh:
            head = fh.read(4096)
        if b"<calibration" in head:
            return read_qualisys_qca(path, fps=fps)
        return read_opencv_calibration(path, fps=fps)
    if name.endswith((".yml", ".yaml", ".json")):
        return read_opencv_calibration(path, fps=fps)
    raise ValueError(f"{path}: unknown calibration format (expected .toml, .qca.txt, .yml, .yaml, .xml or .json)")
