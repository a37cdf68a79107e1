"""The command API: typed requests, validated, applied by the loop at a cycle boundary.

Requests arrive as JSON on ``turret/<name>/cmd/<verb>`` (the verb is the last key
segment). They are decoded into the structs below in the telemetry process: wrong or
unknown fields, and numbers outside the static range declared on each field (the
``Meta`` below, which ``msgspec.json.schema(Command)`` shows), are refused with the field's
path. The loop then checks them against the axis's lifecycle, and against the axis's own
limits (:mod:`turretd.daemon.validate`), and applies them. Every reply is
``{"ok": true, …}`` or ``{"ok": false, "reason": "…"}``, with ``"field": "<path>"`` when a
field is to blame. A command outside the limits is refused, never clipped.

Parsing cannot escape: a payload of more than :data:`MAX_PAYLOAD` bytes, nested deeper than
:data:`MAX_DEPTH`, not UTF-8, not JSON or not an object is refused with the reason, and any
error of the decoder becomes a :class:`CommandError` (a ValueError).
"""

from __future__ import annotations

import math
import re
from typing import Annotated, Literal, Union

import msgspec
from msgspec import Meta

# Static ranges, for every axis (the per-axis checks in validate.py are tighter).
POSITION_MAX_RAD = 1000.0      # |position| and |amplitude|: 159 turns, beyond any turret's travel
RATE_MAX_RAD_S = 100.0         # 955 rpm at the load: far beyond any turret's rate limit
ACCEL_MAX_RAD_S2 = 1e4
DURATION_MAX_S = 600.0         # a step test
KP_MAX = 1e4                   # V/rad (paper structure) or (rad/s)/rad (cascade)
KI_MAX = 1.0                   # kI = T/TI per sample: TI at least one sample
KD_MAX_S = 1.0                 # kD = TD [s]


def _num(desc: str, **bounds) -> object:
    return Annotated[float, Meta(description=desc, **bounds)]


Position = _num("angle [rad]; per axis: within its position limits, or on an axis without them "
                "|angle| <= 4π absolute and at most one turn (2π) from the reference relative",
                ge=-POSITION_MAX_RAD, le=POSITION_MAX_RAD)
MoveRate = _num("rate limit of this move [rad/s], in (0, the axis's rate limit]", gt=0, le=RATE_MAX_RAD_S)
JogRate = _num("jog rate [rad/s], |rate| <= the axis's rate limit", ge=-RATE_MAX_RAD_S, le=RATE_MAX_RAD_S)
Accel = _num("acceleration limit [rad/s²], in (0, the axis's accel_max_rad_s2]; never clipped",
             gt=0, le=ACCEL_MAX_RAD_S2)
Amplitude = _num("step size [rad], non-zero; the target within the axis's limits, or on an axis "
                 "without them at most one turn (2π)", ge=-POSITION_MAX_RAD, le=POSITION_MAX_RAD)
Duration = _num("how long the step's response is recorded [s]", gt=0, le=DURATION_MAX_S)
Band = _num("settling band, fraction of the step", gt=0, lt=1)
Kp = _num("proportional gain kP [V/rad (paper) or (rad/s)/rad (cascade)]; per axis: in the "
          "cascade at most half the rate loop's bandwidth 2π·control.rate.bandwidth_hz", gt=0, le=KP_MAX)
Ki = _num("integral gain kI = T/TI, per sample", ge=0, le=KI_MAX)
Kd = _num("derivative time kD = TD [s] (PID only)", ge=0, le=KD_MAX_S)


class _Cmd(msgspec.Struct, forbid_unknown_fields=True, kw_only=True, tag_field="verb"):
    pass


class Status(_Cmd, tag="status"):
    pass


class Config(_Cmd, tag="config"):
    pass


class Enable(_Cmd, tag="enable"):
    axis: str


class Disable(_Cmd, tag="disable"):
    axis: str | None = None  # None: every axis


class Move(_Cmd, tag="move"):
    axis: str
    position_rad: Position
    relative: bool = False
    rate_rad_s: MoveRate | None = None   # at most the axis's limit
    accel_rad_s2: Accel | None = None


class Rate(_Cmd, tag="rate"):
    axis: str
    rate_rad_s: JogRate
    accel_rad_s2: Accel | None = None


class Stop(_Cmd, tag="stop"):
    axis: str | None = None


class Step(_Cmd, tag="step"):
    axis: str
    amplitude_rad: Amplitude
    duration_s: Duration = 5.0
    settling_band: Band = 0.02
    trace: bool = False  # include time, position, reference and command samples in the reply


EXCITE_MAX_S = 120.0
ExciteDuration = _num("length of the excitation [s]", ge=4.0, le=EXCITE_MAX_S)
SweepRate = _num("the slow sine's rate amplitude [rad/s]; with the multisine's, per axis within its rate "
                 "limit", gt=0, le=RATE_MAX_RAD_S)
SweepHz = _num("the slow sine's frequency [Hz]", gt=0, le=5.0)
MultisineRate = _num("the multisine's total rate amplitude [rad/s]", gt=0, le=RATE_MAX_RAD_S)
ExciteCurrent = _num("the resonance search's current multisine, peak [A]; per axis at most half its "
                     "driver's current limit", gt=0, le=100.0)


class Excite(_Cmd, tag="excite"):
    """Drive an enabled, holding axis (cascade) with an identification excitation under its rate
    loop (``turretd identify``; :mod:`turretd.control.excitation`): ``identify``, a slow sine plus
    a multisine of rate about a path from where the axis is to the side with more room, or
    ``resonance``, a steady rate with a periodic current multisine at a quarter of the rate
    loop's gains. Inside the position limits and an envelope about the plan; aborted (the axis
    holding where it is) on any fault, a limit, leaving the envelope, stop, disable or
    e-stop. The reply, after the excitation, carries its record (one sample per cycle)."""
    axis: str
    kind: Literal["identify", "resonance"] = "identify"
    duration_s: ExciteDuration = 10.0
    sweep_rate_rad_s: SweepRate = 0.5
    sweep_hz: SweepHz = 0.25
    multisine_rate_rad_s: MultisineRate = 0.15
    current_a: ExciteCurrent = 1.2
    seed: Annotated[int, Meta(ge=0, le=2 ** 31 - 1, description="the multisine's phases")] = 1


RateBandwidth = _num("the cascade's rate loop redesigned for this bandwidth [Hz] (its PI from the configured "
                     "inertia, as control.rate.bandwidth_hz); per axis at most a tenth of the loop rate",
                     gt=0, le=1000.0)
RateKp = _num("the rate loop's P gain [A/(rad/s)] (with rate_bandwidth_hz: the design's, instead of the "
               "PI from the configured inertia)", ge=0, le=1e4)
RateKi = _num("the rate loop's I gain [A/rad]", ge=0, le=1e7)
NotchHz = _num("a notch on the rate loop's current command at this frequency [Hz]; per axis below 0.45 "
               "of the loop rate", gt=0, le=10000.0)
NotchWidth = _num("the notch's width [Hz] (default half its frequency)", gt=0, le=10000.0)
NotchDepth = _num("the notch's depth [dB]", gt=0, le=60.0)


class Gains(_Cmd, tag="gains"):
    """The position law's gains (and law), and on the cascade the rate loop's design (its
    bandwidth, a notch): what ``turretd tune --apply`` sends. Only while the axis is idle."""
    axis: str
    controller: str | None = None
    kp: Kp | None = None
    ki: Ki | None = None
    kd: Kd | None = None
    rate_bandwidth_hz: RateBandwidth | None = None
    rate_kp_a_per_rad_s: RateKp | None = None
    rate_ki_a_per_rad: RateKi | None = None
    notch_hz: NotchHz | None = None
    notch_width_hz: NotchWidth | None = None
    notch_depth_db: NotchDepth | None = None


class ClearFaults(_Cmd, tag="clear_faults"):
    axis: str | None = None


class Faults(_Cmd, tag="faults"):
    pass


class Estop(_Cmd, tag="estop"):
    """Emergency stop of every axis: output off and brakes on at the next cycle (stop category
    0, the default), or after a monitored ramp to standstill (``loop.estop_category = 1``; a
    second e-stop during that ramp cuts at once)."""
    axis: str | None = None  # ignored: an emergency stop stops the whole turret


Bearing = _num("bearing [rad], clockwise from true north", ge=-2 * math.pi, le=2 * math.pi)
EarthElevation = _num("elevation above the horizon [rad]; per turret: within the elevation axis's "
                      "limits at the deck's attitude and outside the zone around the deck's zenith",
                      ge=-math.pi / 2, le=math.pi / 2)


class Point(_Cmd, tag="point"):
    """Slew the LOS to an earth-frame bearing and elevation (time-optimal joint moves), then
    hold that direction in inertial space. Needs az and el enabled and the INS heard."""
    bearing_rad: Bearing
    elevation_rad: EarthElevation


class Stabilise(_Cmd, tag="stabilise"):
    """Hold the current LOS in inertial space."""


class Track(_Cmd, tag="track"):
    """Follow the target the video tracker reports."""


class Joint(_Cmd, tag="joint"):
    """Leave the LOS modes: each axis holds its joint angle where it is."""


class ConsoleLost(_Cmd, tag="console_lost"):
    """Not a client's: the telemetry process sends it when every attached console has been gone
    for ``zenoh.console_link.lost_after_s`` (no Zenoh query parses to it)."""
    action: str           # "hold" or "stop"
    lost_s: float         # how long the consoles have been gone


Command = Union[Status, Config, Enable, Disable, Move, Rate, Stop, Step, Gains, ClearFaults, Faults, Estop,
                Point, Stabilise, Track, Joint, Excite]
VERBS = ("status", "config", "enable", "disable", "move", "rate", "stop", "step", "gains",
         "clear_faults", "faults", "estop", "point", "stabilise", "track", "joint", "excite")
INTERNAL_VERBS = ("console_lost",)   # sent by the telemetry process only: no query parses to them
MAX_PAYLOAD = 4096
STEP_IDLE_S = 5.0        # a step test's reply: given up after this long without a cycle from the loop,
STEP_LAG_MAX_S = 60.0    # or this long after the step's end with the telemetry process still behind
                         # (the same for an excitation's reply)
MAX_DEPTH = 8          # nesting of arrays and objects; a command needs 1
WHOLE = "$"            # the field of a refusal that is about the whole request
STRUCTS = {cls.__struct_config__.tag: cls for cls in Command.__args__}
_OPEN, _CLOSE, _QUOTE, _BACKSLASH = frozenset(b"[{"), frozenset(b"]}"), 0x22, 0x5C
_FIELD = re.compile(r"- at `\$\.([^`]+)`$|field `([^`]+)`")


class CommandError(ValueError):
    """A refused request: ``str()`` is the reason; ``field`` the path of the bad field, if any."""

    def __init__(self, reason: str, field: str | None = None):
        super().__init__(reason)
        self.field = field

    def reply(self) -> dict:
        return refuse(str(self), self.field)


def nesting_depth(payload: bytes, limit: int = MAX_DEPTH) -> int:
    """How deep the arrays and objects of ``payload`` nest (brackets inside JSON strings do
    not count), scanning the bytes without decoding them; stops once beyond ``limit``."""
    depth = deepest = 0
    in_string = escaped = False
    for b in payload:
        if in_string:
            if escaped:
                escaped = False
            elif b == _BACKSLASH:
                escaped = True
            elif b == _QUOTE:
                in_string = False
        elif b == _QUOTE:
            in_string = True
        elif b in _OPEN:
            depth += 1
            if depth > deepest:
                deepest = depth
                if deepest > limit:
                    break
        elif b in _CLOSE:
            depth -= 1
    return deepest


def parse(verb: str, payload: bytes) -> Command:
    """A request from its verb and JSON payload; :class:`CommandError` (a ValueError) with
    the reason, and the field where one is to blame, if it is bad. Never anything else."""
    if verb not in VERBS:
        raise CommandError(f"unknown command {str(verb)[:40]!r}; commands: {', '.join(VERBS)}", "verb")
    if isinstance(payload, str):
        payload = payload.encode("utf-8", "surrogatepass")
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise CommandError(f"request must be bytes, got {type(payload).__name__}", WHOLE)
    payload = bytes(payload)
    if len(payload) > MAX_PAYLOAD:
        raise CommandError(f"request of {len(payload)} bytes; at most {MAX_PAYLOAD}", WHOLE)
    if payload.count(b"[") + payload.count(b"{") > MAX_DEPTH and nesting_depth(payload) > MAX_DEPTH:
        raise CommandError(f"request nested more than {MAX_DEPTH} deep", WHOLE)
    try:
        payload.decode("utf-8")
    except UnicodeDecodeError as err:
        raise CommandError(f"request is not UTF-8: {err.reason} at byte {err.start}", WHOLE) from None
    if not payload.strip():
        payload = b"{}"
    try:
        cmd = msgspec.json.decode(payload, type=STRUCTS[verb])
    except msgspec.ValidationError as err:
        msg = str(err)
        if msg.startswith("Expected `object`, got"):
            raise CommandError(f"request must be a JSON object ({msg.lower()[:60]})", WHOLE) from None
        m = _FIELD.search(msg)
        raise CommandError(msg.replace("$.", ""), (m.group(1) or m.group(2)) if m else WHOLE) from None
    except msgspec.DecodeError as err:
        raise CommandError(f"request is not JSON: {err}", WHOLE) from None
    except RecursionError:
        raise CommandError("request is nested too deep", WHOLE) from None
    except Exception as err:  # nothing from the decoder may escape as anything else
        raise CommandError(f"request could not be decoded: {type(err).__name__}: {err}", WHOLE) from None
    for name in ("position_rad", "rate_rad_s", "accel_rad_s2", "amplitude_rad", "duration_s",
                 "settling_band", "kp", "ki", "kd", "sweep_rate_rad_s", "sweep_hz", "multisine_rate_rad_s",
                 "current_a", "rate_bandwidth_hz", "rate_kp_a_per_rad_s", "rate_ki_a_per_rad", "notch_hz", "notch_width_hz", "notch_depth_db"):
        v = getattr(cmd, name, None)
        if isinstance(v, float) and not math.isfinite(v):
            raise CommandError(f"{name} must be finite", name)
    return cmd


def request_schema() -> dict:
    """The JSON schema of every request (served on ``turret/<name>/schema/command``), with
    each field's declared range: the same ranges :func:`parse` enforces. Per-axis limits
    (positions, rates and accelerations of that axis) come on top: see
    :mod:`turretd.daemon.validate` and ``status`` (``axes.<name>.limits``)."""
    return msgspec.json.schema(Command)


def refuse(reason: str, field: str | None = None) -> dict:
    """A refusal: ``{"ok": false, "reason": …}``, with ``"field": <path>`` if one is to blame."""
    if field is None:
        return {"ok": False, "reason": reason}
    return {"ok": False, "reason": reason, "field": field}
