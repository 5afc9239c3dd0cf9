"""Noise models for IMU streams: orientation error (vMF + slow drift), accelerometer and
gyroscope white noise, biases and saturation.

Every model is a frozen dataclass with ``apply(signals, rng) -> signals`` returning a new
:class:`~vimocap.sensors.ImuSignals`; ``rng`` is a ``numpy.random.Generator`` or a seed, and all
draws come from it in a fixed order, so a seed gives the same noise every time.
:class:`ImuNoise` chains the three in the order orientation, accelerometer, gyroscope, threading
one generator through them.

Models (per sensor ``s``, sample ``k``, time step ``dt_k``):

- :class:`OrientationNoise`: ``R_IS~ = D_k @ R_IS @ E_k``. ``E_k`` is white: drawn independently
  per sample from a von Mises-Fisher distribution on S^3 whose RMS rotation angle is
  ``sigma_rad`` (``kappa = kappa_from_rms_angle(sigma_rad)``, docs/design.md §5; isotropic, so
  the side it multiplies does not matter). ``D_k = exp(hat(d_k))`` is a slow drift in the global
  frame ``I``: ``d_k = (tilt_x, tilt_y, heading)`` is a random walk per axis starting at 0, with
  ``std(d(t)) = rate * sqrt(t)`` (``heading_drift_rad_per_sqrt_s``, ``tilt_drift_rad_per_sqrt_s``),
  optionally mean-reverting (Ornstein-Uhlenbeck with time constant ``drift_time_constant_s``,
  the bounded heading error of a magnetometer-aided filter).
- :class:`AccelerometerNoise` / :class:`GyroscopeNoise`: ``y~ = clip(y + b_k + n_k, +-full_scale)``:
  white noise ``n_k ~ N(0, density^2 / dt_k)`` per axis (continuous-time white noise of spectral
  density ``density``, the convention of Kalibr and of IMU preintegration: integrating it gives a
  random walk of ``density * sqrt(t)``, independent of the sample rate); bias ``b_k = b_0 + w_k``
  with a turn-on bias ``b_0 ~ N(0, bias_sigma^2)`` per sensor and axis and a bias random walk
  ``w_k`` of ``bias_random_walk * sqrt(t)``.

Default values (:meth:`ImuNoise.xsens_mtw`), for an Xsens MTw/MTx (the paper used Xsens sensors):

- orientation: 2 deg RMS white (MTx/MTw datasheets: dynamic accuracy 2 deg RMS, static 0.5 deg
  roll/pitch and 1 deg heading) plus a heading random walk of 1 deg after one minute; tilt is
  gravity-referenced and does not drift.
- accelerometer: 0.002 m/s^2/sqrt(Hz) (MTx datasheet; the real Xsens recordings in
  ``shared/data/imu`` are of that order, docs/benchmarks.md), turn-on
  bias 0.02 m/s^2 (MTx in-run bias stability), bias walk 1e-4 m/s^2/sqrt(s), range +-160 m/s^2.
- gyroscope: 0.05 deg/s/sqrt(Hz) (MTx datasheet; the real recordings are a little quieter), turn-on bias
  0.2 deg/s (residual after the on-board bias estimation), bias walk 1e-4 rad/s/sqrt(s),
  range +-2000 deg/s (MTw Awinda).

Convention: radians, seconds, metres; ``R_IS`` maps ``S`` to ``I``; noise is added in the sensor
frame for ``acc_S``/``gyr_S``. Ground truth (``p_W``, ``R_WI``) is passed through unchanged.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass

import numpy as np

from vimocap._validate import as_rng
from vimocap.geometry.rotations import exp_so3
from vimocap.sensors.virtual import ImuSignals
from vimocap.stats import RMS_ANGLE_UNIFORM, sample_rotation_noise

logger = logging.getLogger(__name__)

__all__ = [
    "OrientationNoise",
    "AccelerometerNoise",
    "GyroscopeNoise",
    "ImuNoise",
    "random_walk",
]


def _nonneg(obj, name: str, *, upper: float = math.inf, allow_inf: bool = False) -> None:
    v = getattr(obj, name)
    f = float(v) if isinstance(v, (int, float, np.number)) and not isinstance(v, bool) else math.nan
    ok = (f >= 0) and (f <= upper) and (allow_inf or math.isfinite(f))
    if not ok:
        rng = f"[0, {upper:g}]" if math.isfinite(upper) else ("[0, inf]" if allow_inf else "[0, inf)")
        raise ValueError(f"{type(obj).__name__}.{name}: expected a number in {rng}, got {v!r}")
    object.__setattr__(obj, name, f)


def _check_signals(signals) -> ImuSignals:
    if not isinstance(signals, ImuSignals):
        raise ValueError(f"signals: expected ImuSignals, got {type(signals).__name__}")
    return signals


def _dt(times: np.ndarray) -> np.ndarray:
    """Step before each sample (T,): dt_0 is the mean step (the first sample's noise bandwidth)."""
    if times.shape[0] < 2:
        return np.ones(1)
    d = np.diff(times)
    return np.concatenate([[d.mean()], d])


def random_walk(times, rate_per_sqrt_s: float, size: tuple[int, ...], rng, time_constant_s: float = math.inf,
                ) -> np.ndarray:
    """A random walk sampled at ``times`` (T,) seconds, starting at 0 at ``times[0]``.

    Increments are Gaussian with variance ``rate^2 * dt``, so ``std(w(t)) = rate * sqrt(t - t0)``;
    with a finite ``time_constant_s`` tau it is the Ornstein-Uhlenbeck process with the same
    short-term behaviour, discretised exactly (``w_k = a w_{k-1} + sqrt(rate^2 tau / 2 (1 - a^2)) n``,
    ``a = exp(-dt / tau)``), stationary std ``rate * sqrt(tau / 2)``. Returns ``(T,) + size``.
    The same number of normals is drawn whatever the rate (0 included), so changing one
    parameter does not reshuffle the draws of the models after it.
    """
    t = np.asarray(times, dtype=np.float64)
    if t.ndim != 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise ValueError(f"times: expected (T,) finite, non-decreasing seconds, got shape {t.shape}")
    for name, v, lo_ok in (("rate_per_sqrt_s", rate_per_sqrt_s, True), ("time_constant_s", time_constant_s, False)):
        f = float(v)
        if not (f >= 0 if lo_ok else f > 0) or math.isnan(f) or (lo_ok and math.isinf(f)):
            raise ValueError(f"{name}: expected a {'non-negative finite' if lo_ok else 'positive'} number, got {v!r}")
    gen = as_rng(rng)
    T = t.shape[0]
    size = tuple(int(s) for s in size)
    n = gen.standard_normal((T,) + size)
    if rate_per_sqrt_s == 0 or T == 0:
        return np.zeros((T,) + size)
    n[0] = 0.0
    dt = np.concatenate([[0.0], np.diff(t)]).reshape((T,) + (1,) * len(size))
    if math.isinf(time_constant_s):
        return np.cumsum(rate_per_sqrt_s * np.sqrt(dt) * n, axis=0)
    a = np.exp(-dt / time_constant_s)
    s = rate_per_sqrt_s * np.sqrt(0.5 * time_constant_s * (1.0 - a * a))
    out = np.empty_like(n)
    out[0] = 0.0
    for k in range(1, T):
        out[k] = a[k] * out[k - 1] + s[k] * n[k]
    return out


@dataclass(frozen=True)
class OrientationNoise:
    """Orientation error of the sensor fusion: white vMF noise plus a slow drift (see the module
    docstring for the model).

    sigma_rad: RMS rotation angle of the white part, radians, in [0, RMS_ANGLE_UNIFORM]
        (default 2 deg).
    heading_drift_rad_per_sqrt_s: random-walk rate of the heading error about ``z_I``,
        rad/sqrt(s) (default 1 deg RMS after 60 s: ``deg2rad(1) / sqrt(60)``).
    tilt_drift_rad_per_sqrt_s: the same about ``x_I`` and ``y_I`` (default 0: tilt is
        gravity-referenced).
    drift_time_constant_s: inf for a pure random walk; finite for a bounded (mean-reverting)
        drift with that correlation time, seconds.
    """

    sigma_rad: float = math.radians(2.0)
    heading_drift_rad_per_sqrt_s: float = math.radians(1.0) / math.sqrt(60.0)
    tilt_drift_rad_per_sqrt_s: float = 0.0
    drift_time_constant_s: float = math.inf

    def __post_init__(self) -> None:
        _nonneg(self, "sigma_rad", upper=RMS_ANGLE_UNIFORM)
        _nonneg(self, "heading_drift_rad_per_sqrt_s")
        _nonneg(self, "tilt_drift_rad_per_sqrt_s")
        _nonneg(self, "drift_time_constant_s", allow_inf=True)
        if self.drift_time_constant_s == 0:
            raise ValueError("OrientationNoise.drift_time_constant_s: expected a positive time in seconds "
                             "(inf for a pure random walk), got 0")

    def drift(self, times, n_sensors: int, rng) -> np.ndarray:
        """The drift rotation vectors ``d_k`` (T, n_sensors, 3) in ``I``, radians."""
        gen = as_rng(rng)
        rates = np.array([self.tilt_drift_rad_per_sqrt_s, self.tilt_drift_rad_per_sqrt_s,
                          self.heading_drift_rad_per_sqrt_s])
        w = random_walk(times, 1.0, (n_sensors, 3), gen, self.drift_time_constant_s)
        return w * rates

    def apply(self, signals: ImuSignals, rng=None) -> ImuSignals:
        """``signals`` with ``R_IS <- D_k @ R_IS @ E_k``; draws the drift first, then the white part."""
        s = _check_signals(signals)
        gen = as_rng(rng)
        d = self.drift(s.times, s.n_sensors, gen)  # drawn even when zero: same stream for any parameters
        R = exp_so3(d) @ s.R_IS if np.any(d) else s.R_IS
        if self.sigma_rad > 0:
            R = sample_rotation_noise(R, self.sigma_rad, rng=gen)
        return dataclasses.replace(s, R_IS=R)


@dataclass(frozen=True)
class _InertialNoise:
    noise_density: float
    bias_sigma: float
    bias_random_walk: float
    full_scale: float

    _field = ""  # the ImuSignals field this model perturbs

    def __post_init__(self) -> None:
        for f in ("noise_density", "bias_sigma", "bias_random_walk"):
            _nonneg(self, f)
        _nonneg(self, "full_scale", allow_inf=True)
        if self.full_scale == 0:
            raise ValueError(f"{type(self).__name__}.full_scale: expected a positive range (inf: none), got 0")

    def bias(self, times, n_sensors: int, rng) -> np.ndarray:
        """The bias ``b_k`` (T, n_sensors, 3): turn-on bias plus its random walk."""
        gen = as_rng(rng)
        b0 = gen.standard_normal((n_sensors, 3)) * self.bias_sigma
        return b0 + random_walk(times, self.bias_random_walk, (n_sensors, 3), gen)

    def apply(self, signals: ImuSignals, rng=None) -> ImuSignals:
        """``signals`` with bias, white noise and clipping added to this sensor's stream; draws the
        bias, then the white noise."""
        s = _check_signals(signals)
        gen = as_rng(rng)
        y = np.array(getattr(s, self._field))
        T, n = y.shape[:2]
        y += self.bias(s.times, n, gen)
        sd = self.noise_density / np.sqrt(_dt(s.times))
        y += gen.standard_normal((T, n, 3)) * sd[:, None, None]
        if math.isfinite(self.full_scale):
            clipped = int(np.count_nonzero(np.abs(y) > self.full_scale))
            if clipped:
                logger.info("%s: %d values beyond the full scale +-%g were clipped", type(self).__name__, clipped,
                            self.full_scale)
            np.clip(y, -self.full_scale, self.full_scale, out=y)
        changes: dict = {self._field: y}  # acc_S or gyr_S
        return dataclasses.replace(s, **changes)


@dataclass(frozen=True)
class AccelerometerNoise(_InertialNoise):
    """Accelerometer errors, in the sensor frame.

    noise_density: white noise, m/s^2/sqrt(Hz) (per-sample std ``density / sqrt(dt)``).
    bias_sigma: std of the constant (turn-on) bias per axis, m/s^2.
    bias_random_walk: bias random walk, m/s^2/sqrt(s) (= m/s^3/sqrt(Hz)).
    full_scale: range, m/s^2; readings are clipped to +-full_scale (inf: no saturation).
    """

    noise_density: float = 0.002
    bias_sigma: float = 0.02
    bias_random_walk: float = 1e-4
    full_scale: float = 160.0

    _field = "acc_S"


@dataclass(frozen=True)
class GyroscopeNoise(_InertialNoise):
    """Gyroscope errors, in the sensor frame.

    noise_density: white noise, rad/s/sqrt(Hz) (per-sample std ``density / sqrt(dt)``).
    bias_sigma: std of the constant (turn-on) bias per axis, rad/s.
    bias_random_walk: bias random walk, rad/s/sqrt(s) (= rad/s^2/sqrt(Hz)).
    full_scale: range, rad/s; readings are clipped to +-full_scale (inf: no saturation).
    """

    noise_density: float = math.radians(0.05)
    bias_sigma: float = math.radians(0.2)
    bias_random_walk: float = 1e-4
    full_scale: float = math.radians(2000.0)

    _field = "gyr_S"


@dataclass(frozen=True)
class ImuNoise:
    """All three noise models, applied in the order orientation, accelerometer, gyroscope with
    one generator threaded through (None skips a model). Defaults: :meth:`xsens_mtw`."""

    orientation: OrientationNoise | None = dataclasses.field(default_factory=OrientationNoise)
    accelerometer: AccelerometerNoise | None = dataclasses.field(default_factory=AccelerometerNoise)
    gyroscope: GyroscopeNoise | None = dataclasses.field(default_factory=GyroscopeNoise)

    def __post_init__(self) -> None:
        for f, cls in (("orientation", OrientationNoise), ("accelerometer", AccelerometerNoise),
                       ("gyroscope", GyroscopeNoise)):
            v = getattr(self, f)
            if v is not None and not isinstance(v, cls):
                raise ValueError(f"ImuNoise.{f}: expected a {cls.__name__} or None, got {type(v).__name__}")

    @classmethod
    def xsens_mtw(cls) -> ImuNoise:
        """Defaults for an Xsens MTw/MTx (see the module docstring for the sources)."""
        return cls()

    @classmethod
    def none(cls) -> ImuNoise:
        """No noise at all (``apply`` returns the streams unchanged)."""
        return cls(None, None, None)

    def apply(self, signals: ImuSignals, rng=None) -> ImuSignals:
        s = _check_signals(signals)
        gen = as_rng(rng)
        for model in (self.orientation, self.accelerometer, self.gyroscope):
            if model is not None:
                s = model.apply(s, gen)
        return s
