"""The online inertia estimate (recursive least squares of the torque balance), the rate loop
it scales, and a payload that changes mid-run against fixed gains (in simulated time)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.protocol import DriveMode
from plantsim.axis import AxisPlant
from turretd.analysis.payload import PayloadSpec, load_inertia_total, payload_report
from turretd.config.load import load_turret
from turretd.config.overrides import override_turret
from turretd.cli.options import set_overrides
from turretd.control.build import build_axis_controller
from turretd.control.inertia_estimate import InertiaAdaptation, InertiaRLS
from turretd.control.rate_loop import RatePI

DT = 1e-3
NKT = 8.69


def balance(j, b, c, tu, t):
    """A motion with a known torque balance: rate, angle, acceleration and the current."""
    w = 0.8 * np.sin(2 * math.pi * 0.7 * t) + 0.3 * np.sin(2 * math.pi * 3.1 * t + 1.0)
    a = 0.8 * 2 * math.pi * 0.7 * np.cos(2 * math.pi * 0.7 * t) + 0.3 * 2 * math.pi * 3.1 * np.cos(2 * math.pi * 3.1 * t + 1.0)
    th = np.cumsum(w) * DT
    i = (j * a + b * w + c * np.sign(w) + tu * np.cos(th)) / NKT
    return i, w, th


def test_the_estimate_finds_the_torque_balance_of_a_known_motion():
    t = np.arange(0, 20, DT)
    i, w, th = balance(4.5, 0.5, 2.0, 1.5, t)
    est = InertiaRLS(3.0, 0.5, 1.0, 0.0, NKT, DT)   # starts a third low, friction and unbalance wrong
    for k in range(len(t)):
        est.update(float(i[k]), float(w[k]), float(th[k]))
    assert est.updates > 0.3 * len(t)
    assert est.inertia_kg_m2 == pytest.approx(4.5, rel=0.02)
    assert est.coulomb_n_m == pytest.approx(2.0, rel=0.1)
    assert est.unbalance_n_m == pytest.approx(1.5, rel=0.1)


def test_at_rest_and_at_constant_rate_the_estimate_does_not_move():
    est = InertiaRLS(3.0, 0.5, 2.0, 0.0, NKT, DT)
    rng = np.random.default_rng(1)
    for k in range(5000):   # holding, with noise on the rate and a current that is not J·α
        est.update(0.3 + 0.05 * rng.standard_normal(), 1e-3 * rng.standard_normal(), 0.0)
    assert est.updates == 0
    assert est.inertia_kg_m2 == 3.0
    est = InertiaRLS(3.0, 0.5, 2.0, 0.0, NKT, DT)
    for k in range(5000):   # at a constant rate (the filters start on their first sample)
        est.update(0.4, 1.0, k * DT)
    assert est.updates == 0
    assert est.inertia_kg_m2 == 3.0


def test_a_saturated_rate_loop_is_not_estimated_from_and_the_estimate_stays_within_its_bounds():
    t = np.arange(0, 5, DT)
    i, w, th = balance(30.0, 0.5, 2.0, 0.0, t)   # ten times the configured inertia
    est = InertiaRLS(3.0, 0.5, 2.0, 0.0, NKT, DT, ratio_bounds=(0.5, 3.0))
    for k in range(len(t)):
        est.update(float(i[k]), float(w[k]), float(th[k]), saturated=True)
    assert est.updates == 0
    for k in range(len(t)):
        est.update(float(i[k]), float(w[k]), float(th[k]))
    assert est.inertia_kg_m2 == pytest.approx(9.0)   # held at 3x


def test_the_rate_loop_gains_and_the_feedforward_follow_the_estimate():
    t = np.arange(0, 10, DT)
    i, w, th = balance(6.0, 0.5, 2.0, 0.0, t)
    rl = RatePI(30.0, 450.0, 3.0)
    ad = InertiaAdaptation(InertiaRLS(3.0, 0.5, 2.0, 0.0, NKT, DT), rl, 3.0)
    for k in range(len(t)):
        ad.observe(float(i[k]), float(w[k]), float(th[k]))
    r = ad.inertia_kg_m2 / 3.0
    assert r == pytest.approx(2.0, rel=0.02)
    assert rl.kp == pytest.approx(30.0 * r) and rl.ki == pytest.approx(450.0 * r)
    assert ad.current(5.0) == pytest.approx(ad.inertia_kg_m2 * 5.0 / NKT)


def test_a_payload_changed_in_the_plant_is_that_payload_from_then_on():
    cfg = load_turret("geared-50kg")
    a = cfg.axes["az"]
    changed = AxisPlant(a.motor, a.mechanics, a.driver, 1e-4)
    changed.set_load_inertia(4.5)
    import msgspec
    fresh = AxisPlant(a.motor, msgspec.structs.replace(a.mechanics, load_inertia_kg_m2=4.5), a.driver, 1e-4)
    for p in (changed, fresh):
        for _ in range(200):
            p.advance(DriveMode.CURRENT, 2.5, 10)
    assert changed.rate_rad_s == pytest.approx(fresh.rate_rad_s, rel=1e-12)
    assert changed.position_rad == pytest.approx(fresh.position_rad, rel=1e-12)
    assert changed.rate_rad_s != 0.0
    with pytest.raises(ValueError):
        changed.set_load_inertia(-1.0)


def test_adaptation_is_built_only_where_configured():
    cfg = load_turret("geared-50kg")
    assert build_axis_controller(cfg.axes["az"], cfg.period_s).adaptation is None
    on = override_turret(cfg, set_overrides(["axes.az.control.inertia_adaptation.enabled=true"]))
    ctl = build_axis_controller(on.axes["az"], cfg.period_s)
    assert ctl.adaptation is not None and ctl.inertia_feedforward is ctl.adaptation


# The presets' position law is designed on their rate loops (turretd tune --rate-loop keep): it
# settles into 0.1 mrad, so that settling measures the payload and not a creep; the cascade
# anti-windup (on by default) keeps the first, current-limited move after the change from
# winding the position integral up.


@pytest.fixture(scope="module")
def heavier():
    cfg = load_turret("geared-50kg")
    return cfg, payload_report(cfg, PayloadSpec(("az", "el"), scale=1.5, moves_before=2, moves_after=4))


@pytest.mark.parametrize("axis", ["az", "el"])
def test_after_a_heavier_payload_the_adaptive_loop_settles_as_before_and_fixed_gains_do_not(heavier, axis):
    cfg, rep = heavier
    a = rep["axes"][axis]
    truth = load_inertia_total(cfg, axis, 1.5)
    assert a["inertia_after_kg_m2"] == pytest.approx(truth)
    ad, fixed = a["adaptive"], a["fixed"]
    assert ad["moves"][-1]["inertia_estimate_kg_m2"] == pytest.approx(truth, rel=0.03)
    assert fixed["moves"][-1]["inertia_estimate_kg_m2"] is None
    # from the second move after the change: within 1.3x of the nominal settling, ≤ 1 % overshoot
    assert ad["after_settling_max_from_second_ratio"] <= 1.3
    assert ad["after_overshoot_max_pct"] <= 1.0
    # the same moves with fixed gains settle slower than the adaptive loop
    assert fixed["after_settling_max_from_second_s"] is None or (
        fixed["after_settling_max_from_second_s"] > 1.2 * ad["after_settling_max_from_second_s"])


def test_a_lighter_payload_is_found_too():
    cfg = load_turret("geared-50kg")
    rep = payload_report(cfg, PayloadSpec(("az",), scale=0.7, moves_before=2, moves_after=3))
    a = rep["axes"]["az"]
    assert a["adaptive"]["moves"][-1]["inertia_estimate_kg_m2"] == pytest.approx(load_inertia_total(cfg, "az", 0.7), rel=0.03)
    assert a["adaptive"]["after_settling_max_from_second_ratio"] <= 1.3


def test_the_cli_prints_both_loops_and_refuses_what_it_cannot_run():
    from click.testing import CliRunner

    from turretd.cli.main import cli
    r = CliRunner().invoke(cli, ["adapt", "--offline", "--axis", "el", "--moves-before", "1", "--moves-after", "2",
                                 "--json"] )
    assert r.exit_code == 0, r.output
    import json
    out = json.loads(r.output)
    assert set(out["axes"]) == {"el"} and len(out["axes"]["el"]["adaptive"]["moves"]) == 3
    r = CliRunner().invoke(cli, ["adapt", "--axis", "el"])
    assert r.exit_code != 0 and "--offline" in r.output
    r = CliRunner().invoke(cli, ["adapt", "--offline", "--axis", "roll"])
    assert r.exit_code != 0 and "no axis 'roll'" in r.output
    r = CliRunner().invoke(cli, ["adapt", "--offline", "--turret", "paper-bare"])
    assert r.exit_code != 0 and "cascade" in r.output


def test_the_cascade_anti_windup_holds_the_position_integral_while_the_current_is_at_its_limit():
    from turretd.control.kalman import KalmanSettings
    from turretd.control.kalman_pi import KalmanPI
    from turretd.control.pid import PID
    for law in (KalmanPI(10.0, 0.01, DT, KalmanSettings(10.0, 1e-5)), PID(10.0, 0.01, 0.0, DT)):
        law.inner_limit = 1.0
        for _ in range(100):
            law.update(0.01, 0.0, DT)      # error toward the limit: no integration
        assert law._sum == 0.0
        law.inner_limit = 0.0
        for _ in range(100):
            law.update(0.01, 0.0, DT)
        held = law._sum
        assert held > 0
        law.inner_limit = 1.0
        for _ in range(10):
            law.update(-0.01, 0.0, DT)     # away from the limit: integrates
        assert law._sum < held


def test_the_axis_sets_the_inner_limit_from_its_rate_loop_unless_configured_off():
    cfg = load_turret("geared-50kg")
    off = override_turret(cfg, set_overrides(["axes.az.control.inner_anti_windup=false"]))
    for c, expect in ((off, False), (cfg, True)):
        ctl = build_axis_controller(c.axes["az"], c.period_s)
        assert ctl.inner_anti_windup is expect
        for _ in range(50):
            ctl.update(1.0, 0.0, 0.0, c.period_s)   # a 1 rad step saturates the current
        assert ctl.rate_loop.saturated
        assert (ctl.law.inner_limit == 1.0) is expect


def test_a_gap_in_the_controller_s_running_does_not_read_as_an_acceleration():
    """Disabled mid-move (or a stop ramp, or a LOS mode driving the rate loop): the filters
    restart instead of seeing the jump from the last moving sample to rest."""
    cfg = override_turret(load_turret("geared-50kg"), set_overrides(["axes.az.control.inertia_adaptation.enabled=true"]))
    for gap in ("reset", "other driver"):
        ctl = build_axis_controller(cfg.axes["az"], cfg.period_s)
        ad = ctl.adaptation
        for k in range(200):          # moving at 1.15 rad/s, steadily
            ctl.update(k * 1.15e-3 + 0.01, k * 1.15e-3, 1.15, cfg.period_s, 1.15)
        before, j = ad.estimator.updates, ad.inertia_kg_m2
        if gap == "reset":
            ctl.reset()
        else:
            ctl.rate_loop.update(0.0, cfg.period_s)      # a stop ramp drove it to 0 A
            ctl.rate_loop.output = 0.0
        for _ in range(200):          # then at rest, no current
            ctl.update(0.2, 0.2, 0.0, cfg.period_s)
        assert ad.estimator.updates == before, gap
        assert ad.inertia_kg_m2 == j


@pytest.mark.parametrize("sets,key", [
    (["axes.az.control.inertia_adaptation.enabled=true", "axes.az.control.inertia_adaptation.filter_hz=300"],
     "axes.az.control.inertia_adaptation.filter_hz"),
    (["axes.az.control.inertia_adaptation.enabled=true", "axes.az.control.controller=adaptive"],
     "axes.az.control.inertia_adaptation.enabled"),
    (["axes.az.control.rate.notch_width_hz=40"], "axes.az.control.rate.notch_width_hz")])
def test_a_bad_adaptation_or_notch_setting_fails_at_load_with_its_key_path(sets, key):
    from turretd.config.load import ConfigError
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        override_turret(load_turret("geared-50kg"), set_overrides(sets))
