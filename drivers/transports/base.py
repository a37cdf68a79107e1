"""What every transport offers."""

from __future__ import annotations

import threading
import time
from dataclasses import asdict, dataclass
from typing import Callable

FrameCallback = Callable[[float, int, bytes], None]

CAN_ERR_BUSOFF = 0x040      # error-frame class bits, as linux/can/error.h has them
CAN_ERR_RESTARTED = 0x100


@dataclass
class TransportStats:
    tx: int = 0
    rx: int = 0
    tx_errors: int = 0
    rx_errors: int = 0      # error frames, malformed stream bytes, undecodable frames
    error_frames: int = 0   # CAN error frames among rx_errors
    bus_off: bool = False   # the controller reported bus-off and has not restarted since
    last_error: str = ""

    def as_dict(self) -> dict:
        return asdict(self)


class Transport:
    """Base: a reader thread calling ``on_frame``; subclasses implement ``_read`` and ``_write``."""

    name = "transport"

    def __init__(self):
        self.helper_priority = 0  # SCHED_FIFO priority of this transport's threads; 0 = as created
        self.stats = TransportStats()
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self._on_frame: FrameCallback | None = None

    def start(self, on_frame: FrameCallback) -> None:
        self._on_frame = on_frame
        self._running.set()
        self._thread = threading.Thread(target=self._reader, name=f"{self.name}-rx", daemon=True)
        self._thread.start()

    def _thread_init(self) -> None:
        """Run first in each of this transport's threads: apply ``helper_priority``."""
        if self.helper_priority > 0:
            import os
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.helper_priority))
            except OSError as err:
                self.stats.last_error = f"helper priority refused: {err.strerror}"

    def _reader(self) -> None:
        self._thread_init()
        failing = 0
        while self._running.is_set():
            try:
                self._read()
                failing = 0
            except Exception as err:  # the reader must not die: count and go on
                self.stats.rx_errors += 1
                self.stats.last_error = f"{type(err).__name__}: {err}"
                if not self._running.is_set():
                    break
                # A link that fails on every read (a peer gone) must not spin a core beside
                # the loop: back off, up to 50 ms between tries.
                failing += 1
                time.sleep(min(0.05, 0.001 * failing))

    def _read(self) -> None:
        raise NotImplementedError

    def send(self, frame_id: int, data: bytes) -> bool:
        try:
            self._write(frame_id, data)
        except Exception as err:
            self.stats.tx_errors += 1
            self.stats.last_error = f"{type(err).__name__}: {err}"
            return False
        self.stats.tx += 1
        return True

    def _write(self, frame_id: int, data: bytes) -> None:
        raise NotImplementedError

    def send_error(self, flags: int) -> bool:
        """Send an error frame (simulated controllers only; a serial link has none)."""
        return False

    def _on_error_frame(self, flags: int) -> None:
        """Count an error frame; track bus-off (CAN_ERR_BUSOFF) and restart (CAN_ERR_RESTARTED)."""
        st = self.stats
        st.rx_errors += 1
        st.error_frames += 1
        if flags & CAN_ERR_BUSOFF:
            st.bus_off = True
            st.last_error = "bus-off"
        if flags & CAN_ERR_RESTARTED:
            st.bus_off = False

    def close(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        self._close()

    def _close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
