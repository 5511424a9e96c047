"""The vsbot firmware: what the robot's embedded controller runs, as its own process (CAN frames in and out)."""
