"""Faults: the lifecycle with e-stop, the guards, the simulator's injection, the daemon's
watchdogs in simulated time, the fault table, and the whole fault campaign."""

import json
import math

import msgspec
import pytest

from drivers.protocol import catalogue
from plantsim.faults import FaultInjector
from turretd.config.load import config_dir, load_hil
from turretd.config.schema import HilConfig, InjectionConfig, LimitsConfig, LoopConfig, SimConfig
from turretd.daemon import commands as C
from turretd.daemon.faults import SPECS, markdown
from turretd.daemon.guards import AxisGuard, LeakyBucket, nearest_equivalent, unwrap
from turretd.daemon.lifecycle import ENABLED, ESTOP, FAULT, IDLE, Lifecycle
from turretd.errors import ConfigError
from turretd.harness.campaign import default_base, run_campaign
from turretd.harness.cosim import CoSim


# -- lifecycle ---------------------------------------------------------------------------
def test_estop_overrides_a_fault_is_allowed_everywhere_and_needs_an_explicit_clear():
    lc = Lifecycle()
    lc.sensors_live()
    assert lc.enable() is None and lc.state == ENABLED
    assert lc.latch("stale_gyro", "quiet", 1.0) and lc.state == FAULT
    assert lc.allows("estop") is None
    assert lc.latch("estop", "pressed", 2.0) and lc.state == ESTOP and lc.fault.code == "estop"
    assert not lc.latch("overspeed", "later", 3.0) and lc.fault.code == "estop"  # kept
    assert "emergency stop" in lc.allows("enable")
    assert lc.clear(None) is None and lc.state == IDLE


# -- guards -------------------------------------------------------------------------------
def test_a_leaky_bucket_counts_single_errors_and_trips_on_a_burst():
    b = LeakyBucket(10, 1.0)
    for _ in range(100):   # one error every 200 ms, for 20 s: never over 10
        assert not b.add(1, 0.2)
    assert b.add(11, 0.01)
    assert not b.calm
    b.add(0, 2.0)
    assert b.level == 0 and b.calm


def test_unwrap_makes_a_one_turn_encoder_continuous_and_moves_go_the_short_way():
    pos = 3.0
    for raw in (3.1, -3.1, -2.9, 3.0 - 2 * math.pi):  # crossing +π going up
        pos = unwrap(pos, raw)
    assert pos == pytest.approx(3.0 + 2 * math.pi - 2 * math.pi)  # back where it came from
    pos = unwrap(3.1, -3.1)
    assert pos == pytest.approx(2 * math.pi - 3.1)
    assert nearest_equivalent(10.0, 0.0) == pytest.approx(4 * math.pi)
    assert nearest_equivalent(3.0, -3.0) == pytest.approx(2 * math.pi - 3.0)


def test_the_following_error_allowance_of_a_step_shrinks_with_the_error(geared):
    g = AxisGuard(geared.axes["el"], 2.0, True)
    assert g.motion(0.0, 0.0, 0.0) is None
    assert g.motion(0.5, 0.0, 0.0)[0] == "following_error"  # 0.5 > 0.25
    g.stepped(0.5)
    assert g.motion(0.5, 0.0, 0.0) is None          # the step itself
    assert g.motion(0.5, 0.45, 0.1) is None         # converging: allowance down to its floor 0.125
    assert g.motion(0.5, 0.8, 0.1) is None          # an overshoot of 0.3 rad is within 0.25 + 0.125
    assert g.motion(0.5, 0.1, 0.1)[0] == "following_error"  # 0.4 rad back: beyond it
    g.smooth()
    g.motion(0.5, 0.5, 0.0)
    assert g.allowance == 0.0 and g.motion(0.5, 0.2, 0.0)[0] == "following_error"
    assert g.motion(0.0, 1.6, 0.0)[0] == "position_limit"
    assert g.motion(0.0, 0.0, 3.5)[0] == "overspeed"
    assert g.feedback(0.5, 24.0, 30.0) is None
    assert g.feedback(5.0, 24.0, 30.0)[0] == "overcurrent"
    assert g.feedback(0.5, 12.0, 30.0)[0] == "bus_voltage"
    assert g.feedback(0.5, 24.0, 95.0)[0] == "overtemperature"


# -- the simulator's injection -------------------------------------------------------------
def _frames(inj, device="encoder", n=10, k=0):
    fi = FaultInjector(["az", "el"], [inj])
    enc = catalogue().for_axis("ENC_POS", k)
    out = []
    for tick in range(n):
        fi.advance(tick * 1e-3)
        fi.outgoing(k, device, lambda i, d: out.append((tick, d)), enc.frame_id, enc.pack((0.1 * tick, 0), tick))
        fi.release_delayed()
    return out, enc


def test_a_burst_drops_exactly_its_frames_and_only_on_its_device():
    out, _ = _frames(InjectionConfig(kind="burst", at_s=0.002, axis="az", device="encoder", frames=3))
    assert [t for t, _ in out] == [0, 1, 5, 6, 7, 8, 9]
    out, _ = _frames(InjectionConfig(kind="burst", at_s=0.002, axis="az", device="gyro", frames=3))
    assert len(out) == 10
    out, _ = _frames(InjectionConfig(kind="silence", at_s=0.002, axis="el"), k=0)
    assert len(out) == 10


def test_corrupted_counters_are_valid_frames_with_gaps_and_delays_arrive_late():
    out, enc = _frames(InjectionConfig(kind="corrupt_counter", at_s=0.0, axis="az", device="encoder"), n=4)
    counters = [enc.unpack(d)[1] for _, d in out]  # every frame passes its CRC
    assert counters == [1, 3, 5, 7]
    out, enc = _frames(InjectionConfig(kind="delay", at_s=0.0, axis="az", device="encoder", delay_s=0.003,
                                       duration_s=0.005), n=10)
    # Late by 3 ticks while it lasts; when it ends, the newest frame overtakes the last
    # delayed ones (the daemon's drivers drop and count those as late).
    assert [(t, enc.unpack(d)[1]) for t, d in out][:5] == [(3, 0), (4, 1), (5, 5), (5, 2), (6, 6)]
    with pytest.raises(ValueError, match="axis 'tilt'"):
        FaultInjector(["az"], [InjectionConfig(kind="stuck", axis="tilt")])


def test_a_stuck_sensor_repeats_its_value_and_a_bias_adds():
    fi = FaultInjector(["az"], [InjectionConfig(kind="stuck", at_s=0.001, axis="az", device="gyro", duration_s=0.002),
                                InjectionConfig(kind="gyro_bias", at_s=0.005, axis="az", device="gyro", magnitude=0.5)])
    seen = []
    for tick, v in enumerate([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]):
        fi.advance(tick * 1e-3)
        seen.append(fi.sensor(0, "gyro", v))
    assert seen == [1.0, 2.0, 2.0, 4.0, 5.0, 6.5]


# -- the daemon's watchdogs, co-simulated -----------------------------------------------------
def _pair(geared, injections=(), **loop):
    cs = CoSim(HilConfig(turret=geared, loop=LoopConfig(**loop), sim=SimConfig(hub=None, faults=list(injections))))
    return cs.daemon, cs.sim, cs.run


def test_a_continuous_azimuth_turns_through_pi_without_a_jump(geared):
    d, sim, run = _pair(geared)
    d.enable_all()
    assert d.handle(C.Move(axis="az", position_rad=4.0, relative=True, rate_rad_s=2.0))["ok"]
    run(6.0)
    az = d.by_name["az"]
    assert not d.faults, d.faults
    true = sim.plant.axes[0].position_rad
    assert true > 3.9 and az.position == pytest.approx(true, abs=1e-4)  # unwrapped: past π, as the axis is
    assert abs(d.status()["axes"]["az"]["gyro_minus_encoder_rad_s"]) < 0.05  # no false sensor mismatch
    assert abs(az.devices.encoder.latest.value) <= math.pi          # the encoder reports one turn
    # An absolute move on a continuous axis takes the short way: 4.0 → 0.5 is 0.5 + 2π.
    r = d.handle(C.Move(axis="az", position_rad=0.5))
    assert r["target_rad"] == pytest.approx(0.5 + 2 * math.pi)


def test_a_cable_wrapped_azimuth_never_takes_the_short_way_through_its_stop(geared):
    lim = LimitsConfig(position_min_rad=-4.7, position_max_rad=4.7, rate_max_rad_s=2.0)
    az = msgspec.structs.replace(geared.axes["az"], limits=lim)
    turret = msgspec.structs.replace(geared, axes={"az": az, "el": geared.axes["el"]})
    d, sim, run = _pair(turret)
    d.enable_all()
    assert d.handle(C.Move(axis="az", position_rad=4.0, rate_rad_s=2.0))["ok"]
    run(3.0)
    # From +4.0 to -2.0: the long way (-6 rad) through 0, not +2.28 rad past the +4.7 stop.
    r = d.handle(C.Move(axis="az", position_rad=-2.0))
    assert r["target_rad"] == pytest.approx(-2.0)
    assert "below the az limit" in d.handle(C.Move(axis="az", position_rad=-3.0, relative=True))["reason"]


def test_turret_faults_latch_every_axis_and_clear_once_their_cause_is_gone(geared):
    bus_off = InjectionConfig(kind="bus_off", at_s=0.2, duration_s=0.1)
    d, sim, run = _pair(geared, [bus_off])
    d.enable_all()
    run(0.25 - sim.fault_time())   # the co-simulation starts once the daemon has armed its streams
    assert {(f["axis"], f["code"]) for f in d.faults} == {("az", "bus_off"), ("el", "bus_off")}
    assert d.handle(C.ClearFaults())["ok"] is False          # still bus-off
    run(0.1)
    r = d.handle(C.ClearFaults())
    assert r["ok"] and r["cleared"] == ["az", "el"]
    assert d.handle(C.Enable(axis="az"))["ok"]


def test_driver_trips_are_reported_by_code_and_need_the_cause_gone(geared):
    hot = InjectionConfig(kind="driver_overtemp", at_s=0.1, axis="el", device="driver", magnitude=100.0,
                          duration_s=0.3)
    d, sim, run = _pair(geared, [hot])
    d.enable_all()
    run(0.2)
    assert [(f["axis"], f["code"]) for f in d.faults] == [("el", "driver_overtemp")]
    assert not sim.driver_output_on(1) and sim.driver_output_on(0)
    assert "still reports" in d.handle(C.ClearFaults(axis="el"))["reason"]
    run(0.3)  # cooled down; the daemon's enable-0 commands re-armed the driver
    assert d.handle(C.ClearFaults(axis="el"))["ok"] and d.handle(C.Enable(axis="el"))["ok"]
    run(0.05)
    assert sim.driver_output_on(1)


def test_an_estop_is_refused_nowhere_and_cuts_every_output_next_cycle(geared):
    d, sim, run = _pair(geared)
    d.enable_all()
    run(0.05)
    assert all(sim.driver_output_on(k) for k in range(2))
    assert d.handle(C.Estop())["ok"]
    run(0.002)
    assert not any(sim.driver_output_on(k) for k in range(2))
    assert d.handle(C.Enable(axis="az"))["reason"].startswith("az: emergency stop")


# -- configuration -------------------------------------------------------------------------
def test_inconsistent_limits_fail_with_their_key_path(tmp_path):
    text = (config_dir() / "turrets" / "geared-50kg.toml").read_text()
    bad = text.replace("continuous = true", "continuous = true, position_min_rad = -1.0")
    p = tmp_path / "t.toml"
    p.write_text(bad)
    from turretd.config.load import load_turret
    with pytest.raises(ConfigError) as err:
        load_turret(str(p))
    assert err.value.key_path == "axes.az.limits.continuous"
    p.write_text(text.replace("continuous = true", "continuous = true, overspeed_rad_s = 1.0"))
    with pytest.raises(ConfigError) as err:
        load_turret(str(p))
    assert err.value.key_path == "axes.az.limits.overspeed_rad_s"


def test_scripted_injections_load_from_the_config_and_name_a_bad_axis(tmp_path):
    text = (config_dir() / "hil.toml").read_text().replace(
        'turret = "geared-50kg"', f'turret = "{config_dir() / "turrets" / "geared-50kg.toml"}"')
    p = tmp_path / "hil.toml"
    p.write_text(text + '\n[[sim.faults]]\nkind = "silence"\nat_s = 2.0\naxis = "az"\ndevice = "gyro"\n')
    cfg = load_hil(p)
    assert cfg.sim.faults[0].kind == "silence" and cfg.sim.faults[0].at_s == 2.0
    p.write_text(text + '\n[[sim.faults]]\nkind = "silence"\naxis = "tilt"\n')
    with pytest.raises(ConfigError) as err:
        load_hil(p)
    assert err.value.key_path == "sim.faults[0].axis"
    p.write_text(text + '\n[[sim.faults]]\nkind = "melt"\n')
    with pytest.raises(ConfigError) as err:
        load_hil(p)
    assert err.value.key_path == "sim.faults[0].kind"


def test_runtime_injection_over_udp_is_validated():
    from plantsim.inject_endpoint import InjectEndpoint, send_injection
    from turretd.harness.hil_demo import free_port
    fi = FaultInjector(["az", "el"])
    port = free_port()
    ep = InjectEndpoint("127.0.0.1", port, fi, lambda: 1.25, lambda: 7.5)   # injections' clock, plant's
    try:
        r = send_injection("127.0.0.1", port, {"kind": "silence", "axis": "az", "device": "gyro"})
        assert r == {"ok": True, "at_s": 1.25, "kind": "silence"}
        r = send_injection("127.0.0.1", port, {"kind": "silence", "axis": "az", "device": "camera"})
        assert not r["ok"] and "device" in r["reason"]
        r = send_injection("127.0.0.1", port, {"kind": "stuck", "axis": "tilt"})
        assert not r["ok"] and "tilt" in r["reason"]
        assert send_injection("127.0.0.1", port, {"query": "time"}) == {"ok": True, "t_s": 7.5, "at_s": 1.25}
        r = send_injection("127.0.0.1", port, {"query": "faults"})
        assert not r["ok"] and "unknown query" in r["reason"]
    finally:
        ep.close()
    fi.advance(1.3)
    assert [a.cfg.kind for a in fi.active] == ["silence"]


# -- the fault table and the campaign --------------------------------------------------------
def test_the_fault_table_in_the_docs_is_the_generated_one():
    assert (config_dir().parent / "docs" / "faults.md").read_text() == markdown()
    assert {"estop", "stale_encoder", "bus_off", "loop_overrun", "driver_host_lost"} <= set(SPECS)


def test_the_fault_campaign_detects_every_fault_and_leaves_every_motor_safe():
    r = run_campaign(default_base())
    by = {x["fault"]: x for x in r["results"]}
    bad = [x for x in r["results"] if not (x["detected"] and x["motor_safe"] and x.get("within_bound", True))]
    assert not bad, json.dumps(bad, indent=1)
    assert len(r["results"]) >= 25
    # The ones the issue bounds: a stale sensor within its age + 1 cycle, the driver off
    # within its host timeout + 1 cycle after the daemon dies.
    loop = LoopConfig()
    assert by["encoder silent"]["detection_ms"] <= 1e3 * loop.stale_after_s + 1.0
    assert "stale_encoder" in by["encoder silent"]["detected_by"]
    assert by["gyro silent"]["detection_ms"] <= 1e3 * loop.stale_after_s + 1.0
    assert by["driver feedback silent"]["detection_ms"] <= 1e3 * loop.feedback_stale_after_s + 1.0
    assert by["daemon dies"]["detection_ms"] <= 251.0 and by["daemon dies"]["motor_safe"]
    # Disturbances are counted, not faults.
    assert by["drop one encoder frame"]["expected"] == "counted" and by["drop one encoder frame"]["detected"]
    # Every latched fault is in the recording.
    assert all(x["recorded"] in (True, None) for x in r["results"])
    # Faults that leave the axis drivable and sensed stop it under control (SS1): within
    # 1.2 x the ideal stopping distance v²/(2·a_max) + one cycle's travel; the others cut
    # the output at once (category 0), as before.
    for name in ("encoder silent", "gyro silent", "encoder CRC errors", "gyro frames of 7 bytes",
                 "drop 30 % of encoder frames", "encoder jumps 0.2 rad", "emergency stop, category 1"):
        x = by[name]
        assert x["stop_category"] == 1 and x["stop_within_goal"], (name, x)
        assert x["stop_distance_rad"] <= 1.2 * x["ideal_stop_distance_rad"] + x["stop_rate_rad_s"] * 1e-3
    for name in ("driver over-current", "CAN bus-off for 200 ms", "emergency stop", "driver feedback silent",
                 "encoder stuck"):
        assert by[name]["stop_category"] == 0, (name, by[name])
    assert r["all_stops_within_goal"]


def test_the_campaign_command_prints_json_with_the_contract_fields():
    from click.testing import CliRunner

    from turretd.cli.main import cli
    res = CliRunner().invoke(cli, ["campaign", "--only", "encoder CRC", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    (row,) = out["results"]
    assert {"fault", "detected", "detection_ms", "motor_safe", "stop_category", "stop_distance_rad",
            "ideal_stop_distance_rad", "stop_time_s"} <= set(row)
    assert row["detected"] is True and row["motor_safe"] is True


def test_the_inject_command_reaches_a_running_simulator_and_needs_its_endpoint(tmp_path):
    from click.testing import CliRunner

    from plantsim.inject_endpoint import InjectEndpoint
    from turretd.cli.main import cli
    from turretd.config.load import with_port
    from turretd.harness.hil_demo import free_port
    port = free_port()
    text = (config_dir() / "hil.toml").read_text().replace(
        'turret = "geared-50kg"', f'turret = "{config_dir() / "turrets" / "geared-50kg.toml"}"')
    p = tmp_path / "hil.toml"
    p.write_text(text.replace("port = 54709", f"port = {port}"))
    fi = FaultInjector(["az", "el"])
    ep = InjectEndpoint("127.0.0.1", port, fi, lambda: 2.0)
    try:
        res = CliRunner().invoke(cli, ["inject", "--config", str(p), "--kind", "gyro_bias", "--axis", "el",
                                       "--device", "gyro", "--magnitude", "0.3"])
        assert res.exit_code == 0, res.output
        assert "injected gyro_bias at simulator time 2.000 s" in res.output
        res = CliRunner().invoke(cli, ["inject", "--config", str(p), "--kind", "stuck", "--axis", "tilt"])
        assert res.exit_code == 1 and "tilt" in res.output
    finally:
        ep.close()
    assert [(a.cfg.kind, a.cfg.axis, a.cfg.magnitude) for a in fi._all] == [("gyro_bias", "el", 0.3)]
    # --port moves the injection endpoint along with the hub; without one, a clear refusal.
    assert with_port(load_hil(p), 40000).sim.inject_listen.port == 40001
    p.write_text(text.replace('inject_listen = { host = "127.0.0.1", port = 54709 }', ""))
    res = CliRunner().invoke(cli, ["inject", "--config", str(p), "--kind", "silence"])
    assert res.exit_code == 2 and "sim.inject_listen is not set" in res.output


def test_the_fault_table_command_prints_the_table():
    from click.testing import CliRunner

    from turretd.cli.main import cli
    res = CliRunner().invoke(cli, ["fault-table"])
    assert res.exit_code == 0 and res.output == markdown()


def test_the_soak_scans_every_axis_within_its_limits(geared):
    from turretd.harness.soak import scan_moves
    moves = scan_moves(geared.axes, 20.0)
    assert {m["axis"] for m in moves} == {"az", "el"}
    el = [m["position_rad"] for m in moves if m["axis"] == "el"]
    lim = geared.axes["el"].limits
    assert all(lim.position_min_rad < x < lim.position_max_rad for x in el) and len(set(el)) == 2
    assert max(m["t_s"] for m in moves) < 20.0 - 4.0 + 1e-9
