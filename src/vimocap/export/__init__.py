"""Exporters of tracking results to other software's formats, and the IMU file importer.

============  =========================  ===================================================
format        function                   content
============  =========================  ===================================================
``"bvh"``     :func:`export_bvh`         poses as a BVH skeleton, Y up, cm (or m) -- Blender
``"mot"``     :func:`export_mot`         joint angles, OpenSim ``.mot``, degrees
``"sto"``     :func:`export_sto`         virtual IMU orientations, OpenSense ``.sto``
``"c3d"``     :func:`export_c3d`         joint positions as C3D markers, mm
``"csv"``     :func:`export_csv`         time + joint positions (m) or poses
``"npz"``     :func:`export_npz`         every array of the result + the model
============  =========================  ===================================================

:func:`export_result` dispatches by format name; every exporter takes a
:class:`~vimocap.results.TrackingResult` (or a RESULT folder) and an output path, writes
atomically and returns the path. :func:`import_imu_files` merges IMU recordings into one
OpenSense ``.sto``. Units, axes and what Blender / OpenSim expect: ``docs/export.md``.
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Callable
from pathlib import Path

from vimocap.export._common import Timeline, as_result, uniform_timeline
from vimocap.export.bvh import BVH_UNITS, export_bvh
from vimocap.export.c3d import export_c3d
from vimocap.export.imu_import import IMPORT_FORMATS, ImportedSensor, ImportSummary, import_imu_files
from vimocap.export.mot import MotTable, export_mot, mot_poses, read_mot
from vimocap.export.sto import STO_FRAMES, export_sto
from vimocap.export.table import CSV_CONTENTS, export_csv, export_npz, read_csv

__all__ = [
    "EXPORT_FORMATS", "EXPORT_FOLDER", "export_result", "default_export_path",
    "export_bvh", "export_mot", "export_sto", "export_c3d", "export_csv", "export_npz",
    "read_mot", "mot_poses", "MotTable", "read_csv", "Timeline", "uniform_timeline", "as_result",
    "BVH_UNITS", "STO_FRAMES", "CSV_CONTENTS",
    "IMPORT_FORMATS", "ImportedSensor", "ImportSummary", "import_imu_files",
]

#: Format name -> (exporter, file extension).
_EXPORTERS: dict[str, tuple[Callable[..., Path], str]] = {
    "bvh": (export_bvh, ".bvh"),
    "mot": (export_mot, ".mot"),
    "sto": (export_sto, ".sto"),
    "c3d": (export_c3d, ".c3d"),
    "csv": (export_csv, ".csv"),
    "npz": (export_npz, ".npz"),
}
#: Export format names accepted by :func:`export_result`.
EXPORT_FORMATS = tuple(_EXPORTERS)
#: Sub-folder of a RESULT folder that default export paths go to.
EXPORT_FOLDER = "export"


def _check_format(fmt) -> str:
    key = str(fmt).lower().lstrip(".") if isinstance(fmt, str) else fmt
    if key not in _EXPORTERS:
        raise ValueError(f"format: expected one of {list(EXPORT_FORMATS)}, got {fmt!r}")
    return key


def default_export_path(result, fmt: str) -> Path:
    """``RESULT/export/<RESULT folder name>.<ext>`` (the ``export`` folder is not created here).

    Raises ValueError for an unknown format or a result not loaded from a folder."""
    key = _check_format(fmt)
    res = as_result(result)
    if res.folder is None:
        raise ValueError("path: required for a result that was not loaded from a RESULT folder")
    folder = Path(res.folder).resolve()
    return folder / EXPORT_FOLDER / f"{folder.name or 'result'}{_EXPORTERS[key][1]}"


def export_result(result, fmt: str, path: str | os.PathLike | None = None, **options) -> Path:
    """Export ``result`` (a TrackingResult or a RESULT folder) as ``fmt`` (one of
    :data:`EXPORT_FORMATS`) to ``path``; returns the path written.

    path: the output file; None writes :func:`default_export_path` (creating ``RESULT/export``).
    An explicit path's folder must exist. options: passed to the format's exporter (``units``,
    ``rotation_order`` for BVH; ``frame``, ``roles``, ``suffix`` for STO; ``content`` for CSV; ``name`` for MOT).
    Raises ValueError for an unknown format, a missing RESULT folder or output folder, bad options.
    """
    key = _check_format(fmt)
    res = as_result(result)
    if path is None:
        path = default_export_path(res, key)
        path.parent.mkdir(parents=True, exist_ok=True)
    func = _EXPORTERS[key][0]
    allowed = [n for n, prm in inspect.signature(func).parameters.items() if prm.kind is prm.KEYWORD_ONLY]
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"options: {unknown} are not options of the {key} export (it takes {allowed})")
    return func(res, path, **options)


def format_from_suffix(path) -> str | None:
    """The export format of a file name's extension (``.bvh`` -> ``"bvh"``), or None."""
    suffix = Path(path).suffix.lower()
    return next((k for k, (_, ext) in _EXPORTERS.items() if ext == suffix), None)


__all__ += ["format_from_suffix"]
