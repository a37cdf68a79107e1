"""Sensor and ship-motion models: statistics, derivatives, determinism."""

import math

import numpy as np
import pytest

from plantsim.sensors import Encoder, Gyro
from plantsim.ship import ShipMotion, sea_state_parameters
from turretd.config.schema import EncoderConfig, GyroConfig, ShipConfig


def test_encoder_quantises_and_compensates_nothing_it_should_not():
    e = Encoder(EncoderConfig(resolution_bits=12), np.random.default_rng(0))
    lsb = 2 * math.pi / 4096
    assert e.read(10.4 * lsb, 0.0) == pytest.approx(10 * lsb)
    assert e.read(10.6 * lsb, 0.0) == pytest.approx(11 * lsb)
    late = Encoder(EncoderConfig(latency_s=1e-3), np.random.default_rng(0))
    assert late.read(1.0, 2.0) == pytest.approx(0.998)   # the angle 1 ms ago
    assert Encoder(EncoderConfig(), np.random.default_rng(0)).read(0.123, 5.0) == 0.123


def test_gyro_white_noise_matches_its_density():
    nd, dt = 2.6e-4, 1e-3
    g = Gyro(GyroConfig(noise_density_rad_s_rthz=nd), dt, np.random.default_rng(1))
    x = np.array([g.read(0.0) for _ in range(50000)])
    assert np.std(x) == pytest.approx(nd / math.sqrt(2 * dt), rel=0.02)
    assert abs(np.mean(x)) < 5 * np.std(x) / math.sqrt(x.size)


def test_gyro_bias_random_walk_grows_like_sqrt_time():
    rw, dt, n = 1e-3, 1e-3, 4000
    finals = []
    for seed in range(200):
        g = Gyro(GyroConfig(bias_random_walk_rad_s_rts=rw), dt, np.random.default_rng(seed))
        for _ in range(n):
            g.read(0.0)
        finals.append(g.bias_rad_s)
    assert np.std(finals) == pytest.approx(rw * math.sqrt(n * dt), rel=0.15)


def test_gyro_measures_rate_plus_bias_through_its_band_limit():
    g = Gyro(GyroConfig(bias_rad_s=0.01, bandwidth_hz=50.0), 1e-3, np.random.default_rng(0))
    g.read(0.0)
    for _ in range(200):
        y = g.read(1.0)
    assert y == pytest.approx(1.01, rel=1e-6)


def test_sea_state_table_and_interpolation():
    assert sea_state_parameters(5) == (3.25, 9.7)
    hs, tp = sea_state_parameters(5.5)
    assert hs == pytest.approx(4.125) and tp == pytest.approx(11.05)
    with pytest.raises(ValueError, match="sea state"):
        sea_state_parameters(10)


def test_ship_motion_rates_are_derivatives_and_amplitudes_plausible():
    ship = ShipMotion(ShipConfig(sea_state=5.5, speed_kn=18.0), np.random.default_rng(0))
    dt = 1e-3
    s = ship.sample(100.0, 2001, dt)
    for dof in ("roll", "pitch", "yaw"):
        ang, rate, acc = s[dof]
        np.testing.assert_allclose(np.gradient(ang, dt)[5:-5], rate[5:-5], rtol=0, atol=1e-6)
        np.testing.assert_allclose(np.gradient(rate, dt)[5:-5], acc[5:-5], rtol=0, atol=1e-5)
    amp = ship.significant_amplitudes()
    assert 1.0 < math.degrees(amp["roll"]) < 15.0
    assert 0.5 < math.degrees(amp["pitch"]) < 10.0
    again = ShipMotion(ShipConfig(sea_state=5.5, speed_kn=18.0), np.random.default_rng(0)).sample(100.0, 2001, dt)
    np.testing.assert_array_equal(again["roll"][0], s["roll"][0])


def test_head_seas_raise_the_encounter_frequency():
    rng = np.random.default_rng
    still = ShipMotion(ShipConfig(sea_state=5, speed_kn=0.0), rng(0))
    head = ShipMotion(ShipConfig(sea_state=5, speed_kn=18.0, heading_deg=180.0), rng(0))
    assert np.all(head.encounter_rad_s > still.encounter_rad_s)
