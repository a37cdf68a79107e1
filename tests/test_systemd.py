"""The unit files: systemd-analyze verify where it can be installed, and the settings the
daemon relies on."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

UNITS = Path(__file__).parents[1] / "systemd"


def _settings(name):
    out = {}
    for line in (UNITS / name).read_text().splitlines():
        if "=" in line and not line.startswith("#"):
            k, v = line.split("=", 1)
            out.setdefault(k.strip(), []).append(v.strip())
    return out


def test_daemon_unit_has_what_the_daemon_needs():
    s = _settings("turretd.service")
    assert s["Type"] == ["notify"] and s["WatchdogSec"] and s["Restart"] == ["on-failure"]
    assert s["KillMode"] == ["mixed"]  # SIGTERM to the daemon only; it stops its helper itself
    assert s["LimitRTPRIO"] and s["LimitMEMLOCK"] == ["infinity"]
    assert {"NoNewPrivileges", "ProtectSystem", "User", "StateDirectory"} <= set(s)
    assert s["ProtectSystem"] == ["strict"] and s["User"] == ["turretd"]


@pytest.mark.skipif(shutil.which("systemd-analyze") is None,
                    reason="systemd-analyze not installed (apt-get install systemd)")
@pytest.mark.parametrize("unit", ["turretd.service", "turretd-sim.service", "turretd-router.service"])
def test_systemd_analyze_verify(tmp_path, unit):
    exe = Path(sys.executable).parent / "turretd"
    text = (UNITS / unit).read_text().replace("/opt/turretd/.venv/bin/turretd", str(exe))
    (tmp_path / unit).write_text(text)
    out = subprocess.run(["systemd-analyze", "verify", str(tmp_path / unit)], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr
    problems = [line for line in (out.stdout + out.stderr).splitlines()
                if unit in line and "Documentation" not in line]
    assert not problems, problems
