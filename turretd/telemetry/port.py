"""The control process's side of the telemetry hand-off.

* state: one flat record per cycle (every ``decimation`` cycles) into a shared-memory
  :class:`~turretd.telemetry.ring.Ring`; a full ring drops and counts, never waits;
* raw frames: one record per frame sent or received, into a second ring;
* commands in, replies, events and status snapshots out: one pipe to the telemetry process.
  The loop asks ``poll_all()`` once per cycle, which does not block: safety commands first,
  then one other per cycle. Replies, events and snapshots are rare and small; ``status`` and
  ``faults`` are answered by the telemetry process from the latest snapshot.
"""

from __future__ import annotations

import collections
import multiprocessing.connection
import time

from .records import FRAME_RECORD, state_struct
from .ring import Ring

SAFETY_VERBS = frozenset(("estop", "disable", "stop", "console_lost"))   # applied at the next cycle, whatever waits
READ_MAX = 64        # messages read from the pipe per cycle at most
WAITING_MAX = 64     # other commands waiting for the loop at most


class DaemonPort:
    def __init__(self, n_axes: int, conn: multiprocessing.connection.Connection, ring_records: int,
                 frame_records: int, decimation: int = 1, raw_frames: bool = True):
        self.state_ring = Ring(state_struct(n_axes), ring_records)
        self.frame_ring = Ring(FRAME_RECORD, frame_records) if raw_frames else None
        self.conn = conn
        self.decimation = max(1, decimation)
        self._k = 0
        self.pipe_errors = 0
        self._waiting: collections.deque = collections.deque()
        self._sent_at: dict = {}
        self.lost = False

    @property
    def names(self) -> dict:
        return {"state": self.state_ring.name, "frames": self.frame_ring.name if self.frame_ring else None}

    def state_due(self) -> bool:
        """Called once per cycle: is this cycle's state record wanted (every ``decimation``-th)?"""
        self._k += 1
        if self._k >= self.decimation:
            self._k = 0
            return True
        return False

    def push_state(self, values) -> None:
        self.state_ring.push(*values)

    def push_frame(self, t: float, direction: int, frame_id: int, data: bytes) -> None:
        ring = self.frame_ring
        if ring is not None and data is not None:
            ring.push(t, direction, frame_id, len(data), bytes(data))

    def poll_all(self) -> list:
        """The commands to apply at this cycle boundary, without blocking: everything in the
        pipe is read (up to ``READ_MAX``), every safety command (estop, disable, stop) is
        returned at once, the others wait their turn in arrival order, one per cycle, in a
        bounded queue (a full queue refuses at once: the loop never falls behind a flood)."""
        safety = []
        try:
            for _ in range(READ_MAX):
                if not self.conn.poll():
                    break
                msg = self.conn.recv()
                if msg[0] != "cmd":
                    continue
                verb = type(msg[2]).__struct_config__.tag
                if verb in SAFETY_VERBS:
                    safety.append((msg[1], msg[2]))
                    if len(msg) > 3:   # sent at (CLOCK_MONOTONIC, shared by the processes)
                        self._sent_at[msg[1]] = msg[3]
                elif len(self._waiting) >= WAITING_MAX:
                    self.reply(msg[1], {"ok": False, "reason": f"the loop is busy: {WAITING_MAX} commands "
                                                               f"waiting; try again"})
                else:
                    self._waiting.append((msg[1], msg[2]))
        except (EOFError, OSError):
            self.pipe_errors += 1
            self.lost = True   # nobody can command the loop any more: it latches command_link_lost
        if self._waiting:
            safety.append(self._waiting.popleft())
        return safety

    def _send(self, msg) -> None:
        try:
            self.conn.send(msg)
        except (BrokenPipeError, OSError):
            self.pipe_errors += 1

    def reply(self, req_id, reply: dict) -> None:
        sent = self._sent_at.pop(req_id, None)
        if sent is not None:   # a safety command: how long it waited for the loop
            reply = {**reply, "loop_wait_ms": round(1e3 * (time.monotonic() - sent), 3)}
        self._send(("reply", req_id, reply))

    def event(self, event: dict) -> None:
        self._send(("event", event))

    answers_status = True   # the telemetry process answers status and faults from these

    def status(self, snapshot: dict) -> None:
        """The loop's status and faults as of now (every 0.1 s of loop time, and whenever a
        command or an event changed them), before any reply of the same boundary."""
        self._send(("status", snapshot))

    def close(self) -> None:
        self._send(("stop",))
        self.state_ring.close()
        if self.frame_ring is not None:
            self.frame_ring.close()
