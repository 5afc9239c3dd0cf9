"""One camera's video through a detector into mask files and a resumable state file.

This is what a ``vimocap detect`` worker process runs (:mod:`vimocap.stages.detect` runs one job
per camera and then the steps across cameras). It imports OpenCV, the detector and the mask code
only, not the camera model (a worker starts faster).

Files: ``<masks>/NNNNNN.png`` (1-bit PNG, :func:`vimocap.vision.mask_png.encode_mask_png`, the
video's full resolution, one per decoded frame, each written atomically), a ``.vimocap-detect``
marker in the masks folder, and the state file: one JSON line per finished frame (``frame``,
``keypoints`` (33, 3) in OpenCV pixels or null) written after its mask, then a ``done`` line. A
job started again resumes after the last frame whose mask is whole and returns at once when done.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from vimocap._files import write_atomic_bytes
from vimocap.perception.background import OfflineBackgroundConfig, offline_background_masks
from vimocap.perception.masks import SubjectCut, fill_between, subject_from_keypoints
from vimocap.perception.mediapipe_pose import MediaPipeConfig, MediaPipePose
from vimocap.vision.mask_png import encode_mask_png
from vimocap.vision.video import read_video_frames

__all__ = ["CameraJob", "run_camera", "read_state", "mask_path", "write_mask", "mask_whole", "keypoint_list",
           "keypoint_array", "frame_count", "init_worker", "worker", "MASKS_MARKER"]

#: In a masks folder that vimocap detect made (others are never overwritten).
MASKS_MARKER = ".vimocap-detect"


# ---------------------------------------------------------------------------------------------- state files
def read_state(path: Path) -> tuple[list[dict], dict | None]:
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


def mask_path(folder: Path, n: int) -> Path:
    return folder / f"{n:06d}.png"


def write_mask(folder: Path, n: int, mask: np.ndarray) -> None:
    buf = encode_mask_png(mask)  # 1-bit: zlib over an eighth of the bytes of cv2's 8-bit PNG
    # no fsync per frame (a resume checks that each mask it trusts is whole, :func:`mask_whole`)
    write_atomic_bytes(mask_path(folder, n), buf, fsync=False)


_PNG_END = b"\x00\x00\x00\x00IEND\xaeB`\x82"  # a PNG's last chunk, always the same 12 bytes


def mask_whole(path: Path) -> bool:
    """Whether the mask file exists and ends with a PNG's end chunk (a power cut after an unsynced
    write can leave it empty or cut short)."""
    try:
        with open(path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            if fh.tell() < 8 + len(_PNG_END):
                return False
            fh.seek(-len(_PNG_END), os.SEEK_END)
            return fh.read() == _PNG_END
    except OSError:
        return False


def keypoint_list(kp: np.ndarray | None):
    if kp is None or not np.isfinite(kp[:, 0]).any():
        return None
    return [[round(float(u), 3), round(float(v), 3), round(float(c), 5)] for u, v, c in kp]


def keypoint_array(value) -> np.ndarray:
    if value is None:
        k = np.full((33, 3), np.nan)
        k[:, 2] = 0.0
        return k
    return np.asarray(value, dtype=np.float64)


# ---------------------------------------------------------------------------------------------- one camera
@dataclass(frozen=True)
class CameraJob:
    """One camera's detection: its name, video file, masks folder and state file (paths as strings:
    the job travels to a worker process), the detector (``"mediapipe"`` or ``"background"``), the
    person probability above which a pixel is the person, how the mask is cut to the subject, and
    the detectors' settings."""

    name: str
    video: str
    masks: str
    state: str
    detector: str
    mask_threshold: float = 0.5
    cut: SubjectCut = field(default_factory=SubjectCut)
    mediapipe: MediaPipeConfig = field(default_factory=MediaPipeConfig)
    background: OfflineBackgroundConfig = field(default_factory=OfflineBackgroundConfig)


def _decoded_frames(video: str, start: int):
    for n, frame in enumerate(read_video_frames(video)):
        if n >= start:
            yield n, frame


def run_camera(job: CameraJob, report: Callable[[str, int, int | None], None] | None = None) -> dict:
    """Detect one camera into its masks folder and state file (resuming after the state file's last
    line); returns the done record."""
    masks, state = Path(job.masks), Path(job.state)
    masks.mkdir(parents=True, exist_ok=True)
    (masks / MASKS_MARKER).touch()
    records, done = read_state(state)
    if done is not None:
        return done
    # a record is written after its mask: trust the records up to the first whose mask is not whole
    for i, rec in enumerate(records):
        if not mask_whole(mask_path(masks, rec["frame"])):
            del records[i:]
            break
    start = len(records)
    detected = sum(r["keypoints"] is not None for r in records)
    t0 = time.perf_counter()
    with open(state, "w", encoding="utf-8") as fh:  # the trusted records again, then the new ones
        for rec in records:
            fh.write(json.dumps(rec) + "\n")
        fh.flush()

        def emit(n: int, mask: np.ndarray, kp: np.ndarray | None) -> None:
            nonlocal detected
            write_mask(masks, n, mask)
            fh.write(json.dumps({"frame": n, "keypoints": keypoint_list(kp)}) + "\n")
            fh.flush()
            detected += keypoint_list(kp) is not None
            if report is not None:
                report(job.name, n + 1, None)

        n_frames = start
        if job.detector == "mediapipe":
            prev = cur = None  # (n, binary, keypoints) of the frames before the newest
            with MediaPipePose(job.mediapipe) as det:
                for n, frame in _decoded_frames(job.video, start):
                    d = det.detect(frame)
                    nxt = (n, d.probability > job.mask_threshold, d.keypoints if d.found else None)
                    if cur is not None:
                        _emit_smoothed(emit, prev, cur, nxt, job.cut)
                    prev, cur = cur, nxt
                    n_frames = n + 1
                if cur is not None:
                    _emit_smoothed(emit, prev, cur, None, job.cut)
        else:
            # the container's frame count spreads the learnt frames; decoding is the fallback where it has none
            n_total = frame_count(job.video) or sum(1 for _ in read_video_frames(job.video))
            gen = offline_background_masks(lambda: read_video_frames(job.video), n_total, job.background)
            for n, m in enumerate(gen):
                if n >= start:
                    emit(n, m, None)
                n_frames = n + 1
        if n_frames == 0:
            raise ValueError(f"{job.video}: camera {job.name!r}: no frame could be decoded (a damaged or "
                             f"unsupported video?)")
        done = {"done": True, "frames": n_frames, "detected": detected,
                "seconds": round(time.perf_counter() - t0, 3)}
        os.sync()  # the unsynced masks reach the disk before the record that says the camera is done
        fh.write(json.dumps(done) + "\n")
        fh.flush()
        os.fsync(fh.fileno())
    return done


def _emit_smoothed(emit, prev, cur, nxt, cut: SubjectCut) -> None:
    """The centred fill of :func:`~vimocap.perception.masks.smooth_masks` for ``cur``, then the subject's blobs."""
    n, m, kp = cur
    m = fill_between(None if prev is None else prev[1], m, None if nxt is None else nxt[1])
    emit(n, subject_from_keypoints(m, kp, cut), kp)


_PROGRESS = None  # a worker process's progress queue (set by init_worker)


def init_worker(queue) -> None:
    # a plain multiprocessing queue reaches a worker only at its start (a Manager's proxy queue, which
    # could travel with each job, costs a server process and a round trip per frame)
    global _PROGRESS
    _PROGRESS = queue


def worker(job: CameraJob) -> dict:
    queue = _PROGRESS
    return run_camera(job, None if queue is None else (lambda name, n, total: queue.put((name, n))))


def frame_count(video: str) -> int | None:
    """The container's frame count of a video (None where it has none); ValueError naming a video that
    cannot be opened."""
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
