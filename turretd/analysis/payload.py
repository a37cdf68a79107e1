"""A payload that changes mid-run, unannounced: fixed gains against the online adaptation.

One axis (or several) makes a series of moves through the daemon's reference generator,
out to ``amplitude`` and back, one every ``interval_s``. After ``moves_before`` moves, while
the axis holds, the plant's load inertia is scaled by ``scale`` (a payload mounted or
taken off); the controller is not told. The same series runs twice from the same seed:
with the turret file's controller as configured (fixed gains) and with
``control.inertia_adaptation`` on (:mod:`turretd.control.inertia_estimate`). Each move
reports its settling time (from the move's start to the last sample outside ``band_rad``
of its target before the next move; None if it is outside at the end), its overshoot
beyond the target and its error at the end; each loop's nominal settling is its mean over
the moves before the change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import msgspec
import numpy as np

from drivers.protocol import DriveMode
from plantsim.turret import TurretPlant

from ..config.schema import TurretConfig
from ..control.build import build_axis_controller, reference_generator


@dataclass(frozen=True)
class PayloadSpec:
    axes: tuple[str, ...]
    amplitude_rad: float = math.radians(10.0)
    scale: float = 1.5
    moves_before: int = 3
    moves_after: int = 5
    interval_s: float = 1.5
    band_rad: float = 1e-4

    def __post_init__(self) -> None:
        if not (math.isfinite(self.amplitude_rad) and self.amplitude_rad != 0):
            raise ValueError(f"amplitude must be finite and non-zero, got {self.amplitude_rad}")
        if not 0 < self.scale <= 10:
            raise ValueError(f"payload scale must be in (0, 10], got {self.scale}")
        if self.moves_before < 1 or self.moves_after < 1:
            raise ValueError("at least one move before and one after the change")
        if not self.interval_s > 0:
            raise ValueError(f"interval must be > 0, got {self.interval_s}")
        if not 0 < self.band_rad < abs(self.amplitude_rad):
            raise ValueError("the band must be > 0 and below the amplitude")


def adaptive_config(cfg: TurretConfig, axes, enabled: bool = True) -> TurretConfig:
    """``cfg`` with ``control.inertia_adaptation.enabled`` set to ``enabled`` on ``axes``."""
    new = dict(cfg.axes)
    for name in axes:
        a = cfg.axes[name]
        ctl = msgspec.structs.replace(a.control, inertia_adaptation=msgspec.structs.replace(
            a.control.inertia_adaptation, enabled=enabled))
        new[name] = msgspec.structs.replace(a, control=ctl)
    return msgspec.structs.replace(cfg, axes=new)


def load_inertia_total(cfg: TurretConfig, axis: str, scale: float = 1.0) -> float:
    """The axis's inertia at the load (``N²·J_motor + J_load``), its load scaled by ``scale``."""
    a = cfg.axes[axis]
    n = a.mechanics.gear_ratio
    return n * n * a.motor.inertia_kg_m2 + scale * a.mechanics.load_inertia_kg_m2


def run_series(cfg: TurretConfig, spec: PayloadSpec) -> dict:
    """The series of moves on ``cfg`` as configured; per axis its moves, and the inertia
    estimate after each move where the controller adapts."""
    names = list(spec.axes)
    plant = TurretPlant(cfg, names, ship=False)
    period = cfg.period_s
    ctls = [build_axis_controller(cfg.axes[n], period) for n in names]
    gens = [reference_generator(cfg.axes[n], 0.0, c.adaptation) for n, c in zip(names, ctls)]
    modes = [DriveMode.for_command_kind(c.command_kind) for c in ctls]
    per = int(round(spec.interval_s / period))
    n_moves = spec.moves_before + spec.moves_after
    na = len(names)
    pos = np.zeros((na, n_moves * per))
    commands = [0.0] * na
    estimates: list[list[float | None]] = [[] for _ in names]
    amp = spec.amplitude_rad
    for n in range(n_moves * per):
        if n % per == 0:
            k = n // per
            if k == spec.moves_before:
                for j, name in enumerate(names):
                    plant.axes[j].set_load_inertia(spec.scale * cfg.axes[name].mechanics.load_inertia_kg_m2)
            for g in gens:
                g.move_to(amp if k % 2 == 0 else 0.0)
        for j in range(na):
            y = plant.read_encoder(j)
            w = plant.read_gyro(j)
            g = gens[j]
            r = g.update(period)
            commands[j] = ctls[j].update(r, y, w, period, g.rate, g.accel)
        plant.step(modes, commands)
        for j in range(na):
            pos[j, n] = plant.axes[j].position_rad
        if n % per == per - 1:
            for j, c in enumerate(ctls):
                estimates[j].append(c.adaptation.inertia_kg_m2 if c.adaptation is not None else None)
    out = {}
    for j, name in enumerate(names):
        moves = []
        for k in range(n_moves):
            seg = pos[j, k * per:(k + 1) * per]
            target, start = (amp, 0.0) if k % 2 == 0 else (0.0, amp)
            err = seg - target
            outside = np.nonzero(np.abs(err) > spec.band_rad)[0]
            settled = len(outside) == 0 or outside[-1] < per - 1
            ts = (float(outside[-1] + 1) * period if len(outside) else 0.0) if settled else None
            over = max(0.0, float(np.max(math.copysign(1.0, target - start) * err)))
            moves.append({"payload_scale": 1.0 if k < spec.moves_before else spec.scale,
                          "settling_time_s": ts, "overshoot_rad": over,
                          "overshoot_pct": 100.0 * over / abs(amp), "rest_error_rad": float(abs(err[-1])),
                          "inertia_estimate_kg_m2": estimates[j][k]})
        out[name] = moves
    return out


def summarise(moves: list[dict], moves_before: int) -> dict:
    """Nominal settling (mean before the change) and the worst after it, with and without the
    first move after the change (the one the adaptation learns from)."""
    def worst(ms):
        ts = [m["settling_time_s"] for m in ms]
        return None if any(t is None for t in ts) else max(ts)
    before, after = moves[:moves_before], moves[moves_before:]
    ts_before = [m["settling_time_s"] for m in before]
    nominal = None if any(t is None for t in ts_before) else float(np.mean(ts_before))
    s = {"nominal_settling_s": nominal,
         "after_settling_max_s": worst(after),
         "after_settling_max_from_second_s": worst(after[1:]) if len(after) > 1 else None,
         "after_overshoot_max_pct": max(m["overshoot_pct"] for m in after),
         "after_overshoot_max_rad": max(m["overshoot_rad"] for m in after),
         "after_rest_error_max_rad": max(m["rest_error_rad"] for m in after)}
    for key in ("after_settling_max_s", "after_settling_max_from_second_s"):
        v = s[key]
        s[key[:-2] + "_ratio"] = None if v is None or not nominal else v / nominal
    return s


def payload_report(cfg: TurretConfig, spec: PayloadSpec) -> dict:
    """The series with fixed gains and with the adaptation, same seed, same plant."""
    for name in spec.axes:
        if name not in cfg.axes:
            raise ValueError(f"turret {cfg.name!r} has no axis {name!r}; it has {', '.join(cfg.axes)}")
        a = cfg.axes[name]
        if a.control.structure != "cascade" or a.control.controller not in ("pid", "kalman-pi"):
            raise ValueError(f"{cfg.name} {name}: the inertia adaptation runs on the cascade with a pid or "
                             f"kalman-pi law, not {a.control.structure}/{a.control.controller}")
    runs = {"fixed": run_series(adaptive_config(cfg, spec.axes, False), spec),
            "adaptive": run_series(adaptive_config(cfg, spec.axes), spec)}
    out = {"turret": cfg.name, "amplitude_rad": spec.amplitude_rad, "payload_scale": spec.scale,
           "moves_before": spec.moves_before, "moves_after": spec.moves_after, "interval_s": spec.interval_s,
           "settling_band_rad": spec.band_rad, "axes": {}}
    for name in spec.axes:
        out["axes"][name] = {
            "inertia_before_kg_m2": load_inertia_total(cfg, name),
            "inertia_after_kg_m2": load_inertia_total(cfg, name, spec.scale),
            **{which: {**summarise(runs[which][name], spec.moves_before), "moves": runs[which][name]}
               for which in ("fixed", "adaptive")}}
    return out
