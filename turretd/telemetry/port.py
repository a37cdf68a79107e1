"""The control process's side of the telemetry hand-off.

* state: one flat record per cycle (every ``decimation`` cycles) into a shared-memory
  :class:`~turretd.telemetry.ring.Ring`; a full ring drops and counts, never waits;
* raw frames: one record per frame sent or received, into a second ring;
* commands in, replies and events out: one pipe to the telemetry process. The loop asks
  ``poll()`` once per cycle, which does not block. Replies and events are rare and small.
"""

from __future__ import annotations

import multiprocessing.connection

from .records import FRAME_RECORD, state_struct
from .ring import Ring


class DaemonPort:
    def __init__(self, n_axes: int, conn: multiprocessing.connection.Connection, ring_records: int,
                 frame_records: int, decimation: int = 1, raw_frames: bool = True):
        self.state_ring = Ring(state_struct(n_axes), ring_records)
        self.frame_ring = Ring(FRAME_RECORD, frame_records) if raw_frames else None
        self.conn = conn
        self.decimation = max(1, decimation)
        self._k = 0
        self.pipe_errors = 0

    @property
    def names(self) -> dict:
        return {"state": self.state_ring.name, "frames": self.frame_ring.name if self.frame_ring else None}

    def push_state(self, values) -> None:
        self._k += 1
        if self._k >= self.decimation:
            self._k = 0
            self.state_ring.push(*values)

    def push_frame(self, t: float, direction: int, frame_id: int, data: bytes) -> None:
        ring = self.frame_ring
        if ring is not None and data is not None:
            ring.push(t, direction, frame_id, len(data), bytes(data))

    def poll(self):
        try:
            if self.conn.poll():
                msg = self.conn.recv()
                if msg[0] == "cmd":
                    return msg[1], msg[2]
        except (EOFError, OSError):
            self.pipe_errors += 1
        return None

    def _send(self, msg) -> None:
        try:
            self.conn.send(msg)
        except (BrokenPipeError, OSError):
            self.pipe_errors += 1

    def reply(self, req_id, reply: dict) -> None:
        self._send(("reply", req_id, reply))

    def event(self, event: dict) -> None:
        self._send(("event", event))

    def close(self) -> None:
        self._send(("stop",))
        self.state_ring.close()
        if self.frame_ring is not None:
            self.frame_ring.close()
