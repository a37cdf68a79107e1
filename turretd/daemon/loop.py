"""The control loop of the daemon: per cycle read → update → write, on deadlines or in lock-step.

* **read**: the latest encoder and gyro values of every axis, with their age. A reading
  older than ``loop.stale_after_s`` latches a fault on that axis, which switches its
  output off.
* **update**: each enabled axis's controller (:mod:`turretd.control`), reference from the
  motion profile.
* **write**: one command frame per axis (current or voltage by the structure); host
  heartbeat at its rate; in lock-step the SYNC that advances the simulator.

Per cycle it records wake-up lateness, the time of each stage (read, control, encode,
send) and the axes' signals, in preallocated arrays: nothing is allocated for the record
in the cycle and nothing is logged from it.
"""

from __future__ import annotations

import math
import time
from array import array
from dataclasses import dataclass, field

import numpy as np

from drivers.devices import AxisDevices, FrameRouter, HostLink
from drivers.protocol import MODE_CURRENT, MODE_OFF, MODE_VOLTAGE
from drivers.transports.base import Transport
from turretd.config.schema import HilConfig
from turretd.control.build import build_axis_controller
from turretd.errors import TurretdError
from turretd.metrics import step_metrics

from .profile import StepProfile
from .stats import percentiles_us
from .timing import DeadlineTimer

HOST_STATE_RUNNING = 1
HOST_STATE_STOPPING = 2
REST_S = 0.3  # after the profile: hold where the axes are for this long, then disable


@dataclass
class AxisRuntime:
    name: str
    index: int
    devices: AxisDevices
    controller: object
    mode: int
    enabled: bool = False
    fault: str | None = None
    fault_at_s: float | None = None


@dataclass
class Trace:
    """Per-cycle record, preallocated for ``capacity`` cycles."""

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


class Daemon:
    """Builds drivers and controllers for a :class:`HilConfig` on ``transport``."""

    def __init__(self, cfg: HilConfig, transport: Transport, clock=time.monotonic,
                 extra_transports: list[Transport] | None = None):
        """``transport`` carries the commands and every device not on one of
        ``extra_transports`` (serial lines); received frames from all go to one router."""
        self.cfg = cfg
        self.extra_transports = extra_transports or []
        self.turret = cfg.turret
        self.transport = transport
        self.clock = clock
        self.period_s = 1.0 / cfg.loop.rate_hz
        self.router = FrameRouter()
        self.host = HostLink(transport)
        self.axes: list[AxisRuntime] = []
        for k, (name, axis_cfg) in enumerate(self.turret.axes.items()):
            dev = AxisDevices(transport, k)
            self.router.add(dev.routes())
            ctl = build_axis_controller(axis_cfg, self.period_s)
            mode = MODE_VOLTAGE if ctl.command_kind == "voltage" else MODE_CURRENT
            self.axes.append(AxisRuntime(name, k, dev, ctl, mode))
        self.profile = StepProfile(cfg.profile, [a.name for a in self.axes])
        cycles = int(math.ceil((cfg.profile.duration_s + REST_S) * cfg.loop.rate_hz)) + 16
        self.trace = Trace(cycles, [a.name for a in self.axes])
        self.missed_cycles = 0
        self.faults: list[dict] = []
        self._next_hb = 0.0
        self._plan_cache = self._plan()
        st = self.trace.stage_ns
        self._stage_arrays = (st["read"], st["control"], st["encode"], st["send"], st["total"])

    def start(self) -> None:
        for t in [self.transport, *self.extra_transports]:
            t.start(self.router)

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
                return
            if self.clock() > deadline:
                raise TurretdError(f"no frames after {timeout_s:g} s from: {', '.join(silent)} "
                                   f"(is the simulator or the turret on {self.transport.name}?)")
            if lockstep:
                self.host.sync(0)
            time.sleep(0.01)
            self._heartbeat(self.clock(), HOST_STATE_RUNNING)

    def _heartbeat(self, now: float, state: int) -> None:
        if now >= self._next_hb:
            self.host.heartbeat(state)
            self._next_hb = now + 1.0 / self.cfg.loop.heartbeat_rate_hz

    def _latch(self, ax: AxisRuntime, reason: str, now: float) -> None:
        if ax.fault is None:
            ax.fault, ax.fault_at_s = reason, now
            ax.enabled = False
            self.faults.append({"axis": ax.name, "reason": reason, "t_s": now})

    # -- one cycle ----------------------------------------------------------------------
    def _plan(self) -> list:
        """Per axis, everything the cycle touches, looked up once (not per cycle)."""
        tr = self.trace
        return [(ax, ax.devices.encoder, ax.devices.gyro, ax.controller, ax.devices.command,
                 tr.signals[ax.name]["reference"], tr.signals[ax.name]["position"],
                 tr.signals[ax.name]["rate"], tr.signals[ax.name]["command"], tr.signals[ax.name]["kp"])
                for ax in self.axes]

    def cycle(self, t_profile: float, dt: float, now: float, lateness_ns: int, rest: bool) -> None:
        pc = time.perf_counter_ns
        t0 = pc()
        plan = self._plan_cache
        stale = self.cfg.loop.stale_after_s
        # read
        reads = []
        for entry in plan:
            ax = entry[0]
            enc, gyro = entry[1].latest, entry[2].latest
            if enc is None or gyro is None:
                self._latch(ax, "no sensor readings", now)
                reads.append((0.0, 0.0))
                continue
            if now - enc[1] > stale:
                self._latch(ax, f"stale encoder: {1e3 * (now - enc[1]):.1f} ms old", now)
            elif now - gyro[1] > stale:
                self._latch(ax, f"stale gyro: {1e3 * (now - gyro[1]):.1f} ms old", now)
            reads.append((enc[0], gyro[0]))
        t1 = pc()
        # update
        profile = self.profile
        outs = []
        for entry, (pos, rate) in zip(plan, reads):
            ax = entry[0]
            ref = profile.reference[ax.name] if rest else profile.at(ax.name, t_profile)
            outs.append((ref, entry[3].update(ref, pos, rate, dt) if ax.enabled else 0.0))
        t2 = pc()
        # write: encode, then send
        frames = [entry[4].encode(entry[0].mode if entry[0].enabled else MODE_OFF, entry[0].enabled, u)
                  for entry, (_, u) in zip(plan, outs)]
        t3 = pc()
        for entry, frame in zip(plan, frames):
            entry[4].transmit(frame)
        self._heartbeat(now, HOST_STATE_STOPPING if rest else HOST_STATE_RUNNING)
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
                entry[9][n] = entry[3].law.kp
            tr.n = n + 1

    # -- whole runs ---------------------------------------------------------------------
    def enable_all(self) -> None:
        positions = {}
        for ax in self.axes:
            enc = ax.devices.encoder.latest
            positions[ax.name] = enc[0] if enc else 0.0
            ax.controller.reset()
            ax.enabled = ax.fault is None
        self.profile.start(positions)

    def disable_all(self) -> None:
        for _ in range(3):  # more than once: a single lost frame must not leave a motor driven
            for ax in self.axes:
                ax.enabled = False
                ax.devices.command.send(MODE_OFF, False, 0.0)

    def run_realtime(self, stop) -> None:
        timer = DeadlineTimer(self.period_s)
        prev = timer.t0_ns
        total = self.cfg.profile.duration_s
        rest_from = None
        while True:
            wake = timer.wait()
            self.missed_cycles += wake.missed
            dt = (wake.woke_ns - prev) / 1e9
            prev = wake.woke_ns
            t = (wake.index) * self.period_s
            if rest_from is None and (t >= total or stop.is_set()):
                rest_from = t
                self._hold_here()
            if rest_from is not None and t - rest_from >= REST_S:
                break
            self.cycle(t, dt, self.clock(), wake.lateness_ns, rest_from is not None)
        self.disable_all()

    def run_lockstep(self, stop) -> None:
        total_cycles = int(round(self.cfg.profile.duration_s / self.period_s))
        rest_cycles = int(round(REST_S / self.period_s))
        timeout = self.cfg.loop.lockstep_timeout_s
        rest = False
        for k in range(total_cycles + rest_cycles):
            if not rest and (k >= total_cycles or stop.is_set()):
                rest = True
                self._hold_here()
                if stop.is_set():
                    break
            if k > 0:
                self.host.sync(k)
            self._await_tick(k & 0xFF, timeout)
            now = self.clock()
            self.cycle(k * self.period_s, self.period_s, now, 0, rest)
        self.disable_all()

    def _await_tick(self, counter: int, timeout: float) -> None:
        deadline = self.clock() + timeout
        for ax in self.axes:
            for link in (ax.devices.encoder, ax.devices.gyro):
                while link.latest is None or link.latest[2] != counter:
                    left = deadline - self.clock()
                    if left <= 0:
                        self._latch(ax, f"lock-step: no {link.codec.name} for tick counter {counter}",
                                    self.clock())
                        return
                    link.event.wait(left)
                    link.event.clear()

    def _hold_here(self) -> None:
        for ax in self.axes:
            enc = ax.devices.encoder.latest
            if enc is not None:
                self.profile.reference[ax.name] = enc[0]

    # -- results ------------------------------------------------------------------------
    def result(self, settling_band: float = 0.02) -> dict:
        tr = self.trace
        n = tr.n
        t = np.frombuffer(tr.t, dtype=float)[:n]
        out = {"axes": {}, "faults": self.faults, "cycles": n, "transport": self.transport.stats.as_dict(),
               "transport_name": self.transport.name,
               "serial_links": {t.name: t.stats.as_dict() for t in self.extra_transports}}
        for ax in self.axes:
            s = {k: np.frombuffer(v, dtype=float)[:n] for k, v in tr.signals[ax.name].items()}
            moves = self.profile.moves[ax.name]
            axis_out = {"fault": ax.fault, "links": {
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
                       "missed_cycles": self.missed_cycles}
        out["compute_us"] = percentiles_us(np.frombuffer(tr.stage_ns["total"], dtype=np.int64)[:n])
        out["stages_us"] = {k: percentiles_us(np.frombuffer(v, dtype=np.int64)[:n])
                            for k, v in tr.stage_ns.items() if k != "total"}
        return out
