"""Serving the simulator's in-process bus to other processes through python-can-remote.

The simulator opens a ``virtual`` bus; the hub, in the same process, gives each websocket
client (``interface="remote"``, ``channel="ws://127.0.0.1:PORT/"``) its own virtual bus on
the same channel, so every frame reaches every other participant. Bound to loopback by
configuration (the library's own default is every interface).
"""

from __future__ import annotations

import logging
import threading

from turretd.config.schema import BusConfig, HubConfig
from turretd.errors import TurretdError


class RemoteHub:
    def __init__(self, hub: HubConfig, bus: BusConfig):
        from can_remote.server import RemoteServer
        logging.getLogger("can_remote").setLevel(logging.WARNING)
        try:
            self.server = RemoteServer(hub.host, hub.port, interface=bus.interface, channel=bus.channel)
        except OSError as err:
            raise TurretdError(f"cannot serve the simulator's bus on {hub.host}:{hub.port}: "
                               f"{err.strerror}") from err
        self.url = f"ws://{hub.host}:{self.server.server_port}/"
        self._thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.05},
                                        name="can-remote-hub", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()
