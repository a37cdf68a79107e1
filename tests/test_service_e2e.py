"""End to end over loopback: simulator + daemon as a service, driven through the CLI, seen in
telemetry and in the MCAP file; systemd notify against a fake socket; SIGTERM; SIGKILL and
recovery. Bounded in time; every process is stopped by the test."""

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest
from pathlib import Path

from turretd.config.load import config_dir
from turretd.config.schema import TelemetryConfig
from turretd.harness.hil_demo import free_port, stop_process, wait_until_ready
from turretd.telemetry.recording import iter_messages

CLI = [sys.executable, "-m", "turretd.cli.main"]


def cli(*args, timeout=60):
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture()
def bench(tmp_path):
    text = (config_dir() / "hil.toml").read_text()
    text = text.replace('turret = "geared-50kg"', f'turret = "{config_dir() / "turrets" / "geared-50kg.toml"}"')
    cfg = tmp_path / "hil.toml"
    cfg.write_text(text)
    port, zport = free_port(), free_port()
    sim = subprocess.Popen([*CLI, "sim", "--config", str(cfg), "--port", str(port), "--realtime"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_until_ready(sim, 60)
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(tmp_path / "notify"))
    notify.settimeout(0.2)
    messages = []
    stop = threading.Event()

    def collect():
        while not stop.is_set():
            try:
                messages.append(notify.recv(4096).decode())
            except socket.timeout:
                pass

    th = threading.Thread(target=collect, daemon=True)
    th.start()
    env = dict(os.environ, NOTIFY_SOCKET=str(tmp_path / "notify"), WATCHDOG_USEC="1000000")

    def start_daemon(extra_env=None):
        return subprocess.Popen([*CLI, "run", "--config", str(cfg), "--port", str(port), "--no-profile",
                                 "--zenoh-listen", f"tcp/127.0.0.1:{zport}", "--record-dir", str(tmp_path / "rec")],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env={**env, **(extra_env or {})}, start_new_session=True)

    def wait_for(prefix, timeout=60):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if any(m.startswith(prefix) for m in messages):
                return True
            time.sleep(0.05)
        return False

    yield {"cfg": cfg, "ep": f"tcp/127.0.0.1:{zport}", "messages": messages, "start": start_daemon,
           "wait_for": wait_for, "tmp": tmp_path, "sim": sim}
    stop.set()
    th.join(2)
    notify.close()
    stop_process(sim)


def test_move_through_the_cli_is_seen_in_telemetry_and_in_the_recording(bench):
    import zenoh

    from turretd.telemetry.service import zenoh_config
    daemon = bench["start"]()
    try:
        assert bench["wait_for"]("READY=1"), daemon.stderr.read() if daemon.poll() is not None else "no READY"
        ep = bench["ep"]
        states = []
        with zenoh.open(zenoh_config([], [ep], mode="client")) as z:
            sub = z.declare_subscriber("turret/geared-50kg/az/state", lambda s: states.append(json.loads(s.payload.to_bytes())))
            st = json.loads(cli("status", "--endpoint", ep, "--json").stdout)
            assert st["ok"] and st["axes"]["az"]["state"] == "idle" and st["axes"]["el"]["state"] == "idle", st
            assert cli("enable", "--axis", "az", "--endpoint", ep).returncode == 0
            r = cli("move", "--axis", "az", "5deg", "--wait", "--endpoint", ep, "--json")
            assert r.returncode == 0, r.stdout + r.stderr
            moved = json.loads(r.stdout)
            assert moved["ok"] and abs(moved["position_rad"] - 0.0872665) < 1.5e-3
            refused = cli("move", "--axis", "el", "200deg", "--endpoint", ep)
            assert refused.returncode == 1 and "move is not allowed while the axis is idle" in refused.stderr
            cli("enable", "--axis", "el", "--endpoint", ep)
            beyond = cli("move", "--axis", "el", "200deg", "--endpoint", ep)
            assert beyond.returncode == 1 and "above the el limit 1.5 rad" in beyond.stderr
            # a hang guard, not a timing: this CLI (plotting) took over 60 s under a CPU hog
            step = cli("step", "--axis", "az", "--amplitude", "1deg", "--duration", "2s", "--endpoint", ep,
                       "--json", "--plot", str(bench["tmp"] / "live.png"), timeout=180)
            assert step.returncode == 0, step.stderr
            sm = json.loads(step.stdout)
            assert sm["ok"] and {"overshoot_pct", "settling_time_s", "rise_time_s", "iae"} <= set(sm)
            assert abs(sm["amplitude_rad"] - 0.0174533) < 1e-6 and "trace" not in sm
            assert (bench["tmp"] / "live.png").stat().st_size > 1000
            table = cli("step", "--axis", "az", "--amplitude", "-1deg", "--duration", "1s", "--endpoint", ep)
            assert "overshoot" in table.stdout and "stepping az" in table.stderr  # progress on stderr
            watch = cli("watch", "--count", "2", "--json", "--endpoint", ep)
            frames = [json.loads(line) for line in watch.stdout.splitlines()]
            assert len(frames) == 2 and set(frames[-1]["axes"]) == {"az", "el"}
            cfgr = json.loads(cli("config", "--json", "--endpoint", ep).stdout)
            assert cfgr["ok"] and cfgr["config"]["loop"]["rate_hz"] == 1000.0
            time.sleep(0.5)
            sub.undeclare()
        assert len(states) > 500                                   # full-rate state on Zenoh
        assert max(s["position_rad"] for s in states) > 0.08       # the move, seen in telemetry
        assert {s["state"] for s in states} >= {"enabled"}
        t0 = time.monotonic()
        daemon.send_signal(signal.SIGTERM)
        assert daemon.wait(timeout=20) == 0
        took = time.monotonic() - t0
        assert bench["wait_for"]("STOPPING=1", 5)
        assert any("WATCHDOG=1" in m.split("\n") for m in bench["messages"])   # a ping may carry STATUS=
    finally:
        if daemon.poll() is None:
            os.killpg(daemon.pid, signal.SIGKILL)
    files = sorted((bench["tmp"] / "rec").glob("*.mcap"))
    assert len(files) == 1
    info = json.loads(cli("log", "info", str(files[0]), "--json", timeout=240).stdout)
    chans = {c["topic"]: c for c in info["channels"]}
    assert chans["/turret/az/state"]["messages"] > 1000
    assert chans["/turret/az/state"]["schema_encoding"] == "jsonschema"
    assert {"/turret/el/state", "/turret/loop", "/turret/events", "/turret/commands", "/turret/can",
            "/turret/config"} <= set(chans)
    export = cli("log", "export", str(files[0]), "--topic", "/turret/commands", timeout=240)
    assert export.stdout.splitlines()[0].startswith("t_s,verb,request,reply") and "move" in export.stdout
    # Reading a recording of a minute or two at full rate takes tens of seconds in Python on a
    # slow machine (24 s for 22 MB here): a bound on the tool, not on the behaviour.
    report = json.loads(cli("log", "step-report", str(files[0]), "--axis", "az", "--json", timeout=240).stdout)
    assert len(report["steps"]) == 2
    assert report["steps"][0]["amplitude_rad"] == pytest.approx(sm["amplitude_rad"], abs=1e-9)
    assert report["steps"][0]["overshoot_pct"] == pytest.approx(sm["overshoot_pct"], abs=0.5)
    assert cli("log", "plot", str(files[0]), "--axis", "az", "-o", str(bench["tmp"] / "p.png"),
               timeout=240).returncode == 0
    print(f"SIGTERM to exit: {took:.2f} s")


def test_sigkill_during_recording_then_recover_and_the_driver_watchdog_cuts_the_motor(bench):
    daemon = bench["start"]()
    assert bench["wait_for"]("READY=1"), "no READY"
    ready_at = time.monotonic()
    ep = bench["ep"]
    assert cli("enable", "--axis", "az", "--endpoint", ep).returncode == 0
    assert cli("rate", "--axis", "az", "2deg", "--endpoint", ep).returncode == 0
    time.sleep(4.0)
    ran_s = time.monotonic() - ready_at
    killed_ns = time.time_ns()
    os.killpg(daemon.pid, signal.SIGKILL)  # the daemon and its telemetry process
    daemon.wait(10)
    time.sleep(0.6)  # past the driver's 250 ms host-heartbeat timeout
    files = sorted((bench["tmp"] / "rec").glob("*.mcap"))
    assert len(files) == 1
    out = bench["tmp"] / "recovered.mcap"
    r = cli("log", "recover", str(files[0]), "-o", str(out))
    assert r.returncode == 0 and "recovered" in r.stdout
    info = json.loads(cli("log", "info", str(out), "--json").stdout)
    assert {c["topic"]: c for c in info["channels"]}["/turret/az/state"]["messages"] > 1000
    rows = cli("log", "export", str(out), "--topic", "/turret/az/state").stdout.splitlines()
    last_t = float(rows[-1].split(",")[0])  # loop time of the last state that survived
    last_log_ns = max(m[4] for m in iter_messages(out))   # when the recorder took it in (wall clock)
    # The recorder closes its chunk every second (flush_interval_s), so what it had taken in
    # is on disk up to 1 s (+0.5 s of scheduling slack) before the kill. Cycles still waiting
    # in the ring at the kill are lost besides: a starved telemetry process (a slow, loaded CI
    # machine) is behind by seconds; that backlog is reported live (timing's ring_waiting),
    # not bounded here.
    flushed_s = (killed_ns - last_log_ns) / 1e9
    print(f"ran {ran_s:.2f} s, last state at {last_t:.2f} s; lost at the kill: {flushed_s:.2f} s unflushed, "
          f"{ran_s - last_t - flushed_s:.2f} s waiting in the ring")
    assert flushed_s <= 1.0 + 0.5, (flushed_s, last_t, ran_s)
    ring_s = TelemetryConfig().ring_records * 1e-3   # a full state ring at 1 kHz (hil.toml keeps the default)
    assert ran_s - last_t <= 1.5 + ring_s, (last_t, ran_s)
    assert last_t > 2.0   # the loop's own record of the move survived, not just the start-up
    sim_line = stop_process(bench["sim"])
    assert "watchdog trips [1, 0]" in sim_line  # az was driven when the host died; el was not


def _stop(daemon) -> None:
    """SIGTERM, then the whole session (the telemetry process too) if it does not stop."""
    daemon.send_signal(signal.SIGTERM)
    try:
        daemon.wait(timeout=20)
    except subprocess.TimeoutExpired:
        os.killpg(daemon.pid, signal.SIGKILL)


def test_identify_and_tune_through_the_daemon(bench):
    """``turretd identify`` and ``tune --apply`` against the live daemon over Zenoh: the
    excitations run in its loop, their records come back whole through the telemetry
    process, the fit and the design run in the CLI, the design reaches the daemon. The figures
    are bounded loosely (real time on a shared machine: the accurate check is the co-simulated
    one, tests/test_excite.py); what is pinned is that it works end to end and leaves the axis
    where it was."""
    daemon = bench["start"]()
    ep = bench["ep"]
    try:
        assert bench["wait_for"]("READY=1"), daemon.stderr.read() if daemon.poll() is not None else "no READY"
        assert cli("enable", "--axis", "el", "--endpoint", ep).returncode == 0
        assert cli("enable", "--axis", "az", "--endpoint", ep).returncode == 0
        r = cli("identify", "--axis", "el", "--duration", "4s", "--resonance-search", "0s", "--json",
                "--endpoint", ep, timeout=240)
        assert r.returncode == 0, r.stdout + r.stderr
        d = json.loads(r.stdout)
        assert d["mode"] == "live" and d["resonance"] is None
        assert abs(d["relative_error"]["inertia_kg_m2"]) < 0.25, d["relative_error"]
        st = json.loads(cli("status", "--endpoint", ep, "--json").stdout)["axes"]["el"]
        assert st["state"] == "enabled" and abs(st["position_rad"]) < 1e-3   # moved back to where it was
        # a refusal names what is wrong
        bad = cli("identify", "--axis", "el", "--sweep-rate", "3", "--endpoint", ep)
        assert bad.returncode == 1 and "rate limit" in bad.stderr, bad.stderr
        t = cli("tune", "--axis", "az", "--apply", "--json", "--endpoint", ep, timeout=300)
        assert t.returncode == 0, t.stdout + t.stderr
        out = json.loads(t.stdout)
        assert out["applied"] and out["daemon_gains"]["kp"] == pytest.approx(out["kp"])
        assert out["daemon_gains"]["rate_loop"]["bandwidth_hz"] == pytest.approx(out["rate_bandwidth_hz"])
        assert out["measured_step"]["settling_time_s"] is not None
        st = json.loads(cli("status", "--endpoint", ep, "--json").stdout)["axes"]["az"]
        assert st["state"] == "enabled" and st["kp"] == pytest.approx(out["kp"]) and abs(st["position_rad"]) < 1e-3
        assert json.loads(cli("faults", "--json", "--endpoint", ep).stdout)["faults"] == []
    finally:
        _stop(daemon)


def test_a_client_that_is_not_ours_finds_and_decodes_the_telemetry(bench):
    """Issue 13's self-describing samples: a script on the plain eclipse-zenoh API (no turretd)
    finds the turret, lists the payload kinds, reads each state sample's encoding
    (``application/json;turret/<name>/schema/axis_state``), fetches that schema and decodes."""
    daemon = bench["start"]()
    try:
        assert bench["wait_for"]("READY=1"), daemon.stderr.read() if daemon.poll() is not None else "no READY"
        script = os.path.join(os.path.dirname(__file__), "generic_zenoh_client.py")
        r = subprocess.run([sys.executable, script, bench["ep"]], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        out = json.loads(r.stdout)
        assert out["turrets"] == ["geared-50kg"] and not out["turretd_imported"]
        assert {"axis_state", "event", "los_state", "timing_summary", "command"} <= set(out["kinds"])
        assert out["encodings"] == ["application/json;turret/geared-50kg/schema/axis_state"]
        assert out["samples"] > 500 and out["decoded"] == out["samples"] and out["missing_required"] == []
        assert out["axes"] == ["az", "el"]
    finally:
        _stop(daemon)


@pytest.mark.skipif(not (Path(__file__).parent / "js" / "node_modules" / "@foxglove" / "ws-protocol").is_dir(),
                    reason="@foxglove/ws-protocol not installed (make test runs npm ci in tests/js)")
def test_foxglove_live_view_with_foxgloves_own_protocol_client(bench):
    """Issue 13's live Foxglove: the telemetry process serves the recording's channels over the
    Foxglove WebSocket protocol (foxglove-sdk); @foxglove/ws-protocol, the client library of
    Foxglove's app, sees them advertised with their JSON schemas, subscribes and decodes them,
    the 1 kHz state capped at foxglove.max_rate_hz."""
    from turretd.harness.hil_demo import free_port
    fport = free_port()
    daemon = bench["start"]({"TURRETD__FOXGLOVE__LISTEN": f"127.0.0.1:{fport}",
                             "TURRETD__FOXGLOVE__MAX_RATE_HZ": "50"})
    try:
        assert bench["wait_for"]("READY=1"), daemon.stderr.read() if daemon.poll() is not None else "no READY"
        ep = bench["ep"]
        seconds = 3.0

        def poke():   # events while the client listens
            time.sleep(1.0)
            cli("enable", "--axis", "az", "--endpoint", ep)
        th = threading.Thread(target=poke)
        th.start()
        r = subprocess.run(["node", str(Path(__file__).parent / "js" / "foxglove_live.mjs"), f"ws://127.0.0.1:{fport}",
                            str(seconds), "/turret/az/state", "/turret/loop", "/turret/events"],
                           capture_output=True, text=True, timeout=60)
        th.join(30)
        assert r.returncode == 0, r.stderr
        out = json.loads(r.stdout)
        assert out["errors"] == [] and out["serverInfo"]["name"] == "turretd geared-50kg"
        chans = out["channels"]
        assert {"/turret/az/state", "/turret/el/state", "/turret/loop", "/turret/events", "/turret/commands",
                "/turret/los"} <= set(chans)
        st = chans["/turret/az/state"]
        assert st["encoding"] == "json" and st["schemaEncoding"] == "jsonschema" and st["schemaName"] == "axis_state"
        assert all(c["schemaIsJsonObject"] for c in chans.values())
        n = out["messages"].get("/turret/az/state", 0)
        assert 20 <= n <= 50 * seconds * 1.5, n           # decimated from 1 kHz to at most 50 Hz
        assert out["first"]["/turret/az/state"]["axis"] == "az"
        assert out["messages"].get("/turret/events", 0) >= 1 and out["first"]["/turret/events"]["kind"]
        assert out["messages"].get("/turret/loop", 0) >= 20
    finally:
        _stop(daemon)


def test_a_foxglove_listen_beyond_loopback_is_refused(tmp_path):
    from turretd.config.load import ConfigError, load_hil
    text = (config_dir() / "hil.toml").read_text() + '\n[foxglove]\nlisten = "10.0.0.5:8765"\n'
    p = tmp_path / "hil.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match="foxglove.listen.*not a loopback"):
        load_hil(p)
