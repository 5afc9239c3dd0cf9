"""Whether a synthetic session hands any of its ground truth to the tracker (issue #20's rule).

A session made to measure the tracker as a user would run it names only what a user has: the
videos, the camera calibration, the IMU files and the subject's height. The synthesiser keeps the
true masks, keypoints and body model under ``ground_truth/``, and only the ``[ground_truth]``
section, read by the evaluation alone, names that folder. :func:`truth_inputs` lists every entry
that breaks the rule; :func:`check_no_truth_inputs` refuses such a session. ``vimocap demo`` and
``benchmarks/tracking.py --body human`` check their sessions with it before and after detection.
"""

from __future__ import annotations

from pathlib import Path

from vimocap.session.format import Session

__all__ = ["TruthInputError", "truth_inputs", "check_no_truth_inputs"]

#: The folder of a synthetic session that holds its ground truth.
GROUND_TRUTH_DIR = "ground_truth"


class TruthInputError(ValueError):
    """A session names ground truth as a tracker input (the message lists the entries)."""


def _session(session) -> Session:
    if isinstance(session, Session):
        return session
    from vimocap.session.io import load_session

    return load_session(session, check_calibration=False)


def _inputs(s: Session) -> list[tuple[str, str | None]]:
    """(field, path) of every file or folder the tracker may read."""
    out: list[tuple[str, str | None]] = []
    for c in s.cameras:
        out += [(f"cameras.{c.name}.{f}", getattr(c, f)) for f in ("video", "calibration", "masks", "keypoints")]
    out += [(f"imus.{e.name}.data", e.data) for e in s.imus]
    out += [("imu.orientations", s.imu_files.orientations), ("imu.raw", s.imu_files.raw),
            ("subject.model", s.subject.model)]
    return out


def truth_inputs(session, *, detected: bool = False) -> list[str]:
    """The entries of ``session`` (a :class:`Session` or its folder) through which ground truth
    reaches the tracker, each as ``"field = value"``:

    - any input (video, calibration, masks, keypoints, IMU file, body model) under ``ground_truth/``;
    - a subject model at all (a user's session has the subject's height, not their body);
    - before detection (``detected`` False), any masks or keypoints at all: the detector has not
      run yet, so they can only have come from the synthesiser.

    Empty where the session is clean."""
    s = _session(session)
    gt = (Path(s.folder) / GROUND_TRUTH_DIR).resolve() if s.folder is not None else None
    bad = []
    for name, value in _inputs(s):
        if value is None:
            continue
        under_truth = gt is not None and Path(s.path(value)).resolve().is_relative_to(gt)
        made_before_detect = not detected and name.endswith((".masks", ".keypoints"))
        if under_truth or made_before_detect or name == "subject.model":
            bad.append(f"{name} = {value}")
    return bad


def check_no_truth_inputs(session, *, detected: bool = False) -> dict:
    """:func:`truth_inputs` as a check: :class:`TruthInputError` naming every offending entry,
    else a record for a benchmark's report: ``named`` (each camera's masks and keypoints, None
    where not named), ``subject_model`` (None) and ``checked_after_detect``."""
    s = _session(session)
    bad = truth_inputs(s, detected=detected)
    if bad:
        raise TruthInputError(f"{s.folder}: ground truth reaches the tracker through {', '.join(bad)}")
    named = {f"{c.name}.{f}": getattr(c, f) for c in s.cameras for f in ("masks", "keypoints")}
    return {"named": named, "subject_model": None, "checked_after_detect": detected}
