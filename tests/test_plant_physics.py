"""The plant against analytic answers: transfer function, signs, energy, friction."""

import math

import control
import numpy as np
import pytest

from plantsim.axis import CURRENT, VOLTAGE, AxisPlant
from turretd.config import load_motor
from turretd.config.schema import DriverConfig, MechanicsConfig

NO_LOAD = MechanicsConfig()
DT = 1e-4


def _plant(motor="A", mech=NO_LOAD, driver=DriverConfig(), limits=False):
    return AxisPlant(load_motor(motor), mech, driver, DT, limits)


@pytest.mark.parametrize("motor", ["A", "B", "C"])
def test_voltage_step_matches_the_analytic_transfer_function(motor):
    m = load_motor(motor)
    R, L, ke, kt, J, B = (m.resistance_ohm, m.inductance_h, m.back_emf_v_s_rad,
                          m.torque_constant_n_m_a, m.inertia_kg_m2, m.damping_n_m_s_rad)
    # ω/u = Kt / ((L s + R)(J s + B) + Kt ke); with B = 0 this is eq. 14.
    g = control.tf([kt], np.polyadd(np.polymul([L, R], [J, B]), [kt * ke]))
    n = 2000
    t = np.arange(n + 1) * DT
    _, w_ref = control.forced_response(g, t, 2.0 * np.ones_like(t))
    plant = _plant(motor)
    w = [0.0]
    for _ in range(n):
        plant.advance(VOLTAGE, 2.0, 1)
        w.append(plant.rate_rad_s)
    np.testing.assert_allclose(w, w_ref, rtol=1e-6, atol=1e-9 * abs(w_ref[-1]))
    # Position is the integral of rate.
    theta = np.concatenate([[0.0], np.cumsum((np.array(w[1:]) + np.array(w[:-1])) / 2 * DT)])
    assert plant.position_rad == pytest.approx(theta[-1], rel=1e-4)


def test_eq14_time_constants_are_those_of_the_paper():
    from turretd.control.motor_model import MotorModel
    m = MotorModel.from_config(load_motor("A"), NO_LOAD)
    assert m.tm_s == pytest.approx(6.65 * 0.66e-5 / (0.0841 * 0.0869))
    assert m.ts_s == pytest.approx(1.15e-3 / 6.65)
    assert 5e-3 < m.tm_s < 7e-3  # "settles a step in milliseconds" (notes/paper.md)


def test_positive_voltage_moves_positive_and_reaches_the_dc_speed():
    p = _plant()
    p.advance(VOLTAGE, 5.0, 20000)  # 2 s, hundreds of Tm
    m = load_motor("A")
    w_dc = 5.0 * m.torque_constant_n_m_a / (m.torque_constant_n_m_a * m.back_emf_v_s_rad
                                            + m.resistance_ohm * m.damping_n_m_s_rad)
    assert p.rate_rad_s == pytest.approx(w_dc, rel=1e-9)
    assert p.position_rad > 0
    p2 = _plant()
    p2.advance(VOLTAGE, -5.0, 20000)
    assert p2.rate_rad_s == pytest.approx(-w_dc, rel=1e-9)


def test_stored_energy_never_grows_without_input():
    mech = MechanicsConfig(gear_ratio=10, load_inertia_kg_m2=1e-3, coulomb_friction_n_m=0.01,
                           viscous_friction_n_m_s_rad=1e-3)
    p = _plant(mech=mech)
    p.w, p.i = 200.0, 0.5
    J = p.model.inertia_kg_m2
    L = load_motor("A").inductance_h
    energy = 0.5 * J * p.w**2 + 0.5 * L * p.i**2
    for _ in range(5000):
        p.advance(VOLTAGE, 0.0, 1)
        e = 0.5 * J * p.w**2 + 0.5 * L * p.i**2
        assert e <= energy * (1 + 1e-12)
        energy = e
    assert p.w == 0.0  # Coulomb friction brings it to rest, exactly


def test_stiction_holds_below_the_friction_torque_and_breaks_above():
    mech = MechanicsConfig(gear_ratio=1, coulomb_friction_n_m=0.05)
    drv = DriverConfig(current_limit_a=10, voltage_limit_v=100)
    p = AxisPlant(load_motor("A"), mech, drv, DT, True)
    i_hold = 0.9 * 0.05 / 0.0869
    p.advance(CURRENT, i_hold, 5000)
    assert p.position_rad == 0.0 and p.rate_rad_s == 0.0
    assert p.i == pytest.approx(i_hold, rel=1e-3)  # the current loop still tracks
    p.advance(CURRENT, 1.2 * 0.05 / 0.0869, 5000)
    assert p.rate_rad_s > 0 and p.position_rad > 0


def test_current_loop_tracks_and_obeys_its_limits():
    drv = DriverConfig(current_limit_a=1.0, voltage_limit_v=12.0)
    p = AxisPlant(load_motor("A"), MechanicsConfig(gear_ratio=100, load_inertia_kg_m2=3.0), drv, DT, True)
    p.advance(CURRENT, 0.5, 200)  # 20 ms: ten current-loop time constants
    assert p.i == pytest.approx(0.5, rel=1e-2)
    p.advance(CURRENT, 50.0, 2000)  # asks for 50 A: clamped to 1 A
    assert p.i == pytest.approx(1.0, rel=1e-2)
    assert abs(p.v) <= 12.0


def test_voltage_limit_clamps_and_no_limits_removes_it():
    p = AxisPlant(load_motor("A"), NO_LOAD, DriverConfig(voltage_limit_v=6.0), DT, True)
    p.advance(VOLTAGE, 100.0, 10)
    assert p.v == 6.0
    q = AxisPlant(load_motor("A"), NO_LOAD, DriverConfig(voltage_limit_v=6.0), DT, False)
    q.advance(VOLTAGE, 100.0, 10)
    assert q.v == 100.0


def test_unbalance_pulls_an_unpowered_elevation_axis_down():
    mech = MechanicsConfig(gear_ratio=10, load_inertia_kg_m2=0.1, unbalance_torque_n_m=0.5)
    p = _plant(mech=mech)
    p.advance(CURRENT, 0.0, 2000)
    assert p.position_rad < 0


def test_base_acceleration_turns_an_unpowered_axis_the_other_way():
    mech = MechanicsConfig(gear_ratio=10, load_inertia_kg_m2=0.1)
    p = _plant(mech=mech)
    p.advance(CURRENT, 0.0, 1000, base_accel_rad_s2=1.0)
    assert p.rate_rad_s < 0
    # Direct drive, no friction, zero current: the load keeps its inertial orientation.
    d = _plant(mech=MechanicsConfig(load_inertia_kg_m2=0.01))
    d.advance(CURRENT, 0.0, 1000, base_accel_rad_s2=1.0)
    assert d.rate_rad_s == pytest.approx(-0.1, rel=2e-2)


def test_reflected_load_follows_the_gear_ratio_squared():
    from turretd.control.motor_model import MotorModel
    m = MotorModel.from_config(load_motor("A"), MechanicsConfig(gear_ratio=100, load_inertia_kg_m2=3.0))
    assert m.inertia_kg_m2 == pytest.approx(0.66e-5 + 3.0 / 1e4)
    p = AxisPlant(load_motor("A"), MechanicsConfig(gear_ratio=100), DriverConfig(), DT, False)
    p.advance(VOLTAGE, 5.0, 1000)
    assert p.position_rad == pytest.approx(p.th / 100)
    assert math.isclose(p.rate_rad_s, p.w / 100)


def test_compiled_and_python_substeps_agree():
    from plantsim import substeps as sub
    if not sub.JIT:
        pytest.skip("numba is not installed (or TURRETD_NO_JIT is set): only the Python path runs")
    mech = MechanicsConfig(gear_ratio=100, load_inertia_kg_m2=3.0, coulomb_friction_n_m=2.0,
                           viscous_friction_n_m_s_rad=0.5)
    p = AxisPlant(load_motor("A"), mech, DriverConfig(), DT, True)
    rng = np.random.default_rng(5)
    sa = sb = (0.0, 0.0, 0.0, 0.0, 0.0)
    for k in range(3000):
        mode = k // 1000 != 1
        cmd = float(rng.normal(0, 2.0 if mode else 20.0))
        tau = float(rng.normal(0, 1e-3))
        sa = sub.substeps(*sa, mode, cmd, 10, tau, p.coulomb_motor_n_m, p._params)
        sb = sub.python_substeps(*sb, mode, cmd, 10, tau, p.coulomb_motor_n_m, p._params)
        np.testing.assert_allclose(sa, sb, rtol=1e-9, atol=1e-12)


def test_holding_brake_holds_the_unbalanced_axis_and_releases():
    mech = MechanicsConfig(gear_ratio=100, load_inertia_kg_m2=0.6, coulomb_friction_n_m=1.0,
                           unbalance_torque_n_m=1.5, brake_torque_n_m=5.0)
    p = AxisPlant(load_motor("A"), mech, DriverConfig(), DT, True)
    p.advance(CURRENT, 0.0, 20000, braked=True)
    assert p.position_rad == 0.0
    p.advance(CURRENT, 0.0, 20000, braked=False)
    assert p.position_rad < -0.01  # without the brake, friction alone cannot hold it
