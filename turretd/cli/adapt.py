"""``turretd adapt``: a payload change mid-run, fixed gains beside the online inertia adaptation."""

from __future__ import annotations

import json

import click

from .options import ANGLE, DURATION, set_option, set_overrides


@click.command("adapt")
@click.option("--offline", is_flag=True, help="on the simulator, in this process, in simulated time (the only mode)")
@click.option("--turret", default="geared-50kg", show_default=True, help="turret preset or file")
@click.option("--axis", default="all", show_default=True, help="an axis, or all")
@click.option("--payload-scale", "scale", type=click.FloatRange(0, 10, min_open=True), default=1.5,
              show_default=True, help="the load inertia after the change, times the configured")
@click.option("--amplitude", type=ANGLE, default="10deg", show_default=True, help="each move's size (out and back)")
@click.option("--moves-before", type=click.IntRange(1, 100), default=3, show_default=True)
@click.option("--moves-after", type=click.IntRange(1, 100), default=5, show_default=True)
@click.option("--interval", type=DURATION, default="1.5s", show_default=True, help="time from one move's start to the next")
@click.option("--settling-band-rad", "band_rad", type=ANGLE, default="0.1mrad", show_default=True)
@set_option
@click.option("--json", "as_json", is_flag=True, help="print one JSON object on stdout")
def adapt_cmd(offline, turret, axis, scale, amplitude, moves_before, moves_after, interval, band_rad, sets, as_json):
    """Moves out and back through the reference generator; after --moves-before of them the
    plant's load inertia is scaled by --payload-scale, unannounced. Run twice in the same
    process from the same seed: the controller as configured (fixed gains) and with
    control.inertia_adaptation on (online inertia estimate scaling the rate loop, the
    acceleration feed-forward and the drive's acceleration limit)."""
    if not offline:
        raise click.UsageError("adapt runs --offline only (on a live turret, set "
                               "axes.A.control.inertia_adaptation.enabled in the turret file)")
    from ..analysis.payload import PayloadSpec, payload_report
    from ..config.load import load_turret
    from ..config.overrides import override_turret
    cfg = override_turret(load_turret(turret), set_overrides(sets))
    axes = tuple(cfg.axes) if axis == "all" else (axis,)
    try:
        spec = PayloadSpec(axes, amplitude, scale, moves_before, moves_after, interval, band_rad)
        out = payload_report(cfg, spec)
    except ValueError as err:
        raise click.ClickException(str(err)) from err
    if as_json:
        click.echo(json.dumps(out))
        return
    f = lambda v, fmt="{:.3f}": "—" if v is None else fmt.format(v)   # noqa: E731
    click.echo(f"turret {cfg.name}: load inertia x{scale:g} after move {moves_before}, moves of "
               f"{abs(amplitude):.4g} rad every {interval:g} s, band ±{band_rad * 1e3:g} mrad")
    for name, a in out["axes"].items():
        click.echo(f"axis {name}: inertia {a['inertia_before_kg_m2']:.4g} -> {a['inertia_after_kg_m2']:.4g} kg·m²")
        click.echo(f"  {'move':>4} {'payload':>7} | {'fixed: settle [s]':>17} {'overshoot [mrad]':>16} | "
                   f"{'adaptive: settle [s]':>20} {'overshoot [mrad]':>16} {'Ĵ [kg·m²]':>10}")
        for k, (m0, m1) in enumerate(zip(a["fixed"]["moves"], a["adaptive"]["moves"])):
            click.echo(f"  {k + 1:>4} {m0['payload_scale']:>7g} | {f(m0['settling_time_s']):>17} "
                       f"{m0['overshoot_rad'] * 1e3:>16.4f} | {f(m1['settling_time_s']):>20} "
                       f"{m1['overshoot_rad'] * 1e3:>16.4f} {f(m1['inertia_estimate_kg_m2'], '{:.4g}'):>10}")
        for which in ("fixed", "adaptive"):
            s = a[which]
            click.echo(f"  {which}: nominal settling {f(s['nominal_settling_s'])} s; after the change worst "
                       f"{f(s['after_settling_max_s'])} s ({f(s['after_settling_max_ratio'], '{:.2f}')}x), "
                       f"from the second move {f(s['after_settling_max_from_second_s'])} s "
                       f"({f(s['after_settling_max_from_second_ratio'], '{:.2f}')}x); overshoot ≤ "
                       f"{s['after_overshoot_max_pct']:.3f} %")
