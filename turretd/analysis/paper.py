"""The paper's experiments, reproduced offline, printed beside the paper's figures.

Experiments (gains as printed, read as in notes/paper.md: kI = T/TI, kD = TD):

* ``table2``: simulation 1, PID (kP 0.1, kI 1e-4, kD 5e-4) vs Kalman+PI (kP 1, kI 1e-4).
  The paper compares them at different kP; we add both laws at the other's gain so the
  effect of the gain and of the law can be told apart (notes/paper.md, notes 5-6).
* ``table3``: simulation 2, PID (kP 5, kI 1e-3, kD 0.002) vs Kalman+PI (kP 5, kI 1e-3).
* ``sim3``: simulation 3 (Fig. 4), kP 4, kI 1e-4 (PID kD 5e-4), with ship motion at sea
  state 5-6 and 18 kn as measurement interference, plus white measurement noise.
  The paper gives only a figure; we report tracking error and actuator activity.
* ``fig6``/``fig7``: section 2.3 on motors A, B, C: adaptive Kalman+PI vs fixed
  Kalman+PI (kP 0.5, kI 1e-4), and vs PID (kP 0.5, kI 1e-4, kD 0.005); figures only.
  The literal adaptive law (as printed) is run too, to show when it diverges.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import msgspec
import numpy as np

from ..config.load import available_presets, config_dir, decode, load_turret
from ..config.overrides import with_overrides
from ..config.schema import InterpretationConfig, ShipConfig
from ..control.build import ControllerChoice
from ..errors import ConfigError
from .steptest import StepResult, StepSpec, run_step


@dataclass(frozen=True)
class Run:
    label: str
    controller: str
    kp: float
    ki: float
    kd: float = 0.0
    motor: str = "A"
    paper: tuple[float, float, float] | None = None  # overshoot %, peak time, settling time


@dataclass
class Experiment:
    key: str
    title: str
    runs: list[Run]
    noise: bool = False
    claim: str = ""
    results: dict[str, StepResult] = field(default_factory=dict)


def experiments() -> list[Experiment]:
    return [
        Experiment("table2", "Table 2 / Fig. 2: simulation 1", [
            Run("PID kP 0.1", "pid", 0.1, 1e-4, 5e-4, paper=(5.06, 15.65, 31.35)),
            Run("Kalman+PI kP 1", "kalman-pi", 1.0, 1e-4, paper=(1.00, 17.10, 23.68)),
            Run("PID kP 1 (equal gain, ours)", "pid", 1.0, 1e-4, 5e-4),
            Run("Kalman+PI kP 0.1 (equal gain, ours)", "kalman-pi", 0.1, 1e-4),
        ], claim="Kalman+PI has less overshoot and settles sooner than PID"),
        Experiment("table3", "Table 3 / Fig. 3: simulation 2", [
            Run("PID kP 5", "pid", 5.0, 1e-3, 0.002, paper=(7.60, 15.62, 39.43)),
            Run("Kalman+PI kP 5", "kalman-pi", 5.0, 1e-3, paper=(0.20, 16.40, 21.80)),
        ], claim="at equal kP and kI, Kalman+PI has less overshoot and settles sooner"),
        Experiment("sim3", "Fig. 4: simulation 3, ship-motion measurement noise", [
            Run("PID kP 4", "pid", 4.0, 1e-4, 5e-4),
            Run("Kalman+PI kP 4", "kalman-pi", 4.0, 1e-4),
        ], noise=True, claim="Kalman+PI suppresses the measurement noise better than PID"),
        Experiment("fig6", "Fig. 6: adaptive vs fixed Kalman+PI, motors A, B, C", [
            r for m in "ABC" for r in (
                Run(f"adaptive, motor {m}", "adaptive", 0.5, 1e-4, motor=m),
                Run(f"fixed Kalman+PI, motor {m}", "kalman-pi", 0.5, 1e-4, motor=m),
                Run(f"adaptive as printed, motor {m}", "adaptive-literal", 0.5, 1e-4, motor=m))
        ], claim="adaptive kP improves overshoot and settling on all three motors"),
        Experiment("fig7", "Fig. 7: adaptive Kalman+PI vs PID, motors A, B, C", [
            r for m in "ABC" for r in (
                Run(f"adaptive, motor {m}", "adaptive", 0.5, 1e-4, motor=m),
                Run(f"PID, motor {m}", "pid", 0.5, 1e-4, 0.005, motor=m))
        ], claim="adaptive Kalman+PI beats PID on overshoot and settling on all three motors"),
    ]


def load_interpretation(name_or_path: str) -> InterpretationConfig:
    p = Path(name_or_path)
    if p.suffix != ".toml":
        p = config_dir() / "paper" / f"{name_or_path}.toml"
        if not p.is_file():
            raise ConfigError("--interpretation", f"unknown interpretation {name_or_path!r}; "
                                                  f"available: {', '.join(available_presets('paper'))}")
    try:
        data = p.read_bytes()
    except OSError as err:
        raise ConfigError("(file)", f"cannot read: {err.strerror}", str(p)) from err
    return decode(data, InterpretationConfig, str(p))


def run_experiment(exp: Experiment, interp: InterpretationConfig, seed: int = 0) -> Experiment:
    base = load_turret(interp.turret)
    axis = next(iter(base.axes))
    spec = StepSpec(interp.amplitude_rad, interp.duration_s, (axis,), interp.settling_band)
    for run in exp.runs:
        cfg = with_overrides(base, motor=run.motor, period_s=interp.period_s, seed=seed)
        if exp.noise:
            ship = ShipConfig(sea_state=interp.noise_sea_state, speed_kn=interp.noise_speed_kn,
                              heading_deg=interp.noise_heading_deg, coupling="measurement")
            # "Noise covariances from the statistics": the predictor is told the true noise.
            rep = msgspec.structs.replace
            sigma = interp.noise_encoder_std_rad
            axes = {n: rep(a, encoder=rep(a.encoder, noise_std_rad=sigma),
                           control=rep(a.control, kalman=rep(a.control.kalman, measurement_std=sigma)))
                    if sigma > 0 else a for n, a in cfg.axes.items()}
            cfg = msgspec.structs.replace(cfg, ship=ship, axes=axes)
        alpha = interp.feedback_alpha if run.controller.startswith("adaptive") else None
        choice = ControllerChoice(structure="paper", controller=run.controller, kp=run.kp,
                                  ki=run.ki, kd=run.kd, limits=interp.limits, feedback_alpha=alpha)
        exp.results[run.label] = run_step(cfg, spec, choice)
    return exp


def tracking_after(result: StepResult, t_from: float) -> float:
    """RMS of (reference − true position) from ``t_from`` on [rad]."""
    tr = next(iter(result.axes.values()))
    sel = tr.time_s >= t_from
    e = tr.reference_rad[sel] - tr.position_rad[sel]
    return float(np.sqrt(np.mean(e * e)))
