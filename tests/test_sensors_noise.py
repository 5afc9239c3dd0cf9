"""IMU noise models: statistics match their parameters, seeds reproduce, one generator is threaded."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vimocap.geometry import exp_so3, geodesic_angle, log_so3
from vimocap.sensors import (
    AccelerometerNoise,
    GyroscopeNoise,
    ImuNoise,
    ImuSignals,
    OrientationNoise,
    random_walk,
)

QUIET = dict(noise_density=0.0, bias_sigma=0.0, bias_random_walk=0.0, full_scale=math.inf)


def _signals(T: int, n: int, rate: float = 100.0, seed: int = 0) -> ImuSignals:
    rng = np.random.default_rng(seed)
    t = np.arange(T) / rate
    R = exp_so3(rng.normal(size=(T, n, 3)))
    acc = rng.normal(size=(T, n, 3)) * 5.0
    gyr = rng.normal(size=(T, n, 3))
    return ImuSignals(t, tuple(f"s{i}" for i in range(n)), R, acc, gyr, np.eye(3), rng.normal(size=(T, n, 3)))


SIG = _signals(200, 10)


# ----------------------------------------------------------------------------- determinism
def test_same_seed_same_noise_and_generator_threading():
    model = ImuNoise()
    a, b = model.apply(SIG, 7), model.apply(SIG, 7)
    for f in ("R_IS", "acc_S", "gyr_S"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    c = model.apply(SIG, 8)
    assert not np.array_equal(a.acc_S, c.acc_S) and not np.array_equal(a.R_IS, c.R_IS)
    # ImuNoise is the three models in order with one generator threaded through
    gen = np.random.default_rng(7)
    s = model.orientation.apply(SIG, gen)
    s = model.accelerometer.apply(s, gen)
    s = model.gyroscope.apply(s, gen)
    for f in ("R_IS", "acc_S", "gyr_S"):
        np.testing.assert_array_equal(getattr(a, f), getattr(s, f))
    # a Generator argument advances: two calls with the same generator differ
    gen = np.random.default_rng(1)
    assert not np.array_equal(model.apply(SIG, gen).acc_S, model.apply(SIG, gen).acc_S)


def test_noise_leaves_ground_truth_and_input_alone():
    out = ImuNoise().apply(SIG, 0)
    np.testing.assert_array_equal(out.p_W, SIG.p_W)
    np.testing.assert_array_equal(out.R_WI, SIG.R_WI)
    np.testing.assert_array_equal(out.times, SIG.times)
    assert out.names == SIG.names
    assert out is not SIG and not np.array_equal(out.acc_S, SIG.acc_S)
    clean = ImuNoise.none().apply(SIG, 0)
    np.testing.assert_array_equal(clean.acc_S, SIG.acc_S)
    np.testing.assert_array_equal(clean.R_IS, SIG.R_IS)


def test_changing_one_parameter_keeps_the_other_streams():
    a = ImuNoise(OrientationNoise(heading_drift_rad_per_sqrt_s=0.0)).apply(SIG, 3)
    b = ImuNoise(OrientationNoise(heading_drift_rad_per_sqrt_s=0.01)).apply(SIG, 3)
    np.testing.assert_array_equal(a.acc_S, b.acc_S)  # the drift draws are taken either way
    np.testing.assert_array_equal(a.gyr_S, b.gyr_S)


# ----------------------------------------------------------------------------- orientation
@settings(max_examples=8)
@given(sigma_deg=st.floats(0.5, 25.0))
def test_orientation_rms_matches_sigma(sigma_deg):
    sig = _signals(1000, 10, seed=1)
    model = OrientationNoise(sigma_rad=math.radians(sigma_deg), heading_drift_rad_per_sqrt_s=0.0)
    out = model.apply(sig, 11)
    rms = math.sqrt(float(np.mean(geodesic_angle(sig.R_IS, out.R_IS) ** 2)))
    # 10^4 draws: the relative std of the RMS estimate is ~0.4 %
    assert rms == pytest.approx(math.radians(sigma_deg), rel=0.02)


def test_orientation_noise_is_isotropic_and_white():
    sig = _signals(2000, 5, seed=2)
    out = OrientationNoise(sigma_rad=math.radians(3.0), heading_drift_rad_per_sqrt_s=0.0).apply(sig, 5)
    e = log_so3(np.swapaxes(sig.R_IS, -1, -2) @ out.R_IS).reshape(-1, 3)  # body-frame error
    cov = np.cov(e.T)
    np.testing.assert_allclose(np.diag(cov), np.full(3, math.radians(3.0) ** 2 / 3), rtol=0.06)
    assert np.abs(cov - np.diag(np.diag(cov))).max() < 0.06 * cov[0, 0]
    lag1 = np.mean(np.sum(e.reshape(2000, 5, 3)[1:] * e.reshape(2000, 5, 3)[:-1], axis=-1))
    assert abs(lag1) < 0.05 * np.mean(np.sum(e**2, axis=-1))  # no correlation between samples


def test_heading_drift_is_a_random_walk_about_z_I():
    rate, n = 2.0, 2000
    sig = _signals(121, n, rate=rate, seed=3)
    q = math.radians(1.0) / math.sqrt(60.0)
    out = OrientationNoise(sigma_rad=0.0, heading_drift_rad_per_sqrt_s=q).apply(sig, 9)
    d = log_so3(out.R_IS @ np.swapaxes(sig.R_IS, -1, -2))  # global-frame error D_k
    np.testing.assert_allclose(d[..., :2], 0.0, atol=1e-12)  # only about z_I
    np.testing.assert_array_equal(d[0], 0.0)  # starts at zero
    std = d[..., 2].std(axis=1)
    for t_s in (15.0, 60.0):
        k = int(t_s * rate)
        assert std[k] == pytest.approx(q * math.sqrt(t_s), rel=0.06)
    assert math.degrees(std[120]) == pytest.approx(1.0, rel=0.06)  # 1 deg after a minute


def test_bounded_drift_reaches_its_stationary_spread():
    t = np.arange(0.0, 200.0, 0.5)
    w = random_walk(t, 0.01, (3000,), 4, time_constant_s=10.0)
    assert w[-1].std() == pytest.approx(0.01 * math.sqrt(10.0 / 2), rel=0.06)
    free = random_walk(t, 0.01, (3000,), 4)
    assert free[-1].std() == pytest.approx(0.01 * math.sqrt(t[-1]), rel=0.06)
    np.testing.assert_array_equal(random_walk(t, 0.01, (5,), 4), random_walk(t, 0.01, (5,), 4))


def test_tilt_drift_uses_the_horizontal_axes():
    sig = _signals(50, 400, rate=1.0, seed=4)
    model = OrientationNoise(sigma_rad=0.0, heading_drift_rad_per_sqrt_s=0.0, tilt_drift_rad_per_sqrt_s=0.01)
    out = model.apply(sig, 2)
    d = log_so3(out.R_IS @ np.swapaxes(sig.R_IS, -1, -2))
    np.testing.assert_allclose(d[..., 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(d[-1, :, :2].std(axis=0), 0.01 * 7.0, rtol=0.12)


# ----------------------------------------------------------------------------- inertial
@pytest.mark.parametrize("cls, field", [(AccelerometerNoise, "acc_S"), (GyroscopeNoise, "gyr_S")])
@pytest.mark.parametrize("rate", [50.0, 400.0])
def test_white_noise_density(cls, field, rate):
    sig = _signals(int(30 * rate), 4, rate=rate, seed=5)  # 30 s: 360 one-second walks
    density = 0.003
    out = cls(**{**QUIET, "noise_density": density}).apply(sig, 6)
    e = getattr(out, field) - getattr(sig, field)
    assert e.std() == pytest.approx(density * math.sqrt(rate), rel=0.02)
    assert abs(e.mean()) < 4 * density * math.sqrt(rate) / math.sqrt(e.size)
    # integrated over 1 s the noise is a random walk of density * sqrt(1 s), whatever the rate
    n1 = int(rate)
    walks = (e[: (e.shape[0] // n1) * n1].reshape(-1, n1, 4, 3).sum(axis=1) / rate).ravel()
    assert walks.std() == pytest.approx(density, rel=0.15)


@pytest.mark.parametrize("cls, field", [(AccelerometerNoise, "acc_S"), (GyroscopeNoise, "gyr_S")])
def test_turn_on_bias_is_constant_per_sensor(cls, field):
    sig = _signals(20, 3000, seed=6)
    out = cls(**{**QUIET, "bias_sigma": 0.05}).apply(sig, 1)
    e = getattr(out, field) - getattr(sig, field)
    np.testing.assert_allclose(e, np.broadcast_to(e[0], e.shape), atol=1e-12)
    assert e[0].std() == pytest.approx(0.05, rel=0.03)


def test_bias_random_walk_grows_with_sqrt_time():
    sig = _signals(101, 3000, rate=1.0, seed=7)
    out = GyroscopeNoise(**{**QUIET, "bias_random_walk": 1e-3}).apply(sig, 2)
    e = out.gyr_S - sig.gyr_S
    np.testing.assert_array_equal(e[0], 0.0)
    assert e[100].std() == pytest.approx(1e-3 * 10.0, rel=0.04)
    assert e[25].std() == pytest.approx(1e-3 * 5.0, rel=0.04)


def test_full_scale_clips():
    sig = _signals(100, 3, seed=8)
    out = AccelerometerNoise(**{**QUIET, "full_scale": 4.0}).apply(sig, 0)
    assert np.abs(out.acc_S).max() == 4.0
    inside = np.abs(sig.acc_S) < 4.0
    np.testing.assert_array_equal(out.acc_S[inside], sig.acc_S[inside])
    np.testing.assert_array_equal(out.acc_S[~inside], 4.0 * np.sign(sig.acc_S[~inside]))


def test_defaults_are_those_documented():
    o, a, g = OrientationNoise(), AccelerometerNoise(), GyroscopeNoise()
    assert math.degrees(o.sigma_rad) == pytest.approx(2.0)
    assert math.degrees(o.heading_drift_rad_per_sqrt_s) * math.sqrt(60) == pytest.approx(1.0)
    assert a.noise_density == 0.002 and a.full_scale == 160.0
    assert math.degrees(g.noise_density) == pytest.approx(0.05)
    assert math.degrees(g.full_scale) == pytest.approx(2000.0)
    assert ImuNoise.xsens_mtw() == ImuNoise()


def test_validation_names_the_field():
    with pytest.raises(ValueError, match=r"AccelerometerNoise\.noise_density"):
        AccelerometerNoise(noise_density=-1.0)
    with pytest.raises(ValueError, match=r"GyroscopeNoise\.bias_sigma"):
        GyroscopeNoise(bias_sigma=float("nan"))
    with pytest.raises(ValueError, match="full_scale"):
        GyroscopeNoise(full_scale=0.0)
    with pytest.raises(ValueError, match=r"OrientationNoise\.sigma_rad"):
        OrientationNoise(sigma_rad=4.0)
    with pytest.raises(ValueError, match="drift_time_constant_s"):
        OrientationNoise(drift_time_constant_s=0.0)
    with pytest.raises(ValueError, match=r"ImuNoise\.gyroscope"):
        ImuNoise(gyroscope=AccelerometerNoise())
    with pytest.raises(ValueError, match="signals"):
        ImuNoise().apply({"acc_S": 0}, 0)
    with pytest.raises(ValueError, match="rng"):
        ImuNoise().apply(SIG, "seed")


def test_realistic_against_a_real_xsens_recording(shared_data):
    """The default densities are within a factor 3 of the quietest second of a real Xsens shank
    sensor (first differences remove the slow motion; std(diff) / sqrt(2) / sqrt(rate))."""
    path = shared_data / "imu" / "walking_xsens_lowerLeg.txt"
    data = np.genfromtxt(path, skip_header=4, names=True, delimiter="\t", usecols=range(7))
    acc = np.stack([data["Acc_X"], data["Acc_Y"], data["Acc_Z"]], axis=1)
    gyr = np.stack([data["Gyr_X"], data["Gyr_Y"], data["Gyr_Z"]], axis=1)
    rate = 120
    quiet = min(range(0, len(gyr) - rate, rate // 4), key=lambda i: gyr[i:i + rate].std(axis=0).max())
    dens_g = np.diff(gyr[quiet:quiet + rate], axis=0).std(axis=0).mean() / math.sqrt(2 * rate)
    dens_a = np.diff(acc[quiet:quiet + rate], axis=0).std(axis=0).mean() / math.sqrt(2 * rate)
    assert 1 / 3 < dens_g / GyroscopeNoise().noise_density < 3, dens_g
    assert 1 / 3 < dens_a / AccelerometerNoise().noise_density < 3, dens_a
    assert dataclasses.is_dataclass(ImuNoise())


def test_random_walk_validation():
    t = np.arange(5.0)
    with pytest.raises(ValueError, match="rate_per_sqrt_s"):
        random_walk(t, -1.0, (2,), 0)
    with pytest.raises(ValueError, match="time_constant_s"):
        random_walk(t, 1.0, (2,), 0, time_constant_s=0.0)
    with pytest.raises(ValueError, match="times"):
        random_walk(t[::-1], 1.0, (2,), 0)
    assert random_walk(t, 0.0, (2,), 0).shape == (5, 2)
