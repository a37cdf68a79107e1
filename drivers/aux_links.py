"""Host-side drivers of the turret's devices that belong to no axis: the ship's INS (NMEA
2000, :mod:`drivers.protocol.nmea2000`) and the video tracker (``TRACKER_TRACK``,
:mod:`drivers.protocol.tracker`). Frames in, SI readings with health out, as
:mod:`drivers.devices` does for the axes: each link keeps its latest reading as one named
tuple, replaced whole (an atomic assignment), so the control loop reads it without locks;
malformed frames are counted by reason and dropped.

INS (:class:`InsLink`): three PGNs, routed by PGN whatever the source address and priority
(:class:`~drivers.devices.PgnRoute`): 127257 Attitude, 127251 Rate of Turn (yaw rate) and
our 65440 Attitude Rates (roll and pitch rates). A reading is assembled when an attitude
arrives, with the rates of the same SID received in the ``pair_window_s`` before it, else
None; a rate of that SID arriving within the window after it completes the reading (a new
tuple, the same ``received_s``), so the order in which a device sends a sample's frames does
not matter (the simulator sends the rates first). The window only guards against the SID's
wrap (253 samples: 0.25 s at 1 kHz, so 20 ms is safe for any rate up to 1 kHz; assumption:
a sample's frames leave the INS back to back). SIDs are taken to count +1 a sample (as
:mod:`plantsim.ins` does; NMEA 2000 only says they tie one sample's frames): gaps, repeats
and late attitudes are counted from them as from a frame counter, and a late one is dropped.
An attitude with an angle "not available" (or the sender's error value) is no reading: it
is counted (``not_available``) and dropped. Yaw is given as a true heading in [0, 2π).

Tracker (:class:`TrackerLink`): one frame per camera frame. ``frame`` is the camera frame
count unwrapped from the 12-bit ``FRAME`` (:class:`~drivers.protocol.tracker.FrameUnwrap`):
a repeated or late frame (a count not above the last) is counted and dropped, a jump counted
as a gap. Every accepted report is also queued for the loop, which takes the queue each
cycle (:meth:`TrackerLink.take`); a queue not taken for ``queue_max`` reports drops its
oldest, counted in ``health.overflow``.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

from .devices import LinkHealth, PgnRoute
from .protocol import FrameError, nmea0183, nmea2000
from .protocol.tracker import TRACKER_TRACK_ID, FrameUnwrap, TrackerStatus, decode

TWO_PI = 2.0 * math.pi
PAIR_WINDOW_S = 0.02        # a sample's frames: this close together (module docstring)
TRACKER_QUEUE_MAX = 16      # reports kept for the loop between two take()s (0.5 s at 30 Hz)
_SID_MODULUS = nmea2000.SID_MAX + 1
_new = tuple.__new__        # a named tuple from its fields without argument parsing (devices.py)


class InsReading(NamedTuple):
    """One INS sample as received: the deck's attitude (ZYX, :mod:`turretd.control.frames`)
    and the rates of the same SID, None where they did not arrive (or were "not available")."""

    roll_rad: float                   # starboard down +
    pitch_rad: float                  # bow up +
    yaw_rad: float                    # true heading, clockwise from north, in [0, 2π)
    roll_rate_rad_s: float | None     # dφ/dt (PGN 65440)
    pitch_rate_rad_s: float | None    # dθ/dt (PGN 65440)
    yaw_rate_rad_s: float | None      # dψ/dt (PGN 127251)
    received_s: float                 # the attitude frame's receive time [s] (the transport's clock)
    sid: int | None                   # 0..252, None if the INS sends none


@dataclass
class InsHealth(LinkHealth):
    """:class:`~drivers.devices.LinkHealth` of the INS: ``frames`` counts attitudes accepted,
    ``length_errors`` frames of any of its PGNs too short, the counter fields count SIDs."""

    not_available: int = 0   # attitudes with an angle not available or in error: dropped
    foreign: int = 0         # PGN 65440 frames of another manufacturer: passed over, no error
    rate_frames: int = 0     # rate of turn and attitude rates frames accepted

    def as_dict(self) -> dict:
        return {**super().as_dict(), "not_available": self.not_available, "foreign": self.foreign,
                "rate_frames": self.rate_frames}


class InsLink:
    """The ship's INS. ``latest``: an :class:`InsReading` (None before the first attitude);
    ``health``: :class:`InsHealth`; ``last_source``: the source address of its last frame."""

    def __init__(self, pair_window_s: float = PAIR_WINDOW_S):
        self.pair_window_s = pair_window_s
        self.latest: InsReading | None = None
        self.health = InsHealth()
        self.last_source: int | None = None
        self.event = threading.Event()
        self._last_sid: int | None = None
        self._yaw_rate: tuple = (None, -math.inf, None)    # (sid, received_s, rate)
        self._rp_rates: tuple = (None, -math.inf, None, None)   # (sid, received_s, roll, pitch)

    def routes(self) -> dict:
        return {PgnRoute(nmea2000.PGN_ATTITUDE): self.on_attitude,
                PgnRoute(nmea2000.PGN_RATE_OF_TURN): self.on_rate_of_turn,
                PgnRoute(nmea2000.PGN_ATTITUDE_RATES): self.on_attitude_rates}

    def _decode(self, decoder, data: bytes):
        try:
            return decoder(data)
        except FrameError as err:
            if err.reason == "foreign":
                self.health.foreign += 1
            else:
                self.health.length_errors += 1
            return None

    def on_attitude(self, t: float, frame_id: int, data: bytes) -> None:
        a = self._decode(nmea2000.decode_attitude, data)
        if a is None:
            return
        h = self.health
        if a.roll_rad is None or a.pitch_rad is None or a.yaw_rad is None:
            h.not_available += 1
            return
        sid = a.sid
        if sid is not None:
            last = self._last_sid
            if last is not None:
                gap = (sid - last - 1) % _SID_MODULUS
                if gap == _SID_MODULUS - 1:
                    h.repeats += 1
                elif gap >= _SID_MODULUS // 2:   # behind the newest one: never newer data
                    h.late += 1
                    return
                elif gap:
                    h.counter_gaps += gap
                    h.gap_events += 1
            self._last_sid = sid
        h.frames += 1
        self.last_source = frame_id & 0xFF
        window = self.pair_window_s
        ys, yt, yaw_rate = self._yaw_rate
        rs, rt, roll_rate, pitch_rate = self._rp_rates
        if sid is None or ys != sid or t - yt > window:
            yaw_rate = None
        if sid is None or rs != sid or t - rt > window:
            roll_rate = pitch_rate = None
        yaw = a.yaw_rad % TWO_PI
        self.latest = _new(InsReading, (a.roll_rad, a.pitch_rad, 0.0 if yaw >= TWO_PI else yaw,
                                        roll_rate, pitch_rate, yaw_rate, t, sid))
        self.event.set()

    def _completes(self, t: float, sid: int | None) -> InsReading | None:
        """The latest reading, if a rate of ``sid`` arriving at ``t`` belongs to it."""
        r = self.latest
        if sid is None or r is None or r.sid != sid or not 0.0 <= t - r.received_s <= self.pair_window_s:
            return None
        return r

    def on_rate_of_turn(self, t: float, frame_id: int, data: bytes) -> None:
        r = self._decode(nmea2000.decode_rate_of_turn, data)
        if r is None:
            return
        self.health.rate_frames += 1
        self._yaw_rate = (r.sid, t, r.rate_rad_s)
        done = self._completes(t, r.sid)
        if done is not None and done.yaw_rate_rad_s is None:
            self.latest = done._replace(yaw_rate_rad_s=r.rate_rad_s)

    def on_attitude_rates(self, t: float, frame_id: int, data: bytes) -> None:
        r = self._decode(nmea2000.decode_attitude_rates, data)
        if r is None:
            return
        self.health.rate_frames += 1
        self._rp_rates = (r.sid, t, r.roll_rate_rad_s, r.pitch_rate_rad_s)
        done = self._completes(t, r.sid)
        if done is not None and done.roll_rate_rad_s is None and done.pitch_rate_rad_s is None:
            self.latest = done._replace(roll_rate_rad_s=r.roll_rate_rad_s, pitch_rate_rad_s=r.pitch_rate_rad_s)


class TrackerReading(NamedTuple):
    """One track frame as received (offsets 0 unless ``status`` is OK)."""

    frame: int                # the camera frame count, unwrapped: it does not wrap at 4096
    offset_h_rad: float       # image horizontal, the elevation frame's y (right +)
    offset_v_rad: float       # image vertical, the elevation frame's −z (up +)
    age_s: float              # exposure to transmission: captured at received_s − age_s
    status: TrackerStatus
    received_s: float         # the transport's receive time [s]


@dataclass
class TrackerHealth(LinkHealth):
    """:class:`~drivers.devices.LinkHealth` of the tracker; the counter fields count frame
    numbers (``repeats`` and ``late`` frames are dropped)."""

    overflow: int = 0   # reports dropped from the queue before the loop took them

    def as_dict(self) -> dict:
        return {**super().as_dict(), "overflow": self.overflow}


class TrackerLink:
    """The video tracker. ``latest``: a :class:`TrackerReading` (None before the first
    frame); :meth:`take` the reports since the last take; ``health``: :class:`TrackerHealth`."""

    def __init__(self, queue_max: int = TRACKER_QUEUE_MAX):
        self.latest: TrackerReading | None = None
        self.health = TrackerHealth()
        self.event = threading.Event()
        self._unwrap = FrameUnwrap()
        self._last: int | None = None
        self._queue: deque[TrackerReading] = deque(maxlen=queue_max)

    def routes(self) -> dict:
        return {TRACKER_TRACK_ID: self.on_frame}

    def on_frame(self, t: float, data: bytes) -> None:
        h = self.health
        try:
            f = decode(data)
        except FrameError as err:
            if err.reason == "length":
                h.length_errors += 1
            else:
                h.crc_errors += 1
            return
        count = self._unwrap.unwrap(f.frame)
        last = self._last
        if last is not None:
            if count == last:
                h.repeats += 1
                return
            if count < last:
                h.late += 1
                return
            if count > last + 1:
                h.counter_gaps += count - last - 1
                h.gap_events += 1
        self._last = count
        h.frames += 1
        reading = _new(TrackerReading, (count, f.offset_h_rad, f.offset_v_rad, f.age_s, f.status, t))
        q = self._queue
        if len(q) == q.maxlen:
            h.overflow += 1   # the deque drops its oldest
        q.append(reading)
        self.latest = reading
        self.event.set()

    def take(self) -> list[TrackerReading]:
        """Every report received since the last call, oldest first (at most ``queue_max``),
        and the queue emptied. From one thread (the loop's); safe beside the reader thread."""
        q = self._queue
        out = []
        while q:
            out.append(q.popleft())
        return out


class TurretDevices:
    """The turret's devices of no axis as the host sees them: ``ins`` (:class:`InsLink`) and
    ``tracker`` (:class:`TrackerLink`), each None if not wanted; :meth:`routes` for the
    daemon's :class:`~drivers.devices.FrameRouter`."""

    def __init__(self, ins: bool = True, tracker: bool = True, tracker_queue_max: int = TRACKER_QUEUE_MAX,
                 pair_window_s: float = PAIR_WINDOW_S):
        self.ins = InsLink(pair_window_s) if ins else None
        self.tracker = TrackerLink(tracker_queue_max) if tracker else None

    def routes(self) -> dict:
        r = {}
        for link in (self.ins, self.tracker):
            if link is not None:
                r.update(link.routes())
        return r


@dataclass
class Nmea0183Health(LinkHealth):
    """:class:`~drivers.devices.LinkHealth` of an NMEA 0183 INS line: ``frames`` counts the
    ``$PASHR`` samples accepted, ``crc_errors`` sentences with a missing or wrong checksum,
    ``length_errors`` lines longer than a sentence can be; the sentences carry no counter, so
    their time stamps count: ``repeats`` samples with the last one's, ``late`` older ones
    (dropped), ``counter_gaps`` / ``gap_events`` samples missing between two received, at
    the smallest interval seen."""

    syntax: int = 0      # lines that are no NMEA sentence
    unknown: int = 0     # sentences of other kinds: passed over
    range: int = 0       # angles empty or outside their range
    not_true: int = 0    # headings not referenced to true north
    imu_failed: int = 0  # samples whose IMU status says not satisfactory: dropped
    headings: int = 0    # $HEHDT sentences (counted; $PASHR carries the heading used)

    def as_dict(self) -> dict:
        return {**super().as_dict(), "syntax": self.syntax, "unknown": self.unknown, "range": self.range,
                "not_true": self.not_true, "imu_failed": self.imu_failed, "headings": self.headings}


CLOCK_STEP_S = 1.0       # an NMEA 0183 time stamp this far from the last one: the INS's clock stepped
LINES_PER_FEED = 8       # lines parsed per read (per control cycle): 8 kHz of sentences at 1 kHz
BACKLOG_MAX = 8192       # bytes waiting for a line end at most


class Nmea0183InsLink:
    """The ship's INS as NMEA 0183 sentences on a serial line (:mod:`drivers.protocol.nmea0183`):
    bytes in (:meth:`feed`, from :class:`~drivers.transports.nmea_line.NmeaLine`), one
    :class:`InsReading` per ``$PASHR`` out (``latest``, replaced whole), its rates None (the
    sentence carries none: the LOS estimate then takes the deck rates from the attitudes), its
    ``received_s`` the time the line's end was read, ``sid`` None. Malformed lines are counted
    by reason and dropped; a line without an end within :data:`~drivers.protocol.nmea0183.MAX_LINE`
    characters is cut and counted."""

    def __init__(self):
        nmea0183.load()   # pynmea2 imported here, not on the first line in the control loop
        self.latest: InsReading | None = None
        self.health = Nmea0183Health()
        self.event = threading.Event()
        self._buf = bytearray()
        self._last_time: float | None = None
        self._step: float | None = None     # the smallest interval between time stamps seen: the INS's

    def feed(self, data: bytes, received_s: float) -> None:
        """The bytes read; at most :data:`LINES_PER_FEED` lines parsed a call (the loop's
        thread parses them), the rest wait for the next; a backlog beyond
        :data:`BACKLOG_MAX` bytes (a flood) is dropped and counted."""
        buf = self._buf
        buf += data
        if len(buf) > BACKLOG_MAX:
            self.health.length_errors += 1
            del buf[:]
            return
        for _ in range(LINES_PER_FEED):
            end = buf.find(b"\n")
            if end < 0:
                if len(buf) > nmea0183.MAX_LINE:
                    self.health.length_errors += 1
                    del buf[:]
                return
            line = bytes(buf[:end])
            del buf[:end + 1]
            if len(line) > nmea0183.MAX_LINE + 1:
                self.health.length_errors += 1
                continue
            if line.strip():
                self.on_line(line, received_s)

    def on_line(self, line: bytes, received_s: float) -> None:
        h = self.health
        try:
            s = nmea0183.parse(line)
        except nmea0183.SentenceError as err:
            if err.reason == "checksum":
                h.crc_errors += 1
            elif err.reason == "syntax":
                h.syntax += 1
            elif err.reason == "unknown":
                h.unknown += 1
            elif err.reason == "not_true":
                h.not_true += 1
            else:
                h.range += 1
            return
        if isinstance(s, nmea0183.Heading):
            h.headings += 1
            return
        if not s.imu_ok:
            h.imu_failed += 1
            return
        t, last = s.time_of_day_s, self._last_time
        if t is not None and last is not None:
            dt = t - last
            if dt < -43200.0:       # past midnight UTC
                dt += 86400.0
            if dt == 0.0:
                h.repeats += 1
                return
            if -CLOCK_STEP_S < dt < 0.0:   # older than the last one: out of order
                h.late += 1
                return
            step = self._step
            if abs(dt) >= CLOCK_STEP_S:   # the INS's clock stepped (a reboot, a GPS fix): start again
                h.gap_events += 1
                self._step = None
            else:
                if step is not None and dt > 1.5 * step:   # the time stamps are the only counter
                    h.counter_gaps += max(1, round(dt / step) - 1)
                    h.gap_events += 1
                self._step = dt if step is None or dt < step else step
        self._last_time = t
        h.frames += 1
        self.latest = _new(InsReading, (s.roll_rad, s.pitch_rad, s.yaw_rad, None, None, None, received_s, None))
        self.event.set()
