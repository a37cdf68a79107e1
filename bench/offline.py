"""Offline simulation speed and control-law cost, with baselines.

* real-time factor of 60 s step tests (1 kHz control, 10 kHz physics), with the compiled
  physics and, as the baseline in the same run, with ``TURRETD_NO_JIT=1`` (pure Python);
* cost of one Kalman predictor step: our float implementation vs filterpy's KalmanFilter.

Prints a table, or one JSON object with ``--json``. Numbers vary 2-4x between runs on
these machines: read the ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

CASES = [
    ("paper-bare az, paper structure, Kalman+PI", "paper-bare", "paper", ("az",), None),
    ("geared-50kg az, cascade, Kalman+PI", "geared-50kg", "cascade", ("az",), None),
    ("geared-50kg az+el, cascade, Kalman+PI", "geared-50kg", "cascade", ("az", "el"), None),
    ("geared-50kg az+el, cascade, sea state 5.5", "geared-50kg", "cascade", ("az", "el"), 5.5),
]


def rtf_case(turret: str, structure: str, axes: tuple[str, ...], sea_state, duration: float,
             repeats: int) -> dict:
    from turretd.analysis.steptest import StepSpec, run_step
    from turretd.config import load_turret
    from turretd.config.overrides import with_overrides
    from turretd.control.build import ControllerChoice
    cfg = with_overrides(load_turret(turret), sea_state=sea_state)
    spec = StepSpec(0.05, duration, axes)
    choice = ControllerChoice(structure=structure)
    run_step(cfg, StepSpec(0.05, 0.1, axes), choice)  # warm-up (compiles the physics)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        run_step(cfg, spec, choice)
        times.append(time.perf_counter() - t)
    med = statistics.median(times)
    return {"wall_s": med, "rtf": duration / med}


def _child(args) -> None:
    case = CASES[args.child]
    print(json.dumps(rtf_case(case[1], case[2], case[3], case[4], args.duration, args.repeats)))


def kalman_cost(n: int) -> dict:
    import numpy as np
    from filterpy.kalman import KalmanFilter

    from turretd.control.kalman import ConstantVelocityKalman, KalmanSettings, measurement_noise, process_noise
    dt, q, sigma = 1e-3, 1e3, 1e-4
    ys = np.random.default_rng(0).standard_normal(n).tolist()
    fast = ConstantVelocityKalman(KalmanSettings(q, sigma))
    t = time.perf_counter()
    for y in ys:
        fast.update(y, dt)
    ours = (time.perf_counter() - t) / n
    kf = KalmanFilter(dim_x=2, dim_z=2)
    kf.F = np.array([[1, dt], [0, 1]])
    kf.H = np.eye(2)
    qq, rr = process_noise(q, dt), measurement_noise(sigma, dt)
    kf.Q = np.array([[qq[0], qq[1]], [qq[1], qq[2]]])
    kf.R = np.array([[rr[0], rr[1]], [rr[1], rr[2]]])
    prev = 0.0
    t = time.perf_counter()
    for y in ys:
        kf.predict()
        kf.update(np.array([y, (y - prev) / dt]))
        prev = y
    ref = (time.perf_counter() - t) / n
    return {"ours_us": ours * 1e6, "filterpy_us": ref * 1e6, "speedup": ref / ours}


def run(duration: float = 60.0, repeats: int = 3) -> dict:
    """Every offline case with the compiled physics and (baseline) pure Python, in child processes."""
    rows = []
    for idx, case in enumerate(CASES):
        row = {"case": case[0], "duration_s": duration}
        for label, env in (("compiled", {}), ("python", {"TURRETD_NO_JIT": "1"})):
            out = subprocess.run([sys.executable, "-m", "bench.offline", "--child", str(idx), "--duration",
                                  str(duration), "--repeats", str(repeats)],
                                 capture_output=True, text=True, env={**os.environ, **env}, check=True)
            row[label] = json.loads(out.stdout)
        rows.append(row)
    return {"offline": rows, "kalman_step": kalman_cost(20000)}


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--child", type=int, required=True)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=3)
    _child(ap.parse_args())
