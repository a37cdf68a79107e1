"""The notch law: its frequency response (against scipy's of the same coefficients and the
analytic depth), its steady state, and the rate loop that carries it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from turretd.control.notch import Notch
from turretd.control.rate_loop import RatePI

T = 1e-3


def test_the_notch_takes_its_depth_out_at_its_centre_and_passes_the_rest():
    n = Notch(150.0, 75.0, 20.0, T)
    b, a = n.coefficients
    w, h = signal.freqz(b, a, worN=[2 * math.pi * f * T for f in (5.0, 150.0, 450.0)])
    assert 20 * math.log10(abs(h[1])) == pytest.approx(-20.0, abs=1e-6)
    assert abs(h[0]) == pytest.approx(1.0, abs=0.01) and abs(h[2]) == pytest.approx(1.0, abs=0.05)
    assert n.response(150.0) == pytest.approx(complex(h[1]), abs=1e-12)
    # the band at half the depth in dB (−10 dB): about the width (the bilinear map narrows it
    # toward Nyquist: 63 Hz for 75 at 150 Hz and 1 kHz)
    f = np.linspace(60, 300, 2401)
    _, hh = signal.freqz(b, a, worN=2 * math.pi * f * T)
    inside = f[20 * np.log10(np.abs(hh)) < -10.0]
    assert 0.75 * 75.0 < inside.max() - inside.min() < 1.05 * 75.0


def test_a_sine_at_the_centre_comes_out_a_tenth_and_a_constant_unchanged():
    n = Notch(150.0, 75.0, 20.0, T)
    t = np.arange(4000) * T
    y = np.array([n.update(math.sin(2 * math.pi * 150.0 * tk)) for tk in t])
    assert np.max(np.abs(y[2000:])) == pytest.approx(0.1, rel=0.05)
    n.reset(2.5)
    assert all(n.update(2.5) == pytest.approx(2.5) for _ in range(100))


@pytest.mark.parametrize("kwargs", [dict(f0_hz=600.0), dict(width_hz=400.0), dict(depth_db=0.0), dict(depth_db=80.0)])
def test_a_notch_outside_its_ranges_is_refused(kwargs):
    args = dict(f0_hz=150.0, width_hz=75.0, depth_db=20.0, period_s=T) | kwargs
    with pytest.raises(ValueError):
        Notch(**args)


def test_the_rate_loop_notches_its_output_within_its_limit():
    rl = RatePI(10.0, 0.0, 3.0, Notch(150.0, 75.0, 20.0, T))
    t = np.arange(3000) * T
    out = np.array([rl.update(0.01 * math.sin(2 * math.pi * 150.0 * tk), T) for tk in t])
    assert np.max(np.abs(out[1500:])) == pytest.approx(0.01, rel=0.1)   # 0.1 A in, a tenth out
    big = RatePI(100.0, 0.0, 3.0, Notch(150.0, 75.0, 20.0, T))
    assert all(abs(big.update(1.0, T)) <= 3.0 for _ in range(50))


def test_the_configured_notch_is_on_the_rate_loop_and_a_bad_one_fails_with_its_key_path():
    from turretd.cli.options import set_overrides
    from turretd.config.load import ConfigError, load_turret
    from turretd.config.overrides import override_turret
    from turretd.control.build import build_axis_controller
    cfg = override_turret(load_turret("geared-50kg"), set_overrides(["axes.el.control.rate.notch_hz=150"]))
    ctl = build_axis_controller(cfg.axes["el"], cfg.period_s)
    assert ctl.rate_loop.output_filter.f0_hz == 150.0 and ctl.rate_loop.output_filter.width_hz == 75.0
    assert build_axis_controller(cfg.axes["az"], cfg.period_s).rate_loop.output_filter is None
    with pytest.raises(ConfigError, match="axes.el.control.rate.notch_hz"):
        override_turret(cfg, set_overrides(["axes.el.control.rate.notch_hz=700"]))
    with pytest.raises(ConfigError, match="axes.el.control.rate.notch_width_hz"):
        override_turret(cfg, set_overrides(["axes.el.control.rate.notch_width_hz=400"]))


def test_the_notch_stops_a_lightly_damped_axis_ringing():
    from turretd.analysis.steptest import StepSpec, run_step
    from turretd.cli.options import set_overrides
    from turretd.config.load import load_turret
    from turretd.config.overrides import override_turret
    base = ["axes.el.mechanics.stiffness_n_m_rad=54000", "axes.el.mechanics.shaft_damping_n_m_s_rad=3"]
    spec = StepSpec(1e-3, 2.0, ("el",), 0.02)
    ringing = run_step(override_turret(load_turret("geared-50kg"), set_overrides(base)), spec).axes["el"].metrics
    notched = run_step(override_turret(load_turret("geared-50kg"), set_overrides(
        base + ["axes.el.control.rate.notch_hz=151.7"])), spec).axes["el"].metrics
    print(ringing.rms_effort_increment, notched.rms_effort_increment)   # pytest -s
    assert ringing.rms_effort_increment > 10 * notched.rms_effort_increment
    assert notched.overshoot_pct < 20
