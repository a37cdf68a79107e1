"""Run on a console host by ``bench/fleet.py``: round trips through the routers, with the
turretd client (one session, as a console keeps one): ``status`` and ``stop`` (a command the
loop applies at its next cycle), alternately, to every turret named in turn, ``n`` pairs (az
enabled first, so a ``stop`` is applied, not refused). Prints one JSON object."""

import json
import sys
import time

from turretd.telemetry.client import Client


WARMUP = 3       # status requests to each turret before the measured ones
BUDGET_S = 60.0   # the requests stop after this long, both verbs together (a starved machine answers slowly)


def main(endpoint: str, user: str, password: str, names: list[str], n: int) -> None:
    c = Client([endpoint], names[0], user=user, password=password)
    out = {"enabled": {t: c.request_to(t, "enable", {"axis": "az"}, timeout=10.0).get("ok") for t in names}}
    first = []   # the first requests of a session to each turret (routes being set up), reported apart
    for t in names:
        for _ in range(WARMUP):
            t0 = time.perf_counter()
            c.request_to(t, "status", timeout=10.0)
            first.append(round(1e3 * (time.perf_counter() - t0), 3))
    out["warmup_ms"] = first
    # status and stop alternate, so that both see the same load (the consoles start and end
    # around the probe: measured one after the other, the second verb would see another machine)
    times: dict[str, list[float]] = {"status": [], "stop": []}
    failed = {"status": 0, "stop": 0}
    end = time.monotonic() + BUDGET_S
    for k in range(n):
        if time.monotonic() > end:
            break
        name = names[k % len(names)]
        for verb in ("status", "stop"):
            t0 = time.perf_counter()
            try:
                r = c.request_to(name, verb, {"axis": "az"} if verb == "stop" else None, timeout=5.0)
                if not r.get("ok"):
                    failed[verb] += 1
            except Exception:   # no answer within the timeout: timed all the same (the quantiles
                failed[verb] += 1  # would otherwise leave out the slowest)
            times[verb].append(1e3 * (time.perf_counter() - t0))
            time.sleep(0.01)
    for verb, ts in times.items():
        ts.sort()
        q = lambda p: round(ts[min(len(ts) - 1, int(p * len(ts)))], 3) if ts else None
        # n: every request, failed or not (a failed one is in the quantiles with the time it took)
        out[verb] = {"n": len(ts), "failed": failed[verb], "p50_ms": q(0.5), "p99_ms": q(0.99), "max_ms": q(1.0)}
    for t in names:
        c.request_to(t, "disable", {"axis": "az"}, timeout=10.0)
    c.close()
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4].split(","), int(sys.argv[5]))
