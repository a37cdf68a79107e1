"""Kalman+PI with kP adapted online through an inverse model (paper section 2, Fig. 5).

A second constant-velocity Kalman predictor gives the axis rate one sample ahead,
``ω(n+1|n)``, and its derivative. An inverse model turns that predicted motion into the
controller output it needs, ``Gc(n)``; dividing by the PI "error signal"

    F(n) = ê(n+1|n) + kI·Σ ê(j+1|j)     (eq. 20; F = kI where that is 0, eq. 22)

gives the next gain ``kP(n+1) = Gc(n)/F(n)`` (eq. 23), applied one sample later (z⁻¹).

The reconstruction follows ``notes/paper.md``:

* the inverse of eq. 14 is ``ke·(Tm·Ts·ω̈ + Tm·ω̇ + ω)``: a voltage. The paper prints
  ``1/ke`` (eqs. 15, 21), which is off by ``ke²``;
* derivatives are per second; ``ω̈`` comes from successive predicted rates' derivatives;
* guards (:class:`AdaptiveGuards`) make it safe: adapt only while ``|F|`` is clear of
  zero and the error is outside a band, never while the output saturates, reject a gain
  of the wrong sign or not finite, clamp to a range and limit its rate of change.

``literal=True`` is the law as printed: ``1/ke``, derivatives per sample (``d/dn``), no
guards but eq. 22. It exists to show that it diverges.

For the cascade structure, where the position controller commands a rate, the "inverse
model" is that of the closed rate loop, taken as first order: ``ω_cmd = ω + τ·ω̇``
(:class:`RateLoopInverseModel`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .kalman import ConstantVelocityKalman, KalmanSettings


@dataclass(frozen=True)
class VoltageInverseModel:
    """Voltage that drives the load at rate ω: ``k·N·(Tm·Ts·ω̈ + Tm·ω̇ + ω)``.

    ``back_emf_v_s_rad`` ke, ``tm_s`` and ``ts_s`` are the motor's time constants with the
    load reflected; ``gear_ratio`` N turns load rate into motor rate. ``literal`` uses
    ``k = 1/ke`` as printed instead of ``ke``.
    """

    back_emf_v_s_rad: float
    tm_s: float
    ts_s: float
    gear_ratio: float = 1.0
    literal: bool = False

    def output_for(self, w: float, w_dot: float, w_ddot: float) -> float:
        k = 1.0 / self.back_emf_v_s_rad if self.literal else self.back_emf_v_s_rad
        return k * self.gear_ratio * (self.tm_s * self.ts_s * w_ddot + self.tm_s * w_dot + w)


@dataclass(frozen=True)
class RateLoopInverseModel:
    """Rate command that produces rate ω through a first-order closed rate loop."""

    time_constant_s: float
    literal: bool = False

    def output_for(self, w: float, w_dot: float, w_ddot: float) -> float:
        return w + self.time_constant_s * w_dot


@dataclass(frozen=True)
class AdaptiveGuards:
    """Guards of the adaptive law; every value is in the units of the loop.

    ``min_signal``: adapt only while ``|F| >= min_signal`` [rad].
    ``freeze_band``: hold kP while ``|e| < freeze_band`` [rad] (the settling band).
    ``kp_min``, ``kp_max``: clamp range of kP [output unit per rad].
    ``kp_rate_max``: largest change of kP per second [output unit per rad per s].
    ``freeze_on_saturation``: hold kP while the output is saturated.
    """

    min_signal: float
    freeze_band: float
    kp_min: float
    kp_max: float
    kp_rate_max: float
    freeze_on_saturation: bool = True

    def __post_init__(self) -> None:
        if not 0 < self.kp_min <= self.kp_max:
            raise ValueError(f"need 0 < kp_min <= kp_max, got {self.kp_min}, {self.kp_max}")
        if self.kp_rate_max <= 0 or self.min_signal < 0 or self.freeze_band < 0:
            raise ValueError("kp_rate_max must be > 0; min_signal and freeze_band >= 0")


class AdaptiveKalmanPI:
    """Fig. 5. ``update(error, rate, dt) -> u`` with ``rate`` the measured axis rate.

    Diagnostics after each update: ``kp`` (the gain used this cycle), ``kp_next``,
    ``gc`` (inverse-model output), ``holds`` and ``rejects`` (guard counts).
    """

    __slots__ = ("kp_initial", "kp", "kp_next", "ki", "period_s", "output_limit",
                 "anti_windup", "predictor", "rate_predictor", "model", "guards", "literal",
                 "_sum", "_wdot_prev", "_primed", "saturated", "output", "prediction",
                 "signal", "gc", "holds", "rejects")

    def __init__(self, kp: float, ki: float, period_s: float, kalman: KalmanSettings,
                 rate_kalman: KalmanSettings, model: VoltageInverseModel | RateLoopInverseModel,
                 guards: AdaptiveGuards | None, output_limit: float | None = None,
                 anti_windup: bool = True, literal: bool = False):
        if period_s <= 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        if not literal and guards is None:
            raise ValueError("the reconstructed adaptive law needs guards; literal=True has none")
        self.kp_initial = float(kp)
        self.ki = float(ki)
        self.period_s = float(period_s)
        self.output_limit = math.inf if output_limit is None else float(output_limit)
        self.anti_windup = anti_windup and not literal
        self.predictor = ConstantVelocityKalman(kalman)
        self.rate_predictor = ConstantVelocityKalman(rate_kalman)
        self.model = model
        self.guards = None if literal else guards
        self.literal = literal
        self.reset()

    def reset(self) -> None:
        self.predictor.reset()
        self.rate_predictor.reset()
        self.kp = self.kp_next = self.kp_initial
        self._sum = 0.0
        self._wdot_prev = 0.0
        self._primed = False
        self.saturated = False
        self.output = self.prediction = self.signal = self.gc = 0.0
        self.holds = 0
        self.rejects = 0

    def update(self, error: float, rate: float, dt: float) -> float:
        # z⁻¹: the gain predicted last cycle is the one used now.
        kp = self.kp_next
        self.kp = kp
        pred = self.predictor.update(error, dt)
        self.prediction = pred
        inc = pred * (dt / self.period_s)
        s = self._sum + inc
        signal = pred + self.ki * s
        u = kp * signal
        lim = self.output_limit
        saturated = u > lim or u < -lim
        if saturated:
            u = lim if u > 0 else -lim
            if self.anti_windup and inc * u > 0:
                s -= inc
                signal = pred + self.ki * s
        self.saturated = saturated
        self._sum = s
        self.signal = signal
        self.output = u

        # Predict the rate one sample ahead, and the inverse model's output for it.
        w_pred = self.rate_predictor.update(rate, dt)
        w_dot = self.rate_predictor.predicted_rate
        w_ddot = (w_dot - self._wdot_prev) / dt if self._primed else 0.0
        self._wdot_prev = w_dot
        self._primed = True
        if self.literal:
            # "d/dn": derivatives per sample, as printed.
            w_dot_n, w_ddot_n = w_dot * self.period_s, w_ddot * self.period_s**2
            gc = self.model.output_for(w_pred, w_dot_n, w_ddot_n)
            f = signal if signal != 0.0 else self.ki  # eq. 22
            self.gc = gc
            self.kp_next = gc / f
            return u
        gc = self.model.output_for(w_pred, w_dot, w_ddot)
        self.gc = gc
        g = self.guards
        if ((g.freeze_on_saturation and saturated) or abs(error) < g.freeze_band
                or abs(signal) < g.min_signal or abs(signal) == 0.0):
            self.holds += 1
            return u
        kp_new = gc / signal
        if not (kp_new > 0.0) or not math.isfinite(kp_new):
            self.rejects += 1
            return u
        if kp_new < g.kp_min:
            kp_new = g.kp_min
        elif kp_new > g.kp_max:
            kp_new = g.kp_max
        step = g.kp_rate_max * dt
        if kp_new > kp + step:
            kp_new = kp + step
        elif kp_new < kp - step:
            kp_new = kp - step
        self.kp_next = kp_new
        return u
