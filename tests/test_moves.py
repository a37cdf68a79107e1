"""Moves through the daemon in simulated time (co-simulation: the daemon, the bus codecs and
the simulator in one process): with the reference generator's rate fed forward to the rate
loop, a move follows its ramp and ends at its target; without, the position law alone chases
the ramp (with the presets' former hand gains the axis then rested short: issue 12's 2.1 mrad
after a 10° move). With its acceleration fed forward
too (times the axis's inertia, as a current), the rate loop needs no error to accelerate the
axis, and the overshoot the rate feed-forward alone left goes."""

import math

import msgspec
import pytest

from turretd.daemon import commands as C
from turretd.harness.campaign import _config, default_base
from turretd.harness.cosim import CoSim


def _cosim(feedforward: bool, accel: bool | None = None) -> CoSim:
    """``feedforward``: the generator's rate to the rate loop; ``accel`` (default: the same):
    its acceleration times the inertia to the current command."""
    base = default_base()
    accel = feedforward if accel is None else accel
    axes = {n: msgspec.structs.replace(a, control=msgspec.structs.replace(
        a.control, rate_feedforward=feedforward, accel_feedforward=accel)) for n, a in base.turret.axes.items()}
    cs = CoSim(_config(msgspec.structs.replace(base, turret=msgspec.structs.replace(base.turret, axes=axes)), None),
               trace_s=0.1)
    for a in ("az", "el"):
        assert cs.daemon.handle(C.Enable(axis=a))["ok"]
    cs.run(1.0)
    return cs


def _move(cs: CoSim, axis: str, deg: float, seconds: float = 3.0) -> tuple[float, float, float]:
    """(the rest error [rad] ``seconds`` after the command, the largest following error (of the
    reference as the feedback takes it: ``control.feedforward_delay_s`` late), the overshoot
    beyond the target [rad])."""
    ax = next(a for a in cs.daemon.axes if a.name == axis)
    target = ax.pos + math.radians(deg)
    assert cs.daemon.handle(C.Move(axis=axis, position_rad=target))["ok"]
    follow = over = 0.0
    from turretd.control.build import feedforward_delay_cycles
    late = feedforward_delay_cycles(ax.config, cs.period)
    refs = [ax.ref] * (late + 1)
    for _ in range(int(round(seconds / cs.period))):
        cs.step()
        refs = [*refs[1:], ax.ref]
        follow = max(follow, abs(refs[0] - ax.pos))
        over = max(over, math.copysign(1.0, deg) * (ax.pos - target))
    return abs(ax.pos - target), follow, over


def test_with_the_acceleration_fed_forward_too_a_move_barely_overshoots():
    both, rate_only = _cosim(True, accel=True), _cosim(True, accel=False)
    for axis, deg in (("az", 10.0), ("el", 5.0), ("az", -1.0)):
        rest, follow, over = _move(both, axis, deg)
        rest1, follow1, over1 = _move(rate_only, axis, deg)
        print(f"{axis} {deg:+g}°: rest {rest * 1e3:.3f} mrad, following {follow * 1e3:.2f} mrad, overshoot "
              f"{over * 1e3:.3f} mrad; rate feed-forward only {rest1 * 1e3:.3f}, {follow1 * 1e3:.2f}, "
              f"{over1 * 1e3:.3f}")   # pytest -s
        assert over < 0.15e-3 and follow < 0.3e-3, (over, follow)
        assert follow1 > 4 * follow     # what the acceleration feed-forward removes: the rate loop's lag
        assert rest < 0.05e-3


def test_with_the_rate_fed_forward_a_move_rests_at_its_target():
    cs, plain = _cosim(True), _cosim(False)
    for axis, deg in (("az", 10.0), ("el", 5.0), ("az", -1.0)):
        rest, follow, over = _move(cs, axis, deg)
        rest0, follow0, over0 = _move(plain, axis, deg)
        print(f"{axis} {deg:+g}°: rest {rest * 1e3:.3f} mrad, following {follow * 1e3:.2f} mrad, overshoot "
              f"{over * 1e3:.2f} mrad; without feed-forward {rest0 * 1e3:.3f}, {follow0 * 1e3:.2f}, "
              f"{over0 * 1e3:.2f}")   # pytest -s
        assert rest < 0.05e-3, rest            # issue 12's goal: ±0.05 mrad of the target
        assert follow < 0.25 * follow0         # the ramp followed, not chased
        # The baseline still shows what the test is about: the position law alone chases the
        # ramp (with the presets' designed gains, and the integral they have, it then ends near
        # the target too: the old hand gains rested 2.1 mrad short, issue 12).
        assert follow0 > 3e-3, follow0


# -- settled: inside the band for a dwell, not the first instant inside it -----------------
def test_the_settle_watch_needs_the_dwell_without_a_break():
    from turretd.control.settle import SettleWatch
    w = SettleWatch(1e-3, 0.1)
    assert not any(w.update(5e-4, 1e-3) for _ in range(99))    # 99 ms inside: not yet
    assert w.update(5e-4, 1e-3)                                 # 100 ms
    assert not w.update(1.5e-3, 1e-3)                           # out once (an overshoot): over
    assert not any(w.update(-5e-4, 1e-3) for _ in range(99))   # the dwell starts again
    assert w.update(-5e-4, 1e-3)
    assert not w.update(None, 1e-3)                             # moving again: not settled
    assert not w.update(float("nan"), 1e-3)
    assert SettleWatch(1e-3, 0.0).update(0.0, 1e-3)             # no dwell: inside is settled
    with pytest.raises(ValueError):
        SettleWatch(0.0, 0.1)


def test_status_says_settled_only_a_dwell_after_the_move_entered_its_band():
    cs = _cosim(True)
    ax = next(a for a in cs.daemon.axes if a.name == "az")
    lim = ax.config.limits
    target = ax.pos + math.radians(5.0)
    assert cs.daemon.handle(C.Move(axis="az", position_rad=target))["ok"]
    entered = settled = None
    for k in range(int(round(3.0 / cs.period))):
        cs.step()
        t = k * cs.period
        inside = ax.generator.mode == "hold" and abs(ax.generator.position - ax.pos) <= lim.settle_band_rad
        if not inside:
            entered = None
            assert not cs.daemon.status()["axes"]["az"]["settled"]   # never while outside the band
        elif entered is None:
            entered = t
        if settled is None and cs.daemon.status()["axes"]["az"]["settled"]:
            settled = t
            break
    assert entered is not None and settled is not None, "the move never settled"
    assert settled - entered == pytest.approx(lim.settle_dwell_s, abs=2 * cs.period)
    assert abs(ax.pos - target) <= lim.settle_band_rad


def test_the_friction_feed_forward_adds_the_friction_at_the_references_rate():
    from turretd.control.build import build_axis_controller, friction_ff
    el = default_base().turret.axes["el"]
    base = msgspec.structs.replace(el, control=msgspec.structs.replace(
        el.control, friction_feedforward=False, friction_rate="reference", feedforward_delay_s=0.0))
    on = msgspec.structs.replace(base, control=msgspec.structs.replace(base.control, friction_feedforward=True))
    with_ff, without = build_axis_controller(on, 1e-3), build_axis_controller(base, 1e-3)
    args = (0.2, 0.2, 0.0, 1e-3, 0.01)   # on target, the reference turning at 0.01 rad/s, the axis still (no saturation)
    extra = with_ff.update(*args) - without.update(*args)
    assert extra == pytest.approx(friction_ff(base, base.control.friction_smoothing_rad_s).current(0.01, 0.2))
    assert extra > 0


def _el(**control):
    el = default_base().turret.axes["el"]
    return msgspec.structs.replace(el, control=msgspec.structs.replace(el.control, **control))


def test_on_the_commanded_rate_the_friction_goes_the_way_the_law_asks_with_the_reference_at_rest():
    """``friction_rate = "command"``: an axis held 0.05 mrad short by friction, the reference
    at rest, gets the Coulomb friction toward its target at once (on the reference's rate,
    zero, it gets none: the integrals have to wind up past the friction first)."""
    from turretd.control.build import build_axis_controller, friction_ff
    common = dict(friction_feedforward=True, feedforward_delay_s=0.0)
    on_cmd = build_axis_controller(_el(friction_rate="command", **common), 1e-3)
    on_ref = build_axis_controller(_el(friction_rate="reference", **common), 1e-3)
    off = build_axis_controller(_el(friction_feedforward=False, feedforward_delay_s=0.0), 1e-3)
    ff = friction_ff(_el(), _el().control.friction_smoothing_rad_s)
    unbalance = ff.current(0.0, 0.2 - 5e-5)
    args = (0.2, 0.2 - 5e-5, 0.0, 1e-3)          # the axis 0.05 mrad short, still; the reference at rest
    i_cmd, i_ref, i_off = (c.update(*args) for c in (on_cmd, on_ref, off))
    assert i_ref - i_off == pytest.approx(unbalance)                  # the reference's rate is 0: no Coulomb
    assert i_cmd - i_off > unbalance + 0.5 * ff.coulomb_n_m / ff.newton_metre_per_amp   # toward the target
    args = (0.2, 0.2 + 5e-5, 0.0, 1e-3)          # past it: the other way
    on_cmd.reset(), off.reset()
    assert on_cmd.update(*args) - off.update(*args) < unbalance - 0.5 * ff.coulomb_n_m / ff.newton_metre_per_amp


def test_the_feedback_takes_the_reference_of_the_delay_ago_and_the_currents_the_present_one():
    from turretd.control.build import build_axis_controller
    late = build_axis_controller(_el(feedforward_delay_s=2e-3), 1e-3)
    now = build_axis_controller(_el(feedforward_delay_s=0.0), 1e-3)
    refs = [(0.0, 0.0, 0.0), (0.0, 0.0, 8.0), (4e-6, 8e-3, 8.0), (1.6e-5, 1.6e-2, 8.0), (3.6e-5, 2.4e-2, 8.0)]
    seen = []
    for ref, rate, accel in refs:
        late.update(ref, 0.0, 0.0, 1e-3, rate, accel)
        seen.append(late.error)
    assert seen == pytest.approx([r[0] for r in [refs[0], refs[0], refs[0], refs[1], refs[2]]], abs=1e-15)
    # The currents fed forward are the present reference's: a delay-0 controller given the
    # delayed reference and the present acceleration commands the same current.
    late.reset()
    for k, (ref, rate, accel) in enumerate(refs):
        a = late.update(ref, 0.0, 0.0, 1e-3, rate, accel)
        d_ref, d_rate, _ = refs[max(0, k - 2)]
        b = now.update(d_ref, 0.0, 0.0, 1e-3, d_rate, accel)
    assert a == pytest.approx(b, rel=1e-12)


def test_after_something_else_drove_the_rate_loop_the_delayed_references_start_afresh():
    """A LOS mode (or a stop ramp) drives the rate loop without the joint controller: when it
    takes over again its delayed references are not those of before (they would be an error
    of however far the joints went meanwhile, for the delay's cycles)."""
    from turretd.control.build import build_axis_controller
    c = build_axis_controller(_el(feedforward_delay_s=2e-3), 1e-3)
    for _ in range(5):
        c.update(0.2, 0.2, 0.0, 1e-3)
    c.rate_loop.update(0.01, 1e-3)                 # someone else's cycle
    c.update(0.25, 0.25, 0.0, 1e-3)                # the axis is at 0.25 now, and so is the reference
    assert c.error == pytest.approx(0.0, abs=1e-12)
    c2 = build_axis_controller(_el(feedforward_delay_s=2e-3), 1e-3)
    for _ in range(5):
        c2.update(0.2, 0.2, 0.0, 1e-3)
    c2.update(0.25, 0.25, 0.0, 1e-3)               # its own cycles: the delay holds (a step of the reference)
    assert c2.error == pytest.approx(0.2 - c2.filtered_position, abs=1e-12)


def test_the_delay_rounds_to_whole_periods_halves_up():
    from turretd.control.build import feedforward_delay_cycles
    assert feedforward_delay_cycles(_el(feedforward_delay_s=1e-3), 2e-3) == 1    # 500 Hz: not 0
    assert feedforward_delay_cycles(_el(feedforward_delay_s=2e-3), 1e-3) == 2
    assert feedforward_delay_cycles(_el(feedforward_delay_s=0.0), 1e-3) == 0
