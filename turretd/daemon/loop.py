"""The control loop of the daemon: one cycle, ``read → checks → update → write → boundary``,
paced in real time or in lock-step (:mod:`turretd.daemon.pacing`: the pacer differs, the
cycle does not).

* **read**: an axis not yet armed is armed (:mod:`turretd.daemon.startup`); otherwise the
  latest encoder and gyro values, each checked for plausibility against the last accepted
  one (:class:`~turretd.daemon.guards.ReadingGuard`), a one-turn encoder of a continuous axis
  unwrapped, and the staleness watchdogs fed (:mod:`turretd.daemon.watchdogs`): no new
  reading for ``loop.stale_after_s`` worth of cycles that the loop actually ran latches
  ``stale_encoder``/``stale_gyro`` (a freeze of the whole machine is not counted), likewise
  driver feedback, whose fault bits, current, voltage and temperature are checked.
* **checks** (every ``SLOW_CHECK_EVERY`` cycles): link errors, CAN error frames and bus-off,
  gyro against encoder; the start-up timeout.
* **update**: each enabled axis's reference generator (moves, jogs, stops under rate and
  acceleration limits), the motion checks (position limits, overspeed, following error),
  and the controller; a stopping axis's ramp (:mod:`turretd.daemon.stops`). An exception or
  a non-finite value latches ``control_error`` on that axis only.
* **write**: one command frame per axis encoded, then the host heartbeat at its rate and
  the frames sent; an axis that is off gets ``DriveMode.OFF`` every cycle.
* **boundary**: the cycle's trace and telemetry record, then every safety command waiting
  (estop, disable, stop) and at most one other command, applied (:mod:`turretd.daemon.dispatch`)
  and answered.

Every fault ends with the axis's output off, at once (stop category 0) or after a monitored
ramp (category 1, state ``stopping``): :mod:`turretd.daemon.faults` lists them. Each stage is
timed into preallocated arrays; nothing is logged from the cycle.
"""

from __future__ import annotations

import math
import threading
import time

from drivers.devices import FrameRouter, HostLink, InsLink, Nmea0183InsLink, TrackerLink
from drivers.protocol import DriveMode, HostState
from drivers.transports.base import Transport
from turretd.config.schema import HilConfig

from . import dispatch, reporting, rest, startup, switching
from .guards import LeakyBucket, stale_cycles
from .latching import FaultLatch
from .pacing import LockstepPacer, RealtimePacer
from .polling import BusPoller
from .profile import StepProfile
from .reading import SensorReader
from .exciting import Excitations
from .record import state_values
from .runtime import STAGES, AxisRuntime, NullPort, Trace, build_axis
from .sightline import Sightline
from .stops import ControlledStops
from .updating import MotionUpdate
from .watchdogs import BusWatch

OFF = DriveMode.OFF
SLOW_CHECK_EVERY = 10   # link-error and bus checks run every this many cycles
NOTIFY_EVERY = 10      # the systemd watchdog is offered a ping every this many cycles (Notifier.tick)


class Daemon:
    """Drivers, controllers and lifecycles for a :class:`HilConfig` on ``transport``."""

    def __init__(self, cfg: HilConfig, transport: Transport, clock=time.monotonic,
                 extra_transports: list[Transport] | None = None, port=None, trace_s: float | None = None,
                 ins_line=None):
        """``port`` connects the command API and telemetry (:class:`NullPort` if None);
        ``trace_s``: seconds of per-cycle trace kept for the result (default: the profile)."""
        self.cfg, self.turret, self.transport, self.clock = cfg, cfg.turret, transport, clock
        self.extra_transports = extra_transports or []
        self.port = port or NullPort()
        lp = cfg.loop
        self.period_s = 1.0 / lp.rate_hz
        self.device_period_s = self.turret.period_s   # the sensors sample once per device tick
        self.router = FrameRouter()
        self.host = HostLink(transport)
        self.axes: list[AxisRuntime] = [build_axis(k, name, axis_cfg, transport, cfg, self.period_s)
                                        for k, (name, axis_cfg) in enumerate(self.turret.axes.items())]
        for ax in self.axes:
            self.router.add(ax.devices.routes())
        self.by_name = {a.name: a for a in self.axes}
        self.profile = StepProfile(cfg.profile, [a.name for a in self.axes])
        self.has_profile = bool(cfg.profile.moves)
        keep = trace_s if trace_s is not None else (cfg.profile.duration_s + rest.REST_TIMEOUT_S)
        self.trace = Trace(int(math.ceil(keep * lp.rate_hz)) + 16, [a.name for a in self.axes])
        self._stage_arrays = tuple(self.trace.stage_ns[s] for s in STAGES)
        self._signal_arrays = [tuple(self.trace.signals[ax.name][k] for k in ("reference", "position", "rate",
                                                                              "command", "kp")) for ax in self.axes]
        self.missed_cycles = self.cycles = 0
        self.t_now = 0.0
        self.now = clock()   # the last cycle's clock reading (lock-step: the loop's time)
        self.last_lateness_ns = self.last_compute_ns = 0
        self.max_overrun_level = 0.0
        self.bus = BusWatch(lp.link_errors_max, lp.link_errors_window_s)
        self._overrun_bucket = LeakyBucket(lp.overrun_max_cycles, lp.overrun_window_s)
        self.controlled_stops = ControlledStops(lp, stale_cycles(lp.ss1_sensor_quiet_max_s, lp), self.event)
        self.stops = self.controlled_stops.records   # every controlled stop: start, outcome, positions
        self.latcher = FaultLatch(self.axes, lp.estop_category, self.controlled_stops, self.event, lambda: self.t_now)
        self.latch = self.latcher.latch   # latch(ax, code, reason, lost=None, category=None)
        self.faults = self.latcher.faults
        self.reader = SensorReader(self.latch, self.event, self.period_s, self.device_period_s,
                                   lp.ss1_standstill_rad_s, self.bus, transport)
        self.sight = Sightline(self.turret, self.by_name, self.period_s, self.event)
        self.ins_link = None                    # the ship's INS on the bus, where the turret has one
        self.ins_line = None                    # ... or its NMEA 0183 serial line (device_links.ins),
        if self.turret.ins is not None:         # read every cycle whether or not the LOS modes run
            if "ins" in cfg.device_links:
                self.ins_link, self.ins_line = Nmea0183InsLink(), ins_line
            elif self.sight.loop is not None:
                self.ins_link = InsLink()
                self.router.add(self.ins_link.routes())
        self._ins_line_lost = False
        self.tracker_link = None                # the video tracker's reports, where the LOS modes can run
        if self.sight.loop is not None:
            self.tracker_link = TrackerLink()
            self.router.add(self.tracker_link.routes())
        self.excitations = Excitations(self.period_s, self.event, getattr(self.port, "decimation", 1))
        self.motion = MotionUpdate(self.latch, self.controlled_stops, self.profile, self.sight, self.excitations)
        self._next_hb = self._slow_dt = 0.0
        self.startup_error: str | None = None   # set when a stream was not armed in time
        self.profile_t0: float | None = None    # loop time the profile started at (once armed)
        self.link_lost = False                  # command_link_lost latched
        self.on_armed = None                    # called once, from the loop, when every stream is armed
        self.status_line = lambda: reporting.status_line(self)   # one line for systemd's STATUS=
        self.notifier = None                    # systemd notification: the loop pings its watchdog itself
        self.threads_at_arming: list[str] | None = None   # the process's threads once every stream was armed
        self.poller = BusPoller()               # the threadless transports, drained by the loop
        self.events_since_status = 0            # events since the last status snapshot
        self.status_due_t = 0.0                 # loop time the next one is due (dispatch.apply_waiting)

    # -- start-up ------------------------------------------------------------------------
    def start(self, threaded: bool = True) -> None:
        """Start the transports: with a reader thread each (``threaded``), or none, the loop
        draining them itself at the start of every cycle (:class:`~turretd.daemon.polling.BusPoller`)."""
        for t in [self.transport, *self.extra_transports]:
            t.start(self._on_frame, threaded=threaded)
        self.poller.transports = [t for t in [self.transport, *self.extra_transports] if not t.threaded]

    def _on_frame(self, t: float, frame_id: int, data: bytes) -> None:
        self.port.push_frame(t, 0, frame_id, data)
        self.router(t, frame_id, data)

    def wait_for_devices(self, timeout_s: float, lockstep: bool) -> None:
        startup.wait_for_devices(self, timeout_s, lockstep)

    def arm_now(self) -> None:
        startup.arm_now(self)

    @property
    def armed(self) -> bool:
        """Every axis's streams armed (not: every axis out of ``starting``: a fault during
        start-up does not arm anything)."""
        return all(ax.armed for ax in self.axes)

    def heartbeat(self, now: float, state: int) -> None:
        """At the configured rate, on the clock of ``now``."""
        if now >= self._next_hb:
            self.host.heartbeat(state)
            self._next_hb = now + 1.0 / self.cfg.loop.heartbeat_rate_hz

    def event(self, kind: str, axis: str | None, code: str | None, message: str) -> None:
        self.events_since_status += 1
        self.port.event({"t_s": self.t_now, "kind": kind, "axis": axis, "code": code, "message": message})

    # -- faults --------------------------------------------------------------------------
    def note_missed(self, missed: int, dt: float, t: float) -> None:
        """Missed cycles (real time) before the cycle at loop time ``t``: beyond the overrun
        budget is a turret fault, stamped ``t``."""
        self.t_now = t
        self.missed_cycles += missed
        tripped = self._overrun_bucket.add(missed, dt)
        self.max_overrun_level = max(self.max_overrun_level, self._overrun_bucket.level)
        if tripped:
            lp = self.cfg.loop
            self.latch(None, "loop_overrun", f"{self._overrun_bucket.level:.0f} missed cycles in the budget "
                                             f"(at most {lp.overrun_max_cycles}, draining over "
                                             f"{lp.overrun_window_s:g} s; {missed} at the last wake-up)")

    # -- enable / disable (turretd.daemon.switching) ---------------------------------------
    def enable(self, ax: AxisRuntime) -> str | None:
        return switching.enable(self, ax)

    def disable(self, ax: AxisRuntime) -> None:
        switching.disable(self, ax)

    def enable_all(self) -> None:
        switching.enable_all(self)

    def disable_all(self) -> None:
        switching.disable_all(self)

    def restart_heartbeat(self) -> None:
        """A heartbeat now (the driver hears a live host before an enable), then at the rate."""
        self._next_hb = -math.inf
        self.heartbeat(self.now, HostState.RUNNING)

    def _drain_ins_line(self, now: float) -> None:
        """The INS's NMEA 0183 sentences since the last cycle, into its link; a line gone
        is announced once (its silence then makes the INS stale, as any INS's)."""
        line = self.ins_line
        line.drain(self.ins_link, now)
        if line.lost is not None and not self._ins_line_lost:
            self._ins_line_lost = True
            self.event("ins", None, "ins_line_lost", f"{line.name}: {line.lost}")

    # -- one cycle ----------------------------------------------------------------------
    def cycle(self, t: float, dt: float, now: float, lateness_ns: int) -> None:
        pc = time.perf_counter_ns
        st = self._stage_arrays
        td = pc()
        if self.poller:
            self.poller.drain(now)
        t0 = pc()
        self.t_now, self.now = t, now
        self.read(t, dt, now)
        t1 = pc()
        self.checks(t, dt)
        t2 = pc()
        self.update(t, dt)
        t3 = pc()
        self.encode()
        t4 = pc()
        self.send(now)
        t5 = pc()
        n = self.trace.n
        if n < self.trace.capacity:
            st[0][n], st[1][n], st[2][n], st[3][n] = t0 - td, t1 - t0, t2 - t1, t3 - t2
            st[4][n], st[5][n], st[7][n] = t4 - t3, t5 - t4, t5 - t0
        self.boundary(t, lateness_ns, t5 - t0)
        if n < self.trace.capacity:
            st[6][n] = pc() - t5

    def read(self, t: float, dt: float, now: float) -> None:
        for ax in self.axes:
            try:
                if ax.armed:
                    self.reader.axis(ax, now, t, dt)
                else:
                    startup.arm_step(self, ax, t)
                    ax.pos, ax.rate = ax.position, 0.0
            except Exception as err:  # nothing in one axis's reading may stop the cycle
                self.latch(ax, "control_error", f"{type(err).__name__} in the read stage: {err}")
                ax.pos, ax.rate = ax.position, 0.0
        sight = self.sight
        if self.ins_line is not None:
            try:
                self._drain_ins_line(now)
            except Exception as err:   # nothing of the INS's line may stop the cycle
                if not self._ins_line_lost:
                    self._ins_line_lost = True   # said once; the INS then goes stale as any INS
                    self.event("ins", None, "ins_line_error", f"{type(err).__name__}: {err}")
        if sight.loop is not None:
            try:
                if self.ins_link is not None:
                    sight.ins(self.ins_link.latest, t, now)
                sight.observe(t, dt)
            except Exception as err:   # the LOS estimate's trouble leaves the axes to their joints
                sight.loop.estimator.u = None
                if sight.mode != "joint":
                    sight.leave(f"{type(err).__name__} in the LOS estimate: {err}")
            if self.tracker_link is not None:
                try:
                    sight.tracker(self.tracker_link.take(), t, now)
                except Exception as err:   # the target estimator's trouble ends track only
                    sight.tracker_failed(f"{type(err).__name__} in the target estimator: {err}")

    def checks(self, t: float, dt: float) -> None:
        """Every SLOW_CHECK_EVERY cycles: link errors per stream, gyro against encoder, CAN
        error frames, bus-off. Until armed: the start-up timeout."""
        self._slow_dt += dt
        if self.cycles % SLOW_CHECK_EVERY == 0:
            try:
                self.reader.slow_checks(self.axes, self._slow_dt)
            except Exception as err:
                self.latch(None, "control_error", f"{type(err).__name__} in the link checks: {err}")
            self._slow_dt = 0.0
        if not self.armed:
            startup.check(self, t)

    def update(self, t: float, dt: float) -> None:
        profile_t = t - self.profile_t0 if self.has_profile and self.profile_t0 is not None else None
        try:
            self.sight.update(t, dt, self.now)
        except Exception as err:
            self.sight.leave(f"{type(err).__name__} in the LOS loop: {err}")
        for ax in self.axes:
            try:
                self.motion.axis(ax, t, dt, profile_t)
            except Exception as err:  # one axis's computation must never stop the cycle
                self.latch(ax, "control_error", f"{type(err).__name__} in the update: {err}")
                ax.ref, ax.u = ax.pos, 0.0

    def encode(self) -> None:
        for ax in self.axes:
            link = ax.devices.command
            on = ax.lifecycle.output_on
            frame = link.encode(ax.mode if on else OFF, on, ax.u if on else 0.0)
            if frame is None:   # a setpoint the frame cannot carry: this axis off, the cycle goes on
                self.latch(ax, "control_error", f"setpoint {ax.u!r} does not fit the command frame")
                frame = link.encode(OFF, False, 0.0)
            ax.frame = frame

    def send(self, now: float) -> None:
        self.heartbeat(now, HostState.RUNNING)  # first: a driver must never hear a command from a stale host
        port = self.port
        for ax in self.axes:
            link = ax.devices.command
            if link.transmit(ax.frame):
                port.push_frame(now, 1, link.frame_id, ax.frame)

    def boundary(self, t: float, lateness_ns: int, compute_ns: int) -> None:
        """The cycle's trace and telemetry record; then the commands waiting."""
        tr = self.trace
        n = tr.n
        if n < tr.capacity:
            tr.t[n] = t
            tr.lateness_ns[n] = lateness_ns
            for ax, sig in zip(self.axes, self._signal_arrays):
                sig[0][n], sig[1][n], sig[2][n], sig[3][n], sig[4][n] = ax.ref, ax.pos, ax.rate, ax.u, ax.controller.law.kp
            tr.n = n + 1
        self.cycles += 1
        self.last_lateness_ns, self.last_compute_ns = lateness_ns, compute_ns
        port = self.port
        if port.state_due():
            port.push_state(state_values(t, self.cycles, lateness_ns, compute_ns, self.missed_cycles, self.axes))
        dispatch.apply_waiting(self)

    def handle(self, cmd) -> dict:
        """Apply one command (:mod:`turretd.daemon.dispatch`); the reply says ok or why not."""
        return dispatch.handle(self, cmd)

    def status(self) -> dict:
        return reporting.status(self)

    def result(self, settling_band: float = 0.02) -> dict:
        return reporting.result(self, settling_band)

    # -- whole runs ---------------------------------------------------------------------
    def _done(self, t: float, stop) -> bool:
        if stop.is_set() or self.startup_error is not None:
            return True
        return (self.has_profile and self.cfg.profile.then == "exit" and self.profile_t0 is not None
                and t - self.profile_t0 >= self.cfg.profile.duration_s)

    def after_cycle(self, t: float) -> None:
        """Once every axis is armed: say so (``on_armed``, once), start the profile (its time
        starts then)."""
        if self.threads_at_arming is None and self.armed:
            self.threads_at_arming = sorted(th.name for th in threading.enumerate())
        if self.on_armed is not None and self.armed:
            on_armed, self.on_armed = self.on_armed, None
            on_armed()
        if self.has_profile and self.profile_t0 is None and self.armed:
            self.enable_all()
            self.profile_t0 = t + self.period_s   # profile time 0 is the next cycle, the first enabled

    def run(self, pacer, stop) -> None:
        """The cycle, paced by ``pacer`` (:class:`RealtimePacer` or :class:`LockstepPacer`),
        until ``stop`` or the profile's end; then the axes are brought to rest and disabled.
        A start-up that failed (a stream never armed) ends the run: ``startup_error`` says why."""
        rest_until = None
        self._next_hb = -math.inf   # a heartbeat at once, then paced on the cycle's clock (lock-step:
        # the loop's time, where the start-up's waiting was paced on real time)
        while True:
            t, dt, lateness_ns = pacer.next(self)
            if rest_until is None and self._done(t, stop):
                rest_until = t + rest.begin(self)
                if pacer.stop_at_once and stop.is_set() or self.startup_error is not None:
                    break
            if rest_until is not None and (rest.at_rest(self) or t >= rest_until):
                break
            pacer.before_cycle(self, t)
            self.cycle(t, dt, pacer.now(self, t), lateness_ns)
            self.after_cycle(t)
            if self.notifier is not None and self.cycles % NOTIFY_EVERY == 0:
                self.notifier.tick(time.monotonic(), True, self.status_line)
        self.disable_all()

    def run_realtime(self, stop) -> None:
        self.run(RealtimePacer(self.period_s), stop)

    def run_lockstep(self, stop) -> None:
        self.run(LockstepPacer(self.period_s, self.cfg.loop.lockstep_timeout_s), stop)
