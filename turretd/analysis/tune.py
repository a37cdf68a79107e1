"""Tuning an axis from its identified model: the rate loop's PI and the position law's gains
for a phase margin and a gain margin, then a step predicted and measured (offline).

The loops, as the daemon closes them each period ``T``:

* rate loop: ``C_r(s) = kp·(1 + ωi/s)`` (``RatePI``: ``ki = kp·ωi``) on the gyro, driving
  the current loop (first order at its bandwidth), the mechanics ``N·Kt/(J·s + b)`` (the
  identified ``J`` and ``b``), the gyro's first-order filter, and a dead time ``τ`` (half a
  period of zero-order hold and ``delay_periods`` of computation and bus);
* position loop: the cascade law ``kP·(e + kI·Σe)`` (``kI`` per sample: ``kP·kI/T`` as an
  integral gain), the closed rate loop, an integrator, one period of the encoder's sampling.

For each loop the design sweeps its bandwidth (the rate loop's ``ωr``, with ``kp =
J·ωr/(N·Kt)`` and ``ωi = ωr/4`` as :func:`turretd.control.build.rate_loop_gains` designs; the
position loop's crossover, ``kP`` found for it, the integral's zero a decade below) and keeps
the highest that has both margins. The Kalman predictor's small lead is left out (the
margins are a little pessimistic for it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config.schema import TurretConfig

PHASE_MARGIN_DEG = 45.0
GAIN_MARGIN_DB = 8.0
NOTCH_DEPTH_DB = 20.0


@dataclass(frozen=True)
class LoopModel:
    inertia_kg_m2: float          # at the load
    viscous_n_m_s_rad: float
    newton_metre_per_amp: float   # N·Kt
    current_bandwidth_hz: float
    gyro_bandwidth_hz: float | None
    period_s: float
    delay_periods: float = 1.0    # computation and bus, beyond the zero-order hold's half period
    resonance_hz: float | None = None    # identified two-mass resonance (sensors on the load)
    damping_ratio: float | None = None
    notch: tuple[float, float, float] | None = None   # (f0, width, depth) on the rate loop's output

    def with_notch(self, notch: tuple[float, float, float] | None) -> "LoopModel":
        import dataclasses
        return dataclasses.replace(self, notch=notch)

    def rate_plant(self, w: np.ndarray) -> np.ndarray:
        """Current command to measured rate, at angular frequencies ``w`` (the notch, where
        there is one, included: it sits between the PI and the driver)."""
        s = 1j * w
        g = self.newton_metre_per_amp / (self.inertia_kg_m2 * s + self.viscous_n_m_s_rad)
        if self.resonance_hz:
            wr, z = 2 * math.pi * self.resonance_hz, self.damping_ratio or 0.0
            g = g * (2 * z * wr * s + wr * wr) / (s * s + 2 * z * wr * s + wr * wr)
        if self.notch is not None:
            from ..control.notch import Notch
            n = Notch(*self.notch, self.period_s)
            g = g * np.array([n.response(x / (2 * math.pi)) for x in np.atleast_1d(w)])
        g = g / (1 + s / (2 * math.pi * self.current_bandwidth_hz))
        if self.gyro_bandwidth_hz:
            g = g / (1 + s / (2 * math.pi * self.gyro_bandwidth_hz))
        return g * np.exp(-s * self.period_s * (0.5 + self.delay_periods))


def margins(L: np.ndarray, w: np.ndarray) -> tuple[float, float, float]:
    """(phase margin [°], gain margin [dB], gain crossover [rad/s]) of the open loop ``L`` on the
    ascending grid ``w``: the least over every gain crossover and every phase crossing of
    −180° (mod 360°: a resonance past the crossover can bring the loop back above 1 there); a
    margin that does not exist on the grid is ``inf``; the crossover is the first one."""
    mag = np.abs(L)
    phase = np.unwrap(np.angle(L))
    pm, wc = math.inf, math.nan
    cross = np.nonzero((mag[:-1] >= 1) != (mag[1:] >= 1))[0]
    for j, k in enumerate(cross):
        if j == 0:
            wc = float(w[k])
        p = (math.degrees(phase[k]) + 180.0) % 360.0
        pm = min(pm, p if p <= 180.0 else p - 360.0)
    gm = math.inf
    turns = np.floor((phase + math.pi) / (2 * math.pi))     # which −180° − k·360° the phase is past
    for k in np.nonzero(turns[:-1] != turns[1:])[0]:
        gm = min(gm, float(-20 * np.log10(mag[k + 1])))
    return pm, gm, wc


def _grid(model: LoopModel) -> np.ndarray:
    return np.geomspace(0.01, math.pi / model.period_s, 6000)


def rate_design(model: LoopModel, wr: float) -> tuple[float, float]:
    kp = model.inertia_kg_m2 * wr / model.newton_metre_per_amp
    return kp, kp * wr / 4.0


def rate_loop(model: LoopModel, kp: float, ki: float, w: np.ndarray) -> np.ndarray:
    return (kp + ki / (1j * w)) * model.rate_plant(w)


def position_loop(model: LoopModel, rate_kp: float, rate_ki: float, kp: float, ki: float, w: np.ndarray) -> np.ndarray:
    lr = rate_loop(model, rate_kp, rate_ki, w)
    closed = lr / (1 + lr)
    s = 1j * w
    return kp * (1 + (ki / model.period_s) / s) * closed / s * np.exp(-s * model.period_s)


@dataclass
class Tuning:
    rate_bandwidth_hz: float
    rate_kp: float
    rate_ki: float
    rate_margins: tuple[float, float]
    kp: float
    ki: float
    position_margins: tuple[float, float]
    position_bandwidth_hz: float
    rate_kept: bool = False     # the rate loop is the configured one (not designed)
    notch: tuple[float, float, float] | None = None   # (f0, width, depth) the design puts on the rate loop


def tune(model: LoopModel, pm_deg: float = PHASE_MARGIN_DEG, gm_db: float = GAIN_MARGIN_DB,
         rate_gains: tuple[float, float] | None = None, kp_max: float | None = None) -> Tuning:
    """The highest rate-loop bandwidth, then the highest position crossover, with both margins.
    ``rate_gains``: keep the rate loop with these ``(kp, ki)`` (the configured one: its noise
    stays as it is), refused if it lacks the margins; the position loop designed on it.
    ``kp_max``: no position kP above this (the daemon's bound on a commanded kP). A model with a
    resonance and no notch gets one at it (half its frequency wide, 20 dB deep) before the
    design."""
    if model.resonance_hz and model.notch is None:
        model = model.with_notch((model.resonance_hz, 0.5 * model.resonance_hz, NOTCH_DEPTH_DB))
    w = _grid(model)
    best = None
    nyquist_hz = 0.5 / model.period_s
    if rate_gains is not None:
        kp, ki = rate_gains
        pm, gm, _ = margins(rate_loop(model, kp, ki, w), w)
        if not (pm >= pm_deg and gm >= gm_db):
            raise ValueError(f"the configured rate loop has {pm:.1f}° and {gm:.1f} dB of margin on the identified "
                             f"model, below {pm_deg:g}° and {gm_db:g} dB")
        best = (kp * model.newton_metre_per_amp / model.inertia_kg_m2 / (2 * math.pi), kp, ki, pm, gm)
    for f in (np.geomspace(2.0, 0.45 * nyquist_hz, 160) if best is None else ()):
        kp, ki = rate_design(model, 2 * math.pi * f)
        pm, gm, _ = margins(rate_loop(model, kp, ki, w), w)
        if pm >= pm_deg and gm >= gm_db:
            best = (float(f), kp, ki, pm, gm)
    if best is None:
        raise ValueError(f"no rate-loop bandwidth from 2 Hz up has {pm_deg:g}° and {gm_db:g} dB of margin")
    f_r, rkp, rki, rpm, rgm = best
    pos = None
    for wc in np.geomspace(0.5, 2 * math.pi * f_r, 200):
        ki = model.period_s * wc / 10.0   # the integral's zero a decade below the crossover
        # kP that puts the crossover at wc (the loop's magnitude is proportional to kP)
        unit = position_loop(model, rkp, rki, 1.0, ki, np.array([wc]))[0]
        kp = 1.0 / abs(unit)
        if kp_max is not None and kp > kp_max:
            break
        pm, gm, wcx = margins(position_loop(model, rkp, rki, kp, ki, w), w)
        if pm >= pm_deg and gm >= gm_db:
            pos = (kp, ki, pm, gm, wcx)
    if pos is None:
        raise ValueError(f"no position-loop crossover has {pm_deg:g}° and {gm_db:g} dB of margin")
    kp, ki, ppm, pgm, wcx = pos
    return Tuning(f_r, rkp, rki, (rpm, rgm), kp, ki, (ppm, pgm), wcx / (2 * math.pi), rate_gains is not None,
                  model.notch)


def configured_tuning(model: LoopModel, cfg: TurretConfig, axis: str) -> Tuning:
    """The margins of the gains the turret file has (the hand tuning), on the same model."""
    from ..control.build import rate_loop_gains
    a = cfg.axes[axis]
    rkp, rki = rate_loop_gains(a)
    kp, ki = a.control.cascade.kp, a.control.cascade.ki
    r = a.control.rate
    notch = None if r.notch_hz is None else (
        r.notch_hz, r.notch_width_hz if r.notch_width_hz is not None else 0.5 * r.notch_hz, r.notch_depth_db)
    model = model.with_notch(notch)
    w = _grid(model)
    rpm, rgm, rwc = margins(rate_loop(model, rkp, rki, w), w)
    ppm, pgm, pwc = margins(position_loop(model, rkp, rki, kp, ki, w), w)
    # the bandwidth the rate loop's kp stands for in the design's terms (kp = J·ωr/(N·Kt)): the
    # configured bandwidth_hz, or what explicit gains amount to
    f_r = rkp * model.newton_metre_per_amp / model.inertia_kg_m2 / (2 * math.pi)
    return Tuning(f_r, rkp, rki, (rpm, rgm), kp, ki, (ppm, pgm), pwc / (2 * math.pi), notch=notch)


def loop_model(cfg: TurretConfig, axis: str, inertia_kg_m2: float, viscous_n_m_s_rad: float,
               delay_periods: float = 1.0, resonance_hz: float | None = None,
               damping_ratio: float | None = None) -> LoopModel:
    from ..control.build import inertia_ff
    a = cfg.axes[axis]
    return LoopModel(inertia_kg_m2, viscous_n_m_s_rad, inertia_ff(a).newton_metre_per_amp,
                     a.driver.current_loop_bandwidth_hz, a.gyro.bandwidth_hz, cfg.period_s, delay_periods,
                     resonance_hz, damping_ratio)


def predicted_step(model: LoopModel, t: Tuning, amplitude_rad: float, duration_s: float,
                   band_rad: float) -> dict:
    """The linear model's step (no friction, noise or limits): settling time and overshoot."""
    w = np.fft.rfftfreq(1 << 16, model.period_s) * 2 * math.pi
    w[0] = 1e-9
    L = position_loop(model, t.rate_kp, t.rate_ki, t.kp, t.ki, w)
    T = L / (1 + L)
    # impulse response of T by inverse FFT, integrated to the step response
    h = np.fft.irfft(T, n=1 << 16) / model.period_s
    y = amplitude_rad * np.cumsum(h) * model.period_s
    n = int(round(duration_s / model.period_s))
    y = y[:n]
    tt = np.arange(n) * model.period_s
    out = np.nonzero(np.abs(y - amplitude_rad) > band_rad)[0]
    settle = float(tt[out[-1] + 1]) if len(out) and out[-1] + 1 < n else (0.0 if not len(out) else None)
    return {"settling_time_s": settle,
            "overshoot_rad": max(0.0, float(np.max(math.copysign(1, amplitude_rad) * (y - amplitude_rad))))}


def tuning_toml(axis: str, t: Tuning) -> str:
    notch = "" if t.notch is None else (f"notch_hz = {t.notch[0]:.4g}, notch_width_hz = {t.notch[1]:.4g}, "
                                        f"notch_depth_db = {t.notch[2]:.3g}")
    if t.rate_kept:
        rate = (f"rate = {{ {notch} }}   # " if notch else "# ") + (
            f"rate loop kept as configured: margins {t.rate_margins[0]:.1f}°, {t.rate_margins[1]:.1f} dB\n")
    else:
        rate = (f"rate = {{ bandwidth_hz = {t.rate_bandwidth_hz:.4g}{', ' + notch if notch else ''} }}   # kp "
                f"{t.rate_kp:.4g} A/(rad/s), ki {t.rate_ki:.4g} A/rad; margins {t.rate_margins[0]:.1f}°, "
                f"{t.rate_margins[1]:.1f} dB\n")
    return (f"# designed by turretd tune --offline: phase margin ≥ {PHASE_MARGIN_DEG:g}°, gain margin ≥ "
            f"{GAIN_MARGIN_DB:g} dB\n"
            f"[axes.{axis}.control]\n"
            f"{rate}"
            f"cascade = {{ kp = {t.kp:.4g}, ki = {t.ki:.4g} }}   # margins {t.position_margins[0]:.1f}°, "
            f"{t.position_margins[1]:.1f} dB, crossover {t.position_bandwidth_hz:.3g} Hz\n")


def with_tuning(cfg: TurretConfig, axis: str, t: Tuning) -> TurretConfig:
    """``cfg`` with ``axis`` carrying the tuned gains (rate loop by bandwidth, position law)."""
    import msgspec
    a = cfg.axes[axis]
    c = a.control
    rate = c.rate if t.rate_kept else msgspec.structs.replace(
        c.rate, bandwidth_hz=t.rate_bandwidth_hz, kp_a_per_rad_s=None, ki_a_per_rad=None)
    if t.notch is not None:
        rate = msgspec.structs.replace(rate, notch_hz=t.notch[0], notch_width_hz=t.notch[1], notch_depth_db=t.notch[2])
    control = msgspec.structs.replace(c, rate=rate, cascade=msgspec.structs.replace(c.cascade, kp=t.kp, ki=t.ki))
    axes = dict(cfg.axes)
    axes[axis] = msgspec.structs.replace(a, control=control)
    return msgspec.structs.replace(cfg, axes=axes)


def measured_step(cfg: TurretConfig, axis: str, amplitude_rad: float, duration_s: float, band_rad: float,
                  reference: str) -> dict:
    """The simulator's step (or move) with the configuration's gains: the same metrics."""
    from .steptest import StepSpec, run_step
    spec = StepSpec(amplitude_rad, duration_s, (axis,), band_rad / abs(amplitude_rad), reference)
    tr = run_step(cfg, spec).axes[axis]
    m = tr.metrics
    over = max(0.0, float(np.max(math.copysign(1, amplitude_rad) * (tr.position_rad - amplitude_rad))))
    return {"settling_time_s": m.settling_time_s, "overshoot_rad": over,
            "rms_effort_increment_a": m.rms_effort_increment, "end_error_rad": float(abs(tr.position_rad[-1] - amplitude_rad))}
