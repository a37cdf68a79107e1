"""``turretd campaign``: every injected fault against a moving turret, in a table; and
``turretd fault-table``: the table of every fault the daemon latches (docs/faults.md)."""

from __future__ import annotations

import json

import click


def _ms(x):
    return "—" if x is None else f"{x:.0f}"


def _yn(x):
    return "—" if x is None else ("yes" if x else "NO")


@click.command("campaign")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="HIL configuration whose turret, loop and simulator levels to use "
                   "(default: configs/hil.toml)")
@click.option("--only", multiple=True, help="run the scenarios whose name contains this")
@click.option("--json", "as_json", is_flag=True, help='print {"results": [...], ...} as one JSON object')
def campaign_cmd(config_path, only, as_json):
    """Inject every kind of fault into the simulated devices (or stop the daemon) while both
    axes move, one scenario at a time in simulated time, and report what the daemon did.
    Exit 1 unless every fault was detected and left the motor safe."""
    from ..campaign import run_campaign
    from ..config.load import config_dir, load_hil
    r = run_campaign(load_hil(config_path or str(config_dir() / "hil.toml")), list(only))
    if as_json:
        click.echo(json.dumps(r, default=float))
    else:
        click.echo(f"{'fault':<40}{'detected':>9}{'ms':>6}{'bound':>7}  {'safe':<5}{'off ms':>8}"
                   f"{'rec':>5}  detected by / action")
        for x in r["results"]:
            off = max(x["output_off_ms"].values()) if x.get("output_off_ms") else None
            rest = ", ".join(f"{k} rests {v:+.3f} rad after" for k, v in x["moved_after_detection_rad"].items())
            click.echo(f"{x['fault']:<40}{_yn(x['detected']):>9}{_ms(x['detection_ms']):>6}"
                       f"{_ms(x.get('bound_ms')):>7}  {_yn(x['motor_safe']):<5}{_ms(off):>8}"
                       f"{_yn(x['recorded']):>5}  {x['detected_by']}; {x['action']}"
                       + (f"; {rest}" if rest else ""))
        click.echo(f"all detected: {_yn(r['all_detected'])}; all motor-safe: {_yn(r['all_motor_safe'])}; "
                   f"all within their bound: {_yn(r['all_within_bound'])}")
    if not (r["all_detected"] and r["all_motor_safe"] and r["all_within_bound"]):
        raise SystemExit(1)


@click.command("fault-table")
def fault_table_cmd():
    """Print the table of every fault (the Markdown of docs/faults.md)."""
    from ..daemon.faults import markdown
    click.echo(markdown(), nl=False)
