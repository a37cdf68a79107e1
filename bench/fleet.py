"""``python -m bench.fleet``: issue 13's goals, measured across network namespaces.

Three hosts (namespaces on one bridged ship network), a router on each (mutual TLS between
them, authentication and the access table on each), turrets t1, t3 on host 0 and t2, t4 on
host 2 (a simulator and a daemon each, recording; ``--turrets``, the goal's 4 by default),
consoles on host 1: every path from a console to a turret goes through two routers. Phases, each beside its baseline in the same run:

1. **no console**: the turrets alone for ``--phase-s``; each turret's loop lateness p99 (from
   its own recording) is the baseline; then round trips (``status``, ``stop``) from host 1
   with no console attached: the round trips' baseline;
2. **consoles**: three consoles attached (to t1, t2, t3 in turn; round the turrets again where
   there are fewer) following the 1 kHz state of every axis, for ``--phase-s`` or as long as
   the round trips again take; lateness p99 again, its ratio to phase 1, state cycles missing
   at the consoles, CPU by role in both phases;
3. **link cut**: host 1 off the ship network for ``--cut-s``; when each console reports it,
   how long after the link's return each is back, missed cycles and recording gaps on the
   turrets' hosts over the whole run.

Needs root and iproute2 (network namespaces). Numbers move between runs on these machines:
compare within one run. Prints a table and, with ``--json``, the whole result.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

from turretd.harness.fleet import CLI, LOCAL, USERS, Fleet
from turretd.harness.ship_net import ShipNet, unavailable

CONSOLE_HOST = 1


def layout(n_turrets: int) -> dict[str, int]:
    """t1, t2, … alternately on host 0 and host 2 (the consoles are on host 1)."""
    return {f"t{k + 1}": 0 if k % 2 == 0 else 2 for k in range(n_turrets)}


def _loop_records(fleet: Fleet, name: str) -> list[tuple[int, int, float, int]]:
    """(log time ns, cycle, lateness µs, missed cycles) of every cycle recorded by ``name``."""
    from mcap.reader import make_reader
    out = []
    for path in fleet.recordings(name):
        with open(path, "rb") as f:
            for _, _, m in make_reader(f).iter_messages(topics=["/turret/loop"]):
                d = json.loads(m.data)
                out.append((m.log_time, d["cycle"], d["lateness_us"], d["missed_cycles"]))
    return sorted(out)


def _say(what: str) -> None:
    print(f"bench.fleet: {what}", file=sys.stderr, flush=True)


def _window(recs, t0_ns: int, t1_ns: int) -> dict:
    w = [r for r in recs if t0_ns <= r[0] < t1_ns]
    if not w:
        return {"cycles": 0}
    late = sorted(r[2] for r in w)
    return {"cycles": len(w), "lateness_p99_us": round(late[int(0.99 * (len(late) - 1))], 1),
            "missed_cycles": w[-1][3] - w[0][3]}


_TICK = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    """CPU time [s] (user + system) of process ``pid`` so far; 0 once it has gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / _TICK
    except (OSError, IndexError, ValueError):
        return 0.0


def _children(pid: int) -> list[int]:
    out = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                out += [int(c) for c in f.read().split()]
    except OSError:
        pass
    return out


def _role(argv) -> str:
    verb = next((a for a in argv if a in ("router", "sim", "run", "console")), "other")
    return {"run": "daemon"}.get(verb, verb)


def _cpu_by_process(fleet: Fleet) -> dict[int, tuple[str, float]]:
    """{pid: (role, CPU time [s])} of every live process the fleet started, by role: router,
    sim, daemon (the loop's process), telemetry (the daemon's children: the telemetry process,
    and multiprocessing's resource tracker, which is idle), console."""
    out: dict[int, tuple[str, float]] = {}
    for p in fleet.procs:
        if p.poll() is not None:
            continue
        role = _role(p.args)
        out[p.pid] = (role, _cpu_s(p.pid))
        if role == "daemon":
            for c in _children(p.pid):
                out[c] = ("telemetry", _cpu_s(c))
    return out


def _cpu_share(before: dict, after: dict, seconds: float) -> dict:
    """Each role's CPU over a window, in % of one core, and the machine's total in % of the cores
    this process may use. Per process: one that started in the window counts from 0; one that
    ended in it is left out (its time is gone with it) and counted in ``gone``."""
    roles: dict[str, float] = {}
    for pid, (role, t1) in after.items():
        t0 = before.get(pid, (role, 0.0))[1]
        roles[role] = roles.get(role, 0.0) + max(0.0, t1 - t0)
    roles = {r: round(100 * v / seconds, 1) for r, v in roles.items()}
    cores = len(os.sched_getaffinity(0)) or 1
    return {"percent_of_a_core": roles, "percent_of_the_machine": round(sum(roles.values()) / cores, 1),
            "cores": cores, "gone": sum(1 for pid in before if pid not in after)}


def _attach(consoles, turrets) -> None:
    for c, t in zip(consoles, turrets):
        if c.wait_for("attached", 60) is None:
            _say(f"the console on {t} did not attach" + (" (it exited: see its summary)" if c.exited else ""))


def _probe(net, turrets: dict, probes: int) -> dict:
    """Round trips from the console host (:mod:`bench.fleet_probe`)."""
    probe = subprocess.run(net.argv(CONSOLE_HOST, [sys.executable, "-m", "bench.fleet_probe", LOCAL, "alice",
                                                   USERS["alice"], ",".join(turrets), str(probes)]),
                           capture_output=True, text=True, timeout=600)
    return json.loads(probe.stdout) if probe.returncode == 0 else {"error": probe.stderr[-500:]}


def run(phase_s: float = 20.0, cut_s: float = 10.0, probes: int = 200, n_turrets: int = 4,
        n_consoles: int = 3, tcp_retries2: int | None = None, sysctls: dict[str, str] | None = None,
        probe_alone: bool = True, router_nice: int = 0) -> dict:
    """``tcp_retries2``: the hosts' net.ipv4.tcp_retries2 (None: the kernel's, 15): how many
    retransmissions before TCP gives a silent connection up. ``sysctls``: more of the hosts'
    kernel settings ({"net.ipv4.tcp_rto_max_ms": "1000"}: TCP retransmits a silent link at
    least once a second, so it resumes within a second of the link's return, and gives it up
    after about 14 s of silence)."""
    reason = unavailable()
    if reason:
        return {"skipped": reason}
    TURRETS = layout(n_turrets)
    ATTACHED = [list(TURRETS)[k % n_turrets] for k in range(n_consoles)]
    out: dict = {"turrets": TURRETS, "consoles_on": ATTACHED, "console_host": CONSOLE_HOST, "phase_s": phase_s,
                 "cut_s": cut_s, "tcp_retries2": tcp_retries2, "sysctls": dict(sysctls or {}),
                 "router_nice": router_nice}
    with tempfile.TemporaryDirectory() as tmp, ShipNet(3) as net:
        if tcp_retries2 is not None:
            net.sysctl("net.ipv4.tcp_retries2", str(tcp_retries2))
        for key, value in (sysctls or {}).items():
            net.sysctl(key, value)
        fleet = Fleet(net, tmp, TURRETS, lost_after_s=None, router_nice=router_nice)
        try:
            _say(f"starting 3 routers, {n_turrets} simulators and {n_turrets} daemons")
            fleet.start(ready_timeout_s=240)
            _say("phase 1: no console")
            time.sleep(3)
            t_a = time.time_ns()
            cpu_a = _cpu_by_process(fleet)
            time.sleep(phase_s)
            t_b = time.time_ns()
            out["cpu_no_console"] = _cpu_share(cpu_a, _cpu_by_process(fleet), (t_b - t_a) / 1e9)
            if probe_alone:
                _say("phase 1: round trips, no console")
                out["round_trips_alone"] = _probe(net, TURRETS, probes)
            _say("phase 2: three consoles, round trips")
            consoles = [fleet.console(CONSOLE_HOST, "alice", t) for t in ATTACHED]
            _attach(consoles, ATTACHED)
            t_b2 = time.time_ns()
            cpu_b = _cpu_by_process(fleet)
            out["round_trips"] = _probe(net, TURRETS, probes)   # the consoles follow all along
            time.sleep(max(0.0, phase_s - (time.time_ns() - t_b2) / 1e9))
            t_c = time.time_ns()   # before the consoles leave
            out["cpu_consoles"] = _cpu_share(cpu_b, _cpu_by_process(fleet), (t_c - t_b2) / 1e9)
            summaries = [c.finish(timeout_s=60) for c in consoles]
            out["consoles"] = summaries
            _say(f"phase 3: the console host's link cut for {cut_s:g} s")
            consoles = [fleet.console(CONSOLE_HOST, "alice", t) for t in ATTACHED]
            _attach(consoles, ATTACHED)
            time.sleep(3)
            t_cut = time.monotonic()
            t_cut_ns = time.time_ns()
            net.cut(CONSOLE_HOST)
            time.sleep(cut_s)
            t_back = time.monotonic()
            net.restore(CONSOLE_HOST)
            cut = []
            for t, c in zip(ATTACHED, consoles):
                lost = next((tt for tt, ev in c.events if ev.get("event") == "link_lost" and tt >= t_cut), None)
                back = c.wait_for("link_back", 60)
                while back is not None and back[0] < t_back:
                    back = c.wait_for("link_back", 60)
                cut.append({"turret": t, "reported_s": None if lost is None else round(lost - t_cut, 3),
                            "back_after_return_s": None if back is None else round(back[0] - t_back, 3)})
                c.finish()
            out["cut"] = cut
        finally:
            _say("stopping")
            fleet.stop()
        loops = {}
        for name in TURRETS:
            recs = _loop_records(fleet, name)
            cycles = [r[1] for r in recs]
            gaps = sum(1 for a, b in zip(cycles, cycles[1:]) if b != a + 1)
            base, with_c = _window(recs, t_a, t_b), _window(recs, t_b2, t_c)
            cutw = _window(recs, t_cut_ns, t_cut_ns + int(cut_s * 1e9))
            ratio = (with_c.get("lateness_p99_us") / base["lateness_p99_us"]
                     if base.get("lateness_p99_us") and with_c.get("lateness_p99_us") else None)
            loops[name] = {"no_console": base, "consoles": with_c, "p99_ratio": None if ratio is None else round(ratio, 3),
                           "during_cut": cutw, "recording_gaps": gaps, "recorded_cycles": len(cycles)}
        out["loops"] = loops
    return out


def table(r: dict) -> str:
    if "skipped" in r:
        return f"fleet benchmark skipped: {r['skipped']}"
    lines = [f"{len(r['turrets'])} turrets {r['turrets']} (name: host), {len(r['consoles_on'])} consoles on host 1 "
             f"(on {', '.join(r['consoles_on'])}) through two routers; {r['phase_s']:g} s a phase, a {r['cut_s']:g} s cut; tcp_retries2 "
             f"{r.get('tcp_retries2') or 'the kernel default'}"
             + "".join(f"; {k} {v}" for k, v in r.get("sysctls", {}).items())
             + (f"; routers at nice {r['router_nice']}" if r.get("router_nice") else "")]
    for key, when in (("round_trips_alone", "no console"), ("round_trips", "3 consoles")):
        if key not in r:
            continue
        rt = r[key]
        if "error" in rt:
            lines.append(f"  round trips, {when}: the probe failed: {rt['error']}")
        for verb in ("status", "stop"):
            v = rt.get(verb, {})
            lines.append(f"  {verb:<7} round trip, {when:<10}: p50 {v.get('p50_ms')} ms, p99 {v.get('p99_ms')} ms, "
                         f"max {v.get('max_ms')} ms over {v.get('n')} ({v.get('failed')} failed, timed as they took)"
                         + (" (under 100: p99 is the maximum)" if (v.get("n") or 0) < 100 else "") + "   goal p99 <= 5 ms")
    for key, when in (("cpu_no_console", "no console"), ("cpu_consoles", "3 consoles")):
        c = r.get(key)
        if c:
            roles = ", ".join(f"{k} {v:g}" for k, v in sorted(c["percent_of_a_core"].items()))
            lines.append(f"  CPU, {when}: {c['percent_of_the_machine']:g} % of the machine's {c.get('cores', '?')} cores "
                         f"({roles}: % of a core, all of a kind; the round trips' probe not counted"
                         + (f"; {c['gone']} processes ended meanwhile, not counted" if c.get("gone") else "") + ")")
    for s in r.get("consoles", []):
        if "error" in s:
            lines.append(f"  a console: {s['error'].strip()[-300:]}")
            continue
        seen, lost = sum(s.get("samples", {}).values()), sum(s.get("missing_cycles", {}).values())
        share = f" ({100 * lost / (seen + lost):.2g} % of its {s.get('t_s', 0):.0f} s)" if seen + lost else ""
        lines.append(f"  console on {s.get('turret')}: samples {s.get('samples')}, cycles missing "
                     f"{s.get('missing_cycles')}{share}   goal 0")
    for name, l in r.get("loops", {}).items():
        lines.append(f"  {name}: lateness p99 {l['no_console'].get('lateness_p99_us')} µs alone, "
                     f"{l['consoles'].get('lateness_p99_us')} µs with consoles (x{l['p99_ratio']}, goal <= 1.1); "
                     f"missed cycles {l['no_console'].get('missed_cycles')} / {l['consoles'].get('missed_cycles')} / "
                     f"{l['during_cut'].get('missed_cycles')} during the cut; recording gaps {l['recording_gaps']} "
                     f"of {l['recorded_cycles']} cycles")
    for c in r.get("cut", []):
        lines.append(f"  cut, console on {c['turret']}: reported after {c['reported_s']} s (goal <= 1), back "
                     f"{c['back_after_return_s']} s after the link's return (goal <= 2)")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.fleet", description=__doc__.split("\n\n")[0])
    ap.add_argument("--phase-s", type=float, default=20.0)
    ap.add_argument("--cut-s", type=float, default=10.0)
    ap.add_argument("--probes", type=int, default=200)
    ap.add_argument("--turrets", type=int, default=4, help="the goal's 4; this 2-core machine saturates beyond 2")
    ap.add_argument("--consoles", type=int, default=3)
    ap.add_argument("--tcp-retries2", type=int, default=None,
                    help="the hosts' net.ipv4.tcp_retries2 (default: the kernel's)")
    ap.add_argument("--sysctl", action="append", default=[], metavar="KEY=VALUE",
                    help="a kernel setting on every host, e.g. net.ipv4.tcp_rto_max_ms=1000 (repeatable)")
    ap.add_argument("--router-nice", type=int, default=0, help="the routers' nice value (default 0)")
    ap.add_argument("--no-probe-alone", action="store_true", help="no round trips before the consoles attach")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    sysctls = {}
    for item in a.sysctl:
        key, eq, value = item.partition("=")
        if not eq or not key.strip() or not value.strip():
            ap.error(f"--sysctl {item!r}: expected KEY=VALUE, e.g. net.ipv4.tcp_rto_max_ms=1000")
        if not key.strip().startswith("net."):   # only net.* is per namespace: others would change this machine
            ap.error(f"--sysctl {item!r}: only net.* keys (per network namespace: the hosts' own)")
        if key.strip() in sysctls:
            ap.error(f"--sysctl {key.strip()!r} given twice")
        sysctls[key.strip()] = value.strip()
    r = run(a.phase_s, a.cut_s, a.probes, a.turrets, a.consoles, a.tcp_retries2, sysctls, not a.no_probe_alone,
            a.router_nice)
    print(json.dumps(r, indent=1) if a.json else table(r))
    return 0 if "skipped" not in r else 2


if __name__ == "__main__":
    sys.exit(main())
