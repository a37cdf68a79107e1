"""The protocol over a serial line through pyserial: a device path or any pyserial URL
(``/dev/ttyUSB0``, ``socket://127.0.0.1:PORT``, a pty), framed by :mod:`drivers.serial_framing`."""

from __future__ import annotations

import threading
import time

import serial

from turretd.errors import TurretdError

from ..serial_framing import Deframer, encode_frame
from .base import Transport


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
