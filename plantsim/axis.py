"""One turret axis: driver (current loop or voltage mode), motor, gear, load, friction.

The linear part (motor + reflected load + viscous friction) advances with the exact
zero-order-hold matrices of :mod:`plantsim.motor`; per integration step the nonlinear
parts are applied with their value at the start of the step:

* driver: in ``current`` mode a PI current loop at the physics rate, its output limited
  to the bridge voltage (PWM saturation) with conditional-integration anti-windup, its
  reference limited to the current limit; in ``voltage`` mode the commanded voltage,
  limited to the bridge voltage.
* holding brake: while engaged it adds its torque to the Coulomb friction;
* Coulomb friction (load side, reflected ``/N``): opposes motion; at rest it holds the
  axis (stiction) while the driving torque is within it; a step that would reverse the
  rate stops the axis at zero instead (friction does not drive).
* unbalance torque ``τu·cos(angle)`` (elevation) and the base's angular acceleration
  about the axis: ``(J_motor + J_load/N)·α_base`` at the motor shaft; both are held over
  one :meth:`AxisPlant.advance` call (one control period).

``limits=False`` removes the voltage and current limits (the paper's simulations).
"""

from __future__ import annotations

import math

import msgspec

from drivers.protocol import DriveMode
from turretd.config.schema import DriverConfig, MechanicsConfig, MotorConfig
from turretd.control.motor_model import MotorModel

from .compliant import compliant_substeps
from .motor import discretize
from .substeps import substeps

# The driver's two output modes, in the protocol's encoding (``DRV_CMD_a.MODE``); a bridge
# that is off is CURRENT with a zero command (and the brake engaged, where there is one).
VOLTAGE = DriveMode.VOLTAGE
CURRENT = DriveMode.CURRENT


class AxisPlant:
    """Physics of one axis. ``advance(mode, command, n_steps, base_accel)``."""

    def __init__(self, motor: MotorConfig, mech: MechanicsConfig, driver: DriverConfig,
                 physics_dt_s: float, limits: bool = True):
        self.dt = physics_dt_s
        self._motor, self._driver, self._limits = motor, driver, limits
        self.mechanics = mech
        self._configure(mech)
        self.reset()

    def _configure(self, mech: MechanicsConfig) -> None:
        motor, driver, limits, physics_dt_s = self._motor, self._driver, self._limits, self.dt
        self.model = MotorModel.from_config(motor, mech)
        m = self.model
        n = mech.gear_ratio
        self.gear_ratio = n
        a, b = m.matrices()
        ad, bd = discretize(a, b, physics_dt_s)
        self._ad = tuple(float(v) for v in ad.ravel())
        self._bd = tuple(float(v) for v in bd.ravel())
        # Electrical update with the rotor held still (stiction): di/dt = (u − R·i)/L.
        es = math.exp(-m.resistance_ohm / m.inductance_h * physics_dt_s)
        self._stuck = (es, (1.0 - es) / m.resistance_ohm)
        self.coulomb_motor_n_m = mech.coulomb_friction_n_m / n
        self.brake_motor_n_m = mech.brake_torque_n_m / n
        self._kt = m.torque_constant_n_m_a
        self.unbalance_motor_n_m = mech.unbalance_torque_n_m / n
        self.base_inertia_kg_m2 = motor.inertia_kg_m2 + mech.load_inertia_kg_m2 / n
        self.voltage_limit_v = driver.voltage_limit_v if limits else math.inf
        self.current_limit_a = driver.current_limit_a if limits else math.inf
        wc = 2.0 * math.pi * driver.current_loop_bandwidth_hz
        self.current_kp = driver.current_kp_v_a if driver.current_kp_v_a is not None else m.inductance_h * wc
        self.current_ki = driver.current_ki_v_a_s if driver.current_ki_v_a_s is not None else m.resistance_ohm * wc
        a, bd = self._ad, self._bd
        self._params = (a[0], a[1], a[3], a[4], a[6], a[7], bd[0], bd[1], bd[2], bd[3], bd[4], bd[5],
                        self._stuck[0], self._stuck[1], self.voltage_limit_v, self._kt, self.current_kp, self.current_ki * physics_dt_s, self.current_limit_a)
        self.compliant = mech.stiffness_n_m_rad is not None
        if self.compliant:
            # Two masses (plantsim.compliant): the rotor (and gear) on the motor side, the load
            # beyond the compliance, its friction and unbalance on the load side.
            # Microsteps: the semi-implicit integration is first order, so the step is cut until
            # the fastest mode turns at most 0.025 rad in one (3 % in gain and phase at 300 Hz).
            jm_load = n * n * motor.inertia_kg_m2
            w_max = math.sqrt(mech.stiffness_n_m_rad * (1.0 / jm_load + 1.0 / mech.load_inertia_kg_m2))
            self._micro = max(1, math.ceil(w_max * physics_dt_s / 0.025))
            dt_m = physics_dt_s / self._micro
            el_decay = math.exp(-motor.resistance_ohm / motor.inductance_h * dt_m)
            self._cparams = (motor.resistance_ohm, el_decay, motor.back_emf_v_s_rad, self._kt,
                             motor.inertia_kg_m2, motor.damping_n_m_s_rad, float(n), mech.stiffness_n_m_rad,
                             mech.shaft_damping_n_m_s_rad, mech.backlash_rad, mech.load_inertia_kg_m2,
                             mech.viscous_friction_n_m_s_rad, mech.coulomb_friction_n_m, mech.stribeck_n_m,
                             mech.stribeck_rate_rad_s, self.voltage_limit_v, self.current_kp,
                             self.current_ki * dt_m, self.current_limit_a, dt_m)

    def set_load_inertia(self, load_inertia_kg_m2: float) -> None:
        """Change the load's inertia (load side) from now on, the state kept: a payload
        mounted or taken off mid-run, which the controller is not told of."""
        if not load_inertia_kg_m2 >= 0:
            raise ValueError(f"load inertia must be >= 0, got {load_inertia_kg_m2}")
        # The motor's angle and rate are the state; the load moves with them (rigid gear).
        self.mechanics = msgspec.structs.replace(self.mechanics, load_inertia_kg_m2=load_inertia_kg_m2)
        self._configure(self.mechanics)

    def reset(self, position_rad: float = 0.0) -> None:
        self.i = 0.0
        self.w = 0.0
        self.th = position_rad * self.gear_ratio
        self.v = 0.0
        self._xi = 0.0  # current-loop integrator [V]
        self.wl = 0.0   # the load's rate and angle, where the axis is compliant
        self.thl = position_rad

    @property
    def position_rad(self) -> float:
        """Load angle relative to the base [rad]."""
        return self.thl if self.compliant else self.th / self.gear_ratio

    @property
    def rate_rad_s(self) -> float:
        """Load rate relative to the base [rad/s]."""
        return self.wl if self.compliant else self.w / self.gear_ratio

    @property
    def motor_side_rad(self) -> float:
        """The gear output's angle (motor angle over N) [rad]: the load's on a rigid axis."""
        return self.th / self.gear_ratio

    def warm_up(self) -> None:
        """Run the hot loop once on a copy of the state, discarding the result: the first call
        compiles it (numba, seconds on a cold cache), so that a real-time run does not."""
        if self.compliant:
            for mode in (True, False):
                compliant_substeps(self.i, self.w, self.th, self.wl, self.thl, self.v, self._xi, mode, 0.0, 1,
                                   0.0, 0.0, self._cparams)
            return
        substeps(self.i, self.w, self.th, self.v, self._xi, True, 0.0, 1, 0.0,
                 self.coulomb_motor_n_m, self._params)
        substeps(self.i, self.w, self.th, self.v, self._xi, False, 0.0, 1, 0.0,
                 self.coulomb_motor_n_m, self._params)

    def advance(self, mode: DriveMode, command: float, n_steps: int, base_accel_rad_s2: float = 0.0,
                braked: bool = False) -> None:
        """Advance ``n_steps`` integration steps holding ``command`` (V in VOLTAGE, A in
        CURRENT mode) constant; ``braked``: the holding brake is engaged (it adds to the
        Coulomb friction). ``mode`` OFF is refused: the bridge off is CURRENT with 0 A."""
        current_mode = mode == CURRENT   # a plain bool for the compiled loop
        if not current_mode and mode != VOLTAGE:
            raise ValueError(f"drive mode {mode!r}: the plant takes VOLTAGE or CURRENT")
        if self.compliant:
            m = self.mechanics
            # Load-side torques held over the period: unbalance at the load's angle, the base's
            # acceleration on the load (the rotor's share, J_m·α_base at the motor shaft, is left out: J_m·N ≪ J_l).
            tau_l = m.load_inertia_kg_m2 * base_accel_rad_s2 + (
                m.unbalance_torque_n_m * math.cos(self.thl) if m.unbalance_torque_n_m else 0.0)
            (self.i, self.w, self.th, self.wl, self.thl, self.v, self._xi) = compliant_substeps(
                self.i, self.w, self.th, self.wl, self.thl, self.v, self._xi, current_mode, command,
                n_steps * self._micro, tau_l, m.brake_torque_n_m if braked else 0.0, self._cparams)
            return
        tu = self.unbalance_motor_n_m
        # Load torques held over the control period (the angle moves little in one period).
        tau0 = self.base_inertia_kg_m2 * base_accel_rad_s2 + (
            tu * math.cos(self.th / self.gear_ratio) if tu else 0.0)
        self.i, self.w, self.th, self.v, self._xi = substeps(
            self.i, self.w, self.th, self.v, self._xi, current_mode, command, n_steps, tau0,
            self.coulomb_motor_n_m + (self.brake_motor_n_m if braked else 0.0), self._params)
