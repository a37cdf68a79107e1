"""Fault injection in the simulated devices, from a script (``[[sim.faults]]``) or at run time.

Each injection (:class:`turretd.config.schema.InjectionConfig`) is active from ``at_s`` (time
since the simulator first heard the host's heartbeat) for ``duration_s`` (0: to the end) and targets one device of one axis
(``axis``/``device``; None: all). The kinds:

========================  =================================================================
frame faults              ``drop`` (each frame with ``probability``), ``burst`` (the next
                          ``frames`` frames), ``silence`` (every frame), ``delay`` (each
                          frame ``delay_s`` late), ``corrupt_crc`` (a flipped CRC bit),
                          ``corrupt_length`` (7 bytes), ``corrupt_counter`` (valid frames
                          whose counter skips one each frame); CRC and length faults of a
                          ``driver`` also corrupt the commands it receives
value faults              ``stuck`` (the sensor repeats its reading in fresh frames),
                          ``encoder_jump`` (+``magnitude`` rad), ``gyro_bias`` (+``magnitude``
                          rad/s)
driver faults             ``driver_overcurrent``/``driver_overtemp``/``driver_bus_voltage``:
                          the driver sees ``magnitude`` A, °C or V and trips if it is past its
                          own level (:class:`SimConfig`)
device faults             ``death``: silent for good; a dead driver's bridge is off.
                          ``freeze``: the device's firmware hangs: silent, and a frozen
                          driver hears no commands (its hardware watchdog still trips)
bus faults                ``bus_off``: no frame passes either way; the host's controller
                          reports an error frame with CAN_ERR_BUSOFF, then CAN_ERR_RESTARTED
                          when it ends
========================  =================================================================

Pure bookkeeping: the simulator asks, per frame and per value, what the active faults make
of it. Runtime injections arrive from another thread (:meth:`FaultInjector.add`).
"""

from __future__ import annotations

import random
import threading

import msgspec

from drivers.protocol.crc import crc8_continue, crc8_state
from turretd.config.schema import InjectionConfig



class _Active:
    __slots__ = ("cfg", "end", "left", "counter_skip", "stuck_value", "started", "ended")

    def __init__(self, cfg: InjectionConfig):
        self.cfg = cfg
        self.end = cfg.at_s + cfg.duration_s if cfg.duration_s > 0 else float("inf")
        self.left = cfg.frames
        self.counter_skip = 0
        self.stuck_value: dict = {}
        self.started = self.ended = False


class FaultInjector:
    def __init__(self, axis_names: list[str], injections=(), seed: int = 1):
        self.names = list(axis_names)
        self._all: list[_Active] = []
        self._lock = threading.Lock()
        self._rng = random.Random(seed)
        self._delayed: list[tuple[float, object, int, bytes]] = []
        self.now = 0.0
        self.active: list[_Active] = []
        self.log: list[dict] = []   # start and end of every injection, in simulator time
        for inj in injections:
            self.add(inj)

    def add(self, inj: InjectionConfig | dict) -> InjectionConfig:
        """Schedule an injection (``at_s`` in simulator time; a past one starts now)."""
        if isinstance(inj, dict):
            inj = msgspec.convert(inj, InjectionConfig)
        if inj.axis is not None and inj.axis not in self.names:
            raise ValueError(f"injection axis {inj.axis!r}: axes are {', '.join(self.names)}")
        with self._lock:
            self._all = [*self._all, _Active(inj)]
        return inj

    # -- time ---------------------------------------------------------------------------
    def advance(self, now: float) -> list[tuple[str, _Active]]:
        """Set simulator time; returns the injections that started or ended now."""
        self.now = now
        changes = []
        active = []
        for a in self._all:
            if not a.started and now >= a.cfg.at_s:
                a.started = True
                changes.append(("start", a))
                self.log.append({"event": "start", "t_s": now, **msgspec.to_builtins(a.cfg)})
            if a.started and not a.ended and now >= a.end:
                a.ended = True
                changes.append(("end", a))
                self.log.append({"event": "end", "t_s": now, "kind": a.cfg.kind, "axis": a.cfg.axis})
            if a.started and not a.ended:
                active.append(a)
        self.active = active
        return changes

    def _hits(self, k: int | None, device: str | None):
        name = self.names[k] if k is not None else None
        for a in self.active:
            c = a.cfg
            if (c.axis is None or name is None or c.axis == name) and (c.device is None or device is None
                                                                       or c.device == device):
                yield a

    # -- frames -------------------------------------------------------------------------
    def outgoing(self, k: int | None, device: str | None, send, frame_id: int, data: bytes) -> None:
        """Send a device's frame through the active faults (``send(frame_id, data)``)."""
        if not self.active:
            send(frame_id, data)
            return
        for a in self._hits(k, device):
            kind = a.cfg.kind
            if kind in ("silence", "death", "freeze", "bus_off"):
                return
            if kind == "drop" and self._rng.random() < a.cfg.probability:
                return
            if kind == "burst" and a.left > 0:
                a.left -= 1
                return
            if kind == "corrupt_crc":
                data = data[:7] + bytes((data[7] ^ 0x01,))
            elif kind == "corrupt_length":
                data = data[:7]
            elif kind == "corrupt_counter":
                a.counter_skip += 1
                body = data[:6] + bytes(((data[6] + a.counter_skip) & 0xFF,))
                data = body + bytes((crc8_continue(crc8_state(frame_id.to_bytes(2, "little")), body),))
            elif kind == "delay":
                self._delayed.append((self.now + a.cfg.delay_s, send, frame_id, data))
                return
        send(frame_id, data)

    def release_delayed(self) -> None:
        """Send the delayed frames that are due."""
        if not self._delayed:
            return
        due = [d for d in self._delayed if d[0] <= self.now + 1e-12]
        if due:
            self._delayed = [d for d in self._delayed if d[0] > self.now + 1e-12]
            for _, send, frame_id, data in due:
                send(frame_id, data)

    def incoming(self, k: int, data: bytes) -> bytes:
        """A command frame to driver ``k`` as it arrives under the active corruption faults."""
        for a in self._hits(k, "driver"):
            if a.cfg.kind == "corrupt_crc":
                data = data[:7] + bytes((data[7] ^ 0x01,))
            elif a.cfg.kind == "corrupt_length":
                data = data[:7]
        return data

    def hears_commands(self, k: int) -> bool:
        return not any(a.cfg.kind in ("death", "freeze", "bus_off") for a in self._hits(k, "driver"))

    def hears_host(self) -> bool:
        return not any(a.cfg.kind == "bus_off" for a in self.active)

    # -- values -------------------------------------------------------------------------
    def sensor(self, k: int, device: str, value: float) -> float:
        for a in self._hits(k, device):
            kind = a.cfg.kind
            if kind == "stuck":
                value = a.stuck_value.setdefault((k, device), value)
            elif kind == "encoder_jump" and device == "encoder":
                value += a.cfg.magnitude
            elif kind == "gyro_bias" and device == "gyro":
                value += a.cfg.magnitude
        return value

    def driver(self, k: int, current: float, voltage: float, temperature: float) -> tuple[float, float, float, bool]:
        """(current, bus voltage, temperature, dead) the driver sees under the active faults."""
        dead = False
        for a in self._hits(k, "driver"):
            kind = a.cfg.kind
            if kind == "driver_overcurrent":
                current = a.cfg.magnitude
            elif kind == "driver_overtemp":
                temperature = a.cfg.magnitude
            elif kind == "driver_bus_voltage":
                voltage = a.cfg.magnitude
            elif kind == "death":
                dead = True
        return current, voltage, temperature, dead
