"""What telemetry carries: one typed record per message kind, with its JSON schema.

The same msgspec Structs give the Zenoh payloads (JSON), the MCAP messages (``json``
encoding with ``jsonschema`` schemas, which Foxglove reads) and the schemas served on
``turret/<name>/schema/<kind>``. Units are in the field names. :func:`json_schema` gives
each schema in the shape Foxglove's JSON-schema parser takes (``tests/test_foxglove.py``).

The ring carries these as flat tuples of floats (:data:`STATE_FIELDS` per axis).
"""

from __future__ import annotations

import struct

import msgspec

from ..daemon.lifecycle import STATES
from ..daemon.record import AXIS_FIELDS, CYCLE_FIELDS, MODES, state_struct  # noqa: F401 (the layout has one owner)

FRAME_RECORD = struct.Struct("<dBIB8s")  # time, direction (0 rx, 1 tx), ID (11 or 29 bits), length, data


class AxisState(msgspec.Struct, kw_only=True):
    """One axis, one control cycle."""

    t_s: float
    axis: str
    state: str
    mode: str
    reference_rad: float
    reference_rate_rad_s: float
    position_rad: float
    rate_rad_s: float
    error_rad: float
    prediction_rad: float
    kp: float
    law_output: float
    command: float
    command_kind: str
    current_a: float
    cycle: int = 0     # the loop's cycle count: consecutive at the loop's rate (a gap is a drop)


class LoopTiming(msgspec.Struct, kw_only=True):
    """One control cycle's timing."""

    t_s: float
    cycle: int
    lateness_us: float
    compute_us: float
    missed_cycles: int


class TimingSummary(msgspec.Struct, kw_only=True):
    """Loop statistics over the last publication interval (Zenoh ``…/timing``)."""

    t_s: float
    cycles: int
    lateness_p50_us: float
    lateness_max_us: float
    compute_p50_us: float
    compute_max_us: float
    missed_cycles: int
    ring_dropped: int
    frames_dropped: int
    ring_waiting: int = 0   # cycles in the state ring not yet taken in (Zenoh, recording) [records]


class Event(msgspec.Struct, kw_only=True):
    """A lifecycle change, a fault, or a notable happening."""

    t_s: float
    kind: str
    axis: str | None = None
    code: str | None = None
    message: str = ""


class LosState(msgspec.Struct, kw_only=True):
    """The turret's line of sight (Zenoh ``…/los`` and ``/turret/los`` at the status snapshots'
    10 Hz): its mode, the estimate, the command and the estimated error; bearings clockwise
    from north, elevations above the horizon [rad]. None where there is none (joint mode has
    no command; without an INS heard there is no estimate)."""

    t_s: float
    mode: str
    los_bearing_rad: float | None = None
    los_elevation_rad: float | None = None
    command_bearing_rad: float | None = None
    command_elevation_rad: float | None = None
    error_elevation_rad: float | None = None
    error_cross_elevation_rad: float | None = None
    error_total_rad: float | None = None
    track: str = ""           # the track's state in track mode (acquiring, tracking, coasting, lost)

    @classmethod
    def from_status(cls, t_s: float, los: dict) -> "LosState":
        err = los.get("los_error_rad") or {}
        return cls(t_s=t_s, mode=los.get("mode", "joint"), los_bearing_rad=los.get("los_bearing_rad"),
                   los_elevation_rad=los.get("los_elevation_rad"),
                   command_bearing_rad=los.get("command_bearing_rad"),
                   command_elevation_rad=los.get("command_elevation_rad"),
                   error_elevation_rad=err.get("elevation"), error_cross_elevation_rad=err.get("cross_elevation"),
                   error_total_rad=los.get("los_error_total_rad"),
                   track=(los.get("track") or {}).get("state") or "")


class CommandLog(msgspec.Struct, kw_only=True):
    """A command received on the API and the reply it got."""

    t_s: float
    verb: str
    request: dict
    reply: dict


class RawFrame(msgspec.Struct, kw_only=True):
    """A CAN frame as received or sent by the daemon."""

    t_s: float
    direction: str
    id: int
    data_hex: str


class RawFrames(msgspec.Struct, kw_only=True):
    """The CAN frames taken from the frame ring together (at most ``FRAMES_PER_MESSAGE``),
    each with its own time: one recording message per batch, not per frame (the pure-Python
    MCAP writer's cost is per message, and raw frames were two thirds of the messages)."""

    t_s: float
    frames: list[RawFrame]


FRAMES_PER_MESSAGE = 256


class ConfigSnapshot(msgspec.Struct, kw_only=True):
    """The effective configuration (recorded once at the start of every file)."""

    t_s: float
    config: dict


SCHEMAS = {"axis_state": AxisState, "loop_timing": LoopTiming, "timing_summary": TimingSummary,
           "event": Event, "command": CommandLog, "raw_frame": RawFrame, "raw_frames": RawFrames, "config": ConfigSnapshot,
           "los_state": LosState}


def json_schema(kind: str) -> dict:
    """The JSON schema of record ``kind``, in the shape Foxglove (Studio, Lichtblick) parses.

    Their ``parseJsonSchema`` wants ``"type": "object"`` at the top and, for every property,
    a plain ``"type"`` of ``boolean``/``string``/``number``/``integer``/``object``/``array``
    (arrays: ``items`` with one of those types); it follows no ``$ref`` and reads no
    ``anyOf``, no ``"type": [...]`` list and no ``"null"``. So the schema msgspec makes is
    rewritten generically: ``$ref`` inlined (no ``$defs``), ``X | None`` given as ``X`` (the
    field stays out of ``required`` and keeps ``"default": null``), untyped ``enum``/``const``
    given their type, homogeneous tuples given ``items``. ``dict`` fields stay
    ``{"type": "object"}``, which it takes as an object with no declared fields. A field
    type it cannot express (``Any``, other unions, recursion) raises ``ValueError``.

    A payload holding ``null`` in an optional field (``Event.axis``) therefore does not
    validate strictly against its schema: no schema shape both passes that parser and
    admits ``null`` in a typed field.
    """
    return _foxglove_schema(msgspec.json.schema(SCHEMAS[kind]), kind)


_SCHEMA_LISTS = ("anyOf", "oneOf", "allOf", "prefixItems")
_SCHEMA_VALUES = ("items", "additionalProperties", "not")
_SCHEMA_MAPS = ("properties", "patternProperties")
_JSON_TYPES = ((bool, "boolean"), (int, "integer"), (float, "number"), (str, "string"))


def _json_type(value) -> str | None:
    for t, name in _JSON_TYPES:  # bool before int: True is an int
        if isinstance(value, t):
            return name
    return None


def _foxglove_schema(root: dict, kind: str) -> dict:
    defs = root.get("$defs", {})

    def convert(node, where: str, seen: tuple):
        if not isinstance(node, dict):
            return node  # true/false schemas
        out = {}
        for key, value in node.items():
            if key in ("$ref", "$defs"):
                continue
            if key in _SCHEMA_MAPS:
                out[key] = {k: convert(v, f"{where}.{k}", seen) for k, v in value.items()}
            elif key in _SCHEMA_LISTS:
                out[key] = [convert(v, where, seen) for v in value]
            elif key in _SCHEMA_VALUES:
                out[key] = convert(value, where, seen)
            else:
                out[key] = value  # annotations and data: title, description, default, enum, ...
        ref = node.get("$ref")
        if ref is not None:
            name = ref.rsplit("/", 1)[-1]
            if not ref.startswith("#/$defs/") or name not in defs:
                raise ValueError(f"{kind}: {where}: cannot inline $ref {ref!r}")
            if name in seen:
                raise ValueError(f"{kind}: {where}: recursive type {name} cannot be inlined")
            out = {**convert(defs[name], where, seen + (name,)), **out}  # local keys (default) win
        return normalise(out, where)

    def normalise(node: dict, where: str) -> dict:
        if "anyOf" in node:  # X | None → X
            alts = [a for a in node.pop("anyOf") if a != {"type": "null"}]
            if len(alts) != 1:
                raise ValueError(f"{kind}: {where}: union {alts} has no Foxglove form")
            node = {**alts[0], **node}
        if "type" not in node:  # Literal[...] and enums: {"enum": [...]} without a type
            values = node.get("enum", [node["const"]] if "const" in node else [])
            types = {_json_type(v) for v in values}
            if len(types) != 1 or None in types:
                raise ValueError(f"{kind}: {where}: no plain JSON type (Any or mixed values)")
            node["type"] = types.pop()
        if node["type"] == "array" and not isinstance(node.get("items"), dict):
            prefix = node.get("prefixItems", [])  # tuple[X, X]: one item schema for all
            if not prefix or any(p != prefix[0] for p in prefix):
                raise ValueError(f"{kind}: {where}: array items of mixed or unknown type")
            node["items"] = prefix[0]
        if not isinstance(node["type"], str):
            raise ValueError(f"{kind}: {where}: type {node['type']!r} is not a single type")
        return node

    out = convert(root, kind, ())
    if out.get("type") != "object":
        raise ValueError(f"{kind}: the top level must be \"type\": \"object\", not {out.get('type')!r}")
    return out


def unflatten(record: tuple, axes: list[str], kinds: list[str]) -> tuple[LoopTiming, list[AxisState]]:
    """The ring's flat tuple → timing + one AxisState per axis."""
    t, cycle, late, comp, missed = record[:5]
    timing = LoopTiming(t_s=t, cycle=int(cycle), lateness_us=late, compute_us=comp, missed_cycles=int(missed))
    out = []
    n = len(AXIS_FIELDS)
    for k, name in enumerate(axes):
        v = record[5 + k * n: 5 + (k + 1) * n]
        out.append(AxisState(t_s=t, axis=name, state=STATES[int(v[0])], mode=MODES[int(v[1])],
                             reference_rad=v[2], reference_rate_rad_s=v[3], position_rad=v[4],
                             rate_rad_s=v[5], error_rad=v[6], prediction_rad=v[7], kp=v[8],
                             law_output=v[9], command=v[10], command_kind=kinds[k], current_a=v[11],
                             cycle=int(cycle)))
    return timing, out
