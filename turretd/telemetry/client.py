"""A client of a running daemon's Zenoh API (what the CLI commands use)."""

from __future__ import annotations

import json

from ..errors import TurretdError
from .service import zenoh_config

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


class Client:
    def __init__(self, endpoints: list[str] | None = None, name: str | None = None,
                 user: str | None = None, password: str | None = None, discover: bool = True):
        """``user``/``password``: credentials where the daemon requires them (default: the
        environment's TURRETD_USER and TURRETD_PASSWORD)."""
        import os

        import zenoh
        self.endpoints = endpoints or [DEFAULT_ENDPOINT]
        user = user or os.environ.get("TURRETD_USER")
        password = password or os.environ.get("TURRETD_PASSWORD")
        self.user = user
        cfg = zenoh_config([], self.endpoints, mode="client", user=user, password=password)
        cfg.insert_json5("connect/timeout_ms", "2000")
        cfg.insert_json5("connect/exit_on_failure", "true")
        try:
            self.session = zenoh.open(cfg)
        except Exception as err:
            detail = str(err).split(" at /")[0]  # drop the Rust source location
            raise TurretdError(f"cannot reach a daemon at {', '.join(self.endpoints)} ({detail}); "
                               f"is `turretd run` up, and does it require credentials "
                               f"(TURRETD_USER, TURRETD_PASSWORD)?") from err
        self.name = name or (self._discover() if discover else None)

    def turrets(self) -> list[str]:
        """The turrets alive (their liveliness tokens ``turret/<name>/alive``) that this session reaches."""
        return sorted({str(r.ok.key_expr).split("/")[1] for r in self.session.liveliness().get("turret/*/alive",
                                                                                               timeout=2.0) if r.ok})

    def request_to(self, name: str, verb: str, payload: dict | None = None, timeout: float = 5.0) -> dict:
        was, self.name = self.name, name
        try:
            return self.request(verb, payload, timeout)
        finally:
            self.name = was

    def _discover(self) -> str:
        names = self.turrets()
        if not names:
            self.close()
            raise TurretdError(f"no turretd daemon is alive at {', '.join(self.endpoints)}")
        if len(names) > 1:
            self.close()
            raise TurretdError(f"several daemons answer ({', '.join(names)}): choose one with --name")
        return names[0]

    def request(self, verb: str, payload: dict | None = None, timeout: float = 5.0) -> dict:
        body = json.dumps(payload or {}).encode()
        for reply in self.session.get(f"turret/{self.name}/cmd/{verb}", payload=body, timeout=timeout):
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_bytes())
            err = reply.err.payload.to_bytes()
            if err != b"Timeout":   # Zenoh's own: a router's query timed out on the way (a link down)
                raise TurretdError(f"{verb}: error reply {err!r}")
        raise TurretdError(f"{verb}: no reply from turret {self.name!r} within {timeout:g} s: the link to it "
                           f"may be down (the command may still have been applied: ask status)"
                           + (f", or user {self.user!r} may not be allowed to {verb} (access control drops "
                              f"what it denies)" if self.user else ""))

    def subscribe(self, key: str, callback):
        return self.session.declare_subscriber(f"turret/{self.name}/{key}", callback)

    def close(self) -> None:
        if self.session is not None:
            self.session.close()
            self.session = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
