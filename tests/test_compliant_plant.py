"""The two-mass (compliant) axis of the simulator against the analytic two-mass transfer
function, and its backlash, Stribeck friction and configuration checks."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from drivers.protocol import DriveMode
from plantsim.axis import AxisPlant
from plantsim.compliant import compliant_substeps, python_compliant
from turretd.config.load import ConfigError, load_turret
from turretd.config.overrides import override_turret
from turretd.cli.options import set_overrides

K = 5.4e4      # N·m/rad
C = 20.0       # N·m·s/rad


def _axis(**mech):
    a = load_turret("geared-50kg").axes["az"]
    m = msgspec.structs.replace(a.mechanics, **{"stiffness_n_m_rad": K, "shaft_damping_n_m_s_rad": C,
                                                "coulomb_friction_n_m": 0.0, **mech})
    return a, AxisPlant(a.motor, m, a.driver, 1e-4, limits=False)


def analytic(a, m, w):
    """Load rate per N·Kt·i (the motor torque at the load), two masses, from the equations of
    motion in load coordinates: (Jm'·s + Bm' + Z)·Ωm − Z·ωl = u, (Jl·s + b + Z)·ωl = Z·Ωm."""
    n = m.gear_ratio
    s = 1j * w
    jm, bm = n * n * a.motor.inertia_kg_m2, n * n * a.motor.damping_n_m_s_rad
    z = m.shaft_damping_n_m_s_rad + m.stiffness_n_m_rad / s
    jl, b = m.load_inertia_kg_m2, m.viscous_friction_n_m_s_rad
    return z / ((jm * s + bm + z) * (jl * s + b + z) - z * z)


def _sine_response(plant, f_hz, amp_a=0.3, periods=12):
    """Drive the current with a sine; fit the current and the load rate at f over the last
    half of the run: their ratio (load rate per amp)."""
    dt_ctl = 1e-4
    n = int(round(periods / f_hz / dt_ctl))
    t = np.arange(n) * dt_ctl
    i, w = np.empty(n), np.empty(n)
    for k in range(n):
        plant.advance(DriveMode.CURRENT, amp_a * math.sin(2 * math.pi * f_hz * t[k]), 1)
        i[k], w[k] = plant.i, plant.rate_rad_s
    half = slice(n // 2, n)
    basis = np.column_stack([np.sin(2 * math.pi * f_hz * t[half]), np.cos(2 * math.pi * f_hz * t[half]),
                             np.ones(n - n // 2), t[half]])
    ci = np.linalg.lstsq(basis, i[half], rcond=None)[0]
    cw = np.linalg.lstsq(basis, w[half], rcond=None)[0]
    return complex(cw[0], cw[1]) / complex(ci[0], ci[1])


@pytest.mark.parametrize("f_hz", [3.0, 20.0, 80.0, 146.0, 300.0])
def test_the_frequency_response_is_the_two_mass_transfer_function(f_hz):
    a, plant = _axis()
    measured = _sine_response(plant, f_hz)
    nkt = a.mechanics.gear_ratio * a.motor.torque_constant_n_m_a
    expected = nkt * analytic(a, plant.mechanics, 2 * math.pi * f_hz)
    assert abs(measured) == pytest.approx(abs(expected), rel=0.03)
    assert math.degrees(abs(np.angle(measured / expected))) < 3.0


def test_the_resonance_is_where_the_two_masses_put_it():
    a, plant = _axis()
    m = plant.mechanics
    jm = m.gear_ratio ** 2 * a.motor.inertia_kg_m2
    f_res = math.sqrt(K * (jm + m.load_inertia_kg_m2) / (jm * m.load_inertia_kg_m2)) / (2 * math.pi)
    f = np.linspace(0.7 * f_res, 1.3 * f_res, 121)
    gain = np.abs(analytic(a, m, 2 * math.pi * f) * 2 * math.pi * f)    # the rigid body's 1/(J·s) taken out
    assert f[np.argmax(gain)] == pytest.approx(f_res, rel=0.03)   # the damping moves the peak a little
    # and the simulated axis rings there: more gain at the resonance than an octave below it
    _, p1 = _axis()
    _, p2 = _axis()
    assert abs(_sine_response(p1, f_res)) * f_res > 1.8 * abs(_sine_response(p2, f_res / 2)) * f_res / 2


def test_a_very_stiff_axis_is_the_rigid_one():
    a = load_turret("geared-50kg").axes["az"]
    rigid = AxisPlant(a.motor, a.mechanics, a.driver, 1e-4)
    stiff = AxisPlant(a.motor, msgspec.structs.replace(a.mechanics, stiffness_n_m_rad=1e6,
                                                       shaft_damping_n_m_s_rad=200.0), a.driver, 1e-4)
    for p in (rigid, stiff):
        for _ in range(300):
            p.advance(DriveMode.CURRENT, 2.8, 10)
    assert stiff.rate_rad_s == pytest.approx(rigid.rate_rad_s, rel=0.01)
    assert stiff.position_rad == pytest.approx(rigid.position_rad, rel=0.01)


def test_backlash_lets_the_motor_side_turn_through_the_play_before_the_load_follows():
    play = 2e-3
    a, plant = _axis(backlash_rad=play, coulomb_friction_n_m=1.0)
    nkt = a.mechanics.gear_ratio * a.motor.torque_constant_n_m_a
    hold = 0.05                                      # 0.43 N·m: below the friction, the load stays
    for _ in range(2000):
        plant.advance(DriveMode.CURRENT, hold, 1)    # the gear crosses half the play and presses
    assert abs(plant.position_rad) < 1e-4            # the flank's impact nudges it; then it sticks
    load0, motor0 = plant.position_rad, plant.motor_side_rad
    assert plant.rate_rad_s == 0.0
    assert motor0 - load0 == pytest.approx(play / 2 + hold * nkt / K, rel=0.05)
    moved_motor = None
    for _ in range(4000):                            # reverse: across the play to the other flank
        plant.advance(DriveMode.CURRENT, -0.3, 1)
        if abs(plant.position_rad - load0) > 1e-7:
            moved_motor = motor0 - plant.motor_side_rad
            break
    assert moved_motor is not None
    # the play, and the twist that the friction's breakaway and the holding torque put on the shaft
    assert moved_motor == pytest.approx(play + (hold * nkt + 1.0) / K, rel=0.05)


def test_stribeck_friction_holds_the_load_until_the_breakaway():
    fs, fc = 1.5, 2.0
    a, plant = _axis(coulomb_friction_n_m=fc, stribeck_n_m=fs)
    nkt = a.mechanics.gear_ratio * a.motor.torque_constant_n_m_a
    breakaway = None
    for k in range(1, 600):
        amps = k * 0.001                              # a slow ramp of the current
        plant.advance(DriveMode.CURRENT, amps, 10)
        if plant.rate_rad_s > 1e-4:
            breakaway = nkt * amps
            break
    assert breakaway is not None
    assert breakaway == pytest.approx(fc + fs, rel=0.1)    # not at the Coulomb level


def test_the_compiled_and_the_python_loops_agree():
    a, plant = _axis(backlash_rad=1e-3, coulomb_friction_n_m=1.0, stribeck_n_m=0.5)
    state = (0.1, 3.0, 0.02, 0.02, 0.0002, 1.0, 0.2)
    got = compliant_substeps(*state, True, 1.5, 100, 0.3, 0.0, plant._cparams)
    want = python_compliant(*state, True, 1.5, 100, 0.3, 0.0, plant._cparams)
    assert np.allclose(got, want, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("key", ["backlash_rad", "stribeck_n_m", "shaft_damping_n_m_s_rad"])
def test_compliance_options_without_a_stiffness_fail_with_their_key_path(key):
    with pytest.raises(ConfigError) as err:
        override_turret(load_turret("geared-50kg"), set_overrides([f"axes.el.mechanics.{key}=0.001"]))
    assert f"axes.el.mechanics.{key}" in str(err.value)
