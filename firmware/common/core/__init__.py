"""The vehicle-blind part of the firmware's functional core: missions, trajectories, sample intake, overrun
detection and the vehicle seam's types; pure, tick-driven steps on plain numbers (no I/O, clock or global RNG)."""
