"""The CLI's contract for scripts: options, JSON keys, files written, clear errors."""

import json
import math
import subprocess
import sys

import pytest
from click.testing import CliRunner

from turretd.cli.main import cli

KEYS = {"overshoot_pct", "peak_time_s", "rise_time_s", "settling_time_s", "steady_state_error", "iae"}


def _run(*args):
    res = CliRunner().invoke(cli, list(args), catch_exceptions=False)
    return res


def test_offline_step_json_contract(tmp_path):
    res = _run("step", "--offline", "--motor", "A", "--turret", "paper-bare", "--structure", "paper",
               "--controller", "kalman-pi", "--kp", "1", "--ki", "1e-4", "--period", "1ms",
               "--amplitude", "1rad", "--duration", "2s", "--no-limits", "--settling-band", "0.02",
               "--seed", "1", "--json", "--plot", str(tmp_path / "s.png"), "--csv", str(tmp_path / "s.csv"))
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert KEYS <= set(out)
    assert out["structure"] == "paper" and out["controller"] == "kalman-pi"
    assert out["command_kind"] == "voltage"
    assert 0 < out["overshoot_pct"] < 5
    assert (tmp_path / "s.png").stat().st_size > 1000
    lines = (tmp_path / "s.csv").read_text().splitlines()
    assert lines[0].startswith("time_s,az.reference_rad,az.position_rad")
    assert len(lines) == 2002


def test_amplitude_units_and_all_axes():
    res = _run("step", "--offline", "--turret", "geared-50kg", "--axis", "all", "--amplitude", "2deg",
               "--duration", "3s", "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["amplitude_rad"] == pytest.approx(0.03490658503988659)
    assert set(out["axes"]) == {"az", "el"} and out["structure"] == "cascade"
    for axis in out["axes"].values():
        assert KEYS <= set(axis) and axis["settled"]


def test_diverging_law_is_reported_not_crashed():
    res = _run("step", "--offline", "--structure", "paper", "--controller", "adaptive-literal",
               "--no-limits", "--duration", "1s", "--json")
    out = json.loads(res.output)
    assert out["diverged"] is True and out["diverged_at_s"] < 0.1
    assert out["overshoot_pct"] is None
    table = _run("step", "--offline", "--structure", "paper", "--controller", "adaptive-literal",
                 "--no-limits", "--duration", "1s")
    assert "DIVERGED" in table.output


def test_human_table_lists_the_metrics():
    res = _run("step", "--offline", "--duration", "1s")
    assert res.exit_code == 0
    for label in ("overshoot", "settling time", "IAE", "RMS control effort"):
        assert label in res.output


def test_a_move_through_the_reference_generator_reports_it_beside_the_time_optimal_one():
    res = _run("step", "--offline", "--turret", "geared-50kg", "--axis", "all", "--amplitude", "10deg",
               "--reference", "move", "--settling-band-rad", "0.5mrad", "--duration", "2s", "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["reference"] == "move" and out["settling_band_rad"] == pytest.approx(5e-4)
    for name, axis in out["axes"].items():
        assert {"time_optimal_s", "overshoot_rad", "rest_error_rad"} <= set(axis)
        # the generator's profile cannot be beaten by much: the band is entered near its end
        assert axis["time_optimal_s"] > 0.25 and axis["settling_time_s"] > 0.9 * axis["time_optimal_s"], name
        assert axis["overshoot_rad"] < 0.5e-3 and axis["rest_error_rad"] < 0.5e-3, (name, axis)
    table = _run("step", "--offline", "--turret", "geared-50kg", "--amplitude", "1deg", "--reference", "move",
                 "--duration", "1s")
    assert "time-optimal move [s]" in table.output and "move 0.0174533 rad" in table.output


@pytest.mark.parametrize("args,needle", [
    (["--settling-band-rad", "2rad"], "must be > 0 and below the amplitude"),
    (["--reference", "jump"], "Invalid value for '--reference'"),
    (["--amplitude", "3parsec"], "unknown angle unit"),
    (["--axis", "roll"], "has no axis 'roll'"),
    (["--controller", "fuzzy"], "Invalid value for '--controller'"),
    (["--turret", "nope"], "unknown turret preset 'nope'"),
    (["--period", "1s", "--duration", "1s"], "--period"),
])
def test_bad_options_get_a_clear_error(args, needle):
    res = CliRunner().invoke(cli, ["step", "--offline", "--duration", "1s", *args])
    assert res.exit_code == 2
    assert needle in res.output


def test_the_move_reference_is_an_offline_option():
    res = CliRunner().invoke(cli, ["step", "--axis", "az", "--reference", "move", "--endpoint", "tcp/127.0.0.1:9"])
    assert res.exit_code == 2 and "offline options" in res.output


def test_live_commands_without_a_daemon_fail_clearly():
    for args in (["step", "--axis", "az", "--endpoint", "tcp/127.0.0.1:9"], ["status", "--endpoint", "tcp/127.0.0.1:9"]):
        res = CliRunner().invoke(cli, args)
        assert res.exit_code == 2
        assert "cannot reach a daemon at tcp/127.0.0.1:9" in res.output and "is `turretd run` up" in res.output
        assert ".rs:" not in res.output


def test_paper_command_prints_ours_beside_the_papers(tmp_path):
    res = _run("paper", "--only", "table3", "--out", str(tmp_path))
    assert res.exit_code == 0, res.output
    assert "ours | paper" in res.output and "7.6" in res.output
    assert "the claim" in res.output
    assert (tmp_path / "fig3.png").exists()
    js = json.loads(_run("paper", "--only", "table2", "--no-plots", "--json").output)
    runs = js["experiments"]["table2"]["runs"]
    assert runs[0]["paper"]["overshoot_pct"] == 5.06
    assert isinstance(js["experiments"]["table2"]["claim_supported"], bool)


def test_paper_interpretation_is_selectable_and_validated(tmp_path):
    res = _run("paper", "--only", "table3", "--no-plots", "--interpretation", "t10ms")
    assert "T = 10 ms" in res.output
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nperiod_s = "fast"\n')
    res = CliRunner().invoke(cli, ["paper", "--interpretation", str(bad), "--no-plots"])
    assert res.exit_code == 2 and "period_s" in res.output


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "turretd.cli.main", "step", "--offline", "--duration",
                          "0.5s", "--json"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert KEYS <= set(json.loads(out.stdout))


def test_protocol_doc_is_the_commands_output():
    from pathlib import Path
    res = _run("protocol", "--markdown")
    doc = (Path(__file__).parents[1] / "docs" / "protocol.md").read_text()
    assert res.output.strip() in doc  # regenerate docs/protocol.md when the DBC changes


def test_bench_json_contract():
    out = subprocess.run([sys.executable, "-m", "turretd.cli.main", "bench", "--json", "--loop-seconds", "1",
                          "--rates", "1000", "--no-offline", "--paired", "1"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    loop = r["loop"]
    assert loop["rate_hz"] == 1000.0 and isinstance(loop["missed_cycles"], int)
    for key in ("lateness_us", "cyclictest_lateness_us"):
        if key == "cyclictest_lateness_us" and loop[key] is None:
            continue  # rt-tests not installed here: reported as null, not invented
        assert {"p50", "p99", "p999", "max"} <= set(loop[key])
    assert {"p50", "p99"} <= set(r["compute_us"])
    assert {"drain", "read", "checks", "control", "encode", "send", "boundary"} == set(r["stages_us"])
    assert r["los_cycle"]["los_us"] > 0 and r["los_cycle"]["joint_us"] > 0   # the LOS loop beside its baseline
    g = r["goals"]   # each goal with what was measured, its target, met or not
    assert {"compute_us.p99", "compute_us.p50", "loop.p99_ratio_to_cyclictest", "telemetry.p99_ratio_on_vs_off",
            "telemetry.dropped"} <= set(g)
    assert g["compute_us.p99"]["median"] == r["compute_us"]["p99"] and g["compute_us.p99"]["target"] == 50.0
    assert g["compute_us.p99"]["met"] == (r["compute_us"]["p99"] <= 50.0)
    assert set(r["transports_fps"]) == {"virtual", "remote", "serial_pty"}


@pytest.mark.parametrize("cmd,args,key,value", [
    ("move", ["--axis", "az", "-10deg"], "position", -math.radians(10)),
    ("move", ["-0.5rad", "--axis", "el", "--wait"], "position", -0.5),
    ("rate", ["--axis", "az", "-2deg"], "rate", -math.radians(2))])
def test_a_negative_angle_is_the_argument_not_an_unknown_option(cmd, args, key, value):
    from turretd.cli.client import move_cmd, rate_cmd
    c = {"move": move_cmd, "rate": rate_cmd}[cmd]
    ctx = c.make_context(cmd, list(args))
    assert ctx.params[key] == pytest.approx(value)


def test_a_misspelt_option_of_move_is_named_in_the_error():
    res = CliRunner().invoke(cli, ["move", "--axis", "az", "--wiat", "1deg"])
    assert res.exit_code == 2 and "'--wiat'" in res.output
