"""The update stage of the loop, per axis: what the axis is commanded to do this cycle.

A stopping axis follows its controlled stop's ramp (:mod:`turretd.daemon.stops`); an
enabled one under an identification excitation takes its current (:mod:`turretd.daemon.exciting`),
the motion guard watching limits and overspeed; one driven by a line-of-sight mode takes the LOS loop's current
(:mod:`turretd.daemon.sightline`), its motion guard still watching limits and overspeed; an
enabled one otherwise its reference generator (moves, jogs, stops under rate and acceleration
limits; a profile's move is a step of the reference), checked by the motion guard
(position limits, overspeed, following error), then its controller; any other axis
commands nothing. A non-finite value latches ``control_error`` on that axis only.
"""

from __future__ import annotations

import math

from turretd.control.trajectory import HOLD

from .lifecycle import ENABLED, STOPPING
from .runtime import AxisRuntime
from .stops import ControlledStops


class MotionUpdate:
    def __init__(self, latch, stops: ControlledStops, profile, sight=None, excite=None):
        self.latch, self.stops, self.profile, self.sight, self.excite = latch, stops, profile, sight, excite

    def _excite(self, ax: AxisRuntime, t: float, dt: float) -> bool:
        """An identification excitation drives the axis's rate loop (:mod:`turretd.daemon.exciting`);
        the motion guard watches limits and overspeed (no joint reference to follow)."""
        pos, rate = ax.pos, ax.rate
        tripped = ax.guard.motion(pos, pos, rate)
        if tripped is not None:
            self.excite.end(ax, t, f"{tripped[0]}: {tripped[1]}")
            self.latch(ax, *tripped)
            if ax.lifecycle.state == STOPPING:
                ax.u = self.stops.ramp(ax, rate, dt, t)
            return False
        u, why = self.excite.update(ax, dt, t)
        if u is None:
            self.excite.end(ax, t, why)
            return self._axis(ax, t, dt, None)   # this cycle already under the position law
        ax.u = u
        return False

    def axis(self, ax: AxisRuntime, t: float, dt: float, profile_t: float | None) -> None:
        """One axis: leaves (``ax.ref``, ``ax.u``) and whether it has settled (``ax.settle``:
        holding its target, inside the band for the dwell); ``profile_t``: the profile's
        time, None without a profile running."""
        held = self._axis(ax, t, dt, profile_t)
        ax.settle.update(ax.generator.position - ax.pos if held else None, dt)

    def _axis(self, ax: AxisRuntime, t: float, dt: float, profile_t: float | None) -> bool:
        """True when the reference generator drove the axis this cycle, holding its target."""
        pos, rate = ax.pos, ax.rate
        ax.ref, ax.u = pos, 0.0
        state = ax.lifecycle.state
        if ax.excite is not None and state != ENABLED:   # a fault, a disable, an e-stop: its gains back first
            self.excite.end(ax, t, f"the axis is {state}")
        if state == STOPPING:
            u = self.stops.ramp(ax, rate, dt, t)
            if not math.isfinite(u):
                self.latch(ax, "control_error", f"the stop ramp's command is {u!r}")
            else:
                ax.u = u
            return False
        if state != ENABLED:
            return False
        if ax.excite is not None:
            return self._excite(ax, t, dt)
        los_u = self.sight.drives(ax) if self.sight is not None else None
        if los_u is not None:
            tripped = ax.guard.motion(pos, pos, rate)   # limits and overspeed; no joint reference
            if tripped is not None:
                self.latch(ax, *tripped)
                if ax.lifecycle.state == STOPPING:
                    ax.u = self.stops.ramp(ax, rate, dt, t)
                return False
            if not math.isfinite(los_u):
                self.latch(ax, "control_error", f"non-finite LOS command {los_u!r}")
                return False
            ax.u = los_u
            return False
        gen = ax.generator
        if profile_t is not None:
            target = self.profile.due(ax.name, profile_t)
            if target is not None:
                gen.hold(target)  # a profile move is a step of the reference
                ax.guard.stepped(target - pos)
        ref = gen.update(dt)
        tripped = ax.guard.motion(ref, pos, rate)
        if tripped is not None:
            self.latch(ax, *tripped)
            if ax.lifecycle.state == STOPPING:
                ax.u = self.stops.ramp(ax, rate, dt, t)
            return False
        u = ax.controller.update(ref, pos, rate, dt, gen.rate, gen.accel)
        if not (math.isfinite(u) and math.isfinite(ref)):
            self.latch(ax, "control_error", f"non-finite value in the update: reference {ref!r}, command {u!r}")
            return False
        ax.ref, ax.u = ref, u
        return gen.mode == HOLD
