"""Calibration: cameras (intrinsics, extrinsics), the IMU world frame ``R_WI`` and sensor offsets ``R_BS``.

- :mod:`vimocap.calibration.cameras`: checkerboard intrinsics with outlier rejection; extrinsics
  from a board or from scene points of known coordinates.
- :mod:`vimocap.calibration.imu_world`: ``R_WI`` (tilt from gravity, heading / full rotation from
  frames of known pose, or jointly with ``R_BS``) and ``R_BS`` from a calibration pose.
- :mod:`vimocap.calibration.survey`: a scene survey (marks of measured position clicked in each
  camera), the extrinsics from it.
- :mod:`vimocap.calibration.refine`: a calibrated rig's camera orientations refined from 2D
  keypoints of the subject.
"""

from vimocap.calibration.cameras import (
    Checkerboard,
    DetectionOptions,
    DroppedImage,
    ExtrinsicsResult,
    IntrinsicsOptions,
    IntrinsicsResult,
    calibrate_intrinsics,
    calibrate_intrinsics_from_corners,
    canonical_corner_order,
    collect_images,
    detect_checkerboard,
    extrinsics_from_board,
    extrinsics_from_points,
    is_video,
    read_video_frames,
    view_reprojection_rms,
)
from vimocap.calibration.imu_world import (
    HandEyeFit,
    HeadingFit,
    RotationFit,
    TiltFit,
    estimate_R_BS,
    estimate_R_WI,
    estimate_R_WI_and_R_BS,
    heading_from_directions,
    rotation_mean,
    tilt_from_gravity,
    wahba,
)
from vimocap.calibration.survey import Survey, extrinsics_from_survey, read_survey, write_survey
from vimocap.calibration.refine import RotationRefinement, leave_one_out_errors, refine_camera_rotations

__all__ = [
    "Survey",
    "read_survey",
    "write_survey",
    "extrinsics_from_survey",
    "Checkerboard",
    "DetectionOptions",
    "DroppedImage",
    "ExtrinsicsResult",
    "IntrinsicsOptions",
    "IntrinsicsResult",
    "calibrate_intrinsics",
    "calibrate_intrinsics_from_corners",
    "canonical_corner_order",
    "collect_images",
    "detect_checkerboard",
    "extrinsics_from_board",
    "extrinsics_from_points",
    "read_video_frames",
    "is_video",
    "view_reprojection_rms",
    "HandEyeFit",
    "HeadingFit",
    "heading_from_directions",
    "RotationFit",
    "TiltFit",
    "estimate_R_BS",
    "estimate_R_WI",
    "estimate_R_WI_and_R_BS",
    "rotation_mean",
    "RotationRefinement",
    "refine_camera_rotations",
    "leave_one_out_errors",
    "tilt_from_gravity",
    "wahba",
]
