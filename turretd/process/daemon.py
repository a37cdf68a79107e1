"""Running the daemon's half of a HIL set-up: the control loop and its telemetry process."""

from __future__ import annotations

import json
import sys
import threading
import time

from drivers.transports.factory import open_bus
from turretd.config.schema import HilConfig

from ..daemon import realtime
from ..daemon.loop import Daemon
from ..errors import TurretdError
from ..signals import stop_on_signals


def start_telemetry(cfg: HilConfig, n_axes: int):
    """The telemetry process and the loop's port to it, or (None, None) if both are off."""
    if not (cfg.zenoh.enabled or cfg.recording.enabled):
        return None, None
    import multiprocessing as mp

    import msgspec

    from ..telemetry import service
    from ..telemetry.port import DaemonPort
    ctx = mp.get_context("spawn")
    ours, theirs = ctx.Pipe(duplex=True)
    decimation = max(1, round(cfg.loop.rate_hz / cfg.zenoh.state_rate_hz))
    port = DaemonPort(n_axes, ours, cfg.telemetry.ring_records, cfg.telemetry.frame_ring_records,
                      decimation, cfg.recording.enabled and cfg.recording.raw_frames)
    proc = ctx.Process(target=service.main, args=(msgspec.to_builtins(cfg), port.names, theirs),
                       name="turretd-telemetry")
    proc.start()
    theirs.close()
    if not ours.poll(60):
        proc.terminate()
        port.close()
        raise TurretdError("the telemetry process did not start within 60 s")
    msg = ours.recv()
    if msg[0] != "ready":
        proc.join(5)
        port.close()
        raise TurretdError(f"the telemetry process failed: {msg[1] if len(msg) > 1 else msg}")
    return port, proc


def run_daemon(cfg: HilConfig, lockstep: bool | None = None, log=lambda s: print(s, file=sys.stderr),
               transport=None, stop: threading.Event | None = None, notifier=None) -> dict:
    """Connect, wait for the devices, run (profile or service), bring the axes to rest, disable.

    ``transport`` and ``stop`` may be given (tests, embedding); otherwise the configured bus
    is opened and SIGTERM/SIGINT stop the run. With profile moves the axes are enabled and
    the profile runs once the loop has armed every device stream; without, the axes stay
    idle until commanded. A stream not armed within ``loop.startup_timeout_s`` of the loop's
    first cycle fails the start-up (TurretdError naming it).
    """
    from ..daemon.notify import LoopHealth, Notifier
    lockstep = cfg.loop.lockstep if lockstep is None else lockstep
    if stop is None:
        stop = stop_on_signals()
    notifier = notifier or Notifier()
    if cfg.loop.bus_reader == "thread":
        # A helper thread holding the GIL delays the loop by up to the switch interval (5 ms
        # by default): make the interpreter hand it over sooner.
        sys.setswitchinterval(2e-4)
    port, proc = start_telemetry(cfg, len(cfg.turret.axes))  # before any thread of ours
    transport = transport or open_bus(cfg.bus)
    extra = open_serial_links(cfg)
    ins_line = open_ins_line(cfg)
    for t in [transport, *extra.values()]:
        if not lockstep:
            t.helper_priority = cfg.loop.helper_priority
    trace_s = (cfg.profile.duration_s if cfg.profile.moves else 10.0) + 3.0
    daemon = Daemon(cfg, transport, extra_transports=list(extra.values()), port=port, trace_s=trace_s,
                    ins_line=ins_line)
    rt = None
    wall = 0.0
    try:
        # loop.bus_reader = loop: no reader thread, the loop drains the bus at the start of each
        # cycle and pings systemd's watchdog itself (Notifier.tick): nothing else in this
        # process holds the GIL. thread: a reader thread per transport, the watchdog thread.
        threaded = cfg.loop.bus_reader == "thread"
        daemon.start(threaded=threaded)
        daemon.wait_for_devices(cfg.loop.startup_timeout_s, lockstep)  # heard at all; armed by the loop
        if threaded:
            notifier.start_watchdog(LoopHealth(daemon), daemon.status_line)
        else:
            daemon.notifier = notifier
        if not lockstep:
            lc = cfg.loop
            rt = realtime.apply(lc.scheduler, lc.priority, lc.cpu_affinity, lc.lock_memory,
                                lc.cpu_dma_latency, 1.0 / lc.rate_hz)
            for note in rt.notes:
                log(f"turretd run: {note}")
        # READY=1 once every device stream is armed (the loop calls it once, from its thread;
        # the notify socket is non-blocking): a client that asks then finds every axis idle.
        daemon.on_armed = lambda: notifier.ready(daemon.status_line())
        started = time.monotonic()
        (daemon.run_lockstep if lockstep else daemon.run_realtime)(stop)
        wall = time.monotonic() - started
    finally:
        notifier.stopping()
        for t in [transport, *extra.values()]:   # the last disables may wait a little for the bus
            if hasattr(t, "send_timeout_s"):
                t.send_timeout_s = 0.01
        daemon.disable_all()
        if rt is not None:
            realtime.release()
            _reset_scheduler()
        transport.close()
        for t in extra.values():
            t.close()
        if ins_line is not None:
            ins_line.close()
        telemetry = None
        if port is not None:
            telemetry = {"state_records": port.state_ring.written, "state_dropped": port.state_ring.dropped,
                         "frames": port.frame_ring.written if port.frame_ring else 0,
                         "frames_dropped": port.frame_ring.dropped if port.frame_ring else 0,
                         "pipe_errors": port.pipe_errors}
            port.close()
            from ..telemetry.service import TELEMETRY_STOP_S
            proc.join(timeout=TELEMETRY_STOP_S)   # it records the rings' backlog, then closes the file
            if proc.is_alive():
                proc.terminate()
        notifier.close()
    if daemon.startup_error is not None:
        raise TurretdError(daemon.startup_error)
    result = daemon.result()
    result["profile_start_s"] = daemon.profile_t0   # loop time of the profile's t = 0 (once armed)
    result["mode"] = "lockstep" if lockstep else "realtime"
    result["wall_s"] = wall
    result["realtime"] = rt.as_dict() if rt else None
    result["telemetry"] = telemetry
    return result


def open_serial_links(cfg: HilConfig) -> dict:
    """The serial transports that some devices are on (``device_links``), opened: the framed
    lines (the INS's NMEA 0183 line is opened by :func:`open_ins_line`)."""
    from drivers.transports.serial_link import SerialTransport
    used = set(cfg.device_links.values())
    return {name: SerialTransport(link.url, link.baudrate) for name, link in cfg.serial.items()
            if name in used and link.protocol == "framed"}


def open_ins_line(cfg: HilConfig):
    """The INS's NMEA 0183 line (``device_links.ins``), opened; None when the INS is on CAN."""
    name = cfg.device_links.get("ins")
    if name is None:
        return None
    from drivers.transports.nmea_line import NmeaLine
    link = cfg.serial[name]
    return NmeaLine(link.url, link.baudrate)


def _reset_scheduler() -> None:
    import os
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        pass


def dump(result: dict) -> str:
    return json.dumps(result, default=float)
