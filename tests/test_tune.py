"""``turretd tune --offline``: gains designed from the identified model for 45° and 8 dB,
a step predicted on the linear model and measured on the simulator beside the turret file's
gains (simulated time)."""

import json
import math
import tomllib

import numpy as np
import pytest
from click.testing import CliRunner

from turretd.analysis import tune as T
from turretd.analysis.identify import configured_mechanics
from turretd.cli.main import cli
from turretd.config.overrides import override_turret, parse_set


def test_the_margins_of_an_integrator_with_dead_time_are_the_textbook_ones():
    wc, tau = 10.0, 0.02
    w = np.geomspace(0.01, 1e4, 200_000)
    L = wc / (1j * w) * np.exp(-1j * w * tau)
    pm, gm, w_cross = T.margins(L, w)
    assert pm == pytest.approx(90 - math.degrees(wc * tau), abs=0.05)
    assert gm == pytest.approx(-20 * math.log10(2 * tau * wc / math.pi), abs=0.05)
    assert w_cross == pytest.approx(wc, rel=1e-3)


@pytest.fixture(scope="module")
def designed(geared_module):
    out = {}
    for axis in ("az", "el"):
        m = configured_mechanics(geared_module, axis)
        model = T.loop_model(geared_module, axis, m["inertia_kg_m2"], m["viscous_n_m_s_rad"], 1.0)
        out[axis] = (model, T.tune(model))
    return out


@pytest.fixture(scope="module")
def geared_module():
    from turretd.config.load import load_turret
    return load_turret("geared-50kg")


@pytest.mark.parametrize("axis", ["az", "el"])
def test_the_design_has_its_margins_and_the_most_bandwidth_they_allow(designed, axis):
    model, t = designed[axis]
    assert t.rate_margins[0] >= 45 and t.rate_margins[1] >= 8
    assert t.position_margins[0] >= 45 and t.position_margins[1] >= 8
    # 10 % more rate-loop bandwidth breaks a margin: the design is at the edge, not timid
    kp, ki = T.rate_design(model, 2 * math.pi * t.rate_bandwidth_hz * 1.1)
    w = T._grid(model)
    pm, gm, _ = T.margins(T.rate_loop(model, kp, ki, w), w)
    assert pm < 45 or gm < 8


@pytest.mark.parametrize("axis", ["az", "el"])
def test_a_small_step_on_the_simulator_is_the_predicted_one(designed, geared_module, axis):
    """The linear model's step against the simulator's, with the friction the plant has and
    the loop does not model, and without the friction fed forward: on the commanded rate it
    brakes an overshoot beside the plant's own friction (the preset's measures about half
    the predicted overshoot), a nonlinearity the linear model leaves out."""
    model, t = designed[axis]
    amp, band = 1e-3, 5e-5
    predicted = T.predicted_step(model, t, amp, 2.0, band)
    plain = override_turret(geared_module, [parse_set(f"axes.{axis}.control.friction_feedforward=false")])
    measured = T.measured_step(T.with_tuning(plain, axis, t), axis, amp, 2.0, band, "step")
    print(axis, predicted, measured)   # pytest -s
    assert 0.6 < measured["overshoot_rad"] / predicted["overshoot_rad"] < 1.4


@pytest.mark.parametrize("axis", ["az", "el"])
def test_the_designed_gains_end_a_move_nearer_its_target_than_a_hand_tuning(designed, geared_module, axis):
    _, t = designed[axis]
    amp = math.radians(1.0)
    tuned = T.measured_step(T.with_tuning(geared_module, axis, t), axis, amp, 3.0, 1e-4, "move")
    hand = T.measured_step(override_turret(geared_module, [parse_set(f"axes.{axis}.control.cascade.{k}")
                                                           for k in ("kp=12", "ki=2e-4")]),
                           axis, amp, 3.0, 1e-4, "move")   # the presets' former hand tuning
    print(axis, "tuned", tuned, "hand", hand)   # pytest -s
    assert tuned["end_error_rad"] < 0.05e-3 and tuned["end_error_rad"] < 0.5 * hand["end_error_rad"]
    assert tuned["overshoot_rad"] < 0.1e-3
    # the price, measured beside it: more current noise from the higher rate-loop gain
    assert tuned["rms_effort_increment_a"] > hand["rms_effort_increment_a"]


def test_the_cli_prints_the_design_beside_the_configured_gains_and_writes_them(tmp_path, geared_module):
    res = CliRunner().invoke(cli, ["tune", "--offline", "--axis", "el", "--json", "--write", str(tmp_path / "el.toml")],
                             catch_exceptions=False)
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    assert {"kp", "ki", "rate_bandwidth_hz", "phase_margin_deg", "gain_margin_db", "bandwidth_hz",
            "predicted_step", "measured_step", "measured_move", "configured"} <= set(d)
    assert d["phase_margin_deg"] >= 45 and d["gain_margin_db"] >= 8
    control = tomllib.loads((tmp_path / "el.toml").read_text())["axes"]["el"]["control"]
    applied = override_turret(geared_module, [
        parse_set(f"axes.el.control.rate.bandwidth_hz={control['rate']['bandwidth_hz']}"),
        parse_set(f"axes.el.control.cascade.kp={control['cascade']['kp']}"),
        parse_set(f"axes.el.control.cascade.ki={control['cascade']['ki']}")])
    assert applied.axes["el"].control.cascade.kp == pytest.approx(d["kp"], rel=1e-3)
    res = CliRunner().invoke(cli, ["tune", "--axis", "az", "--endpoint", "tcp/127.0.0.1:9"])
    assert res.exit_code == 2 and "cannot reach a daemon" in res.output   # live: through the daemon
    res = CliRunner().invoke(cli, ["tune", "--offline", "--axis", "az", "--apply"])
    assert res.exit_code == 2 and "are for the live daemon" in res.output
    res = CliRunner().invoke(cli, ["tune", "--offline", "--turret", "paper-bare", "--axis", "az"])
    assert res.exit_code == 1 and "runs the 'paper' structure" in res.output
    res = CliRunner().invoke(cli, ["tune", "--offline", "--axis", "az", "--write", str(tmp_path / "no" / "az.toml")])
    assert res.exit_code == 1 and "cannot write" in res.output and "No such file or directory" in res.output


def test_keeping_the_rate_loop_designs_the_position_law_alone_and_keeps_the_current_noise(tmp_path, geared_module):
    from turretd.daemon.validate import kp_max
    res = CliRunner().invoke(cli, ["tune", "--offline", "--axis", "az", "--rate-loop", "keep", "--json",
                                   "--write", str(tmp_path / "az.toml")], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    c = d["configured"]
    assert d["rate_loop"] == "keep"
    assert d["rate_kp_a_per_rad_s"] == pytest.approx(c["rate_kp_a_per_rad_s"])
    assert d["phase_margin_deg"] >= 45 and d["gain_margin_db"] >= 8
    assert d["kp"] <= kp_max(geared_module.axes["az"])   # a kP the daemon would take as a command
    # the current noise is the configured rate loop's
    assert d["measured_move"]["rms_effort_increment_a"] == pytest.approx(
        c["measured_move"]["rms_effort_increment_a"], rel=0.1)
    text = (tmp_path / "az.toml").read_text()
    control = tomllib.loads(text)["axes"]["az"]["control"]
    assert "rate" not in control and set(control["cascade"]) == {"kp", "ki"}


def test_a_rate_loop_without_its_margins_is_not_kept(designed):
    model, _ = designed["el"]
    with pytest.raises(ValueError, match="configured rate loop has"):
        T.tune(model, rate_gains=T.rate_design(model, 2 * math.pi * 150.0))


def test_a_resonance_gets_a_notch_and_the_design_its_margins_with_it(tmp_path, geared_module):
    sets = ["--set", "axes.el.mechanics.stiffness_n_m_rad=54000", "--set", "axes.el.mechanics.shaft_damping_n_m_s_rad=3"]
    res = CliRunner().invoke(cli, ["tune", "--offline", "--axis", "el", "--rate-loop", "keep", "--json",
                                   "--write", str(tmp_path / "el.toml"), *sets], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    c = d["configured"]
    assert d["identified"]["resonance_hz"] == pytest.approx(151.67, rel=0.03)
    assert d["notch"]["hz"] == pytest.approx(d["identified"]["resonance_hz"])
    assert d["rate_phase_margin_deg"] >= 45 and d["rate_gain_margin_db"] >= 8
    assert c["notch"] is None and c["rate_phase_margin_deg"] < 0      # the model says: it rings
    # and on the simulator: the notched loop is quiet and ends a move at its target
    assert d["measured_move"]["rms_effort_increment_a"] < 0.1 * c["measured_move"]["rms_effort_increment_a"]
    assert d["measured_move"]["end_error_rad"] < 0.05e-3
    rate = tomllib.loads((tmp_path / "el.toml").read_text())["axes"]["el"]["control"]["rate"]
    assert rate["notch_hz"] == pytest.approx(d["notch"]["hz"], rel=1e-3)


def test_every_crossing_counts_in_the_margins():
    w = np.geomspace(1, 1e4, 4000)
    s = 1j * w
    wr = 2 * math.pi * 150
    L = 60 / s * (wr * wr) / (s * s + 2 * 0.01 * wr * s + wr * wr)    # crossover at 60 rad/s, then a sharp peak
    pm, gm, wc = T.margins(L, w)
    assert wc == pytest.approx(60, rel=0.01)
    assert gm < 0 and pm < 0                                            # the peak crosses back above 1
