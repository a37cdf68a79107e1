"""The service's file (configs/turret.toml), `turretd config check`, and `turretd run`
running a profile only when asked (refused under systemd)."""

import json
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from click.testing import CliRunner

from turretd.cli.main import cli
from turretd.config.load import config_dir, load_hil
from turretd.errors import TurretdError

ROOT = Path(__file__).resolve().parents[1]


def _invoke(*args, env=None):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False, env=env)


def test_the_service_file_has_no_profile_a_socketcan_bus_and_records_to_the_state_directory():
    cfg = load_hil(config_dir() / "turret.toml")
    assert cfg.profile.moves == []
    assert (cfg.bus.interface, cfg.bus.channel) == ("socketcan", "can0")
    assert not cfg.loop.lockstep and cfg.loop.scheduler == "fifo"
    assert cfg.zenoh.listen == ["tcp/127.0.0.1:7447"] and cfg.zenoh.access is None
    unit = (ROOT / "systemd" / "turretd.service").read_text()
    state = next(line.split("=", 1)[1].strip() for line in unit.splitlines() if line.startswith("StateDirectory="))
    assert cfg.recording.enabled and cfg.recording.directory == f"/var/lib/{state}/recordings"
    raw = tomllib.loads((config_dir() / "turret.toml").read_text())
    assert "profile" not in raw and "sim" not in raw


@pytest.mark.parametrize("name", ["turret.toml", "hil.toml"])
def test_the_shipped_files_pass_the_check(name):
    path = str(config_dir() / name)
    res = _invoke("config", "check", path)
    assert res.exit_code == 0, res.output
    assert f"{path}: valid" in res.stdout
    res = _invoke("config", "check", path, "--json")
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["ok"] and d["turret"] == "geared-50kg"
    assert set(d["axes"]) == {"az", "el"}
    az, el = d["axes"]["az"], d["axes"]["el"]
    assert az["kind"] == "azimuth" and az["limits"]["position"]["continuous"]
    assert el["limits"]["position"] == {"continuous": False, "min_rad": -0.35, "max_rad": 1.5}
    assert el["limits"]["rate_max_rad_s"] == 2.0 and el["limits"]["accel_max_rad_s2"] == 8.0
    assert az["controller"]["structure"] == "cascade" and az["mode"] == "current"
    assert d["loop"]["rate_hz"] == 1000.0 and d["loop"]["scheduler"] == "fifo" and d["loop"]["priority"] == 80
    assert d["zenoh"]["listen"] == ["tcp/127.0.0.1:7447"] and d["zenoh"]["access_control"] is False
    if name == "turret.toml":
        assert d["bus"] == {"interface": "socketcan", "channel": "can0"}
        assert d["profile"]["moves"] == [] and d["sim"] is None
        assert d["recording"] == {"enabled": True, "directory": "/var/lib/turretd/recordings", "raw_frames": True}
    else:
        assert d["bus"]["interface"] == "remote"
        assert len(d["profile"]["moves"]) == 2 and not d["profile"]["runs"]
        assert "ignored" in d["profile"]["does"]
        assert d["sim"]["bus"]["interface"] == "virtual"
        res = _invoke("config", "check", path, "--json", "--profile")
        assert json.loads(res.stdout)["profile"]["runs"]


@pytest.mark.parametrize("edit, key", [
    (lambda t: re.sub(r"^rate_hz = 1000.0", "rate_hz = -1", t, flags=re.M), "loop.rate_hz"),
    (lambda t: t.replace("[loop]\n", "[loop]\nbogus_key = 1\n"), "loop"),
    (lambda t: t.replace('channel = "can0"', 'channel = 5'), "bus.channel"),
    (lambda t: t.replace('turret = "geared-50kg"', 'turret = "no-such-turret"'), "turret"),
])
def test_a_bad_file_fails_the_check_with_its_key_path(tmp_path, edit, key):
    text = (config_dir() / "turret.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(edit(text))
    assert bad.read_text() != text
    res = _invoke("config", "check", str(bad))
    assert res.exit_code == 1
    assert f"{bad}: {key}" in res.stderr, res.stderr
    res = _invoke("config", "check", str(bad), "--json")
    assert res.exit_code == 1
    d = json.loads(res.stdout)
    assert d["ok"] is False and d["key_path"] == key, d
    if key == "loop":
        assert "bogus_key" in d["reason"]


def test_a_missing_file_fails_the_check(tmp_path):
    res = _invoke("config", "check", str(tmp_path / "none.toml"))
    assert res.exit_code == 1 and "cannot read" in res.stderr


def test_config_without_a_subcommand_still_asks_the_running_daemon():
    res = _invoke("config", "--json", "--endpoint", "tcp/127.0.0.1:9")
    assert res.exit_code == 2 and "cannot reach a daemon at tcp/127.0.0.1:9" in res.stderr


# -- turretd run and the profile --------------------------------------------------------------

@pytest.fixture()
def reached(monkeypatch):
    """Stands in for the daemon: records the configuration it was given, then stops the run."""
    seen = []

    def fake_run_daemon(cfg, lockstep=None, **kw):
        seen.append(cfg)
        raise TurretdError("reached the daemon")

    import turretd.process.daemon as runner
    monkeypatch.setattr(runner, "run_daemon", fake_run_daemon)
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    return seen


def _run(*args, notify=None):
    env = {"NOTIFY_SOCKET": notify} if notify else {}
    return _invoke("run", "--config", str(config_dir() / "hil.toml"), "--no-zenoh", "--no-record", *args, env=env)


def test_run_ignores_the_profile_unless_asked(reached):
    res = _run()
    assert "reached the daemon" in res.stderr
    assert reached[-1].profile.moves == []
    assert "profile" in res.stderr and "ignored" in res.stderr and "--profile" in res.stderr
    res = _run("--no-profile")  # deprecated, accepted: the same
    assert "reached the daemon" in res.stderr and reached[-1].profile.moves == []
    res = _run("--profile")
    assert "reached the daemon" in res.stderr
    assert len(reached[-1].profile.moves) == 2 and "ignored" not in res.stderr


def test_run_under_systemd_refuses_a_profile_before_connecting(reached, tmp_path):
    notify = str(tmp_path / "notify")
    res = _run(notify=notify)
    assert res.exit_code == 2
    assert not reached, "the daemon was started"
    assert "refused" in res.stderr and "NOTIFY_SOCKET" in res.stderr and "exit 0" in res.stderr
    res = _run("--profile", notify=notify)
    assert "reached the daemon" in res.stderr and len(reached[-1].profile.moves) == 2
    res = _run("--no-profile", notify=notify)  # said to ignore it: not refused
    assert "reached the daemon" in res.stderr and reached[-1].profile.moves == []


def test_run_under_systemd_serves_a_file_without_a_profile(reached, tmp_path):
    text = (config_dir() / "turret.toml").read_text().replace('interface = "socketcan"', 'interface = "virtual"')
    cfg = tmp_path / "turretd.toml"
    cfg.write_text(text)
    res = _invoke("run", "--config", str(cfg), "--no-zenoh", "--no-record",
                  env={"NOTIFY_SOCKET": str(tmp_path / "notify")})
    assert "reached the daemon" in res.stderr and "refused" not in res.stderr and "ignored" not in res.stderr


def test_the_refusal_across_processes(tmp_path):
    """As the service starts it: exit 2 at once, nothing opened (port 1 has no hub)."""
    env = dict(os.environ, NOTIFY_SOCKET=str(tmp_path / "notify"))
    out = subprocess.run([sys.executable, "-m", "turretd.cli.main", "run", "--config", str(config_dir() / "hil.toml"),
                          "--port", "1", "--no-zenoh", "--no-record"], capture_output=True, text=True,
                         timeout=60, env=env)
    assert out.returncode == 2
    assert "refused" in out.stderr and "cannot open CAN interface" not in out.stderr, out.stderr
