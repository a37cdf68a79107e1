"""The per-axis lifecycle: states, what each allows, and every transition in one place.

========  ===========================================  ==========================================
state     what is powered                              what is allowed
========  ===========================================  ==========================================
starting  nothing: the driver's output is off, the     status only; the daemon waits for every
          brake engaged; sensors not yet heard         sensor of the axis to report
idle      sensors live and read every cycle; the       enable, gains, clear-faults (no-op),
          driver's output off, brake engaged           status, config
enabled   the driver drives the motor; the position    move, rate (jog), stop, step, disable,
          loop follows the reference generator         status (gains: refused, disable first)
fault     driver output off, brake engaged; the fault  clear-faults (only once the cause is gone),
          is latched with code, reason and time        disable, status
========  ===========================================  ==========================================

Transitions: starting → idle when the axis's sensors are live; idle → enabled on enable;
enabled → idle on disable (and at shutdown, after the axis is brought to rest); any state
→ fault on a latched fault; fault → idle on clear-faults once the cause is gone. A fault is
never cleared by itself.
"""

from __future__ import annotations

from dataclasses import dataclass

STARTING, IDLE, ENABLED, FAULT = "starting", "idle", "enabled", "fault"
STATES = (STARTING, IDLE, ENABLED, FAULT)
STATE_CODES = {s: k for k, s in enumerate(STATES)}

ALLOWED = {
    STARTING: {"status", "config"},
    IDLE: {"status", "config", "enable", "disable", "gains", "clear_faults"},
    ENABLED: {"status", "config", "disable", "move", "rate", "stop", "step", "clear_faults"},
    FAULT: {"status", "config", "disable", "clear_faults"},
}


@dataclass(frozen=True)
class Fault:
    code: str
    reason: str
    t_s: float

    def as_dict(self) -> dict:
        return {"code": self.code, "reason": self.reason, "t_s": self.t_s}


class Lifecycle:
    """The state of one axis. Methods return None when done, or the reason for a refusal."""

    __slots__ = ("state", "fault")

    def __init__(self):
        self.state = STARTING
        self.fault: Fault | None = None

    @property
    def output_on(self) -> bool:
        return self.state == ENABLED

    def allows(self, command: str) -> str | None:
        if command in ALLOWED[self.state]:
            return None
        if self.state == FAULT:
            return f"axis in fault ({self.fault.code}: {self.fault.reason}); clear the fault first"
        if command == "gains" and self.state == ENABLED:
            return "gains change only while the axis is idle: disable it first"
        return f"{command} is not allowed while the axis is {self.state}"

    def sensors_live(self) -> None:
        if self.state == STARTING:
            self.state = IDLE

    def enable(self) -> str | None:
        refusal = self.allows("enable")
        if refusal:
            return refusal
        self.state = ENABLED
        return None

    def disable(self) -> None:
        if self.state == ENABLED:
            self.state = IDLE

    def latch(self, code: str, reason: str, t_s: float) -> bool:
        """Enter fault; True if this is a new fault (a latched one is kept, not overwritten)."""
        if self.state == FAULT:
            return False
        self.state = FAULT
        self.fault = Fault(code, reason, t_s)
        return True

    def clear(self, cause_present: str | None) -> str | None:
        """Back to idle; refused (with the reason) while ``cause_present`` names a live cause."""
        if self.state != FAULT:
            return None
        if cause_present:
            return f"cannot clear {self.fault.code}: {cause_present}"
        self.state = IDLE
        self.fault = None
        return None
