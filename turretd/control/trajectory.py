"""Smooth references: moves, jogs and stops under a rate and an acceleration limit.

An online time-optimal generator (a trapezoidal profile recomputed every cycle): toward a
position target the reference rate is the largest that can still stop at the target,
``v_des = sign(d)·min(v_max, √(2·a_max·|d|))`` (in its discrete-time form), and the rate moves toward it by at most
``a_max·dt`` per cycle. Retargeting in motion, jogging at a rate (target rate instead of
position) and stopping (target rate 0) are the same law, so there is no profile to re-plan
and no discontinuity. Pure: ``update(dt)`` with the state inside.
"""

from __future__ import annotations

import math

HOLD, MOVE, JOG = "hold", "move", "jog"


class ReferenceGenerator:
    __slots__ = ("position", "rate", "target", "target_rate", "mode", "rate_max", "accel_max", "done",
                 "_rate_lim", "_accel_lim")

    def __init__(self, position: float, rate_max: float, accel_max: float):
        if not (rate_max > 0 and accel_max > 0):
            raise ValueError(f"rate and acceleration limits must be > 0, got {rate_max}, {accel_max}")
        self.rate_max, self.accel_max = rate_max, accel_max
        self._rate_lim, self._accel_lim = rate_max, accel_max
        self.hold(position)

    def hold(self, position: float) -> None:
        """Stand still at ``position`` from now on (no motion, no ramp)."""
        self.position, self.rate = position, 0.0
        self.target, self.target_rate = position, 0.0
        self.mode = HOLD
        self.done = True

    def move_to(self, target: float, rate_max: float | None = None, accel_max: float | None = None) -> None:
        """Go to ``target`` [rad], no faster than the limits (each at most the configured one)."""
        self.target = target
        self.mode = MOVE
        self.done = False
        self._limits(rate_max, accel_max)

    def jog(self, rate: float, accel_max: float | None = None) -> None:
        """Turn at ``rate`` [rad/s] until told otherwise."""
        self.target_rate = rate
        self.mode = JOG
        self.done = False
        self._limits(None, accel_max)

    def stop(self) -> None:
        """Decelerate to rest at the acceleration limit, then hold there."""
        self.jog(0.0)

    def _limits(self, rate_max, accel_max) -> None:
        self._rate_lim = min(self.rate_max, rate_max) if rate_max else self.rate_max
        self._accel_lim = min(self.accel_max, accel_max) if accel_max else self.accel_max

    def update(self, dt: float) -> float:
        """Advance by ``dt`` [s]; return the reference position [rad]."""
        if self.mode == HOLD:
            return self.position
        a = self._accel_lim
        step = a * dt
        if self.mode == MOVE:
            d = self.target - self.position
            # Arrived: one cycle's deceleration from rest, and at most one cycle's travel away.
            if abs(self.rate) <= step and abs(d) <= step * dt:
                self.hold(self.target)
                return self.position
            # The fastest rate from which decelerating by a·dt per cycle still stops at the
            # target: the discrete form of √(2·a·|d|), so the limit holds to the last cycle.
            v_stop = step * (math.sqrt(0.25 + 2.0 * abs(d) / (step * dt)) - 0.5)
            v_des = math.copysign(min(self._rate_lim, v_stop), d)
        else:
            v_des = self.target_rate
        dv = v_des - self.rate
        self.rate += step if dv > step else (-step if dv < -step else dv)
        self.position += self.rate * dt
        if self.mode == JOG and self.target_rate == 0.0 and self.rate == 0.0:
            self.hold(self.position)
        return self.position
