"""The simulator as a device set on a real bus: every axis's encoder, gyro and motor
driver, speaking the protocol of :mod:`drivers.protocol` over a transport, exactly as the
hardware does.

Axis ``k`` of the turret (in file order) is bus index ``k``. Each period the simulator
applies the drivers' commands to the physics, advances it, and sends every encoder and
gyro reading; driver feedback and device heartbeats go out at their own rates.

The driver is modelled like a real one:

* it accepts a command frame only with a good CRC; bad ones are counted, and
  ``sim.bad_command_trip`` of them in a row trip it (``DriverFault.BAD_COMMANDS``);
* it trips itself on over-current, over-temperature and a bus voltage out of range
  (``OVERCURRENT``, ``OVERTEMP``, ``BUS_VOLTAGE``), at the levels of :class:`SimConfig`;
* ``DriveMode.OFF``, ``enable = 0``, or a tripped watchdog leave the bridge off: the current
  loop holds 0 A (no torque) and the axis's holding brake, if it has one, engages;
* host-heartbeat watchdog: no host heartbeat or command for ``host_timeout_s`` trips it
  (``HOST_LOST``). A trip stays until the host, heard again, sends a command with
  ``enable = 0`` and its cause is gone; only then can it enable again.

Faults are injected into any device through :class:`plantsim.faults.FaultInjector`.

The devices of no axis, the ship's INS (``sim.ins``) and the video tracker (``sim.target``),
are off unless configured (:mod:`plantsim.aux_devices`); on, they are sampled once per
plant tick with the rest and their frames go out before the tick's sensor frames, with the
driver feedback: in lock-step a host that has a tick's encoder frames has had that tick's
INS and tracker frames too.

Two modes: ``realtime`` (own 1 kHz deadline loop, wall clock) and ``lockstep`` (one period
per SYNC frame: deterministic on a noisy machine). In lock-step, SYNC tick ``k`` makes the
simulator advance once (for ``k > 0``) and send the readings of tick ``k``, whose frames
carry ``k mod 256`` as their counter. With ``stamp_with_clock`` the host's frames count as
heard at the simulator's ``clock``, not at their arrival: in lock-step the runner makes that
clock the simulated time, so the drivers' host watchdog counts simulated time (a host that a
busy machine stalls between SYNCs is not lost).
"""

from __future__ import annotations

import math
import queue
import threading
import time
from dataclasses import dataclass, field

from drivers.protocol import DriveMode, DriverFault, FrameError, catalogue
from drivers.transports.base import CAN_ERR_BUSOFF, CAN_ERR_RESTARTED, Transport
from turretd.config.schema import SimConfig, TurretConfig

from .aux_devices import AuxDevices
from .faults import FaultInjector
from .turret import TurretPlant

# Module globals for the per-tick code: an enum member looked up on its class costs ~150 ns
# in Python 3.11, and an IntFlag's ``|`` ~1 µs, so the fault bits are plain ints here.
_OFF, _VOLTAGE, _CURRENT = DriveMode.OFF, DriveMode.VOLTAGE, DriveMode.CURRENT
_OVERCURRENT, _OVERTEMP, _BUS_VOLTAGE, _HOST_LOST, _BAD_COMMANDS = (
    int(f) for f in (DriverFault.OVERCURRENT, DriverFault.OVERTEMP, DriverFault.BUS_VOLTAGE,
                     DriverFault.HOST_LOST, DriverFault.BAD_COMMANDS))
TICK_DRAIN_FRAMES = 1024  # real time: host frames taken per tick at most (the host sends ~5 a cycle)
RATE_CHECK_TICKS = 200   # real time: ticks in a row on their deadline before the simulator says ready
READY_ANYWAY_TICKS = 10_000   # … or after this many ticks, however unsteady


@dataclass
class SimDriverState:
    mode: int = DriveMode.OFF   # as received: the wire value (a 2-bit field; 3 is no mode)
    enable: bool = False
    setpoint: float = 0.0
    last_command_s: float = -math.inf
    watchdog_tripped: bool = False
    bad_commands: int = 0
    commands: int = 0
    trips: int = 0
    tripped_at_s: float | None = None
    trip_bits: int = 0          # latched self-trips, DriverFault bits (all but HOST_LOST)
    cause_bits: int = 0         # what the driver sees now
    bad_in_row: int = 0
    seen: tuple = (0.0, 0.0, 0.0)   # current, bus voltage, temperature as the driver measures them
    dead: bool = False


@dataclass
class SimStats:
    ticks: int = 0
    syncs: int = 0
    overruns: int = 0
    unknown_frames: int = 0
    bad_heartbeats: int = 0     # host heartbeats ignored: bad CRC or length
    drivers: list[SimDriverState] = field(default_factory=list)


class SimulatedTurret:
    """Plant + devices on ``transport``. ``run(stop_event)`` until the event is set."""

    def __init__(self, turret: TurretConfig, sim: SimConfig, transport: Transport, lockstep: bool,
                 clock=time.monotonic, links: dict | None = None):
        """``links``: ``{(axis_index, "encoder"|"gyro"): sender}`` for devices that are not on
        ``transport`` (a serial line); a sender has ``send(frame_id, data)``."""
        self.turret = turret
        self.sim = sim
        self.transport = transport
        self.lockstep = lockstep
        self.stamp_with_clock = False   # the host's frames heard at clock(), not at their arrival time
        self.drain_in_tick = True       # real time: take the host's frames in the tick thread (run())
        self.clock = clock
        self.plant = TurretPlant(turret)
        self.names = self.plant.names
        n = len(self.names)
        cat = catalogue()
        self._enc = [cat.for_axis("ENC_POS", k) for k in range(n)]
        self._gyro = [cat.for_axis("GYRO_RATE", k) for k in range(n)]
        self._fb = [cat.for_axis("DRV_FB", k) for k in range(n)]
        self._hb = [[cat.for_axis(f"{kind}_HEARTBEAT", k) for kind in ("DRV", "ENC", "GYRO")]
                    for k in range(n)]
        self._cmd_ids = {cat.for_axis("DRV_CMD", k).frame_id: k for k in range(n)}
        self._cmd_codecs = [cat.for_axis("DRV_CMD", k) for k in range(n)]
        self._host_hb_id = cat["HOST_HEARTBEAT"].frame_id
        self._sync = cat["SYNC"]
        self.stats = SimStats(drivers=[SimDriverState() for _ in range(n)])
        self.last_host_s = -math.inf
        self._syncs: queue.Queue[int] = queue.Queue()
        self._lock = threading.Lock()
        self._hb_counter = 0
        self._fb_every = max(1, round(1.0 / (sim.feedback_rate_hz * turret.period_s)))
        self._hb_every = max(1, round(1.0 / (sim.heartbeat_rate_hz * turret.period_s)))
        self._links = links or {}
        self._senders = [(self._links.get((k, "encoder"), transport).send,
                          self._links.get((k, "gyro"), transport).send) for k in range(n)]
        self._readings_tick = -1
        self._readings: list[tuple[bytes, bytes]] = []
        self.voltage_nominal = [turret.axes[name].driver.voltage_limit_v for name in self.names]
        self.continuous = [turret.axes[name].limits.continuous for name in self.names]
        self.faults = FaultInjector(self.names, sim.faults)
        self._ins_line = self._links.get((None, "ins"))   # the INS on an NMEA 0183 line, not on CAN
        self.aux = AuxDevices(turret, sim, self.faults, nmea0183=self._ins_line is not None)
        self._aux_on = self.aux.active   # read every tick: an attribute, not the property
        self._aux_frames: list[tuple[str, int, bytes]] = []
        self.ambient_c = 30.0
        self._host_tick0: int | None = 0 if lockstep else None  # fault time 0: the host first heard
        for d, v in zip(self.stats.drivers, self.voltage_nominal):
            d.seen = (0.0, v, self.ambient_c)

    # -- reception (transport thread) ---------------------------------------------------
    def on_frame(self, t: float, frame_id: int, data: bytes) -> None:
        k = self._cmd_ids.get(frame_id)
        if k is not None:
            if self.faults.hears_commands(k):
                self._on_command(k, self.clock() if self.stamp_with_clock else t,
                                 self.faults.incoming(k, data) if self.faults.active else data)
        elif frame_id == self._host_hb_id:
            if self.faults.hears_host():
                try:  # a real driver's watchdog takes only a heartbeat with a good length and CRC
                    catalogue()["HOST_HEARTBEAT"].unpack(data)
                except FrameError:
                    self.stats.bad_heartbeats += 1
                    return
                self.last_host_s = self.clock() if self.stamp_with_clock else t
                if self._host_tick0 is None:
                    self._host_tick0 = self.plant.tick
        elif frame_id == self._sync.frame_id:
            try:
                (tick,), _ = self._sync.unpack(data)
            except FrameError:
                return
            self._syncs.put(int(tick))
        else:
            self.stats.unknown_frames += 1

    def _on_command(self, k: int, t: float, data: bytes) -> None:
        d = self.stats.drivers[k]
        try:
            (mode, enable, setpoint), _ = self._cmd_codecs[k].unpack(data)
        except FrameError:
            with self._lock:
                d.bad_commands += 1
                d.bad_in_row += 1
                if d.bad_in_row >= self.sim.bad_command_trip:
                    d.trip_bits |= _BAD_COMMANDS
            return
        with self._lock:
            d.commands += 1
            d.bad_in_row = 0
            d.last_command_s = t
            d.mode, d.enable, d.setpoint = int(mode), bool(enable), setpoint
            if not d.enable and t - self.last_host_s < self.sim.host_timeout_s:
                # Re-armed by an explicit disable from a live host, for the causes that are gone.
                d.watchdog_tripped = False
                d.trip_bits &= d.cause_bits

    # -- the device side of one period -------------------------------------------------
    def _outputs(self, now: float) -> tuple[list[DriveMode], list[float], list[bool]]:
        modes, cmds, braked = [], [], []
        timeout = self.sim.host_timeout_s
        sim = self.sim
        v_lo, v_hi = sim.bus_voltage_range_v
        with self._lock:
            for k, d in enumerate(self.stats.drivers):
                cur, volt, temp, d.dead = self.faults.driver(k, self.plant.axes[k].i, self.voltage_nominal[k],
                                                             self.ambient_c)
                d.seen = (cur, volt, temp)
                d.cause_bits = ((_OVERCURRENT if abs(cur) > sim.overcurrent_trip_a else 0)
                                | (_OVERTEMP if temp > sim.temperature_trip_c else 0)
                                | (_BUS_VOLTAGE if not v_lo <= volt <= v_hi else 0))
                d.trip_bits |= d.cause_bits
                host_gone = now - self.last_host_s > timeout or now - d.last_command_s > timeout
                if host_gone and d.enable and d.mode != _OFF and not d.watchdog_tripped:
                    d.watchdog_tripped = True
                    d.trips += 1
                    d.tripped_at_s = now
                on = d.enable and not d.watchdog_tripped and d.mode != _OFF and not d.trip_bits and not d.dead
                braked.append(not on)
                if on and d.mode == _VOLTAGE:
                    modes.append(_VOLTAGE)
                    cmds.append(d.setpoint)
                elif on and d.mode == _CURRENT:
                    modes.append(_CURRENT)
                    cmds.append(d.setpoint)
                else:
                    modes.append(_CURRENT)  # bridge off (or no mode): no current, no torque
                    cmds.append(0.0)
        return modes, cmds, braked

    def driver_output_on(self, k: int) -> bool:
        d = self.stats.drivers[k]
        return d.enable and not d.watchdog_tripped and d.mode != _OFF and not d.trip_bits and not d.dead

    def fault_time(self, tick: int | None = None) -> float | None:
        """The time injections are scheduled in: since the simulator first heard the host
        (in lock-step, tick 0); None before that."""
        if self._host_tick0 is None:
            return None
        return ((self.plant.tick if tick is None else tick) - self._host_tick0) * self.turret.period_s

    def _inject(self, tick: int) -> None:
        t = self.fault_time(tick)
        if t is None:
            return
        for what, a in self.faults.advance(t):
            if a.cfg.kind == "bus_off":
                self.transport.send_error(CAN_ERR_BUSOFF if what == "start" else CAN_ERR_RESTARTED)

    def _send_readings(self, tick: int) -> None:
        send = self.transport.send
        counter = tick & 0xFF
        p = self.plant
        inj = self.faults
        if tick != self._readings_tick:
            # Sample each sensor once per tick: a repeated SYNC resends, it does not resample.
            self._inject(tick)
            self._readings = [(self._enc[k].pack((_clamp(self._encoder_value(k), 214.7), 0), counter),
                               self._gyro[k].pack((_clamp(inj.sensor(k, "gyro", p.read_gyro(k)), 214.7), 0),
                                                  counter))
                              for k in range(len(self.names))]
            if self._aux_on:
                self._aux_frames = self.aux.frames(p.time_s, p)
            self._readings_tick = tick
        out = inj.outgoing
        # Driver feedback of this tick goes out before its sensor frames (heartbeats after): a host
        # that has a tick's encoder frame has had that tick's feedback too (in lock-step the
        # daemon waits for the sensor frames, so what it sees of the feedback is deterministic).
        if tick % self._fb_every == 0:
            for k in range(len(self.names)):
                d = self.stats.drivers[k]
                faults = (_HOST_LOST if d.watchdog_tripped else 0) | d.trip_bits
                cur, volt, temp = d.seen
                fb = self._fb[k]
                out(k, "driver", send, fb.frame_id,
                    fb.pack((_clamp(cur, 32.7), _clamp(volt, 655), _clamp(temp, 127), faults),
                            (tick // self._fb_every) & 0xFF))
        ins_line = self._ins_line
        for device, frame_id, data in self._aux_frames:   # INS, tracker: before the sensor frames
            out(None, device, ins_line.send if device == "ins" and ins_line is not None else send, frame_id, data)
        for k, (enc_frame, gyro_frame) in enumerate(self._readings):
            send_enc, send_gyro = self._senders[k]
            out(k, "encoder", send_enc, self._enc[k].frame_id, enc_frame)
            out(k, "gyro", send_gyro, self._gyro[k].frame_id, gyro_frame)
        if tick % self._hb_every == 0:
            for k in range(len(self.names)):
                for device, codec in zip(("driver", "encoder", "gyro"), self._hb[k]):
                    out(k, device, send, codec.frame_id, codec.pack((1,), self._hb_counter))
            self._hb_counter = (self._hb_counter + 1) & 0xFF
        inj.release_delayed()

    def _encoder_value(self, k: int) -> float:
        v = self.faults.sensor(k, "encoder", self.plant.read_encoder(k))
        # A continuous axis has a one-turn absolute encoder: [-π, π); the host unwraps it.
        return math.remainder(v, 2 * math.pi) if self.continuous[k] else v

    def step(self, now: float) -> None:
        """Advance the physics one period with the drivers' outputs."""
        modes, cmds, braked = self._outputs(now)
        self.plant.step(modes, cmds, braked)
        self.stats.ticks += 1

    # -- loops --------------------------------------------------------------------------
    def run(self, stop: threading.Event, on_running=None) -> None:
        """Play the devices until ``stop``. ``on_running()`` is called once, when every device
        is sending at rate: in real time after ``RATE_CHECK_TICKS`` ticks in a row without a
        missed one (the physics compiled before the first), in lock-step at once."""
        for axis in self.plant.axes:
            axis.warm_up()   # compile the hot loop now, not during the first ticks
        # In real time the tick thread takes the host's frames at the start of each tick (a
        # driver applies a command at the next physics step either way): no reader thread
        # handing each frame over through the GIL (measured: the simulator 90 % -> 75 % of a
        # core with the send thread off alone). Lock-step needs the reader: SYNC drives it.
        self._drain_in_tick = not self.lockstep and self.drain_in_tick
        self.transport.start(self.on_frame, threaded=not self._drain_in_tick)
        if self.lockstep:
            if on_running is not None:
                on_running()
            self._run_lockstep(stop)
        else:
            self._run_realtime(stop, on_running)

    def tick(self, k: int, now: float) -> None:
        """Device tick ``k``: advance the physics one period (for ``k > 0``), then send the
        readings of tick ``k``. Both loops below are this, paced differently; a
        co-simulation calls it directly."""
        if k > 0:
            self.step(now)
        self._send_readings(k)

    def _run_realtime(self, stop: threading.Event, on_running=None) -> None:
        from turretd.timing import DeadlineTimer
        timer = DeadlineTimer(self.turret.period_s)
        self.tick(0, self.clock())
        steady = 0
        while not stop.is_set():
            wake = timer.wait()
            self.stats.overruns += wake.missed
            if self._drain_in_tick:
                self.transport.drain(TICK_DRAIN_FRAMES, now=self.clock())
            self.tick(self.plant.tick + 1, self.clock())
            if on_running is not None:
                steady = 0 if wake.missed else steady + 1
                if steady >= RATE_CHECK_TICKS or self.plant.tick >= READY_ANYWAY_TICKS:
                    on_running()   # (a machine this busy still gets its simulator, late)
                    on_running = None

    def _run_lockstep(self, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                tick = self._syncs.get(timeout=0.05)
            except queue.Empty:
                self._outputs(self.clock())  # keep the watchdog honest while idle
                continue
            self.stats.syncs += 1
            self.tick(tick, self.clock())


def _clamp(x: float, lim: float) -> float:
    return lim if x > lim else (-lim if x < -lim else x)
