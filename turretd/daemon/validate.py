"""Per-axis checks of a command, before the loop applies it: pure (no I/O, no state changed).

The request's JSON has already been decoded into a struct of :mod:`turretd.daemon.commands`,
whose fields carry static ranges (``msgspec.Meta``, shown by the command schema). Those hold
for every axis; :func:`check` adds what depends on the axis: its configuration, its limits,
its rate limit and where its reference generator is now. It returns None, or the refusal
``{"ok": false, "reason": "…", "field": "<path>"}``. Nothing is ever clipped: a value outside
its range is refused, and the reply says which field and why. :func:`static` re-checks the
static ranges too (and finiteness), since a struct built in-process (the co-simulation,
tests, the loop's own callers) is not checked by msgspec.

The rules
=========

Every number must be finite. Then, per command:

* **move**: the target is within ``[position_min_rad, position_max_rad]``. On an axis
  without both limits (a ``continuous`` slip-ring azimuth, or an unlimited axis) an absolute
  angle must satisfy ``|angle| <= CONTINUOUS_SPAN_RAD`` (4π: two turns either way; on a
  continuous axis it is then reached the short way, so any angle is reachable with values in
  ±π already; a value beyond ±4π is a unit error, such as degrees sent as radians, or
  garbage), and a relative move may put the target at most ``RELATIVE_MAX_RAD`` (one turn,
  2π) from the current reference: more than one turn is never needed to reach any angle.
  ``rate_rad_s``, if given, in ``(0, rate limit]``; ``accel_rad_s2``, if given, in
  ``(0, accel_max_rad_s2]``; on an axis with position limits that is moving, the axis must
  come to rest inside them at that deceleration from its rate now.
* **rate** (jog): ``|rate_rad_s| <= rate limit``; ``accel_rad_s2`` as for a move; only on an
  axis without position limits (jog a limited axis with moves).
* **step**: ``amplitude_rad`` non-zero and ``|amplitude_rad| <= STEP_MAX_RAD`` (1 rad: a step is
  a raw test of the loop, moves go through ``move``); the target (reference + amplitude) and
  a quarter of the step beyond it (its overshoot allowance) within the limits;
  ``duration_s`` in ``(0, 600]``; ``settling_band`` in ``(0, 1)``.
* **gains**: ``controller`` one of :data:`turretd.control.build.CONTROLLERS` except
  ``adaptive-literal`` (:data:`LIVE_CONTROLLERS`): the paper's adaptive law exactly as printed,
  without its guards, is for offline studies (``turretd step --offline``); on geared-50kg's
  elevation it ran away by 0.5 rad within 0.5 s of ``enable``, holding still, until
  ``following_error`` latched. ``0 < kp <= kp_max``, ``0 <= ki <= ki_max``,
  ``0 <= kd <= KD_MAX_S`` with:

  - **cascade** (kP in (rad/s)/rad commands the rate loop): with the rate loop as the
    first-order lag ``ω_r/(s + ω_r)`` it is designed for (``ω_r = 2π·control.rate.bandwidth_hz``;
    the adaptive law's inverse model assumes the same), the position loop is
    ``s² + ω_r·s + kP·ω_r``, damping ``ζ = ½·√(ω_r/kP)``. ``kP <= ω_r/2`` keeps
    ``ζ >= 1/√2`` (no resonant peak); at ``kP = ω_r`` ζ is 0.5 (16 % overshoot of every
    move) and the loops no longer separate. geared-50kg: az ω_r = 94 rad/s, kP at most 47
    (configured 12); el ω_r = 126, at most 63.
  - **paper** (kP in V/rad drives the bridge directly): ``KP_PAPER_MAX = 1e4 V/rad``, a
    generous bound: at 24 V the output saturates beyond 2.4 mrad of error, so above it the
    law is a relay for all but sub-milliradian errors (the paper's gains are 1-100 V/rad).
  - **cascade kI**: the law is ``kP·(e + kI·Σe)``, a PI whose zero is at ``ω_z = kI/T``
    (T the loop period). Its crossover is about kP (the position loop is ``kP/s``): the zero
    must stay an octave below it, ``ω_z <= kP/2``, i.e. ``kI <= KI_CASCADE_FRACTION·kP·T``
    (phase margin about 63° less the rate loop's lag), checked on the kP and kI in effect
    after the change. geared-50kg (kP 12, T 1 ms): kI at most 0.006 (configured 2e-4). In
    the co-simulation kI 0.008 still settled a 0.3 rad step, 0.01 hunted ±0.15 rad, and
    0.3 or 1 made an axis wander 50-70 mrad holding still after ``enable``.
  - **paper kI** per sample at most 1 (the integral time at least one sample).
  - ``kD = TD`` at most 1 s (at a 1 ms period that already multiplies one encoder count by
    1000 in the derivative term).

  Every bound is also capped by the static range of its field.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import msgspec

from turretd.config.schema import AxisConfig, LimitsConfig
from turretd.control.build import CONTROLLERS
from turretd.control.trajectory import MOVE

from . import commands as C
from .guards import nearest_equivalent

TWO_PI = 2.0 * math.pi
CONTINUOUS_SPAN_RAD = 2.0 * TWO_PI   # |absolute angle| on an axis without both limits
RELATIVE_MAX_RAD = TWO_PI            # relative move (target from the reference) and step there
KP_CASCADE_FRACTION = 0.5            # cascade kP at most this x ω_r = 2π·control.rate.bandwidth_hz
KP_PAPER_MAX = 1e4                   # V/rad
KI_MAX = C.KI_MAX                    # per sample
KI_CASCADE_FRACTION = 0.5            # cascade kI at most this x kP·T: the PI zero an octave below kP
LIVE_CONTROLLERS = tuple(c for c in CONTROLLERS if c != "adaptive-literal")
KD_MAX_S = C.KD_MAX_S
DURATION_MAX_S = C.DURATION_MAX_S

RULES = [
    "Every number finite; the static ranges of the fields are in the command schema "
    "(`msgspec.json.schema(Command)`, the `Meta` in `turretd/daemon/commands.py`).",
    f"Requests: at most {C.MAX_PAYLOAD} bytes, nested at most {C.MAX_DEPTH} deep, UTF-8, a JSON object; anything else is "
    "refused with the reason (field `$`: the whole request).",
    "`move`: the target within `position_min_rad`/`position_max_rad`; on an axis without both limits "
    "(a continuous azimuth) |absolute angle| <= 4π, and a relative move puts the target at most one "
    "turn (2π) from the reference; `rate_rad_s` in (0, rate limit]; `accel_rad_s2` in "
    "(0, `accel_max_rad_s2`]; an axis with position limits that is moving must come to rest "
    "inside them at that deceleration from its rate now.",
    "`rate`: |`rate_rad_s`| <= the rate limit; `accel_rad_s2` in (0, `accel_max_rad_s2`]; only on an "
    "axis without position limits.",
    "`step`: `amplitude_rad` non-zero, |amplitude| <= 1 rad, the target and a quarter of the "
    "step beyond it within the limits; `duration_s` in (0, 600]; `settling_band` in (0, 1).",
    "`gains`: `controller` one of " + ", ".join(f"`{c}`" for c in LIVE_CONTROLLERS) + " "
    "(`adaptive-literal`, the paper's law without guards, only offline); cascade "
    "0 < `kp` <= ω_r/2 with ω_r = 2π·`control.rate.bandwidth_hz` (damping of the position loop "
    "at least 1/√2) and 0 <= `ki` <= kP·T/2 (the PI zero an octave below the loop's crossover; "
    "T the loop period); paper 0 < `kp` <= 1e4 V/rad and 0 <= `ki` <= 1 per sample; "
    "0 <= `kd` <= 1 s.",
    "A refusal is `{\"ok\": false, \"reason\": …, \"field\": <path>}`: nothing is clipped.",
]


STEP_MAX_RAD = 1.0   # a step is a test of the loop (the CLI's default amplitude is 1 rad)


class GeneratorView(NamedTuple):
    """What :func:`check` reads of a reference generator (a stand-in for one about to be rebased)."""

    position: float
    target: float
    mode: str
    rate: float = 0.0


def _bounded(lim: LimitsConfig) -> bool:
    """True if the axis has both position limits (then they, not the spans, bound targets)."""
    return not lim.continuous and lim.position_min_rad is not None and lim.position_max_rad is not None


def in_limits(name: str, lim: LimitsConfig, target: float) -> str | None:
    """Why ``target`` is outside the axis's position limits, or None."""
    if not math.isfinite(target):
        return f"target {target} rad is not finite"
    if lim.position_min_rad is not None and target < lim.position_min_rad:
        return f"{target:.6g} rad is below the {name} limit {lim.position_min_rad:g} rad"
    if lim.position_max_rad is not None and target > lim.position_max_rad:
        return f"{target:.6g} rad is above the {name} limit {lim.position_max_rad:g} rad"
    return None


def move_target(cmd, lim: LimitsConfig, gen) -> float:
    """Where a move goes: relative to the current target (while moving) or the reference; an
    absolute angle on a continuous axis the short way from the reference."""
    if cmd.relative:
        return cmd.position_rad + (gen.target if gen.mode == MOVE else gen.position)
    if lim.continuous:
        return nearest_equivalent(gen.position, cmd.position_rad)
    return cmd.position_rad


def kp_max(axis: AxisConfig, structure: str | None = None, rate_bandwidth_hz: float | None = None) -> float:
    """The largest kP the axis takes (see the module's docstring); ``rate_bandwidth_hz``: with
    the rate loop redesigned for this bandwidth (default: the configured one)."""
    if (structure or axis.control.structure) == "cascade":
        bw = axis.control.rate.bandwidth_hz if rate_bandwidth_hz is None else rate_bandwidth_hz
        return min(C.KP_MAX, KP_CASCADE_FRACTION * TWO_PI * bw)
    return min(C.KP_MAX, KP_PAPER_MAX)


@lru_cache(maxsize=None)
def _ranges(cls) -> tuple:
    """(field, gt, ge, lt, le, optional) of every float field of a command struct."""
    mi = msgspec.inspect

    def bare(t):  # a description in the Meta wraps the type in Metadata
        return t.type if isinstance(t, mi.Metadata) else t

    out = []
    for f in mi.type_info(cls).fields:
        t, optional = bare(f.type), False
        if isinstance(t, mi.UnionType):
            optional = any(isinstance(u, mi.NoneType) for u in t.types)
            floats = [bare(u) for u in t.types if isinstance(bare(u), mi.FloatType)]
            t = floats[0] if floats else None
        if isinstance(t, msgspec.inspect.FloatType):
            out.append((f.name, t.gt, t.ge, t.lt, t.le, optional))
    return tuple(out)


def static(cmd) -> dict | None:
    """Every float field of ``cmd`` a finite number within the range declared on its struct."""
    for name, gt, ge, lt, le, optional in _ranges(type(cmd)):
        v = getattr(cmd, name)
        if v is None and optional:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return C.refuse(f"{name} must be a number, got {type(v).__name__}", name)
        if not math.isfinite(v):
            return C.refuse(f"{name} must be finite, got {v}", name)
        for bound, ok, op in ((gt, lambda b: v > b, ">"), (ge, lambda b: v >= b, ">="),
                              (lt, lambda b: v < b, "<"), (le, lambda b: v <= b, "<=")):
            if bound is not None and not ok(bound):
                return C.refuse(f"{name} {v:g} must be {op} {bound:g}", name)
    return None


def _accel(cmd, lim: LimitsConfig) -> dict | None:
    a = cmd.accel_rad_s2
    if a is not None and not 0 < a <= lim.accel_max_rad_s2:
        return C.refuse(f"acceleration {a:g} rad/s² outside (0, {lim.accel_max_rad_s2:g}]", "accel_rad_s2")
    return None


def _can_stop(cmd, lim: LimitsConfig, gen, name: str) -> dict | None:
    """A move or jog that takes over a moving axis starts from its rate: at the commanded
    deceleration (the axis's limit if none) it must come to rest inside the position limits,
    whatever it is asked to do next."""
    v = getattr(gen, "rate", 0.0) or 0.0
    if v == 0.0 or not (lim.position_min_rad is not None or lim.position_max_rad is not None):
        return None
    a = cmd.accel_rad_s2 or lim.accel_max_rad_s2
    rest = gen.position + v * abs(v) / (2.0 * a)
    if in_limits(name, lim, rest):
        return C.refuse(f"at {a:g} rad/s² from {v:.3g} rad/s the {name} axis would come to rest at {rest:.4g} rad, "
                        f"beyond its limits: use a larger acceleration (at most {lim.accel_max_rad_s2:g})",
                        "accel_rad_s2")
    return None


def ki_max(axis: AxisConfig, kp: float, period_s: float | None, structure: str | None = None) -> float:
    """The largest kI the axis takes with ``kp`` at loop period ``period_s`` (see above)."""
    if (structure or axis.control.structure) == "cascade" and period_s:
        return min(KI_MAX, KI_CASCADE_FRACTION * kp * period_s)
    return KI_MAX


def _move(cmd, axis: AxisConfig, lim, rate_limit: float, gen, structure, name: str, period_s, choice):
    bounded = _bounded(lim)
    if not bounded and not cmd.relative and abs(cmd.position_rad) > CONTINUOUS_SPAN_RAD:
        return C.refuse(f"{cmd.position_rad:g} rad is beyond ±{CONTINUOUS_SPAN_RAD:.6g} rad (±4π), the span "
                        f"of absolute angles on {name}", "position_rad")
    target = move_target(cmd, lim, gen)
    if not bounded and cmd.relative and abs(target - gen.position) > RELATIVE_MAX_RAD:
        return C.refuse(f"a relative move to {target:.6g} rad is {abs(target - gen.position):.6g} rad from "
                        f"the {name} reference; at most {RELATIVE_MAX_RAD:.6g} rad (one turn)", "position_rad")
    refusal = in_limits(name, lim, target)
    if refusal:
        return C.refuse(refusal, "position_rad")
    if cmd.rate_rad_s is not None and not 0 < cmd.rate_rad_s <= rate_limit:
        return C.refuse(f"rate {cmd.rate_rad_s:g} rad/s outside (0, {rate_limit:g}]", "rate_rad_s")
    return _accel(cmd, lim) or _can_stop(cmd, lim, gen, name)


def _rate(cmd, axis: AxisConfig, lim, rate_limit: float, gen, structure, name: str, period_s, choice):
    if abs(cmd.rate_rad_s) > rate_limit:
        return C.refuse(f"rate {cmd.rate_rad_s:g} rad/s beyond the {name} limit {rate_limit:g} rad/s",
                        "rate_rad_s")
    if lim.position_min_rad is not None or lim.position_max_rad is not None:
        return C.refuse(f"{name} has position limits: jog it with moves, not at a rate", "axis")
    return _accel(cmd, lim) or _can_stop(cmd, lim, gen, name)


def _step(cmd, axis: AxisConfig, lim, rate_limit: float, gen, structure, name: str, period_s, choice):
    amp = cmd.amplitude_rad
    if amp == 0:
        return C.refuse("a step needs a non-zero amplitude", "amplitude_rad")
    if abs(amp) > STEP_MAX_RAD:
        return C.refuse(f"step of {amp:g} rad on {name}: at most {STEP_MAX_RAD:g} rad (a step is a test of "
                        f"the loop; move the axis with a move)", "amplitude_rad")
    # A raw step overshoots: its target and a quarter of the step beyond it (the
    # following-error allowance of a step) must be within the limits.
    for probe in (gen.position + amp, gen.position + 1.25 * amp):
        refusal = in_limits(name, lim, probe)
        if refusal:
            return C.refuse(refusal + (" (a step's target + 25 % for its overshoot)" if probe != gen.position + amp
                                       else ""), "amplitude_rad")
    if not 0 < cmd.duration_s <= DURATION_MAX_S:
        return C.refuse(f"duration {cmd.duration_s:g} s outside (0, {DURATION_MAX_S:g}]", "duration_s")
    if not 0 < cmd.settling_band < 1:
        return C.refuse(f"settling band {cmd.settling_band:g} outside (0, 1)", "settling_band")
    return None


def _gains(cmd, axis: AxisConfig, lim, rate_limit: float, gen, structure, name: str, period_s, choice):
    if cmd.controller is not None and cmd.controller not in LIVE_CONTROLLERS:
        if cmd.controller in CONTROLLERS:
            return C.refuse(f"controller {cmd.controller!r} (the paper's adaptive law without its guards) "
                            "is for offline studies only (turretd step --offline)", "controller")
        return C.refuse(f"controller must be one of {LIVE_CONTROLLERS}, got {cmd.controller!r}", "controller")
    cascade = (structure or axis.control.structure) == "cascade"
    rate_fields = [f for f in ("rate_bandwidth_hz", "rate_kp_a_per_rad_s", "rate_ki_a_per_rad", "notch_hz",
                               "notch_width_hz", "notch_depth_db")
                   if getattr(cmd, f) is not None]
    if rate_fields and not cascade:
        return C.refuse(f"{name} runs the {structure or axis.control.structure!r} structure: it has no rate loop "
                        f"to redesign", rate_fields[0])
    bw = cmd.rate_bandwidth_hz
    if (cmd.rate_kp_a_per_rad_s is not None or cmd.rate_ki_a_per_rad is not None) and bw is None:
        return C.refuse("rate loop gains come with the bandwidth they were designed for (rate_bandwidth_hz: "
                        "it bounds the position kP)", "rate_bandwidth_hz")
    width = cmd.notch_width_hz
    f0 = cmd.notch_hz if cmd.notch_hz is not None else axis.control.rate.notch_hz
    if width is not None and f0 is not None and width >= 2 * f0:
        return C.refuse(f"notch width {width:g} Hz: below twice its frequency {f0:g} Hz", "notch_width_hz")
    if bw is not None and period_s and bw > RATE_BANDWIDTH_FRACTION / period_s:
        return C.refuse(f"rate loop bandwidth {bw:g} Hz above {RATE_BANDWIDTH_FRACTION / period_s:g} Hz "
                        f"({RATE_BANDWIDTH_FRACTION:g} of the loop rate)", "rate_bandwidth_hz")
    if cmd.notch_hz is not None and period_s and cmd.notch_hz >= NOTCH_FRACTION / period_s:
        return C.refuse(f"notch at {cmd.notch_hz:g} Hz: below {NOTCH_FRACTION / period_s:g} Hz "
                        f"({NOTCH_FRACTION:g} of the loop rate) only", "notch_hz")
    if (cmd.notch_width_hz is not None or cmd.notch_depth_db is not None) and cmd.notch_hz is None \
            and axis.control.rate.notch_hz is None:
        return C.refuse("a notch's width or depth needs its frequency (notch_hz)",
                        "notch_width_hz" if cmd.notch_width_hz is not None else "notch_depth_db")
    if cmd.kp is not None:
        top = kp_max(axis, structure, bw)
        if not 0 < cmd.kp <= top:
            why = ("half the rate loop's bandwidth 2π·" f"{bw or axis.control.rate.bandwidth_hz:g} Hz"
                   if (structure or axis.control.structure) == "cascade" else "the paper structure's bound")
            return C.refuse(f"kp {cmd.kp:g} outside (0, {top:.6g}] ({why})", "kp")
    if cmd.ki is not None and not 0 <= cmd.ki <= KI_MAX:
        return C.refuse(f"ki {cmd.ki:g} outside [0, {KI_MAX:g}] (per sample)", "ki")
    if cascade and period_s:
        base = axis.control.cascade
        kp = cmd.kp if cmd.kp is not None else getattr(choice, "kp", None) or base.kp
        ki = cmd.ki if cmd.ki is not None else (base.ki if getattr(choice, "ki", None) is None else choice.ki)
        if bw is not None and kp > kp_max(axis, structure, bw):
            return C.refuse(f"kp {kp:g} above {kp_max(axis, structure, bw):.6g}, half the new rate loop's "
                            f"bandwidth 2π·{bw:g} Hz: give a kp too", "kp" if cmd.kp is not None else "rate_bandwidth_hz")
        top = ki_max(axis, kp, period_s, structure)
        if ki > top:
            return C.refuse(f"ki {ki:g} with kp {kp:g} above {top:.6g} = kP·T/2 (T {period_s:g} s): the PI zero "
                            "must stay an octave below the position loop's crossover",
                            "ki" if cmd.ki is not None else "kp")
    if cmd.kd is not None and not 0 <= cmd.kd <= KD_MAX_S:
        return C.refuse(f"kd {cmd.kd:g} outside [0, {KD_MAX_S:g}] s", "kd")
    return None


RATE_BANDWIDTH_FRACTION = 0.1  # a commanded rate loop bandwidth: at most this of the loop rate
NOTCH_FRACTION = 0.45          # a commanded notch: below this of the loop rate (the Nyquist frequency's 0.9)
EXCITE_RATE_FRACTION = 0.8    # the excitation's rate amplitudes together: at most this of the rate limit
EXCITE_CURRENT_FRACTION = 0.5  # the resonance search's current: at most this of the driver's limit


def _excite(cmd, axis: AxisConfig, lim, rate_limit: float, gen, structure, name: str, period_s, choice):
    if (structure or axis.control.structure) != "cascade":
        return C.refuse(f"{name} runs the {structure or axis.control.structure!r} structure: an excitation "
                        f"runs under the cascade's rate loop", "axis")
    if cmd.kind == "identify":
        top = EXCITE_RATE_FRACTION * rate_limit
        total = cmd.sweep_rate_rad_s + cmd.multisine_rate_rad_s
        if total > top:
            return C.refuse(f"sweep {cmd.sweep_rate_rad_s:g} + multisine {cmd.multisine_rate_rad_s:g} rad/s = "
                            f"{total:g} rad/s; at most {top:.4g} rad/s ({EXCITE_RATE_FRACTION:g} of {name}'s rate "
                            f"limit {rate_limit:g})", "sweep_rate_rad_s")
    else:
        top = EXCITE_CURRENT_FRACTION * axis.driver.current_limit_a
        if cmd.current_a > top:
            return C.refuse(f"current {cmd.current_a:g} A beyond {top:.4g} A ({EXCITE_CURRENT_FRACTION:g} of "
                            f"{name}'s driver limit {axis.driver.current_limit_a:g} A)", "current_a")
    return None


BY_VERB = {"move": _move, "rate": _rate, "step": _step, "gains": _gains, "excite": _excite}


def check(cmd, axis: AxisConfig, rate_limit: float, gen, structure: str | None = None,
          name: str = "axis", period_s: float | None = None, choice=None) -> dict | None:
    """None if ``cmd`` may be applied to the axis, else its refusal (with the field).

    ``axis``: the axis's configuration; ``rate_limit``: its commanded-rate limit [rad/s];
    ``gen``: its reference generator's state (``position``, ``target``, ``mode``: read only);
    ``structure``: the controller structure running now (default: the configured one);
    ``name``: the axis's name, for the reasons; ``period_s``: the loop period (gains: the
    cascade kI bound, skipped if None); ``choice``: the gains in effect now
    (:class:`~turretd.control.build.ControllerChoice`; None: the configured ones)."""
    refusal = static(cmd)
    if refusal is not None:
        return refusal
    by_verb = BY_VERB.get(type(cmd).__struct_config__.tag)
    if by_verb is None:
        return None
    return by_verb(cmd, axis, axis.limits, rate_limit, gen, structure, name, period_s, choice)
