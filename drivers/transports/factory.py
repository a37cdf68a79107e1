"""Opening transports from configuration."""

from __future__ import annotations

from turretd.config.schema import BusConfig

from .can_bus import CanTransport


def open_bus(cfg: BusConfig) -> CanTransport:
    """The CAN transport a :class:`BusConfig` names (opened; start it with a callback)."""
    return CanTransport(cfg.interface, cfg.channel, send_thread=cfg.send_thread,
                        send_queue_frames=cfg.send_queue_frames, **cfg.options)
