"""``turretd router``: a Zenoh router for one host, the point its daemons and consoles meet
and its link to the other hosts' routers (issue 13). Zenoh's own router (``mode = "router"``
through the Python API), not a broker of ours: scouting off, every endpoint explicit, the
access table of the daemon's kind (``acl_rules``) and Zenoh's TLS settings in ``extra``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

RTO_MAX_PATH = Path("/proc/sys/net/ipv4/tcp_rto_max_ms")
RTO_MAX_WANTED_MS = 1000    # systemd/sysctl.d/60-turretd.conf


def link_recovery_note(endpoints: list[str], path: Path | None = None) -> str | None:
    """What to say where this router links to other hosts and TCP may be slow to resume a link
    after an outage: the kernel's retransmission back-off (net.ipv4.tcp_rto_max_ms, default
    120 s) decides when a link that was cut carries data again. None where all is well, or
    where no TCP endpoint (tcp/, tls/) leaves this machine (loopback links are never cut).
    ``path``: the kernel's setting (default :data:`RTO_MAX_PATH`)."""
    from ..config.load import endpoint_host, is_loopback
    path = RTO_MAX_PATH if path is None else path
    if all(is_loopback(endpoint_host(e)) for e in endpoints if e.split("/", 1)[0] in ("tcp", "tls")):
        return None   # no TCP link beyond this machine
    try:
        value = int(path.read_text().strip())
    except FileNotFoundError:
        return ("this kernel has no net.ipv4.tcp_rto_max_ms (it exists from Linux 6.15): after a link to another "
                "host is cut, TCP's back-off may resume it only seconds after its return")
    except (OSError, ValueError):
        return None
    if value <= RTO_MAX_WANTED_MS:
        return None
    return (f"net.ipv4.tcp_rto_max_ms is {value}: after a link to another host is cut, TCP's back-off may resume "
            f"it only seconds after its return; systemd/sysctl.d/60-turretd.conf sets {RTO_MAX_WANTED_MS} (then "
            f"restart the router)")


@click.command("router")
@click.option("--config", "config_path", required=True, type=click.Path(dir_okay=False, exists=True),
              help="the router's TOML (configs/router.toml)")
@click.option("--listen", "listen", multiple=True, help="override listen (loopback unless allow_non_loopback)")
@click.option("--connect", "connect", multiple=True, help="override connect")
def router_cmd(config_path, listen, connect):
    """Run a Zenoh router until SIGTERM or SIGINT; prints one ready line on stdout."""
    from ..config.load import ConfigError, load_router, read_password
    from ..signals import stop_on_signals
    from ..telemetry.service import zenoh_config
    try:
        cfg = load_router(config_path, list(listen) or None, list(connect) or None)
    except ConfigError as err:
        click.echo(f"turretd: error: {err}", err=True)
        sys.exit(2)
    import zenoh
    stop = stop_on_signals()
    zc = zenoh_config(cfg.listen, cfg.connect, mode="router", user=cfg.user, password=read_password(cfg.password_file),
                      access=cfg.access, extra=cfg.extra, tls=cfg.tls)
    zc.insert_json5("transport/link/tx/lease", str(int(cfg.lease_s * 1000)))
    ms = int(cfg.reconnect_s * 1000)
    zc.insert_json5("connect/retry", json.dumps({"period_init_ms": ms, "period_max_ms": ms,
                                                 "period_increase_factor": 1.0}))
    zc.insert_json5("connect/timeout_ms", str(2 * ms))
    note = link_recovery_note([*cfg.listen, *cfg.connect])
    if note:
        click.echo(f"turretd router: note: {note}", err=True)
    try:
        session = zenoh.open(zc)
    except Exception as err:
        click.echo(f"turretd: error: the router could not open ({str(err).split(' at /')[0]})", err=True)
        sys.exit(2)
    try:
        click.echo(f"turretd router: ready, listening on {', '.join(cfg.listen)}"
                   + (f", connecting to {', '.join(cfg.connect)}" if cfg.connect else ""), nl=True)
        sys.stdout.flush()
        while not stop.wait(0.5):
            pass
    finally:
        session.close()
    click.echo("turretd router: stopped")


