"""The fault campaign's line-of-sight part: faults of the ship's INS while the turret
stabilises on a rolling deck, and of the video tracker while it tracks the weaving boat, in
the co-simulation (simulated time, the INS's NMEA 2000 frames and the tracker's frames on
the in-memory bus; the NMEA 0183 INS's ``$PASHR`` lines on a memory serial line).

A tracker fault is no axis fault either: a tracker fallen silent (or dead, or stuck on no
target) ends the track once the estimator has coasted ``tracking.max_coast_s`` without
a used frame, and the daemon leaves track for joint hold; frames lost or malformed for a
moment are counted by the tracker link and coasted through.

An INS fault is no axis fault: the axes stay drivable and sensed. The daemon's answer is
to leave the LOS mode for joint hold once the INS is stale (``turret.ins.stale_after_s``),
announce why, and refuse the LOS modes until the INS is heard again; a disturbance the
estimate rides through (a burst lost, frames malformed) is counted by the INS link and
dropped. Per scenario: what was expected, whether it happened, the time from the
injection to the fall-back (and its bound: the stale time plus one INS interval and one
cycle), the axes' states, the frames the link counted, and how far the true LOS moved
from the held one by the end (the plant's truth; the daemon never reads it).
"""

from __future__ import annotations

from dataclasses import dataclass

import msgspec

from turretd.config.schema import HilConfig, InjectionConfig, SerialLinkConfig, ShipConfig
from turretd.control.frames import angle_between, bearing_elevation
from turretd.daemon import commands as C
from turretd.harness.cosim import CoSim

SEA = ShipConfig(sea_state=5.0, speed_kn=18.0, heading_deg=135.0)
SETTLE_S = 2.0      # joint mode with both axes enabled: the LOS estimate settles
T_INJECT_S = 0.5    # after the stabilise command
T_AFTER_S = 1.0
T_TRACK_AFTER_S = 2.0   # beyond the track's coast (1 s)


@dataclass
class LosScenario:
    name: str
    injection: dict
    expect: str      # "fallback": joint hold, no axis fault; "counted": ridden through
    mode: str = "stabilise"   # or "track": the weaving boat, the tracker on it
    ins: str = "nmea2000"     # or "nmea0183": the INS's $PASHR lines on a serial line


def los_scenarios() -> list[LosScenario]:
    S = LosScenario
    return [
        S("INS silent", {"kind": "silence", "device": "ins"}, "fallback"),
        S("INS dies", {"kind": "death", "device": "ins"}, "fallback"),
        S("INS freezes 300 ms", {"kind": "freeze", "device": "ins", "duration_s": 0.3}, "fallback"),
        S("INS frames 150 ms late", {"kind": "delay", "device": "ins", "delay_s": 0.15, "duration_s": 0.5},
          "fallback"),
        S("INS loses a burst of 3 frames", {"kind": "burst", "device": "ins", "frames": 3}, "counted"),
        S("INS frames of 4 bytes for 50 ms", {"kind": "corrupt_length", "device": "ins", "duration_s": 0.05},
          "counted"),
        S("INS (NMEA 0183) silent", {"kind": "silence", "device": "ins"}, "fallback", ins="nmea0183"),
        S("INS (NMEA 0183) freezes 300 ms", {"kind": "freeze", "device": "ins", "duration_s": 0.3}, "fallback",
          ins="nmea0183"),
        S("INS (NMEA 0183) loses a burst of 3 lines", {"kind": "burst", "device": "ins", "frames": 3}, "counted",
          ins="nmea0183"),
        S("INS (NMEA 0183) lines cut to 4 bytes for 50 ms", {"kind": "corrupt_length", "device": "ins",
                                                            "duration_s": 0.05}, "counted", ins="nmea0183"),
        S("INS (NMEA 0183) lines 150 ms late", {"kind": "delay", "device": "ins", "delay_s": 0.15,
                                               "duration_s": 0.5}, "fallback", ins="nmea0183"),
        S("tracker silent", {"kind": "silence", "device": "tracker"}, "fallback", "track"),
        S("tracker dies", {"kind": "death", "device": "tracker"}, "fallback", "track"),
        S("tracker loses a burst of 4 frames", {"kind": "burst", "device": "tracker", "frames": 4}, "counted",
          "track"),
        S("tracker frames with a bad CRC for 100 ms", {"kind": "corrupt_crc", "device": "tracker",
                                                       "duration_s": 0.1}, "counted", "track"),
    ]


def _config(base: HilConfig, mode: str, ins: str = "nmea2000") -> HilConfig:
    turret = msgspec.structs.replace(base.turret, ship=SEA)
    sim = msgspec.structs.replace(base.sim, ins=True, faults=[], hub=None,
                                  target="weave" if mode == "track" else "none")
    cfg = msgspec.structs.replace(base, turret=turret, sim=sim)
    if ins == "nmea0183":   # the co-simulation's memory line (turretd.harness.cosim.MemoryLine)
        line = SerialLinkConfig(url="memory://", baudrate=115200, protocol="nmea0183")
        cfg = msgspec.structs.replace(cfg, serial={**cfg.serial, "ins_line": line},
                                      device_links={**cfg.device_links, "ins": "ins_line"})
    return cfg


def _engage_track(cs: CoSim) -> dict:
    """The operator's part: point where the boat is (the cue: the simulator's truth, as a
    radar's), again where it has gone, wait for a confirmed track, then ``track``."""
    d, target = cs.daemon, cs.sim.aux.target
    for _ in range(2):
        b, e = bearing_elevation(target.direction(cs.t + 1.0).unit)
        if not d.handle(C.Point(bearing_rad=b, elevation_rad=e)).get("ok"):
            break
        for _ in range(int(5.0 / cs.period)):
            cs.step()
            if d.sight.mode == "point":
                break
    for _ in range(int(3.0 / cs.period)):
        cs.step()
        if d.sight.status().get("track", {}).get("state") == "tracking":
            break
    return d.handle(C.Track())


def run_los_scenario(base: HilConfig, sc: LosScenario) -> dict:
    cfg = _config(base, sc.mode, sc.ins)
    cs = CoSim(cfg, trace_s=0.1)
    d = cs.daemon
    for name in ("az", "el"):
        d.handle(C.Enable(axis=name))
    cs.run(SETTLE_S)
    reply = _engage_track(cs) if sc.mode == "track" else d.handle(C.Stabilise())
    out = {"fault": sc.name, "expected": sc.expect, "mode": sc.mode, "ins": sc.ins, "engaged": bool(reply.get("ok"))}
    if not reply.get("ok"):
        out.update(ok=False, why=reply.get("reason"))
        return out
    held = cs.sim.plant.los()
    cs.run(T_INJECT_S)
    t_inj = cs.t
    inj = msgspec.convert({**sc.injection, "at_s": cs.t}, InjectionConfig)   # lock-step: simulator time
    cs.sim.faults.add(inj)
    t_fallback = None
    worst = 0.0
    for _ in range(int(round((T_TRACK_AFTER_S if sc.mode == "track" else T_AFTER_S) / cs.period))):
        cs.step()
        if t_fallback is None and d.sight.mode == "joint":
            t_fallback = cs.t
        if t_fallback is None and sc.mode == "stabilise":
            worst = max(worst, angle_between(held, cs.sim.plant.los()))
    axes_ok = all(a.lifecycle.state == "enabled" and a.lifecycle.fault is None for a in d.axes)
    if sc.mode == "track":
        health = d.tracker_link.health.as_dict() if d.tracker_link is not None else {}
        tr = cfg.sim.tracker
        # the last used frame was captured up to a frame interval and the latency before the
        # injection; the track is lost max_coast_s after that capture
        bound_ms = 1e3 * (cfg.turret.tracking.max_coast_s + cs.period)
        out.update(link=health, track_at_end=d.sight.status().get("track", {}).get("state"),
                   tracker_rate_hz=tr.rate_hz)
    else:
        health = d.ins_link.health.as_dict() if d.ins_link is not None else {}
        ins = cfg.turret.ins
        bound_ms = 1e3 * (ins.stale_after_s + 1.0 / ins.rate_hz + cs.period)
        out.update(ins_link=health, los_moved_while_stabilised_urad=round(worst * 1e6, 1))
    out.update(mode_at_end=d.sight.mode, axes_enabled_no_fault=axes_ok,
               fallback_ms=None if t_fallback is None else round(1e3 * (t_fallback - t_inj), 1),
               bound_ms=round(bound_ms, 1))
    if sc.expect == "fallback":
        # a lost track must have coasted first (not fallen back at once for another reason)
        floor_ms = 0.8e3 * cfg.turret.tracking.max_coast_s if sc.mode == "track" else 0.0
        out["ok"] = (axes_ok and t_fallback is not None
                     and floor_ms <= out["fallback_ms"] <= bound_ms + 1e-6)
    else:
        counted = sum(v for k, v in health.items()
                      if k not in ("frames", "rate_frames", "headings") and isinstance(v, int))
        out["ok"] = axes_ok and t_fallback is None and counted > 0
    return out


def run_los_campaign(base: HilConfig, only: list[str] | None = None) -> dict:
    results = [run_los_scenario(base, sc) for sc in los_scenarios()
               if not only or any(o in sc.name for o in only)]
    return {"los_results": results, "all_los_ok": all(r["ok"] for r in results)}
