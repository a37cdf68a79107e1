"""``turretd router``: a Zenoh router for one host, the point its daemons and consoles meet
and its link to the other hosts' routers (issue 13). Zenoh's own router (``mode = "router"``
through the Python API), not a broker of ours: scouting off, every endpoint explicit, the
access table of the daemon's kind (``acl_rules``) and Zenoh's TLS settings in ``extra``."""

from __future__ import annotations

import json
import sys


import click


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


