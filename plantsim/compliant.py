"""The integration steps of a compliant axis (two masses) over one control period.

Motor side (motor coordinates): rotor and gear input, ``J_m·ω̇m = Kt·i − B_m·ωm − τs/N``;
load side (load coordinates): ``J_l·ω̇l = τs − b·ωl − τf − τ0``, with the shaft torque
``τs = k·d + c·(ωm/N − ωl)`` of the twist ``d``: the gear output's angle ``θm/N`` less the
load's ``θl``, less the backlash's dead zone (``±backlash/2``; no torque, damping included,
while the play is open). ``τ0``: unbalance and base torques at the load, held over the
period. The current follows ``L·di/dt = u − R·i − ke·ωm`` exactly over a step with ``ωm``
held (the electrical pole is faster than the step), the two masses by semi-implicit Euler
(each rate first, then its angle from the new rate). That is first order in the step, so
:class:`plantsim.axis.AxisPlant` cuts each physics step into microsteps until the fastest
mode turns at most 0.025 rad in one (``tests/test_compliant_plant.py``: gain within 3 % and
phase within 3° of the analytic two-mass response up to 300 Hz); the driver's current loop
runs at the microstep rate.

Friction on the load (Karnopp): sliding, ``(fc + fs·exp(−(ωl/ωs)²))·sign(ωl)`` (Coulomb
plus a Stribeck hump ``fs`` that decays over ``ωs``); at rest the load sticks while the
other torques stay within the breakaway ``fc + fs`` (plus the holding brake), and a step
that would reverse its rate stops it at zero.

``params`` = (R, L-decay, ke, Kt, J_m, B_m, N, k, c, backlash, J_l, b, fc, fs, ωs,
voltage_limit, current_kp, current_ki·dt, current_limit, dt), ``dt`` the microstep. Compiled with numba where
it is installed, as :mod:`plantsim.substeps`.
"""

from __future__ import annotations

import math
import os


def _compliant(i, wm, thm, wl, thl, v, xi, current_mode, command, n_steps, tau0, brake, params):
    (r, es, ke, kt, jm, bm, n, k, c, bl, jl, b, fc, fs, ws, vmax, kp, kidt, ilim, dt) = params
    iref = 0.0
    if current_mode:
        iref = ilim if command > ilim else (-ilim if command < -ilim else command)
    else:
        v = vmax if command > vmax else (-vmax if command < -vmax else command)
    half = 0.5 * bl
    for _ in range(n_steps):
        if current_mode:
            e = iref - i
            xn = xi + kidt * e
            v = kp * e + xn
            if v > vmax:
                v = vmax
                if e < 0.0:
                    xi = xn
            elif v < -vmax:
                v = -vmax
                if e > 0.0:
                    xi = xn
            else:
                xi = xn
        i = es * i + (1.0 - es) * (v - ke * wm) / r
        twist = thm / n - thl
        if half > 0.0:
            if twist > half:
                d = twist - half
            elif twist < -half:
                d = twist + half
            else:
                d = 0.0
            ts = k * d + c * (wm / n - wl) if d != 0.0 else 0.0
        else:
            ts = k * twist + c * (wm / n - wl)
        wm = wm + dt * (kt * i - bm * wm - ts / n) / jm
        thm = thm + dt * wm
        drive = ts - b * wl - tau0
        if wl == 0.0:
            hold = fc + fs + brake
            if -hold <= drive <= hold:
                continue   # stuck: the load stays, the motor side moves on the spring
            f = (fc + fs + brake) if drive > 0.0 else -(fc + fs + brake)
            wl = wl + dt * (drive - f) / jl
        else:
            mag = fc + brake + (fs * math.exp(-(wl / ws) ** 2) if fs > 0.0 else 0.0)
            f = mag if wl > 0.0 else -mag
            w_new = wl + dt * (drive - f) / jl
            wl = 0.0 if w_new * wl < 0.0 else w_new
        thl = thl + dt * wl
    return i, wm, thm, wl, thl, v, xi


python_compliant = _compliant
JIT = False
if os.environ.get("TURRETD_NO_JIT", "") in ("", "0"):
    try:
        from numba import njit
    except ImportError:  # pragma: no cover
        pass
    else:
        _compliant = njit(cache=True, nogil=True)(_compliant)
        JIT = True

compliant_substeps = _compliant
