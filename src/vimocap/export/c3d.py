"""C3D export of the result's joint positions as virtual markers (with ezc3d).

File content: one 3D point per joint position (``model.joint_position_names``: joint centres
and sites), labelled by name, ``POINT:DESCRIPTIONS`` "vimocap joint centre" / "vimocap site",
in **millimetres** (``POINT:UNITS = "mm"``) in the tracking world ``W`` (Z up, as Vicon and most
C3D software expect), 32-bit floats (``POINT:SCALE = -1``), residual 0 (valid) for every sample.
``POINT:RATE`` is the frame rate; the header's first frame is ``round(times[0] * rate) + 1``
(1-based) when ``times[0] >= 0`` and the frame numbers fit in 16 bits, else 1, so
``(first_frame - 1) / rate`` is the start time to within half a frame. Frames must be uniformly
spaced: a result with dropped frames is resampled.
"""

from __future__ import annotations

import contextlib
import logging
import os
import tempfile
from pathlib import Path

import numpy as np

from vimocap.export._common import as_result, check_output_path, uniform_timeline

logger = logging.getLogger(__name__)

__all__ = ["export_c3d", "C3D_UNITS_PER_METRE"]

C3D_UNITS_PER_METRE = 1000.0


def export_c3d(result, path: str | os.PathLike) -> Path:
    """Write the result's joints (T, J, 3) as C3D markers in mm, atomically; returns the path."""
    import ezc3d  # only this exporter needs it

    res = as_result(result)
    p = check_output_path(path)
    tl = uniform_timeline(res)
    model = res.model
    names = [str(n) for n in res.arrays["joint_names"]]
    sites = set(model.site_names)
    T, J = tl.joints.shape[:2]
    pts = np.ones((4, J, T), dtype=np.float64)
    pts[:3] = np.transpose(tl.joints, (2, 1, 0)) * C3D_UNITS_PER_METRE
    c3d = ezc3d.c3d()
    point = c3d["parameters"]["POINT"]
    point["RATE"]["value"] = [float(tl.rate_hz)]
    point["LABELS"]["value"] = tuple(names)
    point["DESCRIPTIONS"]["value"] = tuple("vimocap site" if n in sites else "vimocap joint centre" for n in names)
    point["UNITS"]["value"] = ["mm"]
    c3d["data"]["points"] = pts
    first = int(round(tl.t0 * tl.rate_hz)) if tl.t0 >= 0 else 0  # 0-based in ezc3d, 1-based in the file
    if first + T > 65535:  # the header's frame numbers are 16-bit
        logger.warning("%s: start time %.6g s is past the C3D header's 16-bit frame numbers; first frame 1", p, tl.t0)
        first = 0
    c3d["header"]["points"]["first_frame"] = first
    c3d.add_parameter("MANUFACTURER", "COMPANY", ["vimocap"])
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".c3d", dir=p.parent if str(p.parent) else ".")
    os.close(fd)
    try:
        try:
            c3d.write(tmp)
        except (RuntimeError, OSError, ValueError) as exc:
            raise ValueError(f"path: ezc3d could not write {str(p)!r}: {type(exc).__name__}: {exc}") from None
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    logger.info("wrote C3D %s: %d markers x %d frames at %.6g Hz (mm)", p, J, T, tl.rate_hz)
    return p
