"""An in-memory bus of two ends, for co-simulation in one thread: a frame sent on one end
waits in the other's inbox until :meth:`MemoryTransport.pump` delivers it (and its error
frames) with the time given. No reader thread, no timing of its own."""

from __future__ import annotations

from .base import Transport


class MemoryTransport(Transport):
    name = "memory"

    def __init__(self):
        super().__init__()
        self.peer: MemoryTransport | None = None
        self.inbox: list = []

    def start(self, on_frame) -> None:
        self._on_frame = on_frame

    def _write(self, frame_id: int, data: bytes) -> None:
        self.peer.inbox.append((frame_id, bytes(data)))

    def send_error(self, flags: int) -> bool:
        self.peer.inbox.append((None, flags))
        return True

    def pump(self, t: float) -> None:
        """Deliver everything waiting, stamped ``t``."""
        frames, self.inbox = self.inbox, []
        for frame_id, data in frames:
            if frame_id is None:
                self._on_error_frame(data)
                continue
            self.stats.rx += 1
            self._on_frame(t, frame_id, data)

    def close(self) -> None:
        pass


def memory_pair() -> tuple[MemoryTransport, MemoryTransport]:
    a, b = MemoryTransport(), MemoryTransport()
    a.peer, b.peer = b, a
    return a, b
