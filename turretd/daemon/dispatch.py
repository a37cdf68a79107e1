"""Command handling: one handler per verb, in a table, applied by the loop at a cycle boundary.

:func:`handle` resolves the target axes, asks each one's lifecycle whether the verb is
allowed, validates the fields of a motion or gains command against the axis's limits and
state (:mod:`turretd.daemon.validate`: refused with the field, never clipped), then calls
the verb's handler. Every handler takes ``(daemon, cmd, targets)`` and returns the reply.
Testable without a bus: a :class:`~turretd.daemon.loop.Daemon` on a memory transport will do.
"""

from __future__ import annotations

from dataclasses import replace

import msgspec

from turretd.control.build import build_axis_controller
from turretd.control.trajectory import HOLD

from . import commands as C
from . import validate as V
from .clearing import fault_cause
from .lifecycle import ENABLED, ESTOP, FAULT
from .reporting import gains, status

VALIDATED = frozenset(("move", "rate", "step", "gains", "excite"))
ANY_STATE_WHEN_ALL = frozenset(("disable", "stop", "clear_faults"))   # for every axis: each where it can


def _status(d, cmd) -> dict:
    return {"ok": True, **status(d)}


def _config(d, cmd) -> dict:
    return {"ok": True, "config": msgspec.to_builtins(d.cfg)}


def _faults(d, cmd) -> dict:
    return {"ok": True, "faults": d.faults,
            "latched": {a.name: a.lifecycle.fault.as_dict() for a in d.axes if a.lifecycle.fault}}


def _estop(d, cmd) -> dict:
    d.latch(None, "estop", "emergency stop commanded")
    return {"ok": True, "state": ESTOP}


def _exciting(d) -> str | None:
    ax = next((a for a in d.axes if a.excite is not None), None)
    return None if ax is None else f"{ax.name} runs an identification excitation: stop it first"


def _point(d, cmd) -> dict:
    busy = _exciting(d)
    if busy:
        return C.refuse(busy)
    why = d.sight.point(cmd.bearing_rad, cmd.elevation_rad, d.t_now, d.now)
    return C.refuse(why) if why else {"ok": True, "mode": d.sight.mode}


def _stabilise(d, cmd) -> dict:
    busy = _exciting(d)
    if busy:
        return C.refuse(busy)
    why = d.sight.stabilise(d.t_now, d.now)
    return C.refuse(why) if why else {"ok": True, "mode": d.sight.mode, **d.sight.status()}


def _track(d, cmd) -> dict:
    busy = _exciting(d)
    if busy:
        return C.refuse(busy)
    why = d.sight.track(d.t_now, d.now)
    return C.refuse(why) if why else {"ok": True, "mode": d.sight.mode}


def _joint(d, cmd) -> dict:
    d.sight.joint()
    return {"ok": True, "mode": d.sight.mode}


TURRET_VERBS = {"status": _status, "config": _config, "faults": _faults, "estop": _estop,
                "point": _point, "stabilise": _stabilise, "track": _track, "joint": _joint}
SIGHT_DRIVEN = frozenset(("move", "rate", "step", "gains", "excite"))   # refused on an axis a LOS mode drives
EXCITE_BUSY = frozenset(("move", "rate", "step", "excite"))   # refused on an axis an excitation drives


def _enable(d, cmd, targets) -> dict:
    refusal = d.enable(targets[0])
    return C.refuse(refusal) if refusal else {"ok": True, "state": ENABLED}


def _disable(d, cmd, targets) -> dict:
    for ax in targets:
        d.disable(ax)
    return {"ok": True}


def _clear_faults(d, cmd, targets) -> dict:
    cleared = []
    for ax in targets:
        if ax.lifecycle.state not in (FAULT, ESTOP):
            continue
        refusal = ax.lifecycle.clear(fault_cause(d, ax))
        if refusal:
            return C.refuse(f"{ax.name}: {refusal}")
        cleared.append(ax.name)
        d.event("state", ax.name, None, "fault cleared: idle")
    return {"ok": True, "cleared": cleared}


def _rebase_to_axis(ax) -> None:
    """A step's reference is where the step goes, not where the axis is: what takes over
    (a move, a jog, a stop) starts from where the axis is."""
    gyro = ax.devices.gyro.latest
    ax.generator.rebase(ax.position, gyro.value if gyro else 0.0)


def _stop(d, cmd, targets) -> dict:
    if d.sight.mode != "joint" and any(a in (d.sight.az, d.sight.el) for a in targets):
        d.sight.leave("stop: the LOS mode left, the axes stop")
    for a in targets:
        if a.excite is not None:   # aborted: the axis comes to rest and holds
            d.excitations.end(a, d.t_now, "stop commanded")
            continue
        if a.lifecycle.state == ENABLED:
            if a.stepping:   # stop where the axis is, not at the step's end
                _rebase_to_axis(a)
            a.stepping = False
            a.generator.stop()
    return {"ok": True}


def _move(d, cmd, targets) -> dict:
    ax = targets[0]
    target = V.move_target(cmd, ax.config.limits, ax.generator)  # the short way on a continuous axis
    ax.stepping = False
    ax.guard.smooth()
    ax.generator.move_to(target, cmd.rate_rad_s, cmd.accel_rad_s2)
    return {"ok": True, "target_rad": target}


def _rate(d, cmd, targets) -> dict:
    ax = targets[0]
    ax.stepping = False
    ax.guard.smooth()
    ax.generator.jog(cmd.rate_rad_s, cmd.accel_rad_s2)
    return {"ok": True}


def _step(d, cmd, targets) -> dict:
    ax = targets[0]
    start = ax.generator.position
    target = start + cmd.amplitude_rad
    ax.generator.hold(target)
    ax.guard.stepped(target - ax.position)
    ax.stepping = True
    return {"ok": True, "t_start_s": d.t_now, "from_rad": start, "to_rad": target,
            "duration_s": cmd.duration_s, "settling_band": cmd.settling_band}


def _rate_design(axis_cfg, cmd):
    """The axis's configuration with the rate loop of ``cmd``: its bandwidth (the PI designed
    from the configured inertia, as a turret file's ``bandwidth_hz`` without gains, unless the
    gains come too: ``tune --apply`` sends the design's, from the identified inertia), its notch."""
    r = axis_cfg.control.rate
    changes = {}
    if cmd.rate_bandwidth_hz is not None:
        changes.update(bandwidth_hz=cmd.rate_bandwidth_hz, kp_a_per_rad_s=None, ki_a_per_rad=None)
    if cmd.rate_kp_a_per_rad_s is not None:   # the design's gains (from the identified inertia)
        changes["kp_a_per_rad_s"] = cmd.rate_kp_a_per_rad_s
    if cmd.rate_ki_a_per_rad is not None:
        changes["ki_a_per_rad"] = cmd.rate_ki_a_per_rad
    if cmd.notch_hz is not None:
        changes.update(notch_hz=cmd.notch_hz, notch_width_hz=cmd.notch_width_hz)
    if cmd.notch_depth_db is not None:
        changes["notch_depth_db"] = cmd.notch_depth_db
    if cmd.notch_width_hz is not None:
        changes["notch_width_hz"] = cmd.notch_width_hz
    if not changes:
        return axis_cfg
    control = msgspec.structs.replace(axis_cfg.control, rate=msgspec.structs.replace(r, **changes))
    return msgspec.structs.replace(axis_cfg, control=control)


def _gains(d, cmd, targets) -> dict:
    ax = targets[0]
    new = replace(ax.choice, **{k: v for k, v in (("controller", cmd.controller), ("kp", cmd.kp),
                                               ("ki", cmd.ki), ("kd", cmd.kd)) if v is not None})
    axis_cfg = _rate_design(ax.config, cmd)
    try:
        ctl = build_axis_controller(axis_cfg, d.period_s, new)
    except (ValueError, TypeError) as err:
        return C.refuse(str(err))
    if ctl.command_kind != ax.controller.command_kind:
        return C.refuse("the new controller drives the motor differently; restart with a new config")
    old_rl = ax.controller.rate_loop
    if ctl.rate_loop is not None and old_rl is not None:
        # The rate loop is not what `gains` changes: the new position law drives the same
        # RatePI object (at the configured gains, state cleared), so the LOS loop and the stop
        # ramp, which hold it, drive the one the joint modes do.
        old_rl.kp, old_rl.ki = ctl.rate_loop.kp, ctl.rate_loop.ki
        old_rl.output_filter = ctl.rate_loop.output_filter   # the notch, as designed now
        old_rl.reset()
        ctl.rate_loop = old_rl
        if ctl.adaptation is not None:
            ctl.adaptation.rate_loop = old_rl
    ax.controller, ax.choice, ax.config = ctl, new, axis_cfg   # the rate loop's design is the axis's now
    # the drive's acceleration limit reads the inertia estimate of the controller in charge
    from ..control.build import drive_accel_limit
    ax.generator.drive_accel = drive_accel_limit(ax.config, inertia_source=ctl.adaptation)
    rate = axis_cfg.control.rate
    d.event("gains", ax.name, None, f"controller {new.controller or ax.config.control.controller}, "
                                    f"kp {new.kp}, ki {new.ki}, kd {new.kd}" + (
                                        f"; rate loop {rate.bandwidth_hz:g} Hz, notch {rate.notch_hz}"
                                        if axis_cfg.control.structure == "cascade" else ""))
    return {"ok": True, **gains(ax)}


def _excite(d, cmd, targets) -> dict:
    return d.excitations.begin(targets[0], cmd, d.t_now)


def _console_lost(d, cmd) -> dict:
    """No attached console heard for ``lost_after_s``: ``hold`` stops every axis's motion
    where it is (as ``stop``: a LOS mode is left); ``stop`` latches ``console_lost`` (the
    controlled stop, then output off) if an axis is enabled."""
    enabled = [a for a in d.axes if a.lifecycle.state == ENABLED]
    what = (f"no attached console heard for {cmd.lost_s:.1f} s: " +
            ("nothing enabled, nothing to do" if not enabled else
             "the axes stop and hold where they are" if cmd.action == "hold" else "controlled stop"))
    d.event("console", None, "console_lost", what)
    if enabled and cmd.action == "hold":
        _stop(d, C.Stop(axis=None), list(d.axes))
    elif enabled:
        d.latch(None, "console_lost", what)
    return {"ok": True, "action": cmd.action if enabled else "none"}


TURRET_VERBS["console_lost"] = _console_lost
AXIS_VERBS = {"excite": _excite, "enable": _enable, "disable": _disable, "clear_faults": _clear_faults, "stop": _stop,
              "move": _move, "rate": _rate, "step": _step, "gains": _gains}


def _validate(d, cmd, verb: str, ax) -> dict | None:
    """Every field against the axis's limits and state; a move or jog that takes over a step
    is checked from where the axis is (and then rebased there)."""
    takeover = ax.stepping and verb in ("move", "rate")
    gen = V.GeneratorView(ax.position, ax.position, HOLD, ax.gyro.guard.last) if takeover else ax.generator
    refusal = V.check(cmd, ax.config, ax.rate_limit, gen, ax.controller.structure, ax.name, d.period_s, ax.choice)
    if refusal is None and takeover:
        _rebase_to_axis(ax)
    return refusal


def handle(d, cmd) -> dict:
    """Apply one command to the daemon ``d``; the reply says ok or why not."""
    verb = type(cmd).__struct_config__.tag
    turret = TURRET_VERBS.get(verb)
    if turret is not None:
        return turret(d, cmd)
    every = getattr(cmd, "axis", "") is None
    names = [a.name for a in d.axes] if every else [cmd.axis]
    targets = []
    for n in names:
        ax = d.by_name.get(n)
        if ax is None:
            return C.refuse(f"no axis {n!r}; axes: {', '.join(d.by_name)}")
        targets.append(ax)
    for ax in targets:
        refusal = ax.lifecycle.allows(verb)
        if refusal and not (verb in ANY_STATE_WHEN_ALL and every):
            return C.refuse(f"{ax.name}: {refusal}")
    if verb in SIGHT_DRIVEN and d.sight.mode != "joint" and targets[0] in (d.sight.az, d.sight.el):
        return C.refuse(f"{targets[0].name}: driven by the LOS mode {d.sight.mode}; send joint first")
    if verb in EXCITE_BUSY and targets[0].excite is not None:
        return C.refuse(f"{targets[0].name} runs an identification excitation: stop it first")
    if verb in VALIDATED:
        refusal = _validate(d, cmd, verb, targets[0])
        if refusal is not None:
            return refusal
    handler = AXIS_VERBS.get(verb)
    if handler is None:
        return C.refuse(f"unhandled command {verb!r}")
    return handler(d, cmd, targets)


STATUS_EVERY_S = 0.1   # a status snapshot at least this often, for the telemetry process to answer from


def apply_waiting(d) -> None:
    """At a cycle boundary: every safety command waiting (estop, disable, stop) first, then at
    most one other (see :meth:`~turretd.daemon.runtime.NullPort.poll_all`), each applied. A
    command link that is lost (the telemetry process gone) is a turret fault: nobody could
    stop a jog.

    A port that answers the read-only verbs itself (``port.answers_status``: the telemetry
    process) gets a status snapshot every ``STATUS_EVERY_S`` of loop time and at every
    boundary where a command was applied or an event announced, *before* the replies: a
    client that asks ``status`` after its command's reply sees the command applied."""
    port = d.port
    reqs = port.poll_all()
    if port.lost and not d.link_lost:
        d.link_lost = True
        d.latch(None, "command_link_lost", "the command pipe from the telemetry process closed")
    replies = []
    for req_id, cmd in reqs:
        try:
            reply = handle(d, cmd)
        except Exception as err:  # a command must never take the loop down
            reply = C.refuse(f"internal error: {type(err).__name__}: {err}")
        replies.append((req_id, reply))
    if port.answers_status and (replies or d.events_since_status or d.t_now >= d.status_due_t):
        port.status({"status": status(d), **_faults(d, None)})
        d.events_since_status = 0
        d.status_due_t = d.t_now + STATUS_EVERY_S
    for req_id, reply in replies:
        port.reply(req_id, reply)
