"""The control loop of the daemon: per cycle read → update → write, on deadlines or in lock-step.

* **read**: the latest encoder and gyro values of every axis, with their age (a one-turn
  encoder of a continuous axis unwrapped). Then the watchdogs: no new reading for
  ``loop.stale_after_s`` worth of cycles that the loop actually ran latches
  ``stale_encoder``/``stale_gyro`` (a freeze of the whole machine is not counted), likewise
  driver feedback; link errors, CAN error frames and bus-off; the driver's fault bits and its
  current, voltage and temperature; gyro against encoder. Every fault switches the axis's
  output off (:mod:`turretd.daemon.faults` lists them).
* **update**: each enabled axis's reference generator (moves, jogs, stops under rate and
  acceleration limits), the motion checks (position limits, overspeed, following error),
  and the controller.
* **write**: one command frame per axis; host heartbeat at its rate; in lock-step the SYNC
  that advances the simulator. Then, at the cycle boundary, at most one command from the
  API is applied and answered, and the cycle's telemetry record goes into the ring.

Per cycle it also records wake-up lateness, the time of each stage (read, control, encode,
send) and the axes' signals, in preallocated arrays. Nothing is logged from the cycle.
"""

from __future__ import annotations

import math
import time
from array import array
from dataclasses import dataclass, field

import msgspec
import numpy as np

from drivers.devices import AxisDevices, FrameRouter, HostLink
from drivers.protocol import MODE_CURRENT, MODE_OFF, MODE_VOLTAGE
from drivers.transports.base import Transport
from turretd.config.schema import AxisConfig, HilConfig
from turretd.control.build import ControllerChoice, build_axis_controller, rate_limit_rad_s
from turretd.control.trajectory import HOLD, JOG, MOVE, ReferenceGenerator
from turretd.errors import TurretdError
from turretd.metrics import step_metrics

from . import commands as C
from .faults import DRIVER_BITS, TURRET_FAULTS, driver_fault_code
from .guards import AxisGuard, LeakyBucket, nearest_equivalent, stale_cycles, unwrap
from .lifecycle import ENABLED, ESTOP, FAULT, STATE_CODES, Lifecycle
from .profile import StepProfile
from .stats import percentiles_us
from .timing import DeadlineTimer

HOST_STATE_RUNNING = 1
HOST_STATE_STOPPING = 2
REST_TIMEOUT_S = 3.0   # at shutdown: at most this long to bring the axes to rest
MODE_CODES = {"hold": 0, "move": 1, "jog": 2, "step": 3}
SLOW_CHECK_EVERY = 10   # link-error and bus checks run every this many cycles


@dataclass
class AxisRuntime:
    name: str
    index: int
    config: AxisConfig
    devices: AxisDevices
    controller: object
    mode: int
    generator: ReferenceGenerator
    choice: ControllerChoice
    lifecycle: Lifecycle = field(default_factory=Lifecycle)
    stepping: bool = False
    guard: AxisGuard | None = None
    buckets: tuple = ()          # link-error leaky buckets: encoder, gyro, feedback
    position: float = 0.0        # the encoder's reading, unwrapped on a continuous axis
    fb_seen: float | None = None
    fb_quiet: int = 0
    gyro_angle: float = 0.0      # the gyro integrated over the current check window [rad]
    window_from: float = 0.0     # the encoder position at the start of that window
    window_ticks: int = 0        # device ticks in the window, by the encoder's counter
    enc_counter: int = 0
    gyro_counter: int = 0
    last_mismatch: float = 0.0
    max_mismatch: float = 0.0    # worst |gyro - encoder| over a window seen [rad/s]

    @property
    def enabled(self) -> bool:
        return self.lifecycle.output_on

    @property
    def fault(self) -> str | None:
        f = self.lifecycle.fault
        return f.reason if f else None

    @property
    def rate_limit(self) -> float:
        return self.config.limits.rate_max_rad_s or rate_limit_rad_s(self.config)


@dataclass
class Trace:
    """Per-cycle record for the run's result, preallocated for ``capacity`` cycles."""

    capacity: int
    axes: list[str]
    n: int = 0
    t: array = field(init=False)
    lateness_ns: array = field(init=False)
    stage_ns: dict = field(init=False)
    signals: dict = field(init=False)

    def __post_init__(self):
        z = bytes(8 * self.capacity)
        self.t = array("d", z)
        self.lateness_ns = array("q", z)
        self.stage_ns = {s: array("q", z) for s in ("read", "control", "encode", "send", "total")}
        self.signals = {a: {k: array("d", z) for k in ("reference", "position", "rate", "command", "kp")}
                        for a in self.axes}


class NullPort:
    """No command API, no telemetry (offline tools, tests)."""

    def poll(self):
        return None

    def reply(self, req_id, reply: dict) -> None:
        pass

    def event(self, event: dict) -> None:
        pass

    def push_state(self, values) -> None:
        pass

    def push_frame(self, t, direction, frame_id, data) -> None:
        pass


class Daemon:
    """Drivers, controllers and lifecycles for a :class:`HilConfig` on ``transport``."""

    def __init__(self, cfg: HilConfig, transport: Transport, clock=time.monotonic,
                 extra_transports: list[Transport] | None = None, port=None, trace_s: float | None = None):
        """``port`` connects the command API and telemetry (:class:`NullPort` if None);
        ``trace_s``: seconds of per-cycle trace kept for the result (default: the profile)."""
        self.cfg = cfg
        self.extra_transports = extra_transports or []
        self.turret = cfg.turret
        self.transport = transport
        self.clock = clock
        self.port = port or NullPort()
        self.period_s = 1.0 / cfg.loop.rate_hz
        self.router = FrameRouter()
        self.host = HostLink(transport)
        self.axes: list[AxisRuntime] = []
        for k, (name, axis_cfg) in enumerate(self.turret.axes.items()):
            dev = AxisDevices(transport, k)
            self.router.add(dev.routes())
            choice = ControllerChoice()
            ctl = build_axis_controller(axis_cfg, self.period_s, choice)
            mode = MODE_VOLTAGE if ctl.command_kind == "voltage" else MODE_CURRENT
            rt = AxisRuntime(name, k, axis_cfg, dev, ctl, mode, None, choice)
            rt.generator = ReferenceGenerator(0.0, rt.rate_limit, axis_cfg.limits.accel_max_rad_s2)
            rt.guard = AxisGuard(axis_cfg, rt.rate_limit, mode == MODE_CURRENT)
            lp = cfg.loop
            rt.buckets = tuple(LeakyBucket(lp.link_errors_max, lp.link_errors_window_s) for _ in range(3))
            self.axes.append(rt)
        self.by_name = {a.name: a for a in self.axes}
        self.profile = StepProfile(cfg.profile, [a.name for a in self.axes])
        self.has_profile = bool(cfg.profile.moves)
        keep = trace_s if trace_s is not None else (cfg.profile.duration_s + REST_TIMEOUT_S)
        self.trace = Trace(int(math.ceil(keep * cfg.loop.rate_hz)) + 16, [a.name for a in self.axes])
        self.missed_cycles = 0
        self.cycles = 0
        self.faults: list[dict] = []
        self._next_hb = 0.0
        self.t_now = 0.0
        self.started_at = clock()
        self._plan_cache = self._plan()
        st = self.trace.stage_ns
        self._stage_arrays = (st["read"], st["control"], st["encode"], st["send"], st["total"])
        self._last_lateness_ns = 0
        self._last_compute_ns = 0
        self.max_age_s = [0.0] * (2 * len(self.axes))  # worst encoder, gyro age seen per axis
        self._seen = [None] * (2 * len(self.axes))     # timestamp of the last reading used
        self._quiet = [0] * (2 * len(self.axes))       # cycles since a new reading
        self.max_quiet = [0] * (3 * len(self.axes))    # worst of those: encoder, gyro, feedback per axis
        self.max_overrun_level = 0.0
        self._stale_cycles = stale_cycles(cfg.loop.stale_after_s, cfg.loop)
        self._fb_stale_cycles = stale_cycles(cfg.loop.feedback_stale_after_s, cfg.loop)
        self._can_bucket = LeakyBucket(cfg.loop.link_errors_max, cfg.loop.link_errors_window_s)
        self._overrun_bucket = LeakyBucket(cfg.loop.overrun_max_cycles, cfg.loop.overrun_window_s)
        self._slow_dt = 0.0
        self.device_period_s = self.turret.period_s   # the sensors sample once per device tick

    # -- start-up ------------------------------------------------------------------------
    def start(self) -> None:
        for t in [self.transport, *self.extra_transports]:
            t.start(self._on_frame)

    def _on_frame(self, t: float, frame_id: int, data: bytes) -> None:
        self.port.push_frame(t, 0, frame_id, data)
        self.router(t, frame_id, data)

    def wait_for_devices(self, timeout_s: float, lockstep: bool) -> None:
        """Until every encoder and gyro has been heard; else an error naming the silent ones."""
        deadline = self.clock() + timeout_s
        if lockstep:
            self.host.sync(0)
        while True:
            silent = [f"{a.name} {kind}" for a in self.axes
                      for kind, link in (("encoder", a.devices.encoder), ("gyro", a.devices.gyro))
                      if link.latest is None]
            if not silent:
                break
            if self.clock() > deadline:
                raise TurretdError(f"no frames after {timeout_s:g} s from: {', '.join(silent)} "
                                   f"(is the simulator or the turret on {self.transport.name}?)")
            if lockstep:
                self.host.sync(0)
            time.sleep(0.01)
            self._heartbeat(self.clock(), HOST_STATE_RUNNING)
        for ax in self.axes:
            ax.lifecycle.sensors_live()
            ax.position = ax.window_from = ax.devices.encoder.latest[0]
            ax.enc_counter, ax.gyro_counter = ax.devices.encoder.latest[2], ax.devices.gyro.latest[2]
            ax.generator.hold(ax.position)
            self._event("state", ax.name, None, "sensors live: idle")

    def _heartbeat(self, now: float, state: int) -> None:
        if now >= self._next_hb:
            self.host.heartbeat(state)
            self._next_hb = now + 1.0 / self.cfg.loop.heartbeat_rate_hz

    def _event(self, kind: str, axis: str | None, code: str | None, message: str) -> None:
        self.port.event({"t_s": self.t_now, "kind": kind, "axis": axis, "code": code, "message": message})

    def _latch(self, ax: AxisRuntime | None, code: str, reason: str) -> None:
        """Latch a fault on ``ax`` (every axis for a turret fault, or for ``ax`` None),
        stamped with the loop's time (as events are)."""
        if ax is None or code in TURRET_FAULTS:
            for a in self.axes:
                self._latch_one(a, code, reason)
        else:
            self._latch_one(ax, code, reason)

    def _latch_one(self, ax: AxisRuntime, code: str, reason: str) -> None:
        t = self.t_now
        if ax.lifecycle.latch(code, reason, t):
            ax.stepping = False
            self.faults.append({"axis": ax.name, "code": code, "reason": reason, "t_s": t})
            self._event("fault", ax.name, code, reason)

    # -- enable / disable ----------------------------------------------------------------
    def _enable(self, ax: AxisRuntime) -> str | None:
        refusal = ax.lifecycle.enable()
        if refusal:
            return refusal
        ax.generator.hold(ax.position)
        ax.guard.reset()
        ax.controller.reset()
        self._event("state", ax.name, None, "enabled")
        return None

    def _disable(self, ax: AxisRuntime) -> None:
        was = ax.lifecycle.state
        ax.lifecycle.disable()
        ax.stepping = False
        if was == ENABLED:
            self._event("state", ax.name, None, "disabled")

    def enable_all(self) -> None:
        self._next_hb = 0.0
        self._heartbeat(self.clock(), HOST_STATE_RUNNING)  # the driver must hear a live host first
        for ax in self.axes:
            ax.lifecycle.sensors_live()
            self._enable(ax)
        self.profile.start({ax.name: ax.generator.position for ax in self.axes})

    def disable_all(self) -> None:
        for _ in range(3):  # more than once: a single lost frame must not leave a motor driven
            for ax in self.axes:
                self._disable(ax)
                ax.devices.command.send(MODE_OFF, False, 0.0)

    # -- one cycle ----------------------------------------------------------------------
    def _plan(self) -> list:
        """Per axis, everything the cycle touches, looked up once (not per cycle)."""
        tr = self.trace
        return [(ax, ax.devices.encoder, ax.devices.gyro, ax.generator, ax.devices.command,
                 tr.signals[ax.name]["reference"], tr.signals[ax.name]["position"],
                 tr.signals[ax.name]["rate"], tr.signals[ax.name]["command"], tr.signals[ax.name]["kp"],
                 ax.devices.feedback)
                for ax in self.axes]

    def cycle(self, t_profile: float, dt: float, now: float, lateness_ns: int) -> None:
        pc = time.perf_counter_ns
        t0 = pc()
        self.t_now = t_profile
        plan = self._plan_cache
        reads = []
        ages = self.max_age_s
        seen, quiet = self._seen, self._quiet
        limit = self._stale_cycles
        for k, entry in enumerate(plan):
            ax = entry[0]
            enc, gyro = entry[1].latest, entry[2].latest
            if enc is None or gyro is None:
                self._latch(ax, "no_readings", "no sensor readings")
                reads.append((ax.position, 0.0))
                continue
            # Staleness counts the cycles this loop ran without a new reading, so a freeze of
            # the whole machine (the loop stalls too, and skips its missed cycles) is not a
            # sensor fault; a silent sensor or a stalled data path is, after ``limit`` cycles.
            for j, (reading, name) in ((2 * k, (enc, "encoder")), (2 * k + 1, (gyro, "gyro"))):
                if reading[1] != seen[j]:
                    seen[j] = reading[1]
                    quiet[j] = 0
                else:
                    quiet[j] += 1
                age = now - reading[1]
                if age > ages[j]:
                    ages[j] = age
                if quiet[j] > self.max_quiet[j + k]:
                    self.max_quiet[j + k] = quiet[j]
                if quiet[j] >= limit:
                    self._latch(ax, f"stale_{name}", f"stale {name}: no new reading for {quiet[j]} cycles "
                                                     f"({1e3 * age:.1f} ms)")
            pos = unwrap(ax.position, enc[0]) if ax.config.limits.continuous else enc[0]
            ax.position = pos
            # Gyro against encoder, by the devices' sample counters (not the loop's timing):
            # each gyro sample stands for the ticks since the previous one.
            if quiet[2 * k + 1] == 0:
                ax.gyro_angle += gyro[0] * ((gyro[2] - ax.gyro_counter) & 0xFF) * self.device_period_s
                ax.gyro_counter = gyro[2]
            if quiet[2 * k] == 0:
                ax.window_ticks += (enc[2] - ax.enc_counter) & 0xFF
                ax.enc_counter = enc[2]
            self._check_feedback(ax, entry[10].latest)
            reads.append((pos, gyro[0]))
        self._slow_dt += dt
        if self.cycles % SLOW_CHECK_EVERY == 0:
            self._slow_checks(self._slow_dt)
            self._slow_dt = 0.0
        t1 = pc()
        profile = self.profile
        outs = []
        for entry, (pos, rate) in zip(plan, reads):
            ax = entry[0]
            if ax.lifecycle.state == ENABLED:
                gen = entry[3]
                if self.has_profile:
                    target = profile.due(ax.name, t_profile)
                    if target is not None:
                        gen.hold(target)  # a profile move is a step of the reference
                        ax.guard.stepped(target - pos)
                ref = gen.update(dt)
                tripped = ax.guard.motion(ref, pos, rate)
                if tripped is not None:
                    self._latch(ax, *tripped)
                    ref, u = pos, 0.0
                else:
                    u = ax.controller.update(ref, pos, rate, dt)
            else:
                ref, u = pos, 0.0
            outs.append((ref, u))
        t2 = pc()
        frames = [entry[4].encode(entry[0].mode if entry[0].enabled else MODE_OFF, entry[0].enabled, u)
                  for entry, (_, u) in zip(plan, outs)]
        t3 = pc()
        port = self.port
        self._heartbeat(now, HOST_STATE_RUNNING)  # first: a driver must never hear a command from a stale host
        for entry, frame in zip(plan, frames):
            link = entry[4]
            if link.transmit(frame):
                port.push_frame(now, 1, link.frame_id, frame)
        t4 = pc()
        tr = self.trace
        n = tr.n
        if n < tr.capacity:
            tr.t[n] = t_profile
            tr.lateness_ns[n] = lateness_ns
            st = self._stage_arrays
            st[0][n], st[1][n], st[2][n], st[3][n], st[4][n] = t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4 - t0
            for entry, (pos, rate), (ref, u) in zip(plan, reads, outs):
                entry[5][n], entry[6][n], entry[7][n], entry[8][n] = ref, pos, rate, u
                entry[9][n] = entry[0].controller.law.kp
            tr.n = n + 1
        self.cycles += 1
        self._last_lateness_ns, self._last_compute_ns = lateness_ns, t4 - t0
        self._telemetry(t_profile, reads, outs)
        req = port.poll()
        if req is not None:
            req_id, cmd = req
            try:
                reply = self.handle(cmd)
            except Exception as err:  # a command must never take the loop down
                reply = C.refuse(f"internal error: {type(err).__name__}: {err}")
            port.reply(req_id, reply)

    def _check_feedback(self, ax: AxisRuntime, fb) -> None:
        """Driver feedback: staleness, fault bits (while enabled), current, voltage, temperature."""
        if fb is None or fb[4] == ax.fb_seen:
            ax.fb_quiet += 1
            j = 3 * ax.index + 2
            if ax.fb_quiet > self.max_quiet[j] and fb is not None:
                self.max_quiet[j] = ax.fb_quiet
            if ax.fb_quiet >= self._fb_stale_cycles:
                self._latch(ax, "stale_feedback", f"stale driver feedback: none for {ax.fb_quiet} cycles")
            return
        ax.fb_seen, ax.fb_quiet = fb[4], 0
        if fb[3] and ax.lifecycle.state == ENABLED:
            self._latch(ax, driver_fault_code(fb[3]), f"driver reports fault bits {fb[3]:#04x} "
                        f"({', '.join(c for k, c in enumerate(DRIVER_BITS) if fb[3] & (1 << k))})")
        tripped = ax.guard.feedback(fb[0], fb[1], fb[2])
        if tripped is not None:
            self._latch(ax, *tripped)

    def _slow_checks(self, dt: float) -> None:
        """Every SLOW_CHECK_EVERY cycles: link errors per stream, CAN error frames, bus-off."""
        for ax in self.axes:
            d = ax.devices
            for bucket, (name, link) in zip(ax.buckets, (("encoder", d.encoder), ("gyro", d.gyro),
                                                          ("feedback", d.feedback))):
                h = link.health
                if bucket.feed_total(h.crc_errors + h.length_errors + h.counter_gaps + h.late, dt):
                    self._latch(ax, "link_errors", f"{name}: {h.crc_errors} CRC, {h.length_errors} length, "
                                                   f"{h.counter_gaps} counter-gap, {h.late} late errors so "
                                                   f"far, more than "
                                                   f"{bucket.capacity:g} within "
                                                   f"{self.cfg.loop.link_errors_window_s:g} s")
        lp = self.cfg.loop
        for ax in self.axes:
            # Gyro against encoder over a window: their difference is the gyro's error plus the
            # deck's rate (the gyro is inertial, the encoder relative to the deck). Integrated,
            # not differentiated, so the sampling of either stream does not matter.
            window_s = ax.window_ticks * self.device_period_s
            if window_s >= lp.rate_check_window_s:
                mismatch = (ax.gyro_angle - (ax.position - ax.window_from)) / window_s
                if abs(mismatch) > lp.rate_mismatch_max_rad_s:
                    self._latch(ax, "sensor_mismatch", f"gyro and encoder disagree by {mismatch:.3f} rad/s over "
                                                       f"{1e3 * window_s:.0f} ms")
                ax.last_mismatch = mismatch
                if abs(mismatch) > ax.max_mismatch:
                    ax.max_mismatch = abs(mismatch)
                ax.gyro_angle, ax.window_from, ax.window_ticks = 0.0, ax.position, 0
        st = self.transport.stats
        if st.bus_off:
            self._latch(None, "bus_off", f"{self.transport.name}: the CAN controller is bus-off")
        if self._can_bucket.feed_total(st.error_frames, dt):
            self._latch(None, "can_errors", f"{self.transport.name}: {st.error_frames} CAN error frames, more "
                                            f"than {self.cfg.loop.link_errors_max} within "
                                            f"{self.cfg.loop.link_errors_window_s:g} s")

    def note_missed(self, missed: int, dt: float, t: float) -> None:
        """Missed cycles (real time) before the cycle at loop time ``t``: beyond the overrun
        budget is a turret fault, stamped ``t``."""
        self.t_now = t
        self.missed_cycles += missed
        tripped = self._overrun_bucket.add(missed, dt)
        self.max_overrun_level = max(self.max_overrun_level, self._overrun_bucket.level)
        if tripped:
            lp = self.cfg.loop
            self._latch(None, "loop_overrun", f"{self._overrun_bucket.level:.0f} missed cycles in the budget "
                                              f"(at most {lp.overrun_max_cycles}, draining over "
                                              f"{lp.overrun_window_s:g} s; {missed} at the last wake-up)")

    def _telemetry(self, t: float, reads, outs) -> None:
        values = [t, float(self.cycles), self._last_lateness_ns / 1e3, self._last_compute_ns / 1e3,
                  float(self.missed_cycles)]
        for ax, (pos, rate), (ref, u) in zip(self.axes, reads, outs):
            gen = ax.generator
            law = ax.controller.law
            fb = ax.devices.feedback.latest
            mode = "step" if ax.stepping else gen.mode
            values += (STATE_CODES[ax.lifecycle.state], MODE_CODES[mode], ref, gen.rate, pos, rate,
                       ref - pos, getattr(law, "prediction", 0.0), law.kp, ax.controller.position_output,
                       u, fb[0] if fb else 0.0)
        self.port.push_state(values)

    # -- commands -------------------------------------------------------------------------
    def _axis(self, name: str) -> AxisRuntime:
        ax = self.by_name.get(name)
        if ax is None:
            raise KeyError(f"no axis {name!r}; axes: {', '.join(self.by_name)}")
        return ax

    def _in_limits(self, ax: AxisRuntime, target: float) -> str | None:
        lim = ax.config.limits
        if lim.position_min_rad is not None and target < lim.position_min_rad:
            return f"{target:.6g} rad is below the {ax.name} limit {lim.position_min_rad:g} rad"
        if lim.position_max_rad is not None and target > lim.position_max_rad:
            return f"{target:.6g} rad is above the {ax.name} limit {lim.position_max_rad:g} rad"
        return None

    def handle(self, cmd) -> dict:
        """Apply one command; the reply says ok or why not."""
        verb = type(cmd).__struct_config__.tag
        if verb == "status":
            return {"ok": True, **self.status()}
        if verb == "config":
            return {"ok": True, "config": msgspec.to_builtins(self.cfg)}
        if verb == "faults":
            return {"ok": True, "faults": self.faults,
                    "latched": {a.name: a.lifecycle.fault.as_dict() for a in self.axes if a.lifecycle.fault}}
        if verb == "estop":
            self._latch(None, "estop", "emergency stop commanded")
            return {"ok": True, "state": ESTOP}
        names = [a.name for a in self.axes] if getattr(cmd, "axis", "") is None else [cmd.axis]
        try:
            targets = [self._axis(n) for n in names]
        except KeyError as err:
            return C.refuse(str(err.args[0]))
        for ax in targets:
            refusal = ax.lifecycle.allows(verb)
            if refusal and not (verb in ("disable", "stop", "clear_faults") and cmd.axis is None):
                return C.refuse(f"{ax.name}: {refusal}")
        if verb == "enable":
            refusal = self._enable(targets[0])
            return C.refuse(refusal) if refusal else {"ok": True, "state": ENABLED}
        if verb == "disable":
            for ax in targets:
                self._disable(ax)
            return {"ok": True}
        if verb == "clear_faults":
            cleared = []
            for ax in targets:
                if ax.lifecycle.state not in (FAULT, ESTOP):
                    continue
                refusal = ax.lifecycle.clear(self._fault_cause(ax))
                if refusal:
                    return C.refuse(f"{ax.name}: {refusal}")
                cleared.append(ax.name)
                self._event("state", ax.name, None, "fault cleared: idle")
            return {"ok": True, "cleared": cleared}
        ax = targets[0] if targets else None
        if verb == "stop":
            for a in targets:
                if a.lifecycle.state == ENABLED:
                    a.stepping = False
                    a.generator.stop()
            return {"ok": True}
        if verb == "move":
            target = cmd.position_rad + (ax.generator.target if cmd.relative and ax.generator.mode == MOVE
                                         else ax.generator.position if cmd.relative else 0.0)
            if ax.config.limits.continuous and not cmd.relative:
                target = nearest_equivalent(ax.generator.position, cmd.position_rad)  # the short way
            refusal = self._in_limits(ax, target)
            if cmd.rate_rad_s is not None and not 0 < cmd.rate_rad_s <= ax.rate_limit:
                refusal = refusal or f"rate {cmd.rate_rad_s:g} rad/s outside (0, {ax.rate_limit:g}]"
            if cmd.accel_rad_s2 is not None and not 0 < cmd.accel_rad_s2 <= ax.config.limits.accel_max_rad_s2:
                refusal = refusal or (f"acceleration {cmd.accel_rad_s2:g} rad/s² outside "
                                      f"(0, {ax.config.limits.accel_max_rad_s2:g}]")
            if refusal:
                return C.refuse(refusal)
            ax.stepping = False
            ax.guard.smooth()
            ax.generator.move_to(target, cmd.rate_rad_s, cmd.accel_rad_s2)
            return {"ok": True, "target_rad": target}
        if verb == "rate":
            if abs(cmd.rate_rad_s) > ax.rate_limit:
                return C.refuse(f"rate {cmd.rate_rad_s:g} rad/s beyond the {ax.name} limit {ax.rate_limit:g} rad/s")
            lim = ax.config.limits
            if lim.position_min_rad is not None or lim.position_max_rad is not None:
                return C.refuse(f"{ax.name} has position limits: jog it with moves, not at a rate")
            ax.stepping = False
            ax.guard.smooth()
            ax.generator.jog(cmd.rate_rad_s, cmd.accel_rad_s2)
            return {"ok": True}
        if verb == "step":
            start = ax.generator.position
            target = start + cmd.amplitude_rad
            refusal = self._in_limits(ax, target)
            if cmd.amplitude_rad == 0 or not 0 < cmd.duration_s <= 600:
                refusal = refusal or "a step needs a non-zero amplitude and a duration in (0, 600] s"
            if refusal:
                return C.refuse(refusal)
            ax.generator.hold(target)
            ax.guard.stepped(target - ax.position)
            ax.stepping = True
            return {"ok": True, "t_start_s": self.t_now, "from_rad": start, "to_rad": target,
                    "duration_s": cmd.duration_s, "settling_band": cmd.settling_band}
        if verb == "gains":
            from dataclasses import replace
            new = replace(ax.choice, **{k: v for k, v in (("controller", cmd.controller), ("kp", cmd.kp),
                                                       ("ki", cmd.ki), ("kd", cmd.kd)) if v is not None})
            try:
                ctl = build_axis_controller(ax.config, self.period_s, new)
            except (ValueError, TypeError) as err:
                return C.refuse(str(err))
            if ctl.command_kind != ax.controller.command_kind:
                return C.refuse("the new controller drives the motor differently; restart with a new config")
            ax.controller, ax.choice = ctl, new
            self._plan_cache = self._plan()
            self._event("gains", ax.name, None, f"controller {new.controller or ax.config.control.controller}, "
                                                f"kp {new.kp}, ki {new.ki}, kd {new.kd}")
            return {"ok": True, **self._gains(ax)}
        return C.refuse(f"unhandled command {verb!r}")

    def _fault_cause(self, ax: AxisRuntime) -> str | None:
        """What still holds the axis's fault, or None if its cause is gone."""
        now = self.clock()
        f = ax.lifecycle.fault
        stale = self.cfg.loop.stale_after_s
        enc, gyro, fb = ax.devices.encoder.latest, ax.devices.gyro.latest, ax.devices.feedback.latest
        if f.code in ("stale_encoder", "no_readings") and (enc is None or now - enc[1] > stale):
            return "the encoder is still silent"
        if f.code in ("stale_gyro", "no_readings") and (gyro is None or now - gyro[1] > stale):
            return "the gyro is still silent"
        if f.code == "stale_feedback" and (fb is None or now - fb[4] > self.cfg.loop.feedback_stale_after_s):
            return "the driver's feedback is still silent"
        if f.code.startswith("driver_") and (fb is None or fb[3]):
            return f"the driver still reports fault bits {fb[3]:#04x}" if fb else "no driver feedback"
        if f.code in ("overcurrent", "bus_voltage", "overtemperature") and fb is not None:
            tripped = ax.guard.feedback(fb[0], fb[1], fb[2])
            if tripped is not None:
                return tripped[1]
        if f.code == "overspeed" and gyro is not None and abs(gyro[0]) > ax.guard.overspeed:
            return f"the axis still turns at {gyro[0]:.3f} rad/s"
        if f.code == "link_errors" and not all(b.calm for b in ax.buckets):
            return "the link still has errors"
        if f.code == "can_errors" and not self._can_bucket.calm:
            return "CAN error frames still arrive"
        if f.code == "bus_off" and self.transport.stats.bus_off:
            return "the CAN controller has not restarted"
        if f.code == "bus_off" and (enc is None or gyro is None or now - enc[1] > stale or now - gyro[1] > stale):
            return "no fresh readings since the bus restarted"
        return None

    def _gains(self, ax: AxisRuntime) -> dict:
        c = ax.config.control
        law = ax.controller.law
        return {"structure": ax.controller.structure, "controller": ax.choice.controller or c.controller,
                "kp": law.kp, "ki": getattr(law, "ki", None), "kd": getattr(law, "kd", None)}

    def status(self) -> dict:
        axes = {}
        for ax in self.axes:
            enc, gyro = ax.devices.encoder.latest, ax.devices.gyro.latest
            gen = ax.generator
            pos = ax.position if enc else None
            settled = (ax.lifecycle.state == ENABLED and gen.mode == HOLD and pos is not None
                       and abs(gen.position - pos) <= ax.config.limits.settle_band_rad)
            axes[ax.name] = {
                "state": ax.lifecycle.state, "mode": "step" if ax.stepping else gen.mode,
                "position_rad": pos, "rate_rad_s": gyro[0] if gyro else None,
                "reference_rad": gen.position, "target_rad": gen.target if gen.mode != JOG else None,
                "settled": settled, "fault": ax.lifecycle.fault.as_dict() if ax.lifecycle.fault else None,
                "gyro_minus_encoder_rad_s": ax.last_mismatch,
                **self._gains(ax), "limits": msgspec.to_builtins(ax.config.limits),
                "links": {"encoder": ax.devices.encoder.health.as_dict(), "gyro": ax.devices.gyro.health.as_dict(),
                          "feedback": ax.devices.feedback.health.as_dict()}}
        return {"turret": self.turret.name, "axes": axes, "t_s": self.t_now,
                "loop": {"rate_hz": self.cfg.loop.rate_hz, "cycles": self.cycles,
                         "missed_cycles": self.missed_cycles,
                         "lateness_us": self._last_lateness_ns / 1e3, "compute_us": self._last_compute_ns / 1e3}}

    # -- whole runs ---------------------------------------------------------------------
    def _done(self, t: float, stop) -> bool:
        if stop.is_set():
            return True
        return self.has_profile and self.cfg.profile.then == "exit" and t >= self.cfg.profile.duration_s

    def _begin_rest(self) -> float:
        """Shutdown: every enabled axis decelerates to rest; returns the rest deadline (s of loop time)."""
        for ax in self.axes:
            if ax.lifecycle.state == ENABLED:
                ax.stepping = False
                ax.generator.stop()
        self.host.heartbeat(HOST_STATE_STOPPING)
        return REST_TIMEOUT_S

    def _at_rest(self) -> bool:
        return all(ax.lifecycle.state != ENABLED or ax.generator.mode == HOLD for ax in self.axes)

    def run_realtime(self, stop) -> None:
        timer = DeadlineTimer(self.period_s)
        prev = timer.t0_ns
        rest_until = None
        while True:
            wake = timer.wait()
            dt = (wake.woke_ns - prev) / 1e9
            prev = wake.woke_ns
            t = wake.index * self.period_s
            self.note_missed(wake.missed, dt, t)
            if rest_until is None and self._done(t, stop):
                rest_until = t + self._begin_rest()
            if rest_until is not None and (self._at_rest() or t >= rest_until):
                break
            self.cycle(t, dt, self.clock(), wake.lateness_ns)
        self.disable_all()

    def run_lockstep(self, stop) -> None:
        timeout = self.cfg.loop.lockstep_timeout_s
        rest_until = None
        k = 0
        while True:
            t = k * self.period_s
            if rest_until is None and self._done(t, stop):
                rest_until = t + self._begin_rest()
                if stop.is_set():
                    break
            if rest_until is not None and (self._at_rest() or t >= rest_until):
                break
            if k > 0:
                self.host.sync(k)
            self._await_tick(k & 0xFF, timeout)
            self.cycle(t, self.period_s, self.clock(), 0)
            k += 1
        self.disable_all()

    def _await_tick(self, counter: int, timeout: float) -> None:
        deadline = self.clock() + timeout
        for ax in self.axes:
            for link in (ax.devices.encoder, ax.devices.gyro):
                while link.latest is None or link.latest[2] != counter:
                    left = deadline - self.clock()
                    if left <= 0:
                        self._latch(ax, "lockstep_timeout",
                                    f"lock-step: no {link.codec.name} for tick counter {counter}")
                        return
                    link.event.wait(left)
                    link.event.clear()

    # -- results ------------------------------------------------------------------------
    def result(self, settling_band: float = 0.02) -> dict:
        tr = self.trace
        n = tr.n
        t = np.frombuffer(tr.t, dtype=float)[:n]
        out = {"axes": {}, "faults": self.faults, "cycles": n, "transport": self.transport.stats.as_dict(),
               "transport_name": self.transport.name,
               "serial_links": {t_.name: t_.stats.as_dict() for t_ in self.extra_transports}}
        for ax in self.axes:
            s = {k: np.frombuffer(v, dtype=float)[:n] for k, v in tr.signals[ax.name].items()}
            moves = self.profile.moves[ax.name]
            q = self.max_quiet[3 * ax.index: 3 * ax.index + 3]
            axis_out = {"fault": ax.fault, "max_age_s": {"encoder": self.max_age_s[2 * ax.index],
                                                         "gyro": self.max_age_s[2 * ax.index + 1]},
                        "max_quiet_cycles": {"encoder": q[0], "gyro": q[1], "feedback": q[2]},
                        "max_gyro_minus_encoder_rad_s": ax.max_mismatch, "links": {
                "encoder": ax.devices.encoder.health.as_dict(), "gyro": ax.devices.gyro.health.as_dict(),
                "feedback": ax.devices.feedback.health.as_dict()}, "commands_refused": ax.devices.command.refused}
            if moves:
                t_move, target = moves[0]
                t_end = moves[1][0] if len(moves) > 1 else self.cfg.profile.duration_s
                sel = (t >= t_move) & (t < t_end)
                if sel.sum() >= 2:
                    y = s["position"][sel]
                    before = s["reference"][t < t_move]
                    y0 = float(before[-1]) if before.size else float(y[0])
                    m = step_metrics(t[sel], y, target - y0, s["command"][sel], settling_band, y0=y0)
                    axis_out.update(m.as_dict())
                    axis_out["amplitude_rad"] = target - y0
            out["axes"][ax.name] = axis_out
        lat = np.frombuffer(tr.lateness_ns, dtype=np.int64)[:n]
        out["loop"] = {"rate_hz": self.cfg.loop.rate_hz, "lateness_us": percentiles_us(lat),
                       "missed_cycles": self.missed_cycles, "max_overrun_level": self.max_overrun_level}
        out["compute_us"] = percentiles_us(np.frombuffer(tr.stage_ns["total"], dtype=np.int64)[:n])
        out["stages_us"] = {k: percentiles_us(np.frombuffer(v, dtype=np.int64)[:n])
                            for k, v in tr.stage_ns.items() if k != "total"}
        return out
