"""The daemon: the control loop, its pacing (on :mod:`turretd.timing`), real-time setup.

Its process, with the telemetry process it starts, is put together in :mod:`turretd.process`.
"""
