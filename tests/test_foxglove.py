"""Recordings Foxglove opens: every channel's schema in the shape its JSON-schema parser takes.

Foxglove (Studio, and its open fork Lichtblick) reads an MCAP ``json`` channel through
``parseJsonSchema`` (Lichtblick ``packages/mcap-support/src/parseJsonSchema.ts``); a schema it
rejects leaves the channel unreadable. The node test records a file with the real Recorder and
reads it with ``@mcap/core`` and a faithful port of that parser (``tests/js/check_mcap.mjs``);
the pure-Python tests check the same rules (``_parse_json_schema`` below) without node.
"""

from __future__ import annotations

import enum
import json
import shutil
import subprocess
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec
import pytest
from click.testing import CliRunner

from turretd.cli.main import cli
from turretd.telemetry.records import (SCHEMAS, AxisState, CommandLog, ConfigSnapshot, Event, LoopTiming, LosState,
                                       RawFrame, RawFrames, TimingSummary, json_schema)
from turretd.telemetry.recording import Recorder, recover

JS = Path(__file__).parent / "js"
SCRIPT = JS / "check_mcap.mjs"


# -- the rules of parseJsonSchema (Lichtblick 9554e1e4, see tests/js/check_mcap.mjs), in Python --

def _parse_json_schema(schema: dict, type_name: str, key_path: tuple = ()) -> None:
    """Raise ValueError where Foxglove's parseJsonSchema throws (same checks, same order)."""
    if schema.get("type") != "object":
        raise ValueError(f'Expected "type": "object" for schema {type_name}, got {schema.get("type")!r}')
    for name, field in (schema.get("properties") or {}).items():
        where = ".".join(key_path + (name,))
        if isinstance(field.get("oneOf"), list):
            if all(isinstance(a.get("const"), (int, float)) and not isinstance(a.get("const"), bool)
                   for a in field["oneOf"]):
                continue
            raise ValueError(f"Unsupported type for {where}: oneOf alternatives must have number values")
        t = field.get("type")
        if t in ("boolean", "number", "integer"):
            continue
        if t == "string":
            if field.get("contentEncoding") not in (None, "base64"):
                raise ValueError(f"Unsupported contentEncoding {field['contentEncoding']!r} in {where}")
        elif t == "object":
            _parse_json_schema(field, f"{type_name}.{name}", key_path + (name,))
        elif t == "array":
            item = field.get("items")
            it = item.get("type") if isinstance(item, dict) else None
            if it == "string" and item.get("contentEncoding") is not None:
                raise ValueError(f"Unsupported contentEncoding for array item {where}")
            if it == "object":
                _parse_json_schema(item, f"{type_name}.{name}", key_path + (name,))
            elif it not in ("boolean", "string", "number", "integer"):
                raise ValueError(f"Unsupported type {it!r} for array item {where}")
        else:
            raise ValueError(f"Unsupported type {t!r} for {where}")


# -- a small structural validator (jsonschema is not a dependency) --

_TYPES = {"object": dict, "array": list, "string": str, "boolean": bool, "null": type(None)}


def _is(value, t: str) -> bool:
    if t == "integer":
        return isinstance(value, int) and not isinstance(value, bool)
    if t == "number":
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    return isinstance(value, _TYPES[t])


def _validate(value, schema, path="$") -> list[str]:
    """The keywords msgspec emits: type, properties, required, additionalProperties, items,
    prefixItems, min/maxItems, enum, const, minimum/maximum. Anything else it cannot judge fails."""
    if schema is True or schema == {}:
        return []
    if schema is False:
        return [f"{path}: not allowed"]
    known = {"type", "properties", "required", "additionalProperties", "items", "prefixItems", "minItems",
             "maxItems", "enum", "const", "minimum", "maximum", "title", "description", "default",
             "contentEncoding", "format", "examples"}
    unknown = set(schema) - known
    if unknown:
        return [f"{path}: keywords {sorted(unknown)} not understood"]
    errors = []
    if "type" in schema and not _is(value, schema["type"]):
        return [f"{path}: {value!r} is not {schema['type']}"]
    if "enum" in schema and value not in schema["enum"]:
        errors.append(f"{path}: {value!r} not in {schema['enum']}")
    if "const" in schema and value != schema["const"]:
        errors.append(f"{path}: {value!r} != {schema['const']!r}")
    if "minimum" in schema and value < schema["minimum"]:
        errors.append(f"{path}: {value!r} < {schema['minimum']}")
    if "maximum" in schema and value > schema["maximum"]:
        errors.append(f"{path}: {value!r} > {schema['maximum']}")
    if isinstance(value, dict):
        props = schema.get("properties", {})
        errors += [f"{path}: {k!r} missing" for k in schema.get("required", []) if k not in value]
        for k, v in value.items():
            if k in props:
                errors += _validate(v, props[k], f"{path}.{k}")
            elif "additionalProperties" in schema:
                errors += _validate(v, schema["additionalProperties"], f"{path}.{k}")
    if isinstance(value, list):
        prefix = schema.get("prefixItems", [])
        if len(value) < schema.get("minItems", 0) or len(value) > schema.get("maxItems", len(value)):
            errors.append(f"{path}: {len(value)} items")
        for i, v in enumerate(value):
            sub = prefix[i] if i < len(prefix) else schema.get("items", True)
            errors += _validate(v, sub, f"{path}[{i}]")
    return errors


def _walk(node):
    yield node
    if isinstance(node, dict):
        for v in node.values():
            yield from _walk(v)
    elif isinstance(node, list):
        for v in node:
            yield from _walk(v)


SAMPLES = {
    "axis_state": AxisState(t_s=0.001, axis="az", state="enabled", mode="hold", reference_rad=0.1,
                            reference_rate_rad_s=0.0, position_rad=0.1, rate_rad_s=0.0, error_rad=0.0,
                            prediction_rad=0.0, kp=12.0, law_output=0.0, command=0.1, command_kind="current",
                            current_a=0.1),
    "loop_timing": LoopTiming(t_s=0.001, cycle=1, lateness_us=12.5, compute_us=40.0, missed_cycles=0),
    "timing_summary": TimingSummary(t_s=0.1, cycles=100, lateness_p50_us=10.0, lateness_max_us=80.0,
                                    compute_p50_us=40.0, compute_max_us=90.0, missed_cycles=0,
                                    ring_dropped=0, frames_dropped=0),
    "event": Event(t_s=0.5, kind="fault", axis="el", code="bus_off", message="CAN bus off"),
    "los_state": LosState(t_s=2.0, mode="stabilise", los_bearing_rad=0.78, los_elevation_rad=0.17,
                          command_bearing_rad=0.78, command_elevation_rad=0.17, error_elevation_rad=2e-5,
                          error_cross_elevation_rad=-1e-5, error_total_rad=2.2e-5),
    "command": CommandLog(t_s=1.0, verb="move", request={"axis": "az", "position_rad": 0.2},
                          reply={"ok": True, "queued": [1, 2]}),
    "raw_frame": RawFrame(t_s=1.0, direction="tx", id=0x601, data_hex="2f606000fd000000"),   # files before batches
    "raw_frames": RawFrames(t_s=1.0, frames=[RawFrame(t_s=1.0, direction="tx", id=0x601, data_hex="2f606000fd000000"),
                                             RawFrame(t_s=1.0002, direction="rx", id=0x581, data_hex="60606000")]),
    "config": ConfigSnapshot(t_s=0.0, config={"turret": {"name": "geared-50kg", "period_s": 0.001}}),
}


def test_every_record_kind_has_a_sample():
    assert set(SAMPLES) == set(SCHEMAS)  # a new record kind: add its sample here


@pytest.mark.parametrize("kind", sorted(SCHEMAS))
def test_schema_has_the_shape_foxglove_parses(kind):
    s = json_schema(kind)
    assert s["type"] == "object" and s["title"] == SCHEMAS[kind].__name__
    assert set(s["properties"]) == set(SCHEMAS[kind].__struct_fields__)
    assert isinstance(s["required"], list) and set(s["required"]) <= set(s["properties"])
    for node in _walk(s):
        if isinstance(node, dict):
            assert not {"$ref", "$defs", "anyOf"} & set(node), node
            if "type" in node:
                assert isinstance(node["type"], str) and node["type"] != "null", node
    _parse_json_schema(s, kind)
    json.dumps(s)  # what the Recorder and the Zenoh schema/<kind> queryable send


@pytest.mark.parametrize("kind", sorted(SCHEMAS))
def test_descriptions_and_nullable_fields_survive(kind):
    src = msgspec.json.schema(SCHEMAS[kind])
    (body,) = [d for d in src["$defs"].values() if d.get("title") == SCHEMAS[kind].__name__]
    s = json_schema(kind)
    assert s.get("description") == body.get("description")
    assert s["required"] == body["required"]
    for name, field in body["properties"].items():
        out = s["properties"][name]
        assert out.get("description") == field.get("description")
        if "anyOf" in field:  # X | None: the plain X, optional, default null kept
            (plain,) = [a for a in field["anyOf"] if a != {"type": "null"}]
            assert out["type"] == plain["type"] and name not in s["required"]
            assert out.get("default", "absent") == field.get("default", "absent")


@pytest.mark.parametrize("kind", sorted(SCHEMAS))
def test_sample_payload_validates_against_its_schema(kind):
    payload = json.loads(msgspec.json.encode(SAMPLES[kind]))
    assert _validate(payload, json_schema(kind)) == []


class Colour(enum.Enum):
    red = "red"
    green = "green"


class Inner(msgspec.Struct):
    """Nested."""
    x: Annotated[int, msgspec.Meta(ge=0, description="count")]


class Future(msgspec.Struct, kw_only=True):
    """A record that does not exist yet: shapes a new record kind might use."""
    mode: Literal["a", "b"]
    colour: Colour = Colour.red
    blob: bytes = b""
    xy: tuple[float, float] = (0.0, 0.0)
    inner: Inner | None = None
    many: list[Inner] = []
    gains: dict[str, float] = {}
    note: str | None = None


class Untyped(msgspec.Struct):
    anything: Any


def test_the_converter_is_generic(monkeypatch):
    monkeypatch.setitem(SCHEMAS, "future", Future)
    s = json_schema("future")
    _parse_json_schema(s, "future")
    p = s["properties"]
    assert p["mode"]["type"] == p["colour"]["type"] == p["note"]["type"] == "string"
    assert p["inner"]["type"] == "object" and p["inner"]["properties"]["x"]["description"] == "count"
    assert p["many"]["items"]["title"] == "Inner" and p["xy"]["items"] == {"type": "number"}
    assert p["blob"]["contentEncoding"] == "base64"
    payload = json.loads(msgspec.json.encode(Future(mode="b", blob=b"\x01", inner=Inner(x=1), many=[Inner(x=2)],
                                                    gains={"kp": 1.0}, note="n")))
    assert _validate(payload, s) == []
    monkeypatch.setitem(SCHEMAS, "untyped", Untyped)
    with pytest.raises(ValueError, match="untyped.anything"):
        json_schema("untyped")


# -- the file, read as Foxglove reads it --

def _need_node():
    if shutil.which("node") is None:
        pytest.skip("node is not installed: the Foxglove reader check (tests/js/check_mcap.mjs) needs Node.js")
    if not (JS / "node_modules" / "@mcap" / "core").is_dir():
        pytest.skip("tests/js/node_modules is absent: `make test` or `npm ci --prefix tests/js` installs @mcap/core")


def _check(path) -> tuple[int, dict]:
    r = subprocess.run(["node", str(SCRIPT), str(path)], capture_output=True, text=True, timeout=120)
    assert r.stdout.strip(), r.stderr
    return r.returncode, json.loads(r.stdout)


class Clock:
    def __init__(self):
        self.t = 1_800_000_000.0

    def __call__(self):
        return self.t


def _record(tmp_path, kill=False) -> tuple[Path, dict[str, int]]:
    """A short run on every recorded channel (config is written by the Recorder itself)."""
    clock = Clock()
    rec = Recorder(tmp_path, "fox", {"turret": {"name": "geared-50kg"}, "axes": ["az", "el"]},
                   flush_interval_s=0.05, clock=clock)
    sent = {"/turret/config": 1}

    def write(topic, msg, k):
        rec.write(topic, msg, 1_800_000_000_000_000_000 + k * 1_000_000)
        sent[topic] = sent.get(topic, 0) + 1

    state = SAMPLES["axis_state"]
    for k in range(200):
        for axis in ("az", "el"):
            write(f"/turret/{axis}/state", msgspec.structs.replace(state, t_s=k * 1e-3, axis=axis), k)
        write("/turret/loop", msgspec.structs.replace(SAMPLES["loop_timing"], t_s=k * 1e-3, cycle=k), k)
        write("/turret/can", RawFrames(t_s=k * 1e-3, frames=[
            RawFrame(t_s=k * 1e-3 + j * 1e-4, direction="rx" if (k + j) % 2 else "tx", id=0x181 + j,
                     data_hex=f"{k:04x}") for j in range(3)]), k)
        if k % 50 == 0:
            clock.t += 0.1
            rec.tick()
    write("/turret/events", Event(t_s=0.0, kind="lifecycle", message="enabled"), 1)  # axis, code: null
    write("/turret/events", SAMPLES["event"], 2)
    write("/turret/commands", SAMPLES["command"], 3)
    write("/turret/commands", CommandLog(t_s=1.1, verb="status", request={}, reply={"ok": False, "error": None}), 4)
    clock.t += 0.1
    rec.tick()  # everything above is in complete chunks
    if kill:
        shutil.copy(rec.path, tmp_path / "killed.mcap")
    rec.close()
    return (tmp_path / "killed.mcap" if kill else rec.path), sent


KINDS = {"axis_state", "loop_timing", "event", "command", "raw_frames", "config"}


def test_foxglove_reads_every_channel_of_a_recording(tmp_path):
    _need_node()
    path, sent = _record(tmp_path)
    rc, out = _check(path)
    assert rc == 0 and out["ok"], json.dumps(out, indent=1)
    assert out["reader"] == "McapIndexedReader" and out["library"] == "turretd"
    got = {c["topic"]: c for c in out["channels"]}
    assert set(got) == set(sent)
    assert {c["schemaName"] for c in got.values()} == KINDS
    for topic, c in got.items():
        assert c["accepted"] and c["error"] is None, c
        assert c["messageEncoding"] == "json" and c["schemaEncoding"] == "jsonschema"
        assert c["messages"] == c["decoded"] == c["summaryMessages"] == sent[topic], c
    assert "string axis" in got["/turret/events"]["datatypes"]["event"]
    assert out["messages"] == sum(sent.values())
    # turretd's own reader agrees
    res = CliRunner().invoke(cli, ["log", "info", str(path), "--json"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert {c["topic"]: c["messages"] for c in json.loads(res.output)["channels"]} == sent


def test_foxglove_reads_a_killed_recording_and_its_recovery(tmp_path):
    _need_node()
    path, sent = _record(tmp_path, kill=True)
    rc, out = _check(path)  # no summary: Foxglove reads it unindexed
    assert rc == 0 and out["reader"] == "McapStreamReader", json.dumps(out, indent=1)
    assert all(c["accepted"] for c in out["channels"])
    fixed = tmp_path / "fixed.mcap"
    assert recover(path, fixed) == out["messages"] == sum(sent.values())
    rc, out = _check(fixed)
    assert rc == 0 and out["ok"] and out["reader"] == "McapIndexedReader", json.dumps(out, indent=1)
    assert {c["schemaName"] for c in out["channels"]} == KINDS


def _file_with_schema(path, schema: dict, message: dict):
    from mcap.writer import CompressionType, Writer
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="test")
        sid = w.register_schema("event", "jsonschema", json.dumps(schema).encode())
        ch = w.register_channel("/turret/events", "json", sid)
        w.add_message(ch, 1, json.dumps(message).encode(), 1)
        w.finish()


def test_the_check_fails_on_schemas_foxglove_rejects(tmp_path):
    """The shapes the recordings used to have: msgspec's own schema, and the same inlined."""
    _need_node()
    raw = msgspec.json.schema(Event)
    msg = json.loads(msgspec.json.encode(Event(t_s=0.0, kind="lifecycle")))
    _file_with_schema(tmp_path / "ref.mcap", raw, msg)
    rc, out = _check(tmp_path / "ref.mcap")
    assert rc == 1 and not out["ok"]
    assert out["channels"][0]["error"] == 'Expected "type": "object" for schema event, got undefined'
    inlined = raw["$defs"]["Event"]
    _file_with_schema(tmp_path / "anyof.mcap", inlined, msg)
    rc, out = _check(tmp_path / "anyof.mcap")
    assert rc == 1 and out["channels"][0]["error"] == "Unsupported type undefined for axis"
    for schema in (raw, inlined):  # the Python rules say the same
        with pytest.raises(ValueError):
            _parse_json_schema(schema, "event")


def test_the_shipped_layout_plots_fields_that_exist():
    """configs/foxglove/turretd.json: every panel's message path is a topic we serve (live and
    recorded) and a field of its schema; every panel is placed in the layout."""
    from turretd.telemetry.recording import schema_for
    doc = json.loads((Path(__file__).parents[1] / "configs" / "foxglove" / "turretd.json").read_text())
    panels = doc["configById"]
    topics = {"/turret/az/state", "/turret/el/state", "/turret/loop", "/turret/los", "/turret/events"}
    paths = [p["value"] for c in panels.values() for p in c.get("paths", [])]
    assert len(paths) >= 15
    for path in paths:
        topic, _, field = path.partition(".")
        assert topic in topics, path
        assert field in json_schema(schema_for(topic))["properties"], path
    for c in panels.values():
        if "topicPath" in c:
            assert c["topicPath"] in topics

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])
    assert sorted(leaves(doc["layout"])) == sorted(panels)
