"""The ship's INS as NMEA 0183 on a serial line: the $PASHR / $HEHDT codec (pynmea2 parses
what the simulator writes), the host link (lines split across reads, malformed ones counted
by reason), the configuration's checks with their key paths, the offline LOS run through the
sentences, and the daemon taking its INS from the simulator's line in real time."""

import math
import os
import signal
import subprocess
import sys
import time

import pytest

from drivers.aux_links import Nmea0183InsLink
from drivers.protocol import nmea0183 as N


def test_a_pashr_round_trip_keeps_the_angles_to_its_resolution():
    import pynmea2
    for roll, pitch, yaw in ((0.02, -0.01, 5.0), (-0.3, 0.2, 0.0), (0.0, 0.0, 2 * math.pi - 1e-7)):
        line = N.pashr(52345.678, roll, pitch, yaw, 0.3, 8.7e-5, 1.7e-4)
        a = N.parse(line)
        step = math.radians(10.0 ** -N.DECIMALS)
        assert abs(a.roll_rad - roll) <= step and abs(a.pitch_rad - pitch) <= step
        assert 0.0 <= a.yaw_rad < 2 * math.pi and abs(math.remainder(a.yaw_rad - yaw, 2 * math.pi)) <= step
        assert a.time_of_day_s == pytest.approx(52345.678) and a.imu_ok
        msg = pynmea2.parse(line.decode().strip(), check=True)   # what any NMEA reader makes of it
        assert type(msg).__name__ == "ASHRATT" and msg.is_true_heading == "T"
    # a published sentence (Applanix POS MV / Ashtech): heading 252.41° true, roll 1.22°, pitch 0.48°
    a = N.parse(b"$PASHR,145719.272,252.41,T,1.22,0.48,0.01,0.090,0.090,0.116,2,1*11\r\n")
    assert a.yaw_rad == pytest.approx(math.radians(252.41)) and a.roll_rad == pytest.approx(math.radians(1.22))
    assert a.pitch_rad == pytest.approx(math.radians(0.48)) and a.heave_m == pytest.approx(0.01)
    h = N.parse(N.hehdt(math.radians(90.5)))
    assert isinstance(h, N.Heading) and h.yaw_rad == pytest.approx(math.radians(90.5))


@pytest.mark.parametrize("line,reason", [
    (b"$PASHR,145719.272,252.41,T,1.22,0.48,0.01,0.090,0.090,0.116,2,1*12\r\n", "checksum"),
    (b"$PASHR,145719.272,252.41,T,1.22,0.48,0.01,0.090,0.090,0.116,2,1\r\n", "checksum"),   # none
    (b"garbage\r\n", "syntax"),
    (b"\xff\xfe\r\n", "syntax"),
    (b"$GPGGA,184353.07,1929.045,S,02410.506,E,1,04,2.6,100.00,M,-33.9,M,,0000*6D", "unknown"),
])
def test_a_bad_sentence_is_refused_with_its_reason(line, reason):
    with pytest.raises(N.SentenceError) as err:
        N.parse(line)
    assert err.value.reason == reason


def _body(body: str) -> bytes:
    return f"${body}*{N.checksum(body):02X}\r\n".encode()


def test_the_angles_are_checked():
    with pytest.raises(N.SentenceError) as err:
        N.parse(_body("PASHR,145719.272,252.41,M,1.22,0.48,0.01,0.090,0.090,0.116,2,1"))
    assert err.value.reason == "not_true"
    with pytest.raises(N.SentenceError) as err:
        N.parse(_body("PASHR,145719.272,252.41,T,1.22,95.0,0.01,0.090,0.090,0.116,2,1"))
    assert err.value.reason == "range" and "pitch" in str(err.value)
    with pytest.raises(N.SentenceError) as err:
        N.parse(_body("PASHR,145719.272,,T,1.22,0.4,0.01,0.090,0.090,0.116,2,1"))
    assert err.value.reason == "range" and "heading" in str(err.value)


def test_the_link_assembles_lines_across_reads_and_counts_what_it_drops():
    link = Nmea0183InsLink()
    good = [N.pashr(100.0 + 0.01 * k, 0.01 * k, -0.005 * k, 1.0) for k in range(3)]
    stream = good[0] + good[1][:20]
    link.feed(stream, 1.0)
    assert link.health.frames == 1 and link.latest.received_s == 1.0
    link.feed(good[1][20:] + good[1] + b"noise\r\n" + good[2][:-4] + b"00\r\n", 2.0)   # a repeat, junk, a bad sum
    h = link.health
    assert (h.frames, h.repeats, h.syntax, h.crc_errors) == (2, 1, 1, 1)
    r = link.latest
    assert r.roll_rad == pytest.approx(0.01, abs=1e-4) and r.received_s == 2.0
    assert r.roll_rate_rad_s is None and r.sid is None   # a $PASHR has no rates and no counter
    link.feed(N.hehdt(1.0) + _body("PASHR,000140.050,1.0,T,0.1,0.1,0.0,0.1,0.1,0.1,1,0"), 3.0)   # IMU failed
    assert h.headings == 1 and h.imu_failed == 1 and h.frames == 2
    link.feed(b"x" * (N.MAX_LINE + 5), 4.0)   # no line end in a sentence's length: cut
    assert h.length_errors == 1
    link.feed(good[2], 5.0)
    assert h.frames == 3 and link.latest.received_s == 5.0
    # the time stamps are the counter: 10 ms apart so far; three missing, then one out of order
    link.feed(N.pashr(100.06, 0.0, 0.0, 1.0) + N.pashr(100.055, 0.0, 0.0, 1.0), 6.0)
    assert (h.counter_gaps, h.gap_events, h.late, h.frames) == (3, 1, 1, 4)


def test_the_configuration_checks_the_line_and_its_device(tmp_path):
    from turretd.config.load import ConfigError, load_hil
    from turretd.config.load import config_dir
    base = (config_dir() / "hil-nmea0183.toml").read_text().replace(
        'turret = "geared-50kg"', f'turret = "{config_dir() / "turrets" / "geared-50kg.toml"}"')
    p = tmp_path / "ok.toml"
    p.write_text(base)
    cfg = load_hil(str(p))
    assert cfg.device_links == {"ins": "ins_line"} and cfg.serial["ins_line"].protocol == "nmea0183"
    for text, key in ((base.replace('protocol = "nmea0183"', 'protocol = "framed"'), "device_links.ins"),
                      (base.replace('ins = "ins_line"', 'ins = "ins_line"\n"az.gyro" = "ins_line"'),
                       "device_links.az.gyro"),
                      (base.replace('protocol = "nmea0183"', 'protocol = "nmea0180"'), "serial.ins_line.protocol")):
        q = tmp_path / "bad.toml"
        q.write_text(text)
        with pytest.raises(ConfigError) as err:
            load_hil(str(q))
        assert key in str(err.value), str(err.value)


def test_stabilised_through_pashr_as_through_nmea_2000():
    """The same sea and seed, the INS's samples through $PASHR lines and back (the daemon's
    path for an NMEA 0183 INS: the angles only, no rates) or as NMEA 2000 gives them, both on
    the ``ins`` slow path; and the preset's ``deck_now`` path, which needs the INS's rates,
    takes a sample without them that way, at its ``crossover_without_rates_rad_s`` (and its
    rate blend, which needs them too, stays off)."""
    import msgspec

    from turretd.analysis.los_run import LosSpec, stabilise_report
    from turretd.cli.los import offline_turret
    preset = offline_turret("geared-50kg", (), 5.5, 18.0, 135.0, 1)
    assert preset.los.slow_path == "deck_now"
    cfg = msgspec.structs.replace(preset, los=msgspec.structs.replace(   # like for like: the rate
        preset.los, slow_path="ins", crossover_rad_s=preset.los.crossover_without_rates_rad_s,  # blend, too,
        crossover_without_rates_rad_s=None, rate_blend_rad_s=None))        # needs the INS's rates
    a = stabilise_report(cfg, LosSpec("stabilise", 12.0, warmup_s=5.0))
    b = stabilise_report(cfg, LosSpec("stabilise", 12.0, warmup_s=5.0, ins_protocol="nmea0183"))
    c = stabilise_report(preset, LosSpec("stabilise", 12.0, warmup_s=5.0, ins_protocol="nmea0183"))
    print(a["los_rms_urad"], b["los_rms_urad"], c["los_rms_urad"])   # pytest -s
    assert b["los_rms_urad"] < 1.25 * a["los_rms_urad"] and b["los_rms_urad"] < 0.01 * a["joint_mode_los_rms_urad"]
    assert c["los_rms_urad"] == pytest.approx(b["los_rms_urad"], rel=1e-9)


def test_the_daemon_takes_its_ins_from_the_simulators_nmea_line(tmp_path):
    """Real time, two processes: the simulator writes $PASHR on a loopback line, the daemon
    reads it through pyserial's socket:// (as it would /dev/ttyS1), the LOS modes run on it.
    Bounded; both processes are stopped by the test."""
    from turretd.config.load import config_dir
    from turretd.harness.hil_demo import free_port, stop_process, wait_until_ready
    from turretd.telemetry.client import Client
    port, zport, line = free_port(), free_port(), free_port()
    text = (config_dir() / "hil-nmea0183.toml").read_text()
    text = text.replace('turret = "geared-50kg"', f'turret = "{config_dir() / "turrets" / "geared-50kg.toml"}"')
    text = text.replace("54703", str(line)).replace("inject_listen = { host = \"127.0.0.1\", port = 54709 }", "")
    cfg = tmp_path / "hil.toml"
    cfg.write_text(text)
    cli = [sys.executable, "-m", "turretd.cli.main"]
    env = {**os.environ, "TURRETD__TURRET__SHIP__SEA_STATE": "5.0"}
    sim = subprocess.Popen([*cli, "sim", "--config", str(cfg), "--port", str(port), "--realtime"], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    daemon = None
    try:
        wait_until_ready(sim, 90)
        daemon = subprocess.Popen([*cli, "run", "--config", str(cfg), "--port", str(port), "--realtime", "--no-record",
                                   "--zenoh-listen", f"tcp/127.0.0.1:{zport}"], env=env, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True, start_new_session=True)
        c, end = None, time.monotonic() + 90
        while c is None and time.monotonic() < end:
            try:
                c = Client([f"tcp/127.0.0.1:{zport}"])
            except Exception:
                assert daemon.poll() is None, daemon.stderr.read()
                time.sleep(0.2)
        with c:
            def los():
                return c.request("status")["los"]
            end = time.monotonic() + 60
            while los()["ins_samples"] < 50 and time.monotonic() < end:
                time.sleep(0.2)
            n0 = los()["ins_samples"]
            assert n0 >= 50, "no INS samples from the NMEA 0183 line"
            for axis in ("az", "el"):
                assert c.request("enable", {"axis": axis})["ok"]
            time.sleep(1.0)
            r = c.request("stabilise")
            assert r["ok"], r
            time.sleep(2.0)
            st = c.request("status")
            assert st["los"]["mode"] == "stabilise" and st["los"]["ins_samples"] > n0 + 50, st["los"]
            link = st["los"]["ins_link"]
            assert link["frames"] > 100 and link["crc_errors"] == link["syntax"] == link["length_errors"] == 0, link
    finally:
        if daemon is not None:
            daemon.send_signal(signal.SIGTERM)
            try:
                daemon.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(daemon.pid, signal.SIGKILL)
        stop_process(sim)


def test_a_leap_second_a_clock_step_and_a_flood_are_counted_not_raised():
    """A valid sentence pynmea2 leaves half-parsed (the leap second 23:59:60) is a syntax
    error, not an exception into the loop; an INS clock that steps back (a reboot) is taken
    up, not a lock-out of every later sample; a flood of lines is parsed a few per read."""
    link = Nmea0183InsLink()
    link.feed(_body("PASHR,235960.000,10.0,T,0.1,0.1,0.0,0.1,0.1,0.1,1,1"), 1.0)
    assert link.health.syntax == 1 and link.latest is None
    for k in range(3):
        link.feed(N.pashr(5000.0 + 0.01 * k, 0.0, 0.0, 1.0), 2.0 + k)
    for k in range(3):   # rebooted: its clock starts again near 0
        link.feed(N.pashr(10.0 + 0.01 * k, 0.0, 0.0, 1.0), 6.0 + k)
    assert link.health.frames == 6 and link.health.late == 0 and link.latest.received_s == 8.0
    link.feed(b"$\r\n" * 100, 9.0)
    assert link.health.syntax == 1 + N_LINES
    link.feed(b"", 10.0)   # the rest of the flood on the next reads
    assert link.health.syntax == 1 + 2 * N_LINES


N_LINES = __import__("drivers.aux_links", fromlist=["LINES_PER_FEED"]).LINES_PER_FEED
