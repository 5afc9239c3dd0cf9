"""Landmark sets of the detectors and the maps between them.

MediaPipe Pose gives 33 landmarks (:data:`vimocap.vision.keypoints.MEDIAPIPE_33`); COCO-17 is
a subset of them with the same meaning (nose, eyes, ears, shoulders, elbows, wrists, hips, knees,
ankles): :func:`mediapipe_to_coco17` selects it. ``"left"`` is the subject's left in both.

:func:`swap_names` renames MediaPipe's landmarks to the ``r_*`` / ``l_*`` names that
:func:`vimocap.vision.keypoint_swaps.correct_left_right_swaps` pairs (``left_foot_index`` is
``l_toe``, ``left_wrist`` ``l_hand``), with the arm and leg groups that flip together.
"""

from __future__ import annotations

import numpy as np

from vimocap.vision.keypoints import COCO_17, MEDIAPIPE_33

__all__ = ["COCO17_FROM_MEDIAPIPE", "mediapipe_to_coco17", "swap_names", "SWAP_LEGS", "SWAP_ARMS"]

#: Index into MEDIAPIPE_33 of each COCO-17 landmark, in COCO order.
COCO17_FROM_MEDIAPIPE = np.array([MEDIAPIPE_33.index(n) for n in COCO_17], dtype=np.int64)

#: Parts of :func:`swap_names` that flip together in a legs-only swap.
SWAP_LEGS = ("hip", "knee", "ankle", "heel", "toe")
#: Parts of :func:`swap_names` that flip together in an arms-only swap (the hand's landmarks too).
SWAP_ARMS = ("shoulder", "elbow", "hand", "pinky", "index", "thumb")

_PART = {"wrist": "hand", "foot_index": "toe"}


def mediapipe_to_coco17(keypoints) -> np.ndarray:
    """(..., 33, 3) MediaPipe keypoints -> (..., 17, 3) COCO-17 ones (the same points, COCO order)."""
    k = np.asarray(keypoints, dtype=np.float64)
    if k.ndim < 2 or k.shape[-2:] != (33, 3):
        raise ValueError(f"keypoints: expected (..., 33, 3) MediaPipe landmarks, got {k.shape}")
    return k[..., COCO17_FROM_MEDIAPIPE, :]


def swap_names(names=MEDIAPIPE_33) -> tuple[str, ...]:
    """The landmark names with ``left_``/``right_`` turned into ``l_``/``r_`` (and wrist -> hand, foot
    index -> toe), the naming of :mod:`vimocap.vision.keypoint_swaps`; names without a side stay."""
    out = []
    for n in names:
        for side, short in (("left_", "l_"), ("right_", "r_")):
            if n.startswith(side):
                part = n[len(side):]
                n = short + _PART.get(part, part)
                break
            if n.endswith("_" + side[:-1]):  # mouth_left
                n = short + n[: -len(side)]
                break
        out.append(n)
    if len(set(out)) != len(out):
        raise ValueError(f"names: two landmarks map to one name in {out}")
    return tuple(out)
