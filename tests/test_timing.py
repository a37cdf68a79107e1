"""The deadline policy in simulated time: a fixed grid, no drift, skip-ahead on overrun."""

import pytest

from turretd.timing import DeadlineTimer


class FakeClock:
    def __init__(self):
        self.now = 1_000_000
        self.delays = {}  # wake index -> extra ns of lateness

    def __call__(self):
        return self.now

    def sleep_until(self, deadline):
        self.now = max(self.now, deadline)


def test_deadlines_are_on_a_fixed_grid_without_drift():
    c = FakeClock()
    t = DeadlineTimer(1e-3, clock=c, sleep_until=c.sleep_until)
    for k in range(1, 1001):
        w = t.wait()
        assert w.deadline_ns == 1_000_000 + k * 1_000_000
        c.now += 300_000  # each cycle computes for 0.3 ms
    assert t.missed_total == 0


def test_lateness_is_reported_and_does_not_shift_the_grid():
    c = FakeClock()
    t = DeadlineTimer(1e-3, clock=c, sleep_until=lambda d: setattr(c, "now", d + 40_000))
    w = t.wait()
    assert w.lateness_ns == 40_000
    assert t.wait().deadline_ns == 1_000_000 + 2_000_000


def test_an_overrun_skips_the_missed_deadlines():
    c = FakeClock()
    t = DeadlineTimer(1e-3, clock=c, sleep_until=c.sleep_until)
    t.wait()
    c.now += 3_500_000  # a 3.5 ms stall (a hypervisor hiccup)
    w = t.wait()
    assert w.missed == 2 and t.missed_total == 2
    nxt = t.wait()
    assert nxt.deadline_ns > w.woke_ns  # the next deadline is in the future, not chased
    assert nxt.index == w.index + w.missed + 1


def test_real_clock_sleeps_to_an_absolute_deadline():
    import time
    t = DeadlineTimer(2e-3)
    w = t.wait()
    assert w.woke_ns >= w.deadline_ns  # never early
    assert w.deadline_ns == t.t0_ns + 2_000_000
    assert time.monotonic_ns() >= w.deadline_ns


def test_period_must_be_positive():
    with pytest.raises(ValueError):
        DeadlineTimer(0.0)
