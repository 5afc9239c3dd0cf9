"""A scene survey: marks of measured position and where they were clicked in each camera's view.

The extrinsics of a rig whose cameras are too far from a floor board to find it (Pose2Sim's
"scene" method): tape a few marks on the floor (and on a box or a wall, so that not all are
coplanar), measure their coordinates in the world frame you choose (Z up, metres), and click them
in one frame of every camera. :func:`extrinsics_from_survey` then places each calibrated camera
by :func:`~vimocap.calibration.cameras.extrinsics_from_points` (``vimocap calibrate cameras
--survey FILE``).

File format (TOML, ``format = "vimocap.survey"``)::

    format = "vimocap.survey"
    version = 1

    [[points]]
    name = "floor_sw"
    xyz = [0.0, 0.0, 0.0]         # metres, world W

    [cameras.cam0]                # pixels of the camera's full-resolution image (OpenCV: the
    floor_sw = [312.4, 280.1]     # top-left pixel centre is (0, 0)); a mark out of view is left out
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tomli_w

from vimocap._files import write_atomic_text
from vimocap.calibration.cameras import ExtrinsicsResult, extrinsics_from_points
from vimocap.vision.camera import Camera

__all__ = ["SURVEY_FORMAT", "Survey", "read_survey", "write_survey", "extrinsics_from_survey"]

SURVEY_FORMAT = "vimocap.survey"
_VERSION = 1


@dataclass(frozen=True)
class Survey:
    """names (N,) mark names; points_W (N, 3) their measured coordinates, metres; clicks: per
    camera name, the clicked pixels (N, 2), NaN for a mark that camera did not click."""

    names: tuple[str, ...]
    points_W: np.ndarray
    clicks: Mapping[str, np.ndarray]

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        if len(set(names)) != len(names):
            raise ValueError(f"points: mark names must be unique, got {list(names)}")
        P = np.asarray(self.points_W, float)
        if P.shape != (len(names), 3) or not np.isfinite(P).all():
            raise ValueError(f"points: expected ({len(names)}, 3) finite coordinates, got {P.shape}")
        clicks = {}
        for cam, uv in self.clicks.items():
            uv = np.asarray(uv, float)
            if uv.shape != (len(names), 2):
                raise ValueError(f"cameras.{cam}: expected ({len(names)}, 2) pixels (NaN where not clicked), got {uv.shape}")
            clicks[str(cam)] = uv
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "points_W", P)
        object.__setattr__(self, "clicks", clicks)


def read_survey(path) -> Survey:
    """The survey in ``path``; ValueError naming the file and the field of anything malformed."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the survey ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML ({exc})") from None
    if doc.get("format") != SURVEY_FORMAT:
        raise ValueError(f"{path}: format: expected {SURVEY_FORMAT!r}, got {doc.get('format')!r}")
    if doc.get("version") != _VERSION:
        raise ValueError(f"{path}: version: expected {_VERSION}, got {doc.get('version')!r}")
    pts = doc.get("points")
    if not isinstance(pts, list) or not pts:
        raise ValueError(f"{path}: points: expected a list of [[points]] tables with name and xyz")
    names, xyz = [], []
    for k, p in enumerate(pts):
        if not isinstance(p, dict) or not isinstance(p.get("name"), str):
            raise ValueError(f"{path}: points[{k}].name: expected a string")
        v = p.get("xyz")
        if not (isinstance(v, list) and len(v) == 3 and all(isinstance(x, (int, float)) for x in v)):
            raise ValueError(f"{path}: points[{k}] ({p['name']}).xyz: expected 3 numbers (metres), got {v!r}")
        if p["name"] in names:
            raise ValueError(f"{path}: points[{k}].name: mark names must be unique, {p['name']!r} is given twice")
        names.append(p["name"])
        xyz.append([float(x) for x in v])
    cams = doc.get("cameras")
    if not isinstance(cams, dict) or not cams:
        raise ValueError(f"{path}: cameras: expected a [cameras.<name>] table of clicked pixels per camera")
    clicks = {}
    for cam, table in cams.items():
        if not isinstance(table, dict):
            raise ValueError(f"{path}: cameras.{cam}: expected a table mark = [u, v]")
        uv = np.full((len(names), 2), np.nan)
        for mark, px in table.items():
            if mark not in names:
                raise ValueError(f"{path}: cameras.{cam}.{mark}: no such mark in [[points]] (marks: {names})")
            if not (isinstance(px, list) and len(px) == 2 and all(isinstance(x, (int, float)) for x in px)):
                raise ValueError(f"{path}: cameras.{cam}.{mark}: expected [u, v] pixels, got {px!r}")
            uv[names.index(mark)] = px
        clicks[cam] = uv
    try:
        return Survey(tuple(names), np.array(xyz), clicks)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def write_survey(path, survey: Survey) -> Path:
    """Write ``survey`` to ``path`` (atomically; floats as ``repr``, so a round trip is exact)."""
    doc: dict = {"format": SURVEY_FORMAT, "version": _VERSION,
                 "points": [{"name": n, "xyz": [float(x) for x in p]} for n, p in zip(survey.names, survey.points_W)],
                 "cameras": {cam: {n: [float(u), float(v)] for n, (u, v) in zip(survey.names, uv)
                                   if math.isfinite(u) and math.isfinite(v)}
                             for cam, uv in survey.clicks.items()}}
    path = Path(path)
    write_atomic_text(path, "# vimocap scene survey: marks in the world W (metres, Z up), clicked pixels per camera\n"
                      + tomli_w.dumps(doc))
    return path


def extrinsics_from_survey(cameras: Sequence[Camera], survey: Survey) -> dict[str, ExtrinsicsResult]:
    """Per camera (by name) its pose from the marks it clicked; ValueError naming a camera the
    survey has no clicks for, or one with fewer than 4 marks (or collinear ones)."""
    out = {}
    for cam in cameras:
        if cam.name not in survey.clicks:
            raise ValueError(f"survey: no clicks for camera {cam.name!r} (it has {sorted(survey.clicks)})")
        uv = survey.clicks[cam.name]
        ok = np.isfinite(uv).all(axis=1)
        try:
            out[cam.name] = extrinsics_from_points(survey.points_W[ok], uv[ok], cam)
        except ValueError as exc:
            raise ValueError(f"survey: camera {cam.name!r} ({int(ok.sum())} marks clicked): {exc}") from None
    return out
