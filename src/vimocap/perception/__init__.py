"""Perception: person masks and 2D body keypoints from raw video.

- :mod:`vimocap.perception.mediapipe_pose`: the MediaPipe Pose detector (33 landmarks + person
  segmentation), offline, with the models its wheel ships (the ``detect`` extra).
- :mod:`vimocap.perception.background`: offline background subtraction (MOG2 / KNN) for static
  cameras without a detector.
- :mod:`vimocap.perception.masks`: masks over time (centred smoothing) and the subject's blobs.
- :mod:`vimocap.perception.landmarks`: MediaPipe -> COCO-17, the names the swap fix pairs.
- :mod:`vimocap.perception.imu_agreement`: whether a triangulated skeleton agrees with the
  IMU-posed segments (heading-free limb inclinations), the subject check's IMU test.

The session workflow (``vimocap detect``) is :mod:`vimocap.stages.detect`, a layer above.

The names below are loaded on first use (a detection worker imports only what it runs).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from vimocap._lazy import lazy_attributes

if TYPE_CHECKING:
    from vimocap.perception.background import OfflineBackgroundConfig, offline_background_masks
    from vimocap.perception.imu_agreement import imu_agreement, limb_segments
    from vimocap.perception.landmarks import mediapipe_to_coco17, swap_names
    from vimocap.perception.masks import keypoint_box, skeleton_region, smooth_masks, subject_mask
    from vimocap.perception.mediapipe_pose import DetectorUnavailable, MediaPipeConfig, MediaPipePose, PoseDetection

_WHERE = {**dict.fromkeys(("DetectorUnavailable", "MediaPipeConfig", "MediaPipePose", "PoseDetection"),
                          "vimocap.perception.mediapipe_pose"),
          **dict.fromkeys(("OfflineBackgroundConfig", "offline_background_masks"), "vimocap.perception.background"),
          **dict.fromkeys(("keypoint_box", "smooth_masks", "subject_mask", "skeleton_region"),
                          "vimocap.perception.masks"),
          **dict.fromkeys(("mediapipe_to_coco17", "swap_names"), "vimocap.perception.landmarks"),
          **dict.fromkeys(("imu_agreement", "limb_segments"), "vimocap.perception.imu_agreement")}

__all__ = [
    "DetectorUnavailable", "MediaPipeConfig", "MediaPipePose", "PoseDetection",
    "OfflineBackgroundConfig", "offline_background_masks",
    "keypoint_box", "smooth_masks", "subject_mask", "skeleton_region", "mediapipe_to_coco17", "swap_names",
    "imu_agreement", "limb_segments",
]


__getattr__ = lazy_attributes(__name__, _WHERE, globals())
