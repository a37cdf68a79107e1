"""The LOS loop's inertia feed-forward (turretd/control/los_loop.py): none without a
command's acceleration, ``J·ω̇/(N·Kt)`` per axis with one. Pure: no plant, fixed inputs."""

import math

import pytest

from turretd.analysis.los_run import build_los_loop
from turretd.control.build import inertia_ff
from turretd.config.load import load_turret
from turretd.control.build import build_axis_controller
from turretd.control.frames import los_axis_accelerations

DT = 1e-3


def _loop(cfg, roll=0.02, pitch=-0.01, roll_rate=0.03, az=0.4, el=0.15):
    """A LOS loop that has heard the INS twice (a rolling deck) and started its estimate."""
    ctls = [build_axis_controller(cfg.axes[n], cfg.period_s) for n in ("az", "el")]
    loop = build_los_loop(cfg, *ctls)
    for k in range(2):
        loop.ins(k * 0.01, roll + roll_rate * k * 0.01, pitch, 1.0, k * 0.01, az, el, (roll_rate, 0.0, 0.0))
    loop.observe(0.01, az, el, 0.0, 0.0, DT)
    assert loop.ready
    return loop


def _currents(loop, t, az, el, gyros=(0.01, 0.002)):
    return loop.update(t, az, el, *gyros, DT)


def test_without_an_acceleration_the_loop_is_as_before():
    cfg = load_turret("geared-50kg")
    az, el = 0.4, 0.15
    a, b = _loop(cfg), _loop(cfg)
    b.inertia_az = b.inertia_el = None            # the loop as it was built before the inertias
    v = a.estimator.u
    rate = (0.0, 0.01, 0.1)
    a.command(v, rate)
    b.command(v, rate)
    for k in range(20):
        t = 0.011 + k * DT
        assert _currents(a, t, az, el) == _currents(b, t, az, el)
    assert a.accelerations == (0.0, 0.0)


def test_an_acceleration_adds_each_axis_inertia_current():
    cfg = load_turret("geared-50kg")
    az, el = 0.4, 0.15
    a, b = _loop(cfg), _loop(cfg)
    v = a.estimator.u
    rate, accel = (0.0, 0.002, 0.01), (0.003, -0.004, 0.01)
    a.command(v, rate, accel=accel)
    b.command(v, rate)
    t = 0.011
    ia, ib = _currents(a, t, az, el), _currents(b, t, az, el)
    assert max(map(abs, ia + ib)) < 0.5 * cfg.axes["az"].driver.current_limit_a   # not clamped
    p, q, r = a.deck.body_rates(t)
    acc = los_axis_accelerations(a.frame, rate, accel, (p, q, r), az, el, cos_floor=a.cos_floor)
    assert a.accelerations == pytest.approx(acc, rel=1e-12)
    for k, name in enumerate(("az", "el")):
        j = inertia_ff(cfg.axes[name])
        ax = cfg.axes[name]
        n_kt = ax.mechanics.gear_ratio * ax.motor.torque_constant_n_m_a
        inertia = ax.mechanics.gear_ratio ** 2 * ax.motor.inertia_kg_m2 + ax.mechanics.load_inertia_kg_m2
        assert j.inertia_kg_m2 == pytest.approx(inertia) and j.newton_metre_per_amp == pytest.approx(n_kt)
        assert ia[k] - ib[k] == pytest.approx(inertia * acc[k] / n_kt, rel=1e-9)
        assert acc[k] != 0.0


def test_on_a_still_deck_level_at_the_horizon_the_accelerations_are_the_commands():
    """Trained forward, level: the azimuth axis is earth z (down), the elevation axis earth y
    (east): an acceleration about them is the axes' own; no image roll, no coupling."""
    eye = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    assert los_axis_accelerations(eye, (0.0, 0.0, 0.1), (0.0, 0.0, 0.02), (0.0, 0.0, 0.0), 0.0, 0.0) == \
        pytest.approx((0.02, 0.0), abs=1e-15)
    assert los_axis_accelerations(eye, (0.0, 0.1, 0.0), (0.0, -0.03, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0) == \
        pytest.approx((0.0, -0.03), abs=1e-15)
    # At 60° elevation, level: turning the direction about the vertical is the azimuth's
    # turning (the LOS moves by cos e of it, and so does the direction).
    el = math.radians(60.0)
    r = ((math.cos(el), 0.0, math.sin(el)), (0.0, 1.0, 0.0), (-math.sin(el), 0.0, math.cos(el)))
    assert los_axis_accelerations(r, (0.0, 0.0, 0.0), (0.0, 0.0, 0.02), (0.0, 0.0, 0.0), 0.0, el) == \
        pytest.approx((0.02, 0.0), abs=1e-15)


def test_the_rate_blend_closes_the_rate_loops_on_the_geometric_rate_below_its_crossover():
    """``los.rate_blend_rad_s``: on a still deck, an axis turning at 0.05 rad/s, a 19-bit
    encoder and a gyro with a 1 mrad/s bias and white noise, the rate the loops close on is
    the true rate with the gyro's noise only above the blend's crossover and without the bias."""
    import math

    import numpy as np

    from turretd.control.deck_attitude import DeckAttitude
    from turretd.control.los_estimate import LosEstimator
    from turretd.control.los_loop import LosAxis, LosLoop
    from turretd.control.pid import PID   # any position law: the blend does not use it

    dt, rate, bias, noise = 1e-3, 0.05, 1e-3, 5.8e-3
    law = PID(1.0, 0.0, 0.0, dt)
    loop = LosLoop(LosAxis(law, object()), LosAxis(PID(1.0, 0.0, 0.0, dt), object()), LosEstimator(300.0, 0.0),
                   DeckAttitude(2.0, 100.0), (2.0, 2.0), 0.087, rate_blend_rad_s=100.0)
    rng = np.random.default_rng(4)
    q = 2 * math.pi / 2 ** 19                            # a 19-bit encoder's count
    for k in range(3):
        loop.ins(k * 0.01, 0.0, 0.0, 0.0, k * 0.01, 0.0, 0.2, (0.0, 0.0, 0.0))
    errs, raw = [], []
    for k in range(20000):
        t = 0.03 + k * dt
        el = 0.2 + rate * k * dt
        if k % 10 == 0:                                  # the INS at 100 Hz: a still deck
            loop.ins(t, 0.0, 0.0, 0.0, t, 0.0, el, (0.0, 0.0, 0.0))
        g = rate + bias + noise * rng.standard_normal()
        loop.observe(t, 0.0, q * round(el / q), 0.0, g, dt)
        fb = loop.rate_feedback(0.0, g)[1] - loop.estimator.bias_el
        if k > 1000:
            errs.append(fb - rate)
            raw.append(g - bias - rate)
    errs, raw = np.array(errs), np.array(raw)
    assert abs(errs.mean()) < 2e-5                       # the bias is gone
    # What moves the LOS is the rate's integral: the gyro's random-walks (N·√t), the blend's
    # keeps only the noise above the crossover, which integrates to a bounded angle.
    drift_gyro = np.abs(np.cumsum(raw) * dt).max()
    angle = np.cumsum(errs) * dt
    n = noise * math.sqrt(2 * dt)                        # the gyro's one-sided density [rad/s/√Hz]
    assert angle.std() == pytest.approx(n / (2 * math.sqrt(100.0)), rel=0.3)   # an OU angle: N/(2√k)
    assert np.abs(angle - angle.mean()).max() < 0.1 * drift_gyro, (angle.std(), drift_gyro)
