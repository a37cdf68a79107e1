"""``turretd stabilise``: the line of sight held in inertial space on a rolling deck."""

from __future__ import annotations

import json

import click

from ..config.load import load_turret
from .client import _command, _emit, client_options
from .options import ANGLE, DURATION, set_option, set_overrides


def _ship_options(f):
    for opt in reversed([
        click.option("--turret", "turret", default="geared-50kg", show_default=True, help="turret preset or TOML file"),
        click.option("--sea-state", "sea_state", type=click.FloatRange(0, 9), default=5.5, show_default=True,
                     help="WMO sea state code (5.5 = '5-6')"),
        click.option("--speed-kn", "speed_kn", type=click.FloatRange(0, 60), default=18.0, show_default=True,
                     help="ship speed [kn]"),
        click.option("--heading-deg", "heading_deg", type=click.FloatRange(-360, 360), default=135.0,
                     show_default=True, help="wave heading relative to the bow [deg] (180 = head seas, 90 = beam)"),
        click.option("--duration", type=DURATION, default="60s", show_default=True, help="run length"),
        click.option("--seed", type=click.IntRange(min=0), default=None, help="random seed (default: the turret's)"),
        click.option("--azimuth", "azimuth", type=ANGLE, default="45deg", show_default=True,
                     help="the azimuth joint at the start"),
        click.option("--elevation", "elevation", type=ANGLE, default="10deg", show_default=True,
                     help="the elevation joint at the start"),
        click.option("--json", "as_json", is_flag=True, help="print one JSON object on stdout"),
        click.option("--csv", "csv_path", type=click.Path(dir_okay=False), default=None,
                     help="one row per control cycle: ship attitude, joints, LOS and command (truth)"),
    ]):
        f = opt(f)
    return set_option(f)


def offline_turret(turret, sets, sea_state, speed_kn, heading_deg, seed):
    from ..config.overrides import override_turret, turret_option_overrides
    base = load_turret(turret)
    return override_turret(base, [*set_overrides(sets), *turret_option_overrides(
        base, sea_state=sea_state, seed=seed, speed_kn=speed_kn, heading_deg=heading_deg)])


def _live(verb: str, payload: dict, endpoints, name, user, password_file, as_json, text) -> None:
    import sys

    from ..errors import TurretdError
    from .client import _client
    try:
        with _client(endpoints, name, user, password_file) as c:
            _emit(c.request(verb, payload), as_json, text)
    except TurretdError as err:
        click.echo(f"turretd: error: {err}", err=True)
        sys.exit(2)


@click.command("stabilise")
@click.option("--offline", is_flag=True, help="simulate plant, INS and controller in this process "
                                             "(without it: the running daemon holds its LOS)")
@click.option("--no-feedforward", "no_ff", is_flag=True, help="offline: without the friction/unbalance feed-forward")
@click.option("--ins", "ins_protocol", type=click.Choice(["nmea2000", "nmea0183"]), default="nmea2000",
              show_default=True, help="offline: the INS's samples as NMEA 2000 (angles and rates) or as "
                                      "NMEA 0183 $PASHR lines (angles only)")
@_ship_options
@client_options(turret_alias=False)
def stabilise_cmd(offline, no_ff, ins_protocol, turret, sea_state, speed_kn, heading_deg, duration, seed, azimuth, elevation,
                  as_json, csv_path, sets, endpoints, name, user, password_file):
    """Hold the line of sight in inertial space. Live: the daemon holds the LOS it has now
    (both axes enabled, the INS heard). Offline: measure it against the joint-mode baseline
    and the design's gyro floor, from the same seed and sea."""
    if not offline:
        if ins_protocol != "nmea2000":
            raise click.UsageError("--ins is offline: the daemon takes the INS its configuration names "
                                   "(device_links.ins for NMEA 0183)")
        _live("stabilise", {}, endpoints, name, user, password_file, as_json, "stabilising")
        return
    from ..analysis.los_run import LosSpec, stabilise_report
    cfg = offline_turret(turret, sets, sea_state, speed_kn, heading_deg, seed)
    r = stabilise_report(cfg, LosSpec("stabilise", duration, azimuth, elevation, feedforward=not no_ff,
                                      ins_protocol=ins_protocol), csv_path)
    r["ins_protocol"] = ins_protocol
    if as_json:
        click.echo(json.dumps(r))
        return
    s = r["ship"]
    click.echo(f"turret {r['turret']}, sea state {r['sea']['sea_state']:g}, {r['sea']['speed_kn']:g} kn, "
               f"waves {r['sea']['heading_deg']:g}° off the bow, {r['duration_s']:g} s, seed {r['seed']}")
    click.echo(f"ship: roll {s['roll_rms_deg']:.2f}° RMS, pitch {s['pitch_rms_deg']:.2f}° RMS, "
               f"yaw {s['yaw_rms_deg']:.2f}° RMS")
    click.echo(f"LOS error after {r['measured_from_s']:g} s: stabilised {r['los_rms_urad']:.1f} µrad RMS "
               f"(p99 {r['los_p99_urad']:.1f}; jitter about its mean {r['los_jitter_rms_urad']:.1f}); joint mode {r['joint_mode_los_rms_urad']:.0f} µrad RMS; "
               f"gyro floor {r['gyro_floor_urad']:.1f} µrad, INS floor {r['ins_floor_urad']:.1f} µrad")
    k_best = r["estimate_bound_crossover_rad_s"]
    at = "as the crossover grows" if k_best is None else f"at a crossover of {k_best:.3g} rad/s"
    click.echo(f"the sensors' bound through slow path {r['slow_path']}: {r['estimate_bound_urad']:.1f} µrad "
               f"{at} (this run's: {r['crossover_rad_s']:g})")


@click.option("--bearing", type=ANGLE, required=True, help="clockwise from true north (e.g. 045deg)")
@click.option("--elevation", type=ANGLE, required=True, help="above the horizon (e.g. 10deg)")
@_command("point", "Slew the line of sight to an earth-frame bearing and elevation and hold it there.")
def point_cmd(c, as_json, bearing, elevation):
    _emit(c.request("point", {"bearing_rad": bearing, "elevation_rad": elevation}), as_json, "pointing")


@_command("joint", "Leave the line-of-sight modes: each axis holds its joint angle.")
def joint_cmd(c, as_json):
    _emit(c.request("joint"), as_json, "joint mode")


@click.command("point-offline", hidden=True)
@_ship_options
@click.option("--bearing", type=ANGLE, default="60deg", show_default=True)
@click.option("--to-elevation", "to_elevation", type=ANGLE, default="8deg", show_default=True)
def point_offline_cmd(turret, sea_state, speed_kn, heading_deg, duration, seed, azimuth, elevation, as_json, csv_path,
                      sets, bearing, to_elevation):
    """Offline: slew to an earth direction and hold it (the daemon's point mode)."""
    from ..analysis.los_run import LosSpec, run_los
    cfg = offline_turret(turret, sets, sea_state, speed_kn, heading_deg, seed)
    r = run_los(cfg, LosSpec("point", duration, azimuth, elevation, bearing_rad=bearing,
                             pointed_elevation_rad=to_elevation), csv_path)
    click.echo(json.dumps(r))
