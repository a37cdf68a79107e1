"""What telemetry carries: one typed record per message kind, with its JSON schema.

The same msgspec Structs give the Zenoh payloads (JSON), the MCAP messages (``json``
encoding with ``jsonschema`` schemas, which Foxglove reads) and the schemas served on
``turret/<name>/schema/<kind>``. Units are in the field names.

The ring carries these as flat tuples of floats (:data:`STATE_FIELDS` per axis).
"""

from __future__ import annotations

import struct

import msgspec

from ..daemon.lifecycle import STATES

MODES = ("hold", "move", "jog", "step")
AXIS_FIELDS = ("state", "mode", "reference_rad", "reference_rate_rad_s", "position_rad", "rate_rad_s",
               "error_rad", "prediction_rad", "kp", "law_output", "command", "current_a")
CYCLE_FIELDS = ("t_s", "cycle", "lateness_us", "compute_us", "missed_cycles")


def state_struct(n_axes: int) -> struct.Struct:
    return struct.Struct("<" + "d" * (len(CYCLE_FIELDS) + n_axes * len(AXIS_FIELDS)))


FRAME_RECORD = struct.Struct("<dBHB8s")  # time, direction (0 rx, 1 tx), ID, length, data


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


class Event(msgspec.Struct, kw_only=True):
    """A lifecycle change, a fault, or a notable happening."""

    t_s: float
    kind: str
    axis: str | None = None
    code: str | None = None
    message: str = ""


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


class ConfigSnapshot(msgspec.Struct, kw_only=True):
    t_s: float
    config: dict


SCHEMAS = {"axis_state": AxisState, "loop_timing": LoopTiming, "timing_summary": TimingSummary,
           "event": Event, "command": CommandLog, "raw_frame": RawFrame, "config": ConfigSnapshot}


def json_schema(kind: str) -> dict:
    return msgspec.json.schema(SCHEMAS[kind])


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
                             law_output=v[9], command=v[10], command_kind=kinds[k], current_a=v[11]))
    return timing, out
