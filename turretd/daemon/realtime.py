"""Real-time set-up of the control thread, each step optional and each fallback reported.

* scheduling policy and priority of the calling thread (SCHED_FIFO by default; SCHED_RR,
  SCHED_DEADLINE through ``sched_setattr``, or SCHED_OTHER), falling back to SCHED_OTHER
  where not permitted;
* CPU affinity;
* memory locked (``mlockall``), so that page faults do not stall the loop;
* ``/dev/cpu_dma_latency`` held at 0 for the life of the process (the biggest single
  latency knob on these machines, notes/platform.md);
* garbage collection kept out of the cycle: collect, ``gc.freeze()``, then disable.

Start helper threads (transport readers, the telemetry feeder) before calling
:func:`apply`: threads inherit the policy, and SCHED_DEADLINE forbids starting threads.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import struct
from dataclasses import dataclass, field

MCL_CURRENT, MCL_FUTURE = 1, 2
SCHED_DEADLINE = 6
SCHED_FLAG_RESET_ON_FORK = 1
SYS_SCHED_SETATTR = {"x86_64": 314, "aarch64": 274}


@dataclass
class RealtimeReport:
    """What was applied and what fell back, for the log and the status reply."""

    scheduler: str = "other"
    priority: int = 0
    affinity: list[int] = field(default_factory=list)
    memory_locked: bool = False
    cpu_dma_latency: bool = False
    gc_frozen: bool = False
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        return dict(self.__dict__)


_dma_latency_file = None


def _libc():
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


def _set_deadline(runtime_ns: int, deadline_ns: int, period_ns: int) -> None:
    nr = SYS_SCHED_SETATTR.get(os.uname().machine)
    if nr is None:
        raise OSError(f"sched_setattr syscall number unknown on {os.uname().machine}")
    # struct sched_attr: size, policy, flags, nice, priority, runtime, deadline, period
    attr = struct.pack("IIQiIQQQ", 48, SCHED_DEADLINE, SCHED_FLAG_RESET_ON_FORK, 0, 0,
                       runtime_ns, deadline_ns, period_ns)
    buf = ctypes.create_string_buffer(attr)
    libc = _libc()
    if libc.syscall(nr, 0, buf, 0) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))


def apply(scheduler: str = "fifo", priority: int = 80, affinity: list[int] | None = None,
          lock_memory: bool = True, cpu_dma_latency: bool = True, period_s: float = 1e-3,
          freeze_gc: bool = True) -> RealtimeReport:
    """Apply the settings to the calling thread and process; never raises for a refusal."""
    global _dma_latency_file
    rep = RealtimeReport()
    if affinity:
        try:
            os.sched_setaffinity(0, affinity)
            rep.affinity = sorted(affinity)
        except OSError as err:
            rep.notes.append(f"CPU affinity {affinity} refused: {err.strerror}")
    policies = {"fifo": os.SCHED_FIFO, "rr": os.SCHED_RR}
    if scheduler in policies:
        try:
            os.sched_setscheduler(0, policies[scheduler], os.sched_param(priority))
            rep.scheduler, rep.priority = scheduler, priority
        except OSError as err:
            rep.notes.append(f"SCHED_{scheduler.upper()} {priority} refused ({err.strerror}); "
                             f"running SCHED_OTHER")
    elif scheduler == "deadline":
        period_ns = int(period_s * 1e9)
        try:
            _set_deadline(period_ns // 2, period_ns, period_ns)
            rep.scheduler = "deadline"
        except OSError as err:
            rep.notes.append(f"SCHED_DEADLINE refused ({err}); running SCHED_OTHER")
    if lock_memory:
        try:
            if _libc().mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
                rep.memory_locked = True
            else:
                rep.notes.append(f"mlockall refused: {os.strerror(ctypes.get_errno())}")
        except OSError as err:
            rep.notes.append(f"mlockall unavailable: {err}")
    if cpu_dma_latency:
        try:
            if _dma_latency_file is None:
                f = open("/dev/cpu_dma_latency", "wb", buffering=0)
                f.write(struct.pack("i", 0))
                _dma_latency_file = f  # held open: the request lasts while the file is open
            rep.cpu_dma_latency = True
        except OSError as err:
            rep.notes.append(f"/dev/cpu_dma_latency: {err.strerror}")
    if freeze_gc:
        gc.collect()
        gc.freeze()
        gc.disable()
        rep.gc_frozen = True
    return rep


def release() -> None:
    """Undo what outlives the loop: re-enable GC, drop the DMA-latency request."""
    global _dma_latency_file
    gc.enable()
    gc.unfreeze()
    if _dma_latency_file is not None:
        _dma_latency_file.close()
        _dma_latency_file = None
