"""Process composition: the daemon's process, its control loop with the telemetry process it starts."""
