"""Fault injection at run time: a UDP endpoint on loopback where the simulator takes one
JSON injection per datagram (the fields of :class:`turretd.config.schema.InjectionConfig`;
``at_s`` absent or negative: now) and answers with ``{"ok": true, "at_s": …}`` or
``{"ok": false, "reason": …}``. ``turretd inject`` is its client."""

from __future__ import annotations

import json
import socket
import threading

import msgspec

from turretd.config.schema import InjectionConfig


class InjectEndpoint:
    def __init__(self, host: str, port: int, injector, now):
        """``injector``: the simulator's FaultInjector; ``now()``: simulator time [s]."""
        self.injector, self.now = injector, now
        self.sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.settimeout(0.2)
        self.received = self.refused = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="inject", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                data, peer = self.sock.recvfrom(4096)
            except socket.timeout:
                continue
            except OSError:
                return
            self.sock.sendto(json.dumps(self.handle(data)).encode(), peer)

    def handle(self, data: bytes) -> dict:
        self.received += 1
        try:
            obj = json.loads(data)
            if not isinstance(obj, dict):
                raise ValueError("an injection is a JSON object")
            if obj.get("at_s") is None or obj["at_s"] < 0:
                obj["at_s"] = self.now()
            inj = self.injector.add(msgspec.convert(obj, InjectionConfig))
        except (ValueError, msgspec.ValidationError) as err:
            self.refused += 1
            return {"ok": False, "reason": str(err).replace("$.", "")}
        return {"ok": True, "at_s": inj.at_s, "kind": inj.kind}

    def close(self) -> None:
        self._stop.set()
        self.sock.close()
        self._thread.join(1.0)


def send_injection(host: str, port: int, injection: dict, timeout_s: float = 2.0) -> dict:
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(timeout_s)
        s.sendto(json.dumps(injection).encode(), (host, port))
        try:
            return json.loads(s.recv(4096))
        except socket.timeout:
            return {"ok": False, "reason": f"no answer from a simulator at {host}:{port} "
                                           f"(is sim.inject_listen set and `turretd sim` up?)"}
