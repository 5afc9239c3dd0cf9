"""Overlay images: the tracked model's capsule silhouette (filled, with its outline) drawn onto a
few camera frames, downscaled.

Camera ``k``'s frame of tracked frame ``i``: the reference camera's ``frame_index[i]``, another
camera's ``round((times[i] - o_k) fps_k / (1 + d_k))`` with the ``[sync]`` offset ``o_k`` and
drift ``d_k`` (offset 0 without a ``[sync]`` section, with a warning).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from vimocap.session.timing import camera_frame_numbers  # noqa: F401 (re-exported)

__all__ = ["Overlay", "camera_frame_numbers", "pick_frames", "overlay_images"]

log = logging.getLogger(__name__)

#: BGR colours of the outlines: primary result, comparison (matplotlib's C1 orange and C2 green
#: would clash with the plots' blue; these stand out on video).
OUTLINE_BGR = ((0, 140, 255), (255, 255, 0))


@dataclass(frozen=True)
class Overlay:
    """One camera's overlay strip: ``image`` (H, W, 3) BGR uint8 of its frames side by side;
    ``frames`` the video frame numbers, ``tracked`` the tracked-frame indices, ``times`` (s)."""

    camera: str
    image: np.ndarray
    frames: tuple[int, ...]
    tracked: tuple[int, ...]
    times: tuple[float, ...]


def pick_frames(T: int, count: int) -> np.ndarray:
    """``count`` tracked-frame indices spread over ``T`` frames (away from the ends), unique."""
    if T <= 0 or count <= 0:
        return np.zeros(0, dtype=np.int64)
    q = (np.arange(count) + 0.5) / count
    return np.unique(np.clip(np.round(q * (T - 1)).astype(np.int64), 0, T - 1))


def _decode(video, wanted: set[int]) -> dict[int, np.ndarray]:
    """The frames ``wanted`` of ``video`` (BGR), decoding in order; the others are only grabbed
    (decoded, not converted), which is cheaper than reading every frame: the conversion and the
    copy of the frames not wanted are skipped."""
    from pathlib import Path

    got: dict[int, np.ndarray] = {}
    if not wanted:
        return got
    if not Path(video).is_file():
        raise ValueError(f"{video}: video file not found")
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise ValueError(f"{video}: OpenCV cannot open the video")
    try:
        last = max(wanted)
        for n in range(last + 1):
            if not cap.grab():
                break
            if n in wanted:
                ok, frame = cap.retrieve()
                if ok:
                    got[n] = frame
    finally:
        cap.release()
    return got


def _draw(frame: np.ndarray, masks: Sequence[np.ndarray]) -> np.ndarray:
    """``frame`` with each mask's fill (primary only, translucent) and outline drawn."""
    out = frame.astype(np.float32)
    if masks:
        m = masks[0].astype(bool)
        color = np.array(OUTLINE_BGR[0], dtype=np.float32)
        out[m] = 0.6 * out[m] + 0.4 * color
    out = out.astype(np.uint8)
    for k, mask in enumerate(masks):
        contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(out, contours, -1, OUTLINE_BGR[k % len(OUTLINE_BGR)], 1, lineType=cv2.LINE_AA)
    return out


def _label(img: np.ndarray, text: str) -> None:
    scale = max(0.3, img.shape[1] / 700.0)
    org = (4, int(14 * scale / 0.45))
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)


def overlay_images(session, cameras, results: Sequence, tracked: Sequence[int] | np.ndarray, *,
                   width: int = 320) -> list[Overlay]:
    """One :class:`Overlay` per camera of ``session`` (``cameras``: its full-resolution
    :class:`~vimocap.vision.Camera` list, same order) for the tracked frames ``tracked`` of
    ``results[0]``; the other results' outlines (the comparison, matched by time) are drawn too.
    Each frame is downscaled to ``width`` pixels (never enlarged). A camera whose video cannot
    be decoded is skipped with a warning."""
    from vimocap.vision.body_silhouettes import BodySilhouettes, result_shape
    from vimocap.vision.observations import fit_camera_to_image

    primary = results[0]
    tracked = [int(i) for i in tracked]
    if not tracked:
        return []
    times = primary.times[tracked]
    numbers = camera_frame_numbers(session, primary.times, primary.arrays["frame_index"])
    others = []
    for r in results[1:]:  # the comparison's frame nearest in time to each chosen frame
        if r.frames == 0:
            continue
        j = np.clip(np.searchsorted(r.times, times), 0, r.frames - 1)
        j0 = np.clip(j - 1, 0, r.frames - 1)
        j = np.where(np.abs(r.times[j0] - times) < np.abs(r.times[j] - times), j0, j)
        others.append((r, j))
    # each result outlined as it was tracked (its capsules or its surface)
    draw = {id(r): BodySilhouettes(r.model, result_shape(r.config)) for r in [primary] + [r for r, _j in others]}
    out: list[Overlay] = []
    for cam in cameras:
        entry = session.camera(cam.name)
        frames = numbers[cam.name][tracked]
        try:
            decoded = _decode(session.path(entry.video), {int(f) for f in frames if f >= 0})
        except ValueError as exc:
            log.warning("camera %s: no overlay (%s)", cam.name, exc)
            continue
        tiles = []
        shown_f, shown_i, shown_t = [], [], []
        for k, (i, f) in enumerate(zip(tracked, frames)):
            frame = decoded.get(int(f))
            if frame is None:
                continue
            h, w = frame.shape[:2]
            scale = min(1.0, width / w)
            size = (max(1, int(round(w * scale))), max(1, int(round(h * scale))))
            small = frame if size == (w, h) else cv2.resize(frame, size, interpolation=cv2.INTER_AREA)
            fitted = fit_camera_to_image(cam, (w, h)).resized(*size)
            masks = [draw[id(primary)]([fitted], primary.poses[i:i + 1])[0, 0]]
            for r, j in others:
                masks.append(draw[id(r)]([fitted], r.poses[j[k]:j[k] + 1])[0, 0])
            tile = _draw(small, masks)
            _label(tile, f"{cam.name} #{int(f)}  t={primary.times[i]:.2f}s")
            tiles.append(tile)
            shown_f.append(int(f))
            shown_i.append(i)
            shown_t.append(float(primary.times[i]))
        if not tiles:
            log.warning("camera %s: none of frames %s could be decoded: no overlay", cam.name, frames.tolist())
            continue
        H = max(t.shape[0] for t in tiles)
        gap = np.full((H, 4, 3), 255, dtype=np.uint8)
        row = []
        for t in tiles:
            if t.shape[0] < H:
                t = np.vstack([t, np.full((H - t.shape[0], t.shape[1], 3), 255, dtype=np.uint8)])
            row += [t, gap]
        out.append(Overlay(cam.name, np.hstack(row[:-1]), tuple(shown_f), tuple(shown_i), tuple(shown_t)))
    return out
