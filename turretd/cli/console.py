"""``turretd console``: an operator's console attached to one turret (issue 13).

It attaches (a heartbeat on ``turret/<name>/console/<id>`` every 0.1 s, a delete there when
it leaves: the turret takes its ``zenoh.console_link`` safe action once no attached console
has been heard for the configured time), follows every axis's state, and says at once when the link goes quiet and
when it is back: a line ``link lost`` after ``--quiet-after`` without a state sample, a line
``link back`` with the outage's length at the first sample after it. Zenoh brings the session
back by itself (the client reconnects to its router, the routers to each other). At the end
(``--duration``, or Ctrl-C) a summary: samples per axis, cycles missing between them (the
daemon's cycle count; at its full state rate every cycle is published), the outages.
``--json``: one JSON object a line, for scripts and the fleet benchmark.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import threading
import time
import uuid

import click
import msgspec

from ..errors import TurretdError
from .client import _client, client_options


class _Seq(msgspec.Struct):
    """What the console needs of every state sample (the rest is decoded once a second)."""
    axis: str
    cycle: int = 0


_decode_seq = msgspec.json.Decoder(_Seq).decode


class _Follow:
    """Per axis: samples, the last cycle, the cycles missing between samples. At 1 kHz an
    axis, the callback decodes two fields only: a console that falls behind reports a lost
    link late."""

    def __init__(self):
        self.lock = threading.Lock()
        self.samples: dict[str, int] = {}
        self.last_cycle: dict[str, int] = {}
        self.missing: dict[str, int] = {}
        self.last_rx = None
        self.latest: dict[str, dict] = {}

    def on_state(self, sample) -> None:
        raw = sample.payload.to_bytes()
        d = _decode_seq(raw)
        now = time.monotonic()
        with self.lock:
            a = d.axis
            self.samples[a] = self.samples.get(a, 0) + 1
            last = self.last_cycle.get(a)
            cyc = d.cycle
            if last is not None and cyc > last + 1:
                self.missing[a] = self.missing.get(a, 0) + cyc - last - 1
            self.last_cycle[a] = cyc
            self.missing.setdefault(a, 0)
            self.last_rx = now
            self.latest[a] = raw


@click.command("console", help="Attach to a turret: follow its axes, report link loss and return "
                                "(the turret's console_link safe action counts attached consoles).")
@client_options
@click.option("--duration", type=float, default=None, help="leave after this many seconds (default: Ctrl-C)")
@click.option("--quiet-after", type=float, default=0.3, show_default=True,
              help="seconds without a state sample that count as the link lost")
@click.option("--no-attach", is_flag=True, help="follow only: send no heartbeat")
@click.option("--json", "as_json", is_flag=True, help="JSON lines")
def console_cmd(endpoints, name, user, password_file, duration, quiet_after, no_attach, as_json):
    def say(obj: dict, text: str) -> None:
        click.echo(json.dumps(obj) if as_json else text)
        sys.stdout.flush()

    try:
        c = _client(endpoints, name, user, password_file)
    except TurretdError as err:
        click.echo(f"turretd: error: {err}", err=True)
        sys.exit(2)
    from ..signals import stop_on_signals
    stop = stop_on_signals()   # SIGINT and SIGTERM end it with its summary, not an exception
    f = _Follow()
    beat_pub = None
    t0 = time.monotonic()
    outages: list[float] = []
    try:
        sub = c.subscribe("*/state", f.on_state)
        stop_beat = threading.Event()
        if not no_attach:
            import zenoh

            from ..telemetry.console_link import BEAT_S
            cid = f"{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
            beat_pub = c.session.declare_publisher(f"turret/{c.name}/console/{cid}",
                                                congestion_control=zenoh.CongestionControl.DROP)

            def beat():
                # Only while this console sees the turret: a console that has gone blind (its
                # state stream silent, a one-way link) must not hold the turret from its action.
                while not stop_beat.wait(BEAT_S):
                    with f.lock:
                        seeing = f.last_rx is not None and time.monotonic() - f.last_rx <= quiet_after
                    if seeing:
                        try:
                            beat_pub.put(b"{}")
                        except Exception as err:
                            click.echo(f"turretd: console: heartbeat failed: {err}", err=True)
            beater = threading.Thread(target=beat, daemon=True)
            beater.start()
        say({"event": "attached" if beat_pub else "following", "turret": c.name, "t_s": 0.0},
            f"console: {'attached to' if beat_pub else 'following'} turret {c.name}")
        lost_at = None
        next_line = t0 + 1.0
        check_at = t0 + 2.0 if beat_pub is not None else None   # does the turret hear us?
        while (duration is None or time.monotonic() - t0 < duration) and not stop.wait(0.02):
            now = time.monotonic()
            with f.lock:
                last = f.last_rx
            if last is not None and lost_at is None and now - last > quiet_after:
                lost_at = last
                say({"event": "link_lost", "t_s": round(now - t0, 3), "quiet_s": round(now - last, 3)},
                    f"console: link to {c.name} lost (no state for {now - last:.2f} s)")
            elif lost_at is not None and last is not None and last > lost_at:
                outages.append(last - lost_at)
                say({"event": "link_back", "t_s": round(now - t0, 3), "outage_s": round(last - lost_at, 3)},
                    f"console: link to {c.name} back after {last - lost_at:.2f} s")
                lost_at = None
            if check_at is not None and now >= check_at:
                check_at = None
                try:
                    heard = c.request("status", timeout=5.0).get("consoles", {}).get("attached", 0)
                except TurretdError:
                    heard = None
                if not heard:
                    say({"event": "not_heard", "t_s": round(now - t0, 3)},
                        f"console: turret {c.name} does not hear this console (user {c.user!r} may not "
                        f"operate it): its console_link safe action does not count this console")
            if now >= next_line and not as_json:
                next_line += 1.0
                with f.lock:
                    latest = {a: json.loads(raw) for a, raw in f.latest.items()}
                parts = [f"{a} {d['state']} {d['position_rad']:+.5f} rad" for a, d in sorted(latest.items())]
                click.echo(f"console: {c.name}: " + ("; ".join(parts) or "no state yet"))
        sub.undeclare()
    finally:
        if beat_pub is not None:
            stop_beat.set()
            beater.join(timeout=1.0)   # no beat after the leave
            try:   # the leave, at once (else the turret counts it gone after its heartbeat stops)
                beat_pub.delete()
                beat_pub.undeclare()
            except Exception:
                pass
        c.close()
    with f.lock:
        summary = {"event": "summary", "turret": c.name, "t_s": round(time.monotonic() - t0, 3),
                   "samples": dict(f.samples), "missing_cycles": dict(f.missing),
                   "outages_s": [round(o, 3) for o in outages]}
    say(summary, f"console: {summary['samples']} samples, {summary['missing_cycles']} cycles missing, "
                 f"outages {summary['outages_s']} s")
    if not f.samples:
        click.echo(f"turretd: error: no state from turret {c.name}", err=True)
        sys.exit(1)
