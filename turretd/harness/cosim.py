"""The daemon and the simulated devices on an in-memory bus, advanced together tick by tick
in simulated time: the real :class:`~turretd.daemon.loop.Daemon` (drivers, watchdogs,
commands) against the real :class:`~plantsim.devices.SimulatedTurret` (frames, fault
injection), deterministic and faster than real time. The fault campaign and the tests use it."""

from __future__ import annotations

from drivers.transports.memory import memory_pair
from plantsim.devices import SimulatedTurret
from turretd.config.schema import HilConfig
from turretd.daemon.loop import Daemon


class MemoryLine:
    """A serial line of text in memory (the INS's NMEA 0183 line, ``device_links.ins``): the
    simulator's end ``send(frame_id, data)`` (the id ignored, as a raw serial endpoint does),
    the daemon's end ``drain(link, now)`` as :class:`~drivers.transports.nmea_line.NmeaLine`'s."""

    name = "nmea0183:memory"
    lost = None

    def __init__(self):
        self._buf = bytearray()
        self.sent = 0

    def send(self, frame_id: int, data: bytes) -> bool:
        self._buf += data
        self.sent += 1
        return True

    def drain(self, link, now: float) -> None:
        if self._buf:
            data, self._buf = bytes(self._buf), bytearray()
            link.feed(data, now)


class CoSim:
    def __init__(self, cfg: HilConfig, port=None, trace_s: float = 1.0):
        """Devices up, heard and armed by the daemon (a few ticks); every axis idle. An INS on
        an NMEA 0183 line (``device_links.ins``) talks over a :class:`MemoryLine`."""
        self.cfg = cfg
        self.period = cfg.turret.period_s
        self.k = 0
        self.t = 0.0
        self._sim_end, self._host_end = memory_pair()
        self.ins_line = MemoryLine() if "ins" in cfg.device_links else None
        links = {(None, "ins"): self.ins_line} if self.ins_line is not None else None
        self.sim = SimulatedTurret(cfg.turret, cfg.sim, self._sim_end, lockstep=True, clock=self.clock, links=links)
        self._sim_end.start(self.sim.on_frame)
        self.daemon = Daemon(cfg, self._host_end, clock=self.clock, port=port, trace_s=trace_s,
                             ins_line=self.ins_line)
        self.daemon.start()
        self.sim.tick(0, 0.0)
        self._host_end.pump(0.0)
        self.daemon.wait_for_devices(1.0, lockstep=False)
        self._sim_end.pump(0.0)
        for _ in range(int(round(cfg.loop.startup_timeout_s / self.period))):   # the loop arms every stream
            if self.daemon.armed:
                break
            self.step()
        if not self.daemon.armed:
            raise RuntimeError(self.daemon.startup_error or "the daemon did not arm its streams")

    def clock(self) -> float:
        return self.t

    def step(self, cycle: bool = True, missed: int = 0, command=None, before_command=None):
        """One device tick, then the daemon's cycle (unless ``cycle`` is False: a dead or
        frozen daemon), after ``missed`` cycles it did not run; then ``command``, applied at
        the cycle boundary as the loop applies its API's. Returns the command's reply."""
        self.k += 1
        t = self.t = self.k * self.period
        self.sim.tick(self.k, t)
        self._host_end.pump(t)
        reply = None
        if cycle:
            dt = (missed + 1) * self.period
            self.daemon.note_missed(missed, dt, t)
            self.daemon.cycle(t, dt, t, int(missed * self.period * 1e9))
            self.daemon.after_cycle(t)
            if before_command is not None:   # a look at the daemon between its cycle and the command
                before_command()
            if command is not None:
                reply = self.daemon.handle(command)
        self._sim_end.pump(t)
        return reply

    def run(self, seconds: float) -> None:
        for _ in range(int(round(seconds / self.period))):
            self.step()
