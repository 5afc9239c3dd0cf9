"""The session folder: one capture's videos, IMU files, calibration and results, described by
``session.toml`` (see ``docs/session-format.md``).

- :mod:`vimocap.session.format`: the typed description (:class:`Session` and its entries).
- :mod:`vimocap.session.io`: :func:`load_session` (validates the TOML and the files),
  :func:`save_session` (atomic) and the in-place updates of the results sections.
- :mod:`vimocap.session.truth_inputs`: whether a synthetic session names any of its ground truth
  as a tracker input.
"""

from vimocap.session.format import (
    FORMAT_NAME,
    FORMAT_VERSION,
    IMU_FORMATS,
    SESSION_FILE,
    CalibrationResults,
    CameraEntry,
    GroundTruthFiles,
    ImuEntry,
    ImuFiles,
    Rates,
    Session,
    Subject,
    SyncResults,
)
from vimocap.session.io import (
    RESULT_SECTIONS,
    check_files,
    load_cameras,
    load_session,
    load_subject_model,
    save_session,
    session_from_dict,
    session_to_dict,
    session_to_toml,
    update_calibration,
    update_section,
    update_sync,
)
from vimocap.session.truth_inputs import TruthInputError, check_no_truth_inputs, truth_inputs

__all__ = [
    "FORMAT_NAME", "FORMAT_VERSION", "SESSION_FILE", "IMU_FORMATS",
    "Subject", "Rates", "CameraEntry", "ImuEntry", "ImuFiles", "SyncResults", "CalibrationResults",
    "GroundTruthFiles", "Session",
    "RESULT_SECTIONS", "load_session", "save_session", "session_to_dict", "session_from_dict", "session_to_toml",
    "update_section", "update_sync", "update_calibration", "check_files", "load_cameras", "load_subject_model",
    "TruthInputError", "truth_inputs", "check_no_truth_inputs",
]
