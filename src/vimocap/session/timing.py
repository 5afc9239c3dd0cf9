"""Which video frame each camera shows at a time of the session's reference clock."""

from __future__ import annotations

import logging

import numpy as np

log = logging.getLogger(__name__)

__all__ = ["camera_frame_numbers"]


def camera_frame_numbers(session, times: np.ndarray, frame_index: np.ndarray) -> dict[str, np.ndarray]:
    """Per camera name, the video frame number shown at each result time: the reference camera's
    ``frame_index``, the others ``round((t - o_k) fps_k / (1 + d_k))`` (``[sync]`` offsets and
    drifts, 0 without a ``[sync]`` section)."""
    names = list(session.camera_names)
    if session.sync is None:
        ref, offsets, drifts = names[0], {}, {}
        if len(names) > 1:
            log.warning("session %s has no [sync] section: other cameras' frames are taken at offset 0 "
                        "(run 'vimocap sync' for aligned images)", session.folder)
    else:
        ref, offsets, drifts = session.sync.reference, session.sync.camera_offsets, session.sync.camera_drifts
    out = {}
    for n in names:
        if n == ref:
            out[n] = np.asarray(frame_index, dtype=np.int64)
        else:
            period = (1.0 + drifts.get(n, 0.0)) / session.camera(n).fps
            out[n] = np.rint((np.asarray(times) - offsets.get(n, 0.0)) / period).astype(np.int64)
    return out
