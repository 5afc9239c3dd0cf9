"""A session folder turned into tracker inputs (docs/design.md §3 and §6).

- The timeline: the reference camera's frames (``[sync] reference``), every ``step``-th, on the
  reference clock ``t_ref``; each other camera contributes its nearest frame
  (``n_k = round((t_ref - o_k) / ((1 + d_k) / fps_k))``, the sync convention
  ``t_ref = t_k + o_k + d_k t_k``): cameras are not genlocked, so a view may lag by up to half a
  frame. Only times that every camera and (where used) the IMUs cover are tracked.
- Cameras: the calibration (``[calibration] cameras`` if present) fitted to the masks' / video's
  size (a narrower video placed on its sensor where its keypoints reproject best,
  :func:`vimocap.vision.observations.choose_alignment`) and resized to the working resolution.
- Observations: the camera's ``masks`` folder (one PNG per decoded frame), else MOG2 background
  subtraction of its video; edges of the masks (chamfer term); the cameras' 2D keypoints where
  every camera has them, a detector's left/right swaps undone per frame with 3 or more cameras.
- IMUs: each sensor's file read with :func:`vimocap.io.read_imu`; its times moved to the reference
  clock by ``[sync] imu_offset`` (``t_ref = t_imu + imu_offset``) and the orientations slerped at
  the frame times. ``R_WI`` from ``[calibration]`` (identity if absent), ``R_BS`` the best known
  per sensor (:meth:`vimocap.session.Session.R_BS`).
"""

from __future__ import annotations

import itertools
import logging
import re
from collections.abc import Iterator
from dataclasses import dataclass, field

import cv2
import numpy as np

from vimocap._validate import check_int
from vimocap.body.model import BodyModel
from vimocap.geometry.quaternions import quat_to_matrix, resample_quaternions
from vimocap.session.format import Session
from vimocap.session.io import load_cameras, load_session, load_subject_model
from vimocap.session.timing import camera_frame_numbers
from vimocap.vision.keypoint_swaps import correct_left_right_swaps
from vimocap.vision.keypoints import KeypointMapping
from vimocap.vision.camera import calibration_warnings
from vimocap.vision.energy import FrameObservation
from vimocap.vision.observations import (
    BackgroundConfig,
    background_masks,
    choose_alignment,
    edge_distance,
    mask_files,
    read_mask,
    read_video_frames,
    resize_mask,
    working_cameras,
)

log = logging.getLogger(__name__)

__all__ = ["InputConfig", "SessionInputs", "load_inputs", "read_sensor_recordings", "video_frame_count"]


@dataclass(frozen=True)
class InputConfig:
    """working_width: pixels of the working resolution (its height follows the images' aspect).
    step: track every step-th reference frame. start, end: reference-clock window, s (None: all).
    masks: "auto" (the session's mask folders where given, else background subtraction), "files"
    or "background". need_imus: restrict the timeline to the IMUs' coverage and load them (False:
    video alone). edges: the chamfer term's edges: "mask" (the mask outline), "image" (Canny edges
    of the video frames at the working resolution: limbs in front of the trunk have edges there,
    not in the mask) or "none" (None is taken as "none"). keypoints: use the cameras' 2D keypoints where every camera has them
    (below ``keypoint_min_confidence`` a keypoint counts as missing). imu_window: the IMU
    orientations at each tracked frame are their mean over this window, s, centred on the
    frame (None: one tracked-frame period, ``step`` / fps; 0: slerped at the frame time alone;
    :func:`vimocap.geometry.resample_quaternions`)."""

    working_width: int = field(default=200, metadata={"doc": "working image width, pixels (the height follows)"})
    step: int = field(default=1, metadata={"doc": "track every step-th reference frame"})
    start: float | None = field(default=None, metadata={"doc": "first time to track, s on the reference clock"})
    end: float | None = field(default=None, metadata={"doc": "last time to track, s on the reference clock"})
    masks: str = field(default="auto", metadata={"doc": "person masks: files (the session's), background "
                                                        "(subtraction) or auto (files where given)"})
    need_imus: bool = field(default=True, metadata={"doc": "track only where the IMUs cover, and read them"})
    edges: str = field(default="mask", metadata={"doc": "the chamfer term's edges: mask (outlines), image (Canny "
                                                        "edges of the video) or none"})
    keypoints: bool = field(default=True, metadata={"doc": "use the cameras' 2D keypoints where every camera has "
                                                          "them"})
    keypoint_min_confidence: float = field(default=0.5, metadata={"doc": "below it a keypoint counts as missing"})
    imu_window: float | None = field(default=None, metadata={"doc": "IMU orientations averaged over this window "
                                                                    "around each frame, s (none: one tracked "
                                                                    "frame; 0: at the frame time)"})

    def __post_init__(self) -> None:
        check_int(self.working_width, "working_width (pixels)", 16, 4096)
        check_int(self.step, "step", 1)
        if self.masks not in ("auto", "files", "background"):
            raise ValueError(f"masks: expected 'auto', 'files' or 'background', got {self.masks!r}")
        if self.edges is None:  # the Python spelling of "none"
            object.__setattr__(self, "edges", "none")
        if self.edges not in ("mask", "image", "none"):
            raise ValueError(f"edges: expected 'mask', 'image' or 'none', got {self.edges!r}")
        w = self.imu_window
        if w is not None and (isinstance(w, bool) or not isinstance(w, (int, float)) or not (np.isfinite(w) and w >= 0)):
            raise ValueError(f"imu_window: expected None (one tracked frame) or a duration >= 0 s, got {w!r}")
        if self.start is not None and self.end is not None and not self.end > self.start:
            raise ValueError(f"start, end: expected end > start, got {self.start}, {self.end}")


def video_frame_count(path) -> tuple[int, tuple[int, int]]:
    """(frames, (width, height)) of a video, by OpenCV's container metadata."""
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise ValueError(f"{path}: cannot open the video")
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    finally:
        cap.release()
    if n <= 0 or min(size) <= 0:
        raise ValueError(f"{path}: the video reports {n} frames of {size[0]}x{size[1]}")
    return n, size


def video_frame_rate(path) -> float | None:
    """The frame rate a video's container declares (OpenCV's ``CAP_PROP_FPS``), frames/s; None
    where it cannot be opened or declares none."""
    cap = cv2.VideoCapture(str(path))
    try:
        fps = float(cap.get(cv2.CAP_PROP_FPS)) if cap.isOpened() else 0.0
    finally:
        cap.release()
    return fps if np.isfinite(fps) and fps > 0 else None


#: Relative difference between a camera's declared fps and its video's above which a warning is
#: logged (29.97 vs 30 is 0.1 %: 2 frames in a minute).
_FPS_TOLERANCE = 5e-4


def check_frame_rates(session: Session) -> None:
    """Warn, per camera, where the ``fps`` of its session entry disagrees with its video's container
    rate. The session's value wins (frame n is at ``n / fps`` on the camera's clock): the container
    can be wrong (slow-motion and variable-rate recordings); the warning says how to change it."""
    for cam in session.cameras:
        rate = video_frame_rate(session.path(cam.video))
        if rate is not None and abs(rate - cam.fps) > _FPS_TOLERANCE * cam.fps:
            log.warning("camera %r: session.toml declares fps = %g but its video %s declares %g frames/s; the "
                        "session's %g is used (frame n at n / %g s): set [[cameras]] fps = %g if the video is "
                        "right", cam.name, cam.fps, cam.video, rate, cam.fps, cam.fps, rate)


@dataclass
class _CameraSource:
    """One camera's frames: its mask files (by frame number) or its video's background masks."""

    name: str
    count: int
    size: tuple[int, int]
    files: dict | None  # frame number -> mask file
    video: object | None

    def reader(self) -> _MaskReader:
        return _MaskReader(self)


class _MaskReader:
    """Forward reading of one camera's full-resolution 0/1 masks by frame number."""

    def __init__(self, src: _CameraSource) -> None:
        self.src = src
        self.bg = None if src.files is not None else background_masks(read_video_frames(src.video), BackgroundConfig())
        self.next_index = 0
        self.last: np.ndarray | None = None

    def get(self, n: int) -> np.ndarray:
        if self.src.files is not None:
            if n not in self.src.files:
                raise ValueError(f"camera {self.src.name!r}: no mask file for frame {n}")
            return read_mask(self.src.files[n])
        assert self.bg is not None  # no mask files: the video's background masks
        if n < self.next_index - 1:
            raise ValueError(f"camera {self.src.name!r}: background masks are read forward only (frame {n} after "
                             f"{self.next_index - 1})")
        while self.next_index <= n:
            try:
                self.last = next(self.bg)
            except StopIteration:
                raise ValueError(f"{self.src.video}: has no frame {n}") from None
            self.next_index += 1
        assert self.last is not None  # n >= 0 reads at least one frame
        return self.last


@dataclass
class SessionInputs:
    """Everything the tracker reads from a session (see the module docstring).

    frame_times (T,), s, reference clock; frame_index (T,) reference-camera frame numbers;
    camera_frames (T, C) each camera's frame number; cameras: (C) working-resolution cameras.
    sensor_names / roles / segments (n,), R_BS (n, 3, 3), R_IS (T, n, 3, 3) measured (None
    without IMUs); tracking: indices of the tracking sensors among them; R_WI (3, 3). alignment:
    per camera where its video sits on the calibrated sensor ("left" or "center")."""

    session: Session
    model: BodyModel
    cameras: list
    config: InputConfig
    frame_times: np.ndarray
    frame_index: np.ndarray
    camera_frames: np.ndarray
    sensor_names: list[str]
    sensor_roles: list[str]
    sensor_segments: list[str]
    R_BS: np.ndarray
    R_IS: np.ndarray | None
    R_WI: np.ndarray
    sources: list[_CameraSource]
    keypoint_mapping: KeypointMapping | None = None
    keypoint_tracks: list | None = None
    alignment: list | None = None

    @property
    def frames(self) -> int:
        return int(self.frame_times.shape[0])

    @property
    def tracking(self) -> np.ndarray:
        return np.array([i for i, r in enumerate(self.sensor_roles) if r == "tracking"], dtype=np.int64)

    def tracking_sensors(self) -> list[tuple[str, str, np.ndarray]]:
        """(name, segment, R_BS) of the tracking sensors, for :func:`vimocap.manifold.split_for_sensors`."""
        return [(self.sensor_names[i], self.sensor_segments[i], self.R_BS[i]) for i in self.tracking]

    def observations(self, start: int = 0, stop: int | None = None) -> Iterator[FrameObservation]:
        """The observations of frames ``start..stop-1`` (default: to the last frame) at the working
        resolution, in order."""
        return self._observations(range(start, self.frames if stop is None else min(stop, self.frames)))

    def observations_at(self, frames) -> Iterator[FrameObservation]:
        """The observations of the given frames (increasing indices), the same as
        :meth:`observations` gives for them; the frames between are not prepared (their masks
        not resized, their keypoints not mapped)."""
        idx = [int(i) for i in frames]
        if any(b <= a for a, b in itertools.pairwise(idx)) or (idx and not 0 <= idx[0] <= idx[-1] < self.frames):
            raise ValueError(f"frames: expected increasing frame indices in [0, {self.frames}), got {idx}")
        return self._observations(idx)

    def _observations(self, frames) -> Iterator[FrameObservation]:
        from vimocap.vision.observations import _FrameCursor

        readers = [s.reader() for s in self.sources]
        videos = ([_FrameCursor(self.session.path(c.video)) for c in self.session.cameras]
                  if self.config.edges == "image" else None)
        W, H = self.cameras[0].size
        for i in frames:
            masks = np.empty((len(readers), H, W), dtype=np.uint8)
            dts = np.empty((len(readers), H, W), dtype=np.float32) if self.config.edges != "none" else None
            for c, rd in enumerate(readers):
                # no blob filtering here: a capsule body's silhouette is several blobs (head, arms apart from
                # the trunk), and background masks keep their largest blob at full resolution already
                masks[c] = resize_mask(rd.get(int(self.camera_frames[i, c])), (W, H))
                if dts is None:
                    continue
                if videos is not None:  # edges "image"
                    grey = videos[c].get(int(self.camera_frames[i, c]))
                    dts[c] = edge_distance(cv2.resize(grey, (W, H), interpolation=cv2.INTER_AREA))
                else:
                    dts[c] = edge_distance(masks[c])
            kps = None
            if self.keypoint_tracks is not None and self.keypoint_mapping is not None:  # set together
                from vimocap.vision.keypoints import to_working_pixels

                kps = np.zeros((len(readers), len(self.keypoint_mapping), 3))
                for c, tr in enumerate(self.keypoint_tracks):
                    k = self.keypoint_mapping.apply(tr.at(int(self.camera_frames[i, c])))
                    k = to_working_pixels(k, self.sources[c].size, (W, H))
                    k[~(k[:, 2] >= self.config.keypoint_min_confidence), 2] = 0.0
                    kps[c] = k
                if len(readers) >= 3:
                    # detectors swap the subject's left and right in some views (MediaPipe: whole
                    # stretches of the Pose2Sim demo's cam02); the views' agreement undoes it
                    kps = correct_left_right_swaps(self.cameras, kps, self.keypoint_mapping.names,
                                                   min_confidence=self.config.keypoint_min_confidence)[0]
            yield FrameObservation(masks, dts, kps)


#: Frames by which a video's frame count (container metadata, an estimate for some containers) may
#: exceed its decoded frames, and so its mask files, without the masks counting as missing.
_FRAME_COUNT_SLACK = 2


def _ranges(frames) -> str:
    """Sorted frame numbers as ranges: ``3-7, 12, 40-99``."""
    f = np.unique(np.asarray(frames, dtype=np.int64))
    if f.size == 0:
        return ""
    cuts = np.flatnonzero(np.diff(f) > 1)
    starts, stops = np.r_[f[0], f[cuts + 1]], np.r_[f[cuts], f[-1]]
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in zip(starts, stops))


def _check_masks(session: Session, sources: list, cam_frames: np.ndarray) -> None:
    """Every frame to track has a mask file in every camera read from files: ValueError naming the
    camera, its mask folder and the missing frame ranges (never a silently shorter tracking)."""
    for c, src in enumerate(sources):
        if src.files is None:
            continue
        need = np.unique(cam_frames[:, c])
        missing = [int(n) for n in need if int(n) not in src.files]
        if missing:
            absent = [n for n in range(src.count) if n not in src.files]
            cam = session.cameras[c]
            raise ValueError(f"camera {src.name!r}: {cam.masks} has no mask file for frames {_ranges(absent)} (of "
                             f"0-{src.count - 1} in {cam.video}); {len(missing)} of the {need.size} frames to track "
                             f"need them: make those masks, track a window that has them (--start/--end), or use "
                             f"--masks background")


def _sources(session: Session, mode: str) -> list[_CameraSource]:
    out = []
    for cam in session.cameras:
        if mode == "files" and cam.masks is None:
            raise ValueError(f"camera {cam.name!r}: masks='files' but the session gives no 'masks' folder")
        if cam.masks is not None and mode in ("auto", "files"):
            files = {}
            for p in mask_files(session.path(cam.masks)):
                m = re.search(r"(\d+)$", p.stem)
                if m is not None:  # always: mask_files checks the names
                    files[int(m.group(1))] = p
            first = read_mask(next(iter(files.values())))
            size = (first.shape[1], first.shape[0])
            count = max(files) + 1
            video = session.path(cam.video)
            if video.is_file():
                n_video, video_size = video_frame_count(video)
                if size != video_size:
                    raise ValueError(f"{session.path(cam.masks)}: camera {cam.name!r}: the masks are {size[0]}x{size[1]} "
                                     f"but its video {cam.video} is {video_size[0]}x{video_size[1]}: masks are made "
                                     f"at the video's resolution (vimocap detect)")
                if n_video - count > _FRAME_COUNT_SLACK:
                    # masks that end well before the video: the timeline is the video's, and the frames
                    # to track that have no mask are refused by name (_check_masks), not dropped
                    count = n_video
            out.append(_CameraSource(cam.name, count, size, files, None))
        else:
            n, size = video_frame_count(session.path(cam.video))
            out.append(_CameraSource(cam.name, n, size, None, session.path(cam.video)))
    return out


def _check_keypoint_frames(session: Session, cam, track, source: _CameraSource) -> None:
    """A keypoint file made for another video (its frame count or image size) is refused, naming it."""
    path = session.path(cam.keypoints)
    if track.image_size is not None and tuple(track.image_size) != tuple(source.size):
        raise ValueError(f"{path}: camera {cam.name!r}: its image_size is {track.image_size[0]}x{track.image_size[1]} "
                         f"but the camera's images are {source.size[0]}x{source.size[1]}")
    n = len(track)
    last = int(track.frames.max()) if n else -1
    # MediaPipe files list every decoded frame (null where nobody was found): their count is the video's
    lists_every_frame = track.format == "mediapipe_pose_33"
    if last >= source.count or (lists_every_frame and n != source.count):
        raise ValueError(f"{path}: camera {cam.name!r}: the file has {n} frames (last {last}) but the camera has "
                         f"{source.count}: keypoints of another video?")


def read_sensor_recordings(session: Session) -> list:
    """Every sensor's :class:`~vimocap.io.ImuRecording` in session order, on the IMU clock; sensors
    without orientations get them fused from their accelerometer and gyroscope."""
    from vimocap.io import read_imu

    recs = []
    for e in session.imus:
        fmt = e.format
        sensor = (e.column or e.name) if fmt in ("opensense_sto", "c3d") else None
        rec = read_imu(session.path(e.data), fmt, sensor=sensor)
        if rec.q_IS_wxyz is None:
            from vimocap.io import fuse_orientations

            log.info("%s: no orientations in %s: fusing its accelerometer and gyroscope", e.name, e.data)
            rec = rec.with_orientations(fuse_orientations(rec), fused="imufusion")
        recs.append(rec)
    return recs


def orientations_at(recordings, imu_offset: float, t: np.ndarray, window: float) -> np.ndarray:
    """R_IS (T, n, 3, 3) of the recordings (n) at reference-clock times ``t`` (T,), s: each the
    mean over ``window`` s around the time (:func:`vimocap.geometry.resample_quaternions`), the
    IMU clock moved by ``imu_offset`` (``t_ref = t_imu + imu_offset``); NaN where ``t`` is outside
    a recording."""
    R_IS = np.full((len(t), len(recordings), 3, 3), np.nan)
    for j, rec in enumerate(recordings):
        t_imu = rec.t + imu_offset
        inside = (t >= t_imu[0]) & (t <= t_imu[-1])
        if inside.any():
            R_IS[inside, j] = quat_to_matrix(resample_quaternions(t_imu, rec.q_IS_wxyz, t[inside], window))
    return R_IS


def load_inputs(folder_or_session, config: InputConfig = InputConfig()) -> SessionInputs:
    """Read a session (folder or :class:`Session`) into :class:`SessionInputs`; ValueError names what
    is missing (e.g. an unsynchronised session)."""
    session = folder_or_session if isinstance(folder_or_session, Session) else load_session(folder_or_session)
    model = load_subject_model(session)
    cams_full = load_cameras(session)
    for problem in calibration_warnings(cams_full):
        log.warning("%s: %s", session.folder, problem)
    check_frame_rates(session)
    sources = _sources(session, config.masks)
    names = list(session.camera_names)
    if session.sync is None:
        if len(names) > 1:
            raise ValueError(f"{session.folder}: the session has no [sync] section: run 'vimocap sync "
                             f"{session.folder}' first")
        ref, offsets, imu_offset = names[0], {names[0]: 0.0}, None
        drifts: dict[str, float] = {}
    else:
        ref = session.sync.reference
        offsets, drifts = dict(session.sync.camera_offsets), dict(session.sync.camera_drifts)
        imu_offset = session.sync.imu_offset
    use_imus = config.need_imus and len(session.imus) > 0
    if use_imus and imu_offset is None:
        raise ValueError(f"{session.folder}: [sync] has no imu_offset: run 'vimocap sync {session.folder}' (clap) first")
    ci = names.index(ref)
    n_ref = np.arange(sources[ci].count)
    t = n_ref * (1.0 + drifts.get(ref, 0.0)) / session.camera(ref).fps + offsets[ref]
    by_camera = camera_frame_numbers(session, t, n_ref)
    cam_frames = np.stack([by_camera[n] for n in names], axis=1)
    ok = np.all((cam_frames >= 0) & (cam_frames < np.array([s.count for s in sources])), axis=1)
    recs = read_sensor_recordings(session) if use_imus else []
    for rec in recs:
        t_imu = rec.t + imu_offset
        ok &= (t >= t_imu[0]) & (t <= t_imu[-1])
    if config.start is not None:
        ok &= t >= config.start
    if config.end is not None:
        ok &= t <= config.end
    sel = np.flatnonzero(ok)[:: config.step]
    if sel.size == 0:
        raise ValueError(f"{session.folder}: no frame is covered by every camera{' and the IMUs' if use_imus else ''}"
                         f" in the requested window; check [sync] and --start/--end")
    _check_masks(session, sources, cam_frames[sel])
    t = t[sel]
    R_IS = None
    if use_imus:
        assert imu_offset is not None  # refused above without one
        window = config.imu_window
        if window is None:
            window = config.step * (1.0 + drifts.get(ref, 0.0)) / session.camera(ref).fps
        R_IS = orientations_at(recs, imu_offset, t, window)  # every t is inside every recording (above)
    cal = session.calibration
    R_WI = np.eye(3) if cal is None or cal.R_WI is None else np.array(cal.R_WI)
    R_BS = []
    for e in session.imus:
        R = session.R_BS(e.name)
        if R is None:
            raise ValueError(f"imu {e.name!r}: no R_BS (neither a nominal one in the entry nor a calibrated one): "
                             f"run 'vimocap calibrate {session.folder}'")
        R_BS.append(np.array(R))
    w = config.working_width
    ref_size = sources[ci].size
    h = max(8, int(round(w * ref_size[1] / ref_size[0])))
    mapping, tracks = None, None
    if config.keypoints and all(c.keypoints is not None for c in session.cameras):
        from vimocap.vision.keypoints import keypoint_mapping, read_keypoints

        tracks = [read_keypoints(session.path(c.keypoints)) for c in session.cameras if c.keypoints is not None]
        for c, tr, src in zip(session.cameras, tracks, sources):
            _check_keypoint_frames(session, c, tr, src)
        formats = {t.format for t in tracks}
        if len(formats) > 1:
            raise ValueError(f"{session.folder}: the cameras' keypoints are in different formats {sorted(formats)}")
        mapping = keypoint_mapping(formats.pop(), model, feet=False)
    sizes = [s.size for s in sources]
    align = ["left"] * len(names)
    if tracks is not None and len(names) >= 3 and any(sz != c.size for sz, c in zip(sizes, cams_full)):
        # a video narrower than its calibrated sensor (the Pose2Sim demo's 1080-px cam01/cam02 on a
        # 1088-px calibration): placed where the keypoints reproject best (scored on points seen in 3 views)
        sample = cam_frames[sel][:: max(1, sel.size // 10)]
        kp = [np.stack([tr.at(int(n[c])) for c, tr in enumerate(tracks)]) for n in sample]
        align, scores = choose_alignment(cams_full, sizes, kp, min_confidence=config.keypoint_min_confidence)
        log.info("image/calibration alignment by keypoints: %s (scores %s)",
                 {n: a for n, a, sz, c in zip(names, align, sizes, cams_full) if sz != c.size}, scores)
    cams = working_cameras(cams_full, sizes, (w, h), align)
    log.info("session %s: %d frames (%.2f-%.2f s, every %d), %d cameras at %dx%d, %d IMUs", session.name, sel.size,
             t[0], t[-1], config.step, len(cams), w, h, len(session.imus) if use_imus else 0)
    return SessionInputs(session=session, model=model, cameras=cams, config=config, frame_times=t,
                         frame_index=n_ref[sel], camera_frames=cam_frames[sel], sensor_names=list(session.imu_names),
                         sensor_roles=[e.role for e in session.imus], sensor_segments=[e.segment for e in session.imus],
                         R_BS=np.array(R_BS).reshape(-1, 3, 3), R_IS=R_IS, R_WI=R_WI, sources=sources,
                         keypoint_mapping=mapping, keypoint_tracks=tracks, alignment=list(align))
