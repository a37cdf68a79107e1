"""The protocol over a serial line through pyserial: a device path or any pyserial URL
(``/dev/ttyUSB0``, ``socket://127.0.0.1:PORT``, a pty), framed by :mod:`drivers.serial_framing`.

Threadless (``start(on_frame, threaded=False)``): :meth:`~Transport.drain` reads only the
bytes already in the input buffer (``in_waiting``; for ``socket://`` one ``recv`` with
``MSG_DONTWAIT``, pyserial's ``in_waiting`` there says only 0 or 1), at most
``left × MAX_ENCODED`` bytes per read, and feeds the deframer; frames decoded beyond the
drain's bound wait in a queue for the next drain. Truly non-blocking. ``wait_readable``
selects on the port's file descriptor (a device or pty, ``socket://``), or sleep-polls
``in_waiting`` where there is none (``loop://`` and other URL handlers).
"""

from __future__ import annotations

import select
import socket
import threading
import time
from collections import deque

import serial

from turretd.errors import TurretdError

from ..serial_framing import MAX_ENCODED, Deframer, encode_frame
from .base import Transport


def read_available(port: serial.SerialBase, sock: socket.socket | None, cap: int) -> bytes:
    """At most ``cap`` bytes of what is already there; never waits. ``sock``: pyserial's
    socket of a ``socket://`` port (whose ``in_waiting`` says only 0 or 1), else None."""
    if sock is not None:
        try:
            chunk = sock.recv(cap, socket.MSG_DONTWAIT)
        except BlockingIOError:
            return b""
        if not chunk:
            raise serial.SerialException("socket disconnected (the far end closed the line)")
        return chunk
    n = port.in_waiting
    return port.read(min(n, cap)) if n else b""


class SerialTransport(Transport):
    name = "serial"

    def __init__(self, url: str, baudrate: int = 921600, port: serial.SerialBase | None = None):
        super().__init__()
        try:
            self.port = port or serial.serial_for_url(url, baudrate=baudrate, timeout=0.05)
        except (serial.SerialException, ValueError) as err:
            raise TurretdError(f"cannot open serial port {url!r}: {err}") from err
        self.deframer = Deframer()
        self._tx_lock = threading.Lock()
        self.name = f"serial:{url}"
        self._frames: deque = deque()   # decoded by a drain beyond its bound
        self._sock = getattr(self.port, "_socket", None)   # pyserial's socket:// handler
        self._fd = self._find_fd()

    def _find_fd(self) -> int | None:
        if self._sock is not None:
            return self._sock.fileno()
        try:
            return self.port.fileno()
        except Exception:   # no descriptor (loop://, rfc2217://…): sleep-poll
            return None

    def _read(self) -> None:
        # read(n) waits for n bytes or the timeout: ask for what is there, or one byte.
        chunk = self.port.read(self.port.in_waiting or 1)
        if not chunk:
            return
        t = time.monotonic()
        before = self.deframer.stats.errors
        for frame_id, data in self.deframer.feed(chunk):
            self.stats.rx += 1
            self._on_frame(t, frame_id, data)
        self.stats.rx_errors += self.deframer.stats.errors - before

    def _read_available(self, cap: int) -> bytes:
        return read_available(self.port, self._sock, cap)

    def _next(self, t: float, left: int) -> bool:
        frames = self._frames
        while not frames:
            chunk = self._read_available(left * MAX_ENCODED)
            if not chunk:
                return False
            before = self.deframer.stats.errors
            frames.extend(self.deframer.feed(chunk))
            self.stats.rx_errors += self.deframer.stats.errors - before
        frame_id, data = frames.popleft()
        self.stats.rx += 1
        self._on_frame(t, frame_id, data)
        return True

    def _pending(self) -> bool:
        return bool(self._frames) or self.port.in_waiting > 0

    def _wait(self, timeout_s: float) -> bool:
        if self._frames:
            return True
        if self._fd is None:
            return super()._wait(timeout_s)
        return bool(select.select((self._fd,), (), (), timeout_s)[0])

    def _write(self, frame_id: int, data: bytes) -> None:
        with self._tx_lock:
            self.port.write(encode_frame(frame_id, data))

    def _close(self) -> None:
        self.port.close()


class FdPort:
    """A raw file descriptor (a pty master) as the part of a pyserial port the transport uses.

    ``os.openpty()`` then ``tty.setraw()`` on both ends; the slave end opens as a normal
    serial device by its name (``os.ttyname(slave)``).
    """

    def __init__(self, fd: int):
        self.fd = fd

    def fileno(self) -> int:
        return self.fd

    @property
    def in_waiting(self) -> int:
        import fcntl
        import struct
        import termios
        return struct.unpack("i", fcntl.ioctl(self.fd, termios.FIONREAD, b"\0\0\0\0"))[0]

    def read(self, n: int) -> bytes:
        import os
        import select
        ready, _, _ = select.select([self.fd], [], [], 0.05)
        return os.read(self.fd, n) if ready else b""

    def write(self, data: bytes) -> int:
        import os
        return os.write(self.fd, data)

    def close(self) -> None:
        import os
        os.close(self.fd)
