"""The e-stop's latency while another session floods the daemon with queries.

Simulator and daemon as two processes (real time, loopback), both axes enabled and moving.
An observer session keeps ``flood`` ``status`` queries in flight (each answered one starts
another); meanwhile an operator session sends ``estop``. Measured per e-stop: the end-to-end
time from the operator's request to its reply, and the time the e-stop waited for the loop
(``loop_wait_ms`` in the reply: from the telemetry process handing it on to the loop
applying it), in cycles of the loop. Beside it, in the same run, the same e-stop with no
flood. ``python -m bench.estop [--json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time

from turretd.config.load import config_dir
from turretd.harness.hil_demo import free_port, stop_process, wait_until_ready

CLI = [sys.executable, "-m", "turretd.cli.main"]


def _client(ep: str):
    from turretd.telemetry.client import Client
    return Client([ep])


def _ask(c, name: str, verb: str, payload: dict | None = None, timeout: float = 5.0) -> dict:
    return c.request(verb, payload, timeout=timeout)


def _flood_main(ep: str, name: str, n: int, stop, answered) -> None:
    """In its own process (another session, as another console would be): keep ``n`` status
    queries in flight until ``stop`` is set; count the answers."""
    c = _client(ep)
    key = f"turret/{name}/cmd/status"

    def one():
        if not stop.is_set():
            try:
                c.session.get(key, reply, payload=b"{}", timeout=10.0)
            except Exception:
                pass

    def reply(r):
        if r.ok is not None:
            with answered.get_lock():
                answered.value += 1
            one()

    for _ in range(n):
        one()
    stop.wait()
    time.sleep(0.2)
    c.close()


class _Flood:
    """Another process keeping ``n`` status queries in flight."""

    def __init__(self, ep: str, name: str, n: int):
        import multiprocessing as mp
        ctx = mp.get_context("spawn")
        self.stop = ctx.Event()
        self.answered_v = ctx.Value("q", 0)
        self.proc = ctx.Process(target=_flood_main, args=(ep, name, n, self.stop, self.answered_v), daemon=True)

    @property
    def answered(self) -> int:
        return self.answered_v.value

    def start(self) -> None:
        self.proc.start()

    def close(self) -> None:
        self.stop.set()
        self.proc.join(10)
        if self.proc.is_alive():
            self.proc.kill()


def run(repeats: int = 10, flood: int = 2000) -> dict:
    with tempfile.TemporaryDirectory(prefix="turretd-estop-") as tmp:
        cfg = os.path.join(tmp, "hil.toml")
        text = (config_dir() / "hil.toml").read_text().replace(
            'turret = "geared-50kg"', f'turret = "{config_dir() / "turrets" / "geared-50kg.toml"}"')
        open(cfg, "w").write(text)
        port, zport = free_port(), free_port()
        ep = f"tcp/127.0.0.1:{zport}"
        sim = subprocess.Popen([*CLI, "sim", "--config", cfg, "--port", str(port), "--realtime"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        daemon = None
        try:
            wait_until_ready(sim, 90)
            daemon = subprocess.Popen([*CLI, "run", "--config", cfg, "--port", str(port), "--no-record",
                                       "--zenoh-listen", ep], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True, start_new_session=True)
            op = None
            end = time.monotonic() + 60
            while op is None:
                try:
                    op = _client(ep)
                    name = "geared-50kg"
                    while True:
                        st = _ask(op, name, "status")
                        if st.get("ok") and all(a["state"] == "idle" for a in st["axes"].values()):
                            break
                        if time.monotonic() > end:
                            raise RuntimeError(f"the daemon did not come up idle: {st}")
                        time.sleep(0.05)
                except Exception:
                    if op is not None:
                        op.close()
                        op = None
                    if time.monotonic() > end:
                        raise
                    time.sleep(0.2)
            period_ms = 1e3 / 1000.0
            rows = {"quiet": [], "flood": []}
            for case in ("quiet", "flood"):
                fl = None
                if case == "flood":
                    fl = _Flood(ep, name, flood)
                    fl.start()
                    time.sleep(3.0)   # the flood process up and its queries in flight
                for _ in range(repeats):
                    assert _ask(op, name, "clear_faults")["ok"]
                    for ax in ("az", "el"):
                        _ask(op, name, "enable", {"axis": ax})
                    _ask(op, name, "rate", {"axis": "az", "rate_rad_s": 0.5})
                    time.sleep(0.3)
                    t0 = time.monotonic()
                    r = _ask(op, name, "estop")
                    e2e = 1e3 * (time.monotonic() - t0)
                    rows[case].append({"end_to_end_ms": e2e, "loop_wait_ms": r.get("loop_wait_ms"),
                                       "loop_wait_cycles": (r.get("loop_wait_ms") or 0) / period_ms, "ok": r.get("ok")})
                    time.sleep(0.2)
                if fl is not None:
                    rows["flood_answered"] = fl.answered
                    fl.close()
            op.close()
        finally:
            if daemon is not None:
                os.killpg(daemon.pid, signal.SIGTERM)
                try:
                    daemon.wait(20)
                except subprocess.TimeoutExpired:
                    os.killpg(daemon.pid, signal.SIGKILL)
            stop_process(sim)

    def summary(xs, key):
        v = [x[key] for x in xs if x[key] is not None]
        return {"p50": statistics.median(v), "max": max(v), "n": len(v)} if v else None

    return {"repeats": repeats, "flood_in_flight": flood, "flood_answered": rows.get("flood_answered"),
            **{case: {"end_to_end_ms": summary(rows[case], "end_to_end_ms"),
                      "loop_wait_cycles": summary(rows[case], "loop_wait_cycles"),
                      "all_ok": all(x["ok"] for x in rows[case])} for case in ("quiet", "flood")},
            "goal": {"loop_wait_cycles_max": 2, "end_to_end_ms_max": 50}}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench.estop", description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--flood", type=int, default=2000, help="status queries kept in flight")
    a = ap.parse_args(argv)
    r = run(a.repeats, a.flood)
    if a.json:
        print(json.dumps(r))
        return
    print(f"e-stop latency, {r['repeats']} e-stops each, {r['flood_in_flight']} status queries kept in flight by "
          f"another session ({r['flood_answered']} answered meanwhile)")
    for case in ("quiet", "flood"):
        c = r[case]
        e, w = c["end_to_end_ms"], c["loop_wait_cycles"]
        print(f"  {case:<6} end to end p50 {e['p50']:.2f} ms, max {e['max']:.2f} ms; waited at the loop p50 "
              f"{w['p50']:.2f} cycles, max {w['max']:.2f} cycles; all ok: {c['all_ok']}")
    print("  goal: at the loop <= 2 cycles, end to end <= 50 ms")


if __name__ == "__main__":
    main(sys.argv[1:])
