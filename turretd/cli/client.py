"""Commands against a running daemon: status, enable, disable, move, rate, stop, gains, faults,
watch (and ``step`` without ``--offline``). Every reply is ok or a refusal with the reason;
a refusal exits with status 1."""

from __future__ import annotations

import functools
import json
import math
import sys
import time

import click

from ..analysis.report import fmt
from ..errors import TurretdError
from .options import ANGLE, DURATION


def client_options(f=None, *, turret_alias: bool = True):
    """``turret_alias``: ``--turret`` names the turret too (not where ``--turret`` is the
    offline preset: identify, tune, track, stabilise)."""
    if f is None:
        return functools.partial(client_options, turret_alias=turret_alias)
    f = click.option("--user", default=None, help="user name where the daemon requires credentials "
                                                  "(default: $TURRETD_USER)")(f)
    f = click.option("--password-file", type=click.Path(dir_okay=False, exists=True), default=None,
                     help="file holding the password (default: $TURRETD_PASSWORD)")(f)
    f = click.option("--name", *(["--turret"] if turret_alias else []), "name", default=None, envvar="TURRETD_NAME",
                     help="turret name (default: $TURRETD_NAME, else the one daemon that is alive)")(f)
    f = click.option("--endpoint", "endpoints", multiple=True,
                     help="daemon's Zenoh endpoint (default tcp/127.0.0.1:7447)")(f)
    return f


def _client(endpoints, name, user=None, password_file=None, discover=True):
    from ..telemetry.client import Client
    from ..config.load import read_password
    password = read_password(password_file)   # its first line, as the daemon and the router read theirs
    return Client(list(endpoints) or None, name, user=user, password=password, discover=discover)


def _emit(reply: dict, as_json: bool, text: str | None = None) -> None:
    if as_json:
        click.echo(json.dumps(reply, default=float))
    elif reply.get("ok"):
        click.echo(text or "ok")
    if not reply.get("ok"):
        if not as_json:
            click.echo(f"refused: {reply.get('reason')}", err=True)
        sys.exit(1)


def _deg(x):
    return "—" if x is None else f"{math.degrees(x):10.4f}°"


def status_table(st: dict) -> str:
    lines = [f"turret {st['turret']}  t {st['t_s']:.2f} s  cycles {st['loop']['cycles']}  "
             f"missed {st['loop']['missed_cycles']}",
             f"{'axis':<6}{'state':<10}{'mode':<7}{'position':>12}{'reference':>12}{'error':>12}  fault"]
    for name, a in st["axes"].items():
        err = None if a["position_rad"] is None else a["reference_rad"] - a["position_rad"]
        fault = f"{a['fault']['code']}: {a['fault']['reason']}" if a["fault"] else ""
        lines.append(f"{name:<6}{a['state']:<10}{a['mode']:<7}{_deg(a['position_rad']):>12}"
                     f"{_deg(a['reference_rad']):>12}{_deg(err):>12}  {fault}")
    return "\n".join(lines)


def _command(name: str, help_: str, signed_argument: bool = False):
    """``signed_argument``: the command's argument may be negative (``move --axis az -10deg``),
    so a word starting with ``-`` that is no option of the command is that argument, not an
    unknown option (a misspelt option then fails as an angle that does not parse, named)."""
    def deco(f):
        @click.command(name, help=help_,
                       context_settings={"ignore_unknown_options": True} if signed_argument else None)
        @client_options
        @click.option("--json", "as_json", is_flag=True, help="print the reply as JSON")
        @functools.wraps(f)
        def wrapper(endpoints, name, user, password_file, as_json, **kw):
            try:
                with _client(endpoints, name, user, password_file) as c:
                    return f(c, as_json, **kw)
            except TurretdError as err:
                click.echo(f"turretd: error: {err}", err=True)
                sys.exit(2)
        return wrapper
    return deco


@click.command("status", help="Print the state of every axis (--all: of every turret alive).")
@client_options
@click.option("--all", "every", is_flag=True, help="every turret alive that the endpoint reaches")
@click.option("--json", "as_json", is_flag=True, help="print the reply as JSON")
def status_cmd(endpoints, name, user, password_file, every, as_json):
    if every and name:
        from click.core import ParameterSource
        if click.get_current_context().get_parameter_source("name") != ParameterSource.ENVIRONMENT:
            raise click.UsageError("--all and --name: one or the other")
        name = None   # $TURRETD_NAME is the default turret; --all asks every one
    try:
        with _client(endpoints, name, user, password_file, discover=not every) as c:
            if not every:
                r = c.request("status")
                _emit(r, as_json, status_table(r) if r.get("ok") else None)
                return
            names = c.turrets()
            if not names:
                raise TurretdError(f"no turretd daemon is alive at {', '.join(c.endpoints)}")
            replies = {}
            for n in names:   # a turret that does not answer is reported, the others still are
                try:
                    replies[n] = c.request_to(n, "status", timeout=3.0)
                except TurretdError as err:
                    replies[n] = {"ok": False, "reason": str(err)}
    except TurretdError as err:
        click.echo(f"turretd: error: {err}", err=True)
        sys.exit(2)
    ok = all(r.get("ok") for r in replies.values())
    if as_json:
        click.echo(json.dumps({"ok": ok, "turrets": replies}, default=float))
    else:
        for n, r in replies.items():
            click.echo(status_table(r) if r.get("ok") else f"turret {n}: refused: {r.get('reason')}")
    if not ok:
        sys.exit(1)


@click.command("list", help="List the turrets alive (their liveliness) that the endpoint reaches.")
@click.option("--endpoint", "endpoints", multiple=True, help="Zenoh endpoint (default tcp/127.0.0.1:7447)")
@click.option("--user", default=None, help="user name where credentials are required (default: $TURRETD_USER)")
@click.option("--password-file", type=click.Path(dir_okay=False, exists=True), default=None)
@click.option("--json", "as_json", is_flag=True)
def list_cmd(endpoints, user, password_file, as_json):
    try:
        with _client(endpoints, None, user, password_file, discover=False) as c:
            names = c.turrets()
    except TurretdError as err:
        click.echo(f"turretd: error: {err}", err=True)
        sys.exit(2)
    if as_json:
        click.echo(json.dumps({"ok": True, "turrets": names}))
    else:
        click.echo("\n".join(names) if names else "no turret alive")


@click.option("--axis", required=True)
@_command("enable", "Power an axis's driver and hold where it is.")
def enable_cmd(c, as_json, axis):
    _emit(c.request("enable", {"axis": axis}), as_json, f"{axis} enabled")


@click.option("--axis", default=None, help="default: every axis")
@_command("disable", "Switch an axis's driver off (the brake engages).")
def disable_cmd(c, as_json, axis):
    _emit(c.request("disable", {"axis": axis}), as_json, "disabled")


@click.option("--axis", default=None, help="default: every axis")
@_command("stop", "Decelerate to rest at the acceleration limit and hold.")
def stop_cmd(c, as_json, axis):
    _emit(c.request("stop", {"axis": axis}), as_json, "stopping")


def _wait_settled(c, axis: str, timeout_s: float, as_json: bool) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        st = c.request("status")
        a = st["axes"][axis]
        if a["fault"]:
            return {"ok": False, "reason": f"{axis} faulted during the move: {a['fault']['reason']}"}
        if a["state"] != "enabled":
            return {"ok": False, "reason": f"{axis} is {a['state']}: the move was abandoned"}
        if a["settled"]:
            return {"ok": True, "axis": axis, "position_rad": a["position_rad"], "target_rad": a["target_rad"]}
        if time.monotonic() > deadline:
            return {"ok": False, "reason": f"{axis} did not settle within {timeout_s:g} s "
                                           f"(at {math.degrees(a['position_rad']):.4f}°)"}
        if not as_json:
            click.echo(f"\r{axis} {_deg(a['position_rad'])} → {_deg(a['target_rad'])}", nl=False, err=True)
        time.sleep(0.05)


@click.argument("position", type=ANGLE)
@click.option("--axis", required=True)
@click.option("--relative", is_flag=True, help="move by POSITION from where the axis is going")
@click.option("--rate", "rate", type=ANGLE, default=None, help="speed limit per second (≤ the axis's)")
@click.option("--accel", "accel", type=ANGLE, default=None, help="acceleration limit per s² (≤ the axis's)")
@click.option("--wait", is_flag=True, help="return once the move has settled, or fail with the reason")
@click.option("--timeout", "timeout_s", type=DURATION, default="60s", show_default=True)
@_command("move", "Move an axis to an angle (10deg, 0.2rad, 5mrad, -3deg) along a smooth, limited profile.",
          signed_argument=True)
def move_cmd(c, as_json, position, axis, relative, rate, accel, wait, timeout_s):
    r = c.request("move", {"axis": axis, "position_rad": position, "relative": relative,
                           "rate_rad_s": rate, "accel_rad_s2": accel})
    if r.get("ok") and wait:
        r = _wait_settled(c, axis, timeout_s, as_json)
        if not as_json:
            click.echo("", err=True)
    _emit(r, as_json, f"{axis} at {_deg(r.get('position_rad'))}" if wait else
          f"{axis} moving to {_deg(r.get('target_rad'))}")


@click.argument("rate", type=ANGLE)
@click.option("--axis", required=True)
@_command("rate", "Turn an axis at a rate (per second: 5deg, 0.1rad, -2deg) until told otherwise.",
          signed_argument=True)
def rate_cmd(c, as_json, rate, axis):
    _emit(c.request("rate", {"axis": axis, "rate_rad_s": rate}), as_json, f"{axis} at {math.degrees(rate):g}°/s")


@click.option("--axis", required=True)
@click.option("--controller", default=None)
@click.option("--kp", type=float, default=None)
@click.option("--ki", type=float, default=None)
@click.option("--kd", type=float, default=None)
@_command("gains", "Show an axis's controller and gains, or set them (axis idle).")
def gains_cmd(c, as_json, axis, controller, kp, ki, kd):
    if controller is None and kp is None and ki is None and kd is None:
        st = c.request("status")
        if axis not in st["axes"]:
            _emit({"ok": False, "reason": f"no axis {axis!r}"}, as_json)
        a = st["axes"][axis]
        r = {"ok": True, **{k: a[k] for k in ("structure", "controller", "kp", "ki", "kd")}}
    else:
        r = c.request("gains", {"axis": axis, "controller": controller, "kp": kp, "ki": ki, "kd": kd})
    _emit(r, as_json, f"{axis}: {r.get('controller')} ({r.get('structure')}) kp {r.get('kp')} "
                      f"ki {r.get('ki')} kd {r.get('kd')}")


@click.option("--clear", is_flag=True, help="clear latched faults whose cause is gone")
@click.option("--axis", default=None)
@_command("faults", "List faults (latched and past), or clear them.")
def faults_cmd(c, as_json, clear, axis):
    if clear:
        r = c.request("clear_faults", {"axis": axis})
        _emit(r, as_json, f"cleared: {', '.join(r.get('cleared', [])) or 'nothing latched'}")
        return
    r = c.request("faults")
    text = "\n".join([f"{k}: LATCHED {v['code']}: {v['reason']} (t {v['t_s']:.3f})" for k, v in r.get("latched", {}).items()]
                     + [f"t {f['t_s']:.3f} {f['axis']}: {f['code']}: {f['reason']}" for f in r.get("faults", [])]) \
        or "no faults"
    _emit(r, as_json, text)


@_command("estop", "Emergency stop: every axis's output off and brakes on now (not a ramp: "
                  "use stop for that); cleared only by faults --clear.")
def estop_cmd(c, as_json):
    r = c.request("estop")
    _emit(r, as_json, "EMERGENCY STOP: every axis off; clear with: turretd faults --clear")


WATCH_FIRST_SAMPLE_S = 10.0


@click.option("--count", type=int, default=None, help="stop after this many refreshes")
@click.option("--interval", type=DURATION, default="0.2s", show_default=True)
@_command("watch", "A live view of every axis (Ctrl-C to leave).")
def watch_cmd(c, as_json, count, interval):
    latest: dict[str, dict] = {}
    timing: dict = {}

    def on_state(sample):
        d = json.loads(sample.payload.to_bytes())
        latest[d["axis"]] = d

    def on_timing(sample):
        timing.update(json.loads(sample.payload.to_bytes()))

    axes = set(c.request("status").get("axes", {}))
    subs = [c.subscribe("*/state", on_state), c.subscribe("timing", on_timing)]
    n = 0
    try:
        # The first view once every axis has been heard (a busy machine takes a while to
        # deliver the first samples), not frames of nothing.
        end = time.monotonic() + WATCH_FIRST_SAMPLE_S
        while not axes <= set(latest) and time.monotonic() < end:
            time.sleep(0.02)
        if not axes <= set(latest):
            raise TurretdError(f"no state telemetry from axis {', '.join(sorted(axes - set(latest)))} "
                               f"within {WATCH_FIRST_SAMPLE_S:g} s")
        while count is None or n < count:
            time.sleep(interval)
            n += 1
            if as_json:
                click.echo(json.dumps({"axes": latest, "timing": timing}))
                continue
            lines = [f"turret {c.name}  lateness p50 {fmt(timing.get('lateness_p50_us'))} µs, max "
                     f"{fmt(timing.get('lateness_max_us'))} µs, missed {timing.get('missed_cycles', '—')}, "
                     f"telemetry drops {timing.get('ring_dropped', '—')}, behind {timing.get('ring_waiting', '—')} cycles"]
            for name, d in sorted(latest.items()):
                lines.append(f"{name:<5}{d['state']:<9}{d['mode']:<6} pos {_deg(d['position_rad'])} ref "
                             f"{_deg(d['reference_rad'])} err {math.degrees(d['error_rad']) * 3600:9.1f}\" "
                             f"cmd {d['command']:8.3f} {'A' if d['command_kind'] == 'current' else 'V'} kP {d['kp']:.4g}")
            sys.stdout.write("\x1b[H\x1b[2J" if sys.stdout.isatty() else "")
            click.echo("\n".join(lines))
    except KeyboardInterrupt:
        pass
    finally:
        for s in subs:
            s.undeclare()


def _with_progress(call, what: str, expected_s: float, show: bool):
    """Run ``call`` while showing the elapsed time on stderr (long operations)."""
    import threading
    box: dict = {}

    def run():
        try:
            box["r"] = call()
        except BaseException as err:  # re-raised below, in the caller's thread
            box["e"] = err

    th = threading.Thread(target=run, daemon=True)
    th.start()
    t0 = time.monotonic()
    while th.is_alive():
        th.join(0.25)
        if show:
            spent = time.monotonic() - t0
            late = " (the daemon's telemetry is behind the loop: waiting for it)" if spent > expected_s + 2 else ""
            click.echo(f"\r{what}: {spent:4.1f} / {expected_s:g} s{late}", nl=False, err=True)
    if show:
        click.echo("", err=True)
    if "e" in box:
        raise box["e"]
    return box["r"]


def _plot_live_step(r: dict, axis: str, path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    tr = r["trace"]
    t = [x - tr["t_s"][0] for x in tr["t_s"]]
    fig, ax = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    ax[0].plot(t, tr["position_rad"], label="position")
    ax[0].plot([t[0], t[-1]], [r["to_rad"]] * 2, "--", label="reference")
    ax[1].plot(t, tr["command"], lw=0.8)
    ax[0].set_ylabel("angle [rad]")
    ax[1].set_ylabel("command")
    ax[1].set_xlabel("time from the step [s]")
    for a in ax:
        a.grid(True, alpha=0.3)
    ax[0].legend()
    fig.suptitle(f"live step on {axis}: overshoot {fmt(r.get('overshoot_pct'))} %, "
                 f"settling {fmt(r.get('settling_time_s'))} s")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


@click.group("config", invoke_without_command=True,
             help="Print the running daemon's effective configuration; `config check FILE` validates a file "
                  "offline and prints what the daemon would do with it.")
@client_options
@click.option("--json", "as_json", is_flag=True, help="print the reply as JSON")
@click.pass_context
def config_cmd(ctx, endpoints, name, user, password_file, as_json):
    if ctx.invoked_subcommand is not None:
        return
    try:
        with _client(endpoints, name, user, password_file) as c:
            r = c.request("config")
    except TurretdError as err:
        click.echo(f"turretd: error: {err}", err=True)
        sys.exit(2)
    _emit(r, as_json, json.dumps(r.get("config"), indent=2, default=float) if r.get("ok") else None)


def _add_config_subcommands() -> None:
    from .config_check import check_cmd
    config_cmd.add_command(check_cmd)


_add_config_subcommands()


COMMANDS = [config_cmd, status_cmd, list_cmd, enable_cmd, disable_cmd, stop_cmd, move_cmd, rate_cmd, gains_cmd, faults_cmd,
            estop_cmd, watch_cmd]


def live_step(endpoints, name, axis, amplitude, duration, settling_band, as_json, plot):
    """``turretd step`` against the live daemon: the same metrics table as the offline step."""
    from ..daemon.commands import STEP_LAG_MAX_S   # how long the daemon may wait past the step
    try:
        with _client(endpoints, name) as c:
            if axis is None:
                raise TurretdError("--axis is needed for a step on the live daemon")
            r = _with_progress(lambda: c.request("step", {"axis": axis, "amplitude_rad": amplitude,
                                                          "duration_s": duration, "settling_band": settling_band,
                                                          "trace": bool(plot)},
                                                         timeout=duration + STEP_LAG_MAX_S + 10.0),
                               f"stepping {axis} by {amplitude:g} rad for {duration:g} s", duration, not as_json)
    except TurretdError as err:
        click.echo(f"turretd: error: {err}", err=True)
        sys.exit(2)
    if plot and r.get("ok"):
        _plot_live_step(r, axis, plot)
    if as_json or not r.get("ok"):
        r.pop("trace", None)
        _emit(r, as_json)
        return
    from ..analysis.report import ROWS
    lines = [f"live step on {axis}: {r['amplitude_rad']:g} rad, band ±{settling_band * 100:g} %",
             f"{'metric':<28}{axis:>14}", "-" * 42]
    for key, label, unit, scale in ROWS:
        v = r.get(key)
        lines.append(f"{label + (f' [{unit}]' if unit else ''):<28}{fmt(None if v is None else v * scale):>14}")
    click.echo("\n".join(lines))
