"""CAN through python-can: any interface by configuration.

``socketcan`` (``can0`` on the turret, ``vcan0`` on a bench), ``virtual`` (in-process),
USB adapters, and ``remote`` (python-can-remote, ``ws://127.0.0.1:PORT/``) for machines
without kernel CAN. Never ``udp_multicast``: it cannot be bound to an interface.
"""

from __future__ import annotations

import queue
import threading
import time

import can

from turretd.errors import TurretdError

from .base import Transport

FORBIDDEN = {"udp_multicast": "it sends on the real network and cannot be bound to loopback"}


class CanTransport(Transport):
    name = "can"

    def __init__(self, interface: str, channel: str, send_thread: bool = False,
                 send_queue_frames: int = 256, **kwargs):
        """``send_thread``: hand frames to a helper thread (``send`` only enqueues, a full
        queue of ``send_queue_frames`` drops and counts) rather than writing in the caller."""
        super().__init__()
        if interface in FORBIDDEN:
            raise TurretdError(f"CAN interface {interface!r} is not allowed: {FORBIDDEN[interface]}")
        self.interface, self.channel = interface, channel
        try:
            self.bus = can.Bus(interface=interface, channel=channel, **kwargs)
        except Exception as err:
            raise TurretdError(f"cannot open CAN interface {interface!r} channel {channel!r}: {err}") from err
        self.name = f"can:{interface}:{channel}"
        self._queue: queue.SimpleQueue | None = None
        self._queue_bound = send_queue_frames
        self._sender: threading.Thread | None = None
        self._started = threading.Event()
        if send_thread:
            self._queue = queue.SimpleQueue()
            self._sender = threading.Thread(target=self._send_loop, name=f"{self.name}-tx", daemon=True)
            self._sender.start()

    def _send_loop(self) -> None:
        self._started.wait()  # the priority is set by the owner before start()
        self._thread_init()
        q = self._queue
        while True:
            item = q.get()
            if item is None:
                return
            frame_id, data = item
            try:
                self.bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False),
                              timeout=0.01)
            except Exception as err:
                self.stats.tx_errors += 1
                self.stats.last_error = f"{type(err).__name__}: {err}"

    def start(self, on_frame) -> None:
        super().start(on_frame)
        self._started.set()

    def send(self, frame_id: int, data: bytes) -> bool:
        q = self._queue
        if q is None:
            return super().send(frame_id, data)
        if q.qsize() >= self._queue_bound:
            self.stats.tx_errors += 1
            self.stats.last_error = "send queue full: frame dropped"
            return False
        q.put((frame_id, data))
        self.stats.tx += 1
        return True

    def _read(self) -> None:
        msg = self.bus.recv(timeout=0.1)
        if msg is None:
            return
        t = time.monotonic()
        if msg.is_error_frame:
            self._on_error_frame(msg.arbitration_id)
            return
        if msg.is_remote_frame or msg.is_extended_id:
            self.stats.rx_errors += 1
            return
        self.stats.rx += 1
        self._on_frame(t, msg.arbitration_id, bytes(msg.data))

    def _write(self, frame_id: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False), timeout=0.01)

    def send_error(self, flags: int) -> bool:
        """An error frame as a SocketCAN controller reports one (the simulator's bus faults)."""
        try:
            self.bus.send(can.Message(arbitration_id=flags, is_error_frame=True, is_extended_id=False,
                                      data=bytes(8)), timeout=0.01)
        except Exception as err:
            self.stats.tx_errors += 1
            self.stats.last_error = f"{type(err).__name__}: {err}"
            return False
        return True

    def _close(self) -> None:
        if self._sender is not None:
            self._queue.put(None)  # after every frame already queued: disables go out first
            self._sender.join(timeout=1.0)
        self.bus.shutdown()
