"""Does a triangulated skeleton agree with the IMU-posed body? (the subject check of ``vimocap detect``).

A person's 2D keypoints can triangulate consistently in every view and still be someone else's
(a passer-by whom the detector prefers in all views). The body-worn IMUs tell: the segments they
pose must point where the triangulated limbs point. The comparison is heading-free, so that it
works before ``vimocap calibrate`` has found the heading of ``R_WI``: per tracked segment, its
long axis's *inclination* (angle to the vertical, ``arccos(up . a)`` in ``[0, pi]``) from the IMU,

    a_I = R_IS R_BS^T a_B        (``R_IB = R_IS R_BS^T``, a_B the segment's long axis in ``B``),

is compared with that of the triangulated limb (proximal to distal landmark, e.g. knee -> ankle
for a shank) in ``W``. Both ``W`` and ``I`` are gravity-aligned and Z-up (docs/design.md §1):
a rotation about the vertical (the unknown heading) changes neither inclination; ``R_WI``, where
known, corrects what tilt it has. The axis is directed (proximal -> distal), so a limb pointing
up and one pointing down differ by up to pi; an undirected line would confuse them.

- :func:`limb_segments`: the long axes ``a_B`` and the MediaPipe-33 landmarks of the sensors'
  segments (thighs, shanks, feet, upper arms, forearms) from a body model.
- :func:`inclination_errors`: per frame and segment, the absolute difference of the two
  inclinations (rad).
- :func:`imu_agreement`: per frame, their median over the segments that both have (rad), with
  the left/right labelling that agrees best where asked (a detector's whole-body swap in every
  view is still the subject).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from vimocap.body.model import BodyModel
from vimocap.perception.landmarks import swap_names
from vimocap.vision.keypoint_swaps import left_right_permutation
from vimocap.vision.keypoints import MEDIAPIPE_33

__all__ = ["LIMB_LANDMARKS", "LimbSegments", "limb_segments", "inclination_errors", "imu_agreement",
           "MEDIAPIPE_MIRROR"]

#: segment -> ((proximal, distal) joint positions of the model, (proximal, distal) MediaPipe landmarks)
LIMB_LANDMARKS: dict[str, tuple[tuple[str, str], tuple[str, str]]] = {
    f"{s}_{seg}": ((f"{s}_{a}", f"{s}_{b}"), (f"{side}_{la}", f"{side}_{lb}"))
    for s, side in (("r", "right"), ("l", "left"))
    for seg, a, b, la, lb in (("thigh", "hip", "knee", "hip", "knee"), ("shank", "knee", "ankle", "knee", "ankle"),
                              ("foot", "heel", "toe", "heel", "foot_index"),
                              ("upper_arm", "shoulder", "elbow", "shoulder", "elbow"),
                              ("forearm", "elbow", "hand", "elbow", "wrist"))
}

#: MediaPipe-33 landmark index of each landmark's other side (left <-> right; the nose stays).
MEDIAPIPE_MIRROR: np.ndarray = left_right_permutation(swap_names(MEDIAPIPE_33))


@dataclass(frozen=True)
class LimbSegments:
    """The sensors whose segments the landmarks show: sensors (n,) indices into the session's
    sensors, segments (n,) their names, axis_B (n, 3) unit long axes (proximal -> distal joint) in
    the segment frame ``B``, proximal / distal (n,) MediaPipe-33 landmark indices."""

    sensors: np.ndarray
    segments: tuple[str, ...]
    axis_B: np.ndarray
    proximal: np.ndarray
    distal: np.ndarray

    def __len__(self) -> int:
        return len(self.segments)


def limb_segments(model: BodyModel, sensor_segments) -> LimbSegments:
    """:class:`LimbSegments` of the sensors on ``sensor_segments`` (one segment name per sensor) that
    :data:`LIMB_LANDMARKS` names and ``model`` has (with both joint positions); the others are
    left out. The long axis is the model's zero pose's proximal -> distal joint position, turned
    into ``B`` by ``rest_R_WB^T``."""
    from vimocap.body.fk import joint_positions

    names = tuple(model.joint_position_names)
    P0 = joint_positions(model, model.zero_pose())  # (P, 3) in W
    sensors, segs, axes, prox, dist = [], [], [], [], []
    for i, seg in enumerate(sensor_segments):
        if seg not in LIMB_LANDMARKS or seg not in model.segment_names:
            continue
        (a, b), (la, lb) = LIMB_LANDMARKS[seg]
        if a not in names or b not in names:
            continue
        d_W = P0[names.index(b)] - P0[names.index(a)]
        n = float(np.linalg.norm(d_W))
        if n < 1e-9:
            continue
        sensors.append(i)
        segs.append(seg)
        axes.append(model.rest_R_WB[model.segment_index(seg)].T @ (d_W / n))
        prox.append(MEDIAPIPE_33.index(la))
        dist.append(MEDIAPIPE_33.index(lb))
    return LimbSegments(np.array(sensors, dtype=np.int64), tuple(segs), np.array(axes, dtype=np.float64).reshape(-1, 3),
                        np.array(prox, dtype=np.int64), np.array(dist, dtype=np.int64))


def _inclination(v: np.ndarray) -> np.ndarray:
    """Angle (rad, [0, pi]) of the vectors (..., 3) to +Z; NaN for zero or non-finite ones."""
    n = np.linalg.norm(v, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = v[..., 2] / n
    return np.where(n > 1e-9, np.arccos(np.clip(c, -1.0, 1.0)), np.nan)


def inclination_errors(points_W, R_IS, R_BS, axis_B, proximal, distal, R_WI=None) -> np.ndarray:
    """Per frame and segment, ``|incl(R_WI R_IS R_BS^T a_B) - incl(X_distal - X_proximal)|`` (rad, [0, pi]).

    points_W: (F, L, 3) triangulated landmarks in ``W`` (Z up), metres, NaN where missing.
    R_IS: (F, n, 3, 3) the segments' sensors' orientations in ``I`` (gravity-aligned, Z up), NaN
    where missing. R_BS: (n, 3, 3) the sensors' mountings. axis_B: (n, 3) the segments' long axes
    in ``B`` (proximal -> distal). proximal, distal: (n,) landmark indices into L. R_WI: (3, 3)
    (only its tilt matters; None: identity, the usual Z-up IMU frame before calibration).
    Returns (F, n), NaN where a landmark or the orientation is missing.
    """
    X = np.asarray(points_W, dtype=np.float64)
    R = np.asarray(R_IS, dtype=np.float64)
    R_BS = np.asarray(R_BS, dtype=np.float64)
    a_B = np.asarray(axis_B, dtype=np.float64)
    prox, dist = np.asarray(proximal, dtype=np.int64), np.asarray(distal, dtype=np.int64)
    n = a_B.shape[0]
    if X.ndim != 3 or X.shape[-1] != 3:
        raise ValueError(f"points_W: expected (F, L, 3), got {X.shape}")
    if R.shape != (X.shape[0], n, 3, 3) or R_BS.shape != (n, 3, 3) or a_B.shape != (n, 3):
        raise ValueError(f"R_IS, R_BS, axis_B: expected ({X.shape[0]}, {n}, 3, 3), ({n}, 3, 3), ({n}, 3); got "
                         f"{R.shape}, {R_BS.shape}, {a_B.shape}")
    if prox.shape != (n,) or dist.shape != (n,):
        raise ValueError(f"proximal, distal: expected ({n},) landmark indices, got {prox.shape}, {dist.shape}")
    a_S = np.einsum("nji,nj->ni", R_BS, a_B)  # R_BS^T a_B: the axis in the sensor frame
    a_I = np.einsum("fnij,nj->fni", R, a_S)  # (F, n, 3)
    if R_WI is not None:
        a_I = a_I @ np.asarray(R_WI, dtype=np.float64).T
    limb = X[:, dist] - X[:, prox]  # (F, n, 3)
    return np.abs(_inclination(a_I) - _inclination(limb))


def imu_agreement(points_W, R_IS, R_BS, axis_B, proximal, distal, *, R_WI=None, mirror=None,
                  min_segments: int = 1) -> np.ndarray:
    """Per frame, the median over segments of :func:`inclination_errors` (rad), NaN where fewer than
    ``min_segments`` segments have both. mirror: (L,) landmark permutation that exchanges left and
    right (:data:`MEDIAPIPE_MIRROR`): then the smaller of the two labellings' medians (the same
    person with the detector's left and right swapped in every view). Arguments as in
    :func:`inclination_errors`; returns (F,)."""
    def median(err: np.ndarray) -> np.ndarray:
        if not err.shape[1]:
            return np.full(err.shape[0], np.nan)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # frames without a segment: NaN
            out = np.nanmedian(err, axis=1)
        return np.where(np.isfinite(err).sum(axis=1) >= max(1, min_segments), out, np.nan)

    out = median(inclination_errors(points_W, R_IS, R_BS, axis_B, proximal, distal, R_WI))
    if mirror is not None:
        m = np.asarray(mirror, dtype=np.int64)
        X = np.asarray(points_W, dtype=np.float64)
        out = np.fmin(out, median(inclination_errors(X[:, m], R_IS, R_BS, axis_B, proximal, distal, R_WI)))
    return out
