"""A client that is not turretd's: the plain eclipse-zenoh API and json only (run as a script
by tests/test_service_e2e.py; it must not import turretd). It finds the turrets by their
liveliness, the payload kinds by the schema queryable, subscribes to every axis's state,
reads each sample's encoding, fetches the schema the encoding names and decodes the samples
against it. Prints one JSON object."""

import json
import sys
import time

import zenoh

endpoint = sys.argv[1]
cfg = zenoh.Config()
cfg.insert_json5("mode", '"client"')
cfg.insert_json5("connect/endpoints", json.dumps([endpoint]))
cfg.insert_json5("scouting/multicast/enabled", "false")
cfg.insert_json5("scouting/gossip/enabled", "false")
out = {}
with zenoh.open(cfg) as z:
    turrets = sorted({str(r.ok.key_expr).split("/")[1] for r in z.liveliness().get("turret/*/alive", timeout=5.0)
                      if r.ok})
    out["turrets"] = turrets
    name = turrets[0]
    kinds = {}
    for r in z.get(f"turret/{name}/schema/*", timeout=5.0):
        if r.ok:
            kinds[str(r.ok.key_expr).rsplit("/", 1)[-1]] = json.loads(r.ok.payload.to_bytes())
    out["kinds"] = sorted(kinds)
    samples = []
    sub = z.declare_subscriber(f"turret/{name}/*/state", lambda s: samples.append(
        (str(s.key_expr), str(s.encoding), s.payload.to_bytes())))
    time.sleep(1.0)
    sub.undeclare()
    encodings = sorted({e for _, e, _ in samples})
    out["encodings"] = encodings
    decoded = 0
    missing = set()
    for key, enc, payload in samples:
        mime, _, schema_key = enc.partition(";")
        if mime != "application/json" or not schema_key:
            continue
        schema = next((json.loads(r.ok.payload.to_bytes()) for r in z.get(schema_key, timeout=5.0) if r.ok), None) \
            if decoded == 0 else schema
        value = json.loads(payload)
        missing |= set(schema.get("required", [])) - set(value)
        decoded += 1
    out["samples"] = len(samples)
    out["decoded"] = decoded
    out["missing_required"] = sorted(missing)
    out["axes"] = sorted({json.loads(p)["axis"] for _, _, p in samples})
    out["turretd_imported"] = any(m == "turretd" or m.startswith("turretd.") for m in sys.modules)
print(json.dumps(out))
