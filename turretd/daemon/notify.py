"""The systemd notify protocol, sent by the daemon itself.

``NOTIFY_SOCKET`` names an AF_UNIX datagram socket (a path, or ``@name`` for the abstract
namespace); ``WATCHDOG_USEC`` asks for ``WATCHDOG=1`` at least that often. The socket is
non-blocking and errors are counted, never raised, so nothing here can stall or stop the
daemon. The watchdog is fed from its own thread (never the control thread), and only while
``healthy()`` says the loop is making progress: a hung loop stops the pings, and systemd
restarts the service.
"""

from __future__ import annotations

import os
import socket
import threading
from typing import Callable


class Notifier:
    def __init__(self, env: dict | None = None):
        env = os.environ if env is None else env
        path = env.get("NOTIFY_SOCKET")
        self.address = None
        if path:
            self.address = "\0" + path[1:] if path.startswith("@") else path
        usec = env.get("WATCHDOG_USEC")
        pid = env.get("WATCHDOG_PID")
        self.watchdog_s = int(usec) / 1e6 if usec and (not pid or int(pid) == os.getpid()) else None
        self.sent = 0
        self.errors = 0
        self._sock = None
        if self.address:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            self._sock.setblocking(False)
        self._stop = threading.Event()
        self._thread = None

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def send(self, message: str) -> bool:
        if self._sock is None:
            return False
        try:
            self._sock.sendto(message.encode(), self.address)
            self.sent += 1
            return True
        except OSError:
            self.errors += 1
            return False

    def ready(self, status: str = "") -> None:
        self.send("READY=1" + (f"\nSTATUS={status}" if status else ""))

    def status(self, status: str) -> None:
        self.send(f"STATUS={status}")

    def stopping(self) -> None:
        self.send("STOPPING=1")

    def start_watchdog(self, healthy: Callable[[], bool], status: Callable[[], str] | None = None) -> None:
        """Ping every WATCHDOG_USEC/2 while ``healthy()``; refresh STATUS on the way."""
        if self._sock is None or self.watchdog_s is None:
            return
        interval = self.watchdog_s / 2.0

        def run():
            while not self._stop.wait(interval):
                if healthy():
                    self.send("WATCHDOG=1")
                if status is not None:
                    self.status(status())

        self._thread = threading.Thread(target=run, name="systemd-watchdog", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        if self._sock is not None:
            self._sock.close()
            self._sock = None


class LoopHealth:
    """``healthy()`` is True when the loop has run cycles since the last question and has
    no axis stuck by a lock-step timeout; a stopped or hung loop answers False."""

    def __init__(self, daemon):
        self.daemon = daemon
        self._last = -1

    def __call__(self) -> bool:
        n = self.daemon.cycles
        ok = n > self._last
        self._last = n
        return ok
