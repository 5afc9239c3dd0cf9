"""A tracking result as a rerun recording (``.rrd``): cameras, images, skeleton, body, IMU frames.

:func:`write_recording` writes, without a viewer or a screen, a file one opens with ``rerun FILE.rrd``
and scrubs through on two timelines: ``time`` (the result's frame times on the session's reference
clock, s) and ``frame`` (the reference camera's frame numbers, ``frame_index``). Entities (world W,
Z up, metres):

- ``world/cameras/<name>``: static pose (``R_WC``, camera centre) and pinhole (from the session's
  calibration, fitted to the decoded video size and downscaled with the images; lens distortion is
  not drawn); with images, the decoded frames as JPEG. The reference camera (``[sync] reference``,
  else the first camera) shows frame ``frame_index``; every other camera its nearest frame
  ``n_k = round((t - o_k) fps_k / (1 + d_k))`` by the ``[sync]`` offsets ``o_k`` and drifts ``d_k``
  (offset 0 without a ``[sync]`` section).
- ``world/skeleton/joints``: joint centres and sites (``joints``); ``world/skeleton/bones``: one
  line per segment from its parent's joint (sites from their segment's joint).
- ``world/body``: the model's capsules at each pose (``Capsules3D``; thick lines where the installed
  rerun has none).
- ``world/imus/axes``: each sensor's virtual orientation ``R_WS = R_WI @ R_IS`` as x/y/z arrows
  (red/green/blue) at its origin ``p_WB + R_WB @ position_B``; ``world/imus/origins``: the origins,
  labelled. ``position_B`` and the segment come from the session's ``[[imus]]`` entries; without a
  readable session the segment is the one whose orientation fits ``R_WI R_IS R_BS^T`` best and the
  sensor sits at the segment origin.

rerun-sdk is an optional dependency (``pip install 'vimocap[view]'``), imported only here.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vimocap._validate import check_int
from vimocap.session.timing import camera_frame_numbers

log = logging.getLogger(__name__)

__all__ = ["ViewConfig", "write_recording", "import_rerun", "camera_frame_numbers", "capsule_poses",
           "bone_pairs", "sensor_frames", "TIMELINE", "FRAME_TIMELINE"]

#: The timeline of frame times (a duration, seconds) and the one of reference frame numbers.
TIMELINE = "time"
FRAME_TIMELINE = "frame"
_INSTALL_HINT = "pip install -e '.[view]' (in a vimocap checkout) or pip install 'vimocap[view]'"
_AXIS_COLOURS = np.array([[230, 40, 40], [40, 200, 40], [50, 90, 240]], dtype=np.uint8)
_SIDE_COLOURS = {"r": (220, 120, 110, 255), "l": (110, 150, 220, 255), "": (190, 190, 175, 255)}


@dataclass(frozen=True)
class ViewConfig:
    """Options of :func:`write_recording`.

    images: add the decoded camera frames (needs the session's videos).
    every: keep every ``every``-th tracked frame (>= 1).
    image_width: width of the stored images, pixels (downscaled, never enlarged; height follows).
    jpeg_quality: 1..100.
    axis_length: length of the IMU axes, metres. frustum_depth: drawn depth of the camera frusta, m.
    """

    images: bool = True
    every: int = 1
    image_width: int = 320
    jpeg_quality: int = 80
    axis_length: float = 0.08
    frustum_depth: float = 0.4

    def __post_init__(self) -> None:
        for name in ("every", "image_width"):
            check_int(getattr(self, name), name, 1)
        check_int(self.jpeg_quality, "jpeg_quality", 1, 100)
        for name in ("axis_length", "frustum_depth"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a positive number of metres, got {v!r}")
        if not isinstance(self.images, bool):
            raise ValueError(f"images: expected True or False, got {self.images!r}")


def import_rerun():
    """The ``rerun`` module; ImportError naming the install command when it is missing or too old."""
    try:
        import rerun as rr
    except ImportError as exc:
        raise ImportError(f"'vimocap view' needs the rerun SDK, which is not installed: {_INSTALL_HINT}") from exc
    if not hasattr(rr.RecordingStream, "set_time") or not hasattr(rr, "TimeColumn"):
        raise ImportError(f"'vimocap view' needs rerun-sdk >= 0.23 (found {getattr(rr, '__version__', '?')}): "
                          f"{_INSTALL_HINT}")
    return rr


# ============================================================================ geometry (no rerun)
def bone_pairs(model, joint_names: Sequence[str]) -> np.ndarray:
    """(B, 2) indices into ``joint_names`` of the bones: parent joint -> joint for every non-root
    segment, then segment joint -> site for every site. ValueError if a name is missing."""
    index = {n: i for i, n in enumerate(joint_names)}
    missing = [n for n in tuple(model.joint_names) + tuple(model.site_names) if n not in index]
    if missing:
        raise ValueError(f"joint_names: expected the model's joints and sites, missing {missing}")
    pairs = [(index[model.joint_names[int(p)]], index[model.joint_names[k]])
             for k, p in enumerate(model.parent_index) if p >= 0]
    for site in model.sites:
        pairs.append((index[model.joint_names[model.segment_index(site.segment)]], index[site.name]))
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


def _quat_z_to(u: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions (w, x, y, z) of the shortest rotation taking +z to unit ``u`` (..., 3)."""
    w = 1.0 + u[..., 2]
    q = np.stack([w, -u[..., 1], u[..., 0], np.zeros_like(w)], axis=-1)  # (1 + z.u, z x u)
    flip = w < 1e-9  # u = -z: half turn about x
    q[flip] = (0.0, 1.0, 0.0, 0.0)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def capsule_poses(model, R_WB: np.ndarray, p_WB: np.ndarray):
    """The model's capsules in the world at segment frames ``R_WB`` (T, S, 3, 3), ``p_WB`` (T, S, 3):
    ``(start (T, K, 3), quat_wxyz (T, K, 4) rotating +z onto the axis, length (K,), radius (K,),
    segment (K,))``: each capsule is ``start + q (0, 0, [0, length])`` swept by its radius."""
    seg, p0, p1, radius = model.capsule_arrays()
    a = p_WB[:, seg] + np.einsum("tkij,kj->tki", R_WB[:, seg], p0)
    d = np.einsum("tkij,kj->tki", R_WB[:, seg], p1 - p0)
    length = np.linalg.norm(p1 - p0, axis=-1)
    u = np.where(length[None, :, None] > 1e-12, d / np.maximum(length, 1e-300)[None, :, None], (0.0, 0.0, 1.0))
    return a, _quat_z_to(u), length, radius, seg


def _sensor_segments(model, names, R_IS, R_WI, R_BS, R_WB) -> list[int]:
    """Segment of each sensor whose orientation fits ``R_WI R_IS R_BS^T`` best over the frames."""
    R_WB_sensor = np.einsum("ij,tnjk,nlk->tnil", R_WI, R_IS, R_BS)  # (T, n, 3, 3)
    cos = (np.einsum("tnij,tsij->tns", R_WB_sensor, R_WB) - 1.0) / 2.0  # cos of the angle
    best = np.argmax(cos.mean(axis=0), axis=-1)
    out = [int(b) for b in best]
    log.info("no session: sensors placed on the best-fitting segments %s",
             dict(zip(names, (model.segment_names[b] for b in out))))
    return out


def sensor_frames(model, sensor_names: Sequence[str], q_IS_wxyz, R_WI, R_BS, R_WB: np.ndarray, p_WB: np.ndarray,
                  session=None):
    """Virtual sensor frames in the world for ``q_IS_wxyz`` (T, n, 4) at segment frames ``R_WB``
    (T, S, 3, 3), ``p_WB`` (T, S, 3): ``(R_WS (T, n, 3, 3), origin_W (T, n, 3))`` with
    ``R_WS = R_WI @ R_IS`` and ``origin = p_WB + R_WB @ position_B`` (segment and ``position_B``
    from the session's ``[[imus]]`` entries; without them see the module docstring)."""
    from vimocap.geometry.quaternions import quat_to_matrix

    names = [str(n) for n in sensor_names]
    R_WI = np.asarray(R_WI, dtype=np.float64)
    R_IS = quat_to_matrix(np.asarray(q_IS_wxyz, dtype=np.float64))
    R_WS = np.einsum("ij,tnjk->tnik", R_WI, R_IS)
    entries = {} if session is None else {e.name: e for e in session.imus}
    if names and all(n in entries for n in names):
        seg = [model.segment_index(entries[n].segment) for n in names]
        pos = np.array([np.zeros(3) if entries[n].position_B is None else entries[n].position_B for n in names])
    else:
        if names and session is not None:
            log.warning("session %s lacks entries for sensors %s: placing them by orientation", session.folder,
                        [n for n in names if n not in entries])
        seg = _sensor_segments(model, names, R_IS, R_WI, np.asarray(R_BS, dtype=np.float64), R_WB) if names else []
        pos = np.zeros((len(names), 3))
    seg_idx = np.asarray(seg, dtype=np.int64)
    origin = p_WB[:, seg_idx] + np.einsum("tnij,nj->tni", R_WB[:, seg_idx], pos.reshape(-1, 3))
    return R_WS, origin


# ============================================================================ writing
def _side(name: str) -> str:
    return name[0] if name[:2] in ("r_", "l_") else ""


def _pinhole_K(camera, scale: float) -> np.ndarray:
    """rerun's ``image_from_camera`` for ``camera`` scaled by ``scale``: rerun puts pixel centres at
    half-integers (OpenCV at integers), so ``c' = (c + 0.5) scale``."""
    return np.array([[camera.fx * scale, 0.0, (camera.cx + 0.5) * scale],
                     [0.0, camera.fy * scale, (camera.cy + 0.5) * scale],
                     [0.0, 0.0, 1.0]])


def _log_camera(rr, rec, path: str, camera, scale: float, size: tuple[int, int], depth: float) -> None:
    rec.log(path, rr.Transform3D(translation=camera.center_W, mat3x3=camera.R_WC), static=True)
    rec.log(path, rr.Pinhole(image_from_camera=_pinhole_K(camera, scale), resolution=[size[0], size[1]],
                             camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=depth), static=True)


def _write_images(rr, rec, path: str, video: Path, camera, frames: np.ndarray, times_ns: np.ndarray,
                  frame_index: np.ndarray, config: ViewConfig) -> int:
    """Decode ``video`` once, log the frames ``frames`` (one per time point) as JPEG; also logs the
    camera (fitted to the decoded size). Returns the number of images logged."""
    import cv2

    from vimocap.vision.observations import fit_camera_to_image, read_video_frames

    wanted: dict[int, list[int]] = {}
    for i, f in enumerate(frames):
        wanted.setdefault(int(f), []).append(i)
    last = max(wanted) if wanted else -1
    logged = 0
    seen: set[int] = set()
    fitted = None
    for n, frame in enumerate(read_video_frames(video)):
        if fitted is None:
            h, w = frame.shape[:2]
            fitted = fit_camera_to_image(camera, (w, h))
            if (w, h) != camera.size:
                log.info("%s: frames are %dx%d, calibration %dx%d: camera fitted (top-left aligned)",
                         video, w, h, *camera.size)
            scale = min(1.0, config.image_width / w)
            size = (max(1, int(round(w * scale))), max(1, int(round(h * scale))))
            _log_camera(rr, rec, path, fitted, size[0] / w, size, config.frustum_depth)
        if n > last:
            break
        if n not in wanted:
            continue
        small = frame if size == (frame.shape[1], frame.shape[0]) else cv2.resize(frame, size,
                                                                                   interpolation=cv2.INTER_AREA)
        ok, jpeg = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, int(config.jpeg_quality)])
        if not ok:
            raise ValueError(f"{video}: frame {n}: JPEG encoding failed")
        image = rr.EncodedImage(contents=jpeg.tobytes(), media_type="image/jpeg")
        seen.add(n)
        for i in wanted[n]:
            rec.set_time(TIMELINE, duration=times_ns[i])
            rec.set_time(FRAME_TIMELINE, sequence=int(frame_index[i]))
            rec.log(path, image)
            logged += 1
    if fitted is None:
        log.warning("%s: no frame could be decoded: camera %s without images", video, camera.name)
        _log_camera(rr, rec, path, camera, 1.0, camera.size, config.frustum_depth)
    missing = sum(len(v) for k, v in wanted.items() if k not in seen)
    if missing:
        log.warning("%s: %d of %d time points fall outside the video's frames: no image there", video, missing,
                    len(frames))
    return logged


def _load_session(result):
    from vimocap.session.io import load_cameras, load_session

    folder = result.session_path()
    try:
        session = load_session(folder)
        cameras = load_cameras(session)
    except ValueError as exc:
        log.warning("session %s not readable (%s): the recording has no cameras or images", folder, exc)
        return None, []
    return session, cameras


@contextlib.contextmanager
def _strict(rr):
    """rerun logs (rather than raises) errors in archetypes unless strict: raise them while writing."""
    getter, setter = getattr(rr, "strict_mode", None), getattr(rr, "set_strict_mode", None)
    if getter is None or setter is None:
        yield
        return
    before = getter()
    setter(True)
    try:
        yield
    finally:
        setter(before)


def write_recording(result, out, config: ViewConfig = ViewConfig(), *, session=None, cameras=None) -> Path:
    """Write ``result`` (a :class:`~vimocap.results.TrackingResult` or a RESULT folder) as a rerun
    recording to ``out`` (``.rrd``; atomically: a temporary file beside it, then a rename).

    session, cameras: the session (and its calibrated cameras) to draw; default: the result's
    session folder (:meth:`TrackingResult.session_path`), skipped with a warning when unreadable.
    Returns the path written. See the module docstring for what the recording holds.
    """
    from vimocap.body.fk import forward_kinematics
    from vimocap.results.format import TrackingResult, load_result

    if not isinstance(config, ViewConfig):
        raise ValueError(f"config: expected a ViewConfig, got {type(config).__name__}")
    if not isinstance(result, TrackingResult):
        result = load_result(result)
    out = Path(out)
    if out.suffix != ".rrd":
        raise ValueError(f"out: expected a file name ending in .rrd, got {str(out)!r}")
    if out.is_dir():
        raise ValueError(f"out: {str(out)!r} is a folder; expected a .rrd file name")
    if not out.parent.is_dir():
        raise ValueError(f"out: folder {str(out.parent)!r} does not exist")
    rr = import_rerun()

    a = result.arrays
    model = result.model
    sel = np.arange(0, result.frames, config.every)
    if sel.size == 0:
        raise ValueError(f"{result.folder or 'result'}: the result has no frames to show")
    times, frame_index = a["times"][sel], a["frame_index"][sel]
    times_ns = _nanoseconds(times)  # rounded: rerun would truncate float seconds
    joints = a["joints"][sel]
    T = sel.size
    if session is None:
        session, cameras = _load_session(result)
    elif cameras is None:
        from vimocap.session.io import load_cameras

        cameras = load_cameras(session)
    cameras = list(cameras or [])

    R_WB, p_WB = forward_kinematics(model, a["poses"][sel])
    pairs = bone_pairs(model, [str(n) for n in a["joint_names"]])
    names = [str(n) for n in a["sensor_names"]]
    R_WS, origin_S = sensor_frames(model, names, a["q_IS_virtual_wxyz"][sel], a["R_WI"], a["R_BS"], R_WB, p_WB,
                                   session)
    roles = [str(r) for r in a["sensor_roles"]]

    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    os.close(fd)
    rec = rr.RecordingStream("vimocap", recording_id=None)
    try:
        with _strict(rr):
            rec.save(tmp)
            for switch in ("set_log_time_enabled", "set_log_tick_enabled"):  # only our timelines
                if hasattr(rec, switch):
                    getattr(rec, switch)(False)
            if hasattr(rec, "send_recording_name"):
                rec.send_recording_name(result.folder.name if result.folder is not None else "vimocap result")
            if hasattr(rr, "is_enabled") and not rr.is_enabled(rec):
                raise ValueError("rerun logging is disabled (environment variable RERUN=off?): nothing to write")
            indexes = [rr.TimeColumn(TIMELINE, duration=times_ns), rr.TimeColumn(FRAME_TIMELINE, sequence=frame_index)]
            rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

            # skeleton
            J = joints.shape[1]
            rec.send_columns("world/skeleton/joints", indexes=indexes,
                             columns=rr.Points3D.columns(positions=joints.reshape(-1, 3),
                                                         radii=np.full(T * J, 0.015)).partition([J] * T))
            B = pairs.shape[0]
            if B:
                strips = joints[:, pairs.reshape(-1)].reshape(T * B, 2, 3)
                rec.send_columns("world/skeleton/bones", indexes=indexes,
                                 columns=rr.LineStrips3D.columns(strips=list(strips)).partition([B] * T))

            # body capsules
            start, q_wxyz, length, radius, seg = capsule_poses(model, R_WB, p_WB)
            K = length.size
            if K:
                colours = np.array([_SIDE_COLOURS[_side(model.segment_names[k])] for k in seg], dtype=np.uint8)
                if hasattr(rr, "Capsules3D"):
                    cols = rr.Capsules3D.columns(lengths=np.tile(length, T), radii=np.tile(radius, T),
                                                 translations=start.reshape(-1, 3),
                                                 quaternions=q_wxyz[..., [1, 2, 3, 0]].reshape(-1, 4),  # xyzw
                                                 colors=np.tile(colours, (T, 1)))
                else:  # thick lines along the capsule axes
                    rot_z = _rotate_z(q_wxyz, length)
                    ends = np.stack([start, start + rot_z], axis=2)
                    cols = rr.LineStrips3D.columns(strips=list(ends.reshape(-1, 2, 3)), radii=np.tile(radius, T),
                                                   colors=np.tile(colours, (T, 1)))
                rec.send_columns("world/body", indexes=indexes, columns=cols.partition([K] * T))

            # IMU frames
            n = len(names)
            if n:
                vec = np.swapaxes(R_WS, -1, -2) * config.axis_length  # rows: x, y, z axes of S in W
                rec.send_columns("world/imus/axes", indexes=indexes,
                                 columns=rr.Arrows3D.columns(
                                     vectors=vec.reshape(-1, 3), origins=np.repeat(origin_S, 3, axis=1).reshape(-1, 3),
                                     colors=np.tile(_AXIS_COLOURS, (T * n, 1))).partition([3 * n] * T))
                labels = [nm if r == "tracking" else f"{nm} ({r})" for nm, r in zip(names, roles)]
                rec.send_columns("world/imus/origins", indexes=indexes,
                                 columns=rr.Points3D.columns(positions=origin_S.reshape(-1, 3),
                                                             radii=np.full(T * n, 0.01),
                                                             labels=labels * T).partition([n] * T))

            # cameras and images
            n_images = 0
            if session is not None and cameras:
                frames = camera_frame_numbers(session, times, frame_index)
                for cam in cameras:
                    path = f"world/cameras/{cam.name}"
                    if config.images:
                        n_images += _write_images(rr, rec, path, session.path(session.camera(cam.name).video), cam,
                                                  frames[cam.name], times_ns, frame_index, config)
                    else:
                        _log_camera(rr, rec, path, cam, 1.0, cam.size, config.frustum_depth)
            rec.flush()
        rec.disconnect()
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)  # mkstemp makes it private; the recording is an ordinary output file
        os.replace(tmp, out)
    except BaseException:
        with contextlib.suppress(Exception):
            rec.disconnect()
        Path(tmp).unlink(missing_ok=True)
        raise
    log.info("wrote %s: %d time points, %d cameras, %d images, %d sensors, %d capsules", out, T, len(cameras),
             n_images, len(names), K)
    return out


def _nanoseconds(times: np.ndarray) -> np.ndarray:
    """Seconds as ``timedelta64[ns]``, rounded to the nearest nanosecond."""
    return np.rint(np.asarray(times, dtype=np.float64) * 1e9).astype(np.int64).astype("timedelta64[ns]")


def _rotate_z(q_wxyz: np.ndarray, length: np.ndarray) -> np.ndarray:
    """``q (0, 0, length)`` for (T, K, 4) quaternions and (K,) lengths."""
    from vimocap.geometry.quaternions import quat_to_matrix

    return quat_to_matrix(q_wxyz)[..., :, 2] * length[None, :, None]
