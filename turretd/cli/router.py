"""``turretd router``: a Zenoh router for one host, the point its daemons and consoles meet
and its link to the other hosts' routers (issue 13). Zenoh's own router (``mode = "router"``
through the Python API), not a broker of ours: scouting off, every endpoint explicit, the
access table of the daemon's kind (``acl_rules``) and Zenoh's TLS settings in ``extra``."""

from __future__ import annotations

import sys


import click


@click.command("router")
@click.option("--config", "config_path", required=True, type=click.Path(dir_okay=False, exists=True),
              help="the router's TOML (configs/router.toml)")
@click.option("--listen", "listen", multiple=True, help="override listen (loopback unless allow_non_loopback)")
@click.option("--connect", "connect", multiple=True, help="override connect")
def router_cmd(config_path, listen, connect):
    """Run a Zenoh router until SIGTERM or SIGINT; prints one ready line on stdout."""
    from ..config.load import ConfigError, load_router
    from ..signals import stop_on_signals
    from ..telemetry.service import zenoh_config
    try:
        cfg = load_router(config_path, list(listen) or None, list(connect) or None)
    except ConfigError as err:
        click.echo(f"turretd: error: {err}", err=True)
        sys.exit(2)
    import zenoh
    stop = stop_on_signals()
    zc = zenoh_config(cfg.listen, cfg.connect, mode="router", access=cfg.access, extra=cfg.extra)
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


