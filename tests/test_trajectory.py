"""The reference generator: limits hold to the last cycle; retarget, jog and stop are smooth."""

import random

import pytest

from turretd.control.trajectory import ReferenceGenerator


def _run(g, dt=1e-3, limit=30.0):
    t, prev_rate, worst_a, worst_v = 0.0, g.rate, 0.0, 0.0
    while not g.done and t < limit:
        g.update(dt)
        t += dt
        worst_a = max(worst_a, abs(g.rate - prev_rate) / dt / g.accel_max)
        worst_v = max(worst_v, abs(g.rate) / g.rate_max)
        prev_rate = g.rate
    return t, worst_a, worst_v


def test_random_moves_respect_rate_and_acceleration_and_end_exactly():
    rng = random.Random(4)
    for _ in range(200):
        vm, am = rng.uniform(0.1, 3.0), rng.uniform(0.5, 20.0)
        dist = rng.uniform(-2, 2) * 10 ** rng.uniform(-5, 0)
        g = ReferenceGenerator(0.3, vm, am)
        g.move_to(0.3 + dist)
        t, a, v = _run(g)
        assert g.done and g.position == 0.3 + dist and g.rate == 0.0
        assert a <= 1 + 1e-9 and v <= 1 + 1e-9


def test_a_long_move_takes_the_trapezoid_time():
    g = ReferenceGenerator(0.0, 1.0, 2.0)
    g.move_to(1.0)
    t, _, _ = _run(g)
    assert t == pytest.approx(1.0 / 1.0 + 1.0 / 2.0, abs=3e-3)  # d/v + v/a


def test_retargeting_in_motion_and_a_tighter_per_move_limit():
    g = ReferenceGenerator(0.0, 2.0, 4.0)
    g.move_to(2.0)
    for _ in range(300):
        g.update(1e-3)
    g.move_to(-0.5, rate_max=0.5)  # reverse while moving: decelerates, then goes back
    prev = g.rate
    while not g.done:
        g.update(1e-3)
        assert abs(g.rate - prev) <= 4.0 * 1e-3 + 1e-12
        prev = g.rate
    assert g.position == -0.5


def test_jog_then_stop_decelerates_at_the_limit_and_holds():
    g = ReferenceGenerator(0.0, 1.0, 2.0)
    g.jog(0.8)
    for _ in range(1000):
        g.update(1e-3)
    assert g.rate == pytest.approx(0.8) and g.mode == "jog"
    g.stop()
    n = 0
    while g.mode != "hold":
        g.update(1e-3)
        n += 1
    assert n == pytest.approx(400, abs=2) and g.rate == 0.0


def test_limits_must_be_positive():
    with pytest.raises(ValueError):
        ReferenceGenerator(0.0, 0.0, 1.0)


def test_the_drive_limit_slows_the_speeding_up_only():
    from turretd.control.trajectory import ReferenceGenerator
    drive = lambda w: 5.0 - 4.0 * w   # noqa: E731  (rad/s²: less at speed, as a bridge against back-EMF)
    g = ReferenceGenerator(0.0, 2.0, 5.0, drive)
    g.move_to(10.0)
    dt = 1e-3
    rates = []
    for _ in range(3000):
        g.update(dt)
        rates.append(g.rate)
    accels = [(b - a) / dt for a, b in zip(rates, rates[1:])]
    for w, a in zip(rates, accels):
        assert a <= drive(w) + 1e-9                      # never faster than the drive allows
    assert 1.2 < rates[-1] <= 1.25 + 1e-6                # it approaches the speed the drive can hold (1.25)
    g2 = ReferenceGenerator(0.0, 2.0, 5.0, drive)
    g2.rebase(0.0, 1.0)
    g2.stop()
    g2.update(dt)
    assert g2.accel == pytest.approx(-5.0)               # slowing down: the acceleration limit alone


def test_a_60_degree_azimuth_move_stays_within_the_drive_with_the_limit_on(geared):
    import math

    import msgspec
    import numpy as np

    from turretd.analysis.steptest import StepSpec, run_step

    def move(limited: bool):
        az = geared.axes["az"]
        cfg = msgspec.structs.replace(geared, axes={**geared.axes, "az": msgspec.structs.replace(
            az, limits=msgspec.structs.replace(az.limits, drive_limited_accel=limited))})
        tr = run_step(cfg, StepSpec(math.radians(60), 2.5, ("az",), 1e-3, reference="move")).axes["az"]
        from turretd.control.build import feedforward_delay_cycles
        n = feedforward_delay_cycles(az, 1e-3)   # the feedback follows the reference of n cycles ago
        ref, pos = tr.reference_rad[:len(tr.reference_rad) - n], tr.position_rad[n:]
        return float(np.max(np.abs(ref - pos))), tr.move
    follow_on, on = move(True)
    follow_off, off = move(False)
    print(follow_on, on, follow_off, off)   # pytest -s
    assert follow_on < 1e-3 < 10e-3 < follow_off           # 18 mrad when the current saturated
    assert on["overshoot_rad"] < 0.1e-3
    assert on["time_optimal_s"] > off["time_optimal_s"]    # the profile the drive can follow is longer
