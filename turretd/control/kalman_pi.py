"""Kalman+PI (paper eq. 13): the Kalman predictor replaces the D term.

    u(n) = kP · [ ê(n+1|n) + kI · Σ_{j=1..n} ê(j+1|j) ]

The predictor (:class:`~turretd.control.kalman.ConstantVelocityKalman`) runs on the
position error. In steady state its prediction is the filtered error plus about one
sample of its rate, so the law behaves like PI with a small, noise-filtered lead
(``paper.md`` note 6).
"""

from __future__ import annotations

import math

from .kalman import ConstantVelocityKalman, KalmanSettings


class KalmanPI:
    """Eq. 13. ``update(error, rate, dt) -> u``; ``rate`` is not used.

    ``kp`` may be changed between cycles (the adaptive law does). ``inner_limit`` (+1, −1 or
    0, set by the caller before an update): the loop this law commands is at its upper or
    lower limit, so the sum is not advanced in that direction (cascade anti-windup).
    ``prediction`` holds the last ``ê(n+1|n)``.
    """

    __slots__ = ("kp", "ki", "period_s", "output_limit", "anti_windup", "predictor",
                 "_sum", "inner_limit", "saturated", "output", "prediction", "signal")

    def __init__(self, kp: float, ki: float, period_s: float, kalman: KalmanSettings,
                 output_limit: float | None = None, anti_windup: bool = False):
        if period_s <= 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        self.kp, self.ki = float(kp), float(ki)
        self.period_s = float(period_s)
        self.output_limit = math.inf if output_limit is None else float(output_limit)
        self.anti_windup = anti_windup
        self.predictor = ConstantVelocityKalman(kalman)
        self.reset()

    def reset(self) -> None:
        self.predictor.reset()
        self._sum = 0.0
        self.inner_limit = 0.0
        self.saturated = False
        self.output = 0.0
        self.prediction = 0.0
        self.signal = 0.0

    def update(self, error: float, rate: float, dt: float) -> float:
        pred = self.predictor.update(error, dt)
        self.prediction = pred
        inc = pred * (dt / self.period_s)
        if inc * self.inner_limit > 0:
            inc = 0.0   # the inner loop is at its limit in this direction: integrating would wind up
        s = self._sum + inc
        signal = pred + self.ki * s
        u = self.kp * signal
        lim = self.output_limit
        if u > lim or u < -lim:
            u = lim if u > 0 else -lim
            self.saturated = True
            if self.anti_windup and inc * u > 0:
                s -= inc
                signal = pred + self.ki * s
        else:
            self.saturated = False
        self._sum = s
        self.signal = signal
        self.output = u
        return u
