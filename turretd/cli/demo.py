"""``turretd demo``: the main job on the built-in simulator."""

from __future__ import annotations

import json

import click

from ..config.load import load_turret
from ..report import metrics_table, result_json
from ..steptest import StepSpec, run_step
from .options import ANGLE


@click.command("demo")
@click.option("--turret", default="geared-50kg", show_default=True, help="turret preset or TOML file")
@click.option("--amplitude", type=ANGLE, default="5deg", show_default=True, help="step on every axis")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
def demo_cmd(turret, amplitude, as_json):
    """Step every axis of the turret on the simulator and print the metrics.

    Runs offline (plant and controllers in one process, simulated time).
    """
    cfg = load_turret(turret)
    result = run_step(cfg, StepSpec(amplitude, 5.0, tuple(cfg.axes)))
    if as_json:
        out = result_json(result)
        click.echo(json.dumps({"mode": "offline", "turret": cfg.name, "axes": out["axes"]}))
    else:
        click.echo(metrics_table(result))
