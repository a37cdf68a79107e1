"""Every fault the daemon latches: its code, how it is detected, what the daemon does, and
how it is cleared. One table; docs/faults.md is generated from it (``turretd fault-table``).

Every fault ends the same way: the axis (or, for a turret fault, every axis) leaves
``enabled``, the command frames say ``MODE_OFF, enable 0``, the driver's bridge goes off and
the holding brake, where the axis has one, engages. ``stop`` says how it gets there: stop
category 0 at the next cycle, category 1 after a monitored ramp to standstill (the
``stopping`` state, :mod:`turretd.control.stop_ramp`). Nothing is retried by itself: a
fault is cleared only by ``clear_faults`` (``turretd faults --clear``) and only once the
check that caused it passes again.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.protocol import DriverFault

AXIS, TURRET = "axis", "turret"


@dataclass(frozen=True)
class FaultSpec:
    code: str
    scope: str        # AXIS: that axis only; TURRET: every axis
    detected: str     # how, and how fast
    cleared: str      # what clear_faults needs
    stop: int = 0     # IEC 60204-1 stop category of an enabled axis: 0 output off now; 1 SS1 ramp first
    stop_note: str = ""   # on which sensor the ramp runs, or why category 0


_SPECS = [
    FaultSpec("estop", TURRET,
              "the `estop` command (any client allowed to command): acted on at the next cycle "
              "boundary, whatever else waits; category 0 (power off, brake on) by default, or a "
              "monitored ramp first with loop.estop_category = 1 (a second estop then cuts at once)",
              "clear_faults; nothing else is checked: the operator decides", stop=0, stop_note='loop.estop_category: 0 (default) or 1 (an SS1 ramp on the gyro, then estop)'),
    FaultSpec("no_readings", AXIS, "an enabled cycle with no encoder or gyro reading ever received",
              "both sensors heard within stale_after_s", stop=0, stop_note='nothing sensed'),
    FaultSpec("stale_encoder", AXIS,
              "no new encoder reading for loop.stale_after_s worth of cycles the loop ran (default "
              "150 cycles = 150 ms); a freeze of the whole machine is not counted",
              "a reading newer than stale_after_s", stop=1, stop_note='ramp on the gyro'),
    FaultSpec("stale_gyro", AXIS, "as stale_encoder, for the gyro", "a reading newer than stale_after_s", stop=1, stop_note="ramp on the encoder's rate"),
    FaultSpec("stale_feedback", AXIS,
              "no driver feedback frame for loop.feedback_stale_after_s worth of cycles (default "
              "200 ms: 20 frames at 100 Hz)", "a feedback frame newer than feedback_stale_after_s", stop=0, stop_note="the driver's state is unknown"),
    FaultSpec("link_errors", AXIS,
              "CRC, length, counter-gap (a gap counts once, however many frames it lost: a "
              "silence is staleness's to judge), late (out-of-order) frames and implausible "
              "readings of the axis's encoder, gyro or feedback stream "
              "beyond loop.link_errors_max within about loop.link_errors_window_s (a leaky bucket "
              "per stream; single errors are counted, not faults)",
              "the stream's error level back under half of link_errors_max", stop=1, stop_note='encoder or gyro stream: ramp on the other sensor; driver feedback stream: category 0'),
    FaultSpec("position_limit", AXIS,
              "measured position beyond position_min_rad/position_max_rad by more than "
              "limits.position_margin_rad (commands beyond a limit are refused before that)",
              "always: the axis may then be enabled and moved back inside", stop=1, stop_note='ramp on the gyro'),
    FaultSpec("overspeed", AXIS, "|gyro rate| above limits.overspeed_rad_s (default 1.5 x the rate limit)",
              "|rate| below overspeed_rad_s", stop=1, stop_note='ramp on the gyro'),
    FaultSpec("following_error", AXIS,
              "|reference - position| above limits.following_error_max_rad while enabled (a "
              "stalled, jammed or runaway axis)", "always", stop=1, stop_note='ramp on the gyro'),
    FaultSpec("sensor_mismatch", AXIS,
              "the gyro integrated over loop.rate_check_window_s (default 100 ms) and the "
              "encoder's change over the same window differ by more than "
              "loop.rate_mismatch_max_rad_s x the window (default 0.5 rad/s): a stuck sensor, an "
              "encoder jump, a gyro bias step. The deck's own rate is part of the difference, so "
              "the level must stay above the ship's largest rate", "always", stop=1, stop_note='after one sensor fell silent within the window: ramp on the other; otherwise (which one lies is unknown) category 0'),
    FaultSpec("overcurrent", AXIS,
              "|driver feedback current| above limits.current_trip_a (host-side check)",
              "feedback current below current_trip_a", stop=0, stop_note='the drive itself is suspect'),
    FaultSpec("bus_voltage", AXIS,
              "driver feedback bus voltage outside [bus_voltage_min_v, bus_voltage_max_v] "
              "(host-side check; default 0.75-1.25 x the driver's voltage limit)",
              "bus voltage back inside the range", stop=0, stop_note='the drive itself is suspect'),
    FaultSpec("overtemperature", AXIS, "driver feedback temperature above limits.temperature_max_c",
              "temperature below temperature_max_c", stop=0, stop_note='the drive itself is suspect'),
    FaultSpec("driver_overcurrent", AXIS, f"driver feedback fault bit {DriverFault.OVERCURRENT.bit} (the driver tripped itself)",
              "the driver reports no fault bits (clear_faults sends enable 0, which re-arms it)", stop=0, stop_note='the driver has cut its bridge itself'),
    FaultSpec("driver_overtemp", AXIS, f"driver feedback fault bit {DriverFault.OVERTEMP.bit}", "as driver_overcurrent", stop=0, stop_note='the driver has cut its bridge itself'),
    FaultSpec("driver_bus_voltage", AXIS, f"driver feedback fault bit {DriverFault.BUS_VOLTAGE.bit}", "as driver_overcurrent", stop=0, stop_note='the driver has cut its bridge itself'),
    FaultSpec("driver_host_lost", AXIS,
              f"driver feedback fault bit {DriverFault.HOST_LOST.bit}: the driver's host watchdog tripped (no heartbeat or "
              "command for sim.host_timeout_s): after a stall of this daemon, or a lost bus",
              "as driver_overcurrent", stop=0, stop_note='the driver has cut its bridge itself'),
    FaultSpec("driver_bad_commands", AXIS,
              f"driver feedback fault bit {DriverFault.BAD_COMMANDS.bit}: the driver received sim.bad_command_trip bad command "
              "frames in a row and tripped", "as driver_overcurrent", stop=0, stop_note='the driver has cut its bridge itself'),
    FaultSpec("bus_off", TURRET,
              "a CAN error frame with the bus-off flag (SocketCAN CAN_ERR_BUSOFF), from the "
              "interface's controller", "an error frame with the restarted flag (the kernel restarts a "
              "bus-off SocketCAN controller by itself with `ip link set can0 type can restart-ms "
              "100`), and every sensor fresh", stop=0, stop_note='no frame reaches the driver'),
    FaultSpec("can_errors", TURRET,
              "CAN error frames beyond loop.link_errors_max within about link_errors_window_s",
              "the error level back under half of link_errors_max", stop=0, stop_note='the bus is unreliable'),
    FaultSpec("loop_overrun", TURRET,
              "missed cycles beyond loop.overrun_max_cycles in a leaky bucket draining over "
              "loop.overrun_window_s: by default a single 200 ms stall, or more than half the "
              "cycles lost for a while (this VM's bursts of lost cycles are not faults)", "always", stop=0, stop_note='the loop itself is not keeping time'),
    FaultSpec("command_link_lost", TURRET,
              "the pipe from the telemetry process (every operator's commands, the e-stop among "
              "them) closed or broke: nobody can command the turret any more", "the link is back "
              "(a restart of the daemon)", stop=1,
              stop_note="every enabled axis ramps to rest on its gyro: a jog must not run on unheard"),
    FaultSpec("console_lost", TURRET,
              "zenoh.console_link.action = \"stop\": no attached console (`turretd console`, its "
              "heartbeat) heard for zenoh.console_link.lost_after_s, with an axis enabled "
              "(the console closed or crashed, or its link or a router died); action \"hold\" "
              "latches nothing: the axes stop and hold", "clear_faults; nothing else is checked: "
              "the operator, on a console again, decides", stop=1,
              stop_note="every enabled axis ramps to rest on its gyro"),
    FaultSpec("control_error", AXIS,
              "an exception, or a value that is not finite or does not fit the command frame, in "
              "the axis's update (controller, reference, guards): the cycle still sends safe "
              "commands and heartbeats for every axis", "always", stop=0,
              stop_note="the axis's own computation cannot be trusted"),
    FaultSpec("lockstep_timeout", AXIS, "lock-step: a tick's readings did not arrive in lockstep_timeout_s",
              "always", stop=0, stop_note='no fresh readings'),
]

SPECS: dict[str, FaultSpec] = {s.code: s for s in _SPECS}
TURRET_FAULTS = frozenset(c for c, s in SPECS.items() if s.scope == TURRET)
# The driver's own trips, one fault code per bit of the feedback's FAULTS (the bits are the
# protocol's, :class:`drivers.protocol.DriverFault`): bit k -> DRIVER_BITS[k].
DRIVER_FAULT_CODES: dict[DriverFault, str] = {f: f"driver_{f.name.lower()}" for f in DriverFault}
DRIVER_BITS = tuple(DRIVER_FAULT_CODES[DriverFault(1 << k)] for k in range(len(DRIVER_FAULT_CODES)))


def driver_fault_code(bits: int) -> str:
    """The code of the lowest fault bit set in a driver's feedback."""
    for k, code in enumerate(DRIVER_BITS):
        if bits & (1 << k):
            return code
    return "driver_fault"


def driver_fault_names(bits: int) -> str:
    """The codes of every fault bit set, lowest first, comma-separated (for a fault's reason)."""
    return ", ".join(code for k, code in enumerate(DRIVER_BITS) if bits & (1 << k))


def markdown() -> str:
    lines = ["# Faults", "",
             "Generated by `turretd fault-table` from `turretd/daemon/faults.py`; a test checks "
             "that this file matches.", "",
             "Every fault takes the axis (a *turret* fault: every axis) out of `enabled` and "
             "ends with the driver's bridge off (`MODE_OFF, enable 0`) and the holding brake, "
             "where there is one, engaged. How it gets there is the fault's stop category "
             "(IEC 60204-1): **0**, the output goes off at the next cycle (the axis coasts to "
             "rest on its friction); **1**, a controlled stop (SS1-r) where the fault leaves the "
             "axis drivable and sensed: the axis goes to `stopping`, the rate loop decelerates "
             "it to standstill at its acceleration limit (`limits.accel_max_rad_s2`) on the "
             "sensor still trusted (the gyro, or the encoder's rate when the gyro is the one "
             "lost), then output off and brake on. The ramp is monitored: a measured rate "
             "outside the plan (`loop.ss1_tolerance_rad_s` + `loop.ss1_tolerance_ratio` of the "
             "starting rate, for `loop.ss1_patience_cycles` cycles), a new category-0 fault, the "
             "loss of the trusted sensor, or `loop.ss1_time_limit_s` passed cuts the output at "
             "once. An axis in the paper structure (voltage mode, no rate loop) always stops "
             "in category 0. The e-stop's category is `loop.estop_category` (0 by default: "
             "a category-1 e-stop keeps the motors powered for up to the SS1 time limit, which "
             "an integrator chooses only where the coasting distance of category 0 is the "
             "greater hazard: a 50 kg azimuth at 1 rad/s coasts 0.5-1.7 rad on friction alone). "
             "The fault is latched with its code, a reason and the loop time, published as an "
             "event (`turret/<name>/events`) and recorded. Nothing is retried by itself: "
             "`clear_faults` clears it, and only once the check that caused it passes; the "
             "axis is then `idle` and must be enabled again.", "",
             "If the daemon itself dies or hangs, its commands and heartbeats stop and the "
             "driver's own watchdog turns the bridge off after `sim.host_timeout_s` "
             "(default 250 ms): that one does not depend on this process.", "",
             "**The line-of-sight modes** (`point`, `stabilise`, `track`: docs/frames.md) add no "
             "fault of their own: what they lose leaves the axes drivable and sensed. A stale "
             "INS (nothing for `turret.ins.stale_after_s`), an axis leaving `enabled`, or an "
             "error in the LOS estimate ends the mode: each joint holds where it is (its "
             "reference generator at its position: bumpless), an event on `turret/<name>/events` "
             "says why, and the LOS modes are refused until the cause is gone. Malformed, "
             "repeated or late INS frames are counted by the INS link and dropped. In `track`, "
             "a lost track (the video tracker silent, dead or seeing no target for the "
             "turret's `tracking.max_coast_s`, 1 s by default) ends the mode the same way; tracker frames lost "
             "or malformed for a moment are counted by the tracker link and coasted through. "
             "`turretd campaign` runs these cases (its LOS part).", "",
             "## Axis states", "",
             "Every axis has its own lifecycle (`turretd/daemon/lifecycle.py`, every transition "
             "there): `starting` → `idle` when its sensors are heard; `idle` → `enabled` on "
             "`enable`; back to `idle` on `disable` (and at shutdown, once at rest); any state → "
             "`fault` on a fault (an enabled axis through `stopping` first, for a category-1 "
             "fault); any state → `estop` on `estop`; `fault`/`estop` → `idle` on "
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
              "", "### What every command is checked against", "",
              "`turretd/daemon/commands.py` (static ranges, shown by the command schema) and "
              "`turretd/daemon/validate.py` (per axis; the reasoning behind each bound is there):", ""]
    from .validate import RULES
    lines += [f"* {rule}" for rule in RULES]
    lines += ["", "## Faults", "", "| code | scope | stop category | detected | cleared when |",
              "|---|---|---|---|---|"]
    for s in _SPECS:
        lines.append(f"| `{s.code}` | {s.scope} | {s.stop}: {s.stop_note} | {s.detected} | {s.cleared} |")
    return "\n".join(lines) + "\n"
