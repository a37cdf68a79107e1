"""The checks the loop makes every cycle, as pure objects with their state inside.

:class:`LeakyBucket` turns a stream of counted errors into a fault only when they come
faster than a budget (single errors are counted, not faults). :class:`AxisGuard` holds one
axis's resolved trip levels and checks motion and driver feedback against them; each check
returns None or ``(code, reason)``. :func:`unwrap` makes a one-turn encoder continuous.
"""

from __future__ import annotations

import math

from turretd.config.schema import AxisConfig, LoopConfig

TWO_PI = 2.0 * math.pi


class LeakyBucket:
    """Errors pour in, ``capacity`` drains per ``window_s``; over ``capacity`` trips."""

    __slots__ = ("capacity", "drain_per_s", "level", "_last")

    def __init__(self, capacity: float, window_s: float):
        self.capacity = capacity
        self.drain_per_s = capacity / window_s
        self.level = 0.0
        self._last = 0

    def add(self, count: float, dt: float) -> bool:
        """Add ``count`` new errors after ``dt`` seconds; True once over capacity. The level
        overflows at twice the capacity (what pours in beyond is lost, as from a real bucket),
        so a link that is clean again is calm within one and a half windows."""
        level = max(0.0, self.level - self.drain_per_s * dt) + count
        self.level = level if level < 2.0 * self.capacity else 2.0 * self.capacity
        return level > self.capacity

    def feed_total(self, total: int, dt: float) -> bool:
        """As :meth:`add`, from a running total (counters kept elsewhere)."""
        new, self._last = total - self._last, total
        return self.add(new, dt)

    @property
    def calm(self) -> bool:
        return self.level <= self.capacity / 2


ACCEPTED, REPEATED, REJECTED = 1, 0, -1


class ReadingGuard:
    """Plausibility of one sensor's successive readings, before any unwrapping.

    A reading ``n`` device ticks after the last accepted one may differ from it by at most
    ``per_tick·n + margin`` (``circular``: the difference taken modulo 2π, for a one-turn
    encoder, and never more than π/2). ``n`` is the frames' counter difference, but never
    more than the loop's own clock allows since the last accepted reading (+2 ticks): a
    frame cannot buy itself a larger allowance by claiming a later counter. Anything
    further is rejected and counted, and the last accepted value stays: one frame, however
    well formed, cannot move where the axis is by more than the axis can move, and cannot
    change an azimuth's turn count. A frame with the last accepted counter is a repeat: not
    a new reading.

    After a stall the axis may have moved beyond any allowance. When ``resync_frames``
    rejected readings in a row agree with each other (each within the allowance of the one
    before), the stream is consistent but displaced: :attr:`resync_due` says so, and the
    caller re-seeds the guard (:meth:`seed`) by the documented procedure (the loop picks the
    turn nearest the position the gyro predicts, and says so in an event).
    """

    __slots__ = ("per_tick", "margin", "circular", "tick_s", "cap", "resync_frames", "last", "counter",
                 "t", "rejected", "resyncs", "_cand", "_cand_counter", "_cand_run")

    def __init__(self, per_tick: float, margin: float, circular: bool = False, tick_s: float = 1e-3,
                 resync_frames: int = 20):
        self.per_tick, self.margin, self.circular = per_tick, margin, circular
        self.tick_s = tick_s
        self.cap = 0.5 * math.pi if circular else math.inf
        self.resync_frames = resync_frames
        self.last = 0.0
        self.counter = 0
        self.t = 0.0
        self.rejected = 0
        self.resyncs = 0
        self._cand = None
        self._cand_counter = 0
        self._cand_run = 0

    def seed(self, value: float, counter: int, t: float) -> None:
        self.last, self.counter, self.t = value, counter, t
        self._cand, self._cand_run = None, 0

    def _diff(self, a: float, b: float) -> float:
        d = a - b
        return math.remainder(d, TWO_PI) if self.circular else d

    def check(self, value: float, counter: int, t: float) -> int:
        """ACCEPTED, REPEATED or REJECTED; ``t``: the loop's time now [s]."""
        n = (counter - self.counter) & 0xFF
        if n == 0:
            return REPEATED
        n_clock = int((t - self.t) / self.tick_s) + 2
        if n_clock < n:
            n = n_clock
        allowance = self.per_tick * n + self.margin
        if allowance > self.cap:
            allowance = self.cap
        if abs(self._diff(value, self.last)) <= allowance:   # also refuses NaN
            self.last, self.counter, self.t = value, counter, t
            self._cand, self._cand_run = None, 0
            return ACCEPTED
        self.rejected += 1
        if self._cand is not None and abs(self._diff(value, self._cand)) <= (
                self.per_tick * max(1, (counter - self._cand_counter) & 0xFF) + self.margin):
            self._cand_run += 1
        else:
            self._cand_run = 1
        self._cand, self._cand_counter = value, counter
        return REJECTED

    @property
    def rejecting(self) -> bool:
        """The latest reading was rejected (and none accepted since)."""
        return self._cand_run > 0

    @property
    def resync_due(self) -> bool:
        return self._cand_run >= self.resync_frames


def unwrap(previous: float, raw: float) -> float:
    """The multi-turn angle nearest ``previous`` whose angle modulo 2π is ``raw``'s."""
    return previous + math.remainder(raw - previous, TWO_PI)


def nearest_equivalent(current: float, angle: float) -> float:
    """On a continuous axis, where ``angle`` (any turn) is reached the short way from ``current``."""
    return current + math.remainder(angle - current, TWO_PI)


class AxisGuard:
    """One axis's limits resolved to numbers (defaults derived from the plant)."""

    __slots__ = ("pos_lo", "pos_hi", "following_max", "overspeed", "current_trip", "v_lo", "v_hi",
                 "temp_max", "allowance", "floor")

    def __init__(self, axis: AxisConfig, rate_limit: float, current_mode: bool):
        lim = axis.limits
        m = lim.position_margin_rad
        self.pos_lo = -math.inf if lim.position_min_rad is None else lim.position_min_rad - m
        self.pos_hi = math.inf if lim.position_max_rad is None else lim.position_max_rad + m
        self.following_max = lim.following_error_max_rad
        self.overspeed = lim.overspeed_rad_s or 1.5 * rate_limit
        most = axis.driver.current_limit_a if current_mode else axis.driver.voltage_limit_v / axis.motor.resistance_ohm
        self.current_trip = lim.current_trip_a or 1.5 * most
        v = axis.driver.voltage_limit_v
        self.v_lo = lim.bus_voltage_min_v or 0.75 * v
        self.v_hi = lim.bus_voltage_max_v or 1.25 * v
        self.temp_max = lim.temperature_max_c
        self.allowance = self.floor = 0.0

    def stepped(self, error: float) -> None:
        """The reference stepped (a step test): allow this following error, shrinking as the
        error does, but never below a quarter of the step (its overshoot) until :meth:`smooth`."""
        self.allowance = abs(error)
        self.floor = 0.25 * abs(error)

    def smooth(self) -> None:
        """The reference moves smoothly again (a move, jog or stop): the allowance only shrinks."""
        self.floor = 0.0

    def reset(self) -> None:
        self.allowance = self.floor = 0.0

    def motion(self, ref: float, pos: float, rate: float) -> tuple[str, str] | None:
        """Checks of an enabled axis: position limits, overspeed, following error."""
        if pos < self.pos_lo or pos > self.pos_hi:
            return "position_limit", f"position {pos:.4f} rad outside [{self.pos_lo:.4f}, {self.pos_hi:.4f}] rad"
        if abs(rate) > self.overspeed:
            return "overspeed", f"rate {rate:.3f} rad/s beyond {self.overspeed:.3f} rad/s"
        err = ref - pos
        e = abs(err)
        if e < self.allowance:
            self.allowance = max(e, self.floor)  # after a step it follows the error down, never up
        if e > self.following_max + self.allowance:
            return "following_error", (f"following error {err:.4f} rad beyond {self.following_max:g} rad"
                                       + (f" + {self.allowance:.4f} rad of a step" if self.allowance else ""))
        return None

    def feedback(self, current: float, voltage: float, temperature: float) -> tuple[str, str] | None:
        """Checks of a driver feedback frame."""
        if abs(current) > self.current_trip:
            return "overcurrent", f"driver current {current:.2f} A beyond {self.current_trip:.2f} A"
        if not self.v_lo <= voltage <= self.v_hi:
            return "bus_voltage", f"bus voltage {voltage:.1f} V outside [{self.v_lo:.1f}, {self.v_hi:.1f}] V"
        if temperature > self.temp_max:
            return "overtemperature", f"driver at {temperature:.0f} °C, above {self.temp_max:g} °C"
        return None


def stale_cycles(seconds: float, loop: LoopConfig) -> int:
    return max(1, int(round(seconds * loop.rate_hz)))
