"""NMEA 0183 over a serial line, the ship's attitude sensor's sentences: a pure codec (text
lines in, SI out; SI in, lines out for the simulator). Parsing is pynmea2's.

Sentences (the conventions integrators meet on a motion reference unit's serial output):

* ``$PASHR`` (Ashtech / Applanix / Hemisphere proprietary "roll, pitch, heave, true heading",
  pynmea2's ``ASHRATT``): ``$PASHR,hhmmss.sss,HHH.HH,T,RRR.RR,PPP.PP,heave,rr.rrr,pp.ppp,hh.hhh,
  aiding,imu*hh``: UTC time, true heading [deg], ``T``, roll [deg], pitch [deg], heave [m], the
  roll, pitch and heading accuracies (1σ) [deg], the aiding status and the IMU status (1:
  satisfactory). Roll "positive port side up" (starboard down) and pitch "positive bow up"
  (Applanix POS MV V5 ICD; the same as TSS1 and Kongsberg Seapath's): the deck's ZYX roll φ
  and pitch θ of :mod:`turretd.control.frames`, as NMEA 2000's are.
* ``$HEHDT`` (talker HE, north-seeking gyro; pynmea2's ``HDT``): ``$HEHDT,HHH.HH,T*hh``, the
  true heading alone.

The angles go out with :data:`DECIMALS` decimals of a degree (0.001° = 17 µrad; the grade's
``resolution_rad`` quantises below that); heading in [0, 360). The sentences carry no
sample counter (no SID, unlike NMEA 2000): a repeated time stamp is a repeated sample. The
daemon dates a sample by its receipt less ``ins.latency_s``, as it does the CAN frames.

Errors: a line that is not an NMEA sentence, or whose checksum is missing or wrong, or that
is of a kind this codec does not take, raises :class:`SentenceError` with a ``reason``
(``checksum``, ``syntax``, ``unknown``, ``range``, ``not_true``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

DECIMALS = 3
MAX_LINE = 82 + 40    # NMEA 0183 says 82 characters; PASHR with three decimals fits in this
_DEG = math.pi / 180.0


class SentenceError(ValueError):
    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


class Attitude(NamedTuple):
    """One ``$PASHR`` sample in SI: ZYX roll, pitch, true heading in [0, 2π); its UTC time of
    day [s] (None if empty), heave [m] (None if empty), IMU status ok."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    time_of_day_s: float | None
    heave_m: float | None
    imu_ok: bool


class Heading(NamedTuple):
    """One ``$HEHDT``: the true heading in [0, 2π)."""

    yaw_rad: float


def checksum(body: str) -> int:
    c = 0
    for ch in body.encode("ascii"):
        c ^= ch
    return c


def _sentence(body: str) -> bytes:
    return f"${body}*{checksum(body):02X}\r\n".encode("ascii")


def _time(t_s: float) -> str:
    t = t_s % 86400.0
    h, rem = divmod(t, 3600.0)
    m, s = divmod(rem, 60.0)
    return f"{int(h):02d}{int(m):02d}{s:06.3f}"


def pashr(time_of_day_s: float, roll_rad: float, pitch_rad: float, yaw_rad: float, heave_m: float = 0.0,
          roll_pitch_sigma_rad: float = 0.0, heading_sigma_rad: float = 0.0, imu_ok: bool = True) -> bytes:
    """The ``$PASHR`` line of a sample (simulator side)."""
    d = DECIMALS
    heading = math.degrees(yaw_rad) % 360.0
    if round(heading, d) >= 360.0:
        heading = 0.0
    body = (f"PASHR,{_time(time_of_day_s)},{heading:.{d}f},T,{math.degrees(roll_rad):.{d}f},"
            f"{math.degrees(pitch_rad):.{d}f},{heave_m:.2f},{math.degrees(roll_pitch_sigma_rad):.3f},"
            f"{math.degrees(roll_pitch_sigma_rad):.3f},{math.degrees(heading_sigma_rad):.3f},1,{1 if imu_ok else 0}")
    return _sentence(body)


def hehdt(yaw_rad: float) -> bytes:
    heading = math.degrees(yaw_rad) % 360.0
    if round(heading, DECIMALS) >= 360.0:
        heading = 0.0
    return _sentence(f"HEHDT,{heading:.{DECIMALS}f},T")


def _angle(value, name: str, lo: float, hi: float) -> float:
    if value is None:
        raise SentenceError("range", f"{name} is empty")
    v = float(value)
    if not (math.isfinite(v) and lo <= v <= hi):
        raise SentenceError("range", f"{name} {v!r} outside [{lo:g}, {hi:g}] degrees")
    return v * _DEG


def load() -> None:
    """Import pynmea2 now (a link does at its construction, not in the control loop)."""
    import pynmea2  # noqa: F401


def parse(line: bytes | str) -> Attitude | Heading:
    """One sentence (with or without its CR LF) in SI; :class:`SentenceError` otherwise."""
    import pynmea2
    if isinstance(line, (bytes, bytearray)):
        try:
            line = bytes(line).decode("ascii")
        except UnicodeDecodeError:
            raise SentenceError("syntax", "not ASCII") from None
    line = line.strip()
    if len(line) > MAX_LINE:
        raise SentenceError("syntax", f"{len(line)} characters (at most {MAX_LINE})")
    try:
        msg = pynmea2.parse(line, check=True)
    except pynmea2.ChecksumError as err:
        raise SentenceError("checksum", str(err.args[0]) if err.args else "bad checksum") from None
    except (pynmea2.ParseError, ValueError, TypeError, AttributeError, IndexError) as err:
        raise SentenceError("syntax", str(err)[:80]) from None
    kind = type(msg).__name__
    try:
        if kind == "ASHRATT":
            if (msg.is_true_heading or "").upper() != "T":
                raise SentenceError("not_true", f"heading reference {msg.is_true_heading!r}, not T (true)")
            yaw = _angle(msg.true_heading, "heading", 0.0, 360.0) % (2 * math.pi)
            t = msg.timestamp
            tod = None if t is None else t.hour * 3600 + t.minute * 60 + t.second + t.microsecond * 1e-6
            return Attitude(_angle(msg.roll, "roll", -180.0, 180.0), _angle(msg.pitch, "pitch", -90.0, 90.0), yaw,
                            tod, None if msg.heave is None else float(msg.heave), str(msg.imu_status) != "0")
        if kind == "HDT":
            if (msg.hdg_true or "").upper() != "T":
                raise SentenceError("not_true", f"heading reference {msg.hdg_true!r}, not T (true)")
            return Heading(_angle(msg.heading, "heading", 0.0, 360.0) % (2 * math.pi))
    except SentenceError:
        raise
    except Exception as err:   # a field pynmea2 left as text (a leap second's 235960): no sentence of ours
        raise SentenceError("syntax", f"{type(err).__name__}: {str(err)[:60]}") from None
    raise SentenceError("unknown", f"sentence {kind} ({line[:12]!r}) is not taken")
