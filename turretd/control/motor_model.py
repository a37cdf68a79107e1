"""Armature-controlled DC motor with a gear and a reflected load, as a linear system.

States ``x = [i, ω, θ]`` (armature current [A], motor rate [rad/s], motor angle [rad]),
inputs ``u`` (armature voltage [V]) and ``τ`` (load torque at the motor shaft [N·m]):

    L·di/dt = u − R·i − ke·ω
    J·dω/dt = Kt·i − B·ω − τ
    dθ/dt   = ω

with ``J = J_motor + J_load/N²`` and ``B = B_motor + b_load/N²`` (the load's inertia and
viscous friction reflected through an ideal gear of ratio N). Discretised exactly for a
zero-order-hold input over the integration step (matrix exponential of the augmented
system, :func:`plantsim.motor.discretize`), so the stiff electrical pole (Ts = L/R ≈ 0.17 ms
for motor A) is exact at any step. The model lives with the control laws, which derive
defaults from it; the discretisation (and scipy) stays with the simulator that integrates it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from turretd.config.schema import MechanicsConfig, MotorConfig


@dataclass(frozen=True)
class MotorModel:
    """Continuous parameters of motor + gear + load, on the motor side."""

    resistance_ohm: float
    inductance_h: float
    back_emf_v_s_rad: float
    torque_constant_n_m_a: float
    inertia_kg_m2: float       # total, motor side
    damping_n_m_s_rad: float   # total viscous, motor side
    gear_ratio: float

    @classmethod
    def from_config(cls, motor: MotorConfig, mech: MechanicsConfig) -> "MotorModel":
        n = mech.gear_ratio
        return cls(
            resistance_ohm=motor.resistance_ohm,
            inductance_h=motor.inductance_h,
            back_emf_v_s_rad=motor.back_emf_v_s_rad,
            torque_constant_n_m_a=motor.torque_constant_n_m_a,
            inertia_kg_m2=motor.inertia_kg_m2 + mech.load_inertia_kg_m2 / n**2,
            damping_n_m_s_rad=motor.damping_n_m_s_rad + mech.viscous_friction_n_m_s_rad / n**2,
            gear_ratio=n,
        )

    @property
    def tm_s(self) -> float:
        """Electromechanical time constant Tm = R·J/(ke·Kt) [s] (paper eq. 14)."""
        return self.resistance_ohm * self.inertia_kg_m2 / (self.back_emf_v_s_rad * self.torque_constant_n_m_a)

    @property
    def ts_s(self) -> float:
        """Electrical time constant Ts = L/R [s] (paper eq. 14)."""
        return self.inductance_h / self.resistance_ohm

    def matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """Continuous (A, B) with B's columns for u [V] and τ [N·m]."""
        R, L, ke, kt = self.resistance_ohm, self.inductance_h, self.back_emf_v_s_rad, self.torque_constant_n_m_a
        J, Bv = self.inertia_kg_m2, self.damping_n_m_s_rad
        a = np.array([[-R / L, -ke / L, 0.0], [kt / J, -Bv / J, 0.0], [0.0, 1.0, 0.0]])
        b = np.array([[1.0 / L, 0.0], [0.0, -1.0 / J], [0.0, 0.0]])
        return a, b

