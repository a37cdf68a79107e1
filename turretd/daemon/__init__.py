"""The daemon: deadline timing, real-time setup, the control loop, HIL orchestration."""
