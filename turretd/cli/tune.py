"""``turretd tune``: gains designed from the identified model, predicted and measured (offline)."""

from __future__ import annotations

import json

import click

from .options import ANGLE, DURATION, set_option, set_overrides


@click.command("tune")
@click.option("--offline", is_flag=True, help="on the simulator, in this process (the only mode so far)")
@click.option("--turret", default="geared-50kg", show_default=True, help="turret preset or file")
@click.option("--axis", required=True, help="the axis to tune")
@click.option("--amplitude", type=ANGLE, default="1deg", show_default=True, help="the checking step's and move's size")
@click.option("--settling-band-rad", "band_rad", type=ANGLE, default="0.1mrad", show_default=True,
              help="the settling band of the check")
@click.option("--duration", type=DURATION, default="3s", show_default=True, help="length of each check")
@click.option("--delay-periods", type=click.FloatRange(0, 10), default=1.0, show_default=True,
              help="dead time of the loops beyond the zero-order hold, in periods (computation, bus)")
@click.option("--rate-loop", "rate_loop", type=click.Choice(["fastest", "keep"]), default="fastest", show_default=True,
              help="fastest: design the rate loop for the most bandwidth the margins allow; keep: keep the "
                   "configured rate loop (its current noise) and design the position law on it")
@set_option
@click.option("--json", "as_json", is_flag=True, help="print one JSON object on stdout")
@click.option("--write", "toml_path", type=click.Path(dir_okay=False), default=None,
              help="write the designed gains as TOML (the turret file's [axes.A.control] keys)")
def tune_cmd(offline, turret, axis, amplitude, band_rad, duration, delay_periods, rate_loop, sets, as_json, toml_path):
    """Identify the axis (as ``turretd identify``), design its rate-loop PI and position-law
    gains for a phase margin ≥ 45° and a gain margin ≥ 8 dB at the highest bandwidths those
    allow, predict a step on the linear model, then measure a raw step and a move on the
    simulator with the designed gains and with the turret file's, in the same run. Nothing is
    applied: ``--write`` saves the gains for the turret file."""
    if not offline:
        raise click.UsageError("tune runs --offline only: the daemon has no excitation mode yet, and "
                               "nothing applies gains to a live axis")
    from ..analysis.identify import IdentifySpec, run_identify
    from ..analysis import tune as T
    from ..config.load import load_turret
    from ..config.overrides import override_turret
    cfg = override_turret(load_turret(turret), set_overrides(sets))
    if axis not in cfg.axes:
        raise click.BadParameter(f"turret {cfg.name!r} has no axis {axis!r}; it has {', '.join(cfg.axes)}",
                                 param_hint="--axis")
    if not 0 < band_rad < abs(amplitude):
        raise click.BadParameter("the band must be > 0 and below the amplitude", param_hint="--settling-band-rad")
    if cfg.axes[axis].control.structure != "cascade":
        raise click.ClickException(f"{cfg.name} {axis} runs the {cfg.axes[axis].control.structure!r} structure: "
                                   f"tune designs the cascade's rate loop and position law")
    try:
        ident = run_identify(cfg, IdentifySpec(axis))
        res = ident.resonance
        model = T.loop_model(cfg, axis, ident.inertia_kg_m2, ident.viscous_n_m_s_rad, delay_periods,
                             res.resonance_hz if res is not None else None, res.damping_ratio if res is not None else None)
        hand = T.configured_tuning(model, cfg, axis)
        # The position kP stays within what the daemon takes as a commanded kP (half the rate
        # loop's bandwidth): with the rate loop kept, that bound is the configured loop's.
        from ..daemon.validate import kp_max
        top = kp_max(cfg.axes[axis]) if rate_loop == "keep" else None
        tuned = T.tune(model, rate_gains=(hand.rate_kp, hand.rate_ki) if rate_loop == "keep" else None, kp_max=top)
        tuned_cfg = T.with_tuning(cfg, axis, tuned)
        checks = {(which, ref): T.measured_step(c, axis, amplitude, duration, band_rad, ref)
                  for which, c in (("designed", tuned_cfg), ("configured", cfg)) for ref in ("step", "move")}
    except (ValueError, RuntimeError, ZeroDivisionError) as err:
        raise click.ClickException(str(err)) from err

    def gains(t: T.Tuning) -> dict:
        return {"rate_bandwidth_hz": t.rate_bandwidth_hz, "rate_kp_a_per_rad_s": t.rate_kp, "rate_ki_a_per_rad": t.rate_ki,
                "rate_phase_margin_deg": t.rate_margins[0], "rate_gain_margin_db": t.rate_margins[1],
                "kp": t.kp, "ki": t.ki, "phase_margin_deg": t.position_margins[0],
                "gain_margin_db": t.position_margins[1], "bandwidth_hz": t.position_bandwidth_hz,
                "notch": None if t.notch is None else {"hz": t.notch[0], "width_hz": t.notch[1], "depth_db": t.notch[2]}}

    out = {"turret": cfg.name, "axis": axis, "delay_periods": delay_periods, "rate_loop": rate_loop,
           "identified": {"inertia_kg_m2": ident.inertia_kg_m2, "viscous_n_m_s_rad": ident.viscous_n_m_s_rad,
                          "coulomb_n_m": ident.coulomb_n_m, "resonance_hz": ident.resonance_hz,
                          "damping_ratio": None if ident.resonance is None else ident.resonance.damping_ratio},
           **gains(tuned),
           "predicted_step": T.predicted_step(model, tuned, amplitude, duration, band_rad),
           "measured_step": checks[("designed", "step")], "measured_move": checks[("designed", "move")],
           "configured": {**gains(hand),
                          "predicted_step": T.predicted_step(model, hand, amplitude, duration, band_rad),
                          "measured_step": checks[("configured", "step")],
                          "measured_move": checks[("configured", "move")]}}
    if toml_path:
        try:
            with open(toml_path, "w") as f:
                f.write(T.tuning_toml(axis, tuned))
        except OSError as err:
            raise click.ClickException(f"cannot write {toml_path}: {err.strerror}") from err
    if as_json:
        click.echo(json.dumps(out))
        return
    c = out["configured"]
    res_text = "" if ident.resonance_hz is None else (
        f", resonance {ident.resonance_hz:.1f} Hz (damping {ident.resonance.damping_ratio:.3g})")
    click.echo(f"turret {cfg.name}, axis {axis}: J {ident.inertia_kg_m2:.4g} kg·m², b {ident.viscous_n_m_s_rad:.3g} "
               f"N·m·s/rad{res_text} identified; dead time {delay_periods:g} period(s) + hold")
    click.echo(f"{'':<34}{'designed':>12}{'configured':>12}")

    def row(label, a, b, fmt="{:.4g}"):
        f = lambda v: "—" if v is None else fmt.format(v)   # noqa: E731
        click.echo(f"{label:<34}{f(a):>12}{f(b):>12}")
    row("rate loop bandwidth [Hz]", tuned.rate_bandwidth_hz, hand.rate_bandwidth_hz)
    if tuned.notch is not None or hand.notch is not None:
        row("rate loop notch [Hz]", tuned.notch and tuned.notch[0], hand.notch and hand.notch[0])
    row("rate loop phase margin [°]", tuned.rate_margins[0], hand.rate_margins[0], "{:.1f}")
    row("rate loop gain margin [dB]", tuned.rate_margins[1], hand.rate_margins[1], "{:.1f}")
    row("position kP [(rad/s)/rad]", tuned.kp, hand.kp)
    row("position kI [per sample]", tuned.ki, hand.ki)
    row("position phase margin [°]", tuned.position_margins[0], hand.position_margins[0], "{:.1f}")
    row("position gain margin [dB]", tuned.position_margins[1], hand.position_margins[1], "{:.1f}")
    row("position crossover [Hz]", tuned.position_bandwidth_hz, hand.position_bandwidth_hz, "{:.3g}")
    for key, label in (("predicted_step", "predicted step"), ("measured_step", "measured step"),
                       ("measured_move", "measured move")):
        row(f"{label}: settling [s]", out[key]["settling_time_s"], c[key]["settling_time_s"])
        row(f"{label}: overshoot [mrad]", out[key]["overshoot_rad"] * 1e3, c[key]["overshoot_rad"] * 1e3)
        if key != "predicted_step":
            row(f"{label}: RMS Δcurrent [A]", out[key]["rms_effort_increment_a"], c[key]["rms_effort_increment_a"])
            row(f"{label}: end error [mrad]", out[key]["end_error_rad"] * 1e3, c[key]["end_error_rad"] * 1e3)
