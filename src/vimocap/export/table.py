"""Plain exports: CSV tables (joint positions or poses) and NPZ (every array of the result).

CSV (comma-separated, one header line, ``\\n`` line ends, 17 significant digits):

- ``content="joints"`` (default): ``time, <joint>_x, <joint>_y, <joint>_z, ...`` for every name in
  ``joint_names`` (joint centres and sites), world ``W`` (Z up), metres; time in seconds.
- ``content="poses"``: ``time, <dof name>, ...``: the pose vector (metres / radians, the model's
  DoF order).

NPZ: ``numpy.savez_compressed`` of all arrays of :mod:`vimocap.results.format` (same keys, shapes
and units) plus ``model_toml`` (0-d string: the body model, :func:`vimocap.body.model_to_toml`);
loads with ``numpy.load(path)`` (no pickle).
"""

from __future__ import annotations

import io
import logging
import os
from pathlib import Path

import numpy as np

from vimocap._validate import check_choice
from vimocap.export._common import as_result, check_increasing_times, check_output_path
from vimocap.io._text import write_text_atomic
from vimocap.results.format import write_atomic_bytes

logger = logging.getLogger(__name__)

__all__ = ["export_csv", "export_npz", "CSV_CONTENTS", "read_csv"]

CSV_CONTENTS = ("joints", "poses")


def export_csv(result, path: str | os.PathLike, *, content: str = "joints") -> Path:
    """Write joint positions (``content="joints"``) or poses (``"poses"``) as CSV; returns the path."""
    check_choice(content, "content", CSV_CONTENTS)
    res = as_result(result)
    p = check_output_path(path)
    if content == "joints":
        joints = np.asarray(res.arrays["joints"])
        names = [f"{j}_{a}" for j in res.arrays["joint_names"] for a in "xyz"]
        values = joints.reshape(joints.shape[0], -1)
    else:
        names = [str(n) for n in res.arrays["dof_names"]]
        values = np.asarray(res.poses)
    bad = [n for n in names if any(c in n for c in ',"\n\r')]
    if bad:
        raise ValueError(f"result: column names {bad[:3]} hold commas, quotes or newlines; cannot write CSV")
    check_increasing_times(res.times, f"the CSV {p}")
    lines = [",".join(["time", *names])]
    for t, row in zip(res.times, values):
        lines.append(",".join([repr(float(t)), *(repr(float(v)) for v in row)]))
    write_text_atomic(p, "\n".join(lines) + "\n")
    logger.info("wrote CSV %s: %d frames x %d columns (%s)", p, values.shape[0], len(names), content)
    return p


def read_csv(path: str | os.PathLike) -> tuple[list[str], np.ndarray]:
    """Read a CSV written by :func:`export_csv`: (column names with ``time`` first, values (N, C)).

    Raises ValueError naming the file and line for a wrong field count or a non-number."""
    from vimocap.io._text import read_lines

    lines = read_lines(path, require_final_newline=True)
    names = lines[0].split(",")
    rows = []
    for i, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        fields = line.split(",")
        if len(fields) != len(names):
            raise ValueError(f"{path}: line {i}: expected {len(names)} comma-separated fields, got {len(fields)}")
        try:
            rows.append([float(f) for f in fields])
        except ValueError:
            raise ValueError(f"{path}: line {i}: expected numbers, got {line[:60]!r}") from None
    return names, np.array(rows, dtype=np.float64).reshape(-1, len(names))


def export_npz(result, path: str | os.PathLike) -> Path:
    """Write every array of the result, plus ``model_toml``, as a compressed ``.npz``; returns the path."""
    from vimocap.body.model_io import model_to_toml

    res = as_result(result)
    p = check_output_path(path)
    arrays: dict = {k: np.asarray(v) for k, v in res.arrays.items()}  # (dict: savez's **kwds)
    arrays["model_toml"] = np.array(model_to_toml(res.model))
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    write_atomic_bytes(p, buf.getvalue())
    logger.info("wrote NPZ %s: %d arrays", p, len(arrays))
    return p
