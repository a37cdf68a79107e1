"""Running the simulator's half of a HIL set-up: the turret's devices on a bus."""

from __future__ import annotations

from drivers.transports.factory import open_bus
from turretd.config.schema import HilConfig
from turretd.signals import stop_on_signals


def run_sim(cfg: HilConfig, lockstep: bool, ready=print) -> dict:
    """Play the turret's devices until SIGTERM/SIGINT; return the simulator's counters."""
    from plantsim.devices import SimulatedTurret
    from plantsim.hub import RemoteHub
    stop = stop_on_signals()
    from plantsim.serial_endpoint import SerialEndpoint
    hub = RemoteHub(cfg.sim.hub, cfg.sim.bus) if cfg.sim.hub is not None else None
    transport = open_bus(cfg.sim.bus)
    endpoints = {name: SerialEndpoint(link.sim_listen.host, link.sim_listen.port, raw=link.protocol == "nmea0183")
                 for name, link in cfg.serial.items() if link.sim_listen is not None}
    axis_index = {name: k for k, name in enumerate(cfg.turret.axes)}
    links = {}
    for key, link in cfg.device_links.items():
        if link not in endpoints:
            continue
        if key == "ins":   # the INS's NMEA 0183 line
            links[(None, "ins")] = endpoints[link]
            continue
        axis, _, device = key.partition(".")
        links[(axis_index[axis], device)] = endpoints[link]
    sim = SimulatedTurret(cfg.turret, cfg.sim, transport, lockstep, links=links)
    if lockstep:   # the drivers' host watchdog counts simulated time: a host stalled by a busy
        # machine (between SYNCs nothing moves) is not a lost host
        period = cfg.turret.period_s
        sim.clock = lambda: sim.plant.tick * period
        sim.stamp_with_clock = True
    inject = None
    if cfg.sim.inject_listen is not None:
        from plantsim.inject_endpoint import InjectEndpoint
        ep = cfg.sim.inject_listen
        try:
            inject = InjectEndpoint(ep.host, ep.port, sim.faults, lambda: sim.fault_time() or 0.0,
                                    lambda: sim.plant.time_s)
        except OSError as err:  # the devices still run; only run-time injection is unavailable
            ready(f"turretd sim: no fault injection at udp {ep.host}:{ep.port} ({err.strerror})")
    if cfg.sim.priority > 0:
        import os
        try:  # threads started from here on (hub, transport) inherit it
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(cfg.sim.priority))
        except OSError as err:
            ready(f"turretd sim: SCHED_FIFO {cfg.sim.priority} refused ({err.strerror}); running SCHED_OTHER")
    try:
        if hub is not None:
            hub.start()
        where = hub.url if hub is not None else f"{cfg.sim.bus.interface}:{cfg.sim.bus.channel}"
        # "ready" only once the physics is compiled and every device sends at its rate.
        sim.run(stop, on_running=lambda: ready(
            f"turretd sim: ready, {len(sim.names)} axes ({', '.join(sim.names)}), "
            f"{'lock-step' if lockstep else 'real time'}, serving {where}"))
    finally:
        if inject is not None:
            inject.close()
        transport.close()
        for ep in endpoints.values():
            ep.close()
        if hub is not None:
            hub.close()
    return {"ticks": sim.stats.ticks, "syncs": sim.stats.syncs, "overruns": sim.stats.overruns,
            "injections": sim.faults.log,
            "watchdog_trips": [d.trips for d in sim.stats.drivers],
            "bad_commands": [d.bad_commands for d in sim.stats.drivers],
            "bad_heartbeats": sim.stats.bad_heartbeats,
            "ins_samples": sim.aux.ins_samples, "tracker_reports": sim.aux.tracker_reports}
