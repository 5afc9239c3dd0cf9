"""Tracking results on disk: the RESULT folder of ``vimocap track`` (:mod:`vimocap.results.format`)."""

from vimocap.results.format import (
    ARRAYS_FILE,
    MODEL_FILE,
    RESULT_FILE,
    RESULT_FORMAT,
    RESULT_VERSION,
    TrackingResult,
    load_result,
    save_result,
    write_atomic_bytes,
)

__all__ = ["ARRAYS_FILE", "MODEL_FILE", "RESULT_FILE", "RESULT_FORMAT", "RESULT_VERSION", "TrackingResult",
           "load_result", "save_result", "write_atomic_bytes"]

from vimocap.results.build import build_result, truth_result, virtual_sensor_orientations  # noqa: E402

__all__ += ["build_result", "truth_result", "virtual_sensor_orientations"]

from vimocap.results.smooth import SmoothConfig, loess_weights, smooth_poses, smooth_result, smooth_result_folder  # noqa: E402

__all__ += ["SmoothConfig", "loess_weights", "smooth_poses", "smooth_result", "smooth_result_folder"]
