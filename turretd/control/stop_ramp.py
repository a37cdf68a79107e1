"""The controlled stop (IEC 60204-1 stop category 1, IEC 61800-5-2 SS1-r): a monitored ramp.

After a fault that leaves the axis drivable and sensed, the rate reference falls from the
rate measured at the fault, ``v0``, to zero at the deceleration limit ``a``:
``r(t) = sign(v0)·max(0, |v0| − a·t)``. The cascade's rate loop follows it on the sensor
still trusted (the gyro, or the encoder's rate when the gyro is the one lost); then the
output goes off and the brake on. The ideal stopping distance is ``v0²/(2·a)``.

The ramp is monitored every cycle (the "-r" of SS1-r): the measured rate must stay inside
an envelope around the plan, ``|r(t)| + tolerance_rad_s + tolerance_ratio·|v0|``; outside it
for ``patience`` cycles in a row, or past ``time_limit_s``, the stop is cut short: the caller
switches the output off at once (category 0). Done when the ramp has reached zero and the
rate relative to the structure (``still_rate``: the encoder's, where it is trusted; else the
monitored rate) has been below ``standstill_rad_s`` for ``still_cycles`` cycles in a row.

Pure: ``update(rate, dt) -> (rate_reference, verdict)`` with the state inside; verdict is
None while the ramp goes on, ``"done"`` at standstill, or the reason the stop was cut.
"""

from __future__ import annotations

import math

DONE = "done"


class StopRamp:
    __slots__ = ("v0", "decel", "tolerance_rad_s", "tolerance_ratio", "time_limit_s", "standstill_rad_s",
                 "patience", "still_cycles", "t", "outside", "still", "reference")

    def __init__(self, v0: float, decel: float, time_limit_s: float, tolerance_rad_s: float = 0.1,
                 tolerance_ratio: float = 0.1, standstill_rad_s: float = 0.02, patience: int = 20,
                 still_cycles: int = 5):
        if not (decel > 0 and math.isfinite(decel)):
            raise ValueError(f"deceleration must be > 0 and finite, got {decel}")
        if not (time_limit_s > 0):
            raise ValueError(f"time limit must be > 0, got {time_limit_s}")
        self.v0 = v0 if math.isfinite(v0) else 0.0
        self.decel = decel
        self.time_limit_s = time_limit_s
        self.tolerance_rad_s = tolerance_rad_s
        self.tolerance_ratio = tolerance_ratio
        self.standstill_rad_s = standstill_rad_s
        self.patience = patience
        self.still_cycles = still_cycles
        self.t = 0.0
        self.outside = 0
        self.still = 0
        self.reference = self.v0

    @property
    def ideal_time_s(self) -> float:
        return abs(self.v0) / self.decel

    @property
    def ideal_distance_rad(self) -> float:
        return self.v0 * self.v0 / (2.0 * self.decel)

    def update(self, rate: float, dt: float, still_rate: float | None = None) -> tuple[float, str | None]:
        self.t += dt
        left = abs(self.v0) - self.decel * self.t
        ref = math.copysign(left, self.v0) if left > 0.0 else 0.0
        self.reference = ref
        if not math.isfinite(rate):
            return 0.0, "the trusted rate is not a number"
        envelope = abs(ref) + self.tolerance_rad_s + self.tolerance_ratio * abs(self.v0)
        if abs(rate) > envelope:
            self.outside += 1
            if self.outside >= self.patience:
                return 0.0, (f"ramp not followed: rate {rate:.3f} rad/s outside the planned "
                             f"{abs(ref):.3f} ± {envelope - abs(ref):.3f} rad/s for {self.outside} cycles")
        else:
            self.outside = 0
        still = rate if still_rate is None else still_rate
        self.still = self.still + 1 if (ref == 0.0 and abs(still) < self.standstill_rad_s) else 0
        if self.still >= self.still_cycles:
            return 0.0, DONE
        if self.t >= self.time_limit_s:
            return 0.0, f"no standstill within the SS1 time limit {self.time_limit_s:g} s (rate {rate:.3f} rad/s)"
        return ref, None
