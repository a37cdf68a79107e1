"""The timing policy of a periodic loop: absolute deadlines on a fixed grid.

Deadline k is ``t0 + k·T`` on CLOCK_MONOTONIC, slept to with
``clock_nanosleep(TIMER_ABSTIME)`` (through ctypes; Python 3.11 has no binding), so
lateness does not accumulate. After an overrun the timer skips ahead to the next deadline
still in the future and reports how many were missed: sleeping toward a deadline already
past costs time and does not help.

The clock and the sleep are injectable, so the policy is tested in simulated time.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import time
from dataclasses import dataclass
from typing import Callable

CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _libc_sleeper() -> Callable[[int], None] | None:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.clock_nanosleep
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.POINTER(_Timespec)]
    fn.restype = ctypes.c_int
    ts = _Timespec()

    def sleep_until(deadline_ns: int) -> None:
        ts.tv_sec, ts.tv_nsec = divmod(deadline_ns, 1_000_000_000)
        while fn(CLOCK_MONOTONIC, TIMER_ABSTIME, ctypes.byref(ts), None) == 4:  # EINTR: again
            pass

    return sleep_until


def _fallback_sleeper(deadline_ns: int) -> None:
    delay = deadline_ns - time.monotonic_ns()
    if delay > 0:
        time.sleep(delay / 1e9)


abs_sleep = _libc_sleeper() or _fallback_sleeper


@dataclass(frozen=True)
class Wake:
    """One wake-up: its deadline, when it happened, and cycles skipped before it."""

    index: int          # deadline number k
    deadline_ns: int
    woke_ns: int
    missed: int         # deadlines skipped because they had passed

    @property
    def lateness_ns(self) -> int:
        return self.woke_ns - self.deadline_ns


class DeadlineTimer:
    """``wait()`` sleeps until the next deadline and returns a :class:`Wake`."""

    def __init__(self, period_s: float, clock: Callable[[], int] = time.monotonic_ns,
                 sleep_until: Callable[[int], None] = abs_sleep, start_ns: int | None = None):
        if not period_s > 0:
            raise ValueError(f"period must be > 0, got {period_s}")
        self.period_ns = int(round(period_s * 1e9))
        self.clock = clock
        self.sleep_until = sleep_until
        self.t0_ns = clock() if start_ns is None else start_ns
        self.k = 0
        self.missed_total = 0

    def wait(self) -> Wake:
        self.k += 1
        deadline = self.t0_ns + self.k * self.period_ns
        now = self.clock()
        if now < deadline:
            self.sleep_until(deadline)
            now = self.clock()
        missed = 0
        late = now - deadline
        if late >= self.period_ns:
            # Overrun: the deadlines that passed while we were late are skipped, not chased.
            missed = late // self.period_ns
            self.k += missed
            self.missed_total += missed
        return Wake(self.k - missed, deadline, now, missed)
