"""Where the clap was: the sound source position from the videos, for removing the propagation delay.

The clap is made by the subject (hands in front of the chest), so the source is the subject's
place when it claps: the silhouettes' centre (:func:`vimocap.tracking.start.silhouette_centre`),
the median over the frames of the first ``window`` seconds (the subject stands and claps there),
raised by ``chest_above_centre`` metres. Needs a first (acoustic) synchronisation to pair the
cameras' frames; an error of 0.3 m in the source moves the offsets by well under 1 ms.
"""

from __future__ import annotations

import logging

import numpy as np

log = logging.getLogger(__name__)

__all__ = ["sound_source_from_video"]


def sound_source_from_video(session_folder, *, window: float = 1.5, chest_above_centre: float = 0.35,
                            working_width: int = 160) -> np.ndarray:
    """(3,) world position of the clap, m (module docstring). ValueError without [sync] or masks."""
    from vimocap.session.inputs import InputConfig, load_inputs
    from vimocap.tracking.start import silhouette_centre

    inputs = load_inputs(session_folder, InputConfig(working_width=working_width, need_imus=False, edges="none"))
    t0 = float(inputs.frame_times[0])
    n = int(np.sum(inputs.frame_times <= t0 + window))
    pts = []
    for i, obs in enumerate(inputs.observations()):
        if i >= max(n, 1):
            break
        try:
            pts.append(silhouette_centre(inputs.cameras, obs))
        except ValueError:
            continue
    if not pts:
        raise ValueError(f"{session_folder}: the subject is not seen in two cameras in the first {window} s")
    p = np.median(np.array(pts), axis=0)
    p[2] += chest_above_centre
    log.info("sound source from the silhouettes of %d frames: %s m", len(pts), np.round(p, 3).tolist())
    return p
