"""The rebuilt cycle: its stages, the dispatch table, the watchdogs as pure objects, and the
status snapshots the telemetry process answers from (all in simulated time, no bus)."""

from __future__ import annotations

from turretd.daemon import commands as C
from turretd.daemon import dispatch
from turretd.daemon.runtime import STAGES, NullPort
from turretd.daemon.watchdogs import EncoderRate, RateCrossCheck, Staleness
from turretd.harness.campaign import _config, default_base
from turretd.harness.cosim import CoSim

CFG = _config(default_base(), None)


class SnapshotPort(NullPort):
    """Answers the read-only verbs itself, as the telemetry process does: records what the
    loop sends, in order."""

    answers_status = True

    def __init__(self):
        self.sent: list = []
        self.waiting: list = []

    def poll_all(self) -> list:
        out, self.waiting = self.waiting, []
        return out

    def reply(self, req_id, reply: dict) -> None:
        self.sent.append(("reply", req_id, reply))

    def status(self, snapshot: dict) -> None:
        self.sent.append(("status", snapshot))


def test_every_stage_is_timed_and_compute_excludes_the_boundary():
    cs = CoSim(CFG)
    cs.run(0.05)
    r = cs.daemon.result()
    assert set(r["stages_us"]) == set(STAGES) - {"total"}
    st = cs.daemon.trace.stage_ns
    n = cs.daemon.trace.n
    for k in range(n):
        parts = sum(st[s][k] for s in ("read", "checks", "control", "encode", "send"))
        assert st["total"][k] == parts   # compute: read through send; the boundary apart
        assert st["boundary"][k] > 0


def test_a_snapshot_goes_before_the_reply_so_status_after_a_command_sees_it_applied():
    port = SnapshotPort()
    cs = CoSim(CFG, port=port)
    port.sent.clear()
    port.waiting.append((7, C.parse("enable", b'{"axis": "az"}')))
    cs.step()
    kinds = [m[0] for m in port.sent]
    assert kinds == ["status", "reply"]
    assert port.sent[0][1]["status"]["axes"]["az"]["state"] == "enabled"
    assert port.sent[1] == ("reply", 7, {"ok": True, "state": "enabled"})


def test_snapshots_come_every_tenth_of_a_second_without_commands():
    port = SnapshotPort()
    cs = CoSim(CFG, port=port)
    cs.run(0.2)   # the events of arming are behind us
    port.sent.clear()
    cs.run(1.0)
    n = sum(1 for m in port.sent if m[0] == "status")
    assert 9 <= n <= 11
    assert all(m[0] == "status" for m in port.sent)


def test_every_verb_of_the_api_has_a_handler():
    handled = set(dispatch.TURRET_VERBS) | set(dispatch.AXIS_VERBS)
    assert handled == set(C.VERBS) | set(C.INTERNAL_VERBS)   # internal: the telemetry process's, no client's
    assert not set(C.INTERNAL_VERBS) & set(C.VERBS)


def test_an_unknown_axis_is_refused_by_name():
    cs = CoSim(CFG)
    reply = cs.daemon.handle(C.parse("enable", b'{"axis": "tilt"}'))
    assert reply["ok"] is False and "no axis 'tilt'" in reply["reason"]


def test_staleness_counts_cycles_without_a_new_reading():
    w = Staleness(limit=3)
    assert w.new(1.0) and not w.new(1.0)
    assert not w.tick(True)
    assert not w.tick(False) and not w.tick(False)
    assert w.tick(False) and w.quiet == 3 and w.worst == 3
    assert not w.tick(True) and w.quiet == 0 and w.worst == 3
    assert not w.tick(False, worst_too=False) and w.worst == 3


def test_encoder_rate_follows_a_ramp_and_ignores_a_repeat():
    r = EncoderRate(0.005)
    r.seed(0.0)
    for k in range(1, 200):
        r.update(0.5 * k * 1e-3, 1e-3)
    assert abs(r.rate - 0.5) < 1e-6
    before = r.rate
    r.update(r.prev, 0.0)   # the same tick again: no span, no new rate
    assert r.rate == before


def test_rate_cross_check_sees_a_gyro_that_disagrees_and_names_a_silent_sensor():
    x = RateCrossCheck(1e-3, 0.1, 0.05)
    x.seed(0.0, 0, 0)
    pos = 0.0
    for k in range(1, 101):
        pos += 0.2e-3                         # the encoder: 0.2 rad/s
        x.encoder(k & 0xFF)
        x.gyro(0.5, k & 0xFF)                 # the gyro: 0.5 rad/s
    mismatch, window_s, lost, silent = x.check(pos)
    assert abs(mismatch - 0.3) < 1e-9 and abs(window_s - 0.1) < 1e-12 and lost is None
    assert x.window_ticks == 0 and x.gyro_angle == 0.0   # a new window
    for k in range(101, 201):
        pos += 0.2e-3
        x.encoder(k & 0xFF)
        x.quiet(0, k - 100)                   # the gyro silent, its angle frozen
    mismatch, _, lost, silent = x.check(pos)
    assert lost == "gyro" and silent == 100 and abs(mismatch + 0.2) < 1e-9
    x.encoder(201 & 0xFF)
    assert x.check(pos) is None               # the window is not full yet
