"""Set-ups that run the simulator and the daemon together: co-simulation, the fault campaign, the demo, the soak."""
