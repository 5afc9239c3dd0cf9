"""OpenSim motion files (``.mot``): the result's joint angles, written and read back.

File format (OpenSim's ``Storage``, version 1)::

    <name>
    version=1
    nRows=<frames>
    nColumns=<1 + D>
    inDegrees=yes
    endheader
    time<TAB>root_tx<TAB>...<TAB>l_elbow_y
    0.0<TAB>0.01<TAB>...

One column per DoF of the model, named by the model's DoF names, in its order. Rotational DoFs
are in **degrees** (``inDegrees=yes``), translations (the root's ``*_tx, _ty, _tz``) in metres;
``time`` is the result's frame time in seconds (the session timeline). Numbers have 17
significant digits, so reading back is exact to rounding of the degree conversion.

Convention: the values are the model's pose vector (:mod:`vimocap.body.model`): each rotation
is about the joint's axis in the world ``W`` (Z up) at the zero pose, and the root translation is
its displacement from the zero-pose root centre. An OpenSim model must have coordinates with
these names (and axes) to play the file; see ``docs/export.md``.
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vimocap.export._common import as_result, check_increasing_times, check_output_path
from vimocap.io._text import NUMBER, read_lines, write_text_atomic

logger = logging.getLogger(__name__)

__all__ = ["export_mot", "read_mot", "MotTable", "mot_poses"]

_NUMBER_RE = re.compile(NUMBER)


def export_mot(result, path: str | os.PathLike, *, name: str | None = None) -> Path:
    """Write the result's poses (T, D) as an OpenSim ``.mot`` (degrees), atomically; returns the path.

    name: the first header line (default: the file stem)."""
    res = as_result(result)
    p = check_output_path(path)
    model = res.model
    title = name if name is not None else p.stem
    if not isinstance(title, str) or not title.strip() or "\n" in title or "=" in title:
        raise ValueError(f"name: expected one line without '=', got {title!r}")
    check_increasing_times(res.times, f"the .mot {p}")
    values = np.array(res.poses, dtype=np.float64)
    rot = np.asarray(model.dof_is_rotation, dtype=bool)
    values[:, rot] = np.rad2deg(values[:, rot])
    names = list(model.dof_names)
    lines = [title.strip(), "version=1", f"nRows={values.shape[0]}", f"nColumns={1 + len(names)}", "inDegrees=yes",
             "endheader", "\t".join(["time", *names])]
    for t, row in zip(res.times, values):
        lines.append("\t".join([repr(float(t)), *(repr(float(v)) for v in row)]))
    write_text_atomic(p, "\n".join(lines) + "\n")
    logger.info("wrote OpenSim motion %s: %d frames x %d coordinates (degrees)", p, values.shape[0], len(names))
    return p


@dataclass(frozen=True, eq=False)
class MotTable:
    """An OpenSim ``.mot``/``.sto`` table of numbers: ``times`` (N,) s, ``names`` (M,) column names
    after ``time``, ``values`` (N, M) as in the file (degrees where ``in_degrees``), ``header``
    (``key=value`` fields; ``name``: the first line when it has no ``=``)."""

    times: np.ndarray
    names: tuple[str, ...]
    values: np.ndarray
    in_degrees: bool
    header: dict

    def column(self, name: str) -> np.ndarray:
        if name not in self.names:
            raise ValueError(f"name: no column {name!r}; the table has {list(self.names)}")
        return self.values[:, self.names.index(name)]


def read_mot(path: str | os.PathLike) -> MotTable:
    """Read an OpenSim motion / storage file of numbers (``.mot``, numeric ``.sto``).

    Raises ValueError naming the file and line for a missing ``endheader``, a first column other
    than ``time``, a wrong field count, a field that is not a number, non-increasing times, and
    ``nRows``/``nColumns`` that disagree with the data (a file cut short)."""
    lines = read_lines(path, require_final_newline=True)
    header: dict[str, str] = {}
    end = None
    for i, line in enumerate(lines):
        text = line.strip()
        if text.lower() == "endheader":
            end = i
            break
        if "=" in text:
            key, _, value = text.partition("=")
            header[key.strip()] = value.strip()
        elif text and i == 0:
            header["name"] = text
    if end is None:
        raise ValueError(f"{path}: no 'endheader' line: not an OpenSim .mot/.sto file")
    k = end + 1
    while k < len(lines) and not lines[k].strip():
        k += 1
    if k >= len(lines):
        raise ValueError(f"{path}: no column-name line after 'endheader' (line {end + 1})")
    cols = [c.strip() for c in lines[k].strip().split("\t")]
    if cols[0].lower() != "time":
        raise ValueError(f"{path}: line {k + 1}: first column must be 'time', got {cols[0]!r}")
    rows = []
    for j in range(k + 1, len(lines)):
        if not lines[j].strip():
            continue
        fields = lines[j].strip().split("\t")
        if len(fields) != len(cols):
            raise ValueError(f"{path}: line {j + 1}: expected {len(cols)} TAB-separated fields, got {len(fields)}")
        for c, f in zip(cols, fields):
            if _NUMBER_RE.fullmatch(f.strip()) is None:
                raise ValueError(f"{path}: line {j + 1}, column {c!r}: expected a number, got {f[:40]!r}")
        rows.append([float(f) for f in fields])
    if not rows:
        raise ValueError(f"{path}: no data lines after the column names (line {k + 1})")
    data = np.array(rows, dtype=np.float64)
    for key, want in (("nRows", data.shape[0]), ("nColumns", len(cols))):
        if key in header and header[key] != str(want):
            raise ValueError(f"{path}: header {key}={header[key]} but the file has {want} "
                             f"{'data lines' if key == 'nRows' else 'columns'} (truncated or edited?)")
    if np.any(np.diff(data[:, 0]) <= 0):
        j = int(np.argmax(np.diff(data[:, 0]) <= 0)) + 1
        raise ValueError(f"{path}: column 'time': time {data[j, 0]!r} (data line {j + 1}) does not increase")
    in_deg = header.get("inDegrees", "no").strip().lower() == "yes"
    return MotTable(data[:, 0], tuple(cols[1:]), data[:, 1:], in_deg, header)


def mot_poses(table: MotTable, model) -> np.ndarray:
    """Poses (N, D) of ``model`` (metres / radians) from a table with a column per model DoF name."""
    missing = [n for n in model.dof_names if n not in table.names]
    if missing:
        raise ValueError(f"table: no columns for DoFs {missing[:6]} of model {model.name!r}")
    idx = [table.names.index(n) for n in model.dof_names]
    poses = np.array(table.values[:, idx], dtype=np.float64)
    if table.in_degrees:
        rot = np.asarray(model.dof_is_rotation, dtype=bool)
        poses[:, rot] = np.deg2rad(poses[:, rot])
    return poses
