"""Access control on loopback: with [zenoh.access], a session without credentials cannot
connect, an observer can watch and ask status but cannot move the turret, an operator can.
Real simulator and daemon processes; bounded in time; every process stopped by the test."""

import json
import os
import subprocess
import sys
import time

import pytest

from turretd.config.load import ConfigError, config_dir, load_hil
from turretd.harness.hil_demo import free_port, stop_process, wait_until_ready

CLI = [sys.executable, "-m", "turretd.cli.main"]


def _write_config(tmp_path, access: str) -> str:
    text = (config_dir() / "hil.toml").read_text()
    text = text.replace('turret = "geared-50kg"', f'turret = "{config_dir() / "turrets" / "geared-50kg.toml"}"')
    # This test is about who may do what, over real processes. On a starved host (a fresh
    # clone's run with a CPU hog, at a slow moment of the VM) the simulator once went 0.2 s
    # without sending driver feedback, and the daemon rightly latched stale_feedback; the
    # staleness faults are tested in simulated time (test_faults.py), so here they get room.
    assert "stale_after_s = 0.15" in text
    text = text.replace("stale_after_s = 0.15", "stale_after_s = 1.0\nfeedback_stale_after_s = 1.0")
    (tmp_path / "users.txt").write_text("alice:alice-secret\nbob:bob-secret\n")
    cfg = tmp_path / "hil.toml"
    cfg.write_text(text + "\n" + access)
    return str(cfg)


ACCESS = '''
[zenoh.access]
users_file = "users.txt"
operators = ["alice"]
observers = ["bob"]
'''


def _cli(*args, user=None, password=None, timeout=60):
    env = {k: v for k, v in os.environ.items() if k not in ("TURRETD_USER", "TURRETD_PASSWORD")}
    if user:
        env.update(TURRETD_USER=user, TURRETD_PASSWORD=password)
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout, env=env)


def _schema_replies(ep, user, password, kind="axis_state") -> list[dict]:
    import zenoh

    from turretd.telemetry.service import zenoh_config
    with zenoh.open(zenoh_config([], [ep], mode="client", user=user, password=password)) as z:
        return [json.loads(r.ok.payload.to_bytes())
                for r in z.get(f"turret/geared-50kg/schema/{kind}", timeout=5.0) if r.ok is not None]


def test_observers_watch_operators_command_strangers_cannot_connect(tmp_path):
    import zenoh

    from turretd.telemetry.service import zenoh_config
    cfg = _write_config(tmp_path, ACCESS)
    port, zport = free_port(), free_port()
    ep = f"tcp/127.0.0.1:{zport}"
    sim = subprocess.Popen([*CLI, "sim", "--config", cfg, "--port", str(port), "--realtime"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    daemon = None
    try:
        wait_until_ready(sim, 60)
        daemon = subprocess.Popen([*CLI, "run", "--config", cfg, "--port", str(port), "--no-profile",
                                   "--zenoh-listen", ep, "--no-record"],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        end = time.monotonic() + 60
        while time.monotonic() < end:  # up once the operator gets a status
            r = _cli("status", "--endpoint", ep, "--json", user="alice", password="alice-secret")
            if r.returncode == 0:
                break
            assert daemon.poll() is None, daemon.stderr.read()
            time.sleep(0.5)
        assert r.returncode == 0, r.stderr

        # No credentials, or a wrong password: no session at all.
        r = _cli("status", "--endpoint", ep)
        assert r.returncode == 2 and "cannot reach a daemon" in r.stderr
        r = _cli("enable", "--axis", "az", "--endpoint", ep, user="alice", password="wrong")
        assert r.returncode == 2 and "cannot reach a daemon" in r.stderr

        # The observer watches: status and state samples, but enable and move are dropped.
        r = _cli("status", "--endpoint", ep, "--json", user="bob", password="bob-secret")
        assert r.returncode == 0 and json.loads(r.stdout)["axes"]["az"]["state"] == "idle", r.stdout
        states = []
        with zenoh.open(zenoh_config([], [ep], mode="client", user="bob", password="bob-secret")) as z:
            z.declare_subscriber("turret/geared-50kg/az/state", lambda s: states.append(s))
            time.sleep(1.0)
        assert states, "the observer received no telemetry"
        # Both roles may ask the payload schemas (turret/<name>/schema/<kind>).
        for user, password in (("bob", "bob-secret"), ("alice", "alice-secret")):
            replies = _schema_replies(ep, user, password)
            assert len(replies) == 1 and replies[0]["type"] == "object" and "properties" in replies[0], (user, replies)
        # schema/command: the requests with every field's declared range.
        (cmd_schema,) = _schema_replies(ep, "alice", "alice-secret", kind="command")
        rate = cmd_schema["$defs"]["Rate"]["properties"]
        assert rate["rate_rad_s"]["maximum"] > 0 and "exclusiveMinimum" in json.dumps(rate["accel_rad_s2"])
        r = _cli("enable", "--axis", "az", "--endpoint", ep, user="bob", password="bob-secret")
        assert r.returncode == 2 and "may not be allowed to enable" in r.stderr
        r = _cli("estop", "--endpoint", ep, user="bob", password="bob-secret")
        assert r.returncode == 2

        # Nothing the observer sent took effect; the operator's commands do.
        st = json.loads(_cli("status", "--endpoint", ep, "--json", user="alice", password="alice-secret").stdout)
        assert st["axes"]["az"]["state"] == "idle", st["axes"]["az"]["fault"]
        r = _cli("enable", "--axis", "az", "--endpoint", ep, user="alice", password="alice-secret")
        assert r.returncode == 0, r.stderr
        r = _cli("move", "--axis", "az", "2deg", "--wait", "--endpoint", ep, "--json",
                 user="alice", password="alice-secret")
        assert r.returncode == 0, r.stdout + r.stderr
        r = _cli("estop", "--endpoint", ep, user="alice", password="alice-secret")
        assert r.returncode == 0 and "EMERGENCY STOP" in r.stdout, r.stderr
        st = json.loads(_cli("status", "--endpoint", ep, "--json", user="bob", password="bob-secret").stdout)
        assert st["axes"]["az"]["state"] == "estop" and st["axes"]["el"]["state"] == "estop"
    finally:
        if daemon is not None:
            stop_process(daemon)
        stop_process(sim)


@pytest.mark.parametrize("access, key", [
    ('[zenoh.access]\nusers_file = "missing.txt"\noperators = ["alice"]\n', "zenoh.access.users_file"),
    ('[zenoh.access]\nusers_file = "users.txt"\noperators = ["carol"]\n', "zenoh.access.operators[0]"),
    ('[zenoh.access]\nusers_file = "users.txt"\noperators = ["alice"]\nobservers = ["alice"]\n',
     "zenoh.access.observers"),
    ('[zenoh.access]\nusers_file = "users.txt"\nobservers = ["bob"]\n', "zenoh.access.operators"),
])
def test_a_bad_access_configuration_fails_at_start_with_its_key(tmp_path, access, key):
    cfg = _write_config(tmp_path, access)
    with pytest.raises(ConfigError) as err:
        load_hil(cfg)
    assert err.value.key_path == key, str(err.value)
