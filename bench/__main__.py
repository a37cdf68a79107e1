"""``python -m bench`` (also ``turretd bench``): every benchmark, each beside its baseline.

* loop wake-up lateness of the daemon at 1 kHz and 2 kHz with the simulator running, beside
  cyclictest under the same load in the same invocation (bench/loop.py);
* compute time per cycle for both axes and its breakdown (read, control, encode, send; the
  decode of received frames happens on the reader thread and is timed apart);
* frames per second through the virtual, remote (python-can-remote) and serial transports;
* offline step-test speed, compiled vs pure-Python physics, and our Kalman step vs filterpy.

Numbers move 2-4x between runs on these machines: compare within one run.
"""

from __future__ import annotations

import argparse
import json
import sys


def run(loop_s: float = 30.0, rates=(1000.0, 2000.0), offline_s: float = 60.0, repeats: int = 3,
        offline: bool = True) -> dict:
    from . import loop as loop_bench
    from . import transports
    out: dict = {}
    out["loops"] = [loop_bench.loop_case(r, loop_s, telemetry_too=(k == 0)) for k, r in enumerate(rates)]
    first = out["loops"][0]
    out["loop"] = {k: first[k] for k in ("rate_hz", "lateness_us", "cyclictest_lateness_us",
                                         "p99_ratio_to_cyclictest", "missed_cycles", "cycles", "duration_s")}
    out["compute_us"] = first["compute_us"]
    out["telemetry"] = first.get("telemetry_on")
    out["stages_us"] = first["stages_us"]
    out["decode_us"] = transports.decode_cost_us()
    out["cycle_work_cold_vs_warm"] = transports.cold_vs_warm_us()
    out["transports_fps"] = {"virtual": transports.virtual(), "remote": transports.remote(),
                             "serial_pty": transports.serial_pty()}
    if offline:
        from . import offline as offline_bench
        out.update(offline_bench.run(offline_s, repeats))
    return out


def _f(x, d=1):
    return "—" if x is None else f"{x:.{d}f}"


def table(r: dict) -> str:
    lines = ["loop wake-up lateness [µs] with the simulator running, beside cyclictest (same load, same run)",
             f"{'rate':>7} {'':<10}{'p50':>9}{'p99':>9}{'p99.9':>9}{'max':>9}{'missed':>8}{'p99 ratio':>11}"]
    for c in r["loops"]:
        ct = c["cyclictest_lateness_us"] or {}
        la = c["lateness_us"]
        lines.append(f"{c['rate_hz']:>5.0f}Hz {'turretd':<10}{_f(la['p50']):>9}{_f(la['p99']):>9}"
                     f"{_f(la['p999']):>9}{_f(la['max']):>9}{c['missed_cycles']:>8}"
                     f"{_f(c['p99_ratio_to_cyclictest'], 2):>11}")
        lines.append(f"{'':>7} {'cyclictest':<10}{_f(ct.get('p50')):>9}{_f(ct.get('p99')):>9}"
                     f"{_f(ct.get('p999')):>9}{_f(ct.get('max')):>9}")
    tel = r.get("telemetry")
    if tel:
        la = tel["lateness_us"]
        lines.append(f"{r['loops'][0]['rate_hz']:>5.0f}Hz {'+telemetry':<10}{_f(la['p50']):>9}{_f(la['p99']):>9}"
                     f"{_f(la['p999']):>9}{_f(la['max']):>9}{tel['missed_cycles']:>8}"
                     f"{_f(tel['p99_ratio_to_telemetry_off'], 2):>11}  (ratio: to telemetry off)")
        ring = tel.get("ring") or {}
        lines.append(f"{'':>7} telemetry: {ring.get('state_records', 0)} state records, {ring.get('state_dropped', 0)} "
                     f"dropped; {ring.get('frames', 0)} CAN frames, {ring.get('frames_dropped', 0)} dropped")
    lines.append("")
    lines.append("compute per cycle, both axes [µs]  p50 / p99")
    for c in r["loops"]:
        st = c["stages_us"]
        lines.append(f"  {c['rate_hz']:.0f} Hz: total {_f(c['compute_us']['p50'])} / {_f(c['compute_us']['p99'])}; "
                     + ", ".join(f"{k} {_f(v['p50'])} / {_f(v['p99'])}" for k, v in st.items()))
    lines.append(f"  decode of one received frame (reader thread): {_f(r['decode_us'], 2)} µs")
    cw = r["cycle_work_cold_vs_warm"]
    lines.append(f"  laws + command encoding of both axes, no I/O: {_f(cw['warm_us'])} µs back to back, "
                 f"{_f(cw['cold_p50_us'])} / {_f(cw['cold_p99_us'])} µs (p50 / p99) once per 1 ms sleep")
    lines.append("")
    lines.append("transport throughput [frames/s]: " + ", ".join(
        f"{k} {v:,.0f}" for k, v in r["transports_fps"].items()))
    if "offline" in r:
        lines.append("")
        lines.append(f"offline step tests, {r['offline'][0]['duration_s']:g} s simulated, 1 kHz control, 10 kHz physics")
        lines.append(f"{'case':<46}{'compiled RTF':>14}{'pure-Python RTF':>17}{'ratio':>8}")
        for row in r["offline"]:
            c, p = row["compiled"]["rtf"], row["python"]["rtf"]
            lines.append(f"{row['case']:<46}{c:>13.0f}x{p:>16.0f}x{c / p:>8.2f}")
        k = r["kalman_step"]
        lines.append(f"Kalman predictor step: ours {k['ours_us']:.2f} µs, filterpy {k['filterpy_us']:.2f} µs "
                     f"({k['speedup']:.0f}x)")
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--loop-seconds", type=float, default=30.0)
    ap.add_argument("--rates", default="1000,2000", help="loop rates [Hz], comma-separated")
    ap.add_argument("--offline-seconds", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-offline", action="store_true")
    a = ap.parse_args(argv)
    r = run(a.loop_seconds, tuple(float(x) for x in a.rates.split(",")), a.offline_seconds, a.repeats,
            not a.no_offline)
    print(json.dumps(r, default=float) if a.json else table(r))


if __name__ == "__main__":
    main(sys.argv[1:])
