"""``turretd identify``: an axis's inertia and friction from an excitation under its rate loop."""

from __future__ import annotations

import json
import sys

import click

from ..errors import TurretdError
from .client import _client, client_options
from .options import DURATION, set_option, set_overrides


@click.command("identify")
@click.option("--offline", is_flag=True, help="on the simulator, in this process, in simulated time (default: "
                                             "through the running daemon, on an enabled axis holding still)")
@click.option("--turret", default="geared-50kg", show_default=True, help="offline: turret preset or file")
@click.option("--axis", required=True, help="the axis to identify")
@click.option("--duration", type=DURATION, default="10s", show_default=True, help="length of the excitation")
@click.option("--sweep-rate", "sweep_rate", type=float, default=0.5, show_default=True,
              help="the slow sine's rate amplitude [rad/s]")
@click.option("--multisine-rate", "multisine_rate", type=float, default=0.15, show_default=True,
              help="the multisine's total rate amplitude [rad/s]")
@click.option("--seed", type=int, default=1, show_default=True, help="the multisine's phases")
@click.option("--resonance-search", "resonance_s", type=DURATION, default="6s", show_default=True,
              help="length of the resonance search before the main excitation (0s: none)")
@set_option
@client_options(turret_alias=False)
@click.option("--json", "as_json", is_flag=True, help="print one JSON object on stdout")
@click.option("--plot", type=click.Path(dir_okay=False), default=None,
              help="save the Bode plot (measured and fitted) and the coherence as a PNG")
@click.option("--model", "model_path", type=click.Path(dir_okay=False), default=None,
              help="write the identified mechanics as TOML (the turret file's [axes.A.mechanics] keys)")
def identify_cmd(offline, turret, axis, duration, sweep_rate, multisine_rate, seed, resonance_s, sets, endpoints, name,
                 user, password_file, as_json, plot, model_path):
    """Excite the axis under its rate loop (a slow sine plus a 2.5-40 Hz multisine, within
    its travel), then fit its inertia, viscous and Coulomb friction and unbalance (least
    squares on the torque balance) and measure its frequency response from current to rate
    with coherence. ``configured`` and ``relative_error`` compare with the turret file (on
    the simulator, the truth; live, the daemon's configuration).

    Live (without ``--offline``), the daemon runs the excitations in its loop on the enabled
    axis, from where it holds, to the side with more travel, inside its limits and an
    envelope; any fault, limit, ``stop`` or ``disable`` aborts them (the axis then holds).
    The fit runs here, with the same code as offline."""
    from ..analysis.identify import IdentifySpec, bode_plot, model_toml, run_identify
    if offline and (endpoints or name or user or password_file):
        raise click.UsageError("--endpoint, --name, --user and --password-file are for the live daemon "
                               "(leave out --offline)")
    if not offline and sets:
        raise click.UsageError("--set changes the offline turret; the live daemon runs its own configuration")
    try:
        spec = IdentifySpec(axis, duration, sweep_rate, 0.25, multisine_rate, seed, resonance_s=resonance_s)
    except ValueError as err:
        raise click.ClickException(str(err)) from err
    if offline:
        from ..config.load import load_turret
        from ..config.overrides import override_turret
        cfg = override_turret(load_turret(turret), set_overrides(sets))
        if axis not in cfg.axes:
            raise click.BadParameter(f"turret {cfg.name!r} has no axis {axis!r}; it has {', '.join(cfg.axes)}",
                                     param_hint="--axis")
        try:
            result = run_identify(cfg, spec)
        except (ValueError, RuntimeError) as err:
            raise click.ClickException(str(err)) from err
    else:
        from .live_tuning import live_identify
        try:
            with _client(endpoints, name, user, password_file) as c:
                result, cfg = live_identify(c, axis, spec, not as_json)
        except TurretdError as err:   # no daemon, no reply: as the other client commands
            click.echo(f"turretd: error: {err}", err=True)
            sys.exit(2)
        except (ValueError, RuntimeError, ArithmeticError) as err:
            raise click.ClickException(str(err)) from err
    try:
        if plot:
            bode_plot(result, plot)
        if model_path:
            with open(model_path, "w") as f:
                f.write(model_toml(result, cfg))
    except OSError as err:
        raise click.ClickException(f"cannot write {err.filename or plot or model_path}: {err.strerror}") from err
    d = {**result.as_dict(), "mode": "offline" if offline else "live"}
    if as_json:
        click.echo(json.dumps(d))
        return
    search = f" after a {resonance_s:g} s resonance search" if resonance_s else ""
    click.echo(f"{'' if offline else 'live: '}turret {d['turret']}, axis {axis}: {duration:g} s of motion over "
               f"[{d['travel_rad'][0]:.3f}, {d['travel_rad'][1]:.3f}] rad{search}")
    click.echo(f"{'':<26}{'identified':>12}{'± 1σ':>10}{'configured':>12}{'error':>9}")
    for key, label in (("inertia_kg_m2", "inertia [kg·m²]"), ("viscous_n_m_s_rad", "viscous [N·m·s/rad]"),
                       ("coulomb_n_m", "Coulomb [N·m]"), ("unbalance_n_m", "unbalance [N·m]")):
        err = d["relative_error"][key]
        click.echo(f"{label:<26}{d[key]:>12.4g}{d['stderr'][key]:>10.2g}{d['configured'][key]:>12.4g}"
                   f"{'' if err is None else f'{err * 100:>8.1f}%'}")
    click.echo(f"coherence ≥ {d['coherence_min']:.3f} over {d['band_hz'][0]:g}-{d['band_hz'][1]:g} Hz")
    r = d["resonance"]
    if r is not None:
        band = f"{r['band_hz'][0]:g}-{r['band_hz'][1]:g} Hz"
        if r["resonance_hz"] is None:
            click.echo(f"resonance: none over {band} (largest gain over the rigid body {r['peak_ratio']:.2f}x)")
        else:
            se = "" if r["resonance_stderr_hz"] is None else f" ± {r['resonance_stderr_hz']:.2g}"
            click.echo(f"resonance: {r['resonance_hz']:.2f}{se} Hz, damping ratio {r['damping_ratio']:.3g} "
                       f"({r['peak_ratio']:.1f}x the rigid body's gain there; searched over {band})")
        truth = d.get("configured_resonance")
        if truth:
            click.echo(f"configured: {truth['resonance_hz']:.2f} Hz, damping ratio {truth['damping_ratio']:.3g}")
