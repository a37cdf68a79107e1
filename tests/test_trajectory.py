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
