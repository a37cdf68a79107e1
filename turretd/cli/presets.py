"""``turretd presets``: list the motor and turret presets."""

from __future__ import annotations

import click

from ..analysis.plant_summary import axis_summary
from ..config.load import available_presets, config_dir, load_motor, load_turret


@click.command("presets")
def presets_cmd():
    """List motor and turret presets with their key numbers."""
    click.echo(f"presets in {config_dir()}")
    click.echo("motors:")
    for name in available_presets("motors"):
        m = load_motor(name)
        click.echo(f"  {name}: R {m.resistance_ohm} Ω, ke {m.back_emf_v_s_rad} V·s/rad, "
                   f"J {m.inertia_kg_m2:g} kg·m², L {m.inductance_h:g} H, Kt {m.torque_constant_n_m_a} N·m/A")
    click.echo("turrets:")
    for name in available_presets("turrets"):
        cfg = load_turret(name)
        click.echo(f"  {name}: {cfg.description}")
        for axis_name, axis in cfg.axes.items():
            click.echo(f"    {axis_name}: {axis_summary(axis)}")
