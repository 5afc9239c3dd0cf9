"""The tracking result folder (``vimocap track --out RESULT``): what it holds, reading, writing.

A RESULT folder holds:

- ``result.toml``: ``format = "vimocap.result"``, ``version``, ``session`` (the session folder,
  relative to the result folder when it can be, else absolute), ``mode``, ``complete`` (false
  while a run is unfinished: a checkpoint), ``frames``, ``seconds``, ``fps``, the tracker
  configuration (``[config]``), the time split (``[timings]``, seconds over all frames) and
  free-form ``[details]``.
- ``result.npz``: the arrays below.
- ``model.toml``: the body model that was tracked (:func:`vimocap.body.save_model`).

Arrays (T tracked frames, D DoFs, J joint positions, n sensors of the session):

| key | shape | meaning |
|---|---|---|
| ``times`` | (T,) | frame times on the session's reference timeline, s |
| ``frame_index`` | (T,) int | the reference camera's frame number of each tracked frame |
| ``poses`` | (T, D) | pose vectors (metres / radians, the model's DoF order) |
| ``dof_names`` | (D,) str | the model's DoF names |
| ``energies`` | (T,) | image energy of each estimate (NaN without video) |
| ``joint_names`` | (J,) str | ``model.joint_position_names`` |
| ``joints`` | (T, J, 3) | joint centres and sites in the world frame W, m |
| ``sensor_names`` | (n,) str | every sensor of the session, tracking and validation |
| ``sensor_roles`` | (n,) str | ``tracking`` / ``validation`` |
| ``q_IS_virtual_wxyz`` | (T, n, 4) | virtual sensor orientations of the estimate, IMU frame I |
| ``R_WI`` | (3, 3) | the IMU-to-world rotation used |
| ``R_BS`` | (n, 3, 3) | the sensor-to-segment rotations used |

Convention: ``R_WI @ R_IS = R_WB(pose) @ R_BS``; quaternions scalar first.

Writing is atomic: each file goes to a temporary name beside it and is renamed into place, so an
interrupted write leaves the previous checkpoint intact.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from vimocap._files import to_plain, write_atomic_bytes
from vimocap._validate import check_choice, check_int

__all__ = ["RESULT_FORMAT", "RESULT_VERSION", "RESULT_FILE", "ARRAYS_FILE", "MODEL_FILE", "TrackingResult",
           "save_result", "load_result", "session_reference", "write_atomic_bytes", "check_result_folder"]

RESULT_FORMAT = "vimocap.result"
RESULT_VERSION = 1
RESULT_FILE = "result.toml"
ARRAYS_FILE = "result.npz"
MODEL_FILE = "model.toml"

_ARRAYS = {  # key: (dtype kind, trailing shape with symbols)
    "times": ("f", ("T",)),
    "frame_index": ("i", ("T",)),
    "poses": ("f", ("T", "D")),
    "dof_names": ("U", ("D",)),
    "energies": ("f", ("T",)),
    "joint_names": ("U", ("J",)),
    "joints": ("f", ("T", "J", 3)),
    "sensor_names": ("U", ("n",)),
    "sensor_roles": ("U", ("n",)),
    "q_IS_virtual_wxyz": ("f", ("T", "n", 4)),
    "R_WI": ("f", (3, 3)),
    "R_BS": ("f", ("n", 3, 3)),
}
_NAN_OK = {"energies"}


@dataclass(frozen=True, eq=False)
class TrackingResult:
    """A tracking result in memory (see the module docstring for the arrays).

    session: the session folder (absolute path or relative to ``folder``). model: the tracked
    :class:`~vimocap.body.BodyModel`. arrays: the named arrays. complete: False for a checkpoint.
    config, timings, details: tables stored in ``result.toml``. folder: where it was loaded from.
    """

    session: str
    mode: str
    model: Any
    arrays: Mapping[str, np.ndarray]
    complete: bool = True
    seconds: float = 0.0
    config: Mapping[str, Any] = field(default_factory=dict)
    timings: Mapping[str, float] = field(default_factory=dict)
    details: Mapping[str, Any] = field(default_factory=dict)
    folder: Path | None = None

    def __post_init__(self) -> None:
        from vimocap.tracking.tracker import MODES

        check_choice(self.mode, "mode", MODES)
        if not isinstance(self.session, str) or not self.session:
            raise ValueError(f"session: expected the session folder's path, got {self.session!r}")
        missing = sorted(set(_ARRAYS) - set(self.arrays))
        if missing:
            raise ValueError(f"arrays: missing {missing}")
        unknown = sorted(set(self.arrays) - set(_ARRAYS))
        if unknown:
            raise ValueError(f"arrays: unknown keys {unknown}; expected {sorted(_ARRAYS)}")
        sizes: dict[str, int] = {}
        arrays = {}
        for key, (kind, shape) in _ARRAYS.items():
            a = np.asarray(self.arrays[key])
            if kind == "U":
                a = a.astype(str)
            elif kind == "i":
                if a.size and not np.issubdtype(a.dtype, np.integer):
                    raise ValueError(f"arrays[{key!r}]: expected integers, got dtype {a.dtype}")
                a = a.astype(np.int64)
            else:
                a = a.astype(np.float64)
            if a.ndim != len(shape):
                raise ValueError(f"arrays[{key!r}]: expected {len(shape)} dimensions {shape}, got shape {a.shape}")
            for dim, sym in zip(a.shape, shape):
                if isinstance(sym, int):
                    if dim != sym:
                        raise ValueError(f"arrays[{key!r}]: expected shape {shape}, got {a.shape}")
                elif sizes.setdefault(sym, dim) != dim:
                    raise ValueError(f"arrays[{key!r}]: dimension {sym} is {dim}, but other arrays have "
                                     f"{sym} = {sizes[sym]} (shape {a.shape}, expected {shape})")
            if kind == "f" and key not in _NAN_OK and not np.all(np.isfinite(a)):
                raise ValueError(f"arrays[{key!r}]: expected finite numbers")
            a.setflags(write=False)
            arrays[key] = a
        if self.model is not None and tuple(arrays["dof_names"]) != tuple(self.model.dof_names):
            raise ValueError("arrays['dof_names']: do not match the model's DoF names")
        object.__setattr__(self, "arrays", arrays)
        object.__setattr__(self, "seconds", float(self.seconds))

    # convenient views
    @property
    def frames(self) -> int:
        return int(self.arrays["times"].shape[0])

    @property
    def fps(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("nan")

    @property
    def poses(self) -> np.ndarray:
        return self.arrays["poses"]

    @property
    def times(self) -> np.ndarray:
        return self.arrays["times"]

    def session_path(self) -> Path:
        """The session folder, resolved against the result folder."""
        p = Path(self.session)
        if p.is_absolute() or self.folder is None:
            return p
        return (self.folder / p).resolve()

    def with_arrays(self, **changes) -> TrackingResult:
        return dataclasses.replace(self, **changes)


# ============================================================================ writing
def session_reference(session_folder, out) -> str:
    """How a RESULT folder ``out`` names its session: relative to ``out`` where it can be, else
    the absolute path (another drive on Windows)."""
    import os

    try:
        return os.path.relpath(Path(session_folder).resolve(), Path(out).resolve())
    except ValueError:
        return str(Path(session_folder).resolve())


def _plain(value):
    return to_plain(value, drop_none=True)


def _ours(name: str) -> bool:
    """A file that a RESULT folder without its ``result.toml`` may hold: the lock, an atomic write's
    temporary. (Not ``model.toml`` or ``result.npz`` alone: those names may be a user's own files.)"""
    from vimocap._files import LOCK_FILE

    files = (RESULT_FILE, ARRAYS_FILE, MODEL_FILE)
    return name == LOCK_FILE or any(name.startswith(f".{f}.") and name.endswith(".tmp") for f in files)


def check_result_folder(out, session_folder=None, *, option: str = "--out") -> Path:
    """Check that ``out`` may be written as a RESULT folder; returns it as a Path.

    Refused (ValueError naming the folder): a file; the session folder itself (or any folder
    holding a ``session.toml``); a folder that holds files but no ``result.toml`` (not a RESULT
    of ours: its files are never overwritten, with or without ``--overwrite``). An absent or
    empty folder, or one that holds only a RESULT's own files, is fine.
    """
    from vimocap.session.format import SESSION_FILE

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{option}: {out} exists and is not a folder")
    if session_folder is not None:
        s = Path(session_folder)
        s = s.parent if s.name == SESSION_FILE else s
        if out.exists() and s.exists() and out.resolve() == s.resolve():
            raise ValueError(f"{option}: {out} is the session folder; write the RESULT to a folder of its own "
                             f"(e.g. {out / 'result'})")
    if not out.is_dir():
        return out
    if (out / SESSION_FILE).exists():
        raise ValueError(f"{option}: {out} is a session folder (it holds {SESSION_FILE}), not a RESULT folder; "
                         f"choose another folder")
    if not (out / RESULT_FILE).is_file():
        foreign = sorted(p.name for p in out.iterdir() if not _ours(p.name))
        if foreign:
            shown = ", ".join(foreign[:5]) + (", ..." if len(foreign) > 5 else "")
            raise ValueError(f"{option}: {out} is not a RESULT folder (no {RESULT_FILE}) and holds other files "
                             f"({shown}); refusing to write into it: choose a new or empty folder")
    return out


def save_result(result: TrackingResult, folder) -> Path:
    """Write ``result`` into ``folder`` (created if needed); the arrays first, the TOML last,
    each atomically, so ``result.toml`` never names arrays that are not there. Returns the folder."""
    import io

    from vimocap.body.model_io import model_to_toml

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    arrays: dict = {k: np.asarray(v) for k, v in result.arrays.items()}  # (dict: savez's **kwds)
    np.savez_compressed(buf, **arrays)
    write_atomic_bytes(out / ARRAYS_FILE, buf.getvalue())
    write_atomic_bytes(out / MODEL_FILE, model_to_toml(result.model).encode("utf-8"))
    doc = {
        "format": RESULT_FORMAT,
        "version": RESULT_VERSION,
        "session": result.session,
        "mode": result.mode,
        "complete": bool(result.complete),
        "frames": result.frames,
        "seconds": result.seconds,
        "config": _plain(result.config),
        "timings": _plain(result.timings),
        "details": _plain(result.details),
    }
    if math.isfinite(result.fps):
        doc["fps"] = result.fps
    write_atomic_bytes(out / RESULT_FILE, tomli_w.dumps(doc).encode("utf-8"))
    return out


# ============================================================================ reading
def load_result(folder) -> TrackingResult:
    """Read a RESULT folder (or its ``result.toml``); ValueError names the file and the field."""
    from vimocap.body.model_io import load_model

    root = Path(folder)
    if root.name == RESULT_FILE:
        root = root.parent
    path = root / RESULT_FILE
    if not path.is_file():
        raise ValueError(f"{path}: result file not found (a RESULT folder from 'vimocap track' holds {RESULT_FILE})")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid TOML ({exc})") from None
    if doc.get("format") != RESULT_FORMAT:
        raise ValueError(f"{path}: field 'format': expected {RESULT_FORMAT!r}, got {doc.get('format')!r}")
    v = doc.get("version")
    check_int(v, f"{path}: field 'version'", 1, RESULT_VERSION)
    for key, typ in (("session", str), ("mode", str), ("complete", bool)):
        if not isinstance(doc.get(key), typ):
            raise ValueError(f"{path}: field {key!r}: expected a {typ.__name__}, got {doc.get(key)!r}")
    apath = root / ARRAYS_FILE
    if not apath.is_file():
        raise ValueError(f"{apath}: arrays file not found")
    try:
        with np.load(apath, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{apath}: not a readable .npz file ({exc})") from None
    mpath = root / MODEL_FILE
    model = load_model(mpath) if mpath.is_file() else None
    if model is None:
        raise ValueError(f"{mpath}: body model file not found")
    n = int(np.asarray(arrays.get("times", ())).shape[0])
    if isinstance(doc.get("frames"), int) and doc["frames"] != n:
        raise ValueError(f"{path}: field 'frames' is {doc['frames']} but {apath.name} holds {n} frames: an "
                         f"interrupted write; track again with --overwrite")
    try:
        return TrackingResult(session=doc["session"], mode=doc["mode"], model=model, arrays=arrays,
                              complete=doc["complete"], seconds=float(doc.get("seconds", 0.0)),
                              config=doc.get("config", {}), timings=doc.get("timings", {}),
                              details=doc.get("details", {}), folder=root)
    except ValueError as exc:
        raise ValueError(f"{apath}: {exc}") from None
