"""The position law's approach limit: a rate command no larger than √(2·a·|e|), so a large raw
step closes at the axis's acceleration limit instead of overshooting (offline, simulated time)."""

from __future__ import annotations

import math

import pytest

from turretd.analysis.steptest import StepSpec, run_step
from turretd.cli.options import set_overrides
from turretd.config.load import load_turret
from turretd.config.overrides import override_turret
from turretd.control.build import build_axis_controller


@pytest.fixture(scope="module")
def geared():
    return load_turret("geared-50kg")


def _step(cfg, deg, on: bool):
    cfg = override_turret(cfg, set_overrides([f"axes.{a}.control.approach_limit={'true' if on else 'false'}"
                                              for a in ("az", "el")]))
    return run_step(cfg, StepSpec(math.radians(deg), 3.0, ("az", "el"), 0.02))


def test_a_large_raw_step_closes_without_overshoot_and_without_the_limit_it_overshoots(geared):
    on, off = _step(geared, 5.0, True), _step(geared, 5.0, False)
    for axis in ("az", "el"):
        m_on, m_off = on.axes[axis].metrics, off.axes[axis].metrics
        print(axis, m_on.overshoot_pct, m_on.settling_time_s, m_off.overshoot_pct, m_off.settling_time_s)  # -s
        assert m_on.overshoot_pct < 1.0
        assert m_off.overshoot_pct > 3 * m_on.overshoot_pct


def test_a_small_error_is_left_to_the_linear_law(geared):
    ctl = build_axis_controller(geared.axes["az"], geared.period_s)
    a, kp = geared.axes["az"].limits.accel_max_rad_s2, ctl.law.kp
    e = 0.5 * 2 * a / kp ** 2          # half the error where √(2·a·e) meets kP·e
    ctl.update(e, 0.0, 0.0, geared.period_s)
    assert not ctl.law.saturated
    ctl2 = build_axis_controller(geared.axes["az"], geared.period_s)
    ctl2.update(0.1, 0.0, 0.0, geared.period_s)   # 0.1 rad: limited to √(2·5·0.1) = 1 rad/s
    assert ctl2.law.saturated and ctl2.position_output == pytest.approx(math.sqrt(2 * a * 0.1))
