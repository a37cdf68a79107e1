"""Host-side device drivers: frames in, timestamped SI measurements with health out;
commands in SI units, frames out.

Frames arrive on the transport's reader thread; each driver keeps its latest value as
one named tuple (:class:`SensorReading`, :class:`DriverFeedback`), replaced whole (an
atomic assignment), so the control loop reads it without locks or blocking. Malformed
frames are counted by reason and dropped.

The devices of no axis, the ship's INS (NMEA 2000) and the video tracker, are in
:mod:`drivers.aux_links` (``InsLink``, ``TrackerLink``, ``TurretDevices``; importable from
here too); :class:`FrameRouter` routes the INS's extended frames by PGN (:class:`PgnRoute`).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import NamedTuple

from .protocol import DriveMode, DriverFault, FrameError, catalogue
from .transports.base import Transport


class SensorReading(NamedTuple):
    """One encoder (``ENC_POS_a``) or gyro (``GYRO_RATE_a``) frame as received."""

    value: float        # POSITION [rad] (encoder) or RATE [rad/s] (gyro)
    received_s: float   # the transport's receive time [s] (its clock)
    counter: int        # the frame's COUNTER (0-255): in lock-step, the device tick mod 256
    status: int         # STATUS (0: ok)


class DriverFeedback(NamedTuple):
    """One driver feedback frame (``DRV_FB_a``) as received."""

    current_a: float       # CURRENT: motor current [A]
    bus_voltage_v: float   # BUS_VOLTAGE: the bridge's supply [V]
    temperature_c: float   # TEMPERATURE [°C]
    faults: DriverFault    # FAULTS: the driver's own trips (0: none)
    received_s: float      # the transport's receive time [s]


@dataclass
class LinkHealth:
    """Reception counters of one device stream."""

    frames: int = 0
    crc_errors: int = 0
    length_errors: int = 0
    counter_gaps: int = 0   # frames missing between two received ones
    gap_events: int = 0     # gaps, however many frames each: a burst lost in one stall is one
    repeats: int = 0        # frames received twice (same counter)
    late: int = 0           # frames older than one already received (out of order): dropped
    implausible: int = 0    # well-formed readings the loop rejected: a jump the axis cannot make

    @property
    def errors(self) -> int:
        return self.crc_errors + self.length_errors

    def as_dict(self) -> dict:
        return {"frames": self.frames, "crc_errors": self.crc_errors,
                "length_errors": self.length_errors, "counter_gaps": self.counter_gaps,
                "gap_events": self.gap_events, "repeats": self.repeats, "late": self.late,
                "implausible": self.implausible}


class _Receiver:
    __slots__ = ("codec", "health", "_last_counter", "latest", "event")

    def __init__(self, codec):
        self.codec = codec
        self.health = LinkHealth()
        self._last_counter: int | None = None
        self.latest = None
        self.event = threading.Event()

    def _accept(self, data: bytes):
        try:
            values, counter = self.codec.unpack(data)
        except FrameError as err:
            if err.reason == "length":
                self.health.length_errors += 1
            else:
                self.health.crc_errors += 1
            return None, 0
        last = self._last_counter
        if last is not None:
            gap = (counter - last - 1) & 0xFF
            if gap == 0xFF:
                self.health.repeats += 1
            elif gap >= 0x80:  # behind the newest one: a late frame, never newer data
                self.health.late += 1
                return None, 0
            elif gap:
                self.health.counter_gaps += gap
                self.health.gap_events += 1
        self._last_counter = counter
        self.health.frames += 1
        return values, counter


class SensorLink(_Receiver):
    """An encoder (rad) or gyro (rad/s) stream. ``latest``: a :class:`SensorReading` (None
    before the first frame)."""

    __slots__ = ()
    latest: SensorReading | None

    def on_frame(self, t: float, data: bytes) -> None:
        values, counter = self._accept(data)
        if values is None:
            return
        self.latest = _new(SensorReading, (values[0], t, counter, int(values[1])))
        self.event.set()


class DriverFeedbackLink(_Receiver):
    """Driver feedback. ``latest``: a :class:`DriverFeedback` (None before the first frame)."""

    __slots__ = ()
    latest: DriverFeedback | None

    def on_frame(self, t: float, data: bytes) -> None:
        values, _ = self._accept(data)
        if values is None:
            return
        self.latest = _new(DriverFeedback, (values[0], values[1], values[2], DriverFault(int(values[3])), t))


# A named tuple from its fields, without the argument parsing of ``cls(...)`` (~0.3 µs a frame
# more than the plain tuple, against ~0.7 µs for the positional call).
_new = tuple.__new__


class DriverCommandLink:
    """Commands to one axis's motor driver. ``send(mode, enable, setpoint)`` never raises:
    a setpoint the frame cannot carry is refused (counted in ``refused``)."""

    __slots__ = ("transport", "codec", "frame_id", "_counter", "refused")

    def __init__(self, transport: Transport, axis: int):
        self.transport = transport
        self.codec = catalogue().for_axis("DRV_CMD", axis)
        self.frame_id = self.codec.frame_id
        self._counter = 0
        self.refused = 0

    def encode(self, mode: DriveMode, enable: bool, setpoint: float) -> bytes | None:
        """The next command frame, or None (counted) if the setpoint does not fit."""
        try:
            data = self.codec.pack((mode, 1 if enable else 0, setpoint), self._counter)
        except FrameError:
            self.refused += 1
            return None
        self._counter = (self._counter + 1) & 0xFF
        return data

    def transmit(self, data: bytes | None) -> bool:
        return data is not None and self.transport.send(self.frame_id, data)

    def send(self, mode: DriveMode, enable: bool, setpoint: float) -> bool:
        return self.transmit(self.encode(mode, enable, setpoint))


class HostLink:
    """The host's own frames: heartbeat and lock-step SYNC."""

    def __init__(self, transport: Transport):
        cat = catalogue()
        self.transport = transport
        self._hb, self._sync = cat["HOST_HEARTBEAT"], cat["SYNC"]
        self._hb_counter = self._sync_counter = 0

    def heartbeat(self, state: int) -> bool:
        data = self._hb.pack((state,), self._hb_counter)
        self._hb_counter = (self._hb_counter + 1) & 0xFF
        return self.transport.send(self._hb.frame_id, data)

    def sync(self, tick: int) -> bool:
        data = self._sync.pack((tick & 0xFFFFFFFF,), self._sync_counter)
        self._sync_counter = (self._sync_counter + 1) & 0xFF
        return self.transport.send(self._sync.frame_id, data)


class AxisDevices:
    """The three devices of one axis as the host sees them."""

    def __init__(self, transport: Transport, axis: int):
        cat = catalogue()
        self.axis = axis
        self.encoder = SensorLink(cat.for_axis("ENC_POS", axis))
        self.gyro = SensorLink(cat.for_axis("GYRO_RATE", axis))
        self.feedback = DriverFeedbackLink(cat.for_axis("DRV_FB", axis))
        self.command = DriverCommandLink(transport, axis)
        self.heartbeats = {kind: _Receiver(cat.for_axis(f"{kind}_HEARTBEAT", axis))
                           for kind in ("DRV", "ENC", "GYRO")}

    def routes(self) -> dict:
        r = {self.encoder.codec.frame_id: self.encoder.on_frame,
             self.gyro.codec.frame_id: self.gyro.on_frame,
             self.feedback.codec.frame_id: self.feedback.on_frame}
        for rec in self.heartbeats.values():
            r[rec.codec.frame_id] = lambda t, d, rec=rec: rec._accept(d)
        return r


class PgnRoute(NamedTuple):
    """A key of a ``routes()`` dict: every extended (29-bit) frame of this NMEA 2000 PGN,
    whatever its priority and source (and, for a PDU1 PGN, destination). Its handler takes
    ``(t, frame_id, data)``: the ID carries the source address."""

    pgn: int


class FrameRouter:
    """Dispatches received frames by ID, or an extended frame with no route of its own by its
    NMEA 2000 PGN (:class:`PgnRoute` keys); frames with neither are counted in ``unknown``.

    An ID route's handler takes ``(t, data)``, a PGN route's ``(t, frame_id, data)``. A
    standard frame costs one dict lookup, as before; an extended one a second, by PGN."""

    def __init__(self):
        self.routes: dict = {}
        self.pgn_routes: dict = {}
        self.unknown = 0

    def add(self, routes: dict) -> None:
        for key, handler in routes.items():
            if isinstance(key, PgnRoute):
                self.pgn_routes[key.pgn] = handler
            else:
                self.routes[key] = handler

    def __call__(self, t: float, frame_id: int, data: bytes) -> None:
        handler = self.routes.get(frame_id)
        if handler is not None:
            handler(t, data)
            return
        if frame_id > 0x7FF and self.pgn_routes:
            # the PGN of a 29-bit ID (nmea2000.pgn_of, inline): PDU1 (PF < 240) without its
            # destination byte, PDU2 with its PS byte
            pgn = (frame_id >> 8) & (0x3FFFF if (frame_id >> 16) & 0xFF >= 240 else 0x3FF00)
            handler = self.pgn_routes.get(pgn)
            if handler is not None:
                handler(t, frame_id, data)
                return
        self.unknown += 1


_AUX = ("InsLink", "InsReading", "InsHealth", "Nmea0183InsLink", "TrackerLink", "TrackerReading", "TrackerHealth", "TurretDevices")


def __getattr__(name: str):
    """The INS's and the tracker's links, from :mod:`drivers.aux_links` (imported on first use:
    it imports this module)."""
    if name in _AUX:
        from . import aux_links
        return getattr(aux_links, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
