"""What the daemon reports: the live status (answered to ``status``) and the run's result
(from the trace, after the run). Read-only views of the loop's objects; nothing here runs
inside the cycle."""

from __future__ import annotations

import msgspec
import numpy as np

from turretd.analysis.metrics import window_metrics
from turretd.control.trajectory import HOLD, JOG

from .lifecycle import ENABLED
from .record import mode_of
from .stats import percentiles_us


def gains(ax) -> dict:
    c = ax.config.control
    law = ax.controller.law
    out = {"structure": ax.controller.structure, "controller": ax.choice.controller or c.controller,
           "kp": law.kp, "ki": getattr(law, "ki", None), "kd": getattr(law, "kd", None)}
    rl = ax.controller.rate_loop
    if rl is not None:   # the rate loop running (`gains` may have changed it from the file's)
        n = c.rate
        out["rate_loop"] = {"bandwidth_hz": n.bandwidth_hz, "kp_a_per_rad_s": rl.kp, "ki_a_per_rad": rl.ki,
                            "notch_hz": n.notch_hz, "notch_width_hz": n.notch_width_hz if n.notch_hz else None,
                            "notch_depth_db": n.notch_depth_db if n.notch_hz else None}
    return out


def _links(ax) -> dict:
    d = ax.devices
    return {"encoder": d.encoder.health.as_dict(), "gyro": d.gyro.health.as_dict(),
            "feedback": d.feedback.health.as_dict()}


def axis_status(ax) -> dict:
    enc, gyro = ax.devices.encoder.latest, ax.devices.gyro.latest
    gen = ax.generator
    pos = ax.position if enc else None
    settled = (ax.lifecycle.state == ENABLED and gen.mode == HOLD and pos is not None
               and ax.settle.settled)   # inside the band for the dwell (turretd.control.settle)
    return {"state": ax.lifecycle.state, "mode": mode_of(ax),
            "position_rad": pos, "rate_rad_s": ax.gyro.guard.last if gyro else None,
            "reference_rad": gen.position, "target_rad": gen.target if gen.mode != JOG else None,
            "settled": settled, "fault": ax.lifecycle.fault.as_dict() if ax.lifecycle.fault else None,
            "gyro_minus_encoder_rad_s": ax.cross.last,
            **gains(ax), "limits": msgspec.to_builtins(ax.config.limits), "links": _links(ax)}


def status_line(d) -> str:
    """One line for systemd's STATUS=."""
    states = ", ".join(f"{a.name} {a.lifecycle.state}" for a in d.axes)
    return f"{d.cycles} cycles, {d.missed_cycles} missed; {states}"


def status(d) -> dict:
    return {"turret": d.turret.name, "axes": {ax.name: axis_status(ax) for ax in d.axes}, "t_s": d.t_now,
            "los": {**d.sight.status(), **({"ins_link": d.ins_link.health.as_dict()}
                                           if getattr(d, "ins_link", None) is not None else {})},
            "loop": {"rate_hz": d.cfg.loop.rate_hz, "cycles": d.cycles, "missed_cycles": d.missed_cycles,
                     "lateness_us": d.last_lateness_ns / 1e3, "compute_us": d.last_compute_ns / 1e3,
                     "unknown_frames": d.router.unknown}}


def _axis_result(d, ax, t, n: int, settling_band: float) -> dict:
    out = {"fault": ax.fault,
           "max_age_s": {"encoder": ax.encoder.watch.max_age_s, "gyro": ax.gyro.watch.max_age_s},
           "max_quiet_cycles": {"encoder": ax.encoder.watch.worst, "gyro": ax.gyro.watch.worst,
                                "feedback": ax.feedback.worst},
           "max_gyro_minus_encoder_rad_s": ax.cross.worst, "links": _links(ax),
           "commands_refused": ax.devices.command.refused}
    moves = d.profile.moves[ax.name]
    if moves:
        s = {k: np.frombuffer(v, dtype=float)[:n] for k, v in d.trace.signals[ax.name].items()}
        t0 = d.profile_t0 or 0.0   # the profile's times count from its start
        t_move, target = moves[0]
        t_end = (moves[1][0] if len(moves) > 1 else d.cfg.profile.duration_s) + t0
        t_move += t0
        before = s["reference"][t < t_move]   # the step starts from where the reference was
        inside = s["position"][(t >= t_move) & (t < t_end)]
        y0 = float(before[-1]) if before.size else (float(inside[0]) if inside.size else 0.0)
        m = window_metrics(t, s["position"], s["command"], t_move, t_end, y0, target, settling_band)
        if m is not None:
            out.update(m)
    return out


def result(d, settling_band: float = 0.02) -> dict:
    tr = d.trace
    n = tr.n
    t = np.frombuffer(tr.t, dtype=float)[:n]
    out = {"axes": {ax.name: _axis_result(d, ax, t, n, settling_band) for ax in d.axes}, "faults": d.faults,
           "cycles": n, "transport": d.transport.stats.as_dict(), "transport_name": d.transport.name,
           "serial_links": {t_.name: t_.stats.as_dict() for t_ in d.extra_transports},
           "unknown_frames": d.router.unknown}
    lat = np.frombuffer(tr.lateness_ns, dtype=np.int64)[:n]
    out["loop"] = {"rate_hz": d.cfg.loop.rate_hz, "lateness_us": percentiles_us(lat),
                   "missed_cycles": d.missed_cycles, "max_overrun_level": d.max_overrun_level,
                   "bus_reader": "loop" if d.poller else "thread", "threads": d.threads_at_arming}
    out["compute_us"] = percentiles_us(np.frombuffer(tr.stage_ns["total"], dtype=np.int64)[:n])
    out["stages_us"] = {k: percentiles_us(np.frombuffer(v, dtype=np.int64)[:n])
                        for k, v in tr.stage_ns.items() if k != "total"}
    return out
