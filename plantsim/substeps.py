"""The integration steps of one axis over one control period: the simulator's hot loop.

One plain-Python function. Where numba is installed it is compiled (``njit``, cached on
disk) and runs the 10 kHz physics of a 60 s test in milliseconds; without numba, or with
``TURRETD_NO_JIT=1``, the same source runs as Python (about 1 µs a step). Tests check
that the two agree.

``fc`` is the Coulomb (or brake) torque at the motor shaft; ``params`` = (Ad00, Ad01,
Ad10, Ad11, Ad20, Ad21, Bu0, Bt0, Bu1, Bt1, Bu2, Bt2, stuck_decay, stuck_gain,
voltage_limit, Kt, current_kp, current_ki·dt, current_limit); see
:class:`plantsim.axis.AxisPlant` for the model.
"""

from __future__ import annotations

import os


def _substeps(i, w, th, v, xi, current_mode, command, n_steps, tau0, fc, params):
    (a00, a01, a10, a11, a20, a21, bu0, bt0, bu1, bt1, bu2, bt2,
     es, eb, vmax, kt, kp, kidt, ilim) = params
    iref = 0.0
    if current_mode:
        iref = ilim if command > ilim else (-ilim if command < -ilim else command)
    else:
        v = vmax if command > vmax else (-vmax if command < -vmax else command)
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
        tau = tau0
        if fc > 0.0:
            if w > 0.0:
                tau = tau0 + fc
            elif w < 0.0:
                tau = tau0 - fc
            else:
                drive = kt * i - tau0
                if -fc <= drive <= fc:
                    i = es * i + eb * v  # held by stiction: the rotor stays, the current moves
                    continue
                tau = tau0 + (fc if drive > 0.0 else -fc)
        w_old = w
        i, w, th = (a00 * i + a01 * w + bu0 * v + bt0 * tau,
                    a10 * i + a11 * w + bu1 * v + bt1 * tau,
                    th + a20 * i + a21 * w + bu2 * v + bt2 * tau)
        if fc > 0.0 and w * w_old < 0.0:
            w = 0.0  # friction stops the axis; it does not drive it backwards
    return i, w, th, v, xi


python_substeps = _substeps
JIT = False
if os.environ.get("TURRETD_NO_JIT", "") in ("", "0"):
    try:
        from numba import njit
    except ImportError:  # pragma: no cover - numba is a dependency, but optional at run time
        pass
    else:
        _substeps = njit(cache=True, nogil=True)(_substeps)
        JIT = True

substeps = _substeps
