"""The daemon's ``excite`` verb (live identification) in simulated time: the daemon, the bus
codecs and the simulator co-simulated; the record gathered as the telemetry process gathers it
(its collector fed the loop's state records); the fit the CLI runs. And every way an
excitation is refused or ends early, with the rate loop given its gains back."""

import math

import msgspec
import numpy as np
import pytest

from turretd.analysis import identify as I
from turretd.cli.live_tuning import RESONANCE_SEED, gains_request
from turretd.daemon import commands as C
from turretd.daemon.record import state_values
from turretd.harness.campaign import _config, default_base
from turretd.harness.cosim import CoSim
from turretd.telemetry.records import unflatten
from turretd.telemetry.service import _ExciteCollector


@pytest.fixture()
def cs():
    cs = CoSim(_config(default_base(), None), trace_s=0.1)
    for a in ("az", "el"):
        assert cs.daemon.handle(C.Enable(axis=a))["ok"]
    cs.run(1.0)
    return cs


def _axis(cs, name):
    return cs.daemon.by_name[name]


def _run(cs, cmd, most_s: float = 30.0, during=None):
    """Send ``cmd``, step until its collector is done: (the loop's reply, the collector)."""
    reply = cs.daemon.handle(cmd)
    assert reply["ok"], reply
    col = _ExciteCollector(cmd.axis, reply["t_start_s"], reply["cycles"])
    names = [a.name for a in cs.daemon.axes]
    kinds = [a.controller.command_kind for a in cs.daemon.axes]
    for k in range(int(most_s / cs.period)):
        cs.step()
        rec = state_values(cs.t, k, 0, 0, 0, cs.daemon.axes)
        for st in unflatten(tuple(rec), names, kinds)[1]:
            if st.axis == cmd.axis:
                col.feed_state(st)
        if during is not None:
            during(k)
        if col.done.is_set():
            break
    return reply, col


def _record(col):
    tr = col.trace
    return I.ExcitationRecord(np.array(tr["position_rad"]), np.array(tr["rate_rad_s"]), np.array(tr["command"]))


def test_identified_through_the_daemon_as_offline(cs):
    """The resonance search and the sweep through the daemon, fitted as ``turretd identify``
    does: the preset's inertia within 5 % and its Coulomb friction within 20 % (issue 12), no
    resonance on the rigid axis, every cycle of the plan in the record."""
    cfg = cs.cfg.turret
    for axis in ("el", "az"):
        reply, col = _run(cs, C.Excite(axis=axis, kind="resonance", duration_s=6.0, seed=RESONANCE_SEED))
        assert col.aborted is None and len(col.trace["t_s"]) == reply["cycles"]
        plan = I.resonance_plan(cfg, axis, reply["start_rad"], 6.0, 1.2, RESONANCE_SEED, reply["direction"])
        assert plan.cycles == reply["cycles"]
        q = I.fit_resonance(cfg, axis, plan, _record(col))
        assert q.resonance_hz is None, (q.resonance_hz, q.peak_ratio)
        spec = I.IdentifySpec(axis)
        cs.run(0.5)   # the search ends moving; the sweep starts from rest (the CLI waits for settled)
        reply, col = _run(cs, C.Excite(axis=axis))
        assert col.aborted is None and len(col.trace["t_s"]) == reply["cycles"] == 10_000
        res = I.fit_identify(cfg, spec, I.sweep_plan(cfg, spec, reply["start_rad"], reply["direction"]),
                             _record(col), q)
        err = res.as_dict()["relative_error"]
        print(axis, {k: round(v, 4) for k, v in err.items() if v is not None})   # pytest -s
        assert abs(err["inertia_kg_m2"]) < 0.05 and abs(err["coulomb_n_m"]) < 0.20, err
        ax = _axis(cs, axis)
        assert ax.excite is None and ax.lifecycle.state == "enabled"
        cs.run(1.0)
        assert ax.generator.mode == "hold" and abs(ax.pos - ax.generator.position) < 1e-3   # holding after


def test_a_stop_aborts_and_the_rate_loop_gets_its_gains_back(cs):
    el = _axis(cs, "el")
    rl = el.controller.rate_loop
    before = (rl.kp, rl.ki, rl.output_filter)
    events = []
    cs.daemon.event = lambda *a: events.append(a)
    cs.daemon.excitations.event = cs.daemon.event

    def stop_at(k):
        if k == 1000:
            assert rl.kp == pytest.approx(0.25 * before[0])   # the search runs detuned
            assert cs.daemon.handle(C.Move(axis="el", position_rad=0.2))["ok"] is False   # busy
            assert cs.daemon.handle(C.Stop(axis="el"))["ok"]
    reply, col = _run(cs, C.Excite(axis="el", kind="resonance", duration_s=6.0), during=stop_at)
    assert col.aborted == "enabled" and 900 < len(col.trace["t_s"]) < 1100
    assert (rl.kp, rl.ki, rl.output_filter) == before
    assert any(e[0] == "excite" and e[2] == "excite_aborted" and "stop commanded" in e[3] for e in events)
    cs.run(2.0)
    assert el.generator.mode == "hold" and abs(el.rate) < 0.01 and el.lifecycle.state == "enabled"


def test_a_fault_aborts_before_the_stop_ramp_takes_the_rate_loop(cs):
    """A position limit during the excitation: the rate loop gets its full gains back before the
    controlled stop runs on it."""
    el = _axis(cs, "el")
    rl = el.controller.rate_loop
    kp = rl.kp
    seen = []

    def tighten(k):
        if k == 300:   # the guard's upper limit just above where the axis is: the ramp runs into it
            el.guard.pos_hi = el.pos + 0.01
        if el.lifecycle.state == "stopping":
            seen.append(rl.kp)
    reply, col = _run(cs, C.Excite(axis="el", kind="resonance", duration_s=6.0), during=tighten)
    assert col.aborted in ("stopping", "fault") and el.excite is None
    assert el.lifecycle.fault.code == "position_limit"
    assert seen and all(k == kp for k in seen)


def test_refusals_name_what_is_wrong(cs):
    h = cs.daemon.handle
    az, el = _axis(cs, "az"), _axis(cs, "el")
    assert h(C.Move(axis="az", position_rad=1.0))["ok"]
    cs.run(0.05)
    r = h(C.Excite(axis="az"))
    assert not r["ok"] and "holding still" in r["reason"]
    cs.run(3.0)
    r = h(C.Excite(axis="az", sweep_rate_rad_s=5.0))
    assert not r["ok"] and r["field"] == "sweep_rate_rad_s" and "rate limit" in r["reason"]
    r = h(C.Excite(axis="el", kind="resonance", current_a=99.0))
    assert not r["ok"] and r["field"] == "current_a"
    # near its upper limit, with no room for the sweep on either side
    lim = el.config.limits
    assert h(C.Move(axis="el", position_rad=lim.position_max_rad - 0.05))["ok"]
    cs.run(4.0)
    r = h(C.Excite(axis="el", sweep_rate_rad_s=1.2))
    assert not r["ok"] and "does not fit in the travel" in r["reason"], r
    assert h(C.Disable(axis="az"))["ok"]
    r = h(C.Excite(axis="az"))
    assert not r["ok"] and "idle" in r["reason"]
    with pytest.raises(ValueError, match="kind"):
        C.parse("excite", b'{"axis": "el", "kind": "chirp"}')
    with pytest.raises(ValueError, match="duration_s"):
        C.parse("excite", b'{"axis": "el", "duration_s": 1.0}')


def test_gains_take_the_tuned_rate_loop_and_notch_on_an_idle_axis(cs):
    from turretd.analysis.tune import Tuning
    h = cs.daemon.handle
    az = _axis(cs, "az")
    rl = az.controller.rate_loop
    from turretd.control.build import rate_loop_gains
    a30 = msgspec.structs.replace(az.config, control=msgspec.structs.replace(
        az.config.control, rate=msgspec.structs.replace(az.config.control.rate, bandwidth_hz=30.0)))
    kp30, ki30 = rate_loop_gains(a30)
    # the design's rate gains, as from an identified inertia 3 % below the configured one
    t = Tuning(30.0, 0.97 * kp30, 0.97 * ki30, (45.0, 8.0), 60.0, 0.005, (50.0, 8.0), 10.0, False,
               (150.0, 75.0, 20.0))
    req = gains_request("az", t)
    assert not h(C.Gains(**req))["ok"]   # enabled: refused (disable first)
    assert h(C.Disable(axis="az"))["ok"]
    too_fast = msgspec.structs.replace(C.Gains(**req), rate_bandwidth_hz=500.0)
    r = h(too_fast)
    assert not r["ok"] and r["field"] == "rate_bandwidth_hz"
    r = h(msgspec.structs.replace(C.Gains(**req), rate_bandwidth_hz=None))
    assert not r["ok"] and r["field"] == "rate_bandwidth_hz"   # gains without the bandwidth they give
    r = h(msgspec.structs.replace(C.Gains(**req), notch_width_hz=400.0))
    assert not r["ok"] and r["field"] == "notch_width_hz"
    r = h(msgspec.structs.replace(C.Gains(**req), kp=100.0))   # above half the new rate loop's bandwidth
    assert not r["ok"] and r["field"] == "kp" and "30 Hz" in r["reason"]
    r = h(C.Gains(**req))
    assert r["ok"], r
    assert az.controller.rate_loop is rl                        # the same object (the LOS loop holds it)
    assert rl.kp == pytest.approx(0.97 * kp30) and rl.ki == pytest.approx(0.97 * ki30)   # the design's, sent
    assert r["rate_loop"]["kp_a_per_rad_s"] == pytest.approx(rl.kp) and r["rate_loop"]["bandwidth_hz"] == 30.0
    assert rl.output_filter is not None and r["rate_loop"]["notch_hz"] == 150.0
    assert r["kp"] == 60.0
    assert h(C.Enable(axis="az"))["ok"]
    assert h(C.Move(axis="az", position_rad=az.pos + math.radians(5)))["ok"]
    cs.run(3.0)
    assert abs(az.pos - az.generator.position) < 1e-4 and az.lifecycle.state == "enabled"


def test_disable_and_shutdown_end_an_excitation_at_once(cs):
    """The safety verbs do not wait for the next cycle: the rate loop's gains are back before
    any command at the same boundary (an enable, a gains) sees the axis; the daemon's rest at
    shutdown ends it too, so that the axes come to rest."""
    from turretd.daemon import rest
    h = cs.daemon.handle
    el = _axis(cs, "el")
    rl = el.controller.rate_loop
    kp = rl.kp
    assert h(C.Excite(axis="el", kind="resonance", duration_s=6.0))["ok"]
    cs.run(0.5)
    assert rl.kp == pytest.approx(0.25 * kp)
    assert h(C.Disable(axis="el"))["ok"]
    assert el.excite is None and rl.kp == kp
    assert h(C.Enable(axis="el"))["ok"]
    cs.run(0.5)
    assert el.excite is None and rl.kp == kp and el.generator.mode == "hold"
    assert h(C.Excite(axis="el", kind="resonance", duration_s=6.0))["ok"]
    cs.run(0.5)
    rest.begin(cs.daemon)
    assert el.excite is None and rl.kp == kp
    cs.run(1.0)
    assert rest.at_rest(cs.daemon)
