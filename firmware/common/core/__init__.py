"""The firmware's functional core: pure, tick-driven steps on plain numbers (no I/O, clock or global RNG)."""
