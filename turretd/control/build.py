"""Building an axis controller from its configuration.

Kept apart from the laws: this is where defaults derived from the plant (output limits,
rate-loop gains, the adaptive law's inverse model) are computed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from turretd.config.schema import AxisConfig, GainsConfig, KalmanConfig

from .adaptive import AdaptiveGuards, AdaptiveKalmanPI, RateLoopInverseModel, VoltageInverseModel
from .axis import AxisController
from .feedback_filter import FeedbackFilter
from .kalman import KalmanSettings
from .kalman_pi import KalmanPI
from .motor_model import MotorModel
from .pid import PID
from .rate_loop import RatePI

CONTROLLERS = ("pid", "kalman-pi", "adaptive", "adaptive-literal")


@dataclass(frozen=True)
class ControllerChoice:
    """What to build, overriding the axis's configuration where given."""

    structure: str | None = None
    controller: str | None = None
    kp: float | None = None
    ki: float | None = None
    kd: float | None = None
    limits: bool = True
    feedback_alpha: float | None = None


def _kalman(k: KalmanConfig) -> KalmanSettings:
    return KalmanSettings(process_psd=k.process_psd, measurement_std=k.measurement_std)


def rate_limit_rad_s(axis: AxisConfig) -> float:
    """Rate command limit: configured, or 90 % of the no-load speed at the voltage limit."""
    if axis.control.rate.rate_limit_rad_s is not None:
        return axis.control.rate.rate_limit_rad_s
    return 0.9 * axis.driver.voltage_limit_v / (axis.motor.back_emf_v_s_rad * axis.mechanics.gear_ratio)


def rate_loop_gains(axis: AxisConfig) -> tuple[float, float]:
    """(kp [A/(rad/s)], ki [A/rad]): configured, or designed for the configured bandwidth.

    Rigid-body design on the load side: ``kp = J_eff·ωr/(N·Kt)`` with
    ``J_eff = N²·J_motor + J_load``, and the PI zero at ``ωr/4``.
    """
    r = axis.control.rate
    model = MotorModel.from_config(axis.motor, axis.mechanics)
    n = model.gear_ratio
    wr = 2.0 * math.pi * r.bandwidth_hz
    kp = r.kp_a_per_rad_s if r.kp_a_per_rad_s is not None else (
        model.inertia_kg_m2 * n * n * wr / (n * model.torque_constant_n_m_a))
    ki = r.ki_a_per_rad if r.ki_a_per_rad is not None else kp * wr / 4.0
    return kp, ki


def rate_notch(axis: AxisConfig, period_s: float):
    """The rate loop's notch (``control.rate.notch_hz``), or None."""
    r = axis.control.rate
    if r.notch_hz is None:
        return None
    from .notch import Notch
    return Notch(r.notch_hz, r.notch_width_hz if r.notch_width_hz is not None else 0.5 * r.notch_hz,
                 r.notch_depth_db, period_s)


def build_axis_controller(axis: AxisConfig, period_s: float,
                          choice: ControllerChoice = ControllerChoice()) -> AxisController:
    """The controller of one axis, as configured and overridden by ``choice``."""
    c = axis.control
    structure = choice.structure or c.structure
    kind = choice.controller or c.controller
    if kind not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {kind!r}")
    gains: GainsConfig = c.paper if structure == "paper" else c.cascade
    kp = gains.kp if choice.kp is None else choice.kp
    ki = gains.ki if choice.ki is None else choice.ki
    kd = gains.kd if choice.kd is None else choice.kd
    if structure == "paper":
        limit = gains.output_limit or axis.driver.voltage_limit_v
    else:
        limit = gains.output_limit or rate_limit_rad_s(axis)
    if not choice.limits:
        limit = None
    kalman = _kalman(c.kalman)
    if kind == "pid":
        law = PID(kp, ki, kd, period_s, limit, gains.anti_windup)
    elif kind == "kalman-pi":
        law = KalmanPI(kp, ki, period_s, kalman, limit, gains.anti_windup)
    else:
        literal = kind == "adaptive-literal"
        model = MotorModel.from_config(axis.motor, axis.mechanics)
        if structure == "paper":
            inverse = VoltageInverseModel(model.back_emf_v_s_rad, model.tm_s, model.ts_s,
                                          model.gear_ratio, literal)
        else:
            inverse = RateLoopInverseModel(1.0 / (2.0 * math.pi * c.rate.bandwidth_hz), literal)
        a = c.adaptive
        guards = AdaptiveGuards(min_signal=a.min_signal_rad, freeze_band=a.freeze_band_rad,
                                kp_min=kp * a.kp_min_ratio, kp_max=kp * a.kp_max_ratio,
                                kp_rate_max=kp * a.kp_rate_max_ratio_per_s,
                                freeze_on_saturation=a.freeze_on_saturation)
        law = AdaptiveKalmanPI(kp, ki, period_s, kalman, _kalman(a.rate_kalman), inverse,
                               None if literal else guards, limit, gains.anti_windup, literal)
    alpha = c.feedback_alpha if choice.feedback_alpha is None else choice.feedback_alpha
    rate_loop = None
    if structure == "cascade":
        rkp, rki = rate_loop_gains(axis)
        rate_loop = RatePI(rkp, rki, axis.driver.current_limit_a if choice.limits else None,
                           rate_notch(axis, period_s))
    # The adaptive laws' inverse model predicts the whole rate command (kP = Gc/F): with the
    # reference's rate added outside the law, kP would climb to its clamp during every move
    # (a review's model of the az axis: 12 -> 51 over a 10° move). So no feed-forward there.
    feedforward = c.rate_feedforward and kind in ("pid", "kalman-pi")
    inertia = inertia_ff(axis) if c.accel_feedforward and kind in ("pid", "kalman-pi") else None
    friction = (friction_ff(axis, c.friction_smoothing_rad_s) if c.friction_feedforward
                and kind in ("pid", "kalman-pi") else None)
    adaptation = None
    if rate_loop is not None and c.inertia_adaptation.enabled and kind in ("pid", "kalman-pi"):
        adaptation = inertia_adaptation(axis, period_s, rate_loop)
        if inertia is not None:
            inertia = adaptation
    return AxisController(structure, law, FeedbackFilter(alpha), rate_loop, feedforward, limit, inertia, friction,
                          adaptation, c.inner_anti_windup and kind in ("pid", "kalman-pi"),
                          axis.limits.accel_max_rad_s2 if c.approach_limit and kind in ("pid", "kalman-pi")
                          and choice.limits else None, feedforward_delay_cycles(axis, period_s),
                          c.friction_rate == "command")


def deck_filter_bandwidths(turret) -> tuple[float, float]:
    """(the deck filter's tracker bandwidth, its pull toward the angles with the INS's rates)
    [Hz]: min(2, INS rate/20), and ``los.deck_rates_pull_hz`` where it is set."""
    from turretd.config.schema import InsConfig
    tracker = min(2.0, (turret.ins or InsConfig()).rate_hz / 20.0)
    pull = turret.los.deck_rates_pull_hz
    return tracker, tracker if pull is None else pull


def feedforward_delay_cycles(axis: AxisConfig, period_s: float) -> int:
    """``control.feedforward_delay_s`` in whole control periods, to the nearest (halves up: 1 ms
    at 500 Hz is 1, not 0)."""
    return int(math.floor(axis.control.feedforward_delay_s / period_s + 0.5))


def inertia_adaptation(axis: AxisConfig, period_s: float, rate_loop: RatePI):
    """The online inertia estimate of ``axis`` (``control.inertia_adaptation``), starting from
    its configured mechanics, scaling ``rate_loop``."""
    from .inertia_estimate import InertiaAdaptation, InertiaRLS
    a = axis.control.inertia_adaptation
    load = inertia_ff(axis)
    m = axis.mechanics
    est = InertiaRLS(load.inertia_kg_m2, m.viscous_friction_n_m_s_rad, m.coulomb_friction_n_m, m.unbalance_torque_n_m,
                     load.newton_metre_per_amp, period_s, a.filter_hz, a.forgetting, a.accel_min_rad_s2,
                     (a.ratio_min, a.ratio_max))
    return InertiaAdaptation(est, rate_loop, load.inertia_kg_m2)


def build_los_axis(axis: AxisConfig, los, period_s: float, rate_loop: RatePI):
    """The LOS loop's view of an axis: a Kalman+PI law with the LOS gains ``los.kp_rad_s_per_rad``
    and ``los.ki_per_sample`` (the axis's Kalman settings), output limited to the axis's rate, on
    ``rate_loop``."""
    from .los_loop import LosAxis
    c = axis.control
    law = KalmanPI(los.kp_rad_s_per_rad, los.ki_per_sample, period_s, _kalman(c.kalman),
                   rate_limit_rad_s(axis), c.cascade.anti_windup)
    return LosAxis(law, rate_loop)


def axis_rate_max_rad_s(axis: AxisConfig) -> float:
    """The axis's rate limit: ``limits.rate_max_rad_s``, else the rate-loop command limit."""
    return axis.limits.rate_max_rad_s or rate_limit_rad_s(axis)


def drive_accel_limit(axis: AxisConfig, voltage_headroom: float = 0.9, current_headroom: float = 0.9,
                      inertia_source=None):
    """``accel(rate_abs)``: the load's largest acceleration [rad/s²] when speeding up at that
    rate [rad/s], or None (``limits.drive_limited_accel`` off). The current the bridge can
    push against the back-EMF, ``(headroom·V_max − Ke·N·ω)/R`` within ``current_headroom``
    of the current limit, as torque, less friction and the unbalance's worst case, over the
    inertia (rigid-body, load side); the headrooms leave the current loop and the rate loop
    room to regulate. ``inertia_source``: an object whose ``inertia_kg_m2`` is read at each
    call (the online estimate, :class:`turretd.control.inertia_estimate.InertiaAdaptation`)
    instead of the configured inertia."""
    if not axis.limits.drive_limited_accel:
        return None
    model = MotorModel.from_config(axis.motor, axis.mechanics)
    n = model.gear_ratio
    load = inertia_ff(axis)
    inertia, nkt = load.inertia_kg_m2, load.newton_metre_per_amp
    v = voltage_headroom * axis.driver.voltage_limit_v
    r, ke = model.resistance_ohm, model.back_emf_v_s_rad * n
    i_max = current_headroom * axis.driver.current_limit_a
    m = axis.mechanics
    drag = m.coulomb_friction_n_m + abs(m.unbalance_torque_n_m)
    viscous = model.damping_n_m_s_rad * n * n

    def accel(rate_abs: float) -> float:
        i = min(i_max, (v - ke * rate_abs) / r)
        j = inertia if inertia_source is None else inertia_source.inertia_kg_m2
        return (nkt * i - drag - viscous * rate_abs) / j
    if (nkt * min(i_max, v / r) - drag) / inertia <= 0.05 * axis.limits.accel_max_rad_s2:
        # By this model the drive can hardly start the axis: a limit at that level would make
        # every move crawl (or never start), so the acceleration limit alone applies, and the
        # following-error guard judges what the axis really does.
        return None
    return accel


def reference_generator(axis: AxisConfig, position: float = 0.0, inertia_source=None):
    """The reference generator of ``axis``: its rate and acceleration limits, and what its
    drive can give at speed (:func:`drive_accel_limit`, with the inertia of
    ``inertia_source`` where given: a controller's online estimate)."""
    from .trajectory import ReferenceGenerator
    return ReferenceGenerator(position, axis_rate_max_rad_s(axis), axis.limits.accel_max_rad_s2,
                              drive_accel_limit(axis, inertia_source=inertia_source))


def friction_ff(axis: AxisConfig, smoothing_rad_s: float | None = None):
    """The configured mechanics of an axis as its friction/unbalance feed-forward currents
    (``smoothing_rad_s``: of its Coulomb term; None: the LOS loop's default)."""
    from .los_loop import FrictionFeedForward
    m = axis.mechanics
    extra = {} if smoothing_rad_s is None else {"smoothing_rad_s": smoothing_rad_s}
    return FrictionFeedForward(m.coulomb_friction_n_m, m.viscous_friction_n_m_s_rad, m.unbalance_torque_n_m,
                               m.gear_ratio * axis.motor.torque_constant_n_m_a, **extra)


def inertia_ff(axis: AxisConfig):
    """The axis's load-side inertia ``N²·J_motor + J_load`` (as :func:`rate_loop_gains` takes
    it) and its ``N·Kt``."""
    from .los_loop import InertiaFeedForward
    model = MotorModel.from_config(axis.motor, axis.mechanics)
    n = model.gear_ratio
    return InertiaFeedForward(model.inertia_kg_m2 * n * n, n * model.torque_constant_n_m_a)


def build_los_loop(turret, az: AxisConfig, el: AxisConfig, rate_loops: tuple, period_s: float,
                   feedforward: bool = True):
    """The LOS loop of ``turret`` on the axes' rate loops (the daemon's and the offline
    runners'): its estimator and deck filter from ``turret.los`` and ``turret.ins``;
    ``feedforward``: the friction/unbalance feed-forward (the inertia feed-forward is always
    there: it acts only on a command with an acceleration)."""
    from turretd.config.schema import InsConfig

    from .deck_attitude import DeckAttitude
    from .los_estimate import LosEstimator
    from .los_loop import LosLoop
    ins, los = turret.ins or InsConfig(), turret.los
    tracker_hz, pull_hz = deck_filter_bandwidths(turret)
    return LosLoop(build_los_axis(az, los, period_s, rate_loops[0]), build_los_axis(el, los, period_s, rate_loops[1]),
                   LosEstimator(los.crossover_rad_s, los.bias_gain_rad_s2,
                                sample_crossover_rad_s=los.crossover_without_rates_rad_s),
                   DeckAttitude(tracker_hz, ins.rate_hz, pull_hz, max_gap_s=ins.stale_after_s),
                   (axis_rate_max_rad_s(az), axis_rate_max_rad_s(el)), los.zenith_margin_rad,
                   (friction_ff(az), friction_ff(el)) if feedforward else (None, None),
                   (inertia_ff(az), inertia_ff(el)), los.slow_path == "deck_now", los.rate_blend_rad_s)
