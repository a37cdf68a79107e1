"""Fault injection at run time: a UDP endpoint on loopback where the simulator takes one
JSON injection per datagram (the fields of :class:`turretd.config.schema.InjectionConfig`;
``at_s`` absent or negative: now) and answers with ``{"ok": true, "at_s": …}`` or
``{"ok": false, "reason": …}``. ``turretd inject`` is its client.

``{"query": "time"}`` asks for the simulator's clocks instead (``{"ok": true, "t_s": …,
"at_s": …}``): ``t_s`` the plant's, which its targets' paths and its ship run on (in real
time not the daemon's), ``at_s`` the injections'. A
test cues the pointing from a target's path with it, as a ship's radar would designate the
target (:func:`sim_time`)."""

from __future__ import annotations

import json
import socket
import threading

import msgspec

from turretd.config.schema import InjectionConfig


class InjectEndpoint:
    def __init__(self, host: str, port: int, injector, now, plant_time=None):
        """``injector``: the simulator's FaultInjector; ``now()``: the injections' time [s];
        ``plant_time()``: the plant's [s] (None: ``now``)."""
        self.injector, self.now = injector, now
        self.plant_time = now if plant_time is None else plant_time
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
            if "query" in obj:
                if obj != {"query": "time"}:
                    raise ValueError(f"unknown query {obj!r}: the one query is {{\"query\": \"time\"}}")
                return {"ok": True, "t_s": self.plant_time(), "at_s": self.now()}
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


def sim_time(host: str, port: int, timeout_s: float = 2.0) -> float:
    """The simulator's plant clock now [s] (its inject endpoint's ``{"query": "time"}``)."""
    r = send_injection(host, port, {"query": "time"}, timeout_s)
    if not r.get("ok"):
        raise RuntimeError(r.get("reason", r))
    return float(r["t_s"])
