"""IMU-only knee angles from one thigh and one shank sensor.

Method (documented in ``docs/imu-formats.md``):

1. Align the two recordings on their common sample counters (sensors recorded together share
   them) and fuse each into ``R_IS`` (:func:`vimocap.io.fusion.fuse_orientations`, 6-axis by
   default) unless both already carry orientations.
2. Relative orientation of the shank sensor in the thigh sensor's frame,
   ``R_TS(t) = R_IT(t)^T Rz(h) R_IS(t)`` (T: thigh sensor, S: shank sensor). Without a
   magnetometer each sensor's global frame has its own, arbitrary heading, so the two differ by
   a rotation ``Rz(h)`` about the vertical; ``h`` is estimated as the heading offset that makes
   the relative angular velocity (step 3) most hinge-like (a 1-D search: the energy of
   ``dw_S`` off its dominant axis is minimal). In gait there are two such minima about 180
   degrees apart (thigh and shank turn about nearly the same axis); the one whose flexion is
   one-sided (the knee flexes from the straight static pose by far more than it extends) is
   kept. With a magnetometer (common magnetic north) ``h`` comes out near 0; it is estimated
   either way and reported.
3. Knee axis: the knee is close to a hinge, so the relative angular velocity
   ``dw_S = w_S - R_TS^T w_T`` (shank frame) points along the axis; its dominant direction
   (first right singular vector over the samples with ``|dw| > axis_min_rate``) is the axis in
   the shank frame, ``R_TS j_S`` averaged gives it in the thigh frame. ``axis_spread`` (second
   over first singular value) tells how hinge-like the motion was (0 = a perfect hinge).
4. Zero pose: a static period (both gyros below ``static_max_rate`` for ``static_s`` seconds,
   found automatically at the start or given) where the leg is taken to be straight:
   ``R_TS0`` is the mean relative orientation there, and ``D(t) = R_TS(t) R_TS0^T``.
5. Angles: ``D = exp(f w1^) exp(a w2^) exp(r w3^)`` solved with :func:`vimocap.ik.three_axis_ik`
   on mutually orthogonal axes in the thigh sensor frame: ``w1`` = the knee axis (flexion),
   ``w3`` = the shank's long axis at the static period (its measured up direction, made
   orthogonal to ``w1``), ``w2 = w3 x w1`` (ab/adduction); of the two solutions the one with
   ``|a| <= pi/2``. The flexion axis sign is chosen so that the larger excursion is positive:
   in gait the knee flexes by ~60 degrees and extends by a few at most.

Assumptions, stated honestly: the leg is straight (zero flexion) during the static period; the
knee behaves enough like a hinge for the axis to be found from the data (``axis_spread`` well
below 1); the signs of ab/adduction and rotation follow the sensor axes, not the anatomical left/
right (which the data cannot tell); with 6-axis fusion the two sensors' headings drift
independently with their gyro biases (small over a minute for calibrated sensors).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from vimocap.geometry.quaternions import matrix_to_quat, quat_to_matrix
from vimocap.ik import three_axis_ik
from vimocap.io.fusion import fuse_orientations
from vimocap.io.imu_data import ImuRecording

logger = logging.getLogger(__name__)

__all__ = ["KneeAngles", "knee_angles", "align_recordings", "find_static_period", "heading_offset_candidates",
           "stride_period"]


@dataclass(frozen=True, eq=False)
class KneeAngles:
    """Knee angles over time.

    t: (N,) s. flexion, abduction, rotation: (N,) radians (flexion positive; see the module
    docstring for the axes). axis_thigh, axis_shank: (3,) unit knee axis in the thigh and shank
    sensor frames. axis_spread: hinge quality (0 = a perfect hinge). static: the sample slice
    taken as zero flexion. R_thigh_shank: (N, 3, 3) relative orientation ``R_TS``.
    heading_offset: ``h`` (radians), the heading of the shank sensor's global frame relative to
    the thigh sensor's (step 2 of the module docstring).

    Convention: ``R_thigh_shank`` maps shank-sensor coordinates to thigh-sensor coordinates
    (``R_TS = R_IT^T Rz(h) R_IS``); all angles are radians, zero at the static period.
    """

    t: np.ndarray
    flexion: np.ndarray
    abduction: np.ndarray
    rotation: np.ndarray
    axis_thigh: np.ndarray
    axis_shank: np.ndarray
    axis_spread: float
    static: slice
    R_thigh_shank: np.ndarray
    rate_hz: float
    heading_offset: float


def align_recordings(a: ImuRecording, b: ImuRecording) -> tuple[ImuRecording, ImuRecording]:
    """Restrict two recordings to their common samples: equal counters, else equal times.

    Raises ValueError when they share no counter value, or (without counters) differ in length.
    """
    if a.counter is not None and b.counter is not None:
        common, ia, ib = np.intersect1d(a.counter, b.counter, assume_unique=True, return_indices=True)
        if common.size < 2:
            raise ValueError(f"recordings {a.name!r} and {b.name!r} share {common.size} sample counters: "
                             "not recorded together")
        if common.size < max(a.n_samples, b.n_samples):
            logger.info("aligned %r and %r on %d common counters (of %d, %d)", a.name, b.name, common.size,
                        a.n_samples, b.n_samples)
        return a.select(ia), b.select(ib)
    if a.n_samples != b.n_samples or not np.allclose(a.t - a.t[0], b.t - b.t[0], atol=0.25 / a.rate_hz):
        raise ValueError(f"recordings {a.name!r} and {b.name!r} have no counters and different sample times: "
                         "resample them onto one time base first")
    return a, b


def find_static_period(gyr_norms: list[np.ndarray], rate_hz: float, static_s: float = 1.0,
                       max_rate: float = 0.1) -> slice:
    """The first ``static_s`` seconds in which every gyro norm (rad/s) stays below ``max_rate``.

    gyr_norms: (N,) arrays, one per sensor. Returns a sample slice; ValueError if there is none.
    """
    w = max(2, int(round(static_s * rate_hz)))
    still = np.all(np.stack([g < max_rate for g in gyr_norms]), axis=0).astype(np.int64)
    if still.shape[0] >= w:
        run = np.convolve(still, np.ones(w, dtype=np.int64), mode="valid")
        hits = np.flatnonzero(run == w)
        if hits.size:
            return slice(int(hits[0]), int(hits[0]) + w)
    raise ValueError(f"no static period: the gyros never stay below {max_rate} rad/s for {static_s} s; "
                     "pass static=slice(start, stop) for a period with the leg straight and still")


def _mean_rotation(R: np.ndarray) -> np.ndarray:
    q = matrix_to_quat(R)
    q = q * np.sign(q @ q[0])[:, None]
    m = q.mean(axis=0)
    return quat_to_matrix(m / np.linalg.norm(m))


def _rot_z_apply(angle: float, v: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1], v[:, 2]], axis=1)


def _off_axis_energy(h: float, w_thigh_I: np.ndarray, R_IS: np.ndarray, w_shank: np.ndarray) -> float:
    """Share of the relative angular velocity off its dominant axis for heading offset ``h``."""
    dw = w_shank - np.einsum("nji,nj->ni", R_IS, _rot_z_apply(-h, w_thigh_I))
    C = dw.T @ dw
    tr = float(np.trace(C))
    return 1.0 - float(np.linalg.eigvalsh(C)[-1]) / tr if tr > 0 else 1.0


def _refine(h: float, args) -> tuple[float, float]:
    here = _off_axis_energy(h, *args)
    step = np.deg2rad(1.0)
    while step > 1e-6:  # pattern search around a grid point
        for cand in (h - step, h + step):
            c = _off_axis_energy(cand, *args)
            if c < here:
                h, here = cand, c
                break
        else:
            step /= 2
    return float(np.arctan2(np.sin(h), np.cos(h))), here


def heading_offset_candidates(R_IT: np.ndarray, R_IS: np.ndarray, gyr_thigh: np.ndarray, gyr_shank: np.ndarray,
                              moving: np.ndarray, max_cost_ratio: float = 3.0) -> list[tuple[float, float]]:
    """Heading offsets ``h`` (rad, in (-pi, pi]) that make the relative angular velocity hinge-like.

    Returns ``[(h, off-axis energy share)]``, best first: the global minimum over a 2-degree grid,
    refined, and the best minimum at least 90 degrees away from it if its cost is within
    ``max_cost_ratio`` of the best. Two minima about 180 degrees apart are the rule in gait: when
    thigh and shank turn about nearly the same (mediolateral) axis, turning the shank's heading by
    pi leaves the relative rotation almost as hinge-like; :func:`knee_angles` tells them apart.
    """
    w_thigh_I = np.einsum("nij,nj->ni", R_IT[moving], gyr_thigh[moving])
    args = (w_thigh_I, R_IS[moving], gyr_shank[moving])
    grid = np.deg2rad(np.arange(-180.0, 180.0, 2.0))
    costs = np.array([_off_axis_energy(h, *args) for h in grid])
    local = [i for i in range(grid.size) if costs[i] <= costs[i - 1] and costs[i] <= costs[(i + 1) % grid.size]]
    local.sort(key=lambda i: costs[i])
    best = _refine(float(grid[local[0]]), args)
    out = [best]
    for i in local[1:]:
        if abs(np.angle(np.exp(1j * (grid[i] - best[0])))) > np.pi / 2:
            other = _refine(float(grid[i]), args)
            if other[1] <= max_cost_ratio * max(best[1], 1e-12):
                out.append(other)
            break
    return out


def _decompose(w1, w2, w3, D):
    ang = three_axis_ik(w1, w2, w3, D).angles
    first = ang[:, 0, :]
    second = ang[:, 1, :]
    use_first = np.abs(first[:, 1]) <= np.pi / 2 + 1e-9
    out = np.where(use_first[:, None], first, second)
    # at gimbal lock only one (exact) row exists; its middle angle is +-pi/2 then
    return np.where(np.isnan(out), first, out)


def _one_sidedness(flex: np.ndarray) -> float:
    lo, hi = np.percentile(flex, [1, 99])
    return float(max(hi, -lo) / max(hi - lo, 1e-12))


def _solve(R_IT, R_IS, th: ImuRecording, sh: ImuRecording, h: float, idx: np.ndarray, axis_min_rate: float):
    """Steps 2-5 of the module docstring for one heading offset ``h``."""
    assert th.gyr is not None and sh.gyr is not None and sh.acc is not None  # knee_angles checks them
    c, s_ = np.cos(h), np.sin(h)
    Rz_h = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    R_TS = np.swapaxes(R_IT, -1, -2) @ Rz_h @ R_IS
    dw = sh.gyr - np.einsum("nji,nj->ni", R_TS, th.gyr)
    moving = np.linalg.norm(dw, axis=1) > axis_min_rate
    if np.count_nonzero(moving) < 10:
        raise ValueError(f"the knee hardly moves (relative rotation above {axis_min_rate} rad/s in "
                         f"{np.count_nonzero(moving)} samples): cannot find its axis")
    _, sv, vt = np.linalg.svd(dw[moving], full_matrices=False)
    axis_shank = vt[0]
    spread = float(sv[1] / sv[0])
    axis_thigh = np.einsum("nij,j->ni", R_TS[moving], axis_shank).mean(axis=0)
    axis_thigh /= np.linalg.norm(axis_thigh)

    R_TS0 = _mean_rotation(R_TS[idx])
    D = R_TS @ R_TS0.T
    up_shank = sh.acc[idx].mean(axis=0)
    long_thigh = R_TS0 @ (up_shank / np.linalg.norm(up_shank))

    def axes(w1: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w3 = long_thigh - w1 * (w1 @ long_thigh)
        n3 = np.linalg.norm(w3)
        if n3 < 0.1:
            raise ValueError("the knee axis found is nearly parallel to the shank: not a knee-like motion")
        w3 = w3 / n3
        return w1, np.cross(w3, w1), w3

    ang = _decompose(*axes(axis_thigh), D)
    if abs(np.nanmin(ang[:, 0])) > abs(np.nanmax(ang[:, 0])):
        axis_thigh, axis_shank = -axis_thigh, -axis_shank
        ang = _decompose(*axes(axis_thigh), D)
    return dict(ang=ang, axis_thigh=axis_thigh, axis_shank=axis_shank, spread=spread, R_TS=R_TS, h=h)


def knee_angles(thigh: ImuRecording, shank: ImuRecording, *, static: slice | None = None, static_s: float = 1.0,
                static_max_rate: float = 0.1, use_magnetometer: bool = False, gain: float = 0.5,
                axis_min_rate: float = 0.5, fuse: bool | None = None) -> KneeAngles:
    """Knee flexion (and ab/adduction, rotation) from a thigh and a shank IMU.

    thigh, shank: recordings with ``acc`` (m/s^2) and ``gyr`` (rad/s), recorded together.
    static: sample slice (after alignment) where the leg is straight and still; default: the
    first ``static_s`` s with both gyros below ``static_max_rate`` rad/s.
    use_magnetometer, gain: passed to :func:`fuse_orientations`.
    axis_min_rate: rad/s of (relative) rotation above which samples inform the heading and axis.
    fuse: None = fuse unless both recordings already have ``q_IS_wxyz``; True/False to force.
    Returns :class:`KneeAngles`. Raises ValueError for recordings that cannot be aligned, lack
    gyros, have no static period, or hardly move the knee.
    """
    th, sh = align_recordings(thigh, shank)
    for r in (th, sh):
        if r.gyr is None or r.acc is None:
            raise ValueError(f"recording {r.name!r}: knee angles need acc and gyr")
    assert th.gyr is not None and sh.gyr is not None  # checked just above
    if fuse is None:
        fuse = th.q_IS_wxyz is None or sh.q_IS_wxyz is None
    if fuse:
        qt = fuse_orientations(th, gain=gain, use_magnetometer=use_magnetometer)
        qs = fuse_orientations(sh, gain=gain, use_magnetometer=use_magnetometer)
    elif th.q_IS_wxyz is None or sh.q_IS_wxyz is None:
        raise ValueError("fuse=False: both recordings need orientations (q_IS_wxyz)")
    else:
        qt, qs = th.q_IS_wxyz, sh.q_IS_wxyz
    R_IT = quat_to_matrix(qt)
    R_IS = quat_to_matrix(qs)

    if static is None:
        static = find_static_period([np.linalg.norm(th.gyr, axis=1), np.linalg.norm(sh.gyr, axis=1)],
                                    th.rate_hz, static_s, static_max_rate)
    idx = np.arange(th.n_samples)[static]
    if idx.size < 1:
        raise ValueError(f"static: {static} selects no samples of {th.n_samples}")

    moving = (np.linalg.norm(th.gyr, axis=1) > axis_min_rate) | (np.linalg.norm(sh.gyr, axis=1) > axis_min_rate)
    if np.count_nonzero(moving) < 10:
        raise ValueError(f"the leg hardly moves (gyros above {axis_min_rate} rad/s in {np.count_nonzero(moving)} "
                         "samples): cannot find the knee axis")
    candidates = heading_offset_candidates(R_IT, R_IS, th.gyr, sh.gyr, moving)
    sols = [_solve(R_IT, R_IS, th, sh, h, idx, axis_min_rate) for h, _ in candidates]
    # the knee flexes from the straight static pose, it does not extend as far: of two
    # near-equally hinge-like headings keep the one with the one-sided flexion
    best = max(sols, key=lambda sol: _one_sidedness(sol["ang"][:, 0]))
    if len(sols) > 1:
        logger.info("knee heading offset: candidates %s deg, one-sidedness %s; chose %.1f deg",
                    [round(float(np.degrees(h)), 1) for h, _ in candidates],
                    [round(_one_sidedness(sol["ang"][:, 0]), 2) for sol in sols], np.degrees(best["h"]))
    if best["spread"] > 0.5:
        logger.warning("knee axis spread %.2f: the relative motion is far from a hinge; flexion is approximate",
                       best["spread"])
    ang = best["ang"]
    return KneeAngles(t=th.t.copy(), flexion=ang[:, 0], abduction=ang[:, 1], rotation=ang[:, 2],
                      axis_thigh=best["axis_thigh"], axis_shank=best["axis_shank"], axis_spread=best["spread"],
                      static=static, R_thigh_shank=best["R_TS"], rate_hz=th.rate_hz, heading_offset=best["h"])


def stride_period(angle: np.ndarray, rate_hz: float, min_s: float = 0.5, max_s: float = 2.0) -> tuple[float, float]:
    """Period (s) of a periodic signal from its autocorrelation, and the correlation at that lag.

    angle: (N,) samples at ``rate_hz``; the mean is removed. The period is the lag of the
    autocorrelation maximum between ``min_s`` and ``max_s``.
    """
    x = np.asarray(angle, dtype=np.float64)
    x = x - x.mean()
    lo, hi = int(round(min_s * rate_hz)), int(round(max_s * rate_hz))
    if x.shape[0] <= hi or not np.any(x):
        raise ValueError(f"angle: need more than {hi} non-constant samples for lags up to {max_s} s")
    n = 1 << int(np.ceil(np.log2(2 * x.shape[0])))
    f = np.fft.rfft(x, n)
    ac = np.fft.irfft(f * np.conj(f), n)[: x.shape[0]]
    ac /= ac[0]
    lag = lo + int(np.argmax(ac[lo:hi + 1]))
    return lag / rate_hz, float(ac[lag])
