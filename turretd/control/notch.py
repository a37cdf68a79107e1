"""A notch filter: a second-order section that takes ``depth_db`` out of a signal at ``f0``
over a band ``width_hz`` wide, and passes the rest.

The digital peaking section of R. Bristow-Johnson's "Audio EQ Cookbook" with a negative
gain (``A = 10^(−depth/40)``, ``α = sin(ω0)/(2·Q)``, ``Q = f0/width``, ``ω0 = 2π·f0·T``):

    b = (1 + α·A, −2·cos ω0, 1 − α·A) / a0,   a = (1, −2·cos ω0, (1 − α/A)) / a0,   a0 = 1 + α/A

so the gain is exactly ``−depth_db`` at ``f0`` and 0 dB far from it (the cookbook's digital
``ω0`` puts the centre where it is asked; the band at half the depth in dB comes out a
little narrower than ``width_hz`` toward Nyquist: 63 Hz for 75 Hz at 150 Hz and 1 kHz). Direct form II transposed. Pure:
``update(x) -> y`` once per period; no I/O.
"""

from __future__ import annotations

import math


class Notch:
    __slots__ = ("f0_hz", "width_hz", "depth_db", "period_s", "_b", "_a", "_z1", "_z2")

    def __init__(self, f0_hz: float, width_hz: float, depth_db: float, period_s: float):
        if not period_s > 0:
            raise ValueError(f"period must be > 0, got {period_s}")
        if not 0 < f0_hz < 0.5 / period_s:
            raise ValueError(f"notch frequency {f0_hz} Hz must be in (0, {0.5 / period_s:g}) Hz (Nyquist)")
        if not 0 < width_hz < 2 * f0_hz:
            raise ValueError(f"notch width {width_hz} Hz must be in (0, 2·f0)")
        if not 0 < depth_db <= 60:
            raise ValueError(f"notch depth {depth_db} dB must be in (0, 60]")
        self.f0_hz, self.width_hz, self.depth_db, self.period_s = f0_hz, width_hz, depth_db, period_s
        w0 = 2 * math.pi * f0_hz * period_s
        q = f0_hz / width_hz
        alpha = math.sin(w0) / (2 * q)
        big_a = 10 ** (-depth_db / 40)
        c = -2 * math.cos(w0)
        a0 = 1 + alpha / big_a
        self._b = ((1 + alpha * big_a) / a0, c / a0, (1 - alpha * big_a) / a0)
        self._a = (c / a0, (1 - alpha / big_a) / a0)
        self.reset()

    @property
    def coefficients(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """``(b, a)`` with ``a[0] = 1``, for ``scipy.signal.freqz`` and the like."""
        return self._b, (1.0, *self._a)

    def reset(self, value: float = 0.0) -> None:
        """Start in steady state at ``value`` (its DC gain is 1)."""
        b0, b1, b2 = self._b
        a1, a2 = self._a
        self._z2 = (b2 - a2) * value
        self._z1 = (b1 - a1) * value + self._z2

    def update(self, x: float) -> float:
        b0, b1, b2 = self._b
        a1, a2 = self._a
        y = b0 * x + self._z1
        self._z1 = b1 * x - a1 * y + self._z2
        self._z2 = b2 * x - a2 * y
        return y

    def response(self, f_hz: float) -> complex:
        """The filter's frequency response at ``f_hz``."""
        z = complex(math.cos(2 * math.pi * f_hz * self.period_s), math.sin(2 * math.pi * f_hz * self.period_s))
        b0, b1, b2 = self._b
        a1, a2 = self._a
        zi = 1 / z
        return (b0 + b1 * zi + b2 * zi * zi) / (1 + a1 * zi + a2 * zi * zi)
