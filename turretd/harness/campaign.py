"""The fault campaign: every kind of injected fault against a moving turret, one at a time.

Each scenario runs the real daemon against the real simulator devices, co-simulated tick
by tick in simulated time (:class:`turretd.harness.cosim.CoSim`): deterministic, and far faster
than real time. Both axes are moving when the
fault is injected at ``T_INJECT``. The daemon's fault events go to an MCAP file through
the same :class:`turretd.telemetry.recording.Recorder` the telemetry process uses, and the
file is read back.

Per scenario the result says what was expected (a fault, or a disturbance that must be
counted and ridden through), whether that happened, how long detection took in simulated
time, what the daemon latched, whether every affected driver's output was off from one
cycle after detection to the end (``motor_safe``), where the axis came to rest, and whether
the recording shows the fault, and how the scenario's axis stopped: its stop category, the
distance and time to standstill after detection, beside the ideal stopping distance
``v²/(2·a_max)`` from its rate at detection (the goal for category 1: within 1.2 x that plus
one cycle's travel). Where the issue sets a bound (stale sensor: its age plus one
cycle; the driver after the daemon dies or freezes: the host timeout plus one cycle) the
result has ``bound_ms`` and ``within_bound``.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass

import msgspec

from turretd.config.schema import HilConfig, InjectionConfig, LoopConfig, ProfileConfig, SimConfig
from turretd.harness.cosim import CoSim
from turretd.daemon import commands as C
from turretd.daemon.loop import NullPort
from turretd.telemetry.records import Event
from turretd.telemetry.recording import Recorder, iter_messages

T_INJECT = 1.5          # s of simulated time: both axes are in the middle of a move
T_AFTER = 2.5           # s simulated after the injection
AZ_MOVE_RAD, AZ_RATE = 3.0, 1.0     # relative move of the azimuth at this rate
EL_TARGET, EL_RATE = 1.2, 0.5


class _RecordingPort(NullPort):
    """Events to an MCAP file, as the telemetry process records them."""

    def __init__(self, recorder: Recorder, clock):
        self.recorder, self.clock = recorder, clock

    def event(self, event: dict) -> None:
        self.recorder.write("/turret/events", Event(**event), int(self.clock() * 1e9))


@dataclass
class Scenario:
    name: str
    injection: InjectionConfig | None = None
    expect: str = "fault"             # "fault", or "counted": ridden through, only counted
    daemon: str | None = None         # "death" or "freeze" of the daemon itself
    freeze_s: float = 0.0
    command: object | None = None     # a command instead of an injection
    bound: str | None = None          # "stale", "feedback", "host_timeout"
    driver_alone: bool = False        # the driver cannot hear the host: only its watchdog acts
    loop: dict | None = None          # loop settings of this scenario (e.g. estop_category)


def _inj(kind, axis="az", device=None, **kw) -> InjectionConfig:
    return InjectionConfig(kind=kind, at_s=T_INJECT, axis=axis, device=device, **kw)


def scenarios() -> list[Scenario]:
    S = Scenario
    return [
        S("drop one encoder frame", _inj("burst", device="encoder", frames=1), expect="counted"),
        S("drop a burst of 5 gyro frames", _inj("burst", device="gyro", frames=5), expect="counted"),
        S("drop 30 % of encoder frames", _inj("drop", device="encoder", probability=0.3, duration_s=1.0)),
        S("encoder silent", _inj("silence", device="encoder"), bound="stale"),
        S("gyro silent", _inj("silence", device="gyro"), bound="stale"),
        S("driver feedback silent", _inj("silence", device="driver"), bound="feedback"),
        S("encoder frames 80 ms late", _inj("delay", device="encoder", delay_s=0.08, duration_s=0.5), bound="stale"),
        S("encoder CRC errors", _inj("corrupt_crc", device="encoder", duration_s=0.2)),
        S("gyro frames of 7 bytes", _inj("corrupt_length", device="gyro", duration_s=0.2)),
        S("encoder counter skips", _inj("corrupt_counter", device="encoder", duration_s=0.2)),
        S("corrupted commands to the driver", _inj("corrupt_crc", device="driver", duration_s=0.2)),
        S("encoder stuck", _inj("stuck", device="encoder")),
        S("gyro stuck", _inj("stuck", device="gyro")),
        S("encoder jumps 0.2 rad", _inj("encoder_jump", device="encoder", magnitude=0.2)),
        S("elevation encoder jumps past its limit", _inj("encoder_jump", axis="el", device="encoder", magnitude=1.0)),
        S("gyro bias step 1 rad/s", _inj("gyro_bias", device="gyro", magnitude=1.0)),
        S("driver over-current", _inj("driver_overcurrent", device="driver", magnitude=31.0)),
        S("driver over-temperature", _inj("driver_overtemp", device="driver", magnitude=100.0)),
        S("driver bus voltage sag", _inj("driver_bus_voltage", device="driver", magnitude=12.0)),
        S("CAN bus-off for 200 ms", _inj("bus_off", axis=None, duration_s=0.2), driver_alone=True),
        S("encoder dies", _inj("death", device="encoder"), bound="stale"),
        S("gyro dies", _inj("death", device="gyro"), bound="stale"),
        S("driver dies", _inj("death", device="driver"), bound="feedback"),
        S("encoder freezes 200 ms", _inj("freeze", device="encoder", duration_s=0.2), bound="stale"),
        S("driver freezes 500 ms", _inj("freeze", device="driver", duration_s=0.5), bound="feedback",
          driver_alone=True),
        S("daemon dies", daemon="death", bound="host_timeout", driver_alone=True),
        S("daemon freezes 500 ms", daemon="freeze", freeze_s=0.5, bound="host_timeout", driver_alone=True),
        S("emergency stop", command=C.Estop()),
        S("emergency stop, category 1", command=C.Estop(), loop={"estop_category": 1}),
    ]


def _config(base: HilConfig, injection: InjectionConfig | None, loop: dict | None = None) -> HilConfig:
    sim = msgspec.structs.replace(base.sim, faults=[injection] if injection else [], hub=None)
    return msgspec.structs.replace(base, sim=sim, profile=ProfileConfig(), loop=msgspec.structs.replace(
        base.loop, lockstep=False, **(loop or {})))


def run_scenario(base: HilConfig, sc: Scenario, record_dir: str) -> dict:
    cfg = _config(base, sc.injection, sc.loop)
    P = cfg.turret.period_s
    clock = [0.0]   # the recorder is made before the co-simulation whose clock it reads
    recorder = Recorder(record_dir, "".join(c if c.isalnum() else "_" for c in sc.name)[:40], {},
                        clock=lambda: 1e9 + clock[0])
    cs = CoSim(cfg, port=_RecordingPort(recorder, lambda: clock[0]))
    daemon, sim = cs.daemon, cs.sim
    names = [a.name for a in daemon.axes]
    daemon.enable_all()
    for cmd in (C.Move(axis="az", position_rad=AZ_MOVE_RAD, relative=True, rate_rad_s=AZ_RATE),
                C.Move(axis="el", position_rad=EL_TARGET, rate_rad_s=EL_RATE)):
        if cmd.axis in daemon.by_name:
            reply = daemon.handle(cmd)
            assert reply["ok"], reply
    n_inject = int(round(T_INJECT / P))   # device ticks (the co-simulation's k) since tick 0
    n_end = n_inject + int(round(T_AFTER / P))
    # The daemon runs no cycle from the injection on when it dies, or until it resumes.
    resume = n_end + 1 if sc.daemon == "death" else (n_inject + int(round(sc.freeze_s / P)) if sc.daemon
                                                      else n_inject)
    # on_log[i], pos_log[i], rate_log[i]: after tick i + 1. The ticks the daemon spent arming
    # its streams (every output off) come first.
    start = [sim.plant.axes[j].position_rad for j in range(len(names))]
    on_log: list[list[bool]] = [[False] * len(names) for _ in range(cs.k - 1)]
    pos_log: list[list[float]] = [list(start) for _ in range(cs.k - 1)]
    rate_log: list[list[float]] = [[0.0] * len(names) for _ in range(cs.k - 1)]
    for k in range(cs.k, n_end + 1):
        if k > cs.k:
            clock[0] = k * P
            down = sc.daemon is not None and n_inject <= k < resume
            cs.step(cycle=not down, missed=resume - n_inject if sc.daemon and k == resume else 0,
                    command=sc.command if k == n_inject else None)
        on_log.append([sim.driver_output_on(j) for j in range(len(names))])
        pos_log.append([sim.plant.axes[j].position_rad for j in range(len(names))])
        rate_log.append([sim.plant.axes[j].rate_rad_s for j in range(len(names))])
    recorder.close()
    recorded = _recorded_faults(recorder.files)
    return _verdict(cfg, sc, daemon, sim, names, on_log, pos_log, rate_log, n_inject, recorded)


def _recorded_faults(files) -> set[str]:
    codes = set()
    for path in files:
        for topic, _, _, _, _, data in iter_messages(path):
            if topic == "/turret/events":
                ev = msgspec.json.decode(data)
                if ev.get("kind") == "fault":
                    codes.add(ev.get("code"))
    return codes


def _verdict(cfg, sc, daemon, sim, names, on_log, pos_log, rate_log, n_inject, recorded) -> dict:
    P = cfg.turret.period_s
    t_inj = n_inject * P
    faults = [f for f in daemon.faults if f["t_s"] >= t_inj - 1e-9]
    early = [f for f in daemon.faults if f["t_s"] < t_inj - 1e-9]
    out = {"fault": sc.name, "expected": sc.expect}
    if sc.daemon is not None:
        # The driver must notice by itself: its watchdog trips on the silence.
        trips = [d.tripped_at_s for d in sim.stats.drivers if d.tripped_at_s is not None]
        detected = len(trips) == len(names)
        t_det = max(trips) if detected else None
        last_host = t_inj - P  # the daemon's last cycle before it died or froze
        affected = list(range(len(names)))
        out["detected_by"] = "driver watchdog" + (f"; daemon after resuming: {sorted({f['code'] for f in faults})}"
                                                  if faults else "")
        out["detection_ms"] = None if t_det is None else round(1e3 * (t_det - last_host), 3)
    elif sc.expect == "counted":
        h = daemon.by_name[sc.injection.axis].devices
        link = {"encoder": h.encoder, "gyro": h.gyro, "driver": h.feedback}[sc.injection.device]
        detected = (link.health.counter_gaps + link.health.errors) > 0 and not faults
        out["detected_by"] = f"counted: {link.health.as_dict()}"
        out["detection_ms"] = None
        affected = []
        t_det = None
    else:
        detected = bool(faults)
        t_det = faults[0]["t_s"] if faults else None
        out["detected_by"] = ", ".join(sorted({f"{f['code']} ({f['axis']})" for f in faults}))
        out["detection_ms"] = None if t_det is None else round(1e3 * (t_det - t_inj), 3)
        affected = sorted({names.index(f["axis"]) for f in faults})
    out["detected"] = bool(detected) and not early
    if early:
        out["false_faults_before"] = early
    # motor_safe: every affected driver's output off, and staying off to the end, within one
    # cycle of detection; where the driver cannot hear the host (bus-off, a frozen driver, a
    # dead or frozen daemon) within its own watchdog's timeout plus one cycle of the fault.
    # A ridden-through disturbance must leave every axis under control (no fault, driven).
    off_ms = {}
    for j in affected:
        last_on = max((k for k in range(n_inject, len(on_log)) if on_log[k][j]), default=n_inject - 1)
        off_ms[names[j]] = round(1e3 * ((last_on + 2) * P - t_inj), 3)  # on_log[k] is tick k + 1
    out["output_off_ms"] = off_ms
    if sc.expect == "counted":
        safe = all(all(row) for row in on_log[n_inject:])
    elif t_det is None or not affected:
        safe = False
    elif sc.driver_alone:
        limit = 1e3 * (cfg.sim.host_timeout_s + P)
        safe = all(v <= limit + 1e-6 for v in off_ms.values())
        out["output_off_bound_ms"] = round(limit, 3)
    else:
        # Category 0: off within one cycle of detection. Category 1 (a controlled stop): off
        # by the end of the monitored ramp, at the latest its time limit + one cycle.
        cat1 = any(f.get("stop_category") == 1 for f in faults)
        limit = 1e3 * (t_det - t_inj + P + (cfg.loop.ss1_time_limit_s if cat1 else 0.0))
        safe = all(v <= limit + 1e-6 for v in off_ms.values())
        out["output_off_bound_ms"] = round(limit, 3)
    out["motor_safe"] = bool(safe)
    out.update(_stop_figures(cfg, sc, names, faults, affected, t_det, pos_log, rate_log))
    out["action"] = ("rode through" if sc.expect == "counted" else
                     "output off, brake on: " + ", ".join(names[j] for j in affected) if affected else "none")
    end, at_det = pos_log[-1], pos_log[min(len(pos_log) - 1, int(t_det / P))] if t_det else pos_log[-1]
    rates = [sim.plant.axes[j].rate_rad_s for j in range(len(names))]
    out["rest_rad"] = {names[j]: round(end[j], 4) for j in range(len(names))}
    out["moved_after_detection_rad"] = {names[j]: round(end[j] - at_det[j], 4) for j in affected}
    out["at_rest"] = all(abs(rates[j]) < 1e-3 for j in affected) if affected else None
    codes = {f["code"] for f in faults}
    if sc.daemon == "death" or sc.expect == "counted":
        out["recorded"] = None   # nothing to record: a dead daemon records nothing; a counted
        # disturbance is in the link counters (status, telemetry), not an event
    else:
        out["recorded"] = bool(codes) and codes <= recorded
    bound = _bound_ms(cfg, sc)
    if bound is not None:
        out["bound_ms"] = round(bound, 3)
        out["within_bound"] = out["detection_ms"] is not None and out["detection_ms"] <= bound + 1e-6
    return out


def _stop_figures(cfg, sc, names, faults, affected, t_det, pos_log, rate_log) -> dict:
    """How the scenario's axis (the injection's, else az) came to rest after detection: the
    stop category it got, the distance and time to standstill, and the ideal stopping
    distance v²/(2·a_max) from its true rate at detection. The issue's goal for category 1:
    within 1.2 x the ideal distance plus one cycle's travel."""
    P = cfg.turret.period_s
    axis = sc.injection.axis if sc.injection is not None and sc.injection.axis else names[0]
    j = names.index(axis)
    out = {"stop_axis": axis, "stop_category": None, "stop_distance_rad": None,
           "ideal_stop_distance_rad": None, "stop_time_s": None, "stop_within_goal": None}
    if t_det is None or j not in affected:
        return out
    cats = [f.get("stop_category") for f in faults if f["axis"] == axis]
    cat = next((c for c in cats if c is not None), 0 if sc.daemon or sc.driver_alone else None)
    i = min(len(pos_log) - 1, max(0, int(round(t_det / P)) - 1))   # the tick of detection
    v = abs(rate_log[i][j])
    a = cfg.turret.axes[axis].limits.accel_max_rad_s2
    rest = next((k for k in range(i, len(rate_log)) if all(abs(r[j]) < 1e-3 for r in rate_log[k:k + 20])), None)
    end = pos_log[-1][j] if rest is None else pos_log[rest][j]
    ideal = v * v / (2.0 * a)
    out.update(stop_category=cat, stop_distance_rad=round(abs(end - pos_log[i][j]), 5),
               ideal_stop_distance_rad=round(ideal, 5),
               stop_time_s=None if rest is None else round((rest - i) * P, 4),
               stop_rate_rad_s=round(v, 4))
    if cat == 1:
        out["stop_goal_rad"] = round(1.2 * ideal + v * P, 5)
        out["stop_within_goal"] = out["stop_distance_rad"] <= out["stop_goal_rad"] + 1e-9
    return out


def _bound_ms(cfg: HilConfig, sc: Scenario) -> float | None:
    P = cfg.turret.period_s
    if sc.bound == "stale":
        return 1e3 * (cfg.loop.stale_after_s + P)
    if sc.bound == "feedback":
        return 1e3 * (cfg.loop.feedback_stale_after_s + P)
    if sc.bound == "host_timeout":
        return 1e3 * (cfg.sim.host_timeout_s + P)
    return None


def run_campaign(base: HilConfig, only: list[str] | None = None) -> dict:
    results = []
    with tempfile.TemporaryDirectory(prefix="turretd-campaign-") as rec:
        for sc in scenarios():
            if only and not any(o in sc.name for o in only):
                continue
            results.append(run_scenario(base, sc, rec))
    return {"results": results,
            "all_detected": all(r["detected"] for r in results),
            "all_motor_safe": all(r["motor_safe"] for r in results),
            "all_within_bound": all(r.get("within_bound", True) for r in results),
            "all_stops_within_goal": all(r.get("stop_within_goal") is not False for r in results)}


def default_base() -> HilConfig:
    from turretd.config.load import load_turret
    return HilConfig(turret=load_turret("geared-50kg"), loop=LoopConfig(), sim=SimConfig(hub=None))
