"""The command API: typed requests, validated, applied by the loop at a cycle boundary.

Requests arrive as JSON on ``turret/<name>/cmd/<verb>`` (the verb is the last key
segment). They are decoded into the structs below (wrong or unknown fields are refused
with the key path) in the telemetry process. The loop checks them against the axis's
lifecycle and limits and applies them. Every reply is ``{"ok": true, …}`` or
``{"ok": false, "reason": "…"}``. A command outside the configured limits is refused,
never clipped.
"""

from __future__ import annotations

import math
from typing import Union

import msgspec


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
    position_rad: float
    relative: bool = False
    rate_rad_s: float | None = None      # at most the axis's limit
    accel_rad_s2: float | None = None


class Rate(_Cmd, tag="rate"):
    axis: str
    rate_rad_s: float
    accel_rad_s2: float | None = None


class Stop(_Cmd, tag="stop"):
    axis: str | None = None


class Step(_Cmd, tag="step"):
    axis: str
    amplitude_rad: float
    duration_s: float = 5.0
    settling_band: float = 0.02
    trace: bool = False  # include time, position, reference and command samples in the reply


class Gains(_Cmd, tag="gains"):
    axis: str
    controller: str | None = None
    kp: float | None = None
    ki: float | None = None
    kd: float | None = None


class ClearFaults(_Cmd, tag="clear_faults"):
    axis: str | None = None


class Faults(_Cmd, tag="faults"):
    pass


class Estop(_Cmd, tag="estop"):
    """Emergency stop of every axis: output off and brakes on now (category 0)."""
    axis: str | None = None  # ignored: an emergency stop stops the whole turret


Command = Union[Status, Config, Enable, Disable, Move, Rate, Stop, Step, Gains, ClearFaults, Faults, Estop]
VERBS = ("status", "config", "enable", "disable", "move", "rate", "stop", "step", "gains",
         "clear_faults", "faults", "estop")
MAX_PAYLOAD = 4096


def parse(verb: str, payload: bytes) -> Command:
    """A request from its verb and JSON payload; ValueError with the reason if it is bad."""
    if verb not in VERBS:
        raise ValueError(f"unknown command {verb!r}; commands: {', '.join(VERBS)}")
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"request of {len(payload)} bytes; at most {MAX_PAYLOAD}")
    try:
        obj = msgspec.json.decode(payload) if payload.strip() else {}
    except msgspec.DecodeError as err:
        raise ValueError(f"request is not JSON: {err}") from None
    if not isinstance(obj, dict):
        raise ValueError("request must be a JSON object")
    obj["verb"] = verb
    try:
        cmd = msgspec.convert(obj, Command)
    except msgspec.ValidationError as err:
        raise ValueError(str(err).replace("$.", "")) from None
    for name in ("position_rad", "rate_rad_s", "accel_rad_s2", "amplitude_rad", "duration_s", "kp", "ki", "kd"):
        v = getattr(cmd, name, None)
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"{name} must be finite")
    return cmd


def refuse(reason: str) -> dict:
    return {"ok": False, "reason": reason}
