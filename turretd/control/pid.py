"""The baseline digital PID of the paper (eq. 2).

    u(n) = kP · [ e(n) + kI · Σ_{j=0..n} e(j) + kD · (e(n) − e(n−1)) / T ]

read with ``kI = T/TI`` (a per-sample integral gain) and ``kD = TD`` [s]. The error
before the first sample is taken as 0 (the loop was at rest before the step), so a step
gives the derivative kick the literal formula implies.

Options the paper does not have, off in its literal setting: a symmetric output limit and
conditional-integration anti-windup (the sum is not advanced while the output is
saturated in the direction of the error).
"""

from __future__ import annotations

import math


class PID:
    """Eq. 2 as a small callable object. ``update(error, rate, dt) -> u``.

    ``period_s`` is the nominal sample time T: a cycle of length ``dt`` adds
    ``e·dt/T`` to the sum, which is exactly ``e`` at the nominal period.
    ``rate`` is accepted for a uniform interface and not used. ``inner_limit`` (+1, −1 or 0,
    set by the caller before an update): the loop this law commands is at its upper or lower
    limit, so the sum is not advanced in that direction (cascade anti-windup).
    """

    __slots__ = ("kp", "ki", "kd", "period_s", "output_limit", "anti_windup",
                 "_sum", "inner_limit", "_e_prev", "saturated", "output")

    def __init__(self, kp: float, ki: float, kd: float, period_s: float,
                 output_limit: float | None = None, anti_windup: bool = False):
        if period_s <= 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        self.kp, self.ki, self.kd = float(kp), float(ki), float(kd)
        self.period_s = float(period_s)
        self.output_limit = math.inf if output_limit is None else float(output_limit)
        self.anti_windup = anti_windup
        self.reset()

    def reset(self) -> None:
        self._sum = 0.0
        self.inner_limit = 0.0
        self._e_prev = 0.0
        self.saturated = False
        self.output = 0.0

    def update(self, error: float, rate: float, dt: float) -> float:
        inc = error * (dt / self.period_s)
        if inc * self.inner_limit > 0:
            inc = 0.0   # the inner loop is at its limit in this direction: integrating would wind up
        s = self._sum + inc
        u = self.kp * (error + self.ki * s + self.kd * (error - self._e_prev) / dt)
        self._e_prev = error
        lim = self.output_limit
        if u > lim or u < -lim:
            u = lim if u > 0 else -lim
            self.saturated = True
            if self.anti_windup and inc * u > 0:
                s -= inc
        else:
            self.saturated = False
        self._sum = s
        self.output = u
        return u
