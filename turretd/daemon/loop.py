"""The control loop of the daemon: per cycle read → update → write, on deadlines or in lock-step.

* **read**: an axis not yet armed is armed (:mod:`turretd.daemon.arming`); otherwise the
  latest encoder and gyro values, each checked for plausibility against the last accepted
  one (:class:`~turretd.daemon.guards.ReadingGuard`), with their age (a one-turn encoder of a
  continuous axis unwrapped). Then the watchdogs: no new reading for ``loop.stale_after_s``
  worth of cycles that the loop actually ran latches ``stale_encoder``/``stale_gyro`` (a
  freeze of the whole machine is not counted), likewise driver feedback; link errors, CAN
  error frames and bus-off; the driver's fault bits and its current, voltage and
  temperature; gyro against encoder. Every fault ends with the axis's output off, at once
  (stop category 0) or after a monitored ramp (category 1, state ``stopping``):
  :mod:`turretd.daemon.faults` lists them.
* **update**: each enabled axis's reference generator (moves, jogs, stops under rate and
  acceleration limits), the motion checks (position limits, overspeed, following error),
  and the controller; a stopping axis's ramp (:mod:`turretd.control.stop_ramp`). An
  exception or a non-finite value latches ``control_error`` on that axis only.
* **write**: one command frame per axis; host heartbeat at its rate; in lock-step the SYNC
  that advances the simulator; an axis that is off gets ``MODE_OFF`` every cycle. Then the
  cycle's telemetry record goes into the ring and, at the cycle boundary, every safety
  command waiting (estop, disable, stop) and at most one other command are applied and
  answered.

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
from turretd.control.trajectory import HOLD, JOG, ReferenceGenerator
from turretd.errors import TurretdError
from turretd.analysis.metrics import step_metrics

from . import commands as C
from . import validate as V
from turretd.control.stop_ramp import DONE, StopRamp

from .arming import StreamArming, error_total
from .faults import DRIVER_BITS, SPECS, TURRET_FAULTS, driver_fault_code
from .guards import ACCEPTED, REJECTED, AxisGuard, LeakyBucket, ReadingGuard, stale_cycles, unwrap
from .lifecycle import ENABLED, ESTOP, FAULT, STATE_CODES, STOPPING, Lifecycle
from .pacing import LockstepPacer, RealtimePacer
from .profile import StepProfile
from .stats import percentiles_us

HOST_STATE_RUNNING = 1
HOST_STATE_STOPPING = 2
REST_TIMEOUT_S = 3.0   # at shutdown: at most this long to bring the axes to rest
MODE_CODES = {"hold": 0, "move": 1, "jog": 2, "step": 3}
SLOW_CHECK_EVERY = 10   # link-error and bus checks run every this many cycles
REST_STILL_CYCLES = 20  # at shutdown: an axis is at rest once its encoder's rate stayed below standstill this long
SILENT_IN_WINDOW = 10   # a sensor silent this many cycles within a rate-check window is the one lost
ENC_RATE_TAU_S = 0.005  # time constant of the encoder's differentiated rate (a controlled stop's
                        # feedback when the gyro is lost)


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
    window_quiet: list = field(default_factory=lambda: [0, 0])   # longest silence in the window: enc, gyro
    arming: tuple = ()           # StreamArming of encoder, gyro, feedback (start-up)
    enc_guard: ReadingGuard | None = None    # plausibility of successive readings
    gyro_guard: ReadingGuard | None = None
    enc_rate: float = 0.0        # the encoder's differentiated rate, filtered [rad/s]
    enc_prev: float = 0.0
    stop: StopRamp | None = None  # the controlled stop in progress (state stopping)
    stop_sensor: str = "gyro"     # the sensor it runs on
    armed: bool = False           # its streams are judged (turretd.daemon.arming)
    enc_pred: float = 0.0         # the gyro's angle since the last accepted encoder reading [rad]
    still_cycles: int = 0         # cycles in a row with the encoder's rate below standstill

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

    def poll_all(self) -> list:
        """The commands to apply at this cycle boundary: every safety command waiting
        (estop, disable, stop) first, then at most one other."""
        return []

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
            rt.arming = tuple(StreamArming(f"{name} {kind}", lp.startup_good_frames)
                              for kind in ("encoder", "gyro", "driver feedback"))
            lim = axis_cfg.limits
            dev_p = self.turret.period_s
            rt.enc_guard = ReadingGuard(rt.guard.overspeed * dev_p, lp.encoder_jump_margin_rad, lim.continuous,
                                        dev_p, lp.resync_frames)
            rt.gyro_guard = ReadingGuard(lp.gyro_jump_accel_ratio * lim.accel_max_rad_s2 * dev_p,
                                         lp.gyro_jump_margin_rad_s, False, dev_p, lp.resync_frames)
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
        self.startup_error: str | None = None   # set when a stream was not armed in time
        self.profile_t0: float | None = None    # loop time the profile started at (once armed)
        self.stops: list[dict] = []             # every controlled stop: start, outcome, positions
        self._can_based = False                 # the CAN error-frame bucket has its baseline
        self._trusted_quiet_max = stale_cycles(cfg.loop.ss1_sensor_quiet_max_s, cfg.loop)
        self._standstill_rad_s = cfg.loop.ss1_standstill_rad_s
        self._link_lost = False                 # command_link_lost latched
        self.on_armed = None                    # called once, from the loop, when every stream is armed

    # -- start-up ------------------------------------------------------------------------
    def start(self) -> None:
        for t in [self.transport, *self.extra_transports]:
            t.start(self._on_frame)

    def _on_frame(self, t: float, frame_id: int, data: bytes) -> None:
        self.port.push_frame(t, 0, frame_id, data)
        self.router(t, frame_id, data)

    def wait_for_devices(self, timeout_s: float, lockstep: bool) -> None:
        """Until every encoder and gyro has been heard at all; else an error naming the silent
        ones. The streams are armed (judged) only later, by the loop itself
        (:mod:`turretd.daemon.arming`)."""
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

    def _arm_step(self, ax: AxisRuntime, t: float) -> None:
        """One look at a starting axis's streams; arm it once all three delivered a good run."""
        d = ax.devices
        done = [s.observe(link.health) for s, link in zip(ax.arming, (d.encoder, d.gyro, d.feedback))]
        if all(done) and d.encoder.latest is not None and d.gyro.latest is not None and d.feedback.latest:
            self._armed(ax, t)

    def _check_startup(self, t: float) -> None:
        """A stream not armed within the start-up timeout fails the start-up (every one named)."""
        if self.startup_error is None and t >= self.cfg.loop.startup_timeout_s and not self.armed:
            lost = "; ".join(s.describe() for ax in self.axes if not ax.armed for s in ax.arming if not s.armed)
            names = ", ".join(ax.name for ax in self.axes if not ax.armed)
            self.startup_error = (f"start-up failed: {names} not armed within loop.startup_timeout_s = "
                                  f"{self.cfg.loop.startup_timeout_s:g} s of the loop's first cycle: {lost}")

    def _armed(self, ax: AxisRuntime, t: float) -> None:
        """The axis's streams are judged from now on: watchdogs start from here."""
        d = ax.devices
        enc, gyro = d.encoder.latest, d.gyro.latest
        ax.armed = True
        ax.position = ax.window_from = enc[0]
        ax.enc_prev = enc[0]
        ax.enc_counter, ax.gyro_counter = enc[2], gyro[2]
        ax.enc_guard.seed(enc[0], (enc[2] - 1) & 0xFF, t)   # the next cycle consumes this reading
        ax.gyro_guard.seed(gyro[0], (gyro[2] - 1) & 0xFF, t)
        ax.gyro_angle, ax.window_ticks, ax.window_quiet = 0.0, 0, [0, 0]
        for bucket, link in zip(ax.buckets, (d.encoder, d.gyro, d.feedback)):
            bucket.feed_total(error_total(link.health), 0.0)   # what came before is not judged
            bucket.level = 0.0
        j = 2 * ax.index
        self._seen[j] = self._seen[j + 1] = None   # the next cycle consumes the latest readings
        self._quiet[j] = self._quiet[j + 1] = 0
        ax.fb_seen, ax.fb_quiet = (d.feedback.latest[4] if d.feedback.latest else None), 0
        ax.generator.hold(ax.position)
        ax.lifecycle.sensors_live()   # starting → idle (an axis latched in fault meanwhile stays there)
        before = ", ".join(f"{s.name} {s.before['frames']} frames/"
                           f"{sum(v for k, v in s.before.items() if k != 'frames')} errors" for s in ax.arming)
        self._event("state", ax.name, None, f"sensors armed: idle (before arming, not judged: {before})")

    def arm_now(self) -> None:
        """Arm every axis that has readings at once, without the good-run wait: for tests and
        tools that feed frames by hand (the loop arms by itself otherwise)."""
        for ax in self.axes:
            if not ax.armed and ax.devices.encoder.latest and ax.devices.gyro.latest:
                for s, link in zip(ax.arming, (ax.devices.encoder, ax.devices.gyro, ax.devices.feedback)):
                    s.observe(link.health)
                self._armed(ax, self.t_now)

    @property
    def armed(self) -> bool:
        """Every axis's streams armed (not: every axis out of ``starting``: a fault during
        start-up does not arm anything)."""
        return all(ax.armed for ax in self.axes)

    def _heartbeat(self, now: float, state: int) -> None:
        if now >= self._next_hb:
            self.host.heartbeat(state)
            self._next_hb = now + 1.0 / self.cfg.loop.heartbeat_rate_hz

    def _event(self, kind: str, axis: str | None, code: str | None, message: str) -> None:
        self.port.event({"t_s": self.t_now, "kind": kind, "axis": axis, "code": code, "message": message})

    def _latch(self, ax: AxisRuntime | None, code: str, reason: str, lost: str | None = None,
               category: int | None = None) -> None:
        """Latch a fault on ``ax`` (every axis for a turret fault, or for ``ax`` None),
        stamped with the loop's time (as events are). ``lost``: the sensor the fault makes
        untrusted ("encoder" or "gyro"), so a controlled stop runs on the other;
        ``category``: the stop category, default the fault table's (the e-stop's:
        ``loop.estop_category``)."""
        if category is None:
            category = self.cfg.loop.estop_category if code == "estop" else SPECS[code].stop
        if code == "estop" and any(a.lifecycle.state == STOPPING and a.lifecycle.fault.code == "estop"
                                   for a in self.axes):
            category = 0   # a second e-stop during a category-1 e-stop's ramp cuts at once
        if ax is None or code in TURRET_FAULTS:
            for a in self.axes:
                self._latch_one(a, code, reason, lost, category)
        else:
            self._latch_one(ax, code, reason, lost, category)

    def _latch_one(self, ax: AxisRuntime, code: str, reason: str, lost: str | None, category: int) -> None:
        t = self.t_now
        lc = ax.lifecycle
        trusted = ax.stop_sensor if lc.state == STOPPING else ("encoder" if lost == "gyro" else "gyro")
        if category == 1:
            j = 2 * ax.index + (1 if trusted == "gyro" else 0)
            if (ax.controller.rate_loop is None or self._quiet[j] >= self._trusted_quiet_max
                    or (lc.state == STOPPING and lost == ax.stop_sensor)):
                category = 0   # no rate loop, or the sensor the ramp would run on is failing too
        was = lc.state
        new = lc.latch(code, reason, t, category)
        if lc.state == STOPPING and was == ENABLED:
            self._begin_controlled_stop(ax, trusted, code)
        if not lc.output_on and ax.stop is not None:
            self._end_controlled_stop(ax, f"cut by {code}: {reason}")
        if new:
            ax.stepping = False
            self.faults.append({"axis": ax.name, "code": code, "reason": reason, "t_s": t,
                                "stop_category": category if was in (ENABLED, STOPPING) else None})
            self._event("fault", ax.name, code, reason)

    def _begin_controlled_stop(self, ax: AxisRuntime, sensor: str, code: str) -> None:
        lp = self.cfg.loop
        v0 = ax.enc_rate if sensor == "encoder" else ax.gyro_guard.last
        a = ax.config.limits.accel_max_rad_s2
        # The time limit: the configured one, but never less than 1.5 x this stop's ideal time
        # + 0.1 s (a stop from a high rate is not cut for taking as long as physics needs).
        limit = max(lp.ss1_time_limit_s, 1.5 * abs(v0) / a + 0.1)
        ax.stop = StopRamp(v0, a, limit, lp.ss1_tolerance_rad_s, lp.ss1_tolerance_ratio,
                           lp.ss1_standstill_rad_s, lp.ss1_patience_cycles)
        ax.stop_sensor = sensor
        self.stops.append({"axis": ax.name, "code": code, "sensor": sensor, "t_start_s": self.t_now,
                           "rate_rad_s": v0, "position_rad": ax.position,
                           "ideal_distance_rad": ax.stop.ideal_distance_rad, "outcome": None,
                           "t_end_s": None, "end_position_rad": None})
        self._event("stop", ax.name, code, f"controlled stop (SS1) on the {sensor}: from {v0:.3f} rad/s at "
                                           f"{ax.config.limits.accel_max_rad_s2:g} rad/s², ideal "
                                           f"{ax.stop.ideal_distance_rad:.4f} rad")

    def _end_controlled_stop(self, ax: AxisRuntime, outcome: str) -> None:
        ax.stop = None
        ax.lifecycle.stopped()
        rec = next((s for s in reversed(self.stops) if s["axis"] == ax.name and s["outcome"] is None), None)
        if rec is not None:
            rec.update(outcome=outcome, t_end_s=self.t_now, end_position_rad=ax.position)
        self._event("stop", ax.name, None, "controlled stop: at rest, output off, brake on" if outcome == DONE
                    else f"controlled stop cut short, output off: {outcome}")

    def _ramp(self, ax: AxisRuntime, rate: float, dt: float) -> float:
        """One cycle of a controlled stop: the rate loop follows the monitored ramp on the
        trusted sensor, which must stay fresh; standstill is judged on the encoder's rate
        (relative to the structure) wherever the encoder is fresh."""
        j = 2 * ax.index
        quiet_enc, quiet_gyro = self._quiet[j], self._quiet[j + 1]
        if (quiet_enc if ax.stop_sensor == "encoder" else quiet_gyro) >= self._trusted_quiet_max:
            self._end_controlled_stop(ax, f"the {ax.stop_sensor} the ramp runs on fell silent")
            return 0.0
        trusted = ax.enc_rate if ax.stop_sensor == "encoder" else rate
        still = ax.enc_rate if quiet_enc < self._trusted_quiet_max else None
        ref, verdict = ax.stop.update(trusted, dt, still)
        if verdict is not None:
            self._end_controlled_stop(ax, verdict)
            return 0.0
        return ax.controller.rate_loop.update(ref - trusted, dt)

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
        elif was == STOPPING:   # a disable cuts a controlled stop: output off at once
            self._end_controlled_stop(ax, "cut by disable")

    def enable_all(self) -> None:
        """Enable every idle axis (the profile's start); the driver hears a live host first."""
        self._next_hb = 0.0
        self._heartbeat(self.clock(), HOST_STATE_RUNNING)
        for ax in self.axes:
            self._enable(ax)
        self.profile.start({ax.name: ax.generator.position for ax in self.axes})

    def disable_all(self) -> None:
        for ax in self.axes:   # a controlled stop still running at the end is cut (recorded so)
            if ax.lifecycle.state == STOPPING:
                self._end_controlled_stop(ax, "cut at shutdown")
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

    def cycle(self, t: float, dt: float, now: float, lateness_ns: int) -> None:
        pc = time.perf_counter_ns
        t0 = pc()
        self.t_now = t
        plan = self._plan_cache
        reads = []
        for k, entry in enumerate(plan):
            try:
                reads.append(self._read_axis(k, entry, now, t, dt))
            except Exception as err:  # nothing in one axis's reading may stop the cycle
                self._latch(entry[0], "control_error", f"{type(err).__name__} in the read stage: {err}")
                reads.append((entry[0].position, 0.0))
        self._slow_dt += dt
        if self.cycles % SLOW_CHECK_EVERY == 0:
            try:
                self._slow_checks(self._slow_dt)
            except Exception as err:
                self._latch(None, "control_error", f"{type(err).__name__} in the link checks: {err}")
            self._slow_dt = 0.0
        if not self.armed:
            self._check_startup(t)
        t1 = pc()
        outs = []
        for entry, (pos, rate) in zip(plan, reads):
            try:
                ref, u = self._update_axis(entry, pos, rate, t, dt)
            except Exception as err:  # one axis's computation must never stop the cycle
                self._latch(entry[0], "control_error", f"{type(err).__name__} in the update: {err}")
                ref, u = pos, 0.0
            outs.append((ref, u))
        t2 = pc()
        frames = []
        for entry, (_, u) in zip(plan, outs):
            ax, link = entry[0], entry[4]
            on = ax.lifecycle.output_on
            frame = link.encode(ax.mode if on else MODE_OFF, on, u if on else 0.0)
            if frame is None:   # a setpoint the frame cannot carry: this axis off, the cycle goes on
                self._latch(ax, "control_error", f"setpoint {u!r} does not fit the command frame")
                frame = link.encode(MODE_OFF, False, 0.0)
            frames.append(frame)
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
            tr.t[n] = t
            tr.lateness_ns[n] = lateness_ns
            st = self._stage_arrays
            st[0][n], st[1][n], st[2][n], st[3][n], st[4][n] = t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4 - t0
            for entry, (pos, rate), (ref, u) in zip(plan, reads, outs):
                entry[5][n], entry[6][n], entry[7][n], entry[8][n] = ref, pos, rate, u
                entry[9][n] = entry[0].controller.law.kp
            tr.n = n + 1
        self.cycles += 1
        self._last_lateness_ns, self._last_compute_ns = lateness_ns, t4 - t0
        self._telemetry(t, reads, outs)
        self._commands()

    def _commands(self) -> None:
        """At the cycle boundary: every safety command waiting (estop, disable, stop) first,
        then at most one other command (see :meth:`NullPort.poll_all`). A command link that
        is lost (the telemetry process gone) is a turret fault: nobody could stop a jog."""
        port = self.port
        reqs = port.poll_all()
        if getattr(port, "lost", False) and not self._link_lost:
            self._link_lost = True
            self._latch(None, "command_link_lost", "the command pipe from the telemetry process closed")
        for req in reqs:
            req_id, cmd = req
            try:
                reply = self.handle(cmd)
            except Exception as err:  # a command must never take the loop down
                reply = C.refuse(f"internal error: {type(err).__name__}: {err}")
            self.port.reply(req_id, reply)

    def _read_axis(self, k: int, entry, now: float, t: float, dt: float) -> tuple[float, float]:
        """The read stage of one axis: staleness, plausibility, unwrapping, the rate checks'
        bookkeeping, driver feedback. Returns (position, gyro rate)."""
        ax = entry[0]
        if not ax.armed:
            self._arm_step(ax, t)
            return (ax.position, 0.0)
        enc, gyro = entry[1].latest, entry[2].latest
        # Staleness counts the cycles this loop ran without a new reading, so a freeze of the
        # whole machine (the loop stalls too, and skips its missed cycles) is not a sensor
        # fault; a silent sensor or a stalled data path is, after ``limit`` cycles. A reading
        # the plausibility guard rejects, or a repeat of the last one, is no new reading.
        seen, quiet, limit = self._seen, self._quiet, self._stale_cycles
        fresh = [False, False]
        for i, (reading, link, guard, name) in enumerate(((enc, entry[1], ax.enc_guard, "encoder"),
                                                          (gyro, entry[2], ax.gyro_guard, "gyro"))):
            j = 2 * k + i
            if reading[1] != seen[j]:
                seen[j] = reading[1]
                verdict = guard.check(reading[0], reading[2], t)
                if verdict == ACCEPTED:
                    fresh[i] = True
                elif verdict == REJECTED:
                    link.health.implausible += 1
                    if guard.resync_due:
                        self._resync(ax, name, reading, t)
                        fresh[i] = True
            if fresh[i]:
                quiet[j] = 0
            else:
                quiet[j] += 1
            age = now - reading[1]
            if age > self.max_age_s[j]:
                self.max_age_s[j] = age
            if quiet[j] > self.max_quiet[j + k]:
                self.max_quiet[j + k] = quiet[j]
            if quiet[j] > ax.window_quiet[i]:
                ax.window_quiet[i] = quiet[j]
            if quiet[j] >= limit:
                self._latch(ax, f"stale_{name}", f"stale {name}: no new reading for {quiet[j]} cycles "
                                                 f"({1e3 * quiet[j] * self.period_s:.0f} ms of cycles run)", lost=name)
        rate = ax.gyro_guard.last
        ax.enc_pred += rate * dt
        raw = ax.enc_guard.last
        pos = unwrap(ax.position, raw) if ax.config.limits.continuous else raw
        if fresh[0]:
            ax.enc_pred = 0.0
            ticks = (ax.enc_guard.counter - ax.enc_counter) & 0xFF
            if ticks:
                span = ticks * self.device_period_s
                beta = 1.0 - math.exp(-span / ENC_RATE_TAU_S)
                ax.enc_rate += beta * ((pos - ax.enc_prev) / span - ax.enc_rate)
            ax.enc_prev = pos
            ax.window_ticks += ticks
            ax.enc_counter = ax.enc_guard.counter
        ax.position = pos
        ax.still_cycles = ax.still_cycles + 1 if abs(ax.enc_rate) < self._standstill_rad_s else 0
        # Gyro against encoder, by the devices' sample counters (not the loop's timing):
        # each gyro sample stands for the ticks since the previous one.
        if fresh[1]:
            ax.gyro_angle += rate * ((ax.gyro_guard.counter - ax.gyro_counter) & 0xFF) * self.device_period_s
            ax.gyro_counter = ax.gyro_guard.counter
        self._check_feedback(ax, entry[10].latest)
        return (pos, rate)

    def _resync(self, ax: AxisRuntime, name: str, reading, t: float) -> None:
        """A stream consistent again but displaced (after a stall, or a real jump): re-seed
        its plausibility check. The gyro's rate is absolute; the encoder of a continuous
        axis keeps the turn nearest the position the gyro predicts since its last accepted
        reading (an error of less than π: never a turn off), a multi-turn encoder is absolute."""
        guard = ax.enc_guard if name == "encoder" else ax.gyro_guard
        before = guard.last
        guard.seed(reading[0], reading[2], t)
        guard.resyncs += 1
        if name == "encoder" and ax.config.limits.continuous:
            predicted = ax.position + ax.enc_pred
            ax.position = unwrap(predicted, reading[0])
            ax.enc_prev = ax.position
        self._event("resync", ax.name, None, f"{name} re-synchronised after {guard.resync_frames} consistent "
                                             f"rejected readings: {before:.4f} → {reading[0]:.4f}")

    def _update_axis(self, entry, pos: float, rate: float, t: float, dt: float) -> tuple[float, float]:
        """The update stage of one axis: (reference, command)."""
        ax = entry[0]
        state = ax.lifecycle.state
        if state == STOPPING:
            u = self._ramp(ax, rate, dt)
            if not math.isfinite(u):
                self._latch(ax, "control_error", f"the stop ramp's command is {u!r}")
                return pos, 0.0
            return pos, u
        if state != ENABLED:
            return pos, 0.0
        gen = entry[3]
        if self.has_profile and self.profile_t0 is not None:
            target = self.profile.due(ax.name, t - self.profile_t0)
            if target is not None:
                gen.hold(target)  # a profile move is a step of the reference
                ax.guard.stepped(target - pos)
        ref = gen.update(dt)
        tripped = ax.guard.motion(ref, pos, rate)
        if tripped is not None:
            self._latch(ax, *tripped)
            return (pos, self._ramp(ax, rate, dt)) if ax.lifecycle.state == STOPPING else (pos, 0.0)
        u = ax.controller.update(ref, pos, rate, dt)
        if not (math.isfinite(u) and math.isfinite(ref)):
            self._latch(ax, "control_error", f"non-finite value in the update: reference {ref!r}, command {u!r}")
            return pos, 0.0
        return ref, u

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
        if fb[3] and ax.lifecycle.output_on:
            self._latch(ax, driver_fault_code(fb[3]), f"driver reports fault bits {fb[3]:#04x} "
                        f"({', '.join(c for k, c in enumerate(DRIVER_BITS) if fb[3] & (1 << k))})")
        tripped = ax.guard.feedback(fb[0], fb[1], fb[2])
        if tripped is not None:
            self._latch(ax, *tripped)

    def _slow_checks(self, dt: float) -> None:
        """Every SLOW_CHECK_EVERY cycles: link errors per stream, CAN error frames, bus-off."""
        for ax in self.axes:
            if not ax.armed:
                continue
            d = ax.devices
            for bucket, (name, link) in zip(ax.buckets, (("encoder", d.encoder), ("gyro", d.gyro),
                                                          ("feedback", d.feedback))):
                h = link.health
                if bucket.feed_total(error_total(h), dt):
                    self._latch(ax, "link_errors", f"{name}: {h.crc_errors} CRC, {h.length_errors} length, "
                                                   f"{h.gap_events} counter gaps ({h.counter_gaps} frames), {h.late} late, "
                                                   f"{h.implausible} implausible errors so far, more than "
                                                   f"{bucket.capacity:g} within "
                                                   f"{self.cfg.loop.link_errors_window_s:g} s",
                                lost=name if name != "feedback" else None,
                                category=None if name != "feedback" else 0)
        lp = self.cfg.loop
        for ax in self.axes:
            if not ax.armed:
                continue
            # Gyro against encoder over a window: their difference is the gyro's error plus the
            # deck's rate (the gyro is inertial, the encoder relative to the deck). Integrated,
            # not differentiated, so the sampling of either stream does not matter.
            window_s = ax.window_ticks * self.device_period_s
            if window_s >= lp.rate_check_window_s:
                mismatch = (ax.gyro_angle - (ax.position - ax.window_from)) / window_s
                if abs(mismatch) > lp.rate_mismatch_max_rad_s:
                    # A sensor that fell silent within the window is the one lost; otherwise
                    # which one lies is unknown (category 0).
                    enc_q, gyro_q = ax.window_quiet
                    lost = ("encoder" if enc_q >= SILENT_IN_WINDOW and enc_q >= gyro_q else
                            "gyro" if gyro_q >= SILENT_IN_WINDOW else None)
                    self._latch(ax, "sensor_mismatch", f"gyro and encoder disagree by {mismatch:.3f} rad/s over "
                                                       f"{1e3 * window_s:.0f} ms"
                                + (f" (the {lost} silent for {max(enc_q, gyro_q)} cycles of it)" if lost else ""),
                                lost=lost, category=1 if lost else 0)
                ax.last_mismatch = mismatch
                if abs(mismatch) > ax.max_mismatch:
                    ax.max_mismatch = abs(mismatch)
                ax.gyro_angle, ax.window_from, ax.window_ticks = 0.0, ax.position, 0
                ax.window_quiet = [0, 0]
        st = self.transport.stats
        if not self._can_based:   # error frames before the loop's first look are not judged
            self._can_based = True
            self._can_bucket.feed_total(st.error_frames, 0.0)
            self._can_bucket.level = 0.0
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
        from .validate import in_limits
        return in_limits(ax.name, ax.config.limits, target)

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
        if verb in ("move", "rate", "step", "gains"):
            # Every field against the axis's limits and state (turretd.daemon.validate):
            # refused with the field, never clipped.
            # A step's reference is where the step goes, not where the axis is: a move or jog
            # that takes over starts from where the axis is (checked so, then rebased).
            gen = (V.GeneratorView(ax.position, ax.position, HOLD, ax.gyro_guard.last)
                   if ax.stepping and verb in ("move", "rate") else ax.generator)
            refusal = V.check(cmd, ax.config, ax.rate_limit, gen, ax.controller.structure, ax.name,
                              self.period_s, ax.choice)
            if refusal is not None:
                return refusal
            if ax.stepping and verb in ("move", "rate"):
                gyro = ax.devices.gyro.latest
                ax.generator.rebase(ax.position, gyro[0] if gyro else 0.0)
        if verb == "stop":
            for a in targets:
                if a.lifecycle.state == ENABLED:
                    if a.stepping:   # stop where the axis is, not at the step's end
                        gyro = a.devices.gyro.latest
                        a.generator.rebase(a.position, gyro[0] if gyro else 0.0)
                    a.stepping = False
                    a.generator.stop()
            return {"ok": True}
        if verb == "move":
            target = V.move_target(cmd, ax.config.limits, ax.generator)  # the short way on a continuous axis
            ax.stepping = False
            ax.guard.smooth()
            ax.generator.move_to(target, cmd.rate_rad_s, cmd.accel_rad_s2)
            return {"ok": True, "target_rad": target}
        if verb == "rate":
            ax.stepping = False
            ax.guard.smooth()
            ax.generator.jog(cmd.rate_rad_s, cmd.accel_rad_s2)
            return {"ok": True}
        if verb == "step":
            start = ax.generator.position
            target = start + cmd.amplitude_rad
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
        """What still holds any of the axis's latched faults (the first, and those that cut
        its controlled stop short), or None if every cause is gone."""
        if not ax.armed:
            return "its device streams are not armed yet (start-up)"
        for f in (ax.lifecycle.fault, *ax.lifecycle.more):
            cause = self._cause_of(ax, f)
            if cause:
                return cause
        return None

    def _cause_of(self, ax: AxisRuntime, f) -> str | None:
        now = self.clock()
        stale = self.cfg.loop.stale_after_s
        enc, gyro, fb = ax.devices.encoder.latest, ax.devices.gyro.latest, ax.devices.feedback.latest
        if f.code in ("stale_encoder", "no_readings") and (enc is None or now - enc[1] > stale):
            return "the encoder is still silent"
        if f.code in ("stale_gyro", "no_readings") and (gyro is None or now - gyro[1] > stale):
            return "the gyro is still silent"
        for name, guard in (("encoder", ax.enc_guard), ("gyro", ax.gyro_guard)):
            if f.code in (f"stale_{name}", "link_errors", "sensor_mismatch") and guard.rejecting:
                return f"the {name}'s latest readings are still implausible (rejected)"
        if f.code == "command_link_lost" and self._link_lost:
            return "the command link is still down: restart the daemon"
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
                "position_rad": pos, "rate_rad_s": ax.gyro_guard.last if gyro else None,
                "reference_rad": gen.position, "target_rad": gen.target if gen.mode != JOG else None,
                "settled": settled, "fault": ax.lifecycle.fault.as_dict() if ax.lifecycle.fault else None,
                "gyro_minus_encoder_rad_s": ax.last_mismatch,
                **self._gains(ax), "limits": msgspec.to_builtins(ax.config.limits),
                "links": {"encoder": ax.devices.encoder.health.as_dict(), "gyro": ax.devices.gyro.health.as_dict(),
                          "feedback": ax.devices.feedback.health.as_dict()}}
        return {"turret": self.turret.name, "axes": axes, "t_s": self.t_now,
                "loop": {"rate_hz": self.cfg.loop.rate_hz, "cycles": self.cycles,
                         "missed_cycles": self.missed_cycles,
                         "lateness_us": self._last_lateness_ns / 1e3, "compute_us": self._last_compute_ns / 1e3,
                         "unknown_frames": self.router.unknown}}

    # -- whole runs ---------------------------------------------------------------------
    def _done(self, t: float, stop) -> bool:
        if stop.is_set() or self.startup_error is not None:
            return True
        return (self.has_profile and self.cfg.profile.then == "exit" and self.profile_t0 is not None
                and t - self.profile_t0 >= self.cfg.profile.duration_s)

    def _after_cycle(self, t: float) -> None:
        """Once every axis is armed: say so (``on_armed``, once), start the profile (its time
        starts then)."""
        if self.on_armed is not None and self.armed:
            on_armed, self.on_armed = self.on_armed, None
            on_armed()
        if self.has_profile and self.profile_t0 is None and self.armed:
            self.enable_all()
            self.profile_t0 = t + self.period_s   # profile time 0 is the next cycle, the first enabled

    def _begin_rest(self) -> float:
        """Shutdown: every enabled axis decelerates to rest; returns the rest deadline (s of loop time)."""
        for ax in self.axes:
            if ax.lifecycle.state == ENABLED:
                if ax.stepping:   # decelerate from where the axis is, not from the step's end
                    ax.generator.rebase(ax.position, ax.gyro_guard.last)
                ax.stepping = False
                ax.generator.stop()
        self.host.heartbeat(HOST_STATE_STOPPING)
        return REST_TIMEOUT_S

    def _at_rest(self) -> bool:
        """Every enabled axis's reference stopped and the axis itself still (its encoder's rate
        below standstill for REST_STILL_CYCLES), no controlled stop in progress."""
        return all(ax.lifecycle.state != STOPPING and (ax.lifecycle.state != ENABLED or (
            ax.generator.mode == HOLD and ax.still_cycles >= REST_STILL_CYCLES)) for ax in self.axes)

    def run(self, pacer, stop) -> None:
        """The cycle, paced by ``pacer`` (:class:`RealtimePacer` or :class:`LockstepPacer`),
        until ``stop`` or the profile's end; then the axes are brought to rest and disabled.
        A start-up that failed (a stream never armed) ends the run: ``startup_error`` says why."""
        rest_until = None
        while True:
            t, dt, lateness_ns = pacer.next(self)
            if rest_until is None and self._done(t, stop):
                rest_until = t + self._begin_rest()
                if pacer.stop_at_once and stop.is_set() or self.startup_error is not None:
                    break
            if rest_until is not None and (self._at_rest() or t >= rest_until):
                break
            pacer.before_cycle(self, t)
            self.cycle(t, dt, self.clock(), lateness_ns)
            self._after_cycle(t)
        self.disable_all()

    def run_realtime(self, stop) -> None:
        self.run(RealtimePacer(self.period_s), stop)

    def run_lockstep(self, stop) -> None:
        self.run(LockstepPacer(self.period_s, self.cfg.loop.lockstep_timeout_s), stop)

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
               "serial_links": {t_.name: t_.stats.as_dict() for t_ in self.extra_transports},
               "unknown_frames": self.router.unknown}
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
                t0 = self.profile_t0 or 0.0   # the profile's times count from its start
                t_move, target = moves[0]
                t_end = (moves[1][0] if len(moves) > 1 else self.cfg.profile.duration_s) + t0
                t_move += t0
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
