"""Left/right swaps of a 2D keypoint detector undone by the agreement of several views.

Single-view detectors (MediaPipe, OpenPose) confuse the subject's left and right in some views
and frames, for the whole body or for the legs or the arms alone. With three or more calibrated
views, the labelling that makes the views triangulate consistently is the right one, up to the
mirror image of every view at once, which anatomy decides (toes ahead of heels, world z up: the
left hip is on the left).

Names: keypoints are named ``r_<part>`` / ``l_<part>`` (the body model's matched points, e.g.
``r_hip``, or a detector's landmarks renamed, :func:`vimocap.perception.landmarks.swap_names`);
other names (``nose``, ``head``) have no side. ``legs`` and ``arms`` name the parts that flip
together; paired names in neither group (eyes, ears) flip with a whole-body swap only.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Sequence

import numpy as np

from vimocap.vision.camera import Camera, triangulate

log = logging.getLogger(__name__)

__all__ = ["LEGS", "ARMS", "left_right_permutation", "correct_left_right_swaps"]

#: Parts that flip together in a legs-only swap (the body model's names).
LEGS = ("hip", "knee", "ankle", "heel", "toe")
#: Parts that flip together in an arms-only swap (the body model's names).
ARMS = ("shoulder", "elbow", "hand")


def left_right_permutation(names: Sequence[str]) -> np.ndarray:
    """(J,) index permutation that exchanges ``r_*`` and ``l_*`` names (others stay)."""
    names = list(names)
    out = np.arange(len(names))
    for j, n in enumerate(names):
        if n.startswith(("r_", "l_")):
            other = ("l_" if n.startswith("r_") else "r_") + n[2:]
            if other in names:
                out[j] = names.index(other)
    return out


def _swap_scores(cameras, kps: np.ndarray, min_confidence: float) -> np.ndarray:
    """(K,) mean reprojection error (pixels) of all-view triangulation over the points seen twice or more,
    for K labellings kps (K, C, J, 3) at once (the mean, not the median: a mislabelled limb of one
    view is a few points among many); inf where no point is seen twice."""
    good = np.isfinite(kps[..., :2]).all(axis=-1) & (kps[..., 2] >= min_confidence)  # (K, C, J)
    uv = np.where(good[..., None], kps[..., :2], np.nan)
    X = triangulate(cameras, np.moveaxis(uv, 1, 2))  # (K, J, 3), NaN where seen fewer than twice
    K, _C, J = good.shape
    err = np.stack([np.linalg.norm(c.project(X.reshape(-1, 3)).reshape(K, J, 2) - uv[:, i], axis=-1)
                    for i, c in enumerate(cameras)], axis=1)  # (K, C, J)
    fin = np.isfinite(err)
    n = fin.sum(axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(fin, err, 0.0).sum(axis=(1, 2)) / n
    return np.where(n > 0, out, np.inf)


def _mirrored(cameras, kp: np.ndarray, good: np.ndarray, names: Sequence[str]) -> bool | None:
    """True when the triangulated skeleton's left is on its right (toes ahead of heels define forward,
    world z is up); None when the feet or the hips/shoulders are not seen."""
    use = good.sum(axis=0) >= 2
    uv = np.where(good[..., None], kp[..., :2], np.nan)
    X = triangulate(cameras, np.moveaxis(uv, 0, 1))
    X[~use] = np.nan
    idx = {n: i for i, n in enumerate(names)}

    def diff(a, b):
        if a in idx and b in idx:
            d = X[idx[a]] - X[idx[b]]
            return d if np.all(np.isfinite(d)) else None
        return None

    fwd = [d for d in (diff("r_toe", "r_heel"), diff("l_toe", "l_heel")) if d is not None]
    side = [d for d in (diff("l_hip", "r_hip"), diff("l_shoulder", "r_shoulder")) if d is not None]
    if not fwd or not side:
        return None
    left = np.cross([0.0, 0.0, 1.0], np.mean(fwd, axis=0))
    return bool(np.dot(np.mean(side, axis=0), left) < 0)


def correct_left_right_swaps(cameras: Sequence[Camera], keypoints, names: Sequence[str], *,
                             min_confidence: float = 0.5, min_gain: float = 0.7, legs: Sequence[str] = LEGS,
                             arms: Sequence[str] = ARMS) -> tuple[np.ndarray, np.ndarray]:
    """Undo left/right confusions of a 2D detector in some views of one frame.

    keypoints: (C, J, 3) keypoints (u, v, confidence) in the cameras' pixels; names: their J names
    (``r_*``/``l_*`` pairs; ``legs`` and ``arms`` the parts of each group). Needs >= 3 cameras. The score of a
    labelling is the mean multi-view reprojection error. First every whole-body swap of a set of views is
    tried (sets and their complements are the same labelling up to a mirror), then each view's legs and arms
    on their own (the best change first, repeated while one gains); a change is kept only when it brings the
    score below ``min_gain`` times the current one. Consistency cannot tell a labelling from its mirror image
    (every view swapped): that is decided by anatomy where the feet are seen (the toes point forward, world z
    is up, the left hip and shoulder are on the left), else by swapping as few views as possible. Returns
    (corrected keypoints (C, J, 3), swapped (C, 3) bool: whole body, legs only, arms only).
    """
    cams = list(cameras)
    kp = np.array(keypoints, dtype=np.float64, copy=True)
    C = len(cams)
    if kp.ndim != 3 or kp.shape[0] != C or kp.shape[2] != 3 or kp.shape[1] != len(names):
        raise ValueError(f"keypoints: expected ({C}, {len(names)}, 3), got {kp.shape}")
    if C < 3:
        return kp, np.zeros((C, 3), dtype=bool)
    perm = left_right_permutation(names)
    sided = [j for j, n in enumerate(names) if n[:2] in ("r_", "l_") and perm[j] != j]
    groups = [np.array([j for j in sided if names[j][2:] in part], dtype=np.int64) for part in (legs, arms)]
    rest = np.array([j for j in sided if names[j][2:] not in tuple(legs) + tuple(arms)], dtype=np.int64)

    def labelled(state):  # state (C, 2) bool: legs / arms of each view swapped
        k = kp.copy()
        for c in range(C):
            for g, rows in enumerate(groups):
                if state[c, g] and rows.size:
                    k[c, rows] = kp[c][perm[rows]]
            if state[c].all() and rest.size:  # a whole-body swap takes the face along
                k[c, rest] = kp[c][perm[rest]]
        return k

    def scores(states):
        return _swap_scores(cams, np.stack([labelled(st) for st in states]), min_confidence)

    state = np.zeros((C, 2), dtype=bool)
    best = float(scores([state])[0])
    trials = []
    for n_swap in range(1, C // 2 + 1):
        for views in itertools.combinations(range(1, C), n_swap):  # view 0 fixed: the rest is the mirror
            trial = np.zeros((C, 2), dtype=bool)
            trial[list(views)] = True
            trials.append(trial)
    for trial, sc in zip(trials, scores(trials) if trials else []):  # taken in order, each against the best so far
        if sc < min_gain * best:
            state, best = trial, float(sc)
    # then single views' legs or arms, the best change first, while one gains (taking the first
    # that gains can swap a correct view's legs to agree with a wrong one)
    for _ in range(2 * C):
        trials = []
        for g in range(len(groups)):
            for c in range(C):
                trial = state.copy()
                trial[c, g] = ~trial[c, g]
                trials.append(trial)
        sc = scores(trials)
        i = int(np.argmin(sc))
        if not sc[i] < min_gain * best:
            break
        state, best = trials[i], float(sc[i])
    k = labelled(state)
    mirrored = _mirrored(cams, k, np.isfinite(k[..., :2]).all(axis=-1) & (k[..., 2] >= min_confidence), names)
    if mirrored or (mirrored is None and state.sum() > state.size / 2):
        state = ~state
        k = labelled(state)
    flips = np.stack([state[:, 0] & state[:, 1], state[:, 0] & ~state[:, 1], state[:, 1] & ~state[:, 0]], axis=1)
    if flips.any():
        log.debug("left/right swaps corrected (views x [body, legs, arms]): %s", flips.astype(int).tolist())
    return k, flips
