"""BVH export of a tracking result (for Blender, MotionBuilder, ...), through :mod:`vimocap.body.bvh`.

File convention: **Y up** (BVH's convention; Blender's importer default "Forward -Z, Up Y" turns
it back into vimocap's world: Blender X = W x, Blender Y = W y, Blender Z = W z), lengths in
**centimetres** by default (``units="m"`` writes metres), rotations in degrees. Every joint has
three rotation channels in ``rotation_order`` (default ``Zrotation Xrotation Yrotation``,
intrinsic), hinges included; the root also has ``Xposition Yposition Zposition``. Joints are
named after the model's joints, leaf segments carry an ``End Site`` per model site.

Frames must be uniformly spaced: a result with dropped frames is resampled
(:func:`vimocap.export._common.uniform_timeline`). BVH stores no start time: frame 0 is the
result's first frame (``times[0]``).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from vimocap._validate import check_choice
from vimocap.body.bvh import format_bvh, poses_to_bvh
from vimocap.export._common import as_result, check_output_path, uniform_timeline
from vimocap.io._text import write_text_atomic

logger = logging.getLogger(__name__)

__all__ = ["export_bvh", "BVH_UNITS"]

#: Length units of the BVH file: name -> file units per metre.
BVH_UNITS = {"cm": 100.0, "m": 1.0}


def export_bvh(result, path: str | os.PathLike, *, units: str = "cm", rotation_order: str = "zxy") -> Path:
    """Write the result's poses as a BVH file, atomically; returns the path.

    result: a :class:`~vimocap.results.TrackingResult` or a RESULT folder. units: ``"cm"``
    (default) or ``"m"``. rotation_order: the Euler order of every joint's rotation channels,
    a permutation of ``"xyz"`` (intrinsic, file axes). Numbers carry 6 decimals in cm (8 in m),
    so joint positions read back within 1e-7 m.
    Raises ValueError for an unknown unit or order, a missing output folder, an empty result.
    """
    check_choice(units, "units", sorted(BVH_UNITS))
    res = as_result(result)
    p = check_output_path(path)
    tl = uniform_timeline(res)
    bvh = poses_to_bvh(res.model, tl.poses, 1.0 / tl.rate_hz, rotation_order=rotation_order,
                       units_per_metre=BVH_UNITS[units], source=p.name)
    write_text_atomic(p, format_bvh(bvh, decimals=6 if units == "cm" else 8))
    logger.info("wrote BVH %s: %d joints, %d frames at %.6g Hz, %s, Y up", p, len(bvh.joints), bvh.n_frames,
                tl.rate_hz, units)
    return p
