"""The subject fitted once and kept as a body-model file (``vimocap subject SESSION``).

``vimocap track --subject auto`` fits the subject (its size, joint centres and surface shape,
:func:`vimocap.tracking.subject.fit_subject`) at the start of every run where the session names no
model. :func:`fit_session_subject` makes that same fit alone (the same frames, random stream and
shape space as the track with the same :class:`~vimocap.stages.track_config.TrackConfig`, so the
model equals the one a track would fit) and writes it as a body-model TOML; with ``use`` the
session's ``[subject] model`` then names it, so every later track, and the other recordings of
the same person that name the file, use it instead of fitting again.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import NamedTuple

from vimocap._files import write_atomic_text
from vimocap.body.model import BodyModel
from vimocap.stages.track_config import TrackConfig

log = logging.getLogger(__name__)

__all__ = ["SUBJECT_FILE", "SubjectReport", "fit_session_subject"]

#: Where :func:`fit_session_subject` writes the model by default, relative to the session folder.
SUBJECT_FILE = "subject/fitted.toml"


class SubjectReport(NamedTuple):
    """What :func:`fit_session_subject` did: ``path`` (the model file), ``model`` (the
    :class:`~vimocap.body.BodyModel`), ``details`` (the fit's, as a RESULT's ``details.subject``)
    and ``used`` (whether the session's ``[subject] model`` now names it)."""

    path: Path
    model: BodyModel
    details: dict
    used: bool


class _Target(NamedTuple):
    path: Path
    relative: str | None  # the path relative to the session folder, where it is inside it


def _target(folder: Path, out) -> _Target:
    path = Path(out) if out is not None else Path(SUBJECT_FILE)
    path = path if path.is_absolute() else folder / path
    if path.suffix != ".toml":
        raise ValueError(f"out: a body-model file ends in .toml, got {str(path)!r}")
    try:
        rel = path.resolve().relative_to(folder.resolve()).as_posix()
    except ValueError:
        rel = None
    return _Target(path, rel)


def fit_session_subject(folder, config: TrackConfig | None = None, *, out=None, use: bool = False,
                        overwrite: bool = False) -> SubjectReport:
    """Fit the subject of the session ``folder`` from its keypoints and masks as ``vimocap track``
    with ``config`` would (default :class:`TrackConfig`: its shape, inputs, seed and
    ``shape_space_exclude``) and write the model to ``out`` (a ``.toml`` path, relative to the
    session folder unless absolute; default :data:`SUBJECT_FILE`). use: name it in the session's
    ``[subject] model`` (the file must then lie inside the session folder). overwrite: replace an
    existing file at ``out``; otherwise that is an error, and nothing is written. ValueError where
    the session has no keypoints in every camera (run ``vimocap detect`` first)."""
    from vimocap.body.model_io import model_to_toml
    from vimocap.session.inputs import load_inputs
    from vimocap.session.io import load_session, update_subject_model
    from vimocap.stages.passes import fit_configured_subject, has_keypoints

    config = TrackConfig() if config is None else config
    if not isinstance(config, TrackConfig):
        raise ValueError(f"config: expected a TrackConfig, got {type(config).__name__}")
    session = load_session(folder)
    root = Path(folder) if session.folder is None else session.folder
    target = _target(root, out)
    if use and target.relative is None:
        raise ValueError(f"out: {target.path} is outside the session folder {root}; the session can name only a "
                         "file inside it (--use)")
    if target.path.exists() and not overwrite:
        raise ValueError(f"out: {target.path} exists; give another file or --overwrite to replace it")
    # the inputs of the track (its timeline: where the IMUs cover), so that the fit's frames are the track's
    inputs = load_inputs(session, config.inputs)
    if not has_keypoints(inputs):
        raise ValueError(f"{root}: fitting the subject needs 2D keypoints in every camera, two cameras or more "
                         f"(the cameras' 'keypoints' entries; run 'vimocap detect {root}' first)")
    fit = fit_configured_subject(inputs, config)  # the track's own fit: the same model
    target.path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic_text(target.path, model_to_toml(fit.model))
    log.info("subject fitted (%s) -> %s", config.tracker.shape, target.path)
    if use:
        update_subject_model(root, target.relative)
    return SubjectReport(target.path, fit.model, dict(fit.details), bool(use))
