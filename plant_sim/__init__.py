"""The vsbot plant simulator: robot physics and sensors, seen by the firmware only as CAN frames."""
