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

__all__ = ["LEGS", "ARMS", "left_right_permutation", "correct_left_right_swaps", "correct_left_right_swaps_frames"]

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


def _triangulate_unique(cameras, uv: np.ndarray) -> np.ndarray:
    """:func:`~vimocap.vision.camera.triangulate` of uv (M, C, 2), each distinct row solved once (the
    labellings of one frame share most of their points: a leg's landmarks do not change when an arm
    is relabelled). Identical rows give identical points, so this is triangulate's result exactly."""
    M = uv.shape[0]
    if M == 0:
        return np.empty((0, 3))
    rows = np.ascontiguousarray(uv.reshape(M, -1)).view(np.dtype((np.void, uv.itemsize * uv[0].size))).ravel()
    _, first, inverse = np.unique(rows, return_index=True, return_inverse=True)
    return triangulate(cameras, uv[first])[inverse.ravel()]


def _swap_scores(cameras, kps: np.ndarray, min_confidence: float) -> np.ndarray:
    """(K,) mean reprojection error (pixels) of all-view triangulation over the points seen twice or more,
    for K labellings kps (K, C, J, 3) at once (the mean, not the median: a mislabelled limb of one
    view is a few points among many); inf where no point is seen twice."""
    good = np.isfinite(kps[..., :2]).all(axis=-1) & (kps[..., 2] >= min_confidence)  # (K, C, J)
    uv = np.where(good[..., None], kps[..., :2], np.nan)
    K, _C, J = good.shape
    twice = good.sum(axis=1) >= 2  # (K, J): only these points triangulate
    X = np.full((K, J, 3), np.nan)
    X[twice] = _triangulate_unique(cameras, np.moveaxis(uv, 1, 2)[twice])
    # NumPy projection: the swap fix runs once in processes (vimocap detect) that need no numba kernel
    err = np.stack([np.linalg.norm(c.project_numpy(X.reshape(-1, 3)).reshape(K, J, 2) - uv[:, i], axis=-1)
                    for i, c in enumerate(cameras)], axis=1)  # (K, C, J)
    fin = np.isfinite(err)
    n = fin.sum(axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(fin, err, 0.0).sum(axis=(1, 2)) / n
    return np.where(n > 0, out, np.inf)


def _mirrored(cameras, kps: np.ndarray, min_confidence: float, names: Sequence[str]) -> np.ndarray:
    """(F,) per frame of kps (F, C, J, 3): 1 where the triangulated skeleton's left is on its right
    (toes ahead of heels define forward, world z is up), 0 where not, -1 where the feet or the
    hips/shoulders are not seen."""
    good = np.isfinite(kps[..., :2]).all(axis=-1) & (kps[..., 2] >= min_confidence)  # (F, C, J)
    uv = np.where(good[..., None], kps[..., :2], np.nan)
    X = triangulate(cameras, np.moveaxis(uv, 1, 2))  # (F, J, 3), NaN where seen fewer than twice
    idx = {n: i for i, n in enumerate(names)}

    def mean_of(pairs):  # (F, 3) mean of the pairs' differences seen in each frame, NaN where none is
        ds = [X[:, idx[a]] - X[:, idx[b]] for a, b in pairs if a in idx and b in idx]
        if not ds:
            return np.full((X.shape[0], 3), np.nan)
        d = np.stack(ds)  # (P, F, 3)
        ok = np.isfinite(d).all(axis=-1)
        n = ok.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(ok[..., None], d, 0.0).sum(axis=0) / np.where(n > 0, n, np.nan)[:, None]

    fwd = mean_of((("r_toe", "r_heel"), ("l_toe", "l_heel")))
    side = mean_of((("l_hip", "r_hip"), ("l_shoulder", "r_shoulder")))
    left = np.cross([0.0, 0.0, 1.0], fwd)
    seen = np.isfinite(fwd).all(axis=-1) & np.isfinite(side).all(axis=-1)
    return np.where(seen, (np.einsum("fi,fi->f", side, left) < 0).astype(np.int64), -1)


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
    kp = np.asarray(keypoints, dtype=np.float64)
    C = len(list(cameras))
    if kp.ndim != 3 or kp.shape[0] != C or kp.shape[2] != 3 or kp.shape[1] != len(names):
        raise ValueError(f"keypoints: expected ({C}, {len(names)}, 3), got {kp.shape}")
    fixed, flips = correct_left_right_swaps_frames(cameras, kp[None], names, min_confidence=min_confidence,
                                                   min_gain=min_gain, legs=legs, arms=arms)
    return fixed[0], flips[0]


def correct_left_right_swaps_frames(cameras: Sequence[Camera], keypoints, names: Sequence[str], *,
                                    min_confidence: float = 0.5, min_gain: float = 0.7,
                                    legs: Sequence[str] = LEGS,
                                    arms: Sequence[str] = ARMS) -> tuple[np.ndarray, np.ndarray]:
    """:func:`correct_left_right_swaps` of F frames at once (each frame on its own, the labellings of
    all frames scored in one batched triangulation): keypoints (F, C, J, 3) -> (corrected (F, C, J, 3),
    swapped (F, C, 3) bool)."""
    cams = list(cameras)
    kp = np.array(keypoints, dtype=np.float64, copy=True)
    C = len(cams)
    if kp.ndim != 4 or kp.shape[1] != C or kp.shape[3] != 3 or kp.shape[2] != len(names):
        raise ValueError(f"keypoints: expected (F, {C}, {len(names)}, 3), got {kp.shape}")
    F = kp.shape[0]
    if C < 3 or F == 0:
        return kp, np.zeros((F, C, 3), dtype=bool)
    perm = left_right_permutation(names)
    sided = [j for j, n in enumerate(names) if n[:2] in ("r_", "l_") and perm[j] != j]
    in_legs = np.array([j in sided and names[j][2:] in legs for j in range(len(names))])
    in_arms = np.array([j in sided and names[j][2:] in arms for j in range(len(names))])
    in_rest = np.array([j in sided and not in_legs[j] and not in_arms[j] for j in range(len(names))])
    ident = np.arange(len(names))
    # the landmark order of each view for its 4 states (legs swapped) + 2 (arms swapped); a whole-body
    # swap (both) takes the face along
    orders = np.stack([np.where(in_legs & bool(c % 2) | in_arms & bool(c // 2) | in_rest & (c == 3), perm, ident)
                       for c in range(4)])  # (4, J)

    def labelled(rows: np.ndarray, states: np.ndarray) -> np.ndarray:
        # rows (N,) frame indices, states (N, C, 2) bool -> (N, C, J, 3)
        code = states[..., 0].astype(np.int64) + 2 * states[..., 1].astype(np.int64)  # (N, C)
        order = orders[code]  # (N, C, J)
        return np.take_along_axis(kp[rows], order[..., None], axis=2)

    def scores(rows: np.ndarray, states: np.ndarray) -> np.ndarray:
        return _swap_scores(cams, labelled(rows, states), min_confidence)

    frames = np.arange(F)
    state = np.zeros((F, C, 2), dtype=bool)
    best = scores(frames, state)
    trials = []
    for n_swap in range(1, C // 2 + 1):
        for views in itertools.combinations(range(1, C), n_swap):  # view 0 fixed: the rest is the mirror
            trial = np.zeros((C, 2), dtype=bool)
            trial[list(views)] = True
            trials.append(trial)
    if trials:
        T = len(trials)
        sc = scores(np.repeat(frames, T), np.tile(np.stack(trials), (F, 1, 1))).reshape(F, T)
        for t, trial in enumerate(trials):  # taken in order, each against the best so far
            better = sc[:, t] < min_gain * best
            state[better] = trial
            best = np.where(better, sc[:, t], best)
    # then single views' legs or arms, the best change first, while one gains (taking the first
    # that gains can swap a correct view's legs to agree with a wrong one)
    flip = np.zeros((2 * C, C, 2), dtype=bool)  # trial k flips group k // C of view k % C
    for t in range(2 * C):
        flip[t, t % C, t // C] = True
    active = frames
    for _ in range(2 * C):
        if active.size == 0:
            break
        tri = state[active][:, None] ^ flip[None]  # (A, 2C, C, 2)
        sc = scores(np.repeat(active, 2 * C), tri.reshape(-1, C, 2)).reshape(active.size, 2 * C)
        i = np.argmin(sc, axis=1)
        low = sc[np.arange(active.size), i]
        gain = low < min_gain * best[active]
        state[active[gain]] = tri[np.flatnonzero(gain), i[gain]]
        best[active[gain]] = low[gain]
        active = active[gain]
    k = labelled(frames, state)
    mirrored = _mirrored(cams, k, min_confidence, names)
    turn = (mirrored == 1) | ((mirrored == -1) & (state.sum(axis=(1, 2)) > C))
    state[turn] = ~state[turn]
    k = labelled(frames, state)
    flips = np.stack([state[..., 0] & state[..., 1], state[..., 0] & ~state[..., 1], state[..., 1] & ~state[..., 0]],
                     axis=-1)
    if flips.any():
        log.debug("left/right swaps corrected in %d of %d frames", int(flips.any(axis=(1, 2)).sum()), F)
    return k, flips
