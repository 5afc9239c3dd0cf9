"""Person masks over time: centred temporal smoothing and the subject's region.

:func:`smooth_masks` fills one-frame holes without delaying anything: a pixel is foreground in
frame ``t`` where the detector's probability says so in ``t``, or where it says so in both
``t - 1`` and ``t + 1`` (offline, so the window is centred: a fast limb is kept where frame ``t``
sees it, never where it was). :func:`subject_mask` keeps the blobs of a mask that belong to the
subject: those that touch the subject's keypoint region (other people, a post the hand grasps
away from the body, specks of background are dropped).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["fill_between", "smooth_masks", "keypoint_box", "subject_mask", "skeleton_region", "MEDIAPIPE_BONES",
           "SubjectCut", "subject_from_keypoints"]

#: Landmark pairs (MediaPipe 33 indices) drawn by :func:`skeleton_region`: arms and hands, trunk
#: outline, legs and feet, shoulders to ears.
MEDIAPIPE_BONES = ((11, 13), (13, 15), (15, 17), (15, 19), (15, 21), (12, 14), (14, 16), (16, 18), (16, 20), (16, 22),
                   (11, 12), (11, 23), (12, 24), (23, 24), (23, 25), (25, 27), (27, 29), (27, 31), (29, 31),
                   (24, 26), (26, 28), (28, 30), (28, 32), (30, 32), (11, 7), (12, 8), (7, 8))
_TRUNK = (11, 12, 24, 23)


def smooth_masks(probabilities: Iterable[np.ndarray], threshold: float = 0.5) -> Iterator[np.ndarray]:
    """0/1 uint8 masks (H, W) from per-frame person probabilities (H, W) in [0, 1], in order.

    ``mask_t = p_t > threshold  or  (p_{t-1} > threshold and p_{t+1} > threshold)``; the first and
    last frames have one neighbour and keep their own mask. Yields one mask per input, one frame
    behind the input (the next frame is needed first)."""
    if not 0.0 <= threshold < 1.0:
        raise ValueError(f"threshold: expected in [0, 1), got {threshold!r}")
    prev = cur = None
    for p in probabilities:
        nxt = np.asarray(p) > threshold
        if cur is not None:
            yield fill_between(prev, cur, nxt).astype(np.uint8)
        prev, cur = cur, nxt
    if cur is not None:
        yield cur.astype(np.uint8)


def fill_between(prev: np.ndarray | None, cur: np.ndarray, nxt: np.ndarray | None) -> np.ndarray:
    """Frame ``cur``'s bool mask (H, W) with the pixels that both neighbours hold added (a neighbour
    that is None, at either end of the video, adds nothing)."""
    return cur if prev is None or nxt is None else cur | (prev & nxt)


def keypoint_box(keypoints, image_size: tuple[int, int], *, min_confidence: float = 0.3,
                 margin: float = 0.15) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1) pixel box around the confident keypoints (L, 3), grown by ``margin`` of its
    larger side on every side and clipped to the image (w, h); None with fewer than 3 keypoints."""
    k = np.asarray(keypoints, dtype=np.float64)
    ok = np.isfinite(k[:, :2]).all(axis=1) & (k[:, 2] >= min_confidence)
    if ok.sum() < 3:
        return None
    lo, hi = k[ok, :2].min(axis=0), k[ok, :2].max(axis=0)
    pad = margin * float(np.max(hi - lo))
    w, h = image_size
    x0, y0 = max(0, int(np.floor(lo[0] - pad))), max(0, int(np.floor(lo[1] - pad)))
    x1, y1 = min(w, int(np.ceil(hi[0] + pad)) + 1), min(h, int(np.ceil(hi[1] + pad)) + 1)
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1


def skeleton_region(keypoints, image_size: tuple[int, int], radius: float, *,
                    min_confidence: float = 0.3) -> np.ndarray | None:
    """0/1 uint8 (h, w): the pixels within ``radius`` pixels of the subject's skeleton (MediaPipe 33
    keypoints (33, 3): the bones of :data:`MEDIAPIPE_BONES` between confident landmarks, the trunk
    filled, a disc around the head); None where fewer than 8 landmarks are confident."""
    k = np.asarray(keypoints, dtype=np.float64)
    ok = np.isfinite(k[:, :2]).all(axis=1) & (k[:, 2] >= min_confidence)
    if k.shape != (33, 3):
        raise ValueError(f"keypoints: expected MediaPipe's (33, 3), got {k.shape}")
    if ok.sum() < 8:
        return None
    w, h = image_size
    out = np.zeros((h, w), np.uint8)
    r = max(1, int(round(radius)))
    pts = np.round(k[:, :2]).astype(np.int32)
    for a, b in MEDIAPIPE_BONES:
        if ok[a] and ok[b]:
            cv2.line(out, tuple(int(v) for v in pts[a]), tuple(int(v) for v in pts[b]), 1, thickness=2 * r)
    if ok[list(_TRUNK)].all():
        cv2.fillPoly(out, [pts[list(_TRUNK)]], 1)
    face = [j for j in range(11) if ok[j]]
    if face:
        c = k[face, :2].mean(axis=0)
        cv2.circle(out, (int(round(c[0])), int(round(c[1]))), int(round(1.5 * r)), 1, thickness=-1)
    return out


def subject_mask(mask: np.ndarray, box: tuple[int, int, int, int] | None,
                 clip: tuple[int, int, int, int] | None = None, region: np.ndarray | None = None) -> np.ndarray:
    """The 8-connected blobs of a 0/1 mask (H, W) that reach into ``box`` (x0, y0, x1, y1), cut to
    ``clip`` (a larger box: a second person touching the subject's box is cut off there) and to
    ``region`` (0/1 (H, W), e.g. :func:`skeleton_region`: a person touching the subject is cut off
    where they leave it); an empty mask where ``box`` is None (nobody found)."""
    full = np.asarray(mask)
    full = full.view(np.uint8) if full.dtype == bool else (full > 0).view(np.uint8)
    out = np.zeros(full.shape, np.uint8)
    if box is None:
        return out
    # everything happens inside the clip box (the whole image without one): blobs are cut there anyway
    cx0, cy0, cx1, cy1 = (0, 0, full.shape[1], full.shape[0]) if clip is None else clip
    m = np.ascontiguousarray(full[cy0:cy1, cx0:cx1])
    # (connectedComponentsWithStats is several times slower than the labels alone)
    n, labels = cv2.connectedComponents(m, connectivity=8)
    bx0, by0, bx1, by1 = (max(0, v) for v in (box[0] - cx0, box[1] - cy0, box[2] - cx0, box[3] - cy0))
    inside = labels[by0:by1, bx0:bx1]
    if n <= 9:  # a few blobs: one comparison each beats counting every label
        keep = [k for k in range(1, n) if (inside == k).any()]
    else:
        keep = np.flatnonzero(np.bincount(inside.ravel(), minlength=n)[1:]).tolist()
        keep = [k + 1 for k in keep]
    if len(keep) < n - 1:
        if len(keep) <= 8:
            m = np.zeros_like(m)
            for k in keep:
                m |= cv2.compare(labels, k, cv2.CMP_EQ) // 255  # type: ignore[call-overload]  # stubs lack scalar src2
        else:
            lut = np.zeros(n, np.uint8)
            lut[keep] = 1
            m = lut[labels]
    if region is not None:
        m = m & (np.asarray(region)[cy0:cy1, cx0:cx1] > 0).view(np.uint8)
    out[cy0:cy1, cx0:cx1] = m
    return out


@dataclass(frozen=True)
class SubjectCut:
    """How :func:`subject_from_keypoints` cuts a frame's mask to the subject: box_margin, clip_margin:
    the keypoint box grown by these fractions of its larger side (blobs reaching into the first are
    the subject's, cut to the second); skeleton_radius: the band around the keypoints' skeleton, a
    fraction of the box diagonal (0: no band)."""

    box_margin: float = 0.1
    clip_margin: float = 0.35
    skeleton_radius: float = 0.08


def subject_from_keypoints(mask: np.ndarray, keypoints: np.ndarray | None, cut: SubjectCut = SubjectCut()) -> np.ndarray:
    """The subject's part (0/1 uint8 (H, W)) of a frame's mask (H, W) from its MediaPipe keypoints
    (33, 3) in the mask's pixels: :func:`subject_mask` with the boxes and the skeleton band of ``cut``;
    empty without keypoints."""
    out = np.zeros(mask.shape, dtype=np.uint8)
    if keypoints is None:
        return out
    size = (mask.shape[1], mask.shape[0])
    box = keypoint_box(keypoints, size, min_confidence=0.3, margin=cut.box_margin)
    clip = keypoint_box(keypoints, size, min_confidence=0.3, margin=cut.clip_margin)
    if box is None or clip is None:  # (the clip box holds the box: both are None or neither)
        return out
    # everything inside the clip box, outside of which nothing is kept: the skeleton's band is drawn
    # there only, not over the whole frame
    x0, y0, x1, y1 = clip
    region = None
    if cut.skeleton_radius > 0:
        local = np.array(keypoints, dtype=np.float64, copy=True)
        local[:, 0] -= x0
        local[:, 1] -= y0
        region = skeleton_region(local, (x1 - x0, y1 - y0),
                                 cut.skeleton_radius * float(np.hypot(box[2] - box[0], box[3] - box[1])))
    inner = (box[0] - x0, box[1] - y0, box[2] - x0, box[3] - y0)
    out[y0:y1, x0:x1] = subject_mask(mask[y0:y1, x0:x1], inner, None, region)
    return out
