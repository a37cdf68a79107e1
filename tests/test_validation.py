"""Issue 14: malformed commands are refused with the reason and the field, never clipped,
never applied, and every payload gets a structured answer.

Each class of payload found by the probe is sent as JSON through the parser and the loop
(``parse`` → ``Daemon.handle``) of a co-simulated geared-50kg turret (az continuous on a slip
ring, el limited to [-0.35, 1.5] rad): it is refused with the field's path, and the axis does
not move and the loop keeps sending command frames."""

import json
import math
import threading

import msgspec
import pytest

import turretd.harness.campaign as campaign
from turretd.control.trajectory import ReferenceGenerator
from turretd.daemon import commands as C
from turretd.daemon import validate as V
from turretd.daemon.reporting import gains
from turretd.harness.cosim import CoSim

INF, NAN = float("inf"), float("nan")


@pytest.fixture()
def cs():
    cs = CoSim(campaign._config(campaign.default_base(), None))
    cs.daemon.enable_all()
    cs.run(0.02)
    return cs


def _send(cs, verb, payload):
    """A request as a client sends it: bytes → parse → the loop (at a cycle boundary)."""
    try:
        cmd = C.parse(verb, payload if isinstance(payload, bytes) else json.dumps(payload).encode())
    except ValueError as err:
        return C.refuse(str(err), getattr(err, "field", None))
    return cs.step(command=cmd)


def _idle(cs, axis):
    for ax in cs.daemon.axes:
        if ax.name == axis:
            cs.daemon.disable(ax)
    cs.step()


# -- the probe's payloads, through parse and the loop --------------------------------------
REFUSED = [
    # 1: accelerations and rates
    ("rate", {"axis": "az", "rate_rad_s": 0, "accel_rad_s2": -1}, "accel_rad_s2"),
    ("rate", {"axis": "az", "rate_rad_s": 0.5, "accel_rad_s2": 0}, "accel_rad_s2"),
    ("rate", {"axis": "az", "rate_rad_s": 0.5, "accel_rad_s2": 1e308}, "accel_rad_s2"),
    ("rate", {"axis": "az", "rate_rad_s": 0.5, "accel_rad_s2": 6.0}, "accel_rad_s2"),   # above az's 5
    ("rate", {"axis": "az", "rate_rad_s": 1e308}, "rate_rad_s"),
    ("rate", {"axis": "az", "rate_rad_s": -2.5}, "rate_rad_s"),
    ("rate", b'{"axis": "az", "rate_rad_s": 1e400}', "rate_rad_s"),                    # inf in JSON
    ("rate", b'{"axis": "az", "rate_rad_s": NaN}', "$"),                               # not JSON
    ("rate", b'{"axis": "az", "rate_rad_s": Infinity}', "$"),
    ("move", {"axis": "el", "position_rad": 0.1, "accel_rad_s2": -1}, "accel_rad_s2"),
    ("move", {"axis": "el", "position_rad": 0.1, "accel_rad_s2": 1e308}, "accel_rad_s2"),
    ("move", {"axis": "el", "position_rad": 0.1, "accel_rad_s2": 8.5}, "accel_rad_s2"),  # above el's 8
    ("move", {"axis": "el", "position_rad": 0.1, "rate_rad_s": 0}, "rate_rad_s"),
    ("move", {"axis": "el", "position_rad": 0.1, "rate_rad_s": -1}, "rate_rad_s"),
    ("move", {"axis": "el", "position_rad": 0.1, "rate_rad_s": 2.5}, "rate_rad_s"),
    ("move", {"axis": "el", "position_rad": 0.1, "rate_rad_s": 1e308}, "rate_rad_s"),
    # 3, 5: steps
    ("step", {"axis": "az", "amplitude_rad": 1e308}, "amplitude_rad"),
    ("step", {"axis": "az", "amplitude_rad": -1e308}, "amplitude_rad"),
    ("step", {"axis": "az", "amplitude_rad": 7.0}, "amplitude_rad"),                   # more than a turn
    ("step", {"axis": "az", "amplitude_rad": 0}, "amplitude_rad"),
    ("step", {"axis": "el", "amplitude_rad": 1.6}, "amplitude_rad"),                   # beyond el's limit
    ("step", {"axis": "el", "amplitude_rad": -0.4}, "amplitude_rad"),
    ("step", {"axis": "az", "amplitude_rad": 0.1, "settling_band": -0.02}, "settling_band"),
    ("step", {"axis": "az", "amplitude_rad": 0.1, "settling_band": 0}, "settling_band"),
    ("step", {"axis": "az", "amplitude_rad": 0.1, "settling_band": 1}, "settling_band"),
    ("step", {"axis": "az", "amplitude_rad": 0.1, "duration_s": 0}, "duration_s"),
    ("step", {"axis": "az", "amplitude_rad": 0.1, "duration_s": 601}, "duration_s"),
    ("step", {"axis": "az", "amplitude_rad": 0.1, "duration_s": 1e308}, "duration_s"),
    # 4: absurd positions, every axis
    ("move", {"axis": "az", "position_rad": 1e308}, "position_rad"),
    ("move", {"axis": "az", "position_rad": -1e308}, "position_rad"),
    ("move", {"axis": "az", "position_rad": 1e308, "relative": True}, "position_rad"),
    ("move", {"axis": "az", "position_rad": -1e308, "relative": True}, "position_rad"),
    ("move", {"axis": "az", "position_rad": 13.0}, "position_rad"),                    # beyond ±4π
    ("move", {"axis": "az", "position_rad": 6.5, "relative": True}, "position_rad"),   # beyond a turn
    ("move", {"axis": "el", "position_rad": 1e308}, "position_rad"),
    ("move", {"axis": "el", "position_rad": 1.6}, "position_rad"),
    ("move", {"axis": "el", "position_rad": -0.4}, "position_rad"),
    ("move", {"axis": "el", "position_rad": 2.0, "relative": True}, "position_rad"),
    ("move", b'{"axis": "az", "position_rad": 1e400}', "position_rad"),
    ("move", b'{"axis": "az", "position_rad": -1e400, "relative": true}', "position_rad"),
    # jogging a limited axis
    ("rate", {"axis": "el", "rate_rad_s": 0.1}, "axis"),
    # 6 and other malformed payloads
    ("status", b"[" * 2000, "$"),
    ("status", b"{" * 2000, "$"),
    ("enable", b'{"axis": ' + b"[" * 1500 + b"]" * 1500 + b"}", "$"),
    ("enable", b"[" * 1500 + b"]" * 1500, "$"),
    ("move", b"[1, 2]", "$"),
    ("move", b'"az"', "$"),
    ("move", b"42", "$"),
    ("move", b"null", "$"),
    ("move", b"true", "$"),
    ("status", b"\xff\xfe\xfd", "$"),
    ("move", b'{"axis": "az\xc3", "position_rad": 0.1}', "$"),
    ("status", b" " * 5000, "$"),
    ("status", b'{"a": "' + b"x" * 4990 + b'"}', "$"),
    ("move", b"{not json", "$"),
    ("move", {"axis": "az", "position_rad": "far"}, "position_rad"),
    ("move", {"axis": "az", "position_rad": 0.1, "colour": 1}, "colour"),
    ("move", {"axis": "az"}, "position_rad"),
    ("fly", {}, "verb"),
]


@pytest.mark.parametrize("verb,payload,field", REFUSED,
                         ids=[f"{v}-{(p if isinstance(p, bytes) else json.dumps(p).encode())[:40]!r}"
                              for v, p, _ in REFUSED])
def test_every_malformed_payload_is_refused_with_its_field_and_nothing_moves(cs, verb, payload, field):
    gens = [(a.generator.mode, a.generator.target, a.generator.target_rate) for a in cs.daemon.axes]
    truth = [a.position_rad for a in cs.sim.plant.axes]
    reply = _send(cs, verb, payload)
    assert reply["ok"] is False and reply["field"] == field and reply["reason"], reply
    assert set(reply) == {"ok", "reason", "field"}
    assert [(a.generator.mode, a.generator.target, a.generator.target_rate) for a in cs.daemon.axes] == gens
    frames = [d.commands for d in cs.sim.stats.drivers]
    cs.run(0.2)
    assert [d.commands - n for d, n in zip(cs.sim.stats.drivers, frames)] == [200, 200]  # one a cycle
    assert all(abs(a.position_rad - p) < 2e-3 for a, p in zip(cs.sim.plant.axes, truth))
    assert all(a.lifecycle.state == "enabled" for a in cs.daemon.axes)


GAINS = [({"kp": -12}, "kp"), ({"kp": 0}, "kp"), ({"kp": 1e308}, "kp"), ({"kp": 48.0}, "kp"),  # az: ω_r/2 = 47.1
         ({"ki": -1}, "ki"), ({"ki": 1.5}, "ki"), ({"ki": 1e308}, "ki"), ({"kd": -0.1}, "kd"),
         ({"kd": 2.0}, "kd"), ({"controller": "fuzzy"}, "controller"), (b'{"axis": "az", "kp": 1e400}', "kp"),
         ({"ki": 0.03}, "ki"),                      # az: kP·T/2 = 46.4 x 1 ms / 2 = 0.0232
         ({"kp": 47.0, "ki": 0.03}, "ki"),          # 47 x 1 ms / 2 = 0.0235
         ({"kp": 5.0}, "kp"),                       # the configured ki 0.0054 is then above 5 x 1 ms / 2
         ({"controller": "adaptive-literal"}, "controller")]


@pytest.mark.parametrize("payload,field", GAINS)
def test_bad_gains_are_refused_while_idle_and_then_enable_holds_still(cs, payload, field):
    _idle(cs, "az")
    before = gains(cs.daemon.by_name["az"])
    reply = _send(cs, "gains", payload if isinstance(payload, bytes) else {"axis": "az", **payload})
    assert reply["ok"] is False and reply["field"] == field, reply
    assert gains(cs.daemon.by_name["az"]) == before
    assert _send(cs, "enable", {"axis": "az"})["ok"]
    az = cs.sim.plant.axes[0].position_rad
    cs.run(0.5)
    assert abs(cs.sim.plant.axes[0].position_rad - az) < 2e-3
    assert cs.daemon.by_name["az"].lifecycle.state == "enabled"


def test_gains_within_the_bounds_are_taken():
    cs = CoSim(campaign._config(campaign.default_base(), None))
    r = cs.daemon.handle(C.Gains(axis="az", kp=47.0, ki=0.02))
    assert r["ok"] and r["kp"] == 47.0 and r["ki"] == 0.02
    r = cs.daemon.handle(C.Gains(axis="az", kp=20.0))   # the kI in effect (0.02) is then too big for it
    assert r["field"] == "kp" and "0.01 = kP·T/2" in r["reason"], r
    assert cs.daemon.handle(C.Gains(axis="az", kp=20.0, ki=0.01))["ok"]
    r = cs.daemon.handle(C.Gains(axis="el", kp=62.0, controller="pid", kd=1.0))   # el: ω_r/2 = 62.8
    assert r["ok"] and r["kd"] == 1.0
    assert not cs.daemon.handle(C.Gains(axis="el", kp=63.0))["ok"]


def test_the_cascade_kp_bound_is_half_the_rate_loop_bandwidth(geared, paper_bare):
    assert V.kp_max(geared.axes["az"]) == pytest.approx(0.5 * 2 * math.pi * 15.0)
    assert V.kp_max(geared.axes["el"]) == pytest.approx(0.5 * 2 * math.pi * 20.0)
    assert V.kp_max(paper_bare.axes["az"]) == V.KP_PAPER_MAX == 1e4
    for turret in (geared, paper_bare):  # the configured gains pass their own checks
        for axis in turret.axes.values():
            gains = axis.control.paper if axis.control.structure == "paper" else axis.control.cascade
            cmd = C.Gains(axis="a", kp=gains.kp, ki=gains.ki, kd=gains.kd)
            assert V.check(cmd, axis, 1.0, None, period_s=1e-3) is None


# -- structs built in-process are checked too (msgspec checks only what it decodes) --------
@pytest.mark.parametrize("cmd,field", [
    (C.Rate(axis="az", rate_rad_s=0.0, accel_rad_s2=-1.0), "accel_rad_s2"),
    (C.Rate(axis="az", rate_rad_s=0.0, accel_rad_s2=NAN), "accel_rad_s2"),
    (C.Rate(axis="az", rate_rad_s=0.0, accel_rad_s2=INF), "accel_rad_s2"),
    (C.Rate(axis="az", rate_rad_s=NAN), "rate_rad_s"),
    (C.Rate(axis="az", rate_rad_s=-INF), "rate_rad_s"),
    (C.Move(axis="az", position_rad=NAN), "position_rad"),
    (C.Move(axis="az", position_rad=INF), "position_rad"),
    (C.Move(axis="az", position_rad=1e308, relative=True), "position_rad"),
    (C.Move(axis="el", position_rad=0.1, rate_rad_s=NAN), "rate_rad_s"),
    (C.Move(axis="el", position_rad=0.1, accel_rad_s2=INF), "accel_rad_s2"),
    (C.Move(axis="az", position_rad="1"), "position_rad"),
    (C.Step(axis="az", amplitude_rad=NAN), "amplitude_rad"),
    (C.Step(axis="az", amplitude_rad=1e308), "amplitude_rad"),
    (C.Step(axis="az", amplitude_rad=0.1, settling_band=NAN), "settling_band"),
    (C.Step(axis="az", amplitude_rad=0.1, duration_s=INF), "duration_s"),
])
def test_commands_built_in_process_are_checked_too(cs, cmd, field):
    before = [(a.generator.mode, a.generator.target) for a in cs.daemon.axes]
    r = cs.step(command=cmd)
    assert r["ok"] is False and r["field"] == field, r
    assert [(a.generator.mode, a.generator.target) for a in cs.daemon.axes] == before


@pytest.mark.parametrize("cmd,field", [
    (C.Gains(axis="az", kp=NAN), "kp"), (C.Gains(axis="az", kp=-12.0), "kp"), (C.Gains(axis="az", ki=-INF), "ki"),
    (C.Gains(axis="az", kd=NAN), "kd")])
def test_in_process_gains_are_checked_too(cmd, field):
    cs = CoSim(campaign._config(campaign.default_base(), None))
    r = cs.daemon.handle(cmd)
    assert r["ok"] is False and r["field"] == field, r


# -- what is accepted ----------------------------------------------------------------------
def test_the_edges_of_the_ranges_are_accepted(cs):
    az = cs.daemon.by_name["az"]
    assert cs.step(command=C.Move(axis="az", position_rad=4 * math.pi))["ok"]   # = 0 rad: the short way
    assert az.generator.target == pytest.approx(0.0, abs=1e-9)
    r = cs.step(command=C.Move(axis="az", position_rad=2 * math.pi - 1e-9, relative=True, rate_rad_s=2.0,
                               accel_rad_s2=5.0))
    assert r["ok"]
    assert cs.step(command=C.Rate(axis="az", rate_rad_s=-2.0, accel_rad_s2=5.0))["ok"]
    assert cs.step(command=C.Stop())["ok"]
    assert cs.step(command=C.Move(axis="el", position_rad=1.5))["ok"]
    assert cs.step(command=C.Move(axis="el", position_rad=-0.35))["ok"]
    r = _send(cs, "step", {"axis": "az", "amplitude_rad": -1.0, "duration_s": 600, "settling_band": 0.999})
    assert r["ok"], r   # a step of at most 1 rad (V.STEP_MAX_RAD)


def test_the_probe_of_issue_14_leaves_az_where_it_was(cs):
    """The sequence that turned az past a full turn, then kp −12 and enable."""
    az0 = cs.sim.plant.axes[0].position_rad
    for verb, payload in [("rate", {"axis": "az", "rate_rad_s": 0, "accel_rad_s2": -1}),
                          ("step", {"axis": "az", "amplitude_rad": 1e308}),
                          ("move", {"axis": "az", "position_rad": 1e308, "relative": True}),
                          ("move", {"axis": "az", "position_rad": 1e308})]:
        assert not _send(cs, verb, payload)["ok"]
        cs.run(0.3)
    _idle(cs, "az")
    assert _send(cs, "gains", {"axis": "az", "kp": -12})["field"] == "kp"
    assert _send(cs, "enable", {"axis": "az"})["ok"]
    cs.run(0.5)
    assert abs(cs.sim.plant.axes[0].position_rad - az0) < 2e-3
    assert not cs.daemon.faults


# -- the parser ----------------------------------------------------------------------------
def test_the_depth_scan_ignores_brackets_in_strings():
    assert C.nesting_depth(b'{"axis": "[[[[[[[[[[[[[[[[[[[[[\\"[[[["}') == 1
    assert C.nesting_depth(b'{"a": [[[]]], "b": {"c": "}}}"}}') == 4
    assert C.parse("enable", b'{"axis": "' + b"[" * 100 + b'"}').axis == "[" * 100   # refused later: no such axis
    with pytest.raises(ValueError, match="nested more than 8"):
        C.parse("status", b'{"a": ' + b"[" * 8 + b"]" * 8 + b"}")
    with pytest.raises(ValueError, match="unknown field"):   # 8 deep is not refused for its depth
        C.parse("status", b'{"a": ' + b"[" * 7 + b"]" * 7 + b"}")


@pytest.mark.parametrize("payload", [b"[" * 2000, b'{"a":' * 3000, b"[" * 1500 + b"]" * 1500, b"\xff" * 10,
                                     b'{"axis": "\xed\xa0\x80"}', bytearray(b'{"axis": "az"}'), "{}", None, 42])
def test_parse_only_ever_raises_a_value_error_with_a_field(payload):
    try:
        cmd = C.parse("enable", payload)
    except ValueError as err:
        assert isinstance(err, C.CommandError) and str(err) and err.field
    else:
        assert isinstance(cmd, C.Enable)


def test_refuse_keeps_its_shape():
    assert C.refuse("no") == {"ok": False, "reason": "no"}
    assert C.refuse("no", "kp") == {"ok": False, "reason": "no", "field": "kp"}


def test_the_command_schema_shows_the_ranges():
    defs = msgspec.json.schema(C.Command)["$defs"]

    def prop(cls, name):
        p = defs[cls]["properties"][name]
        return p["anyOf"][0] if "anyOf" in p else p

    assert prop("Rate", "accel_rad_s2")["exclusiveMinimum"] == 0 and prop("Rate", "accel_rad_s2")["maximum"] == 1e4
    assert prop("Move", "rate_rad_s")["exclusiveMinimum"] == 0
    assert prop("Move", "position_rad")["maximum"] == 1000.0 and "4π" in prop("Move", "position_rad")["description"]
    assert prop("Step", "settling_band") == {**prop("Step", "settling_band"), "exclusiveMinimum": 0,
                                             "exclusiveMaximum": 1}
    assert prop("Step", "duration_s")["maximum"] == 600
    assert prop("Gains", "kp")["exclusiveMinimum"] == 0 and prop("Gains", "ki")["minimum"] == 0
    assert prop("Gains", "ki")["maximum"] == 1 and prop("Gains", "kd")["maximum"] == 1


# -- the reference generator refuses what the daemon must never pass it --------------------
@pytest.mark.parametrize("call", [
    lambda g: g.move_to(NAN), lambda g: g.move_to(INF), lambda g: g.move_to(1.0, rate_max=0.0),
    lambda g: g.move_to(1.0, rate_max=-1.0), lambda g: g.move_to(1.0, rate_max=NAN),
    lambda g: g.move_to(1.0, rate_max=3.0), lambda g: g.move_to(1.0, accel_max=-1.0),
    lambda g: g.move_to(1.0, accel_max=INF), lambda g: g.move_to(1.0, accel_max=0.0),
    lambda g: g.jog(NAN), lambda g: g.jog(-INF), lambda g: g.jog(2.5), lambda g: g.jog(0.5, accel_max=-1.0),
    lambda g: g.jog(0.5, accel_max=NAN), lambda g: g._limits(None, -1.0)])
def test_the_generator_raises_on_bad_limits_and_is_left_unchanged(call):
    g = ReferenceGenerator(0.0, 2.0, 5.0)
    g.move_to(0.5)
    g.update(1e-3)
    before = (g.mode, g.target, g.target_rate, g._rate_lim, g._accel_lim)
    with pytest.raises(ValueError):
        call(g)
    assert (g.mode, g.target, g.target_rate, g._rate_lim, g._accel_lim) == before


@pytest.mark.parametrize("rate,accel", [(INF, 1.0), (1.0, INF), (NAN, 1.0), (1.0, 0.0)])
def test_the_generator_needs_finite_positive_limits(rate, accel):
    with pytest.raises(ValueError):
        ReferenceGenerator(0.0, rate, accel)


# -- the telemetry service answers every query ---------------------------------------------
class _Query:
    def __init__(self, verb, payload):
        self.key_expr = f"turret/t/cmd/{verb}"
        self.payload = None if payload is None else type("P", (), {"to_bytes": lambda s: payload})()
        self.replies = []
        self.done = threading.Event()

    def reply(self, key, body):
        self.replies.append(json.loads(body))
        self.done.set()


def _service(request):
    from turretd.telemetry.service import TelemetryService
    svc = object.__new__(TelemetryService)
    svc.recorder, svc._t0_wall, svc._lock, svc._collectors = None, 0.0, threading.Lock(), []
    svc._steps = threading.BoundedSemaphore(2)
    svc._json, svc.live = None, None   # Zenoh not open, no live view
    svc.request = request
    return svc


@pytest.mark.parametrize("verb,payload", [("status", b"[" * 2000), ("enable", b"[" * 1500 + b"]" * 1500),
                                          ("status", b"\xff"), ("move", b"x" * 5000), ("status", None),
                                          ("fly", b"{}"), ("status", b'{"a": ' * 600)])
def test_every_query_gets_a_structured_answer(verb, payload):
    q = _Query(verb, payload)
    _service(lambda cmd: {"ok": True})._on_query(q)
    assert len(q.replies) == 1 and set(q.replies[0]) >= {"ok"}
    if payload is not None:
        assert q.replies[0]["ok"] is False and q.replies[0]["field"] and q.replies[0]["reason"]


def test_an_unexpected_error_is_answered_not_dropped():
    def boom(cmd):
        raise RuntimeError("the pipe broke")

    class _BadPayload(_Query):
        def __init__(self):
            super().__init__("status", b"{}")
            self.payload = type("P", (), {"to_bytes": lambda s: 1 / 0})()

    q = _BadPayload()
    _service(boom)._on_query(q)
    assert q.replies == [{"ok": False, "reason": "internal error: ZeroDivisionError: division by zero"}]
    q = _Query("step", b'{"axis": "az", "amplitude_rad": 0.1}')
    _service(boom)._on_query(q)     # the step's own thread
    assert q.done.wait(5.0) and q.replies[0]["reason"].startswith("internal error: RuntimeError")
    q = _Query("status", b"{}")
    _service(boom)._answer(q, "status", b"[" * 3000, {"ok": True, "x": object()})   # cannot be encoded
    assert q.replies[0]["ok"] is False and "could not be encoded" in q.replies[0]["reason"]


def test_the_fault_table_lists_the_command_checks():
    from turretd.daemon.faults import markdown
    text = markdown()
    assert "### What every command is checked against" in text
    assert all(f"* {rule}" in text for rule in V.RULES)


@pytest.mark.parametrize("verb,payload,axis", [
    ("move", {"axis": "az", "position_rad": 0.0}, 0),
    ("stop", {"axis": "az"}, 0),
    ("rate", {"axis": "az", "rate_rad_s": -0.5}, 0),
    ("move", {"axis": "el", "position_rad": 0.0}, 1),
    ("move", {"axis": "el", "position_rad": 0.02, "relative": True}, 1),
])
def test_a_command_that_takes_over_a_step_starts_where_the_axis_is(cs, verb, payload, axis):
    """Found by test_command_fuzz: a move to 0 rad 36 ms into a 1 rad step of az (the axis
    at 0.01 rad) first took it to 0.66 rad: the move started from the step's reference."""
    name = ("az", "el")[axis]
    assert _send(cs, "step", {"axis": name, "amplitude_rad": 1.0})["ok"]
    cs.run(0.036)
    here = cs.sim.plant.axes[axis].position_rad
    assert _send(cs, verb, payload)["ok"]
    assert cs.daemon.by_name[name].generator.position == pytest.approx(here, abs=0.01)
    top = here
    for _ in range(600):
        cs.step()
        top = max(top, cs.sim.plant.axes[axis].position_rad)
    assert top < here + 0.2, (here, top)   # it decelerates from ~1 rad/s at 5-8 rad/s²: < 0.1 rad
    assert not cs.daemon.faults
