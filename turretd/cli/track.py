"""``turretd track``: follow a target the video tracker reports, with the estimator's rate
and acceleration fed forward to the LOS loop."""

from __future__ import annotations

import json

import click

from .client import client_options
from .los import _live, offline_turret
from .options import DURATION, set_option


@click.command("track")
@click.option("--offline", is_flag=True, help="simulate plant, INS, tracker and controller in this process")
@click.option("--turret", "turret", default="geared-50kg", show_default=True, help="turret preset or TOML file")
@click.option("--target", "target", type=click.Choice(["crossing", "weave"]), default="crossing", show_default=True,
              help="crossing: an aircraft at 250 m/s, 2 km at closest approach; weave: a boat at ~1 km "
                   "weaving ±50 m at 0.1 Hz (plantsim/targets.py)")
@click.option("--sea-state", "sea_state", type=click.FloatRange(0, 9), default=5.5, show_default=True,
              help="WMO sea state code (5.5 = '5-6')")
@click.option("--speed-kn", "speed_kn", type=click.FloatRange(0, 60), default=18.0, show_default=True,
              help="ship speed [kn]")
@click.option("--heading-deg", "heading_deg", type=click.FloatRange(-360, 360), default=135.0, show_default=True,
              help="wave heading relative to the bow [deg] (180 = head seas, 90 = beam)")
@click.option("--duration", type=DURATION, default="60s", show_default=True,
              help="tracking time, centred on the target's reference time (the crossing's closest approach)")
@click.option("--warmup", type=DURATION, default="20s", show_default=True,
              help="joint mode before tracking: the LOS estimate and the gyro biases settle")
@click.option("--seed", type=click.IntRange(min=0), default=None, help="random seed (default: the turret's)")
@click.option("--dropout", type=DURATION, default="0s", show_default=True,
              help="a forced tracker dropout this long from the reference time (e.g. 0.5s)")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object on stdout")
@set_option
@client_options(turret_alias=False)
def track_cmd(offline, turret, target, sea_state, speed_kn, heading_deg, duration, warmup, seed, dropout,
              as_json, sets, endpoints, name, user, password_file):
    """Track a target from the video tracker's reports. Live: the daemon follows the target
    its tracker holds (both axes enabled, the INS heard, a confirmed track: point the LOS at
    the target first). Offline: measure the pointing error against the same run without
    feed-forward (the predicted direction only), from the same seed, target and sea."""
    if not offline:
        _live("track", {}, endpoints, name, user, password_file, as_json, "tracking")
        return
    if duration <= 5.0:
        raise click.BadParameter(f"must be longer than the 5 s the error is measured after, got {duration:g} s",
                                 param_hint="--duration")
    from ..analysis.track_run import TrackSpec, track_report
    cfg = offline_turret(turret, sets, sea_state, speed_kn, heading_deg, seed)
    r = track_report(cfg, TrackSpec(target, duration, warmup, dropout_s=dropout))   # the turret's [tracking]
    if as_json:
        click.echo(json.dumps(r))
        return
    s = r["ship"]
    click.echo(f"turret {r['turret']}, target {r['target']}, sea state {r['sea']['sea_state']:g}, "
               f"{r['sea']['speed_kn']:g} kn, waves {r['sea']['heading_deg']:g}° off the bow, "
               f"{r['duration_s']:g} s, seed {r['seed']}")
    click.echo(f"ship: roll {s['roll_rms_deg']:.2f}° RMS, pitch {s['pitch_rms_deg']:.2f}° RMS, "
               f"yaw {s['yaw_rms_deg']:.2f}° RMS")
    click.echo(f"pointing error after {r['measured_from_s']:g} s: {r['track_rms_urad']:.1f} µrad RMS "
               f"(max {r['track_max_urad']:.0f}); without feed-forward {r['no_feedforward_track_rms_urad']:.0f} µrad "
               f"RMS (max {r['no_feedforward_track_max_urad']:.0f}), {r['feedforward_gain']:.1f}x")
    click.echo(f"parts: LOS estimate {r['los_estimate_rms_urad']:.0f}, LOS loop {r['los_loop_rms_urad']:.0f}, "
               f"command {r['command_rms_urad']:.0f} µrad RMS")
    line = (f"tracker frames: {r['frames_used']} used, {r['frames_gated']} gated, {r['frames_dropped']} dropped, "
            f"{r['frames_no_target']} without a target; lost {r['track_lost_s']:g} s, coasting "
            f"{r['track_coast_s']:g} s")
    if r["dropout_max_urad"] is not None:
        line += f"; the {r['dropout_s']:g} s dropout coasted within {r['dropout_max_urad']:.0f} µrad"
    click.echo(line)
