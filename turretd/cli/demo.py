"""``turretd demo``: the main job on the built-in simulator, hardware-in-the-loop."""

from __future__ import annotations

import json

import click

from ..config.load import config_dir
from ..report import fmt


@click.command("demo")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="HIL configuration (default: configs/hil.toml)")
@click.option("--lockstep", is_flag=True, help="deterministic: the simulator advances one period per SYNC")
@click.option("--timeout", "timeout_s", type=float, default=120.0, show_default=True,
              help="give up after this many seconds")
@click.option("--record-dir", type=click.Path(file_okay=False), default=None,
              help="record the run (MCAP) into this directory")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
def demo_cmd(config_path, lockstep, timeout_s, record_dir, as_json):
    """Start the simulator and the daemon as two processes on a cross-process virtual CAN bus,
    step both axes, print the metrics, and stop both."""
    from ..hil_demo import run_demo
    config = config_path or str(config_dir() / "hil.toml")
    result = run_demo(config, lockstep, timeout_s, record_dir=record_dir)
    if as_json:
        click.echo(json.dumps(result, default=float))
        return
    from .hil import summary
    click.echo(result["simulator"]["ready"])
    click.echo(summary(result))
    click.echo(result["simulator"]["stopped"])
    names = list(result["axes"])
    keys = [("overshoot_pct", "overshoot [%]"), ("peak_time_s", "peak time [s]"),
            ("rise_time_s", "rise time [s]"), ("settling_time_s", "settling time [s]"),
            ("steady_state_error", "steady-state error [rad]"), ("iae", "IAE [rad·s]")]
    click.echo(f"{'metric':<28}" + "".join(f"{n:>14}" for n in names))
    for key, label in keys:
        click.echo(f"{label:<28}" + "".join(f"{fmt(result['axes'][n].get(key)):>14}" for n in names))
