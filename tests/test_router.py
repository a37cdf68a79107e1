"""Issue 13's routers and several turrets, on loopback: a Zenoh router process
(``turretd router``), two turrets (each a simulator and a daemon) whose daemons connect to
it, and the CLI reaching both through the router only: ``list`` finds them by liveliness,
``status --all`` asks each, a command goes to the one named. Bounded; every process is
stopped by the test. (Across hosts, in network namespaces, with TLS: not built yet.)"""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from turretd.config.load import ConfigError, config_dir, load_router

CLI = [sys.executable, "-m", "turretd.cli.main"]


def test_a_router_file_is_checked_with_its_key_paths(tmp_path):
    p = tmp_path / "r.toml"
    p.write_text('listen = ["tcp/10.0.0.5:7446"]\n')
    with pytest.raises(ConfigError, match=r"listen\[0\].*not a loopback"):
        load_router(p)
    p.write_text('listen = []\n')
    with pytest.raises(ConfigError, match="listen"):
        load_router(p)
    p.write_text('listen = ["tcp/127.0.0.1:7446"]\naccess = { users_file = "none.txt", operators = ["a"] }\n')
    with pytest.raises(ConfigError, match=r"access\.users_file"):
        load_router(p)
    assert load_router(config_dir() / "router.toml").listen == ["tcp/127.0.0.1:7446"]


def _cli(*args, timeout=60):
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)


def test_two_turrets_through_one_router(tmp_path):
    from turretd.harness.hil_demo import free_port, stop_process, wait_until_ready
    rport = free_port()
    router_toml = tmp_path / "router.toml"
    router_toml.write_text(f'listen = ["tcp/127.0.0.1:{rport}"]\n')
    procs = []
    router = subprocess.Popen([*CLI, "router", "--config", str(router_toml)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
    procs.append(router)
    try:
        line = router.stdout.readline()
        assert "ready" in line, line + router.stderr.read()
        text = (config_dir() / "hil.toml").read_text().replace(
            'turret = "geared-50kg"', f'turret = "{config_dir() / "turrets" / "geared-50kg.toml"}"')
        text = text.replace('inject_listen = { host = "127.0.0.1", port = 54709 }', "")
        # five real-time processes on two cores: the staleness checks get 1 s (a starved
        # process once latched a stale stream; the staleness faults are tested in simulated time)
        assert "stale_after_s = 0.15" in text
        text = text.replace("stale_after_s = 0.15", "stale_after_s = 1.0\nfeedback_stale_after_s = 1.0")
        daemons = {}
        for name in ("t1", "t2"):
            cfg = tmp_path / f"{name}.toml"
            cfg.write_text(text.replace('channel = "turretd-hil"', f'channel = "turretd-hil-{name}"'))
            port, zport = free_port(), free_port()
            env = {**os.environ, "TURRETD__ZENOH__NAME": name,
                   "TURRETD__ZENOH__CONNECT": json.dumps([f"tcp/127.0.0.1:{rport}"])}
            sim = subprocess.Popen([*CLI, "sim", "--config", str(cfg), "--port", str(port), "--realtime"],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
            procs.append(sim)
            wait_until_ready(sim, 90)
            d = subprocess.Popen([*CLI, "run", "--config", str(cfg), "--port", str(port), "--no-record",
                                  "--zenoh-listen", f"tcp/127.0.0.1:{zport}"], stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
            procs.append(d)
            daemons[name] = d
        ep = f"tcp/127.0.0.1:{rport}"
        end = time.monotonic() + 90
        names = []
        while time.monotonic() < end:
            r = _cli("list", "--endpoint", ep, "--json")
            names = json.loads(r.stdout)["turrets"] if r.returncode == 0 else []
            if names == ["t1", "t2"]:
                break
            for d in daemons.values():
                assert d.poll() is None, d.stderr.read()
            time.sleep(0.5)
        assert names == ["t1", "t2"]
        st = _cli("status", "--all", "--endpoint", ep, "--json")
        assert st.returncode == 0, st.stderr
        every = json.loads(st.stdout)["turrets"]
        assert set(every) == {"t1", "t2"} and all(r["ok"] and set(r["axes"]) == {"az", "el"} for r in every.values())
        assert _cli("enable", "--axis", "az", "--name", "t2", "--endpoint", ep).returncode == 0
        env_default = subprocess.run([*CLI, "status", "--endpoint", ep, "--json"], capture_output=True, text=True,
                                     timeout=60, env={**os.environ, "TURRETD_NAME": "t2"})
        az = json.loads(env_default.stdout)["axes"]["az"]
        assert az["state"] == "enabled", az["fault"]
        env_all = subprocess.run([*CLI, "status", "--all", "--endpoint", ep, "--json"], capture_output=True, text=True,
                                 timeout=60, env={**os.environ, "TURRETD_NAME": "t2"})   # the default, not a choice
        assert env_all.returncode == 0 and set(json.loads(env_all.stdout)["turrets"]) == {"t1", "t2"}, env_all.stderr
        t1 = json.loads(_cli("status", "--name", "t1", "--endpoint", ep, "--json").stdout)
        assert t1["axes"]["az"]["state"] == "idle"      # the command went to t2 only
        several = _cli("status", "--endpoint", ep)
        assert several.returncode == 2 and "several daemons answer" in several.stderr
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        stop_process(router)
