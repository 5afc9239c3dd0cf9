"""OpenSense orientation file (``.sto``) of the result's virtual IMUs, via
:func:`vimocap.io.write_opensense_sto` (read it back with :func:`vimocap.io.read_opensense_sto`).

One column per session sensor, named ``<sensor>_imu`` (OpenSense's convention for IMU frames
``<body>_imu``, and the column names of a session's ``imu/orientations.sto``; a name that already
ends in the suffix is kept), each sample the quaternion ``w,x,y,z``
of the virtual sensor's orientation for the tracked pose. ``frame="I"`` (default) writes
``R_IS``, the IMU global frame as the sensors report it, so the file compares directly with the
real IMU recordings; ``frame="W"`` writes ``R_WS = R_WI R_IS`` in the tracking world. Both are
Z up: in OpenSense set ``<sensor_to_opensim_rotations> -1.5707963 0 0`` (see ``docs/export.md``).
``time`` is the session timeline (s); ``DataRate`` is ``1 / median`` frame interval.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vimocap._validate import check_choice
from vimocap.export._common import as_result, check_output_path
from vimocap.geometry.quaternions import matrix_to_quat, quat_to_matrix
from vimocap.io.opensense_sto import write_opensense_sto

logger = logging.getLogger(__name__)

__all__ = ["export_sto", "STO_FRAMES", "STO_SUFFIX"]

STO_FRAMES = ("I", "W")
#: Column suffix of a sensor (as ``vimocap.synth.imus.STO_SUFFIX``, the session's orientations.sto).
STO_SUFFIX = "_imu"


def export_sto(result, path: str | os.PathLike, *, frame: str = "I", roles: Sequence[str] | None = None,
               suffix: str = STO_SUFFIX) -> Path:
    """Write the virtual IMU orientations ``q_IS_virtual_wxyz`` (T, n, 4) as an OpenSense ``.sto``.

    frame: ``"I"`` (``R_IS``, default) or ``"W"`` (``R_WS``). roles: keep only sensors with these
    roles (``"tracking"``, ``"validation"``); None keeps all. suffix: appended to sensor names
    that do not end in it (``""``: the session's names as they are). Returns the path.
    """
    if not isinstance(suffix, str):
        raise ValueError(f"suffix: expected a string, got {suffix!r}")
    check_choice(frame, "frame", STO_FRAMES)
    res = as_result(result)
    p = check_output_path(path)
    names = [str(n) for n in res.arrays["sensor_names"]]
    role_of = [str(r) for r in res.arrays["sensor_roles"]]
    keep = [i for i, r in enumerate(role_of) if roles is None or r in set(roles)]
    if not keep:
        have = sorted(set(role_of))
        raise ValueError(f"roles: no sensor of the result has a role in {list(roles or [])}; roles present: {have}"
                         if names else "result: has no sensors; nothing to write to a .sto")
    q = np.asarray(res.arrays["q_IS_virtual_wxyz"])
    if frame == "W":
        q = matrix_to_quat(res.arrays["R_WI"] @ quat_to_matrix(q))
    times = np.asarray(res.times)
    rate = float(1.0 / np.median(np.diff(times))) if times.shape[0] > 1 else None
    if rate is None:
        fps = res.fps
        rate = float(fps) if np.isfinite(fps) and fps > 0 else 30.0
    columns = {(n if n.endswith(suffix) else n + suffix): q[:, i] for i, n in ((i, names[i]) for i in keep)}
    write_opensense_sto(p, times, columns, data_rate_hz=rate)
    logger.info("wrote OpenSense orientations %s: %d sensors x %d frames (frame %s)", p, len(keep), len(times), frame)
    return p
