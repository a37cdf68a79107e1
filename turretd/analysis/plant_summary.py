"""Human-readable summaries of an axis's physics (derived numbers an integrator checks)."""

from __future__ import annotations

from ..config.schema import AxisConfig
from ..control.build import rate_limit_rad_s
from ..control.motor_model import MotorModel


def axis_summary(axis: AxisConfig) -> str:
    m = MotorModel.from_config(axis.motor, axis.mechanics)
    return (f"{axis.kind}, motor {axis.motor.name or '(inline)'}, N {m.gear_ratio:g}, "
            f"J at motor {m.inertia_kg_m2:.3g} kg·m², Tm {m.tm_s * 1e3:.3g} ms, "
            f"Ts {m.ts_s * 1e3:.3g} ms, rate limit {rate_limit_rad_s(axis):.3g} rad/s, "
            f"structure {axis.control.structure}, controller {axis.control.controller}")
