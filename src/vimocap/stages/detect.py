"""``vimocap detect``: person masks and 2D keypoints of every camera of a session, from its video.

Per camera (in parallel processes, one camera each, up to the machine's cores), every decoded
frame goes through the detector:

- ``mediapipe`` (:class:`~vimocap.perception.mediapipe_pose.MediaPipePose`): 33 landmarks and a
  person probability; the masks are smoothed centred in time
  (:func:`~vimocap.perception.masks.smooth_masks`) and cut to the blobs of the subject
  (:func:`~vimocap.perception.masks.subject_mask`, the box of the frame's keypoints);
- ``background`` (:func:`~vimocap.perception.background.offline_background_masks`): masks only,
  for static cameras without a detector.

Written into the session folder, in the formats the session reads: ``masks/<camera>/NNNNNN.png``
(1-bit greyscale, full resolution, one per decoded frame; each file atomic) and ``keypoints/<camera>.json``
(MediaPipe's 33-landmark JSON, :func:`vimocap.vision.keypoints.read_mediapipe_json`). While a
camera runs, ``detect/<camera>.jsonl`` holds one line per finished frame (its mask is on disk
before its line is written): an interrupted camera resumes after its last line; a finished one
ends with a ``done`` line and is skipped on the next run (``overwrite`` redoes it).

Then, across cameras (needs a ``[sync]`` section and 3 or more cameras with keypoints), once for
every consumer of the keypoints:

- the subject: in each frame each view's keypoints are checked against the triangulation of the
  others; a view whose detector is on someone else (its keypoints reproject more than
  ``consistency`` times the person's size away) is detected again in a crop around where the
  others see the subject; if that fails its keypoints are dropped for the frame and its mask
  cut to the subject's projected region;
- missed views: a view where the detector found nobody while two or more others see the subject
  (MediaPipe's detector sees the whole frame at 224 px, so a person a third of the frame's height
  or less is often missed) is detected again in a crop around where the others see the subject,
  and kept where its keypoints agree with their triangulation;
- the subject against the IMUs (where the session has them, with ``[sync] imu_offset``): frames
  whose views triangulate consistently but whose limbs' inclinations disagree with the IMU-posed
  segments by more than ``imu_disagreement_deg`` (:mod:`vimocap.perception.imu_agreement`,
  heading-free) show someone else in every view; each view is detected again with that person's
  box blanked out, and the new detections are kept where three or more views triangulate
  consistently and agree with the IMUs, else the frame's keypoints are dropped;
- left/right swaps of the detector undone (:func:`vimocap.vision.keypoint_swaps.correct_left_right_swaps_frames`).

Finally each camera's entry in ``session.toml`` names its ``masks`` and ``keypoints``, and
``[metadata.detection.<camera>]`` records the provenance (detector, version, thresholds, date,
frames, detections, swaps, re-detections and the IMU check's), in one atomic update.
"""

from __future__ import annotations

import datetime
import itertools
import json
import logging
import os
import shutil
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from vimocap._files import write_atomic_text
from vimocap._validate import check_bool, check_choice, check_int, check_number, check_unique_names
from vimocap.perception.background import OfflineBackgroundConfig
from vimocap.perception.imu_agreement import MEDIAPIPE_MIRROR, LimbSegments, imu_agreement, limb_segments
from vimocap.perception.landmarks import SWAP_ARMS, SWAP_LEGS, swap_names
from vimocap.perception.masks import SubjectCut, subject_from_keypoints, subject_mask
from vimocap.perception.mediapipe_pose import DetectorUnavailable, MediaPipeConfig, MediaPipePose, check_models
from vimocap.perception.video_detect import (
    MASKS_MARKER,
    CameraJob,
    frame_count,
    init_worker,
    keypoint_array,
    keypoint_list,
    mask_path,
    read_state,
    run_camera,
    worker,
    write_mask,
)
from vimocap.session.format import Session
from vimocap.session.io import load_cameras, load_session, load_subject_model, update_cameras
from vimocap.session.timing import camera_frame_numbers
from vimocap.vision.camera import triangulate
from vimocap.vision.keypoint_swaps import correct_left_right_swaps_frames
from vimocap.vision.keypoints import MEDIAPIPE_33
from vimocap.vision.observations import choose_alignment, fit_camera_to_image, read_mask, read_video_frames

log = logging.getLogger(__name__)

__all__ = ["DETECTORS", "DetectConfig", "CameraDetection", "DetectReport", "detect_session", "cameras_to_detect",
           "resolve_detector"]

#: Detector names of ``vimocap detect --detector``.
DETECTORS = ("auto", "mediapipe", "background")
_STATE_DIR = "detect"


@dataclass(frozen=True)
class DetectConfig:
    """detector: ``"mediapipe"``, ``"background"`` or ``"auto"`` (MediaPipe where installed, else
    background subtraction, logged). mask_threshold: person probability above which a pixel is the
    person. min_confidence: keypoints below it are not used by the subject check and the swap fix
    (they are kept in the file with their confidence). box_margin, clip_margin: the subject's
    keypoint box grown by these fractions of its size: blobs reaching into the first are the
    subject's, cut to the second. consistency: a view is off the subject where its keypoints lie
    more than this fraction of the person's size (box diagonal) from the others' triangulation
    (median over landmarks). skeleton_radius: the mask is cut to the pixels within this fraction of
    the box diagonal from the keypoints' skeleton (a person touching the subject; 0: no cut).
    imu_disagreement_deg: where the session has synchronised IMUs, frames whose triangulated limbs'
    inclinations differ from the IMU-posed segments' by more than this (median over segments,
    degrees) are someone else in every view: detected again with that person blanked out (None: no
    IMU check). find_missed: look for the subject in a crop where a view has no person but the others
    see them (the module docstring). workers: processes (None: the machine's cores, at most one per
    camera)."""

    detector: str = "auto"
    mask_threshold: float = 0.5
    min_confidence: float = 0.5
    box_margin: float = 0.1
    clip_margin: float = 0.35
    consistency: float = 0.15
    skeleton_radius: float = 0.08
    imu_disagreement_deg: float | None = 30.0
    find_missed: bool = True
    workers: int | None = None
    mediapipe: MediaPipeConfig = field(default_factory=MediaPipeConfig)
    background: OfflineBackgroundConfig = field(default_factory=OfflineBackgroundConfig)

    def __post_init__(self) -> None:
        check_choice(self.detector, "detector", DETECTORS)
        for name in ("mask_threshold", "min_confidence"):
            check_number(getattr(self, name), name, 0.0, 1.0, high_open=True)
        for name in ("box_margin", "clip_margin", "consistency", "skeleton_radius"):
            check_number(getattr(self, name), name, 0.0, 5.0)
        check_number(self.imu_disagreement_deg, "imu_disagreement_deg", 0.0, 180.0, low_open=True, optional=True)
        check_bool(self.find_missed, "find_missed")
        check_int(self.workers, "workers", 1, optional=True)


@dataclass
class CameraDetection:
    """One camera's outcome: frames decoded, frames with a person, the frames without one, seconds
    spent (0 where skipped), the files written (session-relative), and what the cross-camera step
    changed (frames with swapped labels, frames re-detected in a crop, frames whose keypoints were
    dropped; frames where every view was on someone else by the IMUs, and those of them detected
    again on the subject; frames where the detector had found nobody and a crop where the other
    views see the subject found them, no longer in ``missed_frames``)."""

    name: str
    frames: int
    detected: int
    missed_frames: list[int]
    seconds: float
    masks: str
    keypoints: str | None
    skipped: bool = False
    swapped_frames: list[int] = field(default_factory=list)
    redetected_frames: list[int] = field(default_factory=list)
    dropped_frames: list[int] = field(default_factory=list)
    imu_rejected_frames: list[int] = field(default_factory=list)
    imu_redetected_frames: list[int] = field(default_factory=list)
    found_frames: list[int] = field(default_factory=list)


@dataclass
class DetectReport:
    """detector and version used; cameras: per camera :class:`CameraDetection`; seconds: wall time;
    stage_seconds: its parts (``cameras``: the per-camera detection in the worker processes,
    ``across_cameras``: the subject check and swap fix, ``files``: keypoint files and session.toml)."""

    detector: str
    version: str
    cameras: list[CameraDetection]
    seconds: float
    stage_seconds: dict[str, float] = field(default_factory=dict)

    @property
    def fps(self) -> float:
        n = sum(c.frames for c in self.cameras if not c.skipped)
        return n / self.seconds if self.seconds > 0 else 0.0


# ---------------------------------------------------------------------------------------------- choices
def resolve_detector(name: str) -> tuple[str, str]:
    """(detector, version) for ``name``; ``"auto"`` falls back to background subtraction, logged, where
    MediaPipe is not installed. DetectorUnavailable for ``"mediapipe"`` without it."""
    if name in ("auto", "mediapipe"):
        try:
            check_models()
            from vimocap.perception.mediapipe_pose import mediapipe_version

            return "mediapipe", mediapipe_version()
        except DetectorUnavailable as exc:
            if name == "mediapipe":
                raise
            log.warning("%s; falling back to background subtraction (masks only, no keypoints)", exc)
    return "background", f"opencv {cv2.__version__}"


def cameras_to_detect(session: Session) -> list[str]:
    """The cameras that have neither masks nor keypoints (what ``vimocap track`` detects first)."""
    return [c.name for c in session.cameras if c.masks is None and c.keypoints is None]


def _job(name: str, video: str, masks: str, state: str, detector: str, config: DetectConfig) -> CameraJob:
    """One camera's job, with the parts of the configuration its worker needs."""
    return CameraJob(name, video, masks, state, detector, config.mask_threshold, _cut(config), config.mediapipe,
                     config.background)


def _cut(config: DetectConfig) -> SubjectCut:
    return SubjectCut(config.box_margin, config.clip_margin, config.skeleton_radius)


def _consistent_views_frames(cams, kp: np.ndarray, min_conf: float, limit: float) -> list[list]:
    """Per frame of kp (F, C, L, 3), per view: None (fine, or too few points to judge) or, where the
    view's keypoints are off the subject, (lo, hi, error, size, projected): the extent (2,) x 2 of the
    subject as the other views triangulate it, projected into this view, the median error and the
    extent's diagonal (pixels), and the projected landmarks (L, 2) (NaN where not triangulated).

    Each view is compared with the triangulation of every pair of the other views and judged by
    the pair it agrees with best (one view on someone else spoils the pairs it is in, not the
    others). With three views each has one pair: only the view that disagrees most is flagged.
    All frames are triangulated at once, pair by pair."""
    F, C, L = kp.shape[:3]
    good = np.isfinite(kp[..., :2]).all(axis=-1) & (kp[..., 2] >= min_conf)  # (F, C, L)
    usable = good.sum(axis=-1) >= 6  # (F, C)
    best_err = np.full((F, C), np.inf)
    best_proj = np.full((F, C, L, 2), np.nan)  # the best pair's projection, NaN where it triangulates nothing
    for a, b in itertools.combinations(range(C), 2):  # each pair triangulated once, judged by the other views
        use = good[:, a] & good[:, b]  # (F, L)
        ok = usable[:, a] & usable[:, b] & (use.sum(axis=-1) >= 6)
        if not ok.any():
            continue
        uv = np.where(use[:, None, :, None], kp[:, [a, b], :, :2], np.nan)  # (F, 2, L, 2)
        X = triangulate([cams[a], cams[b]], np.moveaxis(uv, 1, 2))  # (F, L, 3), NaN where not used
        for c in range(C):
            if c in (a, b):
                continue
            seen = good[:, c] & use
            proj = np.where(use[..., None], cams[c].project_numpy(X), np.nan)  # (F, L, 2)
            d = np.where(seen, np.linalg.norm(proj - kp[:, c, :, :2], axis=-1), np.nan)
            judge = ok & (seen.sum(axis=-1) >= 3)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows of frames not judged
                err = np.nanmedian(np.where(judge[:, None], d, np.nan), axis=-1)
            # a seen point that does not project (behind the view) leaves the pair without a verdict
            err[(seen & ~np.isfinite(proj[..., 0])).any(axis=-1)] = np.nan
            better = judge & np.isfinite(err) & (err < best_err[:, c])
            best_err[better, c] = err[better]
            best_proj[better, c] = proj[better]
    out: list[list] = []
    for f in range(F):
        judged: list = [None] * C
        for c in range(C):
            if not np.isfinite(best_err[f, c]):
                continue
            proj = best_proj[f, c]
            lo, hi = np.nanmin(proj, axis=0), np.nanmax(proj, axis=0)
            size = float(np.hypot(*(hi - lo)))
            if size > 0 and best_err[f, c] > limit * size:
                judged[c] = (lo, hi, float(best_err[f, c]), size, proj.copy())
        flagged = [c for c in range(C) if judged[c] is not None]
        if C == 3 and len(flagged) > 1:
            worst = max(flagged, key=lambda c: judged[c][2] / judged[c][3])
            judged = [judged[c] if c == worst else None for c in range(C)]
        out.append(judged)
    return out


def _frames_of(video, wanted):
    """(frame number, BGR frame) of the ``wanted`` frame numbers (a set or dict) of ``video``, in
    order; the decoding stops after the last of them (a few re-detections in an hour of video do
    not decode all of it)."""
    if not wanted:
        return
    last = max(wanted)
    for f, frame in enumerate(read_video_frames(video)):
        if f in wanted:
            yield f, frame
        if f >= last:
            return


def _crops_of(session, name: str, todo: dict, config: DetectConfig):
    """For each frame of ``todo`` ({camera frame: (lo, hi, ...)}, the subject's extent (2,) x 2
    first) in camera ``name``'s video, in order: (frame, (H, W), keypoints, probability), the
    detector on the crop around that extent (:func:`_crop_detect`; None, None where it finds nobody)."""
    with MediaPipePose(config.mediapipe, static=True) as det:
        for f, frame in _frames_of(session.path(session.camera(name).video), todo):
            kp, prob = _crop_detect(det, frame, todo[f][0], todo[f][1], 0.25)
            yield f, frame.shape[:2], kp, prob


def _crop_detect(det: MediaPipePose, frame: np.ndarray, lo, hi, margin: float):
    """The detector on the crop around (lo, hi) (pixels) grown by ``margin``: keypoints (33, 3) and the
    probability in full-frame pixels."""
    H, W = frame.shape[:2]
    pad = margin * float(np.max(hi - lo))
    x0, y0 = int(max(0, np.floor(lo[0] - pad))), int(max(0, np.floor(lo[1] - pad)))
    x1, y1 = int(min(W, np.ceil(hi[0] + pad) + 1)), int(min(H, np.ceil(hi[1] + pad) + 1))
    if x1 - x0 < 16 or y1 - y0 < 16:
        return None, None
    d = det.detect(np.ascontiguousarray(frame[y0:y1, x0:x1]))
    if not d.found:
        return None, None
    kp = d.keypoints.copy()
    kp[:, 0] += x0
    kp[:, 1] += y0
    prob = np.zeros((H, W), dtype=np.float32)
    prob[y0:y1, x0:x1] = d.probability
    return kp, prob


def _across_cameras(session: Session, names: list[str], tracks: dict[str, np.ndarray], results: dict,
                    config: DetectConfig, folder: Path) -> None:
    """The subject check and the swap fix over the cameras ``names`` (their tracks (N, 33, 3) are
    changed in place, their masks rewritten where a view was off the subject)."""
    if session.sync is None and len(session.cameras) > 1:
        log.warning("%s: no [sync] section: the cameras' keypoints are not checked against each other and their "
                    "left/right swaps are left to the tracker (run 'vimocap sync' before 'vimocap detect')", folder)
        return
    all_names = list(session.camera_names)
    if len(names) < 3:
        log.info("fewer than 3 cameras with keypoints: no cross-camera subject check or swap fix")
        return
    cams_all = {c.name: c for c in load_cameras(session)}
    sizes = {n: results[n]["size"] for n in names}
    ref = session.sync.reference if session.sync is not None else all_names[0]
    n_ref = np.arange(len(tracks[ref])) if ref in tracks else np.arange(min(len(t) for t in tracks.values()))
    fps_ref = session.camera(ref).fps
    drift = session.sync.camera_drifts.get(ref, 0.0) if session.sync is not None else 0.0
    offset = session.sync.camera_offsets.get(ref, 0.0) if session.sync is not None else 0.0
    t = n_ref * (1.0 + drift) / fps_ref + offset
    by_cam = camera_frame_numbers(session, t, n_ref)
    frames = np.stack([by_cam[n] for n in names], axis=1)
    ok = np.all((frames >= 0) & (frames < np.array([len(tracks[n]) for n in names])), axis=1)
    frames, t_rows = frames[ok], t[ok]
    if frames.shape[0] == 0:
        log.warning("no frame is seen by every camera with keypoints: no cross-camera step")
        return
    cams = [cams_all[n] for n in names]
    align = ["left"] * len(names)
    if any(tuple(sizes[n]) != cams_all[n].size for n in names):
        sample = frames[:: max(1, frames.shape[0] // 10)]
        kp_sample = [np.stack([tracks[n][f[c]] for c, n in enumerate(names)]) for f in sample]
        align, _ = choose_alignment(cams, [sizes[n] for n in names], kp_sample, min_confidence=config.min_confidence)
    fitted = [fit_camera_to_image(c, sizes[n], align[i]) for i, (n, c) in enumerate(zip(names, cams))]
    snames = swap_names(MEDIAPIPE_33)

    def fix_swaps(rows) -> None:
        if len(rows) == 0:
            return
        kps = np.stack([np.stack([tracks[n][row[c]] for c, n in enumerate(names)]) for row in rows])
        fixed, flips = correct_left_right_swaps_frames(fitted, kps, snames, min_confidence=config.min_confidence,
                                                       legs=SWAP_LEGS, arms=SWAP_ARMS)
        for f, row in enumerate(rows):
            for c, n in enumerate(names):
                if flips[f, c].any():
                    tracks[n][row[c]] = fixed[f, c]
                    results[n]["swapped"].append(int(row[c]))

    # swaps first: a view with its left and right exchanged is the subject, only mislabelled
    fix_swaps(frames)
    off: dict[str, dict[int, tuple]] = {n: {} for n in names}
    kps = np.stack([np.stack([tracks[n][row[c]] for c, n in enumerate(names)]) for row in frames])
    for row, views in zip(frames, _consistent_views_frames(fitted, kps, config.min_confidence, config.consistency)):
        for c, bad in enumerate(views):
            if bad is not None:
                off[names[c]][int(row[c])] = bad
    _redetect(session, names, tracks, results, off, fitted, config, folder)
    found_rows = _find_missed(session, names, tracks, results, frames, fitted, config, folder)
    imu_rows = _imu_subject(session, names, tracks, results, frames, t_rows, fitted, config, folder)
    again = [row for i, row in enumerate(frames)
             if i in imu_rows or i in found_rows or any(int(row[c]) in off[n] for c, n in enumerate(names))]
    fix_swaps(again)
    for n in names:
        results[n]["swapped"] = sorted(set(results[n]["swapped"]))
        if results[n]["swapped"]:
            log.info("camera %s: left/right swaps undone in %d frames", n, len(results[n]["swapped"]))


def _redetect(session, names, tracks, results, off, fitted, config: DetectConfig, folder: Path) -> None:
    """Views off the subject: detect again in a crop around where the others see the subject; where
    that fails, drop the frame's keypoints and cut its mask to that region."""
    for _c, n in enumerate(names):
        todo = off[n]
        if not todo:
            continue
        log.info("camera %s: the detector is off the subject in %d frames: detecting again where the other views "
                 "see the subject", n, len(todo))
        mask_dir = folder / "masks" / n
        for f, (H, W), kp, prob in _crops_of(session, n, todo, config):
            lo, hi, _, size, proj = todo[f]
            clip = _box(lo, hi, size, config.clip_margin, (W, H))
            # the crop's detection must agree with the others' triangulation
            if kp is not None and _agrees(kp, proj, size, config):
                tracks[n][f] = kp
                mask = subject_from_keypoints(prob > config.mask_threshold, kp, _cut(config)) & _box_mask(clip, (W, H))
                results[n]["redetected"].append(f)
            else:
                tracks[n][f] = keypoint_array(None)
                mask = subject_mask(read_mask(mask_path(mask_dir, f)), _box(lo, hi, size, 0.0, (W, H)), clip)
                results[n]["dropped"].append(f)
            write_mask(mask_dir, f, mask)


def _agrees(kp: np.ndarray, proj: np.ndarray, size: float, config: DetectConfig) -> bool:
    """Whether a view's keypoints kp (33, 3) lie within ``config.consistency`` of the person's size
    (pixels) from the other views' triangulation projected into it, proj (33, 2) (NaN where not
    triangulated): the median over the landmarks both have, at least three, in the keypoints'
    labelling or with left and right exchanged (a detection facing the wrong way is still the
    subject; the swap fix relabels it after)."""
    use = np.isfinite(proj[:, 0]) & np.isfinite(kp[:, 0]) & (kp[:, 2] >= config.min_confidence)
    if use.sum() < 3:
        return False
    swapped = kp[MEDIAPIPE_MIRROR]
    err = min(float(np.median(np.linalg.norm(k[use, :2] - proj[use], axis=-1))) for k in (kp, swapped))
    return err <= config.consistency * size


def _missed_views_frames(cams, kp: np.ndarray, min_conf: float, image_sizes) -> list[list]:
    """Per frame of kp (F, C, L, 3), per view: None, or where the view has fewer than 6 landmarks at
    ``min_conf`` (the detector found nobody) while two or more other views have 6 or more, and
    their triangulation projects 6 or more landmarks into the view's image (w, h) of
    ``image_sizes``: (lo, hi, size, projected), the extent (2,) x 2 of the subject projected into
    the view, its diagonal (pixels) and the projected landmarks (L, 2), NaN where not triangulated."""
    F, C = kp.shape[:2]
    good = np.isfinite(kp[..., :2]).all(axis=-1) & (kp[..., 2] >= min_conf)  # (F, C, L)
    usable = good.sum(axis=-1) >= 6  # (F, C)
    out: list[list] = [[None] * C for _ in range(F)]
    for c in range(C):
        others = [o for o in range(C) if o != c]
        rows = np.flatnonzero(~usable[:, c] & (usable[:, others].sum(axis=1) >= 2))
        if rows.size == 0:
            continue
        sub = kp[rows][:, others].copy()  # (R, C - 1, L, 3)
        sub[~usable[rows][:, others], :, 2] = 0.0  # a view with a few stray points adds none
        X = _triangulated([cams[o] for o in others], sub, min_conf)  # (R, L, 3), NaN where < 2 views
        proj = cams[c].project_numpy(X)  # (R, L, 2), NaN behind the view
        w, h = image_sizes[c]
        for k, f in enumerate(rows):
            p = proj[k]
            ok = np.isfinite(p).all(axis=-1)
            inside = ok & (p[:, 0] >= 0) & (p[:, 0] <= w - 1) & (p[:, 1] >= 0) & (p[:, 1] <= h - 1)
            if inside.sum() < 6:
                continue
            lo, hi = p[ok].min(axis=0), p[ok].max(axis=0)
            out[f][c] = (lo, hi, float(np.hypot(*(hi - lo))), np.where(ok[:, None], p, np.nan))
    return out


def _find_missed(session, names, tracks, results, frames: np.ndarray, fitted, config: DetectConfig,
                 folder: Path) -> set[int]:
    """Views where the detector found nobody while the others see the subject, in the rows of
    ``frames`` (F, C) (the reference frames every camera has): detected again in a crop around
    where the others see them (MediaPipe's detector sees the whole frame at 224 px and often misses
    a person a third of its height or less; in a crop of their size it sees them at its full
    input). A detection is kept where its keypoints agree with the others' triangulation
    (:func:`_agrees`), its mask the crop's cut to the subject; elsewhere the view stays as it was.
    Returns the rows changed."""
    if not config.find_missed:
        return set()
    kps = np.stack([np.stack([tracks[n][row[c]] for c, n in enumerate(names)]) for row in frames])
    sizes = [results[n]["size"] for n in names]
    flags = _missed_views_frames(fitted, kps, config.min_confidence, sizes)
    changed: set[int] = set()
    for c, n in enumerate(names):
        todo: dict[int, tuple] = {}  # camera frame -> the flag of its first row
        for r, views in enumerate(flags):
            if views[c] is not None:
                todo.setdefault(int(frames[r, c]), views[c])
        if not todo:
            continue
        log.info("camera %s: nobody detected in %d frames where the other views see the subject: looking in a crop "
                 "around them", n, len(todo))
        mask_dir = folder / "masks" / n
        found = []
        for f, (H, W), kp, prob in _crops_of(session, n, todo, config):
            lo, hi, size, proj = todo[f]
            if kp is None or not _agrees(kp, proj, size, config):
                continue
            tracks[n][f] = kp
            clip = _box(lo, hi, size, config.clip_margin, (W, H))
            write_mask(mask_dir, f, subject_from_keypoints(prob > config.mask_threshold, kp, _cut(config))
                       & _box_mask(clip, (W, H)))
            found.append(f)
        results[n]["found"] = found
        found_set = set(found)
        changed.update(int(r) for r in np.flatnonzero(np.isin(frames[:, c], found)))  # every row showing them
        results[n]["missed"] = [f for f in results[n]["missed"] if f not in found_set]
        log.info("camera %s: the subject found in a crop in %d of those %d frames", n, len(found), len(todo))
    return changed


def _imu_orientations(session: Session, t: np.ndarray):
    """(limbs, R_IS (F, n, 3, 3), R_BS (n, 3, 3), R_WI or None) of the sensors on limbs the keypoints
    show, at the reference times ``t`` (F,) (NaN outside a sensor's recording); None, logged, where
    the session has no IMUs, no ``[sync] imu_offset`` or no sensor on such a limb."""
    if not session.imus:
        log.debug("no IMUs: the subject is not checked against them")
        return None
    if session.sync is None or session.sync.imu_offset is None:
        log.debug("no [sync] imu_offset: the subject is not checked against the IMUs (run 'vimocap sync' first)")
        return None
    from vimocap.session.inputs import orientations_at, read_sensor_recordings  # (its imports are not the workers')

    limbs = limb_segments(load_subject_model(session), [e.segment for e in session.imus])
    R_BS_all = [session.R_BS(e.name) for e in session.imus]
    keep = np.array([R_BS_all[i] is not None for i in limbs.sensors], dtype=bool)
    if not keep.any():
        log.debug("no IMU on a thigh, shank, foot, upper arm or forearm with an R_BS: no IMU subject check")
        return None
    limbs = LimbSegments(limbs.sensors[keep], tuple(g for g, k in zip(limbs.segments, keep) if k), limbs.axis_B[keep],
                         limbs.proximal[keep], limbs.distal[keep])
    try:
        recs = read_sensor_recordings(session)
    except (OSError, ValueError) as exc:
        log.warning("the IMU files could not be read (%s): the subject is not checked against the IMUs", exc)
        return None
    ref = session.sync.reference
    window = (1.0 + session.sync.camera_drifts.get(ref, 0.0)) / session.camera(ref).fps
    R_IS = orientations_at([recs[i] for i in limbs.sensors], session.sync.imu_offset, t, window)
    R_BS = np.stack([np.asarray(R_BS_all[i], dtype=np.float64) for i in limbs.sensors])
    cal = session.calibration
    R_WI = None if cal is None or cal.R_WI is None else np.asarray(cal.R_WI, dtype=np.float64)
    return limbs, R_IS, R_BS, R_WI


def _triangulated(fitted, kps: np.ndarray, min_conf: float) -> np.ndarray:
    """The landmarks (F, L, 3) in W triangulated from kps (F, C, L, 3), each from the views that see it."""
    good = np.isfinite(kps[..., :2]).all(axis=-1) & (kps[..., 2] >= min_conf)
    uv = np.where(good[..., None], kps[..., :2], np.nan)
    return triangulate(fitted, np.moveaxis(uv, 1, 2))


def _imu_subject(session, names, tracks, results, frames: np.ndarray, t: np.ndarray, fitted, config: DetectConfig,
                 folder: Path) -> set[int]:
    """The subject against the IMUs: rows of ``frames`` (F, C) (camera frames at reference times
    ``t``) whose views' triangulation disagrees with the IMU-posed limbs by more than
    ``config.imu_disagreement_deg`` (:func:`~vimocap.perception.imu_agreement.imu_agreement`) are
    someone else in every view. Each view of such a row is detected again with that person's box
    blanked out; the new detections replace the row's keypoints and masks where at least three
    views find a person who triangulates consistently and agrees with the IMUs (views that do not
    are dropped, their masks cut to where the others see the subject); elsewhere the row's
    keypoints are dropped and the other person's box cut out of its masks. Returns the rows changed."""
    if config.imu_disagreement_deg is None:
        return set()
    imus = _imu_orientations(session, t)
    if imus is None:
        return set()
    limbs, R_IS, R_BS, R_WI = imus
    thr = float(np.radians(config.imu_disagreement_deg))

    def agreement(kps: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X = _triangulated(fitted, kps, config.min_confidence)
        err = imu_agreement(X, R, R_BS, limbs.axis_B, limbs.proximal, limbs.distal, R_WI=R_WI,
                            mirror=MEDIAPIPE_MIRROR, min_segments=2)
        return X, err

    kps = np.stack([np.stack([tracks[n][row[c]] for c, n in enumerate(names)]) for row in frames])
    X, err = agreement(kps, R_IS)
    judged = np.isfinite(err)
    bad = np.flatnonzero(judged & (err > thr))
    if judged.any():
        log.info("IMU subject check: %d of %d frames judged by %d IMUs, %d disagree by more than %g deg (median "
                 "%.1f deg)", int(judged.sum()), len(t), len(limbs), bad.size, config.imu_disagreement_deg,
                 float(np.degrees(np.median(err[judged]))))
    else:
        log.info("IMU subject check: no frame with keypoints and IMU orientations of 2 or more limbs")
    if bad.size == 0:
        return set()
    if bad.size > 0.5 * judged.sum():
        log.warning("the IMUs disagree with the keypoints of every view in %d of %d frames: someone else is the "
                    "detector's choice throughout, or the IMUs' segments or R_BS are wrong", bad.size, int(judged.sum()))
    C = len(names)
    sizes = {n: results[n]["size"] for n in names}  # (w, h)
    # where the others' person is in each view: their triangulation projected, grown like the mask's clip box
    other_box: dict[tuple[int, int], tuple[int, int, int, int]] = {}
    for r in bad:
        for c, n in enumerate(names):
            proj = fitted[c].project_numpy(X[r])
            proj = proj[np.isfinite(proj).all(axis=-1)]
            if len(proj) >= 2:
                lo, hi = proj.min(axis=0), proj.max(axis=0)
                other_box[(int(r), c)] = _box(lo, hi, float(np.max(hi - lo)), config.clip_margin, sizes[n])
    new = np.full((bad.size, C, 33, 3), np.nan)
    new[..., 2] = 0.0
    scratch = folder / _STATE_DIR / "imu"
    for c, n in enumerate(names):
        todo: dict[int, int] = {}  # camera frame -> the first bad row showing it
        for i, r in enumerate(bad):
            todo.setdefault(int(frames[r, c]), i)
        (scratch / n).mkdir(parents=True, exist_ok=True)
        with MediaPipePose(config.mediapipe, static=True) as det:
            for f, frame in _frames_of(session.path(session.camera(n).video), todo):
                i = todo[f]
                box = other_box.get((int(bad[i]), c))
                img = np.array(frame, copy=True)
                if box is not None:
                    x0, y0, x1, y1 = box
                    img[y0:y1, x0:x1] = np.median(frame.reshape(-1, frame.shape[-1]), axis=0).astype(frame.dtype)
                d = det.detect(img)
                if not d.found:
                    continue
                for j, r in enumerate(bad):
                    if int(frames[r, c]) == f:
                        new[j, c] = d.keypoints
                write_mask(scratch / n, f, subject_from_keypoints(d.probability > config.mask_threshold, d.keypoints,
                                                                  _cut(config)))
    good = np.isfinite(new[..., :2]).all(axis=-1) & (new[..., 2] >= config.min_confidence)
    found = good.sum(axis=-1) >= 6  # (B, C)
    flags = _consistent_views_frames(fitted, new, config.min_confidence, config.consistency)
    use = found & ~np.array([[v is not None for v in views] for views in flags], dtype=bool).reshape(found.shape)
    kept = np.where(use[..., None, None], new, np.nan)
    kept[..., 2] = np.where(use[..., None], new[..., 2], 0.0)
    X_new, err_new = agreement(kept, R_IS[bad])
    accepted = (use.sum(axis=-1) >= 3) & np.isfinite(err_new) & (err_new <= thr)
    done: dict[str, set[int]] = {n: set() for n in names}
    for j, r in enumerate(bad):
        for c, n in enumerate(names):
            f = int(frames[r, c])
            if f in done[n]:
                continue
            done[n].add(f)
            results[n]["imu_rejected"].append(f)
            # those keypoints are gone (the swap fix runs again on the new ones)
            results[n]["swapped"] = [g for g in results[n]["swapped"] if g != f]
            mask_dir = folder / "masks" / n
            W, H = sizes[n]
            if accepted[j] and use[j, c]:
                tracks[n][f] = new[j, c]
                os.replace(mask_path(scratch / n, f), mask_path(mask_dir, f))
                results[n]["imu_redetected"].append(f)
                continue
            tracks[n][f] = keypoint_array(None)
            if accepted[j]:  # the subject where the others see it
                proj = fitted[c].project_numpy(X_new[j])
                proj = proj[np.isfinite(proj).all(axis=-1)]
                if len(proj) >= 2:
                    lo, hi = proj.min(axis=0), proj.max(axis=0)
                    size = float(np.hypot(*(hi - lo)))
                    mask = subject_mask(read_mask(mask_path(mask_dir, f)), _box(lo, hi, size, 0.0, (W, H)),
                                        _box(lo, hi, size, config.clip_margin, (W, H)))
                    write_mask(mask_dir, f, mask)
                    continue
            box = other_box.get((int(r), c))
            if box is not None:  # the other person cut out
                mask = read_mask(mask_path(mask_dir, f)).astype(np.uint8)
                mask[box[1]:box[3], box[0]:box[2]] = 0
                write_mask(mask_dir, f, mask)
    shutil.rmtree(scratch, ignore_errors=True)
    log.info("IMU subject check: someone else in every view in %d frames, the subject detected again in %d (per "
             "camera: %s)", bad.size, int(accepted.sum()),
             ", ".join(f"{n} {len(results[n]['imu_redetected'])}/{len(results[n]['imu_rejected'])}" for n in names))
    return {int(r) for r in bad}


def _box_mask(box, image_size) -> np.ndarray:
    w, h = image_size
    out = np.zeros((h, w), np.uint8)
    out[box[1]:box[3], box[0]:box[2]] = 1
    return out


def _box(lo, hi, size: float, margin: float, image_size) -> tuple[int, int, int, int]:
    w, h = image_size
    pad = margin * size
    return (max(0, int(np.floor(lo[0] - pad))), max(0, int(np.floor(lo[1] - pad))),
            min(w, int(np.ceil(hi[0] + pad)) + 1), min(h, int(np.ceil(hi[1] + pad)) + 1))


# ---------------------------------------------------------------------------------------------- the session
def _check_outputs(folder: Path, session: Session, names: Sequence[str], overwrite: bool) -> None:
    for n in names:
        m = folder / "masks" / n
        if m.exists() and any(m.iterdir()) and not (m / MASKS_MARKER).is_file():
            raise ValueError(f"{m}: exists and was not made by vimocap detect; it is never overwritten (move it away, "
                             f"or remove the camera's 'masks' entry and detect into another session)")
        entry = session.camera(n)
        for what, rel in (("masks", entry.masks), ("keypoints", entry.keypoints)):
            if rel is not None and not overwrite:
                raise ValueError(f"camera {n!r} already has {what} ({rel!r}); pass overwrite (--overwrite) to detect "
                                 f"them anew")


def detect_session(folder, config: DetectConfig = DetectConfig(), *, cameras: Sequence[str] | None = None,
                   overwrite: bool = False, progress: bool = True) -> DetectReport:
    """Detect masks and keypoints for the cameras of the session in ``folder`` (default: every camera)
    and name them in its ``session.toml`` (see the module docstring). ``overwrite``: redo cameras
    already detected, and replace masks / keypoints a camera entry names (a masks folder that
    vimocap detect did not make is never overwritten). Returns a :class:`DetectReport`."""
    session = load_session(folder, check_calibration=False)
    assert session.folder is not None  # load_session sets it
    root = Path(session.folder)
    names = list(session.camera_names) if cameras is None else list(cameras)
    unknown = [n for n in names if n not in session.camera_names]
    if unknown:
        raise ValueError(f"cameras: {unknown} not in the session (it has {list(session.camera_names)})")
    check_unique_names(names, "cameras")
    detector, version = resolve_detector(config.detector)
    state_dir = root / _STATE_DIR
    prov = session.metadata.get("detection")
    prov_all = dict(prov) if isinstance(prov, dict) else {}
    todo, skipped = [], []
    for n in names:
        entry = session.camera(n)
        ours = isinstance(prov_all.get(n), dict) and entry.masks == f"masks/{n}"
        if ours and not overwrite:
            skipped.append(n)
            continue
        todo.append(n)
    _check_outputs(root, session, [n for n in todo if not isinstance(prov_all.get(n), dict)], overwrite)
    state_dir.mkdir(exist_ok=True)
    if overwrite:
        # the entries of the mask folders about to go are un-named first (one atomic update), so that
        # a run stopped before it names the new ones leaves a session that loads and detects again
        removed = [n for n in todo if (root / "masks" / n / MASKS_MARKER).is_file()]
        gone = {n: {"masks": None, "keypoints": None} for n in removed if session.camera(n).masks == f"masks/{n}"}
        if gone:
            update_cameras(root, gone)
        for n in todo:
            (state_dir / f"{n}.jsonl").unlink(missing_ok=True)
            if n in removed:
                shutil.rmtree(root / "masks" / n)
    (root / "keypoints").mkdir(exist_ok=True)
    t0 = time.perf_counter()
    jobs = [_job(n, str(session.path(session.camera(n).video)), str(root / "masks" / n), str(state_dir / f"{n}.jsonl"),
                 detector, config) for n in todo]
    for j in jobs:
        if not Path(j.video).is_file():
            raise ValueError(f"camera {j.name!r}: video {j.video!r} not found")
    done = _run_jobs(jobs, config, progress)
    stages = {"cameras": time.perf_counter() - t0}
    results: dict[str, dict] = {}
    tracks: dict[str, np.ndarray] = {}
    for j in jobs:
        records, rec = read_state(Path(j.state))
        first = cv2.imread(str(mask_path(Path(j.masks), 0)), cv2.IMREAD_GRAYSCALE)
        if rec is None or first is None:
            raise ValueError(f"camera {j.name!r}: detection did not finish ({j.state})")
        missed = [r["frame"] for r in records if r["keypoints"] is None]
        if detector == "mediapipe":
            tracks[j.name] = np.stack([keypoint_array(r["keypoints"]) for r in records])
        results[j.name] = {"frames": len(records), "missed": missed, "seconds": done[j.name]["seconds"],
                           "size": (first.shape[1], first.shape[0]), "swapped": [], "redetected": [], "dropped": [],
                           "imu_rejected": [], "imu_redetected": [], "found": []}
    t1 = time.perf_counter()
    if detector == "mediapipe" and tracks:
        _across_cameras(session, list(tracks), tracks, results, config, root)
        for j in jobs:  # after the cross-camera step, which may find the subject in a crop of a missed view
            r = results[j.name]
            if len(r["missed"]) == r["frames"]:
                raise ValueError(f"camera {j.name!r} ({j.video}): nobody was detected in any of its {r['frames']} "
                                 f"frames (0-{r['frames'] - 1}); check the video shows the subject, or use "
                                 f"--detector background for a static camera")
    stages["across_cameras"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    fields, meta = {}, {}
    date = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    for j in jobs:
        r = results[j.name]
        kp_rel = None
        if detector == "mediapipe":
            kp_rel = f"keypoints/{j.name}.json"
            _write_keypoints(root / kp_rel, tracks[j.name], r["size"], session.camera(j.name).fps, detector, version)
        fields[j.name] = {"masks": f"masks/{j.name}", "keypoints": kp_rel}
        meta[j.name] = {"detector": detector, "version": version, "date": date, "frames": r["frames"],
                        "detected": r["frames"] - len(r["missed"]), "mask_threshold": config.mask_threshold,
                        "min_confidence": config.min_confidence, "consistency": config.consistency,
                        "swapped_frames": len(r["swapped"]), "redetected_frames": len(r["redetected"]),
                        "dropped_frames": len(r["dropped"]), "imu_disagreement_deg": config.imu_disagreement_deg,
                        "imu_rejected_frames": len(r["imu_rejected"]),
                        "imu_redetected_frames": len(r["imu_redetected"]), "find_missed": config.find_missed,
                        "found_frames": len(r["found"])}
        if config.imu_disagreement_deg is None:
            del meta[j.name]["imu_disagreement_deg"]
    if fields:
        update_cameras(root, fields, {"detection": meta})
    stages["files"] = time.perf_counter() - t1
    seconds = time.perf_counter() - t0
    out = []
    for n in names:
        if n in results:
            r = results[n]
            out.append(CameraDetection(n, r["frames"], r["frames"] - len(r["missed"]), r["missed"], r["seconds"],
                                       f"masks/{n}", fields[n]["keypoints"], False, r["swapped"], r["redetected"],
                                       r["dropped"], r["imu_rejected"], r["imu_redetected"], r["found"]))
        else:
            p = prov_all[n]
            e = session.camera(n)
            out.append(CameraDetection(n, int(p.get("frames", 0)), int(p.get("detected", 0)), [], 0.0, e.masks or "",
                                       e.keypoints, True))
            log.info("camera %s: already detected (%s %s, %s): skipped", n, p.get("detector"), p.get("version"),
                     p.get("date"))
    return DetectReport(detector, version, out, seconds, {k: round(v, 3) for k, v in stages.items()})


def _write_keypoints(path: Path, track: np.ndarray, size, fps: float, detector: str, version: str) -> None:
    """MediaPipe 33-landmark JSON (pixels from the image corner, as the format's readers expect)."""
    frames = []
    for n, kp in enumerate(track):
        k = None if not np.isfinite(kp[:, 0]).any() else kp.copy()
        if k is not None:
            k[:, :2] += 0.5  # OpenCV pixel centres -> the format's corner origin
        frames.append({"frame": n, "keypoints": keypoint_list(k)})
    doc = {"format": "mediapipe_pose_33", "image_size": [int(size[0]), int(size[1])], "fps": float(fps),
           "frames": frames, "made_by": {"program": "vimocap detect", "detector": detector, "version": version}}
    write_atomic_text(path, json.dumps(doc, separators=(",", ":")))


def _run_jobs(jobs: list[CameraJob], config: DetectConfig, progress: bool) -> dict[str, dict]:
    """Run the cameras' jobs, in worker processes where there are several cores; progress bars per camera."""
    if not jobs:
        return {}
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    workers = min(len(jobs), config.workers or cores)
    bars = {}
    if progress:
        from tqdm import tqdm

        bars = {j.name: tqdm(total=frame_count(j.video), desc=f"detect {j.name}", unit="frame", position=i, leave=True)
                for i, j in enumerate(jobs)}

    def tick(name: str, n: int) -> None:
        if name in bars:
            bars[name].update(n - bars[name].n)

    try:
        if workers <= 1:
            return {j.name: run_camera(j, lambda name, n, total: tick(name, n)) for j in jobs}
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, wait

        ctx = mp.get_context("spawn")
        queue = ctx.SimpleQueue()

        def drain() -> None:
            while not queue.empty():
                tick(*queue.get())

        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=init_worker,
                                 initargs=(queue,)) as pool:
            futures = {pool.submit(worker, j): j.name for j in jobs}
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, timeout=0.2)
                drain()
                for f in finished:
                    f.result()  # raises the worker's error here, naming its camera
            drain()
            return {futures[f]: f.result() for f in futures}
    finally:
        for b in bars.values():
            b.close()
