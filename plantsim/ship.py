"""Ship motion from a sea state: roll, pitch and yaw of the deck under the turret.

The model, and where its numbers come from:

* Sea state → significant wave height Hs and modal period Tp: the open-ocean (North
  Atlantic) table of Lee & Bales, "Environmental data for design of marine vehicles"
  (1980), reproduced in NATO STANAG 4194 and in Fossen, *Handbook of Marine Craft
  Hydrodynamics and Motion Control* (Wiley 2011), Table 8.1 / §8.1. Fractional sea states
  interpolate linearly ("5-6" = 5.5).
* Wave spectrum: the two-parameter Bretschneider (modified Pierson-Moskowitz, ITTC)
  spectrum ``S(ω) = 5/16 · Hs² · ωp⁴/ω⁵ · exp(−5/4·(ωp/ω)⁴)``, ``ωp = 2π/Tp`` (Fossen §8.1).
  It is sampled at ``components`` frequencies between 0.4·ωp and 3·ωp with random phases
  (seeded) and amplitudes ``√(2·S(ω)·Δω)``.
* Encounter frequency for speed U and wave heading β (180° = head seas, Fossen §8.2):
  ``ωe = |ω − ω²·U·cos(β)/g|``.
* Ship response: each degree of freedom answers the wave slope ``k·a = ω²·a/g`` through a
  second-order response at its natural period (roll 12 s, ζ 0.1; pitch 7 s, ζ 0.3; yaw
  10 s, ζ 0.5) times a gain (roll 1.0, pitch 0.6, yaw 0.3) and a heading factor
  (roll |sin β|, pitch |cos β|, yaw |sin 2β|). These response numbers are our
  assumption for a ~60 m patrol vessel, not from a cited source; they give roll and pitch
  of a few degrees at sea state 5-6, the order reported for such ships.

Angles, rates and accelerations are exact derivatives of the same sums of sines.
"""

from __future__ import annotations

import math

import numpy as np

from turretd.config.schema import ShipConfig

G = 9.80665
KNOT_M_S = 0.514444

# Sea state code: (significant wave height [m], modal period [s]); Lee & Bales (1980).
SEA_STATES: dict[int, tuple[float, float]] = {
    0: (0.0, 7.5), 1: (0.05, 7.5), 2: (0.3, 7.5), 3: (0.88, 7.5), 4: (1.88, 8.8),
    5: (3.25, 9.7), 6: (5.0, 12.4), 7: (7.5, 15.0), 8: (11.5, 16.4), 9: (14.0, 20.0),
}

# (natural period [s], damping ratio, gain) per degree of freedom: our assumption.
RESPONSE = {"roll": (12.0, 0.1, 1.0), "pitch": (7.0, 0.3, 0.6), "yaw": (10.0, 0.5, 0.3)}
DOFS = ("roll", "pitch", "yaw")


def sea_state_parameters(sea_state: float) -> tuple[float, float]:
    """(Hs [m], Tp [s]) for a sea state code, interpolating fractions."""
    if not 0.0 <= sea_state <= 9.0:
        raise ValueError(f"sea state must be within 0..9, got {sea_state}")
    lo = int(math.floor(sea_state))
    hi = min(lo + 1, 9)
    f = sea_state - lo
    h0, t0 = SEA_STATES[lo]
    h1, t1 = SEA_STATES[hi]
    return h0 + f * (h1 - h0), t0 + f * (t1 - t0)


class ShipMotion:
    """Seeded roll/pitch/yaw of the deck. ``sample(t0, n, dt)`` returns arrays."""

    def __init__(self, cfg: ShipConfig, rng: np.random.Generator):
        self.config = cfg
        hs, tp = sea_state_parameters(cfg.sea_state)
        self.significant_height_m, self.modal_period_s = hs, tp
        wp = 2.0 * math.pi / tp
        k = cfg.components
        edges = np.linspace(0.4 * wp, 3.0 * wp, k + 1)
        dw = edges[1] - edges[0]
        w = 0.5 * (edges[:-1] + edges[1:]) + (rng.random(k) - 0.5) * dw  # jitter: no period
        s = 5.0 / 16.0 * hs**2 * wp**4 / w**5 * np.exp(-1.25 * (wp / w) ** 4)
        amp = np.sqrt(2.0 * s * dw)
        slope = w**2 / G * amp
        beta = math.radians(cfg.heading_deg)
        u = cfg.speed_kn * KNOT_M_S
        we = np.abs(w - w**2 * u * math.cos(beta) / G)
        heading = {"roll": abs(math.sin(beta)), "pitch": abs(math.cos(beta)),
                   "yaw": abs(math.sin(2.0 * beta))}
        self.encounter_rad_s = we
        self._amp = {}
        self._phase = {}
        for dof in DOFS:
            period, zeta, gain = RESPONSE[dof]
            r = we * period / (2.0 * math.pi)
            rao = 1.0 / np.sqrt((1.0 - r**2) ** 2 + (2.0 * zeta * r) ** 2)
            self._amp[dof] = gain * heading[dof] * slope * rao
            self._phase[dof] = rng.random(k) * 2.0 * math.pi

    def sample(self, t0: float, n: int, dt: float) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Angle [rad], rate [rad/s] and acceleration [rad/s²] per DOF at t0 + k·dt."""
        t = t0 + dt * np.arange(n)
        we = self.encounter_rad_s
        out = {}
        for dof in DOFS:
            arg = np.outer(t, we) + self._phase[dof]
            a = self._amp[dof]
            s, c = np.sin(arg), np.cos(arg)
            out[dof] = (s @ a, c @ (a * we), -(s @ (a * we**2)))
        return out

    def significant_amplitudes(self) -> dict[str, float]:
        """Significant single amplitude (2·RMS) of each angle [rad]."""
        return {dof: float(2.0 * math.sqrt(0.5 * float(np.sum(self._amp[dof] ** 2)))) for dof in DOFS}
