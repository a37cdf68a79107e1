"""A ship's worth of turrets on one machine (issue 13), for the fleet test and benchmark:
hosts as network namespaces (:mod:`.ship_net`), on each a Zenoh router (``turretd router``)
linked to the others over mutual TLS, with user/password authentication and the access table
on every router; turrets (a simulator and a daemon each) connected to their host's router;
consoles (``turretd console``, the CLI) connected to theirs. Every process is a real one of
the project's commands, started and stopped here.

The users: ``alice`` operates every turret, ``carol`` operates the first turret only and
observes the others, ``bob`` observes; each daemon is ``turret-<name>``; each router
``router-h<k>`` (its certificate's common name too).
"""

from __future__ import annotations

import json
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from ..config.load import config_dir
from .ship_net import ShipNet, make_tls

CLI = [sys.executable, "-m", "turretd.cli.main"]
LOCAL = "tcp/127.0.0.1:7446"     # every host's router, for that host's daemons and consoles
LINK_PORT = 7447                 # the routers' TLS port on the ship network
USERS = {"alice": "alice-pw", "bob": "bob-pw", "carol": "carol-pw"}


def _toml(v) -> str:
    return json.dumps(v)   # strings and lists of strings: the same in TOML


class Fleet:
    def __init__(self, net: ShipNet, directory, turrets: dict[str, int], lost_after_s: float | None = None,
                 action: str = "hold", record: bool = True, state_rate_hz: float | None = None,
                 router_nice: int = 0):
        """``turrets``: {name: host index}. ``router_nice``: the routers' nice value (as a unit's
        ``Nice=`` would set it)."""
        self.net, self.dir, self.turrets = net, Path(directory), dict(turrets)
        self.procs: list[subprocess.Popen] = []
        self.daemons: dict[str, subprocess.Popen] = {}
        self.dir.mkdir(parents=True, exist_ok=True)
        n = len(net.hosts)
        self.routers = [f"router-h{k}" for k in range(n)]
        users = {**USERS, **{r: f"{r}-pw" for r in self.routers},
                 **{f"turret-{t}": f"turret-{t}-pw" for t in turrets}}
        (self.dir / "users.txt").write_text("".join(f"{u}:{p}\n" for u, p in users.items()))
        for u, p in users.items():
            (self.dir / f"{u}.pw").write_text(p + "\n")
        self.tls = make_tls(self.dir / "tls", {r: net.address(k) for k, r in enumerate(self.routers)})
        first = next(iter(turrets))
        self.first = first
        for k, r in enumerate(self.routers):
            tls = self.tls[r]
            (self.dir / f"{r}.toml").write_text("\n".join([
                f"listen = {_toml([LOCAL, f'tls/{net.address(k)}:{LINK_PORT}'])}",
                f"connect = {_toml([f'tls/{net.address(j)}:{LINK_PORT}' for j in range(k)])}",
                "allow_non_loopback = true",
                f"user = {_toml(r)}", f"password_file = {_toml(str(self.dir / f'{r}.pw'))}",
                "[tls]", *(f"{key} = {_toml(val)}" for key, val in tls.items()),
                "[access]", f"users_file = {_toml(str(self.dir / 'users.txt'))}",
                'operators = ["alice"]', 'observers = ["bob"]',
                "turrets = { " + ", ".join(f'{t} = "turret-{t}"' for t in turrets) + " }",
                f"cert_common_names_routers = {_toml(self.routers)}",
                f"turret_operators = {{ {first} = [\"carol\"] }}", ""]))
        text = (config_dir() / "hil.toml").read_text().replace(
            'turret = "geared-50kg"', f'turret = "{config_dir() / "turrets" / "geared-50kg.toml"}"')
        text = text.replace('inject_listen = { host = "127.0.0.1", port = 54709 }', "")
        # several real-time processes a turret on two cores: the staleness checks get 1 s (they
        # are tested in simulated time; here a starved process must not latch a stale stream)
        text = text.replace("stale_after_s = 0.15", "stale_after_s = 1.0\nfeedback_stale_after_s = 1.0")
        self.config = self.dir / "turret.toml"
        self.config.write_text(text)
        self.lost_after_s, self.action, self.record = lost_after_s, action, record
        self.state_rate_hz = state_rate_hz
        self.router_nice = router_nice

    # -- processes -------------------------------------------------------------------------
    def popen(self, k: int, argv: list[str], env: dict | None = None, **kw) -> subprocess.Popen:
        import os
        p = subprocess.Popen(self.net.argv(k, argv), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env={**os.environ, **(env or {})}, **kw)
        self.procs.append(p)
        return p

    def start(self, ready_timeout_s: float = 120.0) -> None:
        from .hil_demo import wait_until_ready
        for k, r in enumerate(self.routers):
            nice = ["nice", "-n", str(self.router_nice)] if self.router_nice else []
            p = self.popen(k, [*nice, *CLI, "router", "--config", str(self.dir / f"{r}.toml")])
            wait_until_ready(p, 60)
        for j, (name, k) in enumerate(self.turrets.items()):
            env = {"TURRETD__ZENOH__NAME": name, "TURRETD__ZENOH__CONNECT": json.dumps([LOCAL]),
                   "TURRETD__ZENOH__LISTEN": "[]", "TURRETD__ZENOH__USER": f"turret-{name}",
                   "TURRETD__ZENOH__PASSWORD_FILE": str(self.dir / f"turret-{name}.pw"),
                   "TURRETD__RECORDING__DIRECTORY": str(self.dir / f"rec-{name}")}
            if self.lost_after_s is not None:
                env["TURRETD__ZENOH__CONSOLE_LINK__LOST_AFTER_S"] = str(self.lost_after_s)
                env["TURRETD__ZENOH__CONSOLE_LINK__ACTION"] = self.action
            if self.state_rate_hz is not None:
                env["TURRETD__ZENOH__STATE_RATE_HZ"] = str(self.state_rate_hz)
            port = str(47100 + j)   # each host's loopback is its own: ports only differ on one host
            sim = self.popen(k, [*CLI, "sim", "--config", str(self.config), "--port", port, "--realtime"], env=env)
            wait_until_ready(sim, 90)
            d = self.popen(k, [*CLI, "run", "--config", str(self.config), "--port", port,
                               *([] if self.record else ["--no-record"])], env=env, start_new_session=True)
            self.daemons[name] = d
        end = time.monotonic() + ready_timeout_s
        want = sorted(self.turrets)
        seen: list[str] = []
        while time.monotonic() < end:
            for name, d in self.daemons.items():
                if d.poll() is not None:
                    raise RuntimeError(f"daemon {name} exited: {d.stderr.read()[-2000:]}")
            for k in range(len(self.net.hosts)):   # every host reaches every turret
                r = self.cli(k, "alice", "list", "--json", timeout=30)
                seen = json.loads(r.stdout)["turrets"] if r.returncode == 0 else []
                if seen != want:
                    break
            if seen == want:
                return
            time.sleep(0.5)
        raise RuntimeError(f"turrets alive across the routers: {seen}, expected {want}")

    def cli(self, k: int, user: str | None, *args: str, timeout: float = 60,
            password: str | None = None) -> subprocess.CompletedProcess:
        """A CLI command on host ``k`` as ``user`` (None: no credentials), through its router."""
        creds = []
        if user is not None:
            pw = self.dir / f"{user}.pw"
            if password is not None:
                pw = self.dir / f"{user}.wrong.pw"
                pw.write_text(password + "\n")
            creds = ["--user", user, "--password-file", str(pw)]
        return subprocess.run(self.net.argv(k, [*CLI, *args, "--endpoint", LOCAL, *creds]), capture_output=True,
                              text=True, timeout=timeout)

    def console(self, k: int, user: str, turret: str, duration_s: float | None = None,
                attach: bool = True) -> "ConsoleProc":
        args = [*CLI, "console", "--json", "--turret", turret, "--endpoint", LOCAL, "--user", user,
                "--password-file", str(self.dir / f"{user}.pw"), *([] if attach else ["--no-attach"]),
                *(["--duration", str(duration_s)] if duration_s is not None else [])]
        return ConsoleProc(self.popen(k, args))

    def stop(self) -> None:
        for p in reversed(self.procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in reversed(self.procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()

    def recordings(self, name: str) -> list[Path]:
        return sorted((self.dir / f"rec-{name}").glob("*.mcap"))


class ConsoleProc:
    """A running ``turretd console --json``: its lines as they come, stamped with this process's
    monotonic clock."""

    def __init__(self, proc: subprocess.Popen):
        self.proc = proc
        self.lines: queue.Queue = queue.Queue()
        self.events: list[tuple[float, dict]] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            try:
                ev = json.loads(line)
            except ValueError:
                continue
            item = (time.monotonic(), ev)
            self.events.append(item)
            self.lines.put(item)
        self.lines.put(None)   # it has exited: no event will come

    @property
    def exited(self) -> bool:
        return self.proc.poll() is not None

    def wait_for(self, event: str, timeout_s: float) -> tuple[float, dict] | None:
        end = time.monotonic() + timeout_s
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return None
            try:
                item = self.lines.get(timeout=left)
            except queue.Empty:
                return None
            if item is None:   # exited: none will come (and none for the next wait either)
                self.lines.put(None)
                return None
            t, ev = item
            if ev.get("event") == event:
                return t, ev

    def finish(self, timeout_s: float = 30) -> dict:
        """Stop it (SIGTERM: it prints its summary) and return the summary."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        time.sleep(0.2)
        for _, ev in reversed(self.events):
            if ev.get("event") == "summary":
                return ev
        return {"error": f"no summary (exit {self.proc.returncode}): {self.proc.stderr.read()[-2000:]}"}
