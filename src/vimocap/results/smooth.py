"""Offline smoothing of a tracked trajectory (``vimocap smooth RESULT --out SMOOTHED``).

Each frame's estimate is replaced by a local polynomial fit over its neighbours in time
(LOESS: degree ``d`` in time, tricube weights ``(1 - |2 dt / window|^3)^3``, so a sample
``window / 2`` away has weight 0), the same weights for every signal of the frame:

- root translation and hinge angles (unwrapped): the fit of the values themselves;
- three-axis joints (the root's rotation, the ball joints): the fit of their rotation's
  quaternion (signs made continuous first, the fit renormalised), turned back into the joint's
  angles by the closed-form three-axis IK (the in-limit solution nearest the raw angles). Unlike
  a fit of Euler angles this does not care where the angles wrap or meet gimbal lock. Where no
  in-limit solution exists the joint falls back to the fit of its unwrapped angles, clipped to
  its limits;
- other rotational joints (two axes): the fit of their unwrapped angles.

Times may be uneven (dropped frames): the weights are built from the frame times. The fit
reproduces any polynomial of degree ``<= d`` exactly (a constant pose, a uniform turn of a
hinge), so only what varies faster than the window is taken out. Near the ends the window is
one-sided; a frame with fewer than ``d + 1`` neighbours of non-zero weight is fitted with a
lower degree.

Why: a tracker's per-frame estimates carry jitter (each frame's annealing ends at a slightly
different place; in hybrid mode every particle draws its own sensor noise), and the truth is
smooth at the scale of a few frames; as with the filtering step of Pose2Sim or an offline
(non-causal) reprocessing in commercial inertial capture, a short window takes out the
jitter without lagging behind. The default window, 0.4 s (9 frames of weight at 25 fps), was
chosen on the synthetic benchmark sessions (docs/benchmarks.md); a window much longer rounds
off fast motion (a run's arm swing).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vimocap._validate import check_int
from vimocap.body.model import BodyModel

log = logging.getLogger(__name__)

__all__ = ["SmoothConfig", "average_poses", "loess_weights", "smooth_poses", "smooth_result", "smooth_result_folder"]


@dataclass(frozen=True)
class SmoothConfig:
    """window_s: full width of the tricube window, seconds (samples ``window_s / 2`` away get
    weight 0). degree: degree of the local polynomial in time (0: a weighted moving average,
    1: local line, 2: local parabola, which follows a peak without flattening it)."""

    window_s: float = 0.4
    degree: int = 2

    def __post_init__(self) -> None:
        w = self.window_s
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not math.isfinite(w) or w <= 0:
            raise ValueError(f"window_s: expected a positive number of seconds, got {w!r}")
        check_int(self.degree, "degree", 0, 3)


def loess_weights(times, window_s: float, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, its neighbours' indices and weights (both (T, M), weight 0 for padding) of the
    local polynomial fit evaluated at the frame's own time (module docstring); ``times`` (T,)
    seconds, increasing. ``out[i] = sum_m w[i, m] x[idx[i, m]]`` is the smoothed value."""
    t = np.asarray(times, dtype=np.float64)
    if t.ndim != 1:
        raise ValueError(f"times: expected shape (T,), got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("times: expected finite seconds")
    if t.size > 1 and not np.all(np.diff(t) > 0):
        raise ValueError("times: expected strictly increasing times")
    cfg = SmoothConfig(window_s, degree)
    T = t.size
    if T == 0:
        return np.zeros((0, 1), dtype=np.int64), np.zeros((0, 1))
    half = 0.5 * cfg.window_s
    # a sample at window/2 (up to rounding: 1e-9 of it) has weight 0 and is left out
    reach = half * (1.0 - 1e-9)
    lo = np.searchsorted(t, t - reach, side="left")
    hi = np.searchsorted(t, t + reach, side="right")
    M = int(max(1, (hi - lo).max()))
    idx = lo[:, None] + np.arange(M)[None, :]
    inside = idx < hi[:, None]
    idx = np.where(inside, idx, np.arange(T)[:, None])
    u = (t[idx] - t[:, None]) / half  # in (-1, 1)
    w = np.where(inside, (1.0 - np.abs(u) ** 3) ** 3, 0.0)
    out = np.zeros((T, M))
    filled = np.zeros(T, dtype=bool)
    n_eff = (w > 0).sum(axis=1)
    for d in range(cfg.degree, -1, -1):
        rows = np.flatnonzero(~filled & (n_eff >= d + 1))
        if not rows.size:
            continue
        A = u[rows, :, None] ** np.arange(d + 1)  # (R, M, d+1)
        Aw = A * w[rows, :, None]
        G = np.swapaxes(A, 1, 2) @ Aw  # (R, d+1, d+1)
        ok = np.linalg.cond(G) < 1e10
        rows, A, Aw, G = rows[ok], A[ok], Aw[ok], G[ok]
        if not rows.size:
            continue
        e0 = np.zeros((rows.size, d + 1))
        e0[:, 0] = 1.0
        x = np.linalg.solve(G, e0[..., None])[..., 0]  # (R, d+1)
        out[rows] = np.einsum("rmk,rk->rm", Aw, x)
        filled[rows] = True
    return idx, out


def _apply(idx, w, x):
    return np.einsum("tm,tm...->t...", w, x[idx])


def _three_axis_joints(model: BodyModel):
    from vimocap.tracking.twist_moves import TwistJoint

    out = []
    for j in model.joints:
        rd = np.asarray(j.rotation_dofs, dtype=np.int64)
        if rd.size == 3:
            out.append(TwistJoint(rd, np.stack([model.dof_axis[d] for d in rd]), np.zeros(3), j.name))
    return out


def smooth_poses(model: BodyModel, poses, times, config: SmoothConfig = SmoothConfig()) -> np.ndarray:
    """Smoothed poses (T, D) of ``poses`` (T, D) at ``times`` (T,) seconds (module docstring);
    translations in metres, angles in radians, the model's DoF order."""
    from vimocap.geometry.quaternions import matrix_to_quat
    from vimocap.tracking.twist_moves import joint_rotation

    if not isinstance(config, SmoothConfig):
        raise ValueError(f"config: expected a SmoothConfig, got {type(config).__name__}")
    x = np.asarray(poses, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != model.n_dofs:
        raise ValueError(f"poses: expected shape (T, {model.n_dofs}) for model {model.name!r}, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("poses: expected finite numbers")
    t = np.asarray(times, dtype=np.float64)
    if t.shape != (x.shape[0],):
        raise ValueError(f"times: expected shape ({x.shape[0]},) like poses, got {t.shape}")
    idx, w = loess_weights(t, config.window_s, config.degree)
    if x.shape[0] < 2:
        return x.copy()
    joints3 = _three_axis_joints(model)
    in3 = np.zeros(model.n_dofs, dtype=bool)
    for j in joints3:
        in3[j.dofs] = True
    rot = np.asarray(model.dof_is_rotation, dtype=bool)
    # every DoF not in a three-axis joint: translations as they are, angles unwrapped
    lin = np.where(rot, np.unwrap(x, axis=0), x)
    fitted = _apply(idx, w, lin)
    out = np.where(in3[None, :], x, fitted)
    fallback = 0
    for j in joints3:
        q = matrix_to_quat(joint_rotation(x, j))
        # continuous signs: q and -q are one rotation
        flips = np.cumsum(np.r_[False, np.sum(q[1:] * q[:-1], axis=1) < 0]) % 2 == 1
        q = np.where(flips[:, None], -q, q)
        out, n = _set_three_axis(model, out, j, _apply(idx, w, q), fitted)
        fallback += n
    if fallback:
        log.info("smooth: %d joint-frames had no in-limit angles for the smoothed rotation; their angles were "
                 "smoothed instead", fallback)
    return out


def _set_three_axis(model: BodyModel, out: np.ndarray, j, q: np.ndarray, fallback_angles: np.ndarray):
    """``out`` with joint ``j``'s angles set to the rotations ``q`` (T, 4, renormalised here) by the
    closed-form IK (the in-limit solution nearest ``out``'s angles); where none is within the
    limits, ``fallback_angles`` (T, D) clipped to them. Returns (poses, number of fallbacks)."""
    from vimocap.geometry.quaternions import quat_to_matrix
    from vimocap.tracking.twist_moves import set_joint_rotation

    lower, upper = np.asarray(model.lower, dtype=np.float64), np.asarray(model.upper, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    out, done = set_joint_rotation(out, j, quat_to_matrix(q), lower, upper)
    bad = np.flatnonzero(~done)
    if bad.size:
        out[np.ix_(bad, j.dofs)] = np.clip(fallback_angles[np.ix_(bad, j.dofs)], lower[j.dofs], upper[j.dofs])
    return out, int(bad.size)


def average_poses(model: BodyModel, a, b, weight_b: float = 0.5) -> np.ndarray:
    """The frame-by-frame weighted mean (T, D) of two estimates ``a`` and ``b`` (T, D) of the
    same frames (e.g. a forward and a backward tracking pass): translations and angles of
    hinges linearly (``b``'s angles taken within pi of ``a``'s), three-axis joints as the
    normalised weighted sum of their quaternions (``b``'s sign matched to ``a``'s), which for
    ``weight_b = 0.5`` is the midpoint of the geodesic between the two rotations, turned back
    into angles by the closed-form IK nearest ``a``'s."""
    from vimocap.geometry.quaternions import matrix_to_quat
    from vimocap.tracking.twist_moves import joint_rotation, wrap_angle

    A = np.asarray(a, dtype=np.float64)
    B = np.asarray(b, dtype=np.float64)
    if A.ndim != 2 or A.shape[1] != model.n_dofs or B.shape != A.shape:
        raise ValueError(f"a, b: expected two arrays of shape (T, {model.n_dofs}), got {A.shape} and {B.shape}")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise ValueError("a, b: expected finite numbers")
    wb = float(weight_b)
    if not 0.0 <= wb <= 1.0:
        raise ValueError(f"weight_b: expected a number in [0, 1], got {weight_b!r}")
    rot = np.asarray(model.dof_is_rotation, dtype=bool)
    Bn = np.where(rot, A + wrap_angle(B - A), B)
    lin = (1.0 - wb) * A + wb * Bn
    out = lin.copy()
    for j in _three_axis_joints(model):
        out[:, j.dofs] = A[:, j.dofs]
        qa = matrix_to_quat(joint_rotation(A, j))
        qb = matrix_to_quat(joint_rotation(B, j))
        qb = np.where((np.sum(qa * qb, axis=1) < 0)[:, None], -qb, qb)
        out, _ = _set_three_axis(model, out, j, (1.0 - wb) * qa + wb * qb, lin)
    return out


def smooth_result(result, config: SmoothConfig = SmoothConfig(), *, session=None):
    """A new :class:`~vimocap.results.format.TrackingResult` with the poses of ``result``
    smoothed (:func:`smooth_poses`) and the virtual sensor orientations and joint positions
    recomputed from them; the tracking time and configuration kept (its fps is the tracker's),
    energies NaN (they belonged to the raw estimates), ``details['smoothing']`` recording the
    window. ``session``: the loaded session (default: read from the result's session folder,
    which must exist: the sensors' segments are there)."""
    from vimocap.results.build import build_result
    from vimocap.results.format import TrackingResult
    from vimocap.session.io import load_session

    if not isinstance(result, TrackingResult):
        raise ValueError(f"result: expected a TrackingResult, got {type(result).__name__}")
    if not result.complete:
        raise ValueError("result: a checkpoint of an unfinished run (complete = false); track to the end "
                         "before smoothing")
    sess = load_session(result.session_path()) if session is None else session
    a = result.arrays
    names = [str(n) for n in a["sensor_names"]]
    try:
        segments = [sess.imu(n).segment for n in names]
    except ValueError as exc:
        raise ValueError(f"{sess.folder}: the result's sensors are not the session's ({exc})") from None
    poses = smooth_poses(result.model, a["poses"], a["times"], config)
    details = {k: v for k, v in result.details.items() if k != "rng_state"}
    details["smoothing"] = {"method": "loess", "window_s": config.window_s, "degree": config.degree,
                            "source": str(result.folder) if result.folder is not None else ""}
    return build_result(result.model, poses, a["times"], a["frame_index"], session=str(result.session_path()),
                        mode=result.mode, sensor_names=names, sensor_roles=[str(r) for r in a["sensor_roles"]],
                        segments=segments, R_BS=a["R_BS"], R_WI=a["R_WI"], energies=None, complete=True,
                        seconds=result.seconds, config=dict(result.config), timings=dict(result.timings),
                        details=details)


def smooth_result_folder(result_folder, out, config: SmoothConfig = SmoothConfig(), *, overwrite: bool = False):
    """Read RESULT ``result_folder``, smooth it (:func:`smooth_result`) and write it to the new
    RESULT folder ``out`` (its session reference relative to ``out``); ``out`` must differ from
    the input and, unless ``overwrite``, hold no result yet. Returns the written result."""
    from vimocap.results.format import RESULT_FILE, check_result_folder, load_result, save_result, session_reference

    src = Path(result_folder)
    dst = Path(out)
    if dst.resolve() == (src.parent if src.name == RESULT_FILE else src).resolve():
        raise ValueError(f"--out: {dst} is the input RESULT folder; write the smoothed result to a new folder "
                         "(the raw estimates are kept)")
    check_result_folder(dst)  # never into a session folder or a folder of other files
    if (dst / RESULT_FILE).exists() and not overwrite:
        raise ValueError(f"{dst}: already holds a result ({RESULT_FILE}); pass --overwrite to replace it")
    if dst.exists() and not dst.is_dir():
        raise ValueError(f"{dst}: exists and is not a folder")
    res = smooth_result(load_result(src), config)
    res = dataclasses.replace(res, session=session_reference(res.session, dst))
    save_result(res, dst)
    log.info("%s: %d frames smoothed (LOESS, %.3g s window, degree %d)", dst, res.frames, config.window_s,
             config.degree)
    return dataclasses.replace(res, folder=dst)
