"""The ``excite`` verb in the loop: an identification excitation on one enabled axis.

The excitation (:mod:`turretd.control.excitation`, the same objects the offline
identification runs) is planned from where the axis is, at the command; then, cycle by
cycle, it gives the rate reference and the added current, and the axis's own rate loop
(detuned as the plan asks: a quarter of its gains and no notch for the resonance search)
drives the motor. The motion guard watches the position limits and overspeed as in any
mode, and the axis must stay inside the plan's envelope. The record is what the loop's
state record carries for the axis each cycle (mode ``excite``): position, rate, the
driver's current; the telemetry process gathers it for the reply
(:mod:`turretd.telemetry.service`).

An excitation ends after its cycles, or is aborted, by a fault, a limit, leaving the
envelope, ``stop``, ``disable`` or ``estop``; either way the rate loop gets its gains back
and the axis holds where it is (its reference generator rebased there). Nothing here does
I/O; the end is announced as an event.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from turretd.control import excitation as X

from . import commands as C
from .lifecycle import ENABLED


@dataclass
class ExciteRun:
    plan: object                 # a SweepExcitation or a ResonanceExcitation
    saved: tuple                 # the rate loop's gains and filter, put back at the end
    t_start_s: float
    k: int = 0                   # the next cycle of the plan


def plan_for(ax, cmd, period_s: float):
    """The plan of ``cmd`` from where ``ax`` is (ValueError with the reason if it does not fit)."""
    lim = ax.config.limits
    if cmd.kind == "resonance":
        return X.ResonanceExcitation(ax.position, period_s, cmd.duration_s, cmd.current_a, cmd.seed,
                                     lim.position_min_rad, lim.position_max_rad)
    return X.SweepExcitation(ax.position, period_s, cmd.duration_s, cmd.sweep_rate_rad_s, cmd.sweep_hz,
                             cmd.multisine_rate_rad_s, cmd.seed, lim.position_min_rad, lim.position_max_rad)


class Excitations:
    def __init__(self, period_s: float, event, decimation: int = 1):
        """``decimation``: the state record goes out every this many cycles (an excitation's
        record needs every cycle)."""
        self.period_s, self.event, self.decimation = period_s, event, decimation
        # A plan built once now, off the cycle: numpy's first random generator and first
        # calls cost 20-70 ms, which a first `excite` paid at its cycle boundary.
        try:
            X.SweepExcitation(0.0, period_s, 4.0, 0.1, 0.25, 0.1, 0, None, None)
            X.ResonanceExcitation(0.0, period_s, 6.0, 1.0, 0, None, None)
        except ValueError:   # a loop too slow for the search: `excite` will say so with its reason
            pass

    def begin(self, ax, cmd, t: float) -> dict:
        """Start ``cmd`` on ``ax`` (enabled, checked by the dispatcher): the reply."""
        rl = ax.controller.rate_loop
        if rl is None:
            return C.refuse(f"{ax.name} runs the {ax.controller.structure!r} structure: an excitation runs "
                            f"under the cascade's rate loop")
        if ax.excite is not None:
            return C.refuse(f"{ax.name}: an excitation is running; stop it first")
        if self.decimation > 1:
            return C.refuse(f"the state record goes out every {self.decimation} cycles (zenoh.state_rate_hz below "
                            f"the loop rate): an excitation's record needs every cycle")
        if ax.stepping or ax.generator.mode != "hold":
            doing = "stepping" if ax.stepping else {"move": "moving", "jog": "jogging"}.get(ax.generator.mode,
                                                                                           ax.generator.mode)
            return C.refuse(f"{ax.name} is {doing}: an excitation starts from an axis holding still (stop, or "
                            f"wait for it to settle)")
        try:
            plan = plan_for(ax, cmd, self.period_s)
        except ValueError as err:
            return C.refuse(f"{ax.name}: {err}")
        ax.excite = ExciteRun(plan, X.detune(rl, plan), t)
        ax.guard.smooth()
        self.event("excite", ax.name, None, f"{plan.kind} excitation: {plan.cycles} cycles from "
                                            f"{plan.start:.4f} rad within [{plan.lo:.4f}, {plan.hi:.4f}] rad")
        return {"ok": True, "t_start_s": t, "period_s": self.period_s, **plan.plan()}

    def update(self, ax, dt: float, t: float) -> tuple[float | None, str | None]:
        """This cycle's current command, or (None, why) when the run ends or must abort; after
        the last cycle ``(None, None)``."""
        run = ax.excite
        plan = run.plan
        if run.k >= plan.cycles:
            return None, None
        if not plan.lo <= ax.pos <= plan.hi:
            return None, (f"the axis left the excitation's envelope [{plan.lo:.4f}, {plan.hi:.4f}] rad at "
                          f"{ax.pos:.4f} rad")
        u = X.command(plan, ax.controller.rate_loop, run.k, ax.pos, ax.rate, dt)
        if not math.isfinite(u):
            return None, f"non-finite excitation command {u!r}"
        notch = run.saved[2]
        if notch is not None and ax.controller.rate_loop.output_filter is None:
            notch.update(u)   # set aside for the search: kept fed, so that it comes back without a bump
        run.k += 1
        ax.ref = plan.path(run.k - 1)
        return u, None

    def end(self, ax, t: float, why: str | None = None) -> None:
        """Give the rate loop its gains back; the axis, if still enabled, holds where it is."""
        run = ax.excite
        if run is None:
            return
        ax.excite = None
        X.restore(ax.controller.rate_loop, run.saved)
        if ax.lifecycle.state == ENABLED:   # from where it is, at its rate, to rest, then hold
            ax.controller.resume()
            ax.generator.rebase(ax.position, ax.rate)
            ax.generator.stop()
            ax.guard.smooth()
        done = why is None
        self.event("excite", ax.name, None if done else "excite_aborted",
                   f"{run.plan.kind} excitation done: {run.k} cycles" if done else
                   f"{run.plan.kind} excitation aborted after {run.k} of {run.plan.cycles} cycles: {why}")
