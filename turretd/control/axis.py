"""One axis of the turret: feedback filter → position law → (rate loop) → driver command.

Two structures:

* ``paper``: the position law's output is the armature voltage (the paper's simulations).
* ``cascade``: the position law's output is a rate command [rad/s], limited to the
  axis's rate limit; with ``rate_feedforward`` the reference's own rate is added to it (the
  sum held within the same limit); a PI loop on the gyro rate turns it into a current
  command [A] for the driver's current loop (the paper's turret, Fig. 9); with
  ``inertia_feedforward`` the reference's acceleration times the axis's inertia, as a
  current, is added to the rate loop's output (inside its limit). With
  ``feedforward_delay_cycles`` the feedback (the position law's error and the rate fed
  forward to the rate loop) takes the reference of that many cycles ago, while the currents
  fed forward take the present one (the inertia's; the friction's on the commanded rate holds
  the delayed reference rate): the load answers a current a cycle or two after it is computed
  (the command's cycle, the gyro's filter), and without the delay the feedback fights
  that lag (on geared-50kg's elevation a 0.1° move overshot by 0.16 mrad with the friction fed
  forward, or stuck 0.13 mrad short without it).

``update(reference_rad, position_rad, rate_rad_s, dt_s, reference_rate_rad_s=0,
reference_accel_rad_s2=0) -> command``
(V or A). Pure: no I/O, no clock. Intermediate values stay on the object for telemetry.
"""

from __future__ import annotations

import math
from typing import Protocol

from .feedback_filter import FeedbackFilter
from .rate_loop import RatePI


class PositionLaw(Protocol):
    kp: float
    saturated: bool

    def reset(self) -> None: ...

    def update(self, error: float, rate: float, dt: float) -> float: ...


STRUCTURES = ("paper", "cascade")


class AxisController:
    __slots__ = ("structure", "law", "feedback", "rate_loop", "error", "position_output",
                 "command", "filtered_position", "rate_feedforward", "rate_command_limit",
                 "inertia_feedforward", "friction_feedforward", "adaptation", "inner_anti_windup", "approach_accel", "_law_limit",
                 "_delay", "_delayed", "_delay_at", "friction_on_command")

    def __init__(self, structure: str, law: PositionLaw, feedback: FeedbackFilter,
                 rate_loop: RatePI | None = None, rate_feedforward: bool = False,
                 rate_command_limit: float | None = None, inertia_feedforward=None,
                 friction_feedforward=None, adaptation=None, inner_anti_windup: bool = False,
                 approach_accel: float | None = None, feedforward_delay_cycles: int = 0,
                 friction_on_command: bool = False):
        """``rate_feedforward`` (cascade): the reference's own rate is added to the law's rate
        command, the sum held within ``rate_command_limit`` [rad/s]. ``inertia_feedforward``
        (cascade): an object whose ``current(accel_rad_s2)`` is the current [A] that
        accelerates the axis so (:class:`turretd.control.los_loop.InertiaFeedForward`);
        ``friction_feedforward`` (cascade): one whose ``current(rate_rad_s, angle_rad)`` is the
        current that overcomes the joint's friction and unbalance at the reference's rate
        (:class:`turretd.control.los_loop.FrictionFeedForward`). ``adaptation`` (cascade): an
        :class:`turretd.control.inertia_estimate.InertiaAdaptation` on ``rate_loop``, given
        each period the current commanded the period before, the rate and the position.
        ``inner_anti_windup`` (cascade): while the rate loop's output is at its limit, the
        position law's integral does not advance in that direction (the law's
        ``inner_limit``). ``approach_accel`` [rad/s²] (cascade, with ``rate_feedforward``): the law's rate command is also
        limited to ``√(2·a·|e|)``, the rate from which the axis can stop at ``a`` within the
        error, so a large error (a raw step) is closed without overshooting it; below
        ``2·a/kP²`` the law is linear and this does not act. ``feedforward_delay_cycles``
        (cascade, with ``rate_feedforward``): the feedback's reference and reference rate are
        those of that many cycles ago (the module's docstring). ``friction_on_command``: the
        friction fed forward at the rate the rate loop is commanded (the law's and the
        reference's) instead of the reference's alone, so an axis held short of its target
        by friction, the reference at rest, gets the friction in the direction its law asks
        for (it breaks away) rather than waiting for the integrals to wind up past it."""
        if feedforward_delay_cycles < 0:
            raise ValueError(f"feedforward_delay_cycles must be >= 0, got {feedforward_delay_cycles}")
        if structure not in STRUCTURES:
            raise ValueError(f"structure must be one of {STRUCTURES}, got {structure!r}")
        if (structure == "cascade") != (rate_loop is not None):
            raise ValueError("the cascade structure needs a rate loop; the paper structure has none")
        self.structure = structure
        self.law = law
        self.feedback = feedback
        self.rate_loop = rate_loop
        self.rate_feedforward = rate_feedforward and rate_loop is not None
        self.rate_command_limit = rate_command_limit
        self.inertia_feedforward = inertia_feedforward if rate_loop is not None else None
        self.friction_feedforward = friction_feedforward if rate_loop is not None else None
        self.adaptation = adaptation if rate_loop is not None else None
        self.inner_anti_windup = inner_anti_windup and rate_loop is not None and hasattr(law, "inner_limit")
        # Only with the rate fed forward: without it the law alone carries a jog's rate, and
        # √(2·a·|e|) would hold a following error of rate²/(2a) (0.4 rad at 2 rad/s and 5 rad/s²).
        self.approach_accel = (approach_accel if rate_loop is not None and self.rate_feedforward
                               and hasattr(law, "output_limit") else None)
        self._law_limit = getattr(law, "output_limit", None)
        self._delay = feedforward_delay_cycles if self.rate_feedforward else 0
        self.friction_on_command = friction_on_command
        self._delayed: list | None = None      # the last _delay + 1 (reference, rate), a ring
        self._delay_at = 0
        self.reset()

    @property
    def command_kind(self) -> str:
        """``"voltage"`` [V] for the paper structure, ``"current"`` [A] for the cascade."""
        return "voltage" if self.rate_loop is None else "current"

    def reset(self) -> None:
        self._delayed = None
        self.law.reset()
        self.feedback.reset()
        if self.rate_loop is not None:
            self.rate_loop.reset()
        if getattr(self, "adaptation", None) is not None:
            self.adaptation.restart()
        self.error = self.position_output = self.command = self.filtered_position = 0.0

    def resume(self) -> None:
        """Take over again after something else drove the rate loop (an identification
        excitation): the position law and the feedback filter start afresh from the next
        sample; the rate loop keeps its integral (the torque that holds the axis)."""
        self._delayed = None
        self.law.reset()
        self.feedback.reset()
        if self.adaptation is not None:
            self.adaptation.restart()
        self.error = self.position_output = self.filtered_position = 0.0
        if self.rate_loop is not None:
            self.command = self.rate_loop.output

    def update(self, reference_rad: float, position_rad: float, rate_rad_s: float,
               dt_s: float, reference_rate_rad_s: float = 0.0, reference_accel_rad_s2: float = 0.0) -> float:
        fb_reference, fb_rate = reference_rad, reference_rate_rad_s
        if self._delay:
            ring = self._delayed
            if ring is not None and self.rate_loop.output != self.command:
                ring = None    # something else drove the rate loop (a LOS mode, a stop ramp): the
                               # references held are of before it
            if ring is None:   # (re)started: the reference has been this one all along
                ring = self._delayed = [(reference_rad, reference_rate_rad_s)] * (self._delay + 1)
                self._delay_at = 0
            k = self._delay_at
            ring[k] = (reference_rad, reference_rate_rad_s)
            k = self._delay_at = (k + 1) % len(ring)
            fb_reference, fb_rate = ring[k]     # the oldest: _delay cycles ago
        y = self.feedback.update(position_rad)
        self.filtered_position = y
        e = fb_reference - y
        self.error = e
        rl = self.rate_loop
        if self.inner_anti_windup:
            self.law.inner_limit = (1.0 if rl.output > 0 else -1.0) if rl.saturated else 0.0
        a = self.approach_accel
        if a is not None:
            stop = math.sqrt(2.0 * a * abs(e))
            base = self._law_limit
            self.law.output_limit = stop if stop < base else base
        u = self.law.update(e, rate_rad_s, dt_s)
        self.position_output = u
        if rl is not None:
            ad = self.adaptation
            if ad is not None:
                if rl.output != self.command:
                    # Something else drove the rate loop last period (a stop ramp, a LOS mode)
                    # or it was reset: this controller's last command is not what flowed.
                    ad.restart()
                else:
                    ad.observe(self.command, rate_rad_s, position_rad)
            if self.rate_feedforward and fb_rate:
                u += fb_rate
                lim = self.rate_command_limit
                if lim is not None and (u > lim or u < -lim):
                    u = lim if u > 0 else -lim
            i_ff = 0.0
            ff = self.inertia_feedforward
            if ff is not None and reference_accel_rad_s2:
                i_ff = ff.current(reference_accel_rad_s2)
            ff = self.friction_feedforward
            if ff is not None:
                i_ff += ff.current(u if self.friction_on_command else reference_rate_rad_s, position_rad)
            u = rl.update(u - rate_rad_s, dt_s, i_ff)
        self.command = u
        return u
