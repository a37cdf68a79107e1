"""``turretd tune``: gains designed from the identified model, predicted and measured (offline)."""

from __future__ import annotations

import json
import sys

import click

from ..errors import TurretdError
from .client import _client, client_options
from .options import ANGLE, DURATION, set_option, set_overrides


@click.command("tune")
@click.option("--offline", is_flag=True, help="on the simulator, in this process (default: through the running "
                                             "daemon, on an enabled axis holding still)")
@click.option("--turret", default="geared-50kg", show_default=True, help="offline: turret preset or file")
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
@client_options(turret_alias=False)
@click.option("--apply", "apply_", is_flag=True, help="live: send the design to the daemon (the axis disabled, "
                                                     "the gains sent, enabled again), then measure a step with it")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object on stdout")
@click.option("--write", "toml_path", type=click.Path(dir_okay=False), default=None,
              help="write the designed gains as TOML (the turret file's [axes.A.control] keys)")
def tune_cmd(offline, turret, axis, amplitude, band_rad, duration, delay_periods, rate_loop, sets, endpoints, name,
             user, password_file, apply_, as_json, toml_path):
    """Identify the axis (as ``turretd identify``), design its rate-loop PI and position-law
    gains for a phase margin ≥ 45° and a gain margin ≥ 8 dB at the highest bandwidths those
    allow, predict a step on the linear model, then measure it.

    Offline: a raw step and a move on the simulator with the designed gains and with the
    turret file's, in the same run. Live: the identification runs through the daemon (as
    ``turretd identify``); without ``--apply`` nothing is sent and the step measured is the
    running gains'; with ``--apply`` the axis is disabled, the design sent (``gains``: the
    position law's kP and kI, the rate loop's bandwidth and notch), the axis enabled, and the
    step measured with the design, beside its prediction. Either way the axis is moved back
    to where the step started. ``--write`` saves the gains for the turret file."""
    from ..analysis.identify import IdentifySpec, run_identify
    from ..analysis import tune as T
    if offline and (endpoints or name or user or password_file or apply_):
        raise click.UsageError("--apply, --endpoint, --name, --user and --password-file are for the live daemon "
                               "(leave out --offline)")
    if not offline and sets:
        raise click.UsageError("--set changes the offline turret; the live daemon runs its own configuration")
    if not 0 < band_rad < abs(amplitude):
        raise click.BadParameter("the band must be > 0 and below the amplitude", param_hint="--settling-band-rad")
    if not offline:
        _live(axis, amplitude, band_rad, duration, delay_periods, rate_loop, endpoints, name, user, password_file,
              apply_, as_json, toml_path)
        return
    from ..config.load import load_turret
    from ..config.overrides import override_turret
    cfg = override_turret(load_turret(turret), set_overrides(sets))
    if axis not in cfg.axes:
        raise click.BadParameter(f"turret {cfg.name!r} has no axis {axis!r}; it has {', '.join(cfg.axes)}",
                                 param_hint="--axis")
    _cascade(cfg, axis)
    try:
        ident = run_identify(cfg, IdentifySpec(axis))
        model, hand, tuned = _design(cfg, axis, ident, delay_periods, rate_loop)
        tuned_cfg = T.with_tuning(cfg, axis, tuned)
        checks = {(which, ref): T.measured_step(c, axis, amplitude, duration, band_rad, ref)
                  for which, c in (("designed", tuned_cfg), ("configured", cfg)) for ref in ("step", "move")}
    except (ValueError, RuntimeError, ZeroDivisionError) as err:
        raise click.ClickException(str(err)) from err

    out = {"turret": cfg.name, "axis": axis, "mode": "offline", "delay_periods": delay_periods, "rate_loop": rate_loop,
           "identified": _identified(ident), **_gains(tuned),
           "predicted_step": T.predicted_step(model, tuned, amplitude, duration, band_rad),
           "measured_step": checks[("designed", "step")], "measured_move": checks[("designed", "move")],
           "configured": {**_gains(hand),
                          "predicted_step": T.predicted_step(model, hand, amplitude, duration, band_rad),
                          "measured_step": checks[("configured", "step")],
                          "measured_move": checks[("configured", "move")]}}
    _write(toml_path, axis, tuned)
    if as_json:
        click.echo(json.dumps(out))
        return
    _table(out, cfg, ident, tuned, hand, delay_periods, ("predicted_step", "measured_step", "measured_move"))


def _cascade(cfg, axis: str) -> None:
    if cfg.axes[axis].control.structure != "cascade":
        raise click.ClickException(f"{cfg.name} {axis} runs the {cfg.axes[axis].control.structure!r} structure: "
                                   f"tune designs the cascade's rate loop and position law")


def _design(cfg, axis: str, ident, delay_periods: float, rate_loop: str):
    """(the loop model, the configured gains' tuning, the designed tuning)."""
    from ..analysis import tune as T
    from ..daemon.validate import kp_max
    res = ident.resonance
    model = T.loop_model(cfg, axis, ident.inertia_kg_m2, ident.viscous_n_m_s_rad, delay_periods,
                         res.resonance_hz if res is not None else None, res.damping_ratio if res is not None else None)
    hand = T.configured_tuning(model, cfg, axis)
    # The position kP stays within what the daemon takes as a commanded kP (half the rate
    # loop's bandwidth): with the rate loop kept, that bound is the configured loop's.
    top = kp_max(cfg.axes[axis]) if rate_loop == "keep" else None
    tuned = T.tune(model, rate_gains=(hand.rate_kp, hand.rate_ki) if rate_loop == "keep" else None, kp_max=top)
    return model, hand, tuned


def _identified(ident) -> dict:
    return {"inertia_kg_m2": ident.inertia_kg_m2, "viscous_n_m_s_rad": ident.viscous_n_m_s_rad,
            "coulomb_n_m": ident.coulomb_n_m, "resonance_hz": ident.resonance_hz,
            "damping_ratio": None if ident.resonance is None else ident.resonance.damping_ratio}


def _write(toml_path, axis, tuned) -> None:
    from ..analysis import tune as T
    if toml_path:
        try:
            with open(toml_path, "w") as f:
                f.write(T.tuning_toml(axis, tuned))
        except OSError as err:
            raise click.ClickException(f"cannot write {toml_path}: {err.strerror}") from err


def _live(axis, amplitude, band_rad, duration, delay_periods, rate_loop, endpoints, name, user, password_file,
          apply_, as_json, toml_path) -> None:
    from ..analysis import tune as T
    from ..analysis.identify import IdentifySpec
    from . import live_tuning as L
    show = not as_json
    try:
        with _client(endpoints, name, user, password_file) as c:
            ident, cfg = L.live_identify(c, axis, IdentifySpec(axis), show)
            _cascade(cfg, axis)
            model, hand, tuned = _design(cfg, axis, ident, delay_periods, rate_loop)
            applied = L.apply(c, axis, tuned) if apply_ else None
            measured = L.live_step(c, axis, amplitude, duration, band_rad, show)
    except TurretdError as err:   # no daemon, no reply: as the other client commands
        click.echo(f"turretd: error: {err}", err=True)
        sys.exit(2)
    except (ValueError, RuntimeError, ZeroDivisionError) as err:
        raise click.ClickException(str(err)) from err
    out = {"turret": cfg.name, "axis": axis, "mode": "live", "applied": apply_, "delay_periods": delay_periods,
           "rate_loop": rate_loop, "identified": _identified(ident), **_gains(tuned),
           "predicted_step": T.predicted_step(model, tuned, amplitude, duration, band_rad),
           "configured": {**_gains(hand), "predicted_step": T.predicted_step(model, hand, amplitude, duration,
                                                                             band_rad)}}
    # the step measured is the gains' the daemon ran: the design's with --apply, else the running ones
    (out if apply_ else out["configured"])["measured_step"] = measured
    if applied is not None:
        out["daemon_gains"] = {k: v for k, v in applied.items() if k != "ok"}
    _write(toml_path, axis, tuned)
    if as_json:
        click.echo(json.dumps(out))
        return
    _table(out, cfg, ident, tuned, hand, delay_periods, ("predicted_step", "measured_step"))
    click.echo("applied: the daemon runs the designed gains" if apply_ else
               "not applied (--apply sends them): the measured step is the running gains'")


def _gains(t) -> dict:
    return {"rate_bandwidth_hz": t.rate_bandwidth_hz, "rate_kp_a_per_rad_s": t.rate_kp, "rate_ki_a_per_rad": t.rate_ki,
                "rate_phase_margin_deg": t.rate_margins[0], "rate_gain_margin_db": t.rate_margins[1],
                "kp": t.kp, "ki": t.ki, "phase_margin_deg": t.position_margins[0],
                "gain_margin_db": t.position_margins[1], "bandwidth_hz": t.position_bandwidth_hz,
                "notch": None if t.notch is None else {"hz": t.notch[0], "width_hz": t.notch[1], "depth_db": t.notch[2]}}


def _table(out, cfg, ident, tuned, hand, delay_periods, keys) -> None:
    c = out["configured"]
    res_text = "" if ident.resonance_hz is None else (
        f", resonance {ident.resonance_hz:.1f} Hz (damping {ident.resonance.damping_ratio:.3g})")
    click.echo(f"{'live: ' if out['mode'] == 'live' else ''}turret {cfg.name}, axis {out['axis']}: J {ident.inertia_kg_m2:.4g} kg·m², b {ident.viscous_n_m_s_rad:.3g} "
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
    labels = {"predicted_step": "predicted step", "measured_step": "measured step", "measured_move": "measured move"}
    mrad = lambda v: None if v is None else v * 1e3   # noqa: E731
    for key in keys:
        label = labels[key]
        a, b = out.get(key, {}), c.get(key, {})
        row(f"{label}: settling [s]", a.get("settling_time_s"), b.get("settling_time_s"))
        row(f"{label}: overshoot [mrad]", mrad(a.get("overshoot_rad")), mrad(b.get("overshoot_rad")))
        if key != "predicted_step":
            row(f"{label}: RMS Δcurrent [A]", a.get("rms_effort_increment_a"), b.get("rms_effort_increment_a"))
            row(f"{label}: end error [mrad]", mrad(a.get("end_error_rad")), mrad(b.get("end_error_rad")))
