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
(0/255, full resolution, one per decoded frame; each file atomic) and ``keypoints/<camera>.json``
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
- left/right swaps of the detector undone (:func:`vimocap.vision.keypoint_swaps.correct_left_right_swaps`).

Finally each camera's entry in ``session.toml`` names its ``masks`` and ``keypoints``, and
``[metadata.detection.<camera>]`` records the provenance (detector, version, thresholds, date,
frames, detections, swaps and re-detections), in one atomic update.
"""

from __future__ import annotations

import datetime
import itertools
import json
import logging
import os
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from vimocap._files import write_atomic_bytes, write_atomic_text
from vimocap._validate import check_choice, check_int, check_number, check_unique_names
from vimocap.perception.background import OfflineBackgroundConfig, offline_background_masks
from vimocap.perception.landmarks import SWAP_ARMS, SWAP_LEGS, swap_names
from vimocap.perception.masks import fill_between, keypoint_box, skeleton_region, subject_mask
from vimocap.perception.mediapipe_pose import DetectorUnavailable, MediaPipeConfig, MediaPipePose, check_models
from vimocap.session.format import Session
from vimocap.session.io import load_cameras, load_session, update_cameras
from vimocap.session.timing import camera_frame_numbers
from vimocap.vision.camera import triangulate
from vimocap.vision.keypoint_swaps import correct_left_right_swaps
from vimocap.vision.keypoints import MEDIAPIPE_33
from vimocap.vision.observations import choose_alignment, fit_camera_to_image, read_mask, read_video_frames

log = logging.getLogger(__name__)

__all__ = ["DETECTORS", "DetectConfig", "CameraDetection", "DetectReport", "detect_session", "cameras_to_detect",
           "resolve_detector"]

#: Detector names of ``vimocap detect --detector``.
DETECTORS = ("auto", "mediapipe", "background")
_STATE_DIR = "detect"
_MARKER = ".vimocap-detect"  # in a masks folder that vimocap detect made (others are never overwritten)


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
    workers: processes (None: the machine's cores, at most one per camera)."""

    detector: str = "auto"
    mask_threshold: float = 0.5
    min_confidence: float = 0.5
    box_margin: float = 0.1
    clip_margin: float = 0.35
    consistency: float = 0.15
    skeleton_radius: float = 0.08
    workers: int | None = None
    mediapipe: MediaPipeConfig = field(default_factory=MediaPipeConfig)
    background: OfflineBackgroundConfig = field(default_factory=OfflineBackgroundConfig)

    def __post_init__(self) -> None:
        check_choice(self.detector, "detector", DETECTORS)
        for name in ("mask_threshold", "min_confidence"):
            check_number(getattr(self, name), name, 0.0, 1.0, high_open=True)
        for name in ("box_margin", "clip_margin", "consistency", "skeleton_radius"):
            check_number(getattr(self, name), name, 0.0, 5.0)
        check_int(self.workers, "workers", 1, optional=True)


@dataclass
class CameraDetection:
    """One camera's outcome: frames decoded, frames with a person, the frames without one, seconds
    spent (0 where skipped), the files written (session-relative), and what the cross-camera step
    changed (frames with swapped labels, frames re-detected in a crop, frames whose keypoints were
    dropped)."""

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


@dataclass
class DetectReport:
    """detector and version used; cameras: per camera :class:`CameraDetection`; seconds: wall time."""

    detector: str
    version: str
    cameras: list[CameraDetection]
    seconds: float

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


# ---------------------------------------------------------------------------------------------- state files
def _read_state(path: Path) -> tuple[list[dict], dict | None]:
    """The frame records of a camera's state file and its ``done`` record (None while unfinished);
    a torn last line (a kill mid-write) is dropped."""
    frames: list[dict] = []
    done = None
    if not path.is_file():
        return frames, done
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            break
        if rec.get("done"):
            done = rec
            break
        if rec.get("frame") != len(frames):
            break
        frames.append(rec)
    return frames, done


def _mask_path(folder: Path, n: int) -> Path:
    return folder / f"{n:06d}.png"


# 8-bit PNG, zlib's run-length strategy without row filters: a 0/255 mask is long runs, and the
# default adaptive filtering costs more time for a larger file
_PNG = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]
if hasattr(cv2, "IMWRITE_PNG_FILTER"):
    _PNG += [cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE]


def _write_mask(folder: Path, n: int, mask: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", (np.asarray(mask) > 0).view(np.uint8) * np.uint8(255), _PNG)
    if not ok:
        raise ValueError(f"{folder}: cannot encode the mask of frame {n}")
    write_atomic_bytes(_mask_path(folder, n), buf.tobytes())


def _keypoint_list(kp: np.ndarray | None):
    if kp is None or not np.isfinite(kp[:, 0]).any():
        return None
    return [[round(float(u), 3), round(float(v), 3), round(float(c), 5)] for u, v, c in kp]


def _keypoint_array(value) -> np.ndarray:
    if value is None:
        k = np.full((33, 3), np.nan)
        k[:, 2] = 0.0
        return k
    return np.asarray(value, dtype=np.float64)


# ---------------------------------------------------------------------------------------------- one camera
@dataclass(frozen=True)
class _Job:
    name: str
    video: str
    masks: str
    state: str
    detector: str
    config: DetectConfig


def _decoded_frames(video: str, start: int):
    for n, frame in enumerate(read_video_frames(video)):
        if n >= start:
            yield n, frame


def _run_camera(job: _Job, report: Callable[[str, int, int | None], None] | None = None) -> dict:
    """Detect one camera into its masks folder and state file (resuming after the state file's last
    line); returns the done record."""
    masks, state = Path(job.masks), Path(job.state)
    masks.mkdir(parents=True, exist_ok=True)
    (masks / _MARKER).touch()
    records, done = _read_state(state)
    if done is not None:
        return done
    # a record is written after its mask: trust records whose mask is on disk, redo the rest
    while records and not _mask_path(masks, records[-1]["frame"]).is_file():
        records.pop()
    start = len(records)
    detected = sum(r["keypoints"] is not None for r in records)
    t0 = time.perf_counter()
    with open(state, "w", encoding="utf-8") as fh:  # the trusted records again, then the new ones
        for rec in records:
            fh.write(json.dumps(rec) + "\n")
        fh.flush()

        def emit(n: int, mask: np.ndarray, kp: np.ndarray | None) -> None:
            nonlocal detected
            _write_mask(masks, n, mask)
            fh.write(json.dumps({"frame": n, "keypoints": _keypoint_list(kp)}) + "\n")
            fh.flush()
            detected += _keypoint_list(kp) is not None
            if report is not None:
                report(job.name, n + 1, None)

        n_frames = start
        if job.detector == "mediapipe":
            cfg = job.config
            prev = cur = None  # (n, binary, keypoints) of the frames before the newest
            with MediaPipePose(cfg.mediapipe) as det:
                for n, frame in _decoded_frames(job.video, start):
                    d = det.detect(frame)
                    nxt = (n, d.probability > cfg.mask_threshold, d.keypoints if d.found else None)
                    if cur is not None:
                        _emit_smoothed(emit, prev, cur, nxt, cfg)
                    prev, cur = cur, nxt
                    n_frames = n + 1
                if cur is not None:
                    _emit_smoothed(emit, prev, cur, None, cfg)
        else:
            # the container's frame count spreads the learnt frames; decoding is the fallback where it has none
            n_total = _frame_count(job.video) or sum(1 for _ in read_video_frames(job.video))
            gen = offline_background_masks(lambda: read_video_frames(job.video), n_total, job.config.background)
            for n, m in enumerate(gen):
                if n >= start:
                    emit(n, m, None)
                n_frames = n + 1
        if n_frames == 0:
            raise ValueError(f"{job.video}: camera {job.name!r}: no frame could be decoded (a damaged or "
                             f"unsupported video?)")
        done = {"done": True, "frames": n_frames, "detected": detected,
                "seconds": round(time.perf_counter() - t0, 3)}
        fh.write(json.dumps(done) + "\n")
        fh.flush()
        os.fsync(fh.fileno())
    return done


def _emit_smoothed(emit, prev, cur, nxt, cfg: DetectConfig) -> None:
    """The centred fill of :func:`~vimocap.perception.masks.smooth_masks` for ``cur``, then the subject's blobs."""
    n, m, kp = cur
    m = fill_between(None if prev is None else prev[1], m, None if nxt is None else nxt[1])
    h, w = m.shape
    emit(n, _subject(m, kp, (w, h), cfg), kp)


def _subject(mask: np.ndarray, kp: np.ndarray | None, size, cfg: DetectConfig) -> np.ndarray:
    """The subject's part of a frame's mask, from its keypoints (empty without them)."""
    if kp is None:
        return np.zeros_like(mask, dtype=np.uint8)
    box = keypoint_box(kp, size, min_confidence=0.3, margin=cfg.box_margin)
    clip = keypoint_box(kp, size, min_confidence=0.3, margin=cfg.clip_margin)
    region = None
    if box is not None and cfg.skeleton_radius > 0:
        region = skeleton_region(kp, size, cfg.skeleton_radius * float(np.hypot(box[2] - box[0], box[3] - box[1])))
    return subject_mask(mask, box, clip, region)


def _worker(job: _Job, queue) -> dict:
    return _run_camera(job, None if queue is None else (lambda name, n, total: queue.put((name, n))))


# ---------------------------------------------------------------------------------------------- across cameras
def _consistent_views(cams, kp: np.ndarray, min_conf: float, limit: float):
    """Per view: None (fine, or too few points to judge) or, where the view's keypoints are off the
    subject, (lo, hi, error, size, projected): the extent (2,) x 2 of the subject as the other views
    triangulate it, projected into this view, the median error and the extent's diagonal (pixels),
    and the projected landmarks (L, 2) (NaN where not triangulated). kp (C, L, 3).

    Each view is compared with the triangulation of every pair of the other views and judged by
    the pair it agrees with best (one view on someone else spoils the pairs it is in, not the
    others). With three views each has one pair: only the view that disagrees most is flagged."""
    C = len(cams)
    good = np.isfinite(kp[..., :2]).all(axis=-1) & (kp[..., 2] >= min_conf)
    usable = [i for i in range(C) if good[i].sum() >= 6]
    best: list = [None] * C  # per view: (error, points used, projected points) of its best pair
    for pair in itertools.combinations(usable, 2):  # each pair triangulated once, judged by the other views
        use = good[list(pair)].all(axis=0)
        if use.sum() < 6:
            continue
        uv = np.where(good[list(pair)][..., None], kp[list(pair)][..., :2], np.nan)[:, use]
        X = triangulate([cams[i] for i in pair], np.moveaxis(uv, 0, 1))
        for c in range(C):
            seen = good[c] & use
            if c in pair or seen.sum() < 3:
                continue
            proj = cams[c].project(X)
            err = float(np.median(np.linalg.norm(proj[seen[use]] - kp[c, seen, :2], axis=-1)))
            if np.isfinite(err) and (best[c] is None or err < best[c][0]):
                best[c] = (err, use, proj)
    judged: list = [None] * C
    for c in range(C):
        if best[c] is None:
            continue
        err, use, proj = best[c]
        lo, hi = np.nanmin(proj, axis=0), np.nanmax(proj, axis=0)
        size = float(np.hypot(*(hi - lo)))
        if size > 0 and err > limit * size:
            full = np.full((kp.shape[1], 2), np.nan)
            full[use] = proj
            judged[c] = (lo, hi, err, size, full)
    flagged = [c for c in range(C) if judged[c] is not None]
    if C == 3 and len(flagged) > 1:
        worst = max(flagged, key=lambda c: judged[c][2] / judged[c][3])
        judged = [judged[c] if c == worst else None for c in range(C)]
    return judged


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
    frames = frames[ok]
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
        for row in rows:
            kp = np.stack([tracks[n][row[c]] for c, n in enumerate(names)])
            fixed, flips = correct_left_right_swaps(fitted, kp, snames, min_confidence=config.min_confidence,
                                                    legs=SWAP_LEGS, arms=SWAP_ARMS)
            for c, n in enumerate(names):
                if flips[c].any():
                    tracks[n][row[c]] = fixed[c]
                    results[n]["swapped"].append(int(row[c]))

    # swaps first: a view with its left and right exchanged is the subject, only mislabelled
    fix_swaps(frames)
    off: dict[str, dict[int, tuple]] = {n: {} for n in names}
    for row in frames:
        kp = np.stack([tracks[n][row[c]] for c, n in enumerate(names)])
        for c, bad in enumerate(_consistent_views(fitted, kp, config.min_confidence, config.consistency)):
            if bad is not None:
                off[names[c]][int(row[c])] = bad
    _redetect(session, names, tracks, results, off, fitted, config, folder)
    again = [row for row in frames if any(int(row[c]) in off[n] for c, n in enumerate(names))]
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
        video = session.path(session.camera(n).video)
        with MediaPipePose(config.mediapipe, static=True) as det:
            for f, frame in enumerate(read_video_frames(video)):
                if f not in todo:
                    continue
                lo, hi, _, size, _ = todo[f]
                kp, prob = _crop_detect(det, frame, lo, hi, 0.25)
                H, W = frame.shape[:2]
                clip = _box(lo, hi, size, config.clip_margin, (W, H))
                accepted = False
                if kp is not None:  # the crop's detection must agree with the others' triangulation
                    proj = todo[f][4]
                    use = np.isfinite(proj[:, 0]) & (kp[:, 2] >= config.min_confidence)
                    if use.sum() >= 3:
                        err = float(np.median(np.linalg.norm(kp[use, :2] - proj[use], axis=-1)))
                        accepted = err <= config.consistency * size
                if accepted:
                    tracks[n][f] = kp
                    mask = _subject(prob > config.mask_threshold, kp, (W, H), config) & _box_mask(clip, (W, H))
                    results[n]["redetected"].append(f)
                else:
                    tracks[n][f] = _keypoint_array(None)
                    mask = subject_mask(read_mask(_mask_path(mask_dir, f)), _box(lo, hi, size, 0.0, (W, H)), clip)
                    results[n]["dropped"].append(f)
                _write_mask(mask_dir, f, mask)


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
        if m.exists() and any(m.iterdir()) and not (m / _MARKER).is_file():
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
    for n in todo:
        if overwrite:
            (state_dir / f"{n}.jsonl").unlink(missing_ok=True)
            m = root / "masks" / n
            if m.is_dir() and (m / _MARKER).is_file():
                shutil.rmtree(m)
    (root / "keypoints").mkdir(exist_ok=True)
    t0 = time.perf_counter()
    jobs = [_Job(n, str(session.path(session.camera(n).video)), str(root / "masks" / n), str(state_dir / f"{n}.jsonl"),
                 detector, config) for n in todo]
    for j in jobs:
        if not Path(j.video).is_file():
            raise ValueError(f"camera {j.name!r}: video {j.video!r} not found")
    done = _run_jobs(jobs, config, progress)
    results: dict[str, dict] = {}
    tracks: dict[str, np.ndarray] = {}
    for j in jobs:
        records, rec = _read_state(Path(j.state))
        first = cv2.imread(str(_mask_path(Path(j.masks), 0)), cv2.IMREAD_GRAYSCALE)
        if rec is None or first is None:
            raise ValueError(f"camera {j.name!r}: detection did not finish ({j.state})")
        missed = [r["frame"] for r in records if r["keypoints"] is None]
        if detector == "mediapipe" and len(missed) == len(records):
            raise ValueError(f"camera {j.name!r} ({j.video}): nobody was detected in any of its {len(records)} "
                             f"frames (0-{len(records) - 1}); check the video shows the subject, or use "
                             f"--detector background for a static camera")
        if detector == "mediapipe":
            tracks[j.name] = np.stack([_keypoint_array(r["keypoints"]) for r in records])
        results[j.name] = {"frames": len(records), "missed": missed, "seconds": done[j.name]["seconds"],
                           "size": (first.shape[1], first.shape[0]), "swapped": [], "redetected": [], "dropped": []}
    if detector == "mediapipe" and tracks:
        _across_cameras(session, list(tracks), tracks, results, config, root)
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
                        "dropped_frames": len(r["dropped"])}
    if fields:
        update_cameras(root, fields, {"detection": meta})
    seconds = time.perf_counter() - t0
    out = []
    for n in names:
        if n in results:
            r = results[n]
            out.append(CameraDetection(n, r["frames"], r["frames"] - len(r["missed"]), r["missed"], r["seconds"],
                                       f"masks/{n}", fields[n]["keypoints"], False, r["swapped"], r["redetected"],
                                       r["dropped"]))
        else:
            p = prov_all[n]
            e = session.camera(n)
            out.append(CameraDetection(n, int(p.get("frames", 0)), int(p.get("detected", 0)), [], 0.0, e.masks or "",
                                       e.keypoints, True))
            log.info("camera %s: already detected (%s %s, %s): skipped", n, p.get("detector"), p.get("version"),
                     p.get("date"))
    return DetectReport(detector, version, out, seconds)


def _write_keypoints(path: Path, track: np.ndarray, size, fps: float, detector: str, version: str) -> None:
    """MediaPipe 33-landmark JSON (pixels from the image corner, as the format's readers expect)."""
    frames = []
    for n, kp in enumerate(track):
        k = None if not np.isfinite(kp[:, 0]).any() else kp.copy()
        if k is not None:
            k[:, :2] += 0.5  # OpenCV pixel centres -> the format's corner origin
        frames.append({"frame": n, "keypoints": _keypoint_list(k)})
    doc = {"format": "mediapipe_pose_33", "image_size": [int(size[0]), int(size[1])], "fps": float(fps),
           "frames": frames, "made_by": {"program": "vimocap detect", "detector": detector, "version": version}}
    write_atomic_text(path, json.dumps(doc, separators=(",", ":")))


def _run_jobs(jobs: list[_Job], config: DetectConfig, progress: bool) -> dict[str, dict]:
    """Run the cameras' jobs, in worker processes where there are several cores; progress bars per camera."""
    if not jobs:
        return {}
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    workers = min(len(jobs), config.workers or cores)
    totals = {j.name: _frame_count(j.video) for j in jobs}
    bars = {}
    if progress:
        from tqdm import tqdm

        bars = {j.name: tqdm(total=totals[j.name], desc=f"detect {j.name}", unit="frame", position=i, leave=True)
                for i, j in enumerate(jobs)}

    def tick(name: str, n: int) -> None:
        if name in bars:
            bars[name].update(n - bars[name].n)

    try:
        if workers <= 1:
            return {j.name: _run_camera(j, lambda name, n, total: tick(name, n)) for j in jobs}
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, wait

        ctx = mp.get_context("spawn")
        with ctx.Manager() as manager:
            queue = manager.Queue()
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
                futures = {pool.submit(_worker, j, queue): j.name for j in jobs}
                pending = set(futures)
                while pending:
                    finished, pending = wait(pending, timeout=0.2)
                    while not queue.empty():
                        tick(*queue.get())
                    for f in finished:
                        f.result()  # raises the worker's error here, naming its camera
                while not queue.empty():
                    tick(*queue.get())
                return {futures[f]: f.result() for f in futures}
    finally:
        for b in bars.values():
            b.close()


def _frame_count(video: str) -> int | None:
    cap = cv2.VideoCapture(video)
    try:
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0
    finally:
        cap.release()
    if n <= 0:
        if not cap.isOpened():
            raise ValueError(f"{video}: the video cannot be opened (not a video, damaged, or an unsupported codec)")
        return None
    return n

