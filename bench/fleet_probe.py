"""Run on a console host by ``bench/fleet.py``: round trips through the routers, with the
turretd client (one session, as a console keeps one): ``status`` and ``stop`` (a command the
loop applies at its next cycle) to every turret named, ``--n`` each. Prints one JSON object."""

import json
import sys
import time

from turretd.telemetry.client import Client


def main(endpoint: str, user: str, password: str, names: list[str], n: int) -> None:
    c = Client([endpoint], names[0], user=user, password=password)
    out = {}
    for verb in ("status", "stop"):
        times, failed = [], 0
        for k in range(n):
            name = names[k % len(names)]
            t0 = time.perf_counter()
            try:
                r = c.request_to(name, verb, {"axis": "az"} if verb == "stop" else None, timeout=5.0)
                if not r.get("ok"):
                    failed += 1
            except Exception:
                failed += 1
                continue
            times.append(1e3 * (time.perf_counter() - t0))
            time.sleep(0.01)
        times.sort()
        q = lambda p: round(times[min(len(times) - 1, int(p * len(times)))], 3) if times else None
        out[verb] = {"n": len(times), "failed": failed, "p50_ms": q(0.5), "p99_ms": q(0.99), "max_ms": q(1.0)}
    c.close()
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4].split(","), int(sys.argv[5]))
