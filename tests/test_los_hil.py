"""The LOS modes over the bus, as two processes (simulator and daemon on python-can-remote,
the INS's NMEA 2000 frames and the tracker's frames among the axes' frames), lock-step and
real time: stabilise holds the estimated LOS, point slews to an earth direction and holds it,
joint leaves, and track takes the weaving boat the tracker holds, once the test has cued the
operator's pointing from the target's path at the simulator's time (in lock-step the loop's;
in real time its own, asked of its inject endpoint, as a ship's radar would designate it).
The test asserts what the daemon reports; its numbers are bounded loosely (the real-time run
shares two cores with everything else)."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

import pytest

from turretd.config.load import config_dir

SEA = {"TURRETD__TURRET__SHIP__SEA_STATE": "5.0", "TURRETD__TURRET__SHIP__SPEED_KN": "18.0",
       "TURRETD__SIM__INS": "true", "TURRETD__SIM__TARGET": "weave"}


def _config(tmp_path, lockstep: bool) -> str:
    text = (config_dir() / "hil.toml").read_text()
    text = text.replace("lockstep = false", f"lockstep = {'true' if lockstep else 'false'}")
    text = text.replace('turret = "geared-50kg"', f'turret = "{config_dir() / "turrets" / "geared-50kg.toml"}"')
    p = tmp_path / "hil.toml"
    p.write_text(text)
    return str(p)


def _wait(c, what, pred, timeout_s: float):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        st = c.request("status")
        if pred(st):
            return st
        time.sleep(0.05)
    raise AssertionError(f"{what} not within {timeout_s} s: {st}")


def _loop_time_passes(c, seconds: float, timeout_s: float = 120.0):
    t0 = c.request("status")["t_s"]
    return _wait(c, f"{seconds} s of loop time", lambda st: st["t_s"] >= t0 + seconds, timeout_s)


def _track_the_boat(c, cfg: str, env: dict, sim_now) -> None:
    """Point where the boat is (the cue from its path at the simulator's time ``sim_now()``,
    as a radar's), again where it has gone, until the tracker holds it; then track."""
    from plantsim.targets import weave
    from turretd.config.load import load_hil
    from turretd.control.frames import bearing_elevation
    target = weave(load_hil(cfg, environ=env).turret.ship)

    def tracking(s):
        return s["los"]["track"]["state"] == "tracking"

    for _ in range(4):   # the cue is open-loop (the loop's time moves on meanwhile): try again
        b, e = bearing_elevation(target.direction(sim_now() + 1.0).unit)
        assert c.request("point", {"bearing_rad": b, "elevation_rad": e})["ok"]
        _wait(c, "point reached", lambda s: s["los"]["mode"] == "point", 120)
        st = _loop_time_passes(c, 1.0)
        if tracking(st):
            break
    _wait(c, "a confirmed track", tracking, 60)
    r = c.request("track")
    if not r["ok"] and "no confirmed track" in r["reason"]:   # between the status and the request
        _wait(c, "a confirmed track", tracking, 60)
        r = c.request("track")
    assert r["ok"] and r["mode"] == "track", r
    used = c.request("status")["los"]["track"]["frames_used"]
    st = _loop_time_passes(c, 2.0)
    los = st["los"]
    assert los["mode"] == "track" and los["track"]["frames_used"] > used + 30, los
    assert los["los_error_total_rad"] < 2e-3, los
    assert c.request("joint")["ok"]


@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "realtime"])
def test_stabilise_point_and_joint_over_the_bus(tmp_path, lockstep):
    from turretd.harness.hil_demo import free_port, stop_process, wait_until_ready
    from turretd.telemetry.client import Client
    cfg = _config(tmp_path, lockstep)
    port, zport = free_port(), free_port()
    env = {**os.environ, **SEA}
    cli = [sys.executable, "-m", "turretd.cli.main"]
    mode = "--lockstep" if lockstep else "--realtime"
    sim = subprocess.Popen([*cli, "sim", "--config", cfg, "--port", str(port), mode], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    daemon = None
    try:
        wait_until_ready(sim, 90)
        daemon = subprocess.Popen([*cli, "run", "--config", cfg, "--port", str(port), mode, "--no-record",
                                   "--zenoh-listen", f"tcp/127.0.0.1:{zport}"], env=env,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
        end = time.monotonic() + 90
        c = None
        while c is None and time.monotonic() < end:
            try:
                c = Client([f"tcp/127.0.0.1:{zport}"])
            except Exception:
                assert daemon.poll() is None, daemon.stderr.read()
                time.sleep(0.2)
        with c:
            _wait(c, "both axes idle", lambda st: all(a["state"] == "idle" for a in st["axes"].values()), 90)
            r = c.request("stabilise")
            assert not r["ok"] and "enable both axes" in r["reason"], r
            for axis in ("az", "el"):
                assert c.request("enable", {"axis": axis})["ok"]
            st = _loop_time_passes(c, 2.0)          # the LOS estimate settles on the INS
            assert st["los"]["ins_samples"] > 100, st["los"]
            r = c.request("stabilise")
            assert r["ok"] and r["mode"] == "stabilise", r
            st = _loop_time_passes(c, 2.0)
            los = st["los"]
            assert los["mode"] == "stabilise", los
            assert los["los_error_total_rad"] < 2e-3, los   # estimated; the offline run measures truth
            r = c.request("move", {"axis": "az", "position_rad": 0.1})
            assert not r["ok"] and "LOS mode" in r["reason"]
            bearing, elevation = math.radians(30.0), math.radians(5.0)
            r = c.request("point", {"bearing_rad": bearing, "elevation_rad": elevation})
            assert r["ok"] and r["mode"] == "pointing", r
            st = _wait(c, "point reached", lambda s: s["los"]["mode"] == "point", 120)
            st = _loop_time_passes(c, 1.0)
            los = st["los"]
            assert los["mode"] == "point", los
            assert los["los_bearing_rad"] == pytest.approx(bearing, abs=3e-3)
            assert los["los_elevation_rad"] == pytest.approx(elevation, abs=3e-3)
            assert c.request("joint")["ok"]
            st = c.request("status")
            assert st["los"]["mode"] == "joint"
            assert all(a["state"] == "enabled" and a["fault"] is None for a in st["axes"].values()), st
            assert st["los"]["track"]["reports"] > 0     # the tracker is heard (looking elsewhere)
            if lockstep:
                _track_the_boat(c, cfg, env, lambda: c.request("status")["t_s"])
            else:
                from plantsim.inject_endpoint import sim_time
                from turretd.config.load import load_hil
                from turretd.config.overrides import override_hil, port_overrides
                base = load_hil(cfg, environ=env)
                inject = override_hil(base, port_overrides(base, port), cfg).sim.inject_listen
                _track_the_boat(c, cfg, env, lambda: sim_time(inject.host, inject.port))
        os.killpg(daemon.pid, signal.SIGTERM)
        assert daemon.wait(30) == 0, daemon.stderr.read()
    finally:
        if daemon is not None and daemon.poll() is None:
            os.killpg(daemon.pid, signal.SIGKILL)
        stop_process(sim)
