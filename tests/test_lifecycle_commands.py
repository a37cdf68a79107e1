"""Lifecycle transitions, command parsing, and the loop's answers to commands."""

import pytest

from drivers.protocol import catalogue
from turretd.daemon import commands as C
from turretd.daemon.lifecycle import ENABLED, FAULT, IDLE, STARTING, Lifecycle


def test_lifecycle_transitions_and_latching():
    lc = Lifecycle()
    assert lc.state == STARTING and lc.enable() == "enable is not allowed while the axis is starting"
    lc.sensors_live()
    assert lc.state == IDLE and lc.enable() is None and lc.state == ENABLED and lc.output_on
    assert lc.allows("gains") == "gains change only while the axis is idle: disable it first"
    assert lc.latch("stale_encoder", "stale encoder: 200 ms old", 1.0) is True
    assert lc.latch("stale_gyro", "later", 2.0) is False  # the first fault stays
    assert lc.state == FAULT and not lc.output_on and lc.fault.code == "stale_encoder"
    assert "clear the fault first" in lc.allows("move")
    assert lc.clear("the encoder is still silent") == "cannot clear stale_encoder: the encoder is still silent"
    assert lc.state == FAULT
    assert lc.clear(None) is None and lc.state == IDLE and lc.fault is None


@pytest.mark.parametrize("verb,payload,needle", [
    ("fly", b"{}", "unknown command 'fly'"),
    ("move", b"{\"axis\": \"az\"}", "missing required field `position_rad`"),
    ("move", b"{\"axis\": \"az\", \"position_rad\": \"far\"}", "Expected `float`, got `str` - at `position_rad`"),
    ("move", b"{\"axis\": \"az\", \"position_rad\": 1, \"colour\": 1}", "unknown field `colour`"),
    ("move", b"[1, 2]", "must be a JSON object"),
    ("move", b"{not json", "not JSON"),
    ("move", b"{\"axis\": \"az\", \"position_rad\": 1e400}", "Number out of range"),
    ("status", b"x" * 5000, "at most 4096"),
])
def test_bad_requests_are_refused_with_the_reason(verb, payload, needle):
    with pytest.raises(ValueError) as info:
        C.parse(verb, payload)
    assert needle in str(info.value)


def ask(d, verb, **kw):
    return d.handle(C.parse(verb, __import__("json").dumps(kw).encode()))


def test_moves_are_refused_until_enabled_and_beyond_the_limits(daemon):
    assert ask(daemon, "move", axis="el", position_rad=0.1) == {
        "ok": False, "reason": "el: move is not allowed while the axis is idle"}
    assert ask(daemon, "enable", axis="el")["ok"]
    r = ask(daemon, "move", axis="el", position_rad=2.0)
    assert r == {"ok": False, "reason": "2 rad is above the el limit 1.5 rad", "field": "position_rad"}
    r = ask(daemon, "move", axis="el", position_rad=0.1, rate_rad_s=5.0)
    assert not r["ok"] and "rate 5 rad/s outside (0, 2]" in r["reason"]
    assert ask(daemon, "move", axis="el", position_rad=0.1) == {"ok": True, "target_rad": 0.1}
    assert ask(daemon, "rate", axis="el", rate_rad_s=0.1)["reason"].startswith("el has position limits")
    assert ask(daemon, "move", axis="roll", position_rad=0.1) == {"ok": False, "reason": "no axis 'roll'; axes: az, el"}


def test_jog_limits_relative_moves_and_steps(daemon):
    ask(daemon, "enable", axis="az")
    assert ask(daemon, "rate", axis="az", rate_rad_s=3.0)["reason"] == "rate 3 rad/s beyond the az limit 2 rad/s"
    assert ask(daemon, "rate", axis="az", rate_rad_s=0.5)["ok"]
    assert ask(daemon, "stop")["ok"]
    az = daemon.by_name["az"]
    assert az.generator.mode == "jog" and az.generator.target_rate == 0.0
    az.generator.hold(0.2)
    assert ask(daemon, "move", axis="az", position_rad=0.1, relative=True)["target_rad"] == pytest.approx(0.3)
    r = ask(daemon, "step", axis="az", amplitude_rad=0.05, duration_s=2.0)
    assert r["ok"] and r["to_rad"] == pytest.approx(r["from_rad"] + 0.05) and az.stepping


def test_gains_only_while_idle_and_faults_only_clear_when_the_cause_is_gone(daemon):
    ask(daemon, "enable", axis="az")
    assert "disable it first" in ask(daemon, "gains", axis="az", kp=5.0)["reason"]
    ask(daemon, "disable", axis="az")
    rate_loop = daemon.by_name["az"].controller.rate_loop
    r = ask(daemon, "gains", axis="az", kp=20.0, controller="pid")
    assert r["ok"] and r["kp"] == 20.0 and r["controller"] == "pid"
    # the new law drives the same rate loop, the one the LOS loop holds too
    assert daemon.by_name["az"].controller.rate_loop is rate_loop
    assert daemon.sight.loop.az.rate_loop is rate_loop
    r = ask(daemon, "gains", axis="az", controller="fuzzy")
    assert not r["ok"] and "controller must be one of" in r["reason"]
    assert ask(daemon, "gains", axis="az")["controller"] == "pid"  # the refused change left the last one
    ask(daemon, "enable", axis="el")
    for k in range(200):  # 200 cycles that ran without a new reading (stale after 150)
        daemon.cycle(k * 1e-3, 1e-3, 10.0 + k * 1e-3, 0)
    assert daemon.by_name["el"].lifecycle.state == FAULT
    r = ask(daemon, "clear_faults", axis="el")
    assert not r["ok"] and "still silent" in r["reason"]
    enc = catalogue().for_axis("ENC_POS", 1)
    gyro = catalogue().for_axis("GYRO_RATE", 1)
    import time
    daemon.by_name["el"].devices.encoder.on_frame(time.monotonic(), enc.pack((0.0, 0), 1))
    daemon.by_name["el"].devices.gyro.on_frame(time.monotonic(), gyro.pack((0.0, 0), 1))
    assert ask(daemon, "clear_faults", axis="el") == {"ok": True, "cleared": ["el"]}
    assert daemon.by_name["el"].lifecycle.state == IDLE
    st = ask(daemon, "status")
    assert st["ok"] and set(st["axes"]) == {"az", "el"} and st["axes"]["el"]["state"] == "idle"
    assert {"state", "position_rad", "mode", "fault", "kp"} <= set(st["axes"]["az"])
