"""The LOS loop: hold or steer the line of sight in inertial space (modes ``stabilise``,
``point`` once there, ``track``), around the axes' own rate loops.

Each cycle, with ``û`` the estimated LOS (:mod:`turretd.control.los_estimate`) and ``R``
the elevation frame's orientation (INS attitude carried to now + encoder angles):

1. the LOS error to the command ``v*``: the small rotation of ``û`` onto ``v*`` about the
   elevation frame's y (elevation) and z (cross-elevation) axes;
2. the position laws (the axes' own, e.g. Kalman+PI) turn each error into an inertial LOS
   rate, plus the command's own rate ``ω*`` (tracking: the target's, from the estimator);
3. rates to gimbal gyros: the elevation gyro's reference is ``ω_y`` (+ its bias estimate);
   the azimuth gyro's is ``(ω_z − sin e·ω_a,x)/cos e`` (+ bias): the azimuth moves the LOS by
   ``cos e`` of its rate (cross-elevation), so near the zenith it cannot (the modes refuse a
   zone there; here ``cos e`` is floored at ``sin(zenith_margin)``);
4. the axes' rate PI loops on their gyros (with ``rate_blend_rad_s``: on the gyros above it
   and, below it, on the geometric inertial rate of each gimbal frame, the deck filter's deck
   rate about the axis plus the encoder's joint rate, so that the gyros' white noise below it
   does not move the LOS: the MEMS preset's), plus a feed-forward current: the friction of the
   joint's expected rate *relative to the deck* (inertial reference minus the deck's rate
   about that axis from the INS: the deck turning under a still LOS drags the joint through
   its friction) and, for elevation, the unbalance ``τu·cos e``, from the configured
   mechanics (``ff``: :class:`FrictionFeedForward`; None: none);
5. with a command's angular acceleration (``command(v, rate, accel)``: tracking), the
   inertia's current ``J·ω̇/(N·Kt)`` of each axis (:class:`InertiaFeedForward`), ``ω̇`` the
   gyro's derivative along the commanded motion
   (:func:`~turretd.control.frames.los_axis_accelerations`, with the command's rate and
   acceleration and the deck's rates from the INS; the deck's angular acceleration is left
   to the rate loops' feedback, as in stabilise: the INS gives it only as a low-passed
   difference of its rates). Without ``accel`` (or without the inertias) there is none.

Pure: the caller gives time, readings and INS samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .axis import PositionLaw
from .deck_attitude import DeckAttitude
from .frames import Vec, apply_t, los_axis_accelerations
from .los_estimate import LosEstimator, elevation_frame, small_angles


BLEND_GAP_S = 0.02   # the rate blend starts afresh after a longer gap between observations


@dataclass(frozen=True)
class LosAxis:
    """One gimbal axis as the LOS loop drives it: its LOS position law (own gains) and the
    axis's rate loop (shared with the joint mode, so its integrator carries over)."""

    law: PositionLaw
    rate_loop: object   # RatePI: update(error, dt) -> current, output_limit


@dataclass(frozen=True)
class FrictionFeedForward:
    """Load-side friction and unbalance of one joint, as currents of its motor."""

    coulomb_n_m: float
    viscous_n_m_s_rad: float
    unbalance_n_m: float
    newton_metre_per_amp: float      # at the load: N·Kt
    smoothing_rad_s: float = 3e-4    # Coulomb as c·tanh(v/ε): sharp (at 0.01 rad/s the LOS error at
                                     # friction reversals was 3x larger), not a step

    def current(self, relative_rate: float, angle: float) -> float:
        tau = (self.coulomb_n_m * math.tanh(relative_rate / self.smoothing_rad_s)
               + self.viscous_n_m_s_rad * relative_rate + self.unbalance_n_m * math.cos(angle))
        return tau / self.newton_metre_per_amp


@dataclass(frozen=True)
class InertiaFeedForward:
    """One axis's inertia as its motor's current per angular acceleration of the load."""

    inertia_kg_m2: float             # at the load: N²·J_motor + J_load
    newton_metre_per_amp: float      # at the load: N·Kt

    def current(self, accel_rad_s2: float) -> float:
        return self.inertia_kg_m2 * accel_rad_s2 / self.newton_metre_per_amp


class LosLoop:
    __slots__ = ("az", "el", "estimator", "deck", "slow_every_cycle", "ff_az", "ff_el", "inertia_az", "inertia_el",
                 "rate_max_az", "rate_max_el", "cos_floor", "error", "rates", "references", "target",
                 "target_rate", "target_accel", "accelerations", "frame", "blend_rad_s", "blend", "_blend_prev")

    def __init__(self, az: LosAxis, el: LosAxis, estimator: LosEstimator,
                 deck: DeckAttitude, rate_max: tuple[float, float], zenith_margin_rad: float,
                 ff: tuple[FrictionFeedForward | None, FrictionFeedForward | None] = (None, None),
                 inertia: tuple[InertiaFeedForward | None, InertiaFeedForward | None] = (None, None),
                 slow_every_cycle: bool = False, rate_blend_rad_s: float | None = None):
        """``slow_every_cycle`` (``los.slow_path = "deck_now"``): the estimate's slow part runs
        every cycle, toward the geometric LOS of the deck filter's attitude carried to now and
        the encoders now, instead of at each INS sample toward that sample's own attitude —
        while the INS reports its rates: a sample without them (NMEA 0183 ``$PASHR``) is taken
        the ``ins`` way, at the estimator's sample crossover (``los.crossover_without_rates_rad_s``).
        ``rate_blend_rad_s`` (``los.rate_blend_rad_s``): the rate loops' feedback is the gyro
        plus the difference of the geometric rate and the gyro low-passed at this (None: the
        gyro alone)."""
        if rate_blend_rad_s is not None and not rate_blend_rad_s > 0:
            raise ValueError(f"rate_blend_rad_s must be > 0 or None, got {rate_blend_rad_s}")
        self.blend_rad_s = rate_blend_rad_s
        self.blend = [0.0, 0.0]          # (az, el): the geometric rate less the gyro, low-passed [rad/s]
        self._blend_prev = None          # (t, enc_az, enc_el) of the last observation
        if az.rate_loop is None or el.rate_loop is None:
            raise ValueError("the LOS loop runs on the axes' rate loops: both need the cascade structure")
        self.az, self.el = az, el
        self.estimator, self.deck = estimator, deck
        self.slow_every_cycle = slow_every_cycle
        self.ff_az, self.ff_el = ff
        self.inertia_az, self.inertia_el = inertia
        self.rate_max_az, self.rate_max_el = rate_max
        self.cos_floor = math.sin(zenith_margin_rad)
        self.error = (0.0, 0.0)        # (elevation, cross-elevation) LOS error to the command [rad]
        self.rates = (0.0, 0.0)        # the inertial LOS rates commanded (about y, about z) [rad/s]
        self.references = (0.0, 0.0)   # the gyros' references (az, el) [rad/s]
        self.target: Vec | None = None
        self.target_rate: Vec = (0.0, 0.0, 0.0)
        self.target_accel: Vec | None = None
        self.accelerations = (0.0, 0.0)   # the axes' fed-forward accelerations (az, el) [rad/s²]
        self.frame = None

    @property
    def ready(self) -> bool:
        """An estimate to steer: the INS has been heard (the modes refuse until then)."""
        return self.estimator.u is not None

    def command(self, v: Vec, rate: Vec = (0.0, 0.0, 0.0), reset: bool = True,
                accel: Vec | None = None) -> None:
        """Steer the LOS to the earth unit vector ``v``, which turns at ``rate`` (earth, rad/s)
        with the angular acceleration ``accel`` (earth, rad/s²; None: no inertia feed-forward).
        ``reset``: a new command (the position laws start afresh; the rate loops' integrators,
        which hold the friction and unbalance currents, go on: the transfer is bumpless)."""
        self.target, self.target_rate, self.target_accel = v, rate, accel
        if reset:
            self.az.law.reset()
            self.el.law.reset()

    def ins(self, captured_s: float, roll: float, pitch: float, yaw: float, t_now: float,
            az: float, el: float, rates: tuple[float, float, float] | None = None) -> None:
        """An INS sample (``rates``: its Euler rates, where it reports them): the deck's
        attitude filter and the LOS estimate's slow correction."""
        self.deck.update(captured_s, roll, pitch, yaw, rates)
        if self.estimator.u is not None and not (self.slow_every_cycle and rates is not None):
            self.estimator.correct(captured_s, roll, pitch, yaw,
                                   elevation_frame(*self.deck.at(t_now), az, el))

    def observe(self, t: float, enc_az: float, enc_el: float, gyro_az: float, gyro_el: float,
                dt: float):
        """The estimate's fast part (every cycle, in every mode, so that a mode starts from a
        settled estimate). Returns the elevation frame now and the deck's rates; None before
        the INS has been heard (no attitude yet)."""
        est = self.estimator
        if est.u is None and not self.deck.ready:
            return None
        att = self.deck.at(t)
        r = elevation_frame(*att, enc_az, enc_el)
        p, q, rr = self.deck.body_rates(t)
        ca, sa = math.cos(enc_az), math.sin(enc_az)
        if est.u is None:   # from the INS's attitude: before it, there is no LOS to start from
            est.start(t, (r[0][0], r[1][0], r[2][0]), enc_az, enc_el)
        else:
            # the slow part every cycle while the deck filter has the INS's rates and a fresh
            # capture (a stale INS: the gyros alone, as the ins path between samples)
            est.propagate(t, r, gyro_el, gyro_az, ca * p + sa * q, enc_az, enc_el, dt,
                          self.slow_every_cycle and self.deck.with_rates and self.deck.fresh(t))
        self.frame = r
        if self.blend_rad_s is not None:
            self._blend_step(t, enc_az, enc_el, gyro_az, gyro_el, dt, (ca, sa), (p, q, rr))
        return r, (p, q, rr)

    def _blend_step(self, t, enc_az, enc_el, gyro_az, gyro_el, dt, cs, deck_rates) -> None:
        """The low-passed difference of each gimbal frame's geometric inertial rate (the deck's
        rate about its axis, from the deck filter, plus its joint's rate, the encoder's
        difference) and its gyro. A gap in the observations (over BLEND_GAP_S), a deck filter
        without the INS's rates or without a fresh capture start it afresh from the gyro alone
        (less its bias estimate)."""
        prev = self._blend_prev
        self._blend_prev = (t, enc_az, enc_el)
        span = t - prev[0] if prev is not None else 0.0
        if not (0.0 < span <= BLEND_GAP_S and self.deck.with_rates and self.deck.fresh(t)):
            est, b = self.estimator, self.blend
            b[0], b[1] = -est.bias_az, -est.bias_el
            return
        ca, sa = cs
        p, q, rr = deck_rates
        geo_az = rr + math.remainder(enc_az - prev[1], 2.0 * math.pi) / span
        geo_el = (-sa * p + ca * q) + (enc_el - prev[2]) / span
        g = 1.0 - math.exp(-self.blend_rad_s * span)
        b = self.blend
        b[0] += g * ((geo_az - gyro_az) - b[0])
        b[1] += g * ((geo_el - gyro_el) - b[1])

    def rate_feedback(self, gyro_az: float, gyro_el: float) -> tuple[float, float]:
        """The rates (az, el) the rate loops close on, as gyro readings (their bias estimate
        in): the gyros, or with the blend the gyros plus the blend's low-passed difference."""
        if self.blend_rad_s is None:
            return gyro_az, gyro_el
        est = self.estimator
        return (gyro_az + self.blend[0] + est.bias_az, gyro_el + self.blend[1] + est.bias_el)

    def update(self, t: float, enc_az: float, enc_el: float, gyro_az: float, gyro_el: float,
               dt: float, observed=None) -> tuple[float, float]:
        """One cycle toward the command: the currents (az, el) [A]."""
        r, (p, q, rr) = observed if observed is not None else self.observe(t, enc_az, enc_el, gyro_az, gyro_el, dt)
        est = self.estimator
        gyro_az, gyro_el = self.rate_feedback(gyro_az, gyro_el)
        ty, tz = small_angles(r, self.target)
        uy, uz = small_angles(r, est.u)
        ey, ez = ty - uy, tz - uz
        self.error = (ey, ez)
        w = apply_t(r, self.target_rate)       # the command's rate in the elevation frame
        wy = w[1] + self.el.law.update(ey, gyro_el, dt)
        wz = w[2] + self.az.law.update(ez, gyro_az, dt)
        self.rates = (wy, wz)
        ca, sa = math.cos(enc_az), math.sin(enc_az)
        w_ax = ca * p + sa * q
        ce = max(math.cos(enc_el), self.cos_floor)
        ref_az = (wz - math.sin(enc_el) * w_ax) / ce
        ref_az = max(-self.rate_max_az, min(self.rate_max_az, ref_az))
        ref_el = max(-self.rate_max_el, min(self.rate_max_el, wy))
        self.references = (ref_az, ref_el)
        i_az = self.az.rate_loop.update(ref_az + est.bias_az - gyro_az, dt)
        i_el = self.el.rate_loop.update(ref_el + est.bias_el - gyro_el, dt)
        if self.ff_az is not None:
            i_az += self.ff_az.current(ref_az - rr, enc_az)
        if self.ff_el is not None:
            i_el += self.ff_el.current(ref_el - (-sa * p + ca * q), enc_el)
        if self.target_accel is not None and (self.inertia_az is not None or self.inertia_el is not None):
            acc_az, acc_el = los_axis_accelerations(r, self.target_rate, self.target_accel, (p, q, rr),
                                                    enc_az, enc_el, cos_floor=self.cos_floor)
            self.accelerations = (acc_az, acc_el)
            if self.inertia_az is not None:
                i_az += self.inertia_az.current(acc_az)
            if self.inertia_el is not None:
                i_el += self.inertia_el.current(acc_el)
        lim_az, lim_el = self.az.rate_loop.output_limit, self.el.rate_loop.output_limit
        return max(-lim_az, min(lim_az, i_az)), max(-lim_el, min(lim_el, i_el))
