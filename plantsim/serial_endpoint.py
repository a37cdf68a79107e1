"""The device end of a serial line in HIL: a loopback TCP port carrying the serial framing.

The daemon opens it as ``socket://127.0.0.1:PORT`` through pyserial, exactly as it opens a
``/dev/ttyUSB0`` on the turret; the bytes are those of :mod:`drivers.serial_framing`.
One peer at a time; frames sent while nobody is connected are dropped and counted. A raw
endpoint (``raw=True``: a line of NMEA 0183 text, the ship's INS) sends each ``data`` as it
is, without the framing.
"""

from __future__ import annotations

import socket
import threading

from drivers.serial_framing import encode_frame
from turretd.errors import TurretdError


class SerialEndpoint:
    def __init__(self, host: str, port: int, raw: bool = False):
        self.raw = raw
        self._srv = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
        self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._srv.bind((host, port))
        except OSError as err:
            raise TurretdError(f"cannot listen for the serial link on {host}:{port}: {err.strerror}") from err
        self._srv.listen(1)
        self.address = self._srv.getsockname()[:2]
        self._peer: socket.socket | None = None
        self._lock = threading.Lock()
        self.sent = 0
        self.dropped = 0
        self._running = True
        self._thread = threading.Thread(target=self._accept, name="serial-endpoint", daemon=True)
        self._thread.start()

    def _accept(self) -> None:
        while self._running:
            try:
                conn, _ = self._srv.accept()
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._lock:
                if self._peer is not None:
                    self._peer.close()
                self._peer = conn

    def send(self, frame_id: int, data: bytes) -> bool:
        with self._lock:
            peer = self._peer
            if peer is None:
                self.dropped += 1
                return False
            try:
                if self.raw:   # a text line: never block the tick on a reader that stopped reading
                    if peer.send(data, socket.MSG_DONTWAIT) != len(data):
                        self.dropped += 1   # cut: the reader counts the broken line
                else:
                    peer.sendall(encode_frame(frame_id, data))
            except BlockingIOError:
                self.dropped += 1
                return False
            except OSError:
                self._peer = None
                self.dropped += 1
                return False
        self.sent += 1
        return True

    def close(self) -> None:
        self._running = False
        self._srv.close()
        with self._lock:
            if self._peer is not None:
                self._peer.close()
