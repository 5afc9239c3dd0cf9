"""Orientations from raw accelerometer, gyroscope (and magnetometer) streams, with imufusion 1.3.3.

imufusion (x-io's Fusion AHRS, a complementary filter) is pinned at 1.3.3; its Python API changed
between releases. Its conventions differ from vimocap's, and are converted here, at the boundary,
by named functions:

=====================  =============================  ==========================================
quantity               imufusion 1.3.3                vimocap
=====================  =============================  ==========================================
gyroscope              degrees/s, sensor frame        rad/s, S  (:func:`gyr_to_imufusion`)
accelerometer          g (1 g = 9.80665 m/s^2)        m/s^2, S  (:func:`acc_to_imufusion`)
magnetometer           any unit (direction only)      file unit (passed through)
quaternion order       (w, x, y, z)                   (w, x, y, z)
quaternion meaning     sensor -> earth                ``R_IS`` (:func:`quat_from_imufusion`)
earth frame            chosen: ``CONVENTION_NWU``     ``I``: x magnetic north, y west, z up
=====================  =============================  ==========================================

Convention: with a magnetometer, ``I`` is NWU (x = magnetic north, y = west, z = up). Without
one the heading is unobservable: ``I``'s x axis is then the horizontal direction of the sensor's
x axis at the start (its y axis if x is closer to vertical), and the heading drifts with the gyro
bias. Pinned by ``tests/test_io_fusion.py::test_convention_imufusion_*``.

Start-up: instead of imufusion's start-up phase (a high gain for 3 s during which, in 1.3.3, the
gyroscope's heading is not integrated), the filter starts from the orientation of the mean
specific force (and field) over the first ``init_s`` seconds and runs at ``gain`` from the first
sample. Each update uses the recording's own time step, so gaps keep the right time scale (a gap is
integrated in steps of one sample period, holding the sample after it).
"""

from __future__ import annotations

import logging

import numpy as np

from vimocap.geometry.quaternions import matrix_to_quat
from vimocap.io.imu_data import ImuRecording

logger = logging.getLogger(__name__)

__all__ = ["fuse_orientations", "initial_orientation", "gyr_to_imufusion", "acc_to_imufusion",
           "quat_from_imufusion", "STANDARD_GRAVITY"]

#: The g of imufusion's accelerometer unit (m/s^2).
STANDARD_GRAVITY = 9.80665


def gyr_to_imufusion(gyr_rad_s: np.ndarray) -> np.ndarray:
    """(N, 3) rad/s -> imufusion's degrees/s (float32, C-contiguous)."""
    return np.ascontiguousarray(np.rad2deg(gyr_rad_s), dtype=np.float32)


def acc_to_imufusion(acc_m_s2: np.ndarray) -> np.ndarray:
    """(N, 3) m/s^2 specific force -> imufusion's g (float32, C-contiguous)."""
    return np.ascontiguousarray(np.asarray(acc_m_s2) / STANDARD_GRAVITY, dtype=np.float32)


def quat_from_imufusion(q: np.ndarray) -> np.ndarray:
    """imufusion quaternion(s) ``(w, x, y, z)``, sensor -> earth (NWU) -> ``q_IS_wxyz`` (float64, unit).

    The component order and the direction (sensor to earth, like ``R_IS``) are already vimocap's;
    this only widens to float64 and renormalises, and is the one place that would change if a
    future imufusion changed either.
    """
    q = np.asarray(q, dtype=np.float64)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def initial_orientation(acc: np.ndarray, mag: np.ndarray | None = None) -> np.ndarray:
    """``q_IS_wxyz`` (4,) of a sensor at rest from its mean specific force (and magnetic field).

    acc: (3,) m/s^2 in S (pointing up when still). mag: (3,) in S or None. ``I``'s z axis is the
    measured up; its x axis is the horizontal part of the field (magnetic north), else of the
    sensor's x axis (y axis if x is nearer vertical). Raises ValueError for a zero ``acc`` or a
    field parallel to it.
    """
    acc = np.asarray(acc, dtype=np.float64)
    n = np.linalg.norm(acc)
    if not np.isfinite(n) or n < 1e-6:
        raise ValueError("acc: zero specific force: cannot tell up (free fall or no data)")
    up = acc / n
    if mag is not None:
        ref = np.asarray(mag, dtype=np.float64)
        what = "magnetic field"
    else:
        axes = np.eye(3)[:2]
        ref = axes[int(np.argmin(np.abs(axes @ up)))]
        what = "sensor axis"
    north = ref - up * (ref @ up)
    nn = np.linalg.norm(north)
    if not np.isfinite(nn) or nn < 1e-6 * max(float(np.linalg.norm(ref)), 1e-300):
        raise ValueError(f"{what} is parallel to gravity: no horizontal reference for the heading")
    x = north / nn
    y = np.cross(up, x)
    R_SI = np.stack([x, y, up], axis=1)  # columns: the axes of I in S
    return matrix_to_quat(R_SI.T)


def fuse_orientations(recording: ImuRecording, *, gain: float = 0.5, use_magnetometer: bool | None = None,
                      rate_hz: float | None = None, acceleration_rejection_deg: float = 10.0,
                      magnetic_rejection_deg: float = 10.0, rejection_timeout_s: float = 5.0,
                      gyroscope_range_deg_s: float = 0.0, init_s: float = 0.2) -> np.ndarray:
    """Fuse a recording's ``acc``/``gyr`` (and ``mag``) into orientations ``q_IS_wxyz`` (N, 4).

    gain: imufusion's complementary-filter gain (0.5 is its default; 0 integrates the gyro only).
    use_magnetometer: None = use ``recording.mag`` when present; True requires it.
    rate_hz: assume this constant rate instead of the recording's time stamps.
    acceleration_rejection_deg, magnetic_rejection_deg: imufusion's rejection thresholds (0
    disables); rejection_timeout_s: how long a rejection may last before the filter recovers.
    gyroscope_range_deg_s: the gyro's range for overrange recovery (0 = off).
    init_s: seconds averaged for the initial orientation (:func:`initial_orientation`).
    Returns (N, 4) unit quaternions ``R_IS`` with ``I`` as in the module docstring.
    """
    import imufusion  # pinned at 1.3.3 (pyproject); only fusion needs it

    where = f"recording {recording.name!r}" + (f" ({recording.source})" if recording.source else "")
    if recording.acc is None or recording.gyr is None:
        raise ValueError(f"{where}: fusion needs acc and gyr, got acc={'yes' if recording.acc is not None else 'no'}, "
                         f"gyr={'yes' if recording.gyr is not None else 'no'}")
    if use_magnetometer is None:
        use_magnetometer = recording.mag is not None
    if use_magnetometer and recording.mag is None:
        raise ValueError(f"{where}: use_magnetometer=True but the recording has no magnetometer")
    checks = (("gain", gain), ("acceleration_rejection_deg", acceleration_rejection_deg),
              ("magnetic_rejection_deg", magnetic_rejection_deg), ("rejection_timeout_s", rejection_timeout_s),
              ("gyroscope_range_deg_s", gyroscope_range_deg_s), ("init_s", init_s))
    for name, value in checks:
        if not (np.isfinite(value) and value >= 0):
            raise ValueError(f"{name}: expected a non-negative number, got {value!r}")
    n = recording.n_samples
    if rate_hz is not None:
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz: expected a positive rate, got {rate_hz!r}")
        dt = np.full(n, 1.0 / rate_hz)
        rate = float(rate_hz)
    else:
        dt = np.concatenate([[1.0 / recording.rate_hz], np.diff(recording.t)])
        rate = recording.rate_hz
    gyr = gyr_to_imufusion(recording.gyr)
    acc = acc_to_imufusion(recording.acc)
    mag = np.ascontiguousarray(recording.mag, dtype=np.float32) if use_magnetometer else None

    k0 = max(1, min(n, int(round(init_s * rate))))
    q0 = initial_orientation(recording.acc[:k0].mean(axis=0),
                             recording.mag[:k0].mean(axis=0) if use_magnetometer and recording.mag is not None else None)
    settings = imufusion.AhrsSettings(
        sample_rate=rate, convention=imufusion.CONVENTION_NWU, gain=float(gain),
        gyroscope_range=float(gyroscope_range_deg_s), acceleration_rejection=float(acceleration_rejection_deg),
        magnetic_rejection=float(magnetic_rejection_deg),
        rejection_timeout=int(round(rejection_timeout_s * rate)),
    )
    ahrs = imufusion.Ahrs()
    ahrs.set_settings(settings)
    ahrs.set_quaternion(np.asarray(q0, dtype=np.float32))
    ahrs.skip_startup()
    out = np.empty((n, 4), dtype=np.float64)
    out[0] = q0
    # imufusion integrates one first-order step per update: a gap is split into steps of at most
    # one sample period (holding the sample after it), so its rotation is not under-counted
    substeps = np.maximum(1, np.rint(dt * rate)).astype(np.int64)
    for k in range(1, n):
        m = int(substeps[k])
        ahrs.set_sample_period(float(dt[k]) / m)
        for _ in range(m):
            if mag is not None:
                ahrs.update(gyr[k], acc[k], mag[k])
            else:
                ahrs.update_no_magnetometer(gyr[k], acc[k])
        out[k] = ahrs.get_quaternion()
    logger.debug("fused %d samples of %s (magnetometer: %s)", n, where, use_magnetometer)
    return quat_from_imufusion(out)
