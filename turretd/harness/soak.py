"""The soak test: a long real-time HIL run of a moving turret that must raise no fault.

Simulator and daemon run as separate processes (as :func:`turretd.harness.hil_demo.run_demo`),
with telemetry and recording on and the default watchdog levels, while both axes scan back
and forth. The result says whether any fault was latched and how close each watchdog came
to its level: the longest silence of each stream in cycles, the fullest the loop-overrun
budget got, the driver watchdog trips.
"""

from __future__ import annotations

import tempfile

from ..config.load import load_hil
from .hil_demo import run_demo


def scan_moves(axes: dict, duration_s: float, every_s: float = 4.0) -> list[dict]:
    """Moves alternating between two positions per axis, every ``every_s`` seconds."""
    ends = {}
    for name, axis in axes.items():
        lo = axis.limits.position_min_rad
        hi = axis.limits.position_max_rad
        a, b = (-0.5, 0.5) if lo is None or hi is None else (lo + 0.25 * (hi - lo), lo + 0.6 * (hi - lo))
        ends[name] = (a, b)
    moves, k, t = [], 0, 1.0
    while t < duration_s - every_s:
        for name, (a, b) in ends.items():
            moves.append({"t_s": round(t, 3), "axis": name, "position_rad": b if k % 2 == 0 else a})
        k += 1
        t += every_s
    return moves


def _toml_moves(moves: list[dict]) -> str:
    return "[" + ", ".join(f'{{t_s = {m["t_s"]}, axis = "{m["axis"]}", position_rad = {m["position_rad"]!r}}}'
                           for m in moves) + "]"


def run_soak(config: str, duration_s: float) -> dict:
    cfg = load_hil(config)
    moves = scan_moves(cfg.turret.axes, duration_s)
    env = {"TURRETD__PROFILE__DURATION_S": repr(float(duration_s)), "TURRETD__PROFILE__MOVES": _toml_moves(moves),
           "TURRETD__PROFILE__THEN": '"exit"'}
    with tempfile.TemporaryDirectory(prefix="turretd-soak-") as rec:
        result = run_demo(config, lockstep=False, timeout_s=duration_s + 120, record_dir=rec, env=env)
    axes = result["axes"]
    return {"duration_s": duration_s, "moves": len(moves), "faults": result["faults"],
            "false_faults": len(result["faults"]), "cycles": result["cycles"],
            "missed_cycles": result["loop"]["missed_cycles"],
            "max_overrun_level": result["loop"].get("max_overrun_level"),
            "overrun_budget": cfg.loop.overrun_max_cycles,
            "stale_after_cycles": round(cfg.loop.stale_after_s * cfg.loop.rate_hz),
            "feedback_stale_after_cycles": round(cfg.loop.feedback_stale_after_s * cfg.loop.rate_hz),
            "max_quiet_cycles": {n: a["max_quiet_cycles"] for n, a in axes.items()},
            "max_gyro_minus_encoder_rad_s": {n: a.get("max_gyro_minus_encoder_rad_s") for n, a in axes.items()},
            "gyro_minus_encoder_level_rad_s": cfg.loop.rate_mismatch_max_rad_s,
            "link_errors": {n: {k: v["crc_errors"] + v["length_errors"] + v["counter_gaps"]
                                for k, v in a["links"].items()} for n, a in axes.items()},
            "lateness_us": result["loop"]["lateness_us"], "simulator": result["simulator"]["stopped"]}
