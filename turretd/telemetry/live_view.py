"""The live view in Foxglove: the recording's channels, with the same topics and JSON
schemas, served through foxglove-sdk's WebSocket server from the telemetry process
(``[foxglove] listen``). Each channel is rate-limited (``foxglove.max_rate_hz``; events and
commands are not), and a message goes out only while some viewer subscribes to its channel
(``has_sinks``): the SDK keeps a bounded backlog per client, so a slow viewer drops
messages and never backs the telemetry process up.
"""

from __future__ import annotations

import json
import time

from .records import json_schema
from .recording import schema_for as schema_of

UNLIMITED = ("/turret/events", "/turret/commands")


class LiveView:
    def __init__(self, host: str, port: int, name: str, axes: list[str], max_rate_hz: float):
        import foxglove
        self.ctx = foxglove.Context()
        self.server = foxglove.start_server(name=f"turretd {name}", host=host, port=port, context=self.ctx)
        self.min_ns = int(1e9 / max_rate_hz)
        self.channels = {}
        self._last: dict[str, int] = {}
        self.sent = self.skipped = 0
        for topic in [*(f"/turret/{a}/state" for a in axes), "/turret/loop", "/turret/los", "/turret/events",
                      "/turret/commands"]:
            kind = schema_of(topic)
            schema = foxglove.Schema(name=kind, encoding="jsonschema", data=json.dumps(json_schema(kind)).encode())
            self.channels[topic] = foxglove.Channel(topic, schema=schema, message_encoding="json", context=self.ctx)
            self._last[topic] = -self.min_ns

    @property
    def port(self) -> int:
        return self.server.port

    def log(self, topic: str, data: bytes, log_time_ns: int) -> None:
        ch = self.channels.get(topic)
        if ch is None or not ch.has_sinks():
            return
        if topic not in UNLIMITED:
            now = time.monotonic_ns()
            if now - self._last[topic] < self.min_ns:
                self.skipped += 1
                return
            self._last[topic] = now
        ch.log(data, log_time=log_time_ns)
        self.sent += 1

    def close(self) -> None:
        try:
            self.server.stop()
        except Exception:
            pass
