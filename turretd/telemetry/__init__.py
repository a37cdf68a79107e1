"""Telemetry: the hand-off out of the control process, Zenoh publishing, MCAP recording.

Serialisation, publishing and compression run in a separate process (a CPU-bound thread
beside the loop would cost it milliseconds through the GIL). The loop writes fixed-size
records into a shared-memory ring that drops and counts when full, and never blocks.
"""
