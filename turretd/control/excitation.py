"""The identification's excitations: what an axis under its rate loop is driven with, cycle by
cycle, while its mechanics are measured. Pure laws: numbers in, numbers out, no I/O. The
offline identification (:mod:`turretd.analysis.identify`) and the daemon's ``excite`` verb
(:mod:`turretd.daemon.exciting`) run the same objects, so the live and the offline records
are the same experiment.

* :class:`SweepExcitation` (``identify``): a rate reference of a slow sine (the axis moves
  both ways, the rate mostly away from zero, so Coulomb friction shows as a step at each
  reversal) plus a multisine over :data:`BAND_HZ` (the inertia at every frequency of the rate
  loop's band), and a weak position loop about the sine's own path. The path starts where
  the axis is and goes to the side with more room, ``2·excursion`` out and back.
* :class:`ResonanceExcitation` (``resonance``): a steady rate (the axis never reverses:
  Coulomb friction is a constant torque, not stick-slip), a weak position loop about its
  ramp, and a periodic multisine of current over :data:`RESONANCE_BAND_HZ` added to the rate
  loop's output; the rate loop runs at :data:`RESONANCE_GAIN` of its gains and without its
  notch, so an axis that rings under the full loop stays quiet.

Each has ``cycles`` (its length), ``update(k, position) -> (rate_ref, current_add)`` for cycle
``k`` (0 the first), the envelope it must stay in (``lo``, ``hi``) and the exogenous signal
the frequency response is taken against (``exogenous``). A plan that does not fit in the
axis's travel raises ValueError with the reason.
"""

from __future__ import annotations

import math

import numpy as np

BAND_HZ = (2.5, 40.0)         # the multisine's band (below 2.5 Hz the slow sweep's reversals leak in)
NPERSEG = 2048                # Welch segments [samples]: 0.49 Hz bins at 1 kHz
MULTISINE_LINES = 24
HOLD_GAIN = 2.0               # (rad/s)/rad: the weak position loop about the planned path
RESONANCE_BAND_HZ = (20.0, 300.0)   # the resonance search's current multisine
RESONANCE_GAIN = 0.25         # the rate loop's gains during the search
RESONANCE_PERIOD = 1024       # samples per period of its periodic multisine at 1 kHz (0.98 Hz lines)
RESONANCE_LINES = 32
RESONANCE_RATE_MAX = 0.3      # the search's steady rate [rad/s], at most
ENVELOPE_MARGIN = 1.2         # the path's excursion times this must fit in the travel


def multisine_hz(period_s: float, band_hz: tuple[float, float] = BAND_HZ, lines: int = MULTISINE_LINES) -> np.ndarray:
    """The multisine's lines: a log grid of ``lines`` over ``band_hz`` snapped to the Welch bins
    (each line excites one bin; the frequency response is read at those bins only)."""
    df = 1.0 / (period_s * NPERSEG)
    return np.unique(np.round(np.geomspace(*band_hz, lines) / df)) * df


def multisine(n: int, period_s: float, total: float, seed: int) -> np.ndarray:
    """Sines at :func:`multisine_hz` with random phases (``seed``), summing to at most ``total``."""
    t = np.arange(n) * period_s
    freqs = multisine_hz(period_s)
    phases = np.random.default_rng(seed).uniform(0, 2 * np.pi, len(freqs))
    x = sum(np.sin(2 * np.pi * f * t + p) for f, p in zip(freqs, phases))
    return total * x / len(freqs)


def _travel(lo: float | None, hi: float | None) -> tuple[float, float]:
    return (-math.inf if lo is None else lo), (math.inf if hi is None else hi)


class SweepExcitation:
    kind = "identify"
    gain_scale = 1.0

    def __init__(self, start_rad: float, period_s: float, duration_s: float, sweep_rate_rad_s: float,
                 sweep_hz: float, multisine_rad_s: float, seed: int,
                 position_min_rad: float | None, position_max_rad: float | None, direction: int | None = None):
        """``direction``: +1 or −1, the side the path goes to (default: the side with more room)."""
        if not duration_s >= 4.0:
            raise ValueError(f"the identification needs at least 4 s of motion, got {duration_s}")
        if not (sweep_rate_rad_s > 0 and sweep_hz > 0 and multisine_rad_s > 0):
            raise ValueError("the excitation's amplitudes (sweep and multisine) and frequency must be > 0")
        lo, hi = _travel(position_min_rad, position_max_rad)
        self.excursion = sweep_rate_rad_s / (2 * math.pi * sweep_hz)
        reach = 2 * self.excursion * ENVELOPE_MARGIN
        if direction is None:
            direction = 1 if hi - start_rad >= start_rad - lo else -1
        if direction not in (1, -1):
            raise ValueError(f"direction must be +1 or -1, got {direction!r}")
        far = start_rad + direction * reach
        if not lo <= far <= hi or not lo <= start_rad <= hi:
            room = max(hi - start_rad, start_rad - lo)
            raise ValueError(f"the sweep's path does not fit in the travel: it goes {2 * self.excursion:.3f} rad "
                             f"(with its margin {reach:.3f} rad) from {start_rad:.3f} rad; the axis has {room:.3f} rad of travel on its roomier side "
                             f"within [{lo:g}, {hi:g}] rad: lower the sweep rate, raise its frequency, or move "
                             f"the axis away from its limit first")
        self.start, self.direction, self.period = start_rad, direction, period_s
        self.cycles = int(round(duration_s / period_s))
        self.sweep_rate, self.w = sweep_rate_rad_s, 2 * math.pi * sweep_hz
        # The multisine sample by sample (a few µs a cycle): the daemon plans at a cycle
        # boundary, and the whole array took 73 ms to build there. ``exogenous`` builds it
        # for the fit, off the loop.
        freqs = multisine_hz(period_s)
        self._lines = [(2 * math.pi * float(f), float(p)) for f, p in
                       zip(freqs, np.random.default_rng(seed).uniform(0, 2 * np.pi, len(freqs)))]
        self._scale = multisine_rad_s / len(freqs)
        self._ms_args = (multisine_rad_s, seed)
        self._exogenous = None
        a, b = start_rad - 0.1 * reach * direction, start_rad + reach * direction
        self.lo, self.hi = min(a, b), max(a, b)    # the envelope: a wandering axis is aborted
        self.rate_ref = 0.0

    @property
    def exogenous(self) -> np.ndarray:
        """The multisine over the run (the instrument of the frequency response)."""
        if self._exogenous is None:
            self._exogenous = multisine(self.cycles, self.period, *self._ms_args)
        return self._exogenous

    def path(self, k: int) -> float:
        return self.start + self.direction * self.excursion * (1 - math.cos(self.w * k * self.period))

    def update(self, k: int, position: float) -> tuple[float, float]:
        """The rate reference [rad/s] and the current added to the rate loop's output [A]."""
        t = k * self.period
        ms = self._scale * sum(math.sin(w * t + p) for w, p in self._lines)
        r = (self.direction * self.sweep_rate * math.sin(self.w * t) + ms
             + HOLD_GAIN * (self.path(k) - position))
        self.rate_ref = r
        return r, 0.0

    def plan(self) -> dict:
        return {"kind": self.kind, "start_rad": self.start, "direction": self.direction, "cycles": self.cycles,
                "envelope_rad": [self.lo, self.hi]}


class ResonanceExcitation:
    kind = "resonance"
    gain_scale = RESONANCE_GAIN

    def __init__(self, start_rad: float, period_s: float, duration_s: float, current_a: float, seed: int,
                 position_min_rad: float | None, position_max_rad: float | None, direction: int | None = None):
        if not (duration_s >= 4.0 and current_a > 0):
            raise ValueError("the resonance search needs at least 4 s and a current amplitude > 0")
        lo, hi = _travel(position_min_rad, position_max_rad)
        self.period = period_s
        self.npp = max(256, int(round(RESONANCE_PERIOD * 1e-3 / period_s)))   # about 1 s, whatever the loop rate
        self.periods = int(duration_s / (self.npp * period_s)) - 1            # the first period is the transient
        if self.periods < 3:
            raise ValueError(f"the resonance search needs at least {4 * self.npp * period_s:g} s")
        df = 1.0 / (self.npp * period_s)
        band = (RESONANCE_BAND_HZ[0], min(RESONANCE_BAND_HZ[1], 0.4 / period_s))   # below Nyquist, with room
        if band[1] <= 2 * band[0]:
            raise ValueError(f"a loop at {1 / period_s:g} Hz is too slow for the resonance search over "
                             f"{RESONANCE_BAND_HZ[0]:g}-{RESONANCE_BAND_HZ[1]:g} Hz: use a resonance search of 0 s")
        self.band = band
        self.bins = np.unique(np.round(np.geomspace(*band, RESONANCE_LINES) / df).astype(int))
        phases = np.random.default_rng(seed).uniform(0, 2 * np.pi, len(self.bins))
        tt = np.arange(self.npp) * period_s
        one = sum(np.sin(2 * np.pi * k * df * tt + p) for k, p in zip(self.bins, phases))
        self.one = current_a * one / np.max(np.abs(one))
        self.cycles = (self.periods + 1) * self.npp + 1   # one more: the rate the last period leaves
        span = self.cycles * period_s
        if direction is None:
            direction = 1 if hi - start_rad >= start_rad - lo else -1
        room = (hi - start_rad) if direction > 0 else (start_rad - lo)
        room = min(room, 2 * math.pi)
        self.rate = direction * min(RESONANCE_RATE_MAX, 0.7 * room / span)
        if not abs(self.rate) >= 0.02:
            raise ValueError(f"the resonance search needs room for a steady rate of at least 0.02 rad/s over "
                             f"{span:g} s; the axis has {room:.3f} rad toward its limit: move it away first")
        self.start, self.direction = start_rad, direction
        end = start_rad + self.rate * span
        pad = 0.15 * abs(self.rate) * span + 0.02
        self.lo, self.hi = min(start_rad, end) - pad, max(start_rad, end) + pad
        self.lo, self.hi = max(self.lo, lo), min(self.hi, hi)
        self.exogenous = np.resize(self.one, self.cycles)
        self.rate_ref = 0.0

    def path(self, k: int) -> float:
        return self.start + self.rate * k * self.period

    def update(self, k: int, position: float) -> tuple[float, float]:
        r = self.rate + HOLD_GAIN * (self.path(k) - position)
        self.rate_ref = r
        return r, float(self.one[k % self.npp])

    def plan(self) -> dict:
        return {"kind": self.kind, "start_rad": self.start, "direction": self.direction, "cycles": self.cycles,
                "rate_rad_s": self.rate, "envelope_rad": [self.lo, self.hi]}


def detune(rate_loop, exc) -> tuple:
    """Put ``rate_loop`` in the excitation's shape (its gains scaled, no notch during the
    resonance search); returns what :func:`restore` puts back. The integral is kept (it is
    stored as the sum of ``ki·e·dt``: scaling ``ki`` does not bump it)."""
    saved = (rate_loop.kp, rate_loop.ki, rate_loop.output_filter)
    if exc.gain_scale != 1.0:
        rate_loop.kp, rate_loop.ki = exc.gain_scale * rate_loop.kp, exc.gain_scale * rate_loop.ki
        rate_loop.output_filter = None
    return saved


def restore(rate_loop, saved: tuple) -> None:
    rate_loop.kp, rate_loop.ki, rate_loop.output_filter = saved


def command(exc, rate_loop, k: int, position: float, rate: float, dt: float) -> float:
    """Cycle ``k`` of ``exc`` under ``rate_loop``: the current command [A] (the excitation's
    current inside the rate loop's limit)."""
    r, i_add = exc.update(k, position)
    return rate_loop.update(r - rate, dt, i_add)
