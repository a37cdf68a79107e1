"""PI rate loop of the cascade: gyro rate error in, current command out.

Continuous-time gains in SI units: ``kp`` [A/(rad/s)], ``ki`` [A/rad]. The integral is
advanced by ``ki·e·dt`` and not advanced while the output is saturated in the direction
of the error (conditional integration). ``output_filter`` (a :class:`~turretd.control.notch.Notch`
or anything with ``update(x) -> y`` and ``reset()``) shapes the current command after the PI
(a notch at a structural resonance), the result held within the same limit.
"""

from __future__ import annotations

import math


class RatePI:
    __slots__ = ("kp", "ki", "output_limit", "_integral", "saturated", "output", "output_filter")

    def __init__(self, kp: float, ki: float, output_limit: float | None = None, output_filter=None):
        if kp < 0 or ki < 0:
            raise ValueError(f"rate loop gains must be >= 0, got kp={kp}, ki={ki}")
        self.kp, self.ki = float(kp), float(ki)
        self.output_limit = math.inf if output_limit is None else float(output_limit)
        self.output_filter = output_filter
        self.reset()

    def reset(self) -> None:
        self._integral = 0.0
        self.saturated = False
        self.output = 0.0
        if self.output_filter is not None:
            self.output_filter.reset()

    def update(self, error: float, dt: float, feedforward: float = 0.0) -> float:
        """``feedforward`` [A]: added to the PI's output inside the limit (the integral is
        held while the sum is saturated in the error's direction)."""
        inc = self.ki * error * dt
        integral = self._integral + inc
        u = self.kp * error + integral + feedforward
        lim = self.output_limit
        if u > lim or u < -lim:
            u = lim if u > 0 else -lim
            self.saturated = True
            if inc * u > 0:
                integral -= inc
        else:
            self.saturated = False
        self._integral = integral
        f = self.output_filter
        if f is not None:
            u = f.update(u)
            if u > lim or u < -lim:
                u = lim if u > 0 else -lim
        self.output = u
        return u
