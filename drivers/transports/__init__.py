"""Transports: move ``(frame_id, data)`` between this process and the devices.

A transport is opened from configuration, started with a callback that receives
``(monotonic_time_s, frame_id, data)`` on the transport's own reader thread, and offers a
non-blocking ``send``. Errors are counted in ``stats``; ``send`` never raises.
"""

from .base import Transport, TransportStats
from .can_bus import CanTransport
from .serial_link import SerialTransport

__all__ = ["CanTransport", "SerialTransport", "Transport", "TransportStats"]
