"""Several hosts on one machine, for the fleet's tests and benchmark (issue 13): each host a
Linux network namespace with its own loopback and one interface on a "ship network" (a bridge
in a namespace of its own, joined by a veth pair per host). Addresses exist inside those
namespaces only: no traffic leaves the machine. A host's link is cut and restored at the
bridge's side of its veth pair, as a cable pulled at the switch.

Needs root (CAP_SYS_ADMIN, CAP_NET_ADMIN) and ``ip`` (iproute2); :func:`unavailable` says
why not where it cannot. ``tc … netem`` (delay, loss) is used where the kernel has it:
:func:`netem_unavailable`.
"""

from __future__ import annotations

import os
import shutil
import subprocess

SUBNET = "10.213.7"     # the ship network: host k is SUBNET.(k + 1)/24


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=20)


def unavailable() -> str | None:
    """Why network namespaces cannot be made here, or None."""
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    if os.geteuid() != 0:
        return "network namespaces need root"
    probe = f"tdprobe{os.getpid()}"
    r = _ip("netns", "add", probe, check=False)
    if r.returncode != 0:
        return f"`ip netns add` failed: {r.stderr.strip()}"
    try:   # everything a ShipNet needs: a bridge, a veth pair, a process inside
        for what, args in (("a bridge", ["-n", probe, "link", "add", "br0", "type", "bridge"]),
                           ("a veth pair", ["-n", probe, "link", "add", "a0", "type", "veth", "peer", "name", "b0"]),
                           ("a process in it", ["netns", "exec", probe, "true"])):
            r = _ip(*args, check=False)
            if r.returncode != 0:
                return f"a network namespace without {what}: {r.stderr.strip() or r.returncode}"
    finally:
        _ip("netns", "del", probe, check=False)
    return None


class ShipNet:
    def __init__(self, n_hosts: int, tag: str | None = None):
        self.tag = tag or f"td{os.getpid() % 100000}"
        self.ship = f"{self.tag}-ship"
        self.hosts = [f"{self.tag}-h{k}" for k in range(n_hosts)]
        self._made: list[str] = []
        try:
            self._build()
        except Exception:
            self.close()
            raise

    def _build(self) -> None:
        _ip("netns", "add", self.ship)
        self._made.append(self.ship)
        _ip("-n", self.ship, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.ship, "link", "set", "br0", "up")
        for k, ns in enumerate(self.hosts):
            _ip("netns", "add", ns)
            self._made.append(ns)
            _ip("-n", ns, "link", "set", "lo", "up")
            # made in the host, its peer moved to the ship: the names live in their namespaces only
            _ip("-n", ns, "link", "add", "eth0", "type", "veth", "peer", "name", self.port(k))
            _ip("-n", ns, "link", "set", self.port(k), "netns", self.ship)
            _ip("-n", self.ship, "link", "set", self.port(k), "master", "br0")
            _ip("-n", self.ship, "link", "set", self.port(k), "up")
            _ip("-n", ns, "addr", "add", f"{self.address(k)}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")

    @staticmethod
    def port(k: int) -> str:
        return f"h{k}"

    @staticmethod
    def address(k: int) -> str:
        return f"{SUBNET}.{k + 1}"

    def argv(self, k: int, argv: list[str]) -> list[str]:
        """``argv`` run on host ``k`` (``ip netns exec`` execs it: signals reach it directly)."""
        return ["ip", "netns", "exec", self.hosts[k], *argv]

    def sysctl(self, key: str, value: str) -> None:
        """A kernel setting on every host (per network namespace: net.ipv4.tcp_retries2, say)."""
        for ns in self.hosts:
            subprocess.run(["ip", "netns", "exec", ns, "sysctl", "-q", "-w", f"{key}={value}"], check=True,
                           capture_output=True, timeout=20)

    def cut(self, k: int) -> None:
        """Host ``k`` off the ship network (its port on the bridge down)."""
        _ip("-n", self.ship, "link", "set", self.port(k), "down")

    def restore(self, k: int) -> None:
        _ip("-n", self.ship, "link", "set", self.port(k), "up")

    def close(self) -> None:
        for ns in reversed(self._made):
            _ip("netns", "del", ns, check=False)
        self._made.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def netem_unavailable(net: ShipNet) -> str | None:
    """Why ``tc qdisc … netem`` cannot be used on the ship network here, or None."""
    if shutil.which("tc") is None:
        return "no `tc` command"
    r = subprocess.run(["tc", "-n", net.ship, "qdisc", "add", "dev", net.port(0), "root", "netem", "delay", "1ms"],
                       capture_output=True, text=True, timeout=20)
    if r.returncode != 0:
        return f"tc netem: {r.stderr.strip()} (this kernel has no sch_netem)"
    subprocess.run(["tc", "-n", net.ship, "qdisc", "del", "dev", net.port(0), "root"], capture_output=True, timeout=20)
    return None


def make_tls(directory, routers: dict[str, str]) -> dict[str, dict[str, str]]:
    """A CA and, for every router ``{common name: IP address}``, a certificate (its
    subjectAltName the address, for server and client use) and key, made with ``openssl``:
    ``{name: {"ca", "certificate", "private_key"}}``."""
    from pathlib import Path
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)

    def ssl(*args: str) -> None:
        subprocess.run(["openssl", *args], check=True, capture_output=True, timeout=60)
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    ssl("req", "-x509", *ec, "-keyout", str(d / "ca.key"), "-out", str(d / "ca.crt"), "-days", "2",
        "-subj", "/CN=turretd-ship-ca")
    out = {}
    for name, addr in routers.items():
        (d / f"{name}.ext").write_text(f"subjectAltName=IP:{addr}\nbasicConstraints=CA:FALSE\n"
                                       f"keyUsage=digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n")
        ssl("req", *ec, "-keyout", str(d / f"{name}.key"), "-out", str(d / f"{name}.csr"), "-subj", f"/CN={name}")
        ssl("x509", "-req", "-in", str(d / f"{name}.csr"), "-CA", str(d / "ca.crt"), "-CAkey", str(d / "ca.key"),
            "-CAcreateserial", "-out", str(d / f"{name}.crt"), "-days", "2", "-extfile", str(d / f"{name}.ext"))
        out[name] = {"ca": str(d / "ca.crt"), "certificate": str(d / f"{name}.crt"),
                     "private_key": str(d / f"{name}.key")}
    return out
