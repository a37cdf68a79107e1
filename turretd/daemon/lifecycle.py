"""The per-axis lifecycle: states, what each allows, and every transition in one place.

========  ===========================================  ==========================================
state     what is powered                              what is allowed
========  ===========================================  ==========================================
starting  nothing: the driver's output is off, the     status only; the daemon waits for every
          brake engaged; sensors not yet heard         sensor of the axis to report
idle      sensors live and read every cycle; the       enable, gains, clear-faults (no-op),
          driver's output off, brake engaged           status, config
enabled   the driver drives the motor; the position    move, rate (jog), stop, step, excite,
          loop follows the reference generator         disable, status (gains: refused, disable
                                                       first)
fault     driver output off, brake engaged; the fault  clear-faults (only once the cause is gone),
          is latched with code, reason and time        disable, status
estop     as fault, for every axis at once: entered    clear-faults (the operator's explicit
          by the estop command                         reset), status
stopping  a controlled stop (IEC 60204-1 category 1,   estop and disable (each cuts the output at
          SS1): the fault is latched, the driver still  once), status; nothing else until the
          drives, decelerating the axis to standstill   axis is at rest
          on the sensor still trusted; then output off
========  ===========================================  ==========================================

Transitions: starting → idle when the axis's sensors are live; idle → enabled on enable;
enabled → idle on disable (and at shutdown, after the axis is brought to rest); any state
→ fault on a latched fault; any state → estop on estop (it replaces a latched fault, which
stays in the fault history); fault or estop → idle on clear-faults once the cause is gone.
A category-1 fault (or a category-1 estop) of an enabled axis goes through ``stopping``
first: enabled → stopping → fault (or estop) once the axis is at rest, or at once when the
monitored ramp is not followed (:mod:`turretd.control.stop_ramp`). An axis whose streams
are not armed yet cannot be cleared back to idle (the daemon refuses: see its
``_fault_cause``), so a fault during start-up never lets an unarmed axis be enabled.
A fault is never cleared by itself. ``estop`` is allowed in every state. The faults and
their causes are in :mod:`turretd.daemon.faults`.
"""

from __future__ import annotations

from dataclasses import dataclass

STARTING, IDLE, ENABLED, FAULT, ESTOP, STOPPING = "starting", "idle", "enabled", "fault", "estop", "stopping"
STATES = (STARTING, IDLE, ENABLED, FAULT, ESTOP, STOPPING)   # codes in telemetry: keep the order
STATE_CODES = {s: k for k, s in enumerate(STATES)}

POWERED = {
    STARTING: "nothing: driver output off, brake engaged; the sensors not yet heard",
    IDLE: "sensors live and read every cycle; driver output off, brake engaged",
    ENABLED: "the driver drives the motor; the position loop follows the reference",
    FAULT: "driver output off, brake engaged; the fault latched with code, reason and time",
    ESTOP: "as fault, every axis at once",
    STOPPING: "the driver still drives: a monitored ramp to standstill on the trusted sensor (SS1), "
              "then output off, brake on",
}

ALLOWED = {
    STARTING: {"status", "config", "estop"},
    IDLE: {"status", "config", "enable", "disable", "gains", "clear_faults", "estop"},
    ENABLED: {"status", "config", "disable", "move", "rate", "stop", "step", "excite", "clear_faults", "estop"},
    FAULT: {"status", "config", "disable", "clear_faults", "estop"},
    ESTOP: {"status", "config", "clear_faults", "estop"},
    STOPPING: {"status", "config", "estop", "disable"},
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

    __slots__ = ("state", "fault", "more", "_after_stop")

    def __init__(self):
        self.state = STARTING
        self.fault: Fault | None = None
        self.more: list[Fault] = []   # faults that cut a controlled stop short (the first stays ``fault``)
        self._after_stop = FAULT

    @property
    def output_on(self) -> bool:
        """The driver drives the motor: enabled, or in a controlled stop."""
        return self.state == ENABLED or self.state == STOPPING

    def allows(self, command: str) -> str | None:
        if command in ALLOWED[self.state]:
            return None
        if self.state == ESTOP:
            return "emergency stop: clear it (clear_faults) first"
        if self.state == STOPPING:
            return f"axis stopping after a fault ({self.fault.code}: {self.fault.reason}); wait for it to rest"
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
        """Enabled → idle; a controlled stop in progress is cut: output off at once."""
        if self.state == ENABLED:
            self.state = IDLE
        elif self.state == STOPPING:
            self.state = self._after_stop

    def latch(self, code: str, reason: str, t_s: float, category: int = 0) -> bool:
        """Latch a fault; True if new. Category 0: fault (estop for code "estop") at once.
        Category 1 on an enabled axis: ``stopping`` first (:meth:`stopped` ends it). A
        latched fault is kept, not overwritten, except by an emergency stop. A category-0
        fault during a controlled stop cuts it short (the first fault stays latched)."""
        end = ESTOP if code == "estop" else FAULT
        if self.state == ESTOP:
            return False
        if self.state == STOPPING:
            if code == "estop":
                self._after_stop = ESTOP
                self.fault = Fault(code, reason, t_s)
                if category == 1:   # an estop of category 1: the ramp goes on, ending in estop
                    return True
            if category == 0:
                self.state = self._after_stop
                if code != "estop":
                    self.more.append(Fault(code, reason, t_s))
                return True
            return False
        if self.state == FAULT and code != "estop":
            return False
        self.fault = Fault(code, reason, t_s)
        if category == 1 and self.state == ENABLED:
            self.state = STOPPING
            self._after_stop = end
        else:
            self.state = end
        return True

    def stopped(self) -> None:
        """The controlled stop is over (at rest, or cut short): output off from now on."""
        if self.state == STOPPING:
            self.state = self._after_stop

    def clear(self, cause_present: str | None) -> str | None:
        """Back to idle; refused (with the reason) while ``cause_present`` names a live cause."""
        if self.state not in (FAULT, ESTOP):
            return None
        if cause_present:
            return f"cannot clear {self.fault.code}: {cause_present}"
        self.state = IDLE
        self.fault = None
        self.more = []
        return None
