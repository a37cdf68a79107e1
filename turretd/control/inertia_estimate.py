"""Online estimation of an axis's inertia and friction, and the rate loop scaled by it.

The axis's torque balance at the load, in the controller's own signals:

    N·Kt·i − b·ω = J·α + c·sign(ω) + τu·cos(θ)

``i`` the current the rate loop commanded for the period that just ended (the driver's
current loop follows it within a fraction of a period), ``ω`` the gyro's rate, ``θ`` the
encoder's angle. Every signal goes through the same second-order low-pass filter ``F``
(a state-variable filter whose second state is the derivative of its first), so ``α`` is
the filtered rate's derivative and no signal is differentiated raw; a linear filter
applied to both sides keeps the balance, so the parameters are those of the unfiltered
one. :class:`InertiaRLS` fits ``(J, c, τu)`` (``b`` configured) by recursive least squares with
exponential forgetting, updating only while the filtered acceleration is at least
``accel_min`` and the rate loop is not saturated: at rest and at constant rate the
inertia is not observable, and those samples would only let noise and friction drag it.
The estimate is held within ``[ratio_min, ratio_max]`` times the configured inertia; the
information matrix is kept at least the prior's (stabilised forgetting), so forgetting in
a direction the motion does not excite cannot wind the covariance up.

:class:`InertiaAdaptation` uses the estimate: the rate loop's PI gains scale with
``Ĵ/J_configured`` (they were designed as ``J·ωr/(N·Kt)``, so the loop keeps its
bandwidth when the payload changes) and the acceleration feed-forward uses ``Ĵ``. Pure:
no I/O, no clock; one :meth:`InertiaAdaptation.observe` per control period.
"""

from __future__ import annotations

import math

from .rate_loop import RatePI

_ZETA = 0.7071


def _inverse3(m: list[list[float]]) -> list[list[float]]:
    """The inverse of a 3×3 matrix (here symmetric positive definite) by cofactors."""
    (a, b, c), (d, e, f), (g, h, i) = m
    c00, c01, c02 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * c00 + b * c01 + c * c02
    inv = 1.0 / det
    return [[c00 * inv, (c * h - b * i) * inv, (b * f - c * e) * inv],
            [c01 * inv, (a * i - c * g) * inv, (c * d - a * f) * inv],
            [c02 * inv, (b * g - a * h) * inv, (a * e - b * d) * inv]]


class InertiaRLS:
    """Recursive least squares of ``(J, c, τu)`` from current, rate and angle; the viscous
    friction ``b`` is the configured one (at the rates of a move its torque is a few per cent
    of the inertia's, and fitted with them it only soaks up what the others leave)."""

    __slots__ = ("theta", "viscous", "_info", "_info0", "_x", "nkt", "dt", "_w2", "_2zw", "accel_min",
                 "forgetting", "j_bounds", "updates", "accel", "residual")

    def __init__(self, inertia_kg_m2: float, viscous: float, coulomb: float, unbalance: float,
                 newton_metre_per_amp: float, period_s: float, filter_hz: float = 10.0,
                 forgetting: float = 0.995, accel_min_rad_s2: float = 1.0,
                 ratio_bounds: tuple[float, float] = (0.5, 3.0)):
        if not inertia_kg_m2 > 0 or not newton_metre_per_amp > 0 or not period_s > 0:
            raise ValueError("inertia, N·Kt and the period must be > 0")
        if not 0 < forgetting <= 1:
            raise ValueError(f"forgetting factor must be in (0, 1], got {forgetting}")
        if not 0 < filter_hz < 0.25 / period_s:
            raise ValueError(f"filter frequency must be in (0, {0.25 / period_s:g}) Hz, got {filter_hz}")
        lo, hi = ratio_bounds
        if not 0 < lo <= 1 <= hi:
            raise ValueError(f"ratio bounds must satisfy 0 < min <= 1 <= max, got {ratio_bounds}")
        self.theta = [float(inertia_kg_m2), float(coulomb), float(unbalance)]
        self.viscous = float(viscous)
        # Prior spread: half the configured inertia; friction and unbalance a newton-metre or
        # their own size, whichever is larger.
        sd = (0.5 * inertia_kg_m2, max(abs(coulomb), 1.0), max(abs(unbalance), 1.0))
        self._info0 = [[(1.0 / sd[r] ** 2 if r == c else 0.0) for c in range(3)] for r in range(3)]
        self._info = [row[:] for row in self._info0]
        self.nkt, self.dt = float(newton_metre_per_amp), float(period_s)
        w = 2.0 * math.pi * filter_hz
        self._w2, self._2zw = w * w, 2.0 * _ZETA * w
        self.accel_min = float(accel_min_rad_s2)
        self.forgetting = float(forgetting)
        self.j_bounds = (lo * inertia_kg_m2, hi * inertia_kg_m2)
        self.updates = 0
        self.accel = 0.0
        self.residual = 0.0
        self._x = None   # filter states, set by the first sample

    @property
    def inertia_kg_m2(self) -> float:
        return self.theta[0]

    @property
    def coulomb_n_m(self) -> float:
        return self.theta[1]

    @property
    def unbalance_n_m(self) -> float:
        return self.theta[2]

    def restart(self) -> None:
        """Forget the filters' history (the estimate is kept): the next sample starts them
        again at rest on itself. For a controller that did not run the periods before (idle,
        a stop ramp, a LOS mode): a jump in the signals across that gap would read as an
        acceleration that never was."""
        self._x = None

    def _filter(self, signals: tuple[float, ...]) -> None:
        x = self._x
        if x is None:
            # Start the filters at rest on the first sample (no transient from zero).
            self._x = [[s, 0.0] for s in signals]
            return
        dt, w2, zw = self.dt, self._w2, self._2zw
        for st, s in zip(x, signals):
            st[1] += dt * (w2 * (s - st[0]) - zw * st[1])
            st[0] += dt * st[1]

    def update(self, current_a: float, rate_rad_s: float, angle_rad: float, saturated: bool = False) -> bool:
        """Take one period's sample; True if it updated the estimate."""
        sign = 1.0 if rate_rad_s > 0 else (-1.0 if rate_rad_s < 0 else 0.0)
        self._filter((current_a, rate_rad_s, sign, math.cos(angle_rad)))
        x = self._x
        alpha = x[1][1]
        self.accel = alpha
        if saturated or abs(alpha) < self.accel_min:
            return False
        phi = (alpha, x[2][0], x[3][0])
        y = self.nkt * x[0][0] - self.viscous * x[1][0]
        th, info, lam, info0 = self.theta, self._info, self.forgetting, self._info0
        # Information form with the floor (1 − λ)·R0: R ← λ·R + (1 − λ)·R0 + φφᵀ stays positive
        # definite and at least R0 in every direction, so the covariance R⁻¹ never exceeds the
        # prior's, however long a direction goes unexcited (no wind-up, no loss of symmetry).
        for r in range(3):
            row, row0, pr = info[r], info0[r], phi[r]
            for c in range(3):
                row[c] = lam * row[c] + (1.0 - lam) * row0[c] + pr * phi[c]
        p = _inverse3(info)
        err = y - (th[0] * phi[0] + th[1] * phi[1] + th[2] * phi[2])
        self.residual = err
        for r in range(3):
            pr = p[r]
            th[r] += (pr[0] * phi[0] + pr[1] * phi[1] + pr[2] * phi[2]) * err
        lo, hi = self.j_bounds
        th[0] = lo if th[0] < lo else (hi if th[0] > hi else th[0])
        self.updates += 1
        return True


class InertiaAdaptation:
    """The rate loop and the acceleration feed-forward, scaled by the estimated inertia.

    ``current(accel)`` is the feed-forward current (as
    :class:`turretd.control.los_loop.InertiaFeedForward`'s) with the estimate."""

    __slots__ = ("estimator", "rate_loop", "inertia0", "kp0", "ki0", "nkt", "ratio")

    def __init__(self, estimator: InertiaRLS, rate_loop: RatePI, configured_inertia_kg_m2: float):
        self.estimator = estimator
        self.rate_loop = rate_loop
        self.inertia0 = float(configured_inertia_kg_m2)
        self.kp0, self.ki0 = rate_loop.kp, rate_loop.ki
        self.nkt = estimator.nkt
        self.ratio = 1.0

    @property
    def inertia_kg_m2(self) -> float:
        return self.estimator.theta[0]

    def restart(self) -> None:
        self.estimator.restart()

    def observe(self, current_a: float, rate_rad_s: float, angle_rad: float) -> None:
        est = self.estimator
        if est.update(current_a, rate_rad_s, angle_rad, self.rate_loop.saturated):
            r = est.theta[0] / self.inertia0
            self.ratio = r
            rl = self.rate_loop
            rl.kp = self.kp0 * r
            rl.ki = self.ki0 * r

    def current(self, accel_rad_s2: float) -> float:
        return self.estimator.theta[0] * accel_rad_s2 / self.nkt
