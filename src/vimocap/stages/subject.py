"""The subject fitted once and kept as a body-model file (``vimocap subject SESSION``).

``vimocap track --subject auto`` fits the subject (its size, joint centres and surface shape,
:func:`vimocap.tracking.subject.fit_subject`) at the start of every run where the session names no
model. :func:`fit_session_subject` makes that same fit alone (the same frames, random stream and
shape space as the track with the same :class:`~vimocap.stages.track_config.TrackConfig`, so the
model equals the one a track would fit) and writes it as a body-model TOML; with ``use`` the
session's ``[subject] model`` then names it, so every later track, and the other recordings of
the same person that name the file, use it instead of fitting again.

:func:`refit_session_subject` fits the body surface again on a tracked RESULT's poses (``vimocap
subject SESSION --from RESULT``): the first fit sees the person only in poses fitted to the 2D
keypoints, and where those are a little off the surface that covers the masks best is a fuller one,
which every track then carries; on the tracked poses that bias is smaller (docs/benchmarks.md,
"The subject fitted again on the tracked poses").
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import NamedTuple

from vimocap._files import write_atomic_text
from vimocap.body.model import BodyModel
from vimocap.stages.track_config import TrackConfig

log = logging.getLogger(__name__)

__all__ = ["REFIT_FILE", "SUBJECT_FILE", "SubjectReport", "fit_session_subject", "refit_session_subject"]

#: Where :func:`fit_session_subject` writes the model by default, relative to the session folder.
SUBJECT_FILE = "subject/fitted.toml"
#: Where :func:`refit_session_subject` writes it by default (beside the first fit, which it does not replace).
REFIT_FILE = "subject/refitted.toml"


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


def _target(folder: Path, out, default: str = SUBJECT_FILE) -> _Target:
    path = Path(out) if out is not None else Path(default)
    path = path if path.is_absolute() else folder / path
    if path.suffix != ".toml":
        raise ValueError(f"out: a body-model file ends in .toml, got {str(path)!r}")
    try:
        rel = path.resolve().relative_to(folder.resolve()).as_posix()
    except ValueError:
        rel = None
    return _Target(path, rel)


def _prepare_target(root: Path, out, use: bool, overwrite: bool, default: str = SUBJECT_FILE) -> _Target:
    target = _target(root, out, default)
    if use and target.relative is None:
        raise ValueError(f"out: {target.path} is outside the session folder {root}; the session can name only a "
                         "file inside it (--use)")
    if target.path.exists() and not overwrite:
        raise ValueError(f"out: {target.path} exists; give another file or --overwrite to replace it")
    return target


def _write(root: Path, target: _Target, model: BodyModel, use: bool) -> None:
    from vimocap.body.model_io import model_to_toml
    from vimocap.session.io import update_subject_model

    target.path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic_text(target.path, model_to_toml(model))
    if use:
        update_subject_model(root, target.relative)


def fit_session_subject(folder, config: TrackConfig | None = None, *, out=None, use: bool = False,
                        overwrite: bool = False) -> SubjectReport:
    """Fit the subject of the session ``folder`` from its keypoints and masks as ``vimocap track``
    with ``config`` would (default :class:`TrackConfig`: its shape, inputs, seed and
    ``shape_space_exclude``) and write the model to ``out`` (a ``.toml`` path, relative to the
    session folder unless absolute; default :data:`SUBJECT_FILE`). use: name it in the session's
    ``[subject] model`` (the file must then lie inside the session folder). overwrite: replace an
    existing file at ``out``; otherwise that is an error, and nothing is written. ValueError where
    the session has no keypoints in every camera (run ``vimocap detect`` first)."""
    from vimocap.session.inputs import load_inputs
    from vimocap.session.io import load_session
    from vimocap.stages.passes import fit_configured_subject, has_keypoints

    config = TrackConfig() if config is None else config
    if not isinstance(config, TrackConfig):
        raise ValueError(f"config: expected a TrackConfig, got {type(config).__name__}")
    session = load_session(folder)
    root = Path(folder) if session.folder is None else session.folder
    target = _prepare_target(root, out, use, overwrite)
    # the inputs of the track (its timeline: where the IMUs cover), so that the fit's frames are the track's
    inputs = load_inputs(session, config.inputs)
    if not has_keypoints(inputs):
        raise ValueError(f"{root}: fitting the subject needs 2D keypoints in every camera, two cameras or more "
                         f"(the cameras' 'keypoints' entries; run 'vimocap detect {root}' first)")
    fit = fit_configured_subject(inputs, config)  # the track's own fit: the same model
    _write(root, target, fit.model, use)
    log.info("subject fitted (%s) -> %s", config.tracker.shape, target.path)
    return SubjectReport(target.path, fit.model, dict(fit.details), bool(use))


def refit_session_subject(folder, result, *, frames: int = 12, out=None, use: bool = False,
                          overwrite: bool = False) -> SubjectReport:
    """The body surface of the session ``folder`` fitted again on the poses of ``result`` (a
    RESULT folder or :class:`~vimocap.results.TrackingResult` of this session, tracked with
    ``--shape mesh``), and written as :func:`fit_session_subject` writes (``out``, default
    :data:`REFIT_FILE`; ``use``, ``overwrite`` the same).

    ``frames`` (>= 1) of the result's frames, evenly spread over it, against the session's masks
    at the result's working resolution: :func:`~vimocap.tracking.init.fit_surface_shape` from the
    mean shape at the session's height (the height fitted too where the session gives none), in
    the shape space the result was tracked in (its ``shape_space_exclude``); the joint angles carry
    over to the new skeleton. Nothing but the session's inputs and the result is read. ValueError:
    a result of another session or tracked with the capsules, a camera without masks, ``frames``
    below 1."""
    import numpy as np

    from vimocap.body.humanoid import standing_height
    from vimocap.body.surface import load_shape_space
    from vimocap.results.format import TrackingResult, load_result
    from vimocap.results.images import result_images
    from vimocap.session.io import load_session
    from vimocap.tracking.init import fit_surface_shape, surface_silhouette_iou
    from vimocap.vision.body_silhouettes import result_shape

    if not isinstance(frames, int | np.integer) or isinstance(frames, bool) or frames < 1:
        raise ValueError(f"frames: expected an integer >= 1, got {frames!r}")
    session = load_session(folder)
    root = Path(folder) if session.folder is None else session.folder
    res = result if isinstance(result, TrackingResult) else load_result(result)
    if res.session_path().resolve() != root.resolve():
        raise ValueError(f"result: {res.folder} was tracked on {res.session_path()}, not on the session {root}")
    if result_shape(res.config) != "mesh":
        raise ValueError(f"result: {res.folder} was tracked with the capsules; fitting the body surface again needs a "
                         "track with --shape mesh")
    missing = [c.name for c in session.cameras if c.masks is None]
    if not session.cameras or missing:
        raise ValueError(f"{root}: cameras without masks: {missing or 'no cameras'} (run 'vimocap detect {root}')")
    target = _prepare_target(root, out, use, overwrite, REFIT_FILE)
    # the result's frames by time on every frame of the window, the masks as the track read them
    inputs, pos, on_mask = result_images(res, session, keypoints=False)
    on = np.flatnonzero(on_mask)
    picked = on[np.unique(np.linspace(0, on.size - 1, min(frames, on.size)).round().astype(np.int64))]
    obs = [next(iter(inputs.observations(int(pos[k]), int(pos[k]) + 1))) for k in picked]
    poses = res.poses[picked]
    exclude = tuple(res.config.get("shape_space_exclude", ()) or ())
    space = load_shape_space(exclude=exclude)
    masks = np.stack([o.masks for o in obs])
    before = float(surface_silhouette_iou(res.model, inputs.cameras, poses, masks, space).mean())
    height = session.subject.height
    h0 = float(height) if height is not None else float(standing_height(res.model))
    model, iou = fit_surface_shape(h0, inputs.cameras, poses, obs, space=space, fit_height=height is None)
    _write(root, target, model, use)
    details = {"method": "refit", "result": str(res.folder), "frames": [int(k) for k in picked],
               "iou_fit_before": round(before, 4), "iou_fit": round(float(iou), 4),
               "height_m": round(float(standing_height(model)), 3),
               "surface_shape": [round(float(v), 3) for v in (model.surface_shape or ())],
               "surface_offset_m": round(model.surface_offset, 4),
               "surface_offset_m_before": round(res.model.surface_offset, 4), "shape_space": list(space.persons)}
    log.info("subject surface fitted again on %d tracked poses of %s: IoU %.3f -> %.3f, offset %.0f -> %.0f mm -> %s",
             len(picked), res.folder, before, iou, 1e3 * res.model.surface_offset, 1e3 * model.surface_offset,
             target.path)
    return SubjectReport(target.path, model, details, bool(use))
