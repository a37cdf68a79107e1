"""A serial line of NMEA 0183 text (the ship's INS, ``[serial.X] protocol = "nmea0183"``):
a device path or any pyserial URL, read without waiting by the loop each cycle.

Not a :class:`~drivers.transports.base.Transport`: its bytes are sentences, not the
protocol's frames. :meth:`NmeaLine.drain` reads what is already in the input buffer (for
``socket://``, one ``recv`` with ``MSG_DONTWAIT``, as :mod:`drivers.transports.serial_link`
does: pyserial's ``in_waiting`` there says only 0 or 1), at most :data:`READ_MAX` bytes a
cycle, and hands them to the link with the time they were read. A line that went away
(the far end closed) is reported once and read no more; its silence is then what the
daemon's INS staleness sees.
"""

from __future__ import annotations

import serial

from turretd.errors import TurretdError

from .serial_link import read_available

READ_MAX = 1024     # bytes a cycle: 13 sentences of PASHR, far beyond 200 Hz at 1 kHz


class NmeaLine:
    def __init__(self, url: str, baudrate: int = 115200, port: serial.SerialBase | None = None):
        try:
            self.port = port or serial.serial_for_url(url, baudrate=baudrate, timeout=0)
        except (serial.SerialException, ValueError) as err:
            raise TurretdError(f"cannot open serial port {url!r}: {err}") from err
        self.name = f"nmea0183:{url}"
        self._sock = getattr(self.port, "_socket", None)   # pyserial's socket:// handler
        self.bytes_read = 0
        self.lost: str | None = None

    def drain(self, link, now: float) -> None:
        """What arrived since the last drain, to ``link.feed(data, now)``; never waits."""
        if self.lost is not None:
            return
        try:
            chunk = read_available(self.port, self._sock, READ_MAX)
        except (serial.SerialException, OSError) as err:
            self.lost = str(err) or type(err).__name__
            return
        if chunk:
            self.bytes_read += len(chunk)
            link.feed(chunk, now)

    def close(self) -> None:
        try:
            self.port.close()
        except Exception:
            pass
