"""Every fault the daemon latches: its code, how it is detected, what the daemon does, and
how it is cleared. One table; docs/faults.md is generated from it (``turretd fault-table``).

Every fault does the same first thing: the axis (or, for a turret fault, every axis) leaves
``enabled``; the next command frame is ``MODE_OFF, enable 0``; the driver's bridge goes off
and the holding brake, where the axis has one, engages. Nothing is retried by itself: a
fault is cleared only by ``clear_faults`` (``turretd faults --clear``) and only once the
check that caused it passes again.
"""

from __future__ import annotations

from dataclasses import dataclass

AXIS, TURRET = "axis", "turret"


@dataclass(frozen=True)
class FaultSpec:
    code: str
    scope: str        # AXIS: that axis only; TURRET: every axis
    detected: str     # how, and how fast
    cleared: str      # what clear_faults needs


_SPECS = [
    FaultSpec("estop", TURRET,
              "the `estop` command (any client allowed to command): acted on at the next cycle "
              "boundary; a category-0 stop (power off, brake on), not a ramp: use `stop` for that",
              "clear_faults; nothing else is checked: the operator decides"),
    FaultSpec("no_readings", AXIS, "an enabled cycle with no encoder or gyro reading ever received",
              "both sensors heard within stale_after_s"),
    FaultSpec("stale_encoder", AXIS,
              "no new encoder reading for loop.stale_after_s worth of cycles the loop ran (default "
              "150 cycles = 150 ms); a freeze of the whole machine is not counted",
              "a reading newer than stale_after_s"),
    FaultSpec("stale_gyro", AXIS, "as stale_encoder, for the gyro", "a reading newer than stale_after_s"),
    FaultSpec("stale_feedback", AXIS,
              "no driver feedback frame for loop.feedback_stale_after_s worth of cycles (default "
              "200 ms: 20 frames at 100 Hz)", "a feedback frame newer than feedback_stale_after_s"),
    FaultSpec("link_errors", AXIS,
              "CRC, length, counter-gap and late (out-of-order) frames of the axis's encoder, gyro or "
              "feedback stream "
              "beyond loop.link_errors_max within about loop.link_errors_window_s (a leaky bucket "
              "per stream; single errors are counted, not faults)",
              "the stream's error level back under half of link_errors_max"),
    FaultSpec("position_limit", AXIS,
              "measured position beyond position_min_rad/position_max_rad by more than "
              "limits.position_margin_rad (commands beyond a limit are refused before that)",
              "always: the axis may then be enabled and moved back inside"),
    FaultSpec("overspeed", AXIS, "|gyro rate| above limits.overspeed_rad_s (default 1.5 x the rate limit)",
              "|rate| below overspeed_rad_s"),
    FaultSpec("following_error", AXIS,
              "|reference - position| above limits.following_error_max_rad while enabled (a "
              "stalled, jammed or runaway axis)", "always"),
    FaultSpec("sensor_mismatch", AXIS,
              "the gyro integrated over loop.rate_check_window_s (default 100 ms) and the "
              "encoder's change over the same window differ by more than "
              "loop.rate_mismatch_max_rad_s x the window (default 0.5 rad/s): a stuck sensor, an "
              "encoder jump, a gyro bias step. The deck's own rate is part of the difference, so "
              "the level must stay above the ship's largest rate", "always"),
    FaultSpec("overcurrent", AXIS,
              "|driver feedback current| above limits.current_trip_a (host-side check)",
              "feedback current below current_trip_a"),
    FaultSpec("bus_voltage", AXIS,
              "driver feedback bus voltage outside [bus_voltage_min_v, bus_voltage_max_v] "
              "(host-side check; default 0.75-1.25 x the driver's voltage limit)",
              "bus voltage back inside the range"),
    FaultSpec("overtemperature", AXIS, "driver feedback temperature above limits.temperature_max_c",
              "temperature below temperature_max_c"),
    FaultSpec("driver_overcurrent", AXIS, "driver feedback fault bit 0 (the driver tripped itself)",
              "the driver reports no fault bits (clear_faults sends enable 0, which re-arms it)"),
    FaultSpec("driver_overtemp", AXIS, "driver feedback fault bit 1", "as driver_overcurrent"),
    FaultSpec("driver_bus_voltage", AXIS, "driver feedback fault bit 2", "as driver_overcurrent"),
    FaultSpec("driver_host_lost", AXIS,
              "driver feedback fault bit 3: the driver's host watchdog tripped (no heartbeat or "
              "command for sim.host_timeout_s): after a stall of this daemon, or a lost bus",
              "as driver_overcurrent"),
    FaultSpec("driver_bad_commands", AXIS,
              "driver feedback fault bit 4: the driver received sim.bad_command_trip bad command "
              "frames in a row and tripped", "as driver_overcurrent"),
    FaultSpec("bus_off", TURRET,
              "a CAN error frame with the bus-off flag (SocketCAN CAN_ERR_BUSOFF), from the "
              "interface's controller", "an error frame with the restarted flag (the kernel restarts a "
              "bus-off SocketCAN controller by itself with `ip link set can0 type can restart-ms "
              "100`), and every sensor fresh"),
    FaultSpec("can_errors", TURRET,
              "CAN error frames beyond loop.link_errors_max within about link_errors_window_s",
              "the error level back under half of link_errors_max"),
    FaultSpec("loop_overrun", TURRET,
              "missed cycles beyond loop.overrun_max_cycles in a leaky bucket draining over "
              "loop.overrun_window_s: by default a single 200 ms stall, or more than half the "
              "cycles lost for a while (this VM's bursts of lost cycles are not faults)", "always"),
    FaultSpec("lockstep_timeout", AXIS, "lock-step: a tick's readings did not arrive in lockstep_timeout_s",
              "always"),
]

SPECS: dict[str, FaultSpec] = {s.code: s for s in _SPECS}
TURRET_FAULTS = frozenset(c for c, s in SPECS.items() if s.scope == TURRET)
DRIVER_BITS = ("driver_overcurrent", "driver_overtemp", "driver_bus_voltage", "driver_host_lost",
               "driver_bad_commands")   # feedback fault bit k -> DRIVER_BITS[k]


def driver_fault_code(bits: int) -> str:
    """The code of the lowest fault bit set in a driver's feedback."""
    for k, code in enumerate(DRIVER_BITS):
        if bits & (1 << k):
            return code
    return "driver_fault"


def markdown() -> str:
    lines = ["# Faults", "",
             "Generated by `turretd fault-table` from `turretd/daemon/faults.py`; a test checks "
             "that this file matches.", "",
             "Every fault takes the axis (a *turret* fault: every axis) out of `enabled`: the "
             "next command frame is `MODE_OFF, enable 0`, the driver's bridge goes off and the "
             "holding brake, where there is one, engages. The fault is latched with its code, a "
             "reason and the loop time, published as an event (`turret/<name>/events`) and "
             "recorded. Nothing is retried by itself: `clear_faults` clears it, and only once "
             "the check that caused it passes; the axis is then `idle` and must be enabled "
             "again.", "",
             "If the daemon itself dies or hangs, its commands and heartbeats stop and the "
             "driver's own watchdog turns the bridge off after `sim.host_timeout_s` "
             "(default 250 ms): that one does not depend on this process.", "",
             "## Axis states", "",
             "Every axis has its own lifecycle (`turretd/daemon/lifecycle.py`, every transition "
             "there): `starting` → `idle` when its sensors are heard; `idle` → `enabled` on "
             "`enable`; back to `idle` on `disable` (and at shutdown, once at rest); any state → "
             "`fault` on a fault; any state → `estop` on `estop`; `fault`/`estop` → `idle` on "
             "`clear_faults` once the cause is gone.", "",
             "| state | what is powered | commands allowed |", "|---|---|---|"]
    from .lifecycle import ALLOWED, POWERED, STATES
    for st in STATES:
        lines.append(f"| `{st}` | {POWERED[st]} | {', '.join(sorted(ALLOWED[st]))} |")
    lines += ["", "## Limits", "",
              "Commands are checked before they are applied and refused with the reason, never "
              "clipped: a move or step beyond `position_min_rad`/`position_max_rad`, a rate beyond "
              "`rate_max_rad_s`, an acceleration beyond `accel_max_rad_s2`, a jog on an axis with "
              "position limits. The reference generator never exceeds the rate and acceleration "
              "limits; the rate loop's current command is clamped to the driver's "
              "`current_limit_a` and the voltage to `voltage_limit_v`. An azimuth is either "
              "`continuous` (a slip ring: one-turn encoder, unwrapped; an absolute move goes the "
              "short way) or limited by its cable wrap (multi-turn positions within its limits: a "
              "move goes the long way round rather than through the stop). What gets past all "
              "that is caught by the faults below: `position_limit`, `overspeed`, "
              "`following_error`, `overcurrent` and the driver's own trips.",
              "", "## Faults", "", "| code | scope | detected | cleared when |", "|---|---|---|---|"]
    for s in _SPECS:
        lines.append(f"| `{s.code}` | {s.scope} | {s.detected} | {s.cleared} |")
    return "\n".join(lines) + "\n"
