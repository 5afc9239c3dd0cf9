"""A RESULT's frames on its session's images: the inputs its track read, on every frame of the window.

Whatever measures or fits a tracked RESULT against the session's masks (the silhouette IoU of
:mod:`vimocap.evaluate.image_eval`, the subject fitted again on the tracked poses,
:func:`vimocap.stages.subject.refit_session_subject`) reads the images the way the track did (its
stored ``inputs``: working resolution, window, swap fixes) but from the mask files, on every frame
(``step = 1``) without the IMUs' restriction, and matches the result's frames to them by time.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from vimocap.session.inputs import SessionInputs

__all__ = ["ResultImages", "result_images"]


class ResultImages(NamedTuple):
    """inputs: the session's :class:`~vimocap.session.inputs.SessionInputs` as described above;
    position: (T,) each result frame's index on ``inputs``' timeline; on: (T,) bool, whether the
    frame lies on it (a ground-truth result also holds frames some camera does not cover)."""

    inputs: SessionInputs
    position: np.ndarray
    on: np.ndarray


def result_images(result, session, *, keypoints: bool) -> ResultImages:
    """:class:`ResultImages` of ``result`` (a :class:`~vimocap.results.TrackingResult`) on
    ``session`` (its loaded :class:`~vimocap.session.format.Session`); ``keypoints``: read them too.
    ValueError where none of the result's frame times is on the session's timeline."""
    from vimocap.session.inputs import InputConfig, load_inputs

    stored = dict(result.config.get("inputs", {}))
    fields = {f.name for f in dataclasses.fields(InputConfig)}
    cfg = InputConfig(**{k: v for k, v in stored.items() if k in fields})
    cfg = dataclasses.replace(cfg, step=1, need_imus=False, masks="files", edges="none", keypoints=keypoints)
    inputs = load_inputs(session, cfg)
    times = np.asarray(result.arrays["times"], dtype=np.float64)
    pos = np.clip(np.searchsorted(inputs.frame_times, times), 0, inputs.frames - 1)
    on = np.abs(inputs.frame_times[pos] - times) < 1e-6
    if not on.any():
        raise ValueError(f"{result.folder}: none of its frame times is on the session's timeline under the result's "
                         f"inputs (was the session's [sync] changed after tracking?)")
    return ResultImages(inputs, pos, on)
